"""Report folders: the results a person looks at, assembled from saved records.

A *scenario report* (``contiplan plan SCENARIO --out DIR``, and one per scenario in the demo)
is a folder::

    report.json          manifest: generator, scenario, summary rows, files
    index.html           the interactive page (plotly.js inlined; figures embedded)
    plan.json            the primary plan: exactly ``contiplan plan --json``'s object
    plan-<planner>.json  the other planners' plans (demo)
    track.json           the tracking record, ``contiplan track --json``'s object (demo)
    trajectory.csv       the smoothed trajectory, units in the column names
    tracking.csv         the tracking motion, same columns (demo)
    figures/*.png|svg    the paper's Fig. 6-13 equivalents and a clearance plot
    animation.gif        the robot moving (and animation.mp4 when ffmpeg is on PATH)

The *demo* (``contiplan demo``) plans the paper's two scenarios with BAS-APF and traversal
APF, tracks the line from the BAS-APF plan, and writes one scenario report per scenario
under one folder with a top-level ``index.html``, ``summary.json`` and ``summary.csv``.

Everything drawn comes from the records (``pipeline.plan_record``, ``pipeline.track_record``)
after a round trip through their JSON, so a report drawn now and one redrawn later from its
files (``contiplan plot``) are the same. Folders are written atomically: built in a hidden
temporary folder beside the target and renamed into place at the end, so an interrupted run
leaves no half-written report; an existing target is replaced only once the new one is
complete, and only if it is empty or a contiplan report itself.
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np

from contiplan.errors import InputError
from contiplan.pipeline import (
    PlanOutcome,
    plan_record,
    plan_scenario,
    track_record,
    track_scenario,
    trajectory_of,
)
from contiplan.scenario import Scenario, load_scenario

#: The demo's scenarios and planners (the paper's comparison, Fig. 6 and 9).
DEMO_SCENARIOS = ("paper-single", "paper-double")
DEMO_PLANNERS = ("bas-apf", "apf-traverse")
#: Frames of the animation (and of the viewer) per scenario.
DEMO_FRAMES = 60
PLAN_FRAMES = 40
#: The manifest every report folder carries; its presence makes a folder replaceable.
MANIFEST = "report.json"
GENERATOR = "contiplan"

Progress = Callable[[str], None]


def _quiet(_: str) -> None:
    """A progress callback that shows nothing."""


def _version() -> str:
    try:
        return version("contiplan")
    except PackageNotFoundError:  # running from a source tree that is not installed
        return "unknown"


# --------------------------------------------------------------------------------------------
# Records
# --------------------------------------------------------------------------------------------


def record_json(record: Mapping[str, Any]) -> str:
    """The record as ``contiplan plan --json`` / ``track --json`` print it (one line, + newline).

    Non-finite numbers become ``null`` (SPEC §10), exactly as the commands write them.
    """
    from contiplan.cli import jsonable

    return json.dumps(jsonable(record), allow_nan=False) + "\n"


def _saved(record: Mapping[str, Any]) -> dict[str, Any]:
    """The record as it reads back from its JSON file (what every drawing starts from)."""
    return json.loads(record_json(record))


@dataclass(frozen=True)
class ScenarioRun:
    """The saved results of one scenario, ready to be drawn.

    Attributes:
        scenario: the scenario.
        plans: plan records (JSON round-tripped), the primary one first.
        tracking: the track record of the primary plan, or None.
    """

    scenario: Scenario
    plans: tuple[dict[str, Any], ...]
    tracking: dict[str, Any] | None = None


def run_scenario(
    scenario: Scenario,
    planners: Sequence[str] = DEMO_PLANNERS,
    seed: int = 0,
    track: bool = True,
    progress: Progress = _quiet,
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
        plans.append(_saved(plan_record(outcome)))
    tracking = None
    if track and primary is not None and scenario.tracking is not None:
        progress(f"{scenario.name}: tracking the line")
        reached = primary.result.reached and primary.trajectory_clear
        tracking = _saved(track_record(primary, track_scenario(primary) if reached else None))
    return ScenarioRun(scenario, tuple(plans), tracking)


def summary_rows(run: ScenarioRun) -> list[dict[str, Any]]:
    """One row per plan: status, iterations, planning time [ms], tip error [mm], min
    clearance [mm], tip path [mm]; the primary plan's row also has the tracking result."""
    rows = []
    for j, record in enumerate(run.plans):
        row = {
            "scenario": run.scenario.name,
            "planner": record["planner"],
            "status": record["status"],
            "reason": record.get("reason", ""),
            "iterations": record["iterations"],
            "planning_time_ms": record["planning_time_s"] * 1e3,
            "tip_error_mm": record["tip_error_mm"],
            "min_clearance_mm": record["min_clearance_mm"],
            "tip_path_mm": record.get("tip_path_mm"),
            "tracking_status": None,
            "tracking_max_error_mm": None,
        }
        if j == 0 and run.tracking is not None:
            row["tracking_status"] = run.tracking["status"]
            row["tracking_max_error_mm"] = run.tracking.get("max_error_mm")
        rows.append(row)
    return rows


