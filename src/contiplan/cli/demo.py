"""The demo (``contiplan demo``): the paper's two scenarios planned with BAS-APF and
traversal APF, the line tracked from the BAS-APF plan, both executed on the physics model,
one scenario report each (:mod:`contiplan.viz.report`) under one folder with a top-level
``index.html``, ``summary.json`` and ``summary.csv``.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from contiplan.bench.workers import stop_now, worker_setup
from contiplan.io import outputs as files
from contiplan.io.records import plan_record, record_json, saved, track_record, trajectory_of
from contiplan.io.scenario import Scenario
from contiplan.io.scenario_files import load_scenario
from contiplan.pipeline import PlanOutcome, plan_scenario, track_scenario
from contiplan.viz.report import (
    FRAMES,
    Progress,
    ScenarioRun,
    quiet,
    section,
    summary_rows,
    write_scenario_files,
)

#: The demo's scenarios and planners (the paper's comparison, Fig. 6 and 9).
DEMO_SCENARIOS = ("paper-single", "paper-double")
DEMO_PLANNERS = ("bas-apf", "apf-traverse")


def run_scenario(
    scenario: Scenario,
    planners: Sequence[str] = DEMO_PLANNERS,
    seed: int = 0,
    track: bool = True,
    progress: Progress = quiet,
) -> ScenarioRun:
    """Plan ``scenario`` with each planner and track its line from the first plan.

    Args:
        scenario: the scenario.
        planners: planner names; the first is the primary (its plan is tracked and animated).
        seed: seed of every planner's generator.
        track: follow the scenario's tracking line when the primary plan reached the goal.
        progress: called with a description as each step starts.
    """
    plans = []
    primary: PlanOutcome | None = None
    for name in planners:
        progress(f"{scenario.name}: planning with {name}")
        outcome = plan_scenario(scenario, name, seed)
        primary = primary or outcome
        plans.append(saved(plan_record(outcome)))
    tracking = None
    if track and primary is not None and scenario.tracking is not None:
        progress(f"{scenario.name}: tracking the line")
        tracked = track_scenario(primary) if primary.reached else None
        tracking = saved(track_record(primary, tracked))
    return ScenarioRun(scenario, tuple(plans), tracking)


@dataclass(frozen=True)
class DemoResult:
    """What :func:`write_demo` wrote: the folder, the summary rows, the seconds it took, and
    the calibration section's summary (None without it)."""

    path: Path
    rows: list[dict[str, Any]]
    seconds: float
    calibration: dict[str, Any] | None = None


def demo_steps(
    scenarios: Sequence[str] = DEMO_SCENARIOS,
    planners: Sequence[str] = DEMO_PLANNERS,
    calibration: bool = False,
) -> int:
    """How many times :func:`write_demo` calls its progress callback (for a progress bar)."""
    from contiplan.cli.demo_calibration import STEPS
    from contiplan.sim import mujoco_available

    # plans, tracking, figures, animation, page, and the physics run when mujoco is there
    per_scenario = len(planners) + 1 + 3 + len(SIMULATIONS) * int(mujoco_available())
    extra = STEPS if calibration and mujoco_available() else 0
    return len(scenarios) * per_scenario + 1 + extra  # + the overview page


#: The physics runs of the demo: folder, columns of the results table, compensated?
SIMULATIONS = (("simulation", "sim", False), ("simulation-compensated", "sim_compensated", True))


def simulate_primary(run: ScenarioRun, folder: Path, progress: Progress = quiet) -> dict:
    """Run the primary plan on the physics model, gravity on (the paper's experiment,
    §4.2): its plain commands into ``folder/simulation/`` and the gravity-compensated ones
    into ``folder/simulation-compensated/``. The results table's columns (tip drift,
    contacts, each prefixed ``sim_`` or ``sim_compensated_``); empty without mujoco or a
    reached plan."""
    from contiplan.sim import mujoco_available, simulate_trajectory
    from contiplan.sim.report import write_simulation_files

    if not mujoco_available():
        return {}
    primary = run.plans[0]
    columns: dict[str, Any] = {}
    for name, prefix, compensate in SIMULATIONS:
        label = "compensated for gravity" if compensate else "gravity on"
        progress(f"{run.scenario.name}: physics simulation ({label})")
        if primary["status"] != "reached":
            continue
        result = simulate_trajectory(run.scenario, trajectory_of(primary), gravity=True,
                                     compensate=compensate)  # fmt: skip
        target = folder / name
        target.mkdir()
        write_simulation_files(result, target, {"scenario": run.scenario.name})
        summary = result.summary()
        columns |= {f"{prefix}_max_error_mm": summary["max_error_mm"],
                    f"{prefix}_relative_error": summary["relative_error"],
                    f"{prefix}_contacts": summary["contacts"]}  # fmt: skip
    return columns


#: What one scenario of the demo gives: its run, its rows of the results table and its
#: section of the page.
Part = tuple[ScenarioRun, list[dict[str, Any]], Any]


