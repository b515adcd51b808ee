"""Online replanning among moving obstacles: each control tick, keep, repair or
replan the committed motion, or stop safely.

Every tick the caller hands :meth:`Replanner.update` the time, the robot's configuration and the
latest observation of each moving obstacle (position, time, velocity). The obstacles are predicted
at constant velocity (:meth:`contiplan.dynamic.spacetime_check.SpaceTime.predicted`, grown by a
prediction margin for what the prediction gets wrong between two ticks), and the committed motion is
certified in space and time over the next ``horizon`` seconds. Then, in order:

1. **keep** it when it is certified;
2. **wait**: the same path after holding still a while (warm start: the path is kept);
3. **replan**: BAS-APF (or the planner named) from the current configuration, around the
   obstacles' predicted sweep over the next ``sweep`` seconds (each moving sphere repeated
   along its predicted line), then timed and certified, with the same waits;
4. **safe stop**: hold, or retreat along the motion already executed, whichever is
   certified for longer; with a reason.

A motion is committed only as certified for the horizon (or as the safest stop when nothing
is): the robot never runs into a collision that the prediction foresaw. Expensive steps keep
within the cycle's wall-time budget (the planner gets what is left of it).
"""

from __future__ import annotations

import enum
import math
import time
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.dynamic.spacetime_check import SpaceTime
from contiplan.dynamic.timed_path import TimedPath
from contiplan.kernels.kernel import Kernel
from contiplan.planning.planners import get_planner
from contiplan.planning.problem import Problem
from contiplan.planning.stage_limit import shaft_limit
from contiplan.planning.trajectory import joint_units
from contiplan.robot.kinematics import Robot
from contiplan.robot.shaft import segment_distance
from contiplan.scene.obstacles import Obstacle, Scene
from contiplan.validate import non_negative, positive

if TYPE_CHECKING:
    from contiplan.io.scenario import Scenario
    from contiplan.planning.potential import PotentialField

#: Longest history [s] of executed configurations kept for retreats.
HISTORY = 5.0
#: Spacing [mm] of the spheres that stand for a moving obstacle's predicted sweep.
SWEEP_SPACING = 20.0


class Action(enum.StrEnum):
    """What a cycle did with the motion."""

    KEEP = "keep"
    WAIT = "wait"
    REPLAN = "replan"
    HOLD = "hold"
    RETREAT = "retreat"


@dataclass(frozen=True)
class ReplannerOptions:
    """Options of :class:`Replanner`.

    Attributes:
        rate: control rate [Hz]; a cycle's wall-time budget is ``budget``.
        joint_speed: the robot's joint-speed limit [rad/s] (each coordinate).
        horizon: how far ahead [s] a committed motion is certified.
        budget: wall time [s] one cycle may spend; default 0.8 / rate.
        prediction_margin: extra clearance [mm] kept from moving obstacles for the error of
            the constant-velocity prediction between two observations; default
            ``1 + 2 v / rate`` for the fastest observed speed v [mm/s].
        waits: delays [s] tried before replanning (holding still, then the same path).
        sweep: how much [s] of each moving obstacle's predicted motion a replan avoids.
        planner: planner used to replan (a contiplan planner name).
        reuse: False replans from scratch every cycle (for comparison): no keep, no wait.
        retreats: how far back [s] along the executed motion a retreat may go.
        backoff: after a failed replan, the time [s] before the next attempt.
        first_budget: wall time [s] of the first plan, made before the robot moves.
    """

    rate: float = 100.0
    joint_speed: float = 0.5
    horizon: float = 2.0
    budget: float | None = None
    prediction_margin: float | None = None
    waits: tuple[float, ...] = (0.1, 0.25, 0.5, 1.0, 2.0)
    sweep: float = 1.0
    planner: str = "bas-apf"
    reuse: bool = True
    retreats: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0)
    backoff: float = 0.1
    first_budget: float = 1.0

    def __post_init__(self) -> None:
        positive("rate", self.rate, "Hz")
        positive("joint_speed", self.joint_speed, "rad/s")
        positive("horizon", self.horizon, "s")
        if self.budget is not None:
            positive("budget", self.budget, "s")
        if self.prediction_margin is not None:
            non_negative("prediction_margin", self.prediction_margin, "mm")
        non_negative("sweep", self.sweep, "s")
        non_negative("backoff", self.backoff, "s")
        positive("first_budget", self.first_budget, "s")
        for name in ("waits", "retreats"):
            for i, v in enumerate(getattr(self, name)):
                positive(f"{name}[{i}]", v, "s")
        get_planner(self.planner)

    @property
    def period(self) -> float:
        """One control tick [s]."""
        return 1.0 / self.rate

    @property
    def cycle_budget(self) -> float:
        """Wall time [s] a cycle may spend."""
        return 0.8 / self.rate if self.budget is None else self.budget