# --------------------------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------------------------


def trajectory_columns(n_segments: int) -> list[str]:
    """Column names of ``trajectory.csv``, each ending in its unit (SPEC: s, rad, mm).

    ``t_s``; ``beta_i_rad``, ``gamma_i_rad`` per segment i; ``dl_i_m_mm``, the length change
    of cable m of segment i (positive = shortened, SPEC §3 order); ``tip_x_mm`` ..
    ``tip_z_mm``; ``clearance_mm`` (SPEC §4; empty without obstacles).
    """
    columns = ["t_s"]
    for i in range(1, n_segments + 1):
        columns += [f"beta_{i}_rad", f"gamma_{i}_rad"]
    columns += [f"dl_{i}_{m}_mm" for i in range(1, n_segments + 1) for m in range(1, 5)]
    return columns + ["tip_x_mm", "tip_y_mm", "tip_z_mm", "clearance_mm"]


def write_trajectory_csv(path: Path, scenario: Scenario, sampled: Mapping[str, Any]) -> None:
    """Write a record's sampled ``trajectory`` object (t, angles, cable changes, tip) as CSV,
    with the clearance of each sample."""
    robot, scene = scenario.robot, scenario.scene
    q = np.asarray(sampled["angles"], dtype=float)
    clearance = (np.asarray(scene.clearance(robot, q), dtype=float).reshape(-1)
                 if scene.obstacles else [None] * len(q))  # fmt: skip
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(trajectory_columns(robot.n_segments))
        for k, t in enumerate(sampled["t"]):
            c = clearance[k]
            writer.writerow([repr(float(t)), *map(repr, q[k].tolist()),
                             *(repr(float(v)) for v in sampled["cable_length_changes"][k]),
                             *(repr(float(v)) for v in sampled["tip"][k]),
                             "" if c is None else repr(float(c))])  # fmt: skip


def _figure_set(run: ScenarioRun) -> list[tuple[str, str, Callable[[], Any]]]:
    """(file stem, caption, draw) of every figure the run has data for."""
    from contiplan.viz import figures

    s, plans = run.scenario, list(run.plans)
    primary = plans[0]
    out = [
        ("scene", "Fig. 6/9: the scene, robot poses and the planners' tip paths.",
         lambda: figures.scene_figure(s, plans)),
        ("attitude-angles", "Fig. 7/10: attitude angles vs planner iteration.",
         lambda: figures.attitude_figure(s, plans)),
        ("cable-lengths", "Fig. 8/11: cable length changes vs planner iteration.",
         lambda: figures.cable_figure(s, plans)),
        ("smoothed-trajectory", "Fig. 12: smoothed angles and cable changes vs time.",
         lambda: figures.smoothed_figure(s, primary)),
        ("clearance", "Clearance along the smoothed trajectories vs time.",
         lambda: figures.clearance_figure(s, plans)),
    ]  # fmt: skip
    if run.tracking is not None and "trajectory" in run.tracking:
        track = run.tracking
        out.append(("tracking", "Fig. 13: the tip following the line and its error per axis.",
                    lambda: figures.tracking_figure(s, track)))  # fmt: skip
    return out


