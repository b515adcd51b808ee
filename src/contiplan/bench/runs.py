"""Benchmarks: every planner on every scenario and seed, verified, summarised, compared.

A run is what a user gets from ``contiplan plan``: planning, smoothing and verification, and it
counts as reached only when a verified trajectory comes out. It is a pure function of (scenario,
planner, seed): :func:`run_one` takes JSON-able input and returns a JSON-able record, so runs can go
to local worker processes or to a Dask cluster and come back identical (timing fields aside). A
run's figures and verdict are the pipeline's report (:mod:`contiplan.planning.report`): every
reached path was certified by the motion check and its tip error checked once, when the planner
returned it; on request a reached plan is re-checked densely and independently by
:mod:`contiplan.planning.dense_check`, and a reached plan that fails that is a *wrong answer*.
"""

from __future__ import annotations

import os
import statistics
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any

import numpy as np

from contiplan.bench.deploy_suites import DEPLOY_SUITES, deploy_suite
from contiplan.bench.narrow_suites import NARROW_SUITES, narrow_suite
from contiplan.bench.suites import BUILTIN_SUITES, builtin_suite, read_jsonl
from contiplan.bench.workers import stop_now, worker_setup
from contiplan.errors import ContiplanError, InputError, ScenarioNotFound
from contiplan.io.records import TIMING_FIELDS
from contiplan.io.scenario import Scenario
from contiplan.io.scenario_files import load_scenario, scenario_from_dict, scenario_to_dict
from contiplan.pipeline import plan_scenario
from contiplan.planning import dense_check as audit
from contiplan.planning.planners import get_planner
from contiplan.planning.report import run_fields

#: A run's figures of the paths, given for reached runs only (the delivered trajectory's
#: tip path as ``tip_path_mm``, the raw path's as ``raw_tip_path_mm``).
REACHED_ONLY = ("tip_path_mm", "raw_tip_path_mm", "joint_path_rad", "trajectory_min_clearance_mm")


@dataclass(frozen=True)
class Task:
    """One run to do: a scenario (as its dict), a planner name and a seed; ``dense_check``
    adds the independent dense re-check of :mod:`contiplan.planning.dense_check`."""

    scenario: dict[str, Any]
    planner: str
    seed: int
    dense_check: bool = False


def load_suite(name: str | os.PathLike) -> list[Scenario]:
    """A suite: a built-in suite's name, a JSON-lines file, or a single scenario (file or
    built-in scenario name) as a suite of one."""
    text = str(name)
    if text in BUILTIN_SUITES:
        return builtin_suite(text)
    if text in DEPLOY_SUITES:
        return deploy_suite(text)
    if text in NARROW_SUITES:
        return narrow_suite(text)
    if text.endswith(".jsonl"):
        if not os.path.isfile(text):
            raise InputError("SUITE", text, "no such file")
        scenarios = read_jsonl(text)
        if not scenarios:
            raise InputError("SUITE", text, "holds no scenario")
        return scenarios
    try:
        return [load_scenario(text)]
    except ScenarioNotFound:
        valid = ", ".join([*BUILTIN_SUITES, *DEPLOY_SUITES, *NARROW_SUITES])
        raise InputError(
            "SUITE", text, f"not a suite file (.jsonl), scenario or built-in suite ({valid})"
        ) from None


def tasks(
    scenarios: Sequence[Scenario], planners: Sequence[str], seeds: int, dense_check: bool = False
) -> list[Task]:
    """Every scenario x planner x seed; seeds are 0..seeds-1."""
    for planner in planners:
        get_planner(planner)  # fail on a bad name before any work
    return [
        Task(scenario_to_dict(s), planner, seed, dense_check)
        for s in scenarios
        for planner in planners
        for seed in range(seeds)
    ]


