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

The demo (:mod:`contiplan.cli.demo`) writes one per scenario.

Everything drawn comes from the records (:func:`contiplan.io.records.plan_record`,
:func:`contiplan.io.records.track_record`) after a round trip through their JSON, so a report
drawn now and one redrawn later from its files (``contiplan plot``) are the same. Nothing
here plans. Folders are written by :func:`contiplan.io.outputs.atomic_folder`: built beside the
target and renamed into place, an existing target replaced only if contiplan wrote it.
"""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from contiplan.io import outputs as files
from contiplan.io.records import read_plan, record_json, saved, trajectory_of
from contiplan.io.scenario import Scenario

#: Frames of the animation (and of the viewer) per scenario: a demo's, a plan report's.
FRAMES = 60
PLAN_FRAMES = 40

Progress = Callable[[str], None]


def quiet(_: str) -> None:
    """A progress callback that shows nothing."""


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


def trajectory_columns(n_segments: int, cables: int = 4, stage: bool = False) -> list[str]:
    """Column names of ``trajectory.csv``, each ending in its unit (s, rad, mm).

    ``t_s``; ``insertion_mm``, the stage's s, for a robot on a stage; ``beta_i_rad``,
    ``gamma_i_rad`` per segment i; ``dl_i_m_mm``, the length change of cable m (of
    ``cables``) of segment i (positive = shortened, segment-major order); ``tip_x_mm`` ..
    ``tip_z_mm``; ``clearance_mm`` (empty without obstacles).
    """
    columns = ["t_s", *(["insertion_mm"] if stage else [])]
    for i in range(1, n_segments + 1):
        columns += [f"beta_{i}_rad", f"gamma_{i}_rad"]
    columns += [f"dl_{i}_{m}_mm" for i in range(1, n_segments + 1) for m in range(1, cables + 1)]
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
        writer.writerow(trajectory_columns(robot.n_segments, robot.cables_per_segment,
                                           bool(robot.stage)))  # fmt: skip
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


def section(run: ScenarioRun, folder: Path, prefix: str, frames: int) -> Any:
    """The page section of a scenario report already written in ``folder``; links are
    relative to the page, which lives at ``prefix`` above the folder."""
    from contiplan.viz.viewer import FigureLink, Section, scene_view

    manifest = json.loads((folder / files.MANIFEST).read_text(encoding="utf-8"))
    figures = [
        FigureLink(caption, folder / png, {"SVG": prefix + png.replace(".png", ".svg")})
        for caption, png in manifest["figures"]
    ]
    media = [prefix + name for name in manifest["animation"]]
    links = {name: prefix + name for name in manifest["data"]}
    notes = []
    for row in manifest["summary"]:
        if row["status"] != "reached" and row["reason"]:
            notes.append(f"{row['planner']}: {row['reason']}.")
    if run.tracking is not None and run.tracking.get("status") != "reached":
        notes.append(f"tracking: {run.tracking.get('reason', 'failed')}.")
    view = scene_view(run.scenario, list(run.plans), _motion(run, frames))
    return Section(run.scenario.name, view, figures, media, links, notes)


def write_scenario_files(
    folder: Path, run: ScenarioRun, frames: int = FRAMES, progress: Progress = quiet
) -> dict[str, Any]:
    """Write a scenario report into the existing, empty ``folder``; returns its manifest.

    Not atomic by itself: :func:`write_scenario_report` and
    :func:`contiplan.cli.demo.write_demo` call it on a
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
    manifest = files.manifest(
        "scenario",
        scenario=name,
        planners=[r["planner"] for r in run.plans],
        summary=summary_rows(run),
        frames=len(motion),
        frame_times_s=motion.t.tolist(),
        figures=[(caption, str(png.relative_to(folder))) for caption, png in figures],
        animation=[p.name for p in media],
        data=data,
    )
    files.write_manifest(folder, manifest)
    progress(f"{name}: interactive page")
    shown = section(run, folder, "", frames)
    document = page(f"contiplan report: {name}", manifest["summary"], [shown])
    (folder / "index.html").write_text(document, encoding="utf-8")
    return files.write_manifest(folder, manifest)


def write_scenario_report(
    out: str | os.PathLike[str],
    run: ScenarioRun,
    frames: int = FRAMES,
    progress: Progress = quiet,
    force: bool = False,
) -> Path:
    """Write a scenario report folder at ``out``, atomically (see
    :func:`contiplan.io.outputs.atomic_folder`; ``force`` replaces a folder contiplan did not
    write); returns its path."""
    with files.atomic_folder(out, force=force) as building:
        write_scenario_files(building, run, frames, progress)
    return Path(out).absolute()


def write_plan_report(
    out: str | os.PathLike[str],
    scenario: Scenario,
    record: Mapping[str, Any],
    frames: int | None = None,
    force: bool = False,
) -> Path:
    """The report of one plan (``contiplan plan SCENARIO --out DIR``).

    Its ``plan.json`` is :func:`contiplan.io.records.record_json` of ``record``: exactly what
    ``contiplan plan --json`` prints for it. Animation frames: :data:`PLAN_FRAMES` unless
    given.
    """
    run = ScenarioRun(scenario, (saved(record),), None)
    count = PLAN_FRAMES if frames is None else frames
    return write_scenario_report(out, run, count, force=force)


def redraw(
    plan_file: str | os.PathLike[str],
    out: str | os.PathLike[str] | None = None,
    force: bool = False,
) -> Path:
    """Redraw the figures of a saved plan (``contiplan plot plan.json``) into ``out``.

    Default ``out``: ``<plan stem>-figures`` beside the plan file. A ``track.json`` beside a
    ``plan.json`` (as in a demo report) is drawn too (Fig. 13).
    """
    plan_file = Path(plan_file)
    scenario, record, _ = read_plan(plan_file)
    tracking = None
    track_file = plan_file.with_name("track.json")
    if plan_file.name == "plan.json" and track_file.is_file():
        tracking = json.loads(track_file.read_text(encoding="utf-8"))
    run = ScenarioRun(scenario, (record,), tracking)
    out = plan_file.with_name(f"{plan_file.stem}-figures") if out is None else Path(out)
    with files.atomic_folder(out, force=force) as building:
        figures = write_figures(building, run)
        files.write_manifest(building, files.manifest(
            "figures", scenario=scenario.name, plan=str(plan_file.absolute()),
            figures=[(caption, png.name) for caption, png in figures],
        ))  # fmt: skip
    return Path(out).absolute()