def write_figures(folder: Path, run: ScenarioRun) -> list[tuple[str, Path]]:
    """Draw every figure of the run into ``folder`` (PNG and SVG); (caption, PNG path) each."""
    from contiplan.viz import figures

    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for stem, caption, draw in _figure_set(run):
        fig = draw()
        png, _ = figures.save(fig, folder / stem)
        written.append((caption, png))
    return written


def _motion(run: ScenarioRun, frames: int) -> Any:
    from contiplan.viz import motion_samples

    return motion_samples(trajectory_of(run.plans[0]), run.tracking, frames)


def _section(run: ScenarioRun, folder: Path, prefix: str, frames: int) -> Any:
    """The page section of a scenario report already written in ``folder``; links are
    relative to the page, which lives at ``prefix`` above the folder."""
    from contiplan.viz.viewer import FigureLink, Section, scene_view

    manifest = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
    figures = [
        FigureLink(caption, folder / png, {"SVG": prefix + png.replace(".png", ".svg")})
        for caption, png in manifest["figures"]
    ]
    media = [prefix + name for name in manifest["animation"]]
    files = {name: prefix + name for name in manifest["data"]}
    notes = []
    for row in manifest["summary"]:
        if row["status"] != "reached" and row["reason"]:
            notes.append(f"{row['planner']}: {row['reason']}.")
    if run.tracking is not None and run.tracking.get("status") != "reached":
        notes.append(f"tracking: {run.tracking.get('reason', 'failed')}.")
    view = scene_view(run.scenario, list(run.plans), _motion(run, frames))
    return Section(run.scenario.name, view, figures, media, files, notes)


def write_scenario_files(
    folder: Path, run: ScenarioRun, frames: int = DEMO_FRAMES, progress: Progress = _quiet
) -> dict[str, Any]:
    """Write a scenario report into the existing, empty ``folder``; returns its manifest.

    Not atomic by itself: :func:`write_scenario_report` and :func:`write_demo` call it on a
    temporary folder.
    """
    from contiplan.viz.animation import write_animation
    from contiplan.viz.viewer import page

    name = run.scenario.name
    primary = run.plans[0]
    data = ["plan.json"]
    (folder / "plan.json").write_text(record_json(primary), encoding="utf-8")
    for record in run.plans[1:]:
        file = f"plan-{record['planner']}.json"
        (folder / file).write_text(record_json(record), encoding="utf-8")
        data.append(file)
    write_trajectory_csv(folder / "trajectory.csv", run.scenario, primary["trajectory"])
    data.append("trajectory.csv")
    if run.tracking is not None:
        (folder / "track.json").write_text(record_json(run.tracking), encoding="utf-8")
        data.append("track.json")
        if "trajectory" in run.tracking:
            write_trajectory_csv(folder / "tracking.csv", run.scenario, run.tracking["trajectory"])
            data.append("tracking.csv")

    progress(f"{name}: figures")
    figures = write_figures(folder / "figures", run)
    progress(f"{name}: animation ({frames} frames)")
    motion = _motion(run, frames)
    media = write_animation(run.scenario, motion, folder / "animation", primary["waypoints"])
    manifest = {
        "generator": GENERATOR,
        "version": _version(),
        "kind": "scenario",
        "scenario": name,
        "planners": [r["planner"] for r in run.plans],
        "summary": summary_rows(run),
        "frames": len(motion),
        "frame_times_s": motion.t.tolist(),
        "figures": [(caption, str(png.relative_to(folder))) for caption, png in figures],
        "animation": [p.name for p in media],
        "data": data,
    }
    _write_manifest(folder, manifest)
    progress(f"{name}: interactive page")
    section = _section(run, folder, "", frames)
    document = page(f"contiplan report: {name}", manifest["summary"], [section])
    (folder / "index.html").write_text(document, encoding="utf-8")
    return _write_manifest(folder, manifest)