def run_one(task: Task) -> dict[str, Any]:
    """Plan, smooth and verify one task as ``contiplan plan`` does; a JSON-able record (an entry of
    ``bench --json``'s ``runs``). Reached means the user gets a verified trajectory to the goal; the
    planner's own verdict is ``planner_reached``.

    ``verified`` is the pipeline's verification of a reached run (its waypoint path certified
    by the motion check, its tip within the tolerance) and, with ``dense_check``, the path and
    the trajectory sampled densely by :mod:`contiplan.planning.dense_check`, apart from the
    pipeline. A reached run that fails any of these is a *wrong answer*.
    """
    scenario = scenario_from_dict(task.scenario, source=task.scenario.get("name", "<suite>"))
    try:
        outcome = plan_scenario(scenario, task.planner, task.seed)
    except ContiplanError as exc:  # e.g. an optional back-end that is not installed
        return _record(scenario, task, status="failed", reason=str(exc), error=True)
    problem, result, report = outcome.problem, outcome.result, outcome.report
    fields = run_fields(report)
    extras: dict[str, Any] = {}
    if outcome.reached:
        # the pipeline's verification: the raw path certified, its tip within the tolerance
        verified = report.verification.path_certified and report.verification.goal_reached
        if task.dense_check:
            robot, scene = problem.robot, problem.scene
            extras["dense_path_clearance_mm"] = audit.path_clearance(robot, scene,
                                                                     result.waypoints)  # fmt: skip
            extras["dense_trajectory_clearance_mm"] = audit.trajectory_clearance(
                robot, scene, outcome.trajectory
            )
            lowest = min(extras["dense_path_clearance_mm"],
                         extras["dense_trajectory_clearance_mm"])  # fmt: skip
            verified = verified and lowest > problem.margin
        extras.update({k: fields[k] for k in REACHED_ONLY}, verified=verified,
                      wrong_answer=not verified)  # fmt: skip
    if report.shape_deviation is not None:  # how far the body strays from the tip's trace
        extras.update(shape_deviation_mm=fields["shape_deviation_mm"],
                      robot_length_mm=problem.robot.total_length)  # fmt: skip
    return _record(
        scenario,
        task,
        status=report.status,
        reason=report.reason,
        outcome=str(result.status),
        planner_reached=result.reached,
        planning_time_s=result.planning_time_s,
        smoothing_time_s=outcome.smoothing_time_s,
        total_time_s=outcome.total_time_s,
        iterations=result.iterations,
        tip_error_mm=fields["tip_error_mm"],
        min_clearance_mm=fields["min_clearance_mm"],
        waypoints=result.waypoints.tolist(),
        **extras,
    )


def _record(scenario: Scenario, task: Task, **fields: Any) -> dict[str, Any]:
    base = {
        "scenario": scenario.name,
        "planner": task.planner,
        "seed": task.seed,
        "status": "failed",
        "reason": "",
        "outcome": "",
        "planner_reached": False,
        "planning_time_s": None,
        "smoothing_time_s": None,
        "total_time_s": None,
        "iterations": 0,
        "tip_error_mm": None,
        "min_clearance_mm": None,
        "tip_path_mm": None,
        "raw_tip_path_mm": None,
        "trajectory_min_clearance_mm": None,
        "joint_path_rad": None,
        "verified": None,
        "wrong_answer": False,
        "error": False,
        "waypoints": [],
    }
    return base | fields


def run_tasks(
    work: Sequence[Task],
    workers: int = 1,
    scheduler: str | None = None,
    progress: Callable[[int], None] | None = None,
) -> list[dict[str, Any]]:
    """Run every task; records come back in the order of ``work``.

    Args:
        work: the tasks.
        workers: local worker processes (1: in this process).
        scheduler: address of a Dask scheduler (``tcp://host:8786``) or a
            ``distributed.LocalCluster``/``Client`` object; overrides ``workers``.
        progress: called with the number of runs finished so far.
    """
    if scheduler is not None:
        return _run_dask(work, scheduler, progress)
    if workers <= 1:
        out = []
        for task in work:
            out.append(run_one(task))
            if progress:
                progress(len(out))
        return out
    results: list[dict[str, Any] | None] = [None] * len(work)
    pool = ProcessPoolExecutor(max_workers=workers, initializer=worker_setup,
                               initargs=(os.getpid(),))  # fmt: skip
    try:
        futures = {pool.submit(run_one, task): i for i, task in enumerate(work)}
        for done, future in enumerate(as_completed(futures), 1):
            results[futures[future]] = future.result()
            if progress:
                progress(done)
    except BaseException:
        stop_now(pool)
        raise
    pool.shutdown()
    return [r for r in results if r is not None]


