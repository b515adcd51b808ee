"""Scenario in, verified results out: the steps every front end (CLI, demo, bench) shares.

``plan_scenario`` turns a scenario into a problem, plans with the chosen planner and seed,
and smooths the path into a verified trajectory; ``track_scenario`` then follows the
scenario's line with the tip. ``plan_record`` and ``track_record`` are their JSON (SPEC §10).
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from contiplan.errors import InputError
from contiplan.planners import get_planner
from contiplan.problem import PlanResult, Problem
from contiplan.robot import tip
from contiplan.scenario import Scenario, scenario_from_dict, scenario_to_dict
from contiplan.trajectory import (
    TrackingResult,
    Trajectory,
    rebuild,
    sample,
    smooth_verified,
    track,
)

DEFAULT_PLANNER = "bas-apf"
#: Fields of a plan record that measure time and so differ between identical runs.
TIMING_FIELDS = ("planning_time_s", "smoothing_time_s", "total_time_s")
#: Samples of the smoothed trajectory in the plan record.
TRAJECTORY_SAMPLES = 201
#: Joint speed limit [rad/s] of the smoothed trajectory.
MAX_JOINT_SPEED = 0.2
#: The posture weight [1/rad^2] of BAS-APF while tracking (see BasApfOptions).
TRACKING_POSTURE_WEIGHT = 1.0


@dataclass(frozen=True)
class PlanOutcome:
    """A plan and what was made of it.

    Attributes:
        scenario: the scenario planned.
        problem: the problem the planner saw.
        planner: the planner's name; seed: the seed of its generator.
        options: the planner's options (a frozen dataclass).
        result: the planner's result.
        trajectory: the smoothed, verified trajectory along the result's waypoints.
        trajectory_clear: True when the trajectory was verified collision-free.
        smoothing_time_s: wall time [s] of the shortcut, the smoothing and the trajectory's
            verification (after ``result.planning_time_s``).
    """

    scenario: Scenario
    problem: Problem
    planner: str
    seed: int
    options: Any
    result: PlanResult
    trajectory: Trajectory
    trajectory_clear: bool
    smoothing_time_s: float = 0.0

    @property
    def reached(self) -> bool:
        """True when the user gets a verified trajectory to the goal."""
        return self.result.reached and self.trajectory_clear

    @property
    def total_time_s(self) -> float:
        """Planning, smoothing and verification together [s]."""
        return self.result.planning_time_s + self.smoothing_time_s


def plan_scenario(
    scenario: Scenario,
    planner: str | None = None,
    seed: int | None = None,
    overrides: Mapping[str, Any] | None = None,
    margin: float | None = None,
) -> PlanOutcome:
    """Plan a scenario. Precedence: arguments > the scenario's ``[planner]`` table > defaults.

    Args:
        scenario: the scenario.
        planner: planner name; default the table's ``name``, else ``bas-apf``.
        seed: seed of the planner's ``numpy.random.Generator``; default the table's, else 0.
        overrides: planner options that win over the table's.
        margin: safety margin [mm] (SPEC §11); default the scenario's ``[safety]`` margin.

    The table's options are those of the table's planner: they apply only when that is the
    planner used (``--planner`` naming another one does not inherit them).
    """
    table = dict(scenario.planner)
    table_name = table.pop("name", None) or DEFAULT_PLANNER
    name = planner or table_name
    table_seed = table.pop("seed", 0)
    if name != table_name:
        table = {}
    seed = table_seed if seed is None else seed
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError("seed", seed, "must be a whole number >= 0")
    spec = get_planner(name)
    options = spec.make_options(table, overrides or {})
    problem = Problem.from_scenario(scenario, margin=margin)
    result = spec.plan(problem, options, np.random.default_rng(seed))
    started = time.perf_counter()
    trajectory, clear = smooth_verified(problem, result.waypoints, max_speed=MAX_JOINT_SPEED)
    smoothing = time.perf_counter() - started
    return PlanOutcome(scenario, problem, name, seed, options, result, trajectory, clear,
                       smoothing)  # fmt: skip


def track_scenario(outcome: PlanOutcome, bound: float = 0.2) -> TrackingResult | None:
    """Follow the scenario's tracking line from the end of a reached plan (paper eq. 21).

    None when the scenario has no ``[tracking]`` table. Each reference point is reached by
    BAS-APF from the previous configuration, with a posture term that spends the redundancy
    close to where the robot is, and a generator seeded from the plan's seed.
    """
    tracking = outcome.scenario.tracking
    if tracking is None:
        return None
    spec = get_planner("bas-apf")
    # each step stays close to the last configuration: the posture term, escapes towards
    # virtual goals rather than a tree search to some other solution of the IK
    options = spec.make_options({"posture_weight": TRACKING_POSTURE_WEIGHT, "fallback": False,
                                 "max_escapes": 100, "patience": 200})  # fmt: skip
    rng = np.random.default_rng([outcome.seed, 1])
    return track(
        outcome.problem,
        outcome.result.waypoints[-1],
        tracking.direction,
        tracking.step,
        tracking.steps,
        tracking.step_time,
        solve=lambda sub: spec.plan(sub, options, rng),
        bound=bound,
    )


def plan_record(outcome: PlanOutcome, samples: int = TRAJECTORY_SAMPLES) -> dict[str, Any]:
    """The JSON object of ``contiplan plan --json`` (SPEC §10), with extra keys."""
    result, problem = outcome.result, outcome.problem
    reached = outcome.reached
    reason = result.reason
    if result.reached and not outcome.trajectory_clear:
        reason = "the smoothed trajectory could not be verified collision-free"
    trajectory = outcome.trajectory
    return {
        "status": "reached" if reached else "failed",
        "reason": reason,
        "planner": outcome.planner,
        "seed": outcome.seed,
        "iterations": result.iterations,
        "planning_time_s": result.planning_time_s,
        "tip_error_mm": result.tip_error_mm,
        "min_clearance_mm": result.min_clearance_mm,
        "margin_mm": problem.margin,
        "waypoints": result.waypoints.tolist(),
        "trajectory": sample(problem, trajectory, samples),
        # extras
        "outcome": str(result.status),
        "smoothing_time_s": outcome.smoothing_time_s,
        "total_time_s": outcome.total_time_s,
        "scenario": scenario_to_dict(outcome.scenario),
        "options": dataclasses.asdict(outcome.options),
        "tip_path_mm": tip_path_length(problem, result.waypoints),
        "trajectory_tip_path_mm": trajectory_tip_path(problem, trajectory),
        "joint_path_rad": joint_path_length(result.waypoints),
        "resolution_mm": problem.resolution,
        "collision": problem.robot.collision,
        "spline": {
            "method": trajectory.method,
            "knots": trajectory.knots.tolist(),
            "points": trajectory.points.tolist(),
            "duration_s": trajectory.duration,
        },
        "history": {k: v.tolist() for k, v in result.history.items()},
    }


def track_record(outcome: PlanOutcome, tracked: TrackingResult | None) -> dict[str, Any]:
    """The JSON object of ``contiplan track --json`` (SPEC §10), with extra keys."""
    approach = plan_record(outcome)
    base = {
        "approach": {k: approach[k] for k in ("status", "reason", "planner", "seed",
                                              "iterations", "planning_time_s",
                                              "tip_error_mm", "min_clearance_mm")},
    }  # fmt: skip
    if tracked is None:
        return {"status": "failed", "reason": "the goal was not reached", **base}
    traj = tracked.trajectory
    steps = len(tracked.reference_t) - 1
    samples = 10 * max(steps, 1) + 1
    t = np.linspace(0.0, traj.duration, samples)
    sampled = sample(outcome.problem, traj, samples)
    sampled["t"] = t.tolist()
    return {
        "status": "reached" if tracked.reached else "failed",
        "reason": tracked.reason,
        "reference": {"t": tracked.reference_t.tolist(), "points": tracked.reference.tolist()},
        "trajectory": sampled,
        "max_error_mm": tracked.max_error_mm,
        "max_line_error_mm": tracked.max_line_error_mm,
        "bound_mm": tracked.bound_mm,
        **base,
    }


def tip_path_length(problem: Problem, waypoints: NDArray[np.float64], step: float = 0.01) -> float:
    """Length [mm] of the tip's path along the straight joint-space edges of a path (n, 2N).

    Each edge is cut so that no joint moves more than ``step`` [rad] between samples.
    """
    path = np.atleast_2d(waypoints)
    if len(path) < 2:
        return 0.0
    pieces = []
    for a, b in zip(path[:-1], path[1:], strict=True):
        count = max(1, int(np.ceil(np.abs(b - a).max() / step)))
        pieces.append(a + np.linspace(0.0, 1.0, count + 1)[:-1, None] * (b - a))
    pieces.append(path[-1:])
    tips = tip(problem.robot, np.concatenate(pieces))
    return float(np.linalg.norm(np.diff(tips, axis=0), axis=1).sum())


def trajectory_tip_path(problem: Problem, trajectory: Trajectory, step: float = 0.01) -> float:
    """Length [mm] of the tip's path along a timed trajectory, sampled so that no joint
    moves more than about ``step`` [rad] between samples."""
    speed = float(np.abs(trajectory.velocity(trajectory.times(200))).max())
    samples = int(np.clip(np.ceil(speed * trajectory.duration / step), 2, 20_000))
    tips = tip(problem.robot, trajectory.angles(trajectory.times(samples + 1)))
    return float(np.linalg.norm(np.diff(tips, axis=0), axis=1).sum())


def joint_path_length(waypoints: NDArray[np.float64]) -> float:
    """Euclidean length [rad] of a joint-space path (n, 2N)."""
    path = np.atleast_2d(waypoints)
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())


def trajectory_of(record: Mapping[str, Any]) -> Trajectory:
    """The exact trajectory of a plan record (its ``spline`` entry)."""
    spline = record.get("spline")
    if not isinstance(spline, Mapping):
        raise InputError("spline", None, "the plan has no smoothed trajectory")
    return rebuild(spline["knots"], spline["points"], spline["method"])


def read_plan(path: str | os.PathLike) -> tuple[Scenario, dict[str, Any], Trajectory]:
    """(scenario, record, trajectory) of a plan saved by ``contiplan plan --json``."""
    try:
        with open(path, encoding="utf-8") as handle:
            record = json.load(handle)
    except OSError as exc:
        raise InputError("plan", str(path), f"cannot be read ({exc.strerror})") from None
    except json.JSONDecodeError as exc:
        raise InputError("plan", str(path), f"is not JSON (line {exc.lineno}: {exc.msg})") from None
    if not isinstance(record, dict) or "scenario" not in record:
        raise InputError("plan", str(path), "is not a contiplan plan (no 'scenario' key)")
    scenario = scenario_from_dict(record["scenario"], source=str(path))
    return scenario, record, trajectory_of(record)