def _write_manifest(folder: Path, manifest: dict[str, Any]) -> dict[str, Any]:
    """Write ``report.json`` with the list of files (and their sizes [bytes]) as they are."""
    files = sorted(p for p in folder.rglob("*") if p.is_file() and p.name != MANIFEST)
    manifest = {**manifest, "files": {str(p.relative_to(folder)): p.stat().st_size
                                      for p in files}}  # fmt: skip
    (folder / MANIFEST).write_text(record_json(manifest), encoding="utf-8")
    return manifest


# --------------------------------------------------------------------------------------------
# Atomic folders
# --------------------------------------------------------------------------------------------


def _replaceable(target: Path) -> bool:
    """True when ``target`` may be replaced: an empty folder or a contiplan report."""
    if not any(target.iterdir()):
        return True
    try:
        manifest = json.loads((target / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(manifest, dict) and manifest.get("generator") == GENERATOR


def check_target(target: str | os.PathLike[str]) -> Path:
    """``target`` as an absolute path if a report may be written there; InputError (naming
    ``--out``) if it is a file or a folder that is neither empty nor a contiplan report.

    Commands call it before the work starts, so a bad ``--out`` fails at once.
    """
    target = Path(target).absolute()
    if target.exists():
        if not target.is_dir():
            raise InputError("--out", str(target), "exists and is not a folder")
        if not _replaceable(target):
            raise InputError("--out", str(target),
                             "exists and is not a contiplan report (no report.json); "
                             "not replacing it")  # fmt: skip
    return target


@contextlib.contextmanager
def atomic_folder(target: str | os.PathLike[str]) -> Iterator[Path]:
    """Build a folder atomically: yields an empty temporary folder beside ``target``, then
    renames it to ``target``; on any error (or interrupt) the temporary folder is removed
    and ``target`` is left as it was.

    An existing ``target`` is replaced only after the new folder is complete, and only when it
    is empty or a contiplan report (it has a ``report.json`` written by contiplan): pointing
    ``--out`` at a folder of other files is an error, not a deletion.
    """
    target = check_target(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    building = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".partial",
                                     dir=target.parent))  # fmt: skip
    try:
        yield building
        # mkdtemp makes the folder private (0700); a report is for reading
        os.chmod(building, 0o755)
        if target.exists():
            old = building.with_suffix(".old")
            os.rename(target, old)
            os.rename(building, target)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.rename(building, target)
    except BaseException:
        shutil.rmtree(building, ignore_errors=True)
        raise


# --------------------------------------------------------------------------------------------
# What the commands call
# --------------------------------------------------------------------------------------------


def write_scenario_report(
    out: str | os.PathLike[str],
    run: ScenarioRun,
    frames: int = DEMO_FRAMES,
    progress: Progress = _quiet,
) -> Path:
    """Write a scenario report folder at ``out``, atomically; returns its path."""
    with atomic_folder(out) as building:
        write_scenario_files(building, run, frames, progress)
    return Path(out).absolute()


def write_plan_report(
    out: str | os.PathLike[str],
    scenario: Scenario,
    record: Mapping[str, Any],
    frames: int | None = None,
) -> Path:
    """The report of one plan (``contiplan plan SCENARIO --out DIR``).

    Its ``plan.json`` is :func:`record_json` of ``record``: exactly what ``contiplan plan
    --json`` prints for it. Animation frames: :data:`PLAN_FRAMES` unless given.
    """
    run = ScenarioRun(scenario, (_saved(record),), None)
    return write_scenario_report(out, run, PLAN_FRAMES if frames is None else frames)


def redraw(plan_file: str | os.PathLike[str], out: str | os.PathLike[str] | None = None) -> Path:
    """Redraw the figures of a saved plan (``contiplan plot plan.json``) into ``out``.

    Default ``out``: ``<plan stem>-figures`` beside the plan file. A ``track.json`` beside a
    ``plan.json`` (as in a demo report) is drawn too (Fig. 13).
    """
    from contiplan.pipeline import read_plan

    plan_file = Path(plan_file)
    scenario, record, _ = read_plan(plan_file)
    tracking = None
    track_file = plan_file.with_name("track.json")
    if plan_file.name == "plan.json" and track_file.is_file():
        tracking = json.loads(track_file.read_text(encoding="utf-8"))
    run = ScenarioRun(scenario, (record,), tracking)
    out = plan_file.with_name(f"{plan_file.stem}-figures") if out is None else Path(out)
    with atomic_folder(out) as building:
        figures = write_figures(building, run)
        _write_manifest(building, {
            "generator": GENERATOR, "version": _version(), "kind": "figures",
            "scenario": scenario.name, "plan": str(plan_file.absolute()),
            "figures": [(caption, png.name) for caption, png in figures],
        })  # fmt: skip
    return Path(out).absolute()


@dataclass(frozen=True)
class DemoResult:
    """What :func:`write_demo` wrote: the folder, the summary rows, the seconds it took."""

    path: Path
    rows: list[dict[str, Any]]
    seconds: float


def demo_steps(
    scenarios: Sequence[str] = DEMO_SCENARIOS, planners: Sequence[str] = DEMO_PLANNERS
) -> int:
    """How many times :func:`write_demo` calls its progress callback (for a progress bar)."""
    from contiplan.sim import mujoco_available

    # plans, tracking, figures, animation, page, and the physics run when mujoco is there
    per_scenario = len(planners) + 1 + 3 + len(SIMULATIONS) * int(mujoco_available())
    return len(scenarios) * per_scenario + 1  # + the overview page


#: The physics runs of the demo: folder, columns of the results table, compensated?
SIMULATIONS = (("simulation", "sim", False), ("simulation-compensated", "sim_compensated", True))


def simulate_primary(run: ScenarioRun, folder: Path, progress: Progress = _quiet) -> dict:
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


def write_demo(
    out: str | os.PathLike[str] = "contiplan-demo",
    scenarios: Sequence[str | Scenario] = DEMO_SCENARIOS,
    planners: Sequence[str] = DEMO_PLANNERS,
    seed: int = 0,
    frames: int = DEMO_FRAMES,
    progress: Progress = _quiet,
) -> DemoResult:
    """Plan, track and report the paper's scenarios: ``contiplan demo``.

    Each scenario is planned with every planner (the first is the primary, tracked and
    animated) and gets a scenario report in ``out/<name>/``; ``out/index.html`` shows them
    all on one page, ``out/summary.json`` and ``out/summary.csv`` hold the results table.

    Args:
        out: the report folder (replaced atomically, see :func:`atomic_folder`).
        scenarios: built-in names or scenarios.
        planners: planner names, primary first.
        seed: seed of the planners' generators.
        frames: animation (and viewer) frames per scenario.
        progress: called with a description as each step starts (:func:`demo_steps` of them).
    """
    import time

    from contiplan.viz.viewer import page

    started = time.perf_counter()
    rows: list[dict[str, Any]] = []
    sections = []
    with atomic_folder(out) as building:
        runs = []
        for item in scenarios:
            scenario = item if isinstance(item, Scenario) else load_scenario(item)
            run = run_scenario(scenario, planners, seed, progress=progress)
            folder = building / scenario.name
            folder.mkdir()
            write_scenario_files(folder, run, frames, progress)
            simulated = simulate_primary(run, folder, progress)
            scenario_rows = summary_rows(run)
            scenario_rows[0] |= simulated
            rows += scenario_rows
            runs.append((run, folder))
        progress("overview page")
        for run, folder in runs:
            sections.append(_section(run, folder, f"{folder.name}/", frames))
        (building / "index.html").write_text(
            page("contiplan demo: BAS-APF vs traversal APF (Ding et al. 2024)", rows, sections),
            encoding="utf-8",
        )
        (building / "summary.json").write_text(record_json({"results": rows}), encoding="utf-8")
        with (building / "summary.csv").open("w", newline="", encoding="utf-8") as handle:
            writer = csv.DictWriter(handle, fieldnames=list(rows[0]) if rows else ["scenario"])
            writer.writeheader()
            writer.writerows(rows)
        _write_manifest(building, {
            "generator": GENERATOR, "version": _version(), "kind": "demo",
            "scenarios": [run.scenario.name for run, _ in runs], "planners": list(planners),
            "seed": seed, "frames": frames, "summary": rows,
        })  # fmt: skip
    return DemoResult(Path(out).absolute(), rows, time.perf_counter() - started)