@dataclass(frozen=True)
class Command:
    """What the robot does from now: ``path`` starts at the cycle's time and configuration.

    Attributes:
        path: the committed motion.
        action: how the cycle got it.
        safe_until: time [s] up to which it is certified against the prediction.
        changed: True when the cycle changed the motion (a replan, as ``dynamic --json``
            counts them).
        reason: why the robot stops (hold and retreat), else empty.
    """

    path: TimedPath
    action: Action
    safe_until: float
    changed: bool
    reason: str = ""


#: What a cycle observes of the moving obstacles: centres (M, 3) [mm] last seen at times
#: (M,) [s], velocities (M, 3) [mm/s], in the order of :attr:`Replanner.moving_ids`.
Observed = tuple[ArrayLike, ArrayLike, ArrayLike]


class Replanner:
    """Keeps a robot's motion certified among moving obstacles, one control cycle at a time.

    Args:
        robot: the robot.
        scene: the obstacles; those of ``moving_ids`` are tracked from observations, the
            others stand where the scene has them.
        field: the potential field's gains (for BAS-APF replans).
        goal: goal position of the tip [mm], shape (3,); ``tolerance`` [mm].
        moving_ids: the scene's obstacles that move (default: those with a motion).
        options: :class:`ReplannerOptions`.
        seed: seed of the planner's random generator.
        margin: safety margin [mm] from every obstacle.
    """

    def __init__(
        self,
        robot: Robot,
        scene: Scene,
        field: PotentialField,
        goal: ArrayLike,
        tolerance: float,
        moving_ids: tuple[int, ...] | None = None,
        options: ReplannerOptions | None = None,
        seed: int = 0,
        margin: float = 0.0,
    ) -> None:
        self.robot = robot
        self.options = options or ReplannerOptions()
        self.moving_ids = tuple(
            i for i, o in enumerate(scene.obstacles) if o.moving
        ) if moving_ids is None else tuple(moving_ids)  # fmt: skip
        self.scene = scene
        self.standing = Scene(
            (Obstacle(o.center, o.radius)
             for i, o in enumerate(scene.obstacles) if i not in self.moving_ids),
            scene.shapes,
        )  # fmt: skip
        self._radii = np.array([scene.obstacles[i].radius for i in self.moving_ids])
        self.field = field
        self.goal = np.asarray(goal, dtype=float)
        self.tolerance = float(tolerance)
        self.margin = float(margin)
        self.rng = np.random.default_rng(seed)
        self._planner = get_planner(self.options.planner)
        self._kernel = Kernel.pack(robot, self.standing, field, self.goal)
        self._units = joint_units(robot)
        #: The stage's highest s [mm] whose shaft clears the standing obstacles.
        self._shaft_top = shaft_limit(robot, self.standing, self.margin)
        self._path: TimedPath | None = None
        self._history: deque[tuple[float, NDArray]] = deque(
            maxlen=max(2, int(HISTORY * self.options.rate))
        )
        self._next_replan = -math.inf
        #: Replans whose planner returned a "reached" path that its own check refused.
        self.planner_faults = 0

    @classmethod
    def from_scenario(
        cls, scenario: Scenario, options: ReplannerOptions | None = None, seed: int = 0
    ) -> Replanner:
        """The replanner of a scenario with moving obstacles."""
        return cls(scenario.robot, scenario.scene, scenario.field, scenario.goal.position,
                   scenario.goal.tolerance, None, options, seed,
                   scenario.safety.margin)  # fmt: skip

    def warm(self, q: ArrayLike) -> None:
        """Load the compiled code and the planner once (a plan from q (2N,) among the
        standing obstacles, discarded), so that no cycle's time includes it."""
        q = np.asarray(q, dtype=float)
        space = SpaceTime.predicted(self.robot, self.standing, self._radii,
                                    np.zeros((len(self._radii), 3)), np.zeros(len(self._radii)),
                                    np.zeros((len(self._radii), 3)))  # fmt: skip
        space.first_unsafe(np.array([0.0, 1.0]), np.stack([q, q]))
        self._kernel.disk_centers(np.ascontiguousarray(q))
        problem = Problem(self.robot, self.standing, self.field, q, self.goal, self.tolerance)
        if problem.check() is not None:
            return
        if self._planner.warm is not None:
            self._planner.warm(problem)
        self._planner.plan(problem, self._planner.make_options({"time_limit": 1.0}),
                           np.random.default_rng(0))  # fmt: skip

    def prediction_margin(self, velocities: NDArray) -> float:
        """Clearance [mm] kept for the prediction's error (see :class:`ReplannerOptions`)."""
        if self.options.prediction_margin is not None:
            return self.options.prediction_margin
        speed = float(np.linalg.norm(velocities, axis=1).max()) if len(velocities) else 0.0
        return 1.0 + 2.0 * speed / self.options.rate

    def update(
        self, t: float, q: ArrayLike, observed: Observed, budget: float | None = None
    ) -> Command:
        """The motion to run from time t [s] at configuration q (2N,) [rad], given the latest
        observations of the moving obstacles; ``budget`` [s] overrides the cycle's wall-time
        budget (e.g. :attr:`ReplannerOptions.first_budget` for the first plan, before the
        robot moves)."""
        started = time.perf_counter()
        q = np.asarray(q, dtype=float)
        centers, seen, velocities = (np.asarray(a, dtype=float) for a in observed)
        centers, velocities = centers.reshape(-1, 3), velocities.reshape(-1, 3)
        seen = seen.reshape(-1)
        self._history.append((t, q.copy()))
        grow = self.prediction_margin(velocities)
        space = SpaceTime.predicted(self.robot, self.standing, self._radii, centers, seen,
                                    velocities, self.margin, grow)  # fmt: skip
        horizon = t + self.options.horizon
        best: tuple[float, Command] | None = None

        def certified(path: TimedPath, action: Action, reason: str = "") -> Command | None:
            nonlocal best
            until = self._window_end(path, horizon)
            window = path.between(t, until)
            index, when = space.first_unsafe(window.times, window.angles)
            if index < 0 and not self._shaft_clear(window, centers, seen, velocities, grow):
                index, when = 0, t  # the shaft, not the segments: unsafe from the start
            command = Command(path, action, until if index < 0 else when,
                              action is not Action.KEEP, reason)  # fmt: skip
            if index < 0:
                return command
            if best is None or when > best[0]:
                best = (when, command)
            return None

        current = None
        if self._path is not None:
            current = self._path.between(t, max(t, self._path.end))
            current = TimedPath(current.times, np.concatenate([[q], current.angles[1:]]))
        arrives = current is not None and self._at_goal(current.final)
        if current is not None and arrives and self.options.reuse:
            for wait in (0.0, *self.options.waits):
                action = Action.WAIT if wait else Action.KEEP
                found = certified(current.delayed(wait), action)
                if found is not None:
                    return self._commit(found)
        budget_end = started + (self.options.cycle_budget if budget is None else budget)
        if t >= self._next_replan or current is None or not (self.options.reuse and arrives):
            fresh = self._replan(t, q, centers, seen, velocities, grow, budget_end)
            if fresh is not None:
                for wait in (0.0, *self.options.waits):
                    replanned = certified(fresh.delayed(wait), Action.REPLAN)
                    if replanned is not None:
                        return self._commit(replanned)
            self._next_replan = t + self.options.backoff
        if current is not None and not (self.options.reuse and arrives):
            # the motion committed last cycle stays certified until its horizon: the safety
            # net of a stop (waiting for a way to the goal) and of replanning from scratch
            kept = certified(current, Action.KEEP)
            if kept is not None:
                return self._commit(kept)
        stops = [(TimedPath.hold(q, t, horizon), Action.HOLD)]
        stops += [(path, Action.RETREAT) for back in self.options.retreats
                  if (path := self._retreat(t, q, back)) is not None]  # fmt: skip
        for path, action in stops:
            found = certified(path, action, f"{action.value}: no motion towards the goal is "
                              "certified")  # fmt: skip
            if found is not None:
                return self._commit(found)
        assert best is not None
        command = best[1]
        reason = (f"{command.action.value}: safe only until t = {command.safe_until:.3f} s "
                  "(the safest motion found)")  # fmt: skip
        return self._commit(Command(command.path, command.action, command.safe_until,
                                    command.action is not Action.KEEP, reason))  # fmt: skip

    def _shaft_clear(self, window: TimedPath, centers: NDArray, seen: NDArray,
                     velocities: NDArray, grow: float) -> bool:  # fmt: skip
        """True when the stage's shaft stays clear over the window: below the standing
        obstacles' limit, and the axis from (0, 0, min) up to the window's highest s apart
        from every moving obstacle's predicted track over the window by more than its radius
        + d + margin + ``grow`` (segment to segment: the shaft only grows with s, so the
        column up to the highest s holds it at every instant)."""
        robot = self.robot
        if robot.insertion is None:
            return True
        top = float(window.angles[:, 0].max())
        if top > self._shaft_top:
            return False
        bottom = np.array([0.0, 0.0, robot.insertion[0]])
        column = np.array([0.0, 0.0, top])
        for j, i in enumerate(self.moving_ids):
            a = centers[j] + velocities[j] * (window.start - seen[j])
            b = centers[j] + velocities[j] * (window.end - seen[j])
            keep = self.scene.obstacles[i].radius + robot.body_radius + self.margin + grow
            if segment_distance(bottom, column, a, b) <= keep:
                return False
        return True

    def _commit(self, command: Command) -> Command:
        if command.action is not Action.KEEP:
            self._path = command.path
        return command

    def _window_end(self, path: TimedPath, horizon: float) -> float:
        """Where a path's check ends: the horizon, or its end if it ends at the goal (the
        run is over then)."""
        if path.end < horizon and self._at_goal(path.final):
            return max(path.end, path.start)
        return horizon

    def _at_goal(self, q: NDArray) -> bool:
        """True when the tip of q (2N,) is within the goal's tolerance."""
        tip = self._kernel.disk_centers(np.ascontiguousarray(q))[-1]
        return float(np.linalg.norm(tip - self.goal)) <= self.tolerance

    def _replan(self, t, q, centers, seen, velocities, grow, budget_end):
        """A path from q to the goal around the obstacles' predicted sweep, timed from t;
        None when the planner finds none within the budget."""
        for sweep in (self.options.sweep, 0.0):
            scene = self._sweep_scene(t, centers, seen, velocities, sweep)
            problem = Problem(self.robot, scene, self.field, q, self.goal, self.tolerance,
                              margin=self.margin + grow)  # fmt: skip
            if problem.check() is not None:
                continue
            left = budget_end - time.perf_counter()
            if left <= 0:
                return None
            options = self._planner.make_options({"time_limit": left})
            try:
                result = self._planner.plan(problem, options, self.rng)
            except AssertionError:
                # the planner's own result check (problem.finish) refused its path: a planner
                # fault, counted; the loop goes on with the motions it can certify
                self.planner_faults += 1
                return None
            if result.reached:
                return TimedPath.through(result.waypoints, t, self.options.joint_speed, self._units)
            return None
        return None

    def _sweep_scene(self, t, centers, seen, velocities, sweep):
        """The standing obstacles and each moving one repeated along its predicted line over
        [t, t + sweep], spheres grown so that their union covers the swept volume."""
        obstacles = list(self.standing.obstacles)
        for j, i in enumerate(self.moving_ids):
            radius = self.scene.obstacles[i].radius
            v = velocities[j]
            travel = float(np.linalg.norm(v)) * sweep
            count = max(1, math.ceil(travel / SWEEP_SPACING))
            grow = 0.5 * travel / count if travel > 0 else 0.0
            for s in np.linspace(0.0, sweep, count + 1) if travel > 0 else (0.0,):
                c = centers[j] + v * (t + s - seen[j])
                obstacles.append(Obstacle(tuple(c), radius + grow))
        return Scene(obstacles, self.standing.shapes)

    def _retreat(self, t: float, q: NDArray, back: float) -> TimedPath | None:
        """Back along the executed motion for ``back`` seconds of it, then hold."""
        states = [s for s in reversed(self._history) if s[0] >= t - back]
        if len(states) < 2:
            return None
        path = np.stack([q] + [s[1] for s in states[1:]])
        return TimedPath.through(path, t, self.options.joint_speed, self._units)
