"""Records of results as JSON: plan and tracking records, reading saved plans,
path lengths, and JSON conversion. A leaf module: it needs the scenario schema and timed
trajectories, never a planner, the compiled kernels or the command line.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from contiplan.errors import InputError
from contiplan.io.scenario import Scenario
from contiplan.io.scenario_files import scenario_from_dict, scenario_to_dict
from contiplan.planning.dense_check import dense_path
from contiplan.planning.shape_deviation import path_deviation, trajectory_deviation
from contiplan.planning.trajectory import Trajectory, joint_units, rebuild, sample
from contiplan.robot.kinematics import Robot, tip

if TYPE_CHECKING:
    from contiplan.pipeline import PlanOutcome
    from contiplan.planning.smoothing import TrackingResult

#: Fields of a plan record that measure time and so differ between identical runs.
TIMING_FIELDS = ("planning_time_s", "smoothing_time_s", "total_time_s")
#: Samples of the smoothed trajectory in the plan record.
TRAJECTORY_SAMPLES = 201


def jsonable(value: Any) -> Any:
    """``value`` with numpy arrays and scalars as plain lists and numbers, +-inf and NaN as None.

    JSON has no infinity or NaN; ``null`` is what other tools can read (a scene without
    obstacles has clearance ``null``).
    """
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        v = float(value)
        return v if math.isfinite(v) else None
    return value


def dumps(value: Any) -> str:
    """``value`` as one line of JSON: exactly ``json.dumps(jsonable(value), allow_nan=False)``.

    Records are mostly plain lists of finite floats, which the C encoder writes directly
    (numpy arrays and scalars through ``default``); only a value with a non-finite number
    takes the slower walk of :func:`jsonable` (a plan record's 70 kB: 3 ms instead of 12).
    Mapping keys are expected to be strings, as they are in every record.
    """
    try:
        return json.dumps(value, allow_nan=False, default=_plain)
    except (ValueError, TypeError):
        return json.dumps(jsonable(value), allow_nan=False)


def _plain(value: Any) -> Any:
    """What the JSON encoder cannot write itself: numpy arrays and scalars, other mappings."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Mapping):
        return dict(value)
    raise TypeError(f"{type(value).__name__} is not JSON")


def record_json(record: Mapping[str, Any]) -> str:
    """The record as ``contiplan plan --json`` / ``track --json`` print it (one line, + newline).

    Non-finite numbers become ``null``, exactly as the commands write them.
    """
    return dumps(record) + "\n"


def saved(record: Mapping[str, Any]) -> dict[str, Any]:
    """The record as it reads back from its JSON file (what every drawing starts from)."""
    return json.loads(record_json(record))


def plan_record(outcome: PlanOutcome, samples: int = TRAJECTORY_SAMPLES) -> dict[str, Any]:
    """The JSON object of ``contiplan plan --json``, with extra keys."""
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
        "trajectory": sample(problem.robot, trajectory, samples),
        # extras
        "outcome": str(result.status),
        "smoothing_time_s": outcome.smoothing_time_s,
        "total_time_s": outcome.total_time_s,
        "scenario": scenario_to_dict(outcome.scenario),
        "options": dataclasses.asdict(outcome.options),
        "tip_path_mm": tip_path_length(problem.robot, result.waypoints),
        "trajectory_tip_path_mm": trajectory_tip_path(problem.robot, trajectory),
        "joint_path_rad": joint_path_length(result.waypoints, problem.robot),
        # what is delivered: the trajectory, beside the planner's raw path above
        **delivered_fields(outcome),
        "resolution_mm": problem.resolution,
        "collision": problem.robot.collision,
        "spline": {
            "method": trajectory.method,
            "knots": trajectory.knots.tolist(),
            "points": trajectory.points.tolist(),
            "duration_s": trajectory.duration,
        },
        "history": {k: v.tolist() for k, v in result.history.items()},
        **deviation_fields(outcome),
    }