def scenario_part(
    item: str | Scenario,
    planners: Sequence[str],
    seed: int,
    frames: int,
    building: Path,
    progress: Progress = quiet,
) -> Part:
    """Plan, track, simulate and report one scenario of the demo into ``building/<name>/``."""
    scenario = item if isinstance(item, Scenario) else load_scenario(item)
    run = run_scenario(scenario, planners, seed, progress=progress)
    folder = building / scenario.name
    folder.mkdir()
    write_scenario_files(folder, run, frames, progress)
    simulated = simulate_primary(run, folder, progress)
    rows = summary_rows(run)
    rows[0] |= simulated
    return run, rows, section(run, folder, f"{folder.name}/", frames)


def scenario_parts(
    items: Sequence[str | Scenario],
    planners: Sequence[str],
    seed: int,
    frames: int,
    building: Path,
    progress: Progress = quiet,
    workers: int | None = None,
) -> list[Part]:
    """:func:`scenario_part` of every scenario, in their order, shared among ``workers``
    processes (default: as many as scenarios, at most the cores), whose progress messages
    this process passes on."""
    count = min(len(items), workers or os.cpu_count() or 1)
    if count <= 1:
        return [scenario_part(item, planners, seed, frames, building, progress) for item in items]
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    context = multiprocessing.get_context()
    messages = context.SimpleQueue()
    pool = ProcessPoolExecutor(count, context, _demo_worker, (os.getpid(), messages))
    try:
        pending = [pool.submit(scenario_part, item, planners, seed, frames, building,
                               _send) for item in items]  # fmt: skip
        waiting = set(pending)
        while waiting:
            _, waiting = wait(waiting, timeout=0.05, return_when=FIRST_COMPLETED)
            while not messages.empty():
                progress(messages.get())
        parts = [future.result() for future in pending]
    except BaseException:
        stop_now(pool)
        raise
    pool.shutdown()
    return parts


_messages: list[Any] = []  # in a worker: the queue of its progress messages


def _demo_worker(parent: int, messages: Any) -> None:
    worker_setup(parent)
    _messages[:] = [messages]


def _send(message: str) -> None:
    """A worker's progress callback: the message goes to the parent's queue."""
    _messages[0].put(message)


def write_demo(
    out: str | os.PathLike[str] = "contiplan-demo",
    scenarios: Sequence[str | Scenario] = DEMO_SCENARIOS,
    planners: Sequence[str] = DEMO_PLANNERS,
    seed: int = 0,
    frames: int = FRAMES,
    progress: Progress = quiet,
    force: bool = False,
    calibration: bool = False,
    workers: int | None = None,
) -> DemoResult:
    """Plan, track and report the paper's scenarios: ``contiplan demo``.

    Each scenario is planned with every planner (the first is the primary, tracked and
    animated) and gets a scenario report in ``out/<name>/``, each in its own process
    (figures and animation take most of the time); ``out/index.html`` shows them
    all on one page, ``out/summary.json`` and ``out/summary.csv`` hold the results table.
    With ``calibration`` (and mujoco) the page gains the calibration section
    (:mod:`contiplan.cli.demo_calibration`), its files in ``out/calibration/`` and its
    figures in ``summary.json``'s ``calibration``.

    Args:
        out: the report folder (replaced atomically, see
            :func:`contiplan.io.outputs.atomic_folder`; ``force`` replaces a folder contiplan
            did not write).
        scenarios: built-in names or scenarios.
        planners: planner names, primary first.
        seed: seed of the planners' generators.
        frames: animation (and viewer) frames per scenario.
        progress: called with a description as each step starts (:func:`demo_steps` of them).
        calibration: add the calibration section.
        workers: processes the scenarios are shared among (default: one per scenario, at
            most the number of cores; 1: all in this process).
    """
    import time

    from contiplan.sim import mujoco_available
    from contiplan.viz.viewer import page

    started = time.perf_counter()
    rows: list[dict[str, Any]] = []
    sections = []
    content = files.manifest("demo", scenarios=[], planners=list(planners), seed=seed,
                             frames=frames)  # fmt: skip
    with files.atomic_folder(out, content, force=force) as building:
        parts = scenario_parts(scenarios, planners, seed, frames, building, progress, workers)
        for _, scenario_rows, _ in parts:
            rows += scenario_rows
        calibrated: dict[str, Any] | None = None
        if calibration and mujoco_available():
            from contiplan.cli.demo_calibration import write_calibration

            (building / "calibration").mkdir()
            calibration_section, calibrated = write_calibration(building / "calibration",
                                                                progress)  # fmt: skip
        progress("overview page")
        sections += [part for _, _, part in parts]
        if calibrated is not None:
            sections.append(calibration_section)
            content["calibration"] = calibrated
        (building / "index.html").write_text(
            page("contiplan demo: BAS-APF vs traversal APF (Ding et al. 2024)", rows, sections),
            encoding="utf-8",
        )
        summary: dict[str, Any] = {"results": rows}
        if calibrated is not None:
            summary["calibration"] = calibrated
        (building / "summary.json").write_text(record_json(summary), encoding="utf-8")
        with (building / "summary.csv").open("w", newline="", encoding="utf-8") as handle:
            writer = csv.DictWriter(handle, fieldnames=list(rows[0]) if rows else ["scenario"])
            writer.writeheader()
            writer.writerows(rows)
        content["scenarios"] = [run.scenario.name for run, _, _ in parts]
        content["summary"] = rows
    return DemoResult(Path(out).absolute(), rows, time.perf_counter() - started, calibrated)