def _run_dask(work: Sequence[Task], scheduler: Any,
              progress: Callable[[int], None] | None) -> list[dict[str, Any]]:  # fmt: skip
    try:
        from distributed import Client
        from distributed import as_completed as dask_completed
    except ImportError:
        raise InputError(
            "--scheduler", str(scheduler),
            "needs the optional 'distributed' package: pip install 'contiplan[distributed]'",
        ) from None  # fmt: skip
    own = isinstance(scheduler, str)
    try:
        client = Client(scheduler, timeout=5) if own else scheduler
    except (OSError, TimeoutError, ValueError) as exc:
        raise InputError("--scheduler", str(scheduler), f"cannot connect ({exc})") from None
    try:
        futures = client.map(run_one, list(work), pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        results: list[dict[str, Any] | None] = [None] * len(work)
        for done, future in enumerate(dask_completed(futures), 1):
            results[index[future.key]] = future.result()
            if progress:
                progress(done)
        return [r for r in results if r is not None]
    finally:
        if own:
            client.close()


def summarise(runs: Sequence[Mapping[str, Any]], planners: Sequence[str]) -> dict[str, dict]:
    """Per planner: ``bench --json``'s summary fields, plus ratios against the first planner.

    Success and the times are those of the whole pipeline (``total_time_s``:
    planning, smoothing, verification; a peer's IK and simplification are in its planning
    time); the planner's own figures are extra columns. ``median_tip_path_mm`` is the tip's
    path along the trajectory the user gets; ``median_raw_tip_path_mm`` along the planner's
    waypoints.
    """
    out: dict[str, dict] = {}
    for planner in planners:
        mine = [r for r in runs if r["planner"] == planner]
        reached = [r for r in mine if r["status"] == "reached" and not r["wrong_answer"]]
        totals = [r["total_time_s"] for r in mine if r["total_time_s"] is not None]
        planning = [r["planning_time_s"] for r in mine if r["planning_time_s"] is not None]
        out[planner] = {
            "success_rate": len(reached) / len(mine) if mine else 0.0,
            "median_time_s": _median(totals),
            "p90_time_s": _percentile(totals, 90),
            "median_tip_path_mm": _median([r["tip_path_mm"] for r in reached]),
            "median_joint_path_rad": _median([r["joint_path_rad"] for r in reached]),
            "min_clearance_mm": min((r["min_clearance_mm"] for r in reached), default=None),
            "wrong_answers": sum(bool(r["wrong_answer"]) for r in mine),
            "runs": len(mine),
            # extras
            "reached": len(reached),
            "errors": sum(bool(r["error"]) for r in mine),
            "planner_success_rate": sum(bool(r["planner_reached"]) for r in mine) / len(mine)
            if mine
            else 0.0,
            "lost_after_planning": sum(
                bool(r["planner_reached"]) and r["status"] != "reached" for r in mine
            ),
            "median_planning_time_s": _median(planning),
            "p90_planning_time_s": _percentile(planning, 90),
            "median_smoothing_time_s": _median([r["smoothing_time_s"] for r in mine]),
            "median_raw_tip_path_mm": _median([r["raw_tip_path_mm"] for r in reached]),
            "median_time_reached_s": _median([r["total_time_s"] for r in reached]),
        }
        dense = [r for r in mine if "dense_trajectory_clearance_mm" in r]
        if dense:
            lowest = [min(r["dense_path_clearance_mm"], r["dense_trajectory_clearance_mm"])
                      for r in dense]  # fmt: skip
            out[planner]["dense_min_clearance_mm"] = min(lowest)
            # returned motions the dense re-check finds touching an obstacle (a tube's wall)
            out[planner]["dense_violations"] = sum(c <= 0 for c in lowest)
        out[planner].update(_deviations(reached))
    if not planners:
        return out
    first = out[planners[0]]
    for stats in out.values():
        stats["ratios_to_first"] = {
            key: _ratio(stats[key], first[key])
            for key in ("median_time_s", "p90_time_s", "median_tip_path_mm",
                        "median_joint_path_rad", "success_rate", "median_planning_time_s")
        }  # fmt: skip
    return out


def _deviations(reached: Sequence[Mapping[str, Any]]) -> dict[str, float]:
    """Shape deviation over the reached runs of robots on a stage: the mean of
    their means and the largest maximum, in mm and in % of each robot's length."""
    staged = [r for r in reached if "shape_deviation_mm" in r]
    if not staged:
        return {}
    means = [r["shape_deviation_mm"]["mean"] for r in staged]
    highs = [r["shape_deviation_mm"]["max"] for r in staged]
    lengths = [r["robot_length_mm"] for r in staged]
    return {
        "mean_shape_deviation_mm": statistics.fmean(means),
        "max_shape_deviation_mm": max(highs),
        "mean_shape_deviation_pct": statistics.fmean(
            100 * m / n for m, n in zip(means, lengths, strict=True)
        ),
        "max_shape_deviation_pct": max(100 * h / n for h, n in zip(highs, lengths, strict=True)),
    }


def bench_record(runs: Sequence[Mapping[str, Any]], planners: Sequence[str],
                 suite: str, seeds: int) -> dict[str, Any]:  # fmt: skip
    """The JSON object of ``contiplan bench --json``."""
    return {
        "suite": suite,
        "seeds": seeds,
        "planners": summarise(runs, planners),
        "runs": [dict(r) for r in runs],
    }


def without_timing(runs: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Run records with the timing fields removed (for comparing identical runs)."""
    return [{k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in runs]


def _median(values: Sequence[float | None]) -> float | None:
    clean = [v for v in values if v is not None]
    return statistics.median(clean) if clean else None


def _percentile(values: Sequence[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


def _ratio(a: float | None, b: float | None) -> float | None:
    if a is None or b is None or b == 0:
        return None
    return a / b
