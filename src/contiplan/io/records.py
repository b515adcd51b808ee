"""Records of results as JSON: plan and tracking records, reading saved plans, and JSON
conversion. A leaf module: it needs the scenario schema and timed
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
import orjson

from contiplan.errors import InputError
from contiplan.io.scenario import Scenario
from contiplan.io.scenario_files import scenario_from_dict, scenario_to_dict
from contiplan.planning.report import plan_fields
from contiplan.planning.trajectory import Trajectory, rebuild, sample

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
    """``value`` as one line of compact JSON (no spaces), non-finite numbers as ``null``:
    the document ``json.dumps(jsonable(value), allow_nan=False)`` holds, each float written
    as its shortest round-trip form.

    orjson writes it (a plan record's 70 kB in 0.3 ms where Python's encoder takes 3 ms),
    numpy arrays and scalars through ``default``; a value orjson refuses (an integer beyond
    64 bits, a mapping with other keys than strings) takes the walk of :func:`jsonable`.
    """
    try:
        return orjson.dumps(value, default=_plain).decode()
    except TypeError:  # orjson.JSONEncodeError is a TypeError
        return json.dumps(jsonable(value), allow_nan=False, separators=(",", ":"))


def _plain(value: Any) -> Any:
    """What orjson cannot write itself: numpy arrays and scalars, other mappings."""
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
    """The JSON object of ``contiplan plan --json``, with extra keys: the plan's report
    (:func:`contiplan.planning.report.plan_fields`), the raw path, the delivered trajectory
    sampled at ``samples`` times and exactly (its spline), and how it was planned."""
    result, problem, trajectory = outcome.result, outcome.problem, outcome.trajectory
    report = plan_fields(outcome.report)
    return {
        "status": report.pop("status"),
        "reason": report.pop("reason"),
        "planner": outcome.planner,
        "seed": outcome.seed,
        "iterations": result.iterations,
        "planning_time_s": result.planning_time_s,
        "tip_error_mm": report.pop("tip_error_mm"),
        "min_clearance_mm": report.pop("min_clearance_mm"),
        "margin_mm": report.pop("margin_mm"),
        "margin_source": outcome.margin.source,
        "margin_basis": outcome.margin.basis,
        "waypoints": result.waypoints.tolist(),
        "trajectory": sample(problem.robot, trajectory, samples),
        # extras
        "outcome": str(result.status),
        "smoothing_time_s": outcome.smoothing_time_s,
        "total_time_s": outcome.total_time_s,
        "scenario": scenario_to_dict(outcome.scenario),
        "options": dataclasses.asdict(outcome.options),
        **report,  # the raw path's and the delivered trajectory's figures, its verification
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