def delivered_fields(outcome: PlanOutcome) -> dict[str, Any]:
    """The plan record's description of the trajectory the user gets (beside the raw path's
    ``waypoints``, ``tip_path_mm``, ``joint_path_rad`` and ``min_clearance_mm``):

    ``raw_waypoints`` (how many the planner returned), ``trajectory_method``
    (``quintic-spline`` or ``quintic-blend``), ``trajectory_knots`` (points it passes
    through at its knot times, after the shortcut), ``trajectory_duration_s``,
    ``trajectory_max_joint_speed_rad_s`` (the speed limit it was timed with),
    ``trajectory_peak_joint_speed_rad_s`` (its fastest joint, measured),
    ``trajectory_joint_path_rad``, ``trajectory_min_clearance_mm`` (sampled; null without
    obstacles) and ``trajectory_verified`` (certified collision-free, and clear of the
    margin).
    """
    trajectory, robot = outcome.trajectory, outcome.problem.robot
    units = joint_units(robot)
    times = trajectory.times(max(200, 40 * len(trajectory.knots)))
    rates = np.abs(trajectory.velocity(times))
    peak = float((rates if units is None else rates / units).max())
    return {
        "raw_waypoints": int(len(outcome.result.waypoints)),
        "trajectory_method": trajectory.method,
        "trajectory_knots": int(len(trajectory.knots)),
        "trajectory_duration_s": float(trajectory.duration),
        "trajectory_max_joint_speed_rad_s": float(outcome.max_joint_speed),
        "trajectory_peak_joint_speed_rad_s": peak,
        "trajectory_joint_path_rad": joint_path_length(trajectory.angles(times), robot),
        "trajectory_min_clearance_mm": outcome.trajectory_min_clearance_mm,
        "trajectory_verified": bool(outcome.trajectory_clear),
    }


def deviation_fields(outcome: PlanOutcome) -> dict[str, Any]:
    """``{"shape_deviation_mm": {mean, max}}`` of a robot on a stage, for the
    plan record and the benchmark's runs: of the trajectory the user gets, or of the
    planner's path when it did not reach the goal; ``{}`` without a stage."""
    robot = outcome.problem.robot
    if not robot.stage:
        return {}
    if outcome.reached:
        found = trajectory_deviation(robot, outcome.trajectory)
    else:
        found = path_deviation(robot, outcome.result.waypoints)
    return {"shape_deviation_mm": found.to_json()}


def track_record(outcome: PlanOutcome, tracked: TrackingResult | None) -> dict[str, Any]:
    """The JSON object of ``contiplan track --json``, with extra keys."""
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
    sampled = sample(outcome.problem.robot, traj, samples)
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


def tip_path_length(robot: Robot, waypoints: NDArray[np.float64], step: float = 0.01) -> float:
    """Length [mm] of the tip's path along the straight joint-space edges of a path (n, dof).

    Each edge is cut so that no joint moves more than ``step`` [rad] between samples (a
    stage's s counted in robot lengths, :func:`contiplan.planning.trajectory.joint_units`).
    """
    path = np.atleast_2d(waypoints)
    if len(path) < 2:
        return 0.0
    tips = tip(robot, dense_path(path, step, joint_units(robot)))
    return float(np.linalg.norm(np.diff(tips, axis=0), axis=1).sum())


def trajectory_tip_path(robot: Robot, trajectory: Trajectory, step: float = 0.01) -> float:
    """Length [mm] of the tip's path along a timed trajectory, sampled so that no joint
    moves more than about ``step`` [rad] between samples."""
    units = joint_units(robot)
    rates = np.abs(trajectory.velocity(trajectory.times(200)))
    speed = float((rates if units is None else rates / units).max())
    samples = int(np.clip(np.ceil(speed * trajectory.duration / step), 2, 20_000))
    tips = tip(robot, trajectory.angles(trajectory.times(samples + 1)))
    return float(np.linalg.norm(np.diff(tips, axis=0), axis=1).sum())


def joint_path_length(waypoints: NDArray[np.float64], robot: Robot | None = None) -> float:
    """Euclidean length [rad] of a joint-space path (n, dof); with a robot on a stage, its
    s counted in robot lengths (:func:`contiplan.planning.trajectory.joint_units`)."""
    path = np.atleast_2d(waypoints)
    units = None if robot is None else joint_units(robot)
    steps = np.diff(path, axis=0) if units is None else np.diff(path, axis=0) / units
    return float(np.linalg.norm(steps, axis=1).sum())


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
