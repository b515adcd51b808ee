"""The closed loop among moving obstacles: observe, replan, execute, every tick.

:func:`run_dynamic` runs a kinematic robot (it follows the committed motion exactly, within
the joint-speed limit) against a scenario's moving obstacles. Each control tick it observes
them — from the scenario's own motions (the truth, sampled at the tick) or from a feed
(:mod:`contiplan.dynamic.feeds`: a recording replayed on the run's clock, or UDP, live, paced
by the wall clock) —, asks :class:`~contiplan.dynamic.replanner.Replanner` for the motion and runs
it for one tick. The wall time of each observe-plan-command cycle is measured.

Afterwards the executed motion is re-checked by
:func:`contiplan.planning.dense_check.timed_clearance`, code that did not plan it: densely in time,
against the obstacles where they truly were (the scenario's motions; with a feed, the observed
positions joined linearly). A run that enters an obstacle is ``collided`` whatever else happened.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from contiplan.dynamic.observations import Observation
from contiplan.dynamic.replanner import Action, Replanner, ReplannerOptions
from contiplan.dynamic.tracker import Tracker
from contiplan.io.scenario import Scenario
from contiplan.planning.dense_check import timed_clearance
from contiplan.robot.kinematics import tip
from contiplan.scene.obstacle_motion import Waypoints
from contiplan.scene.obstacles import Obstacle, Scene

#: Simulated time [s] after which a run that has not reached the goal stops.
DEFAULT_DURATION = 30.0
#: Age [s] beyond which an obstacle's latest observation is stale: a safe stop.
DEFAULT_STALE_AFTER = 0.25
#: Wall time [s] a live run waits for the first observation of every moving obstacle.
DEFAULT_WAIT = 5.0


@dataclass(frozen=True)
class DynamicResult:
    """How a closed-loop run ended (``dynamic --json``'s object, :meth:`to_json`).

    Attributes:
        status: "reached", "stopped" (a safe stop, with a reason) or "collided".
        reason: why it stopped or collided; empty when reached.
        time_to_goal_s: time [s] from the run's start at which the tip was within the
            goal's tolerance, or None.
        times: executed times [s], shape (n,), at least one per control tick.
        angles: executed configurations [rad], shape (n, 2N).
        tips: executed tip positions [mm], shape (n, 3).
        min_clearance_mm: lowest clearance over the executed motion against the obstacles
            where they were (see the module docstring).
        cycle_times_s: wall time [s] of each cycle, shape (ticks,).
        replans: cycles that changed the motion.
        initial_plan_time_s: wall time [s] of the first plan, made at the start before the
            robot moves (not a cycle of the loop).
        actions: cycles per action (keep, wait, replan, hold, retreat).
        observations: received and dropped observations (by kind).
        clearance_against: "scenario" (the scenario's motions) or "observations".
        planner_faults: replans whose planner returned a path its own check refused.
    """

    status: str
    reason: str
    time_to_goal_s: float | None
    times: NDArray[np.float64]
    angles: NDArray[np.float64]
    tips: NDArray[np.float64]
    min_clearance_mm: float
    cycle_times_s: NDArray[np.float64]
    replans: int
    initial_plan_time_s: float = 0.0
    actions: dict[str, int] = field(default_factory=dict)
    observations: dict[str, Any] = field(default_factory=dict)
    clearance_against: str = "scenario"
    planner_faults: int = 0

    @property
    def reached(self) -> bool:
        return self.status == "reached"

    def to_json(self) -> dict[str, Any]:
        """The ``dynamic --json`` object."""
        cycles = self.cycle_times_s
        quantile = (lambda p: float(np.quantile(cycles, p))) if len(cycles) else (lambda p: 0.0)
        return {
            "status": self.status,
            "reason": self.reason,
            "time_to_goal_s": self.time_to_goal_s,
            "executed": {
                "t": self.times.tolist(),
                "angles": self.angles.tolist(),
                "tip": self.tips.tolist(),
            },
            "min_clearance_mm": _finite_or_none(self.min_clearance_mm),
            "cycle_time_s": {
                "p50": quantile(0.5),
                "p99": quantile(0.99),
                "max": float(cycles.max()) if len(cycles) else 0.0,
            },
            "replans": self.replans,
            "initial_plan_time_s": self.initial_plan_time_s,
            "cycles": len(cycles),
            "actions": dict(self.actions),
            "observations": dict(self.observations),
            "clearance_against": self.clearance_against,
            "planner_faults": self.planner_faults,
        }


class TruthFeed:
    """The scenario's own obstacle motions, observed exactly at each tick."""

    live = False

    def __init__(self, scene: Scene, moving_ids: tuple[int, ...]) -> None:
        self.scene = scene
        self.moving_ids = moving_ids

    def observe(self, t: float) -> list[Observation]:
        """One observation of each moving obstacle at time t [s]."""
        return [Observation(t, i, self.scene.obstacles[i].center_at(t)) for i in self.moving_ids]


def run_dynamic(
    scenario: Scenario,
    options: ReplannerOptions | None = None,
    seed: int = 0,
    duration: float = DEFAULT_DURATION,
    feed: Any = None,
    stale_after: float = DEFAULT_STALE_AFTER,
    wait: float = DEFAULT_WAIT,
    on_tick: Callable[[float], None] | None = None,
) -> DynamicResult:
    """Run the robot of ``scenario`` in closed loop until it reaches the goal or stops.

    Args:
        scenario: a scenario whose moving obstacles have a ``motion``.
        options: the replanner's options (rate, joint-speed limit, horizon, ...).
        seed: seed of the replanner's random generator.
        duration: simulated time [s] after which the run stops if not at the goal.
        feed: None (observe the scenario's motions), or a feed of
            :mod:`contiplan.dynamic.feeds` (``poll()``, ``live``).
        stale_after: age [s] of an observation beyond which the run stops safely.
        wait: wall time [s] a live feed may take to observe every moving obstacle.
        on_tick: called with the simulated time after each tick (progress).
    """
    options = options or ReplannerOptions()
    replanner = Replanner.from_scenario(scenario, options, seed)
    replanner.warm(scenario.start)
    moving = replanner.moving_ids
    tracker = Tracker(max(1, len(scenario.scene.obstacles)), stale_after)
    truth = TruthFeed(scenario.scene, moving) if feed is None else None
    log: list[Observation] = []
    clock = _Clock(wait)
    t = clock.start(feed, tracker, moving, log) if feed is not None else 0.0
    t0, dt = t, options.period
    q = np.asarray(scenario.start, dtype=float)
    times, angles = [t], [q.copy()]
    cycles: list[float] = []
    actions: Counter[str] = Counter()
    replans = 0
    initial: float | None = None  # the first plan's wall time [s], made before moving
    status, reason, reached_at = "stopped", "", None
    while True:
        observed = truth.observe(t) if truth is not None else clock.receive(feed, t)
        for obs in observed:
            log.append(obs)
            tracker.add(obs)
        tracker.advance(t)
        stale = [i for i in tracker.stale(t) if i in moving]
        if stale:
            reason = _stale_reason(tracker, stale[0], t, stale_after)
            break
        started = time.perf_counter()
        centers, seen, velocities = tracker.state(t)
        ids = list(moving)
        first = initial is None
        command = replanner.update(t, q, (centers[ids], seen[ids], velocities[ids]),
                                   options.first_budget if first else None)  # fmt: skip
        if first:
            initial = time.perf_counter() - started
        else:
            cycles.append(time.perf_counter() - started)
        actions[command.action.value] += 1
        replans += command.changed
        goal_time = _goal_time(scenario, command.path, t, t + dt)
        end = t + dt if goal_time is None else goal_time
        piece = command.path.between(t, end)
        times.extend(piece.times[1:].tolist())
        angles.extend(piece.angles[1:])
        q, t = piece.final.copy(), end
        if on_tick is not None:
            on_tick(t - t0)
        if goal_time is not None:
            status, reached_at = "reached", goal_time - t0
            break
        if t - t0 >= duration:
            last = command.reason or "the motion was still being repaired"
            reason = f"the goal was not reached within {duration:g} s ({last})"
            break
        if feed is not None and feed.live:
            clock.sleep_until(t)
    times_a, angles_a = np.asarray(times), np.stack(angles)
    truth_scene, against = scenario.scene, "scenario"
    if feed is not None:
        truth_scene, against = _observed_scene(scenario.scene, moving, log), "observations"
    clearance = timed_clearance(scenario.robot, truth_scene, times_a, angles_a)
    if clearance <= 0:
        status = "collided"
        reason = f"the body came {-clearance:.3f} mm inside an obstacle"
    drops = getattr(feed, "drops", None)
    observations = {"received": len(log), "out_of_order": tracker.out_of_order}
    if drops is not None:
        observations["dropped"] = drops.as_dict()
    return DynamicResult(status, reason if status != "reached" else "", reached_at, times_a,
                         angles_a, tip(scenario.robot, angles_a), clearance, np.asarray(cycles),
                         replans, initial or 0.0, dict(actions), observations,
                         against, replanner.planner_faults)  # fmt: skip


def _goal_time(scenario: Scenario, path: Any, t0: float, t1: float) -> float | None:
    """The first time in (t0, t1] at a knot of the path, or t1, where the tip is within the
    goal's tolerance; None if none."""
    goal = np.asarray(scenario.goal.position)
    inside = path.times[(path.times > t0) & (path.times < t1)]
    for when in [*inside.tolist(), t1]:
        if np.linalg.norm(tip(scenario.robot, path.at(when)) - goal) <= scenario.goal.tolerance:
            return float(when)
    return None


def _stale_reason(tracker: Tracker, i: int, t: float, stale_after: float) -> str:
    age = tracker.age(i, t)
    if math.isinf(age):
        return f"safe stop: obstacle {i} was never observed"
    return (f"safe stop: the latest observation of obstacle {i} is {age:.3f} s old "
            f"(more than {stale_after:g} s)")  # fmt: skip


def _observed_scene(scene: Scene, moving: tuple[int, ...], log: list[Observation]) -> Scene:
    """The scene with each moving obstacle on the track of its observations."""
    obstacles = list(scene.obstacles)
    for i in moving:
        rows = sorted({o.t: o for o in log if o.id == i}.values(), key=lambda o: o.t)
        if not rows:
            continue
        track = Waypoints(tuple((o.t, *o.center) for o in rows))
        obstacles[i] = Obstacle(tuple(track.position(rows[0].center, 0.0)), obstacles[i].radius,
                                track)  # fmt: skip
    return Scene(obstacles, scene.shapes)


class _Clock:
    """The run's clock with a feed: a recording's own times, or the wall clock for live
    feeds (origin: the first observation's time, at its arrival)."""

    def __init__(self, wait: float) -> None:
        self.wait = wait
        self.origin_wall = 0.0
        self.origin_t = 0.0

    def start(self, feed: Any, tracker: Tracker, moving: tuple[int, ...], log: list) -> float:
        """Receive until every moving obstacle was observed; the run's start time [s]."""
        deadline = time.monotonic() + self.wait
        first: list[Observation] = []
        while time.monotonic() < deadline:
            got = feed.poll()
            if got and not first:
                self.origin_wall, self.origin_t = time.monotonic(), got[0].t
            first.extend(got)
            if {o.id for o in first} >= set(moving):
                break
            if not feed.live and getattr(feed, "exhausted", False) and not got:
                break
            time.sleep(0.001)
        for obs in first:
            log.append(obs)
            tracker.add(obs)
        if not feed.live:
            return 0.0
        return self.origin_t + (time.monotonic() - self.origin_wall)

    def receive(self, feed: Any, t: float) -> list[Observation]:
        """What arrived since the last tick; a recording is read up to time t first."""
        got = list(feed.poll())
        if feed.live:
            return got
        deadline = time.monotonic() + 1.0
        latest = max((o.t for o in got), default=-math.inf)
        while latest < t and not getattr(feed, "exhausted", False) and time.monotonic() < deadline:
            time.sleep(0.0005)
            more = feed.poll()
            got.extend(more)
            latest = max([latest, *(o.t for o in more)])
        return got

    def sleep_until(self, t: float) -> None:
        """Wait until the wall clock reaches run time t [s]."""
        left = (t - self.origin_t) - (time.monotonic() - self.origin_wall)
        if left > 0:
            time.sleep(left)


def _finite_or_none(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


__all__ = ["Action", "DynamicResult", "run_dynamic"]
