"""``contiplan demo`` and ``contiplan plot``: report folders for people to look at.

Thin: parse, call :mod:`contiplan.viz.report`, print. Progress goes to stderr (rich), the
results table and the report's location to stdout.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import click

from contiplan.cli.common import echo_json, force_option, step_bar
from contiplan.cli.demo import DEMO_PLANNERS, DEMO_SCENARIOS
from contiplan.io import outputs as files
from contiplan.viz.report import FRAMES


def _cell(value: Any, fmt: str) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return fmt.format(value)


def print_results(rows: Sequence[dict[str, Any]], title: str) -> None:
    """The results table: per scenario and planner, status, iterations, planning time, tip
    error, min clearance, tip path length and the tracking max error."""
    from rich.console import Console
    from rich.table import Table

    # markup=False: "[mm]" in the headers is a unit, not a rich style tag
    console = Console(highlight=False, markup=False)
    if not console.is_terminal:
        # piped or captured: rich would assume 80 columns and squeeze the names
        console = Console(highlight=False, markup=False, width=170)
    table = Table(title=title)
    for name in ("scenario", "planner", "status"):
        table.add_column(name, no_wrap=True)
    for name in ("iterations", "planning\ntime [ms]", "tip error\n[mm]", "min clear-\nance [mm]",
                 "tip path\n[mm]", "tracking max\nerror [mm]", "physics drift\n[mm]",
                 "physics\ncontacts", "compensated\ndrift [mm]",
                 "compensated\ncontacts"):  # fmt: skip
        table.add_column(name, justify="right")
    for row in rows:
        table.add_row(
            row["scenario"],
            row["planner"],
            row["status"],
            _cell(row["iterations"], "{:d}"),
            _cell(row["planning_time_ms"], "{:.2f}"),
            _cell(row["tip_error_mm"], "{:.3f}"),
            _cell(row["min_clearance_mm"], "{:.3f}"),
            _cell(row["tip_path_mm"], "{:.1f}"),
            _cell(row["tracking_max_error_mm"], "{:.3f}"),
            _cell(row.get("sim_max_error_mm"), "{:.2f}"),
            _cell(row.get("sim_contacts"), "{:d}"),
            _cell(row.get("sim_compensated_max_error_mm"), "{:.2f}"),
            _cell(row.get("sim_compensated_contacts"), "{:d}"),
        )
    console.print(table)


@click.command(name="demo")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path),
              default=Path("contiplan-demo"), show_default=True,
              help="Report folder to write (replaced when it is a contiplan report).")  # fmt: skip
@click.option("--frames", type=click.IntRange(min=2, max=2000), default=FRAMES,
              show_default=True,
              help="Animation and viewer frames per scenario (fewer is faster).")  # fmt: skip
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="Seed of the planners' random generators.")  # fmt: skip
@click.option("--json", "as_json", is_flag=True,
              help="Print the results as one JSON object instead of the table.")  # fmt: skip
@click.option("--calibration/--no-calibration", default=False, show_default=True,
              help="Add the calibration section: a robot that differs from its file, "
                   "measured, calibrated, a plan run on it before and after (needs "
                   "mujoco; a calibration takes minutes).")  # fmt: skip
@click.option("--workers", type=click.IntRange(min=1), default=None,
              help="Processes the scenarios are shared among [default: one per scenario, "
                   "at most the number of cores].")  # fmt: skip
@force_option
def demo(out: Path, frames: int, seed: int, as_json: bool, calibration: bool,
         workers: int | None, force: bool) -> None:  # fmt: skip
    """Plan the paper's scenarios with BAS-APF and traversal APF, track the line, and write a
    report folder: figures (PNG, SVG), animation, data files and an interactive index.html.

    Traversal APF stopping in a local minimum is the paper's point (its Fig. 6), not an
    error: the exit status is 0 whenever the report was written.
    """
    from contiplan.cli.demo import demo_steps, write_demo

    files.check_folder(out, "--out", force)
    total = demo_steps(DEMO_SCENARIOS, DEMO_PLANNERS, calibration)
    with step_bar(total) as step:
        result = write_demo(out, DEMO_SCENARIOS, DEMO_PLANNERS, seed, frames, step, force,
                            calibration, workers)  # fmt: skip
    if as_json:
        extra = {"calibration": result.calibration} if result.calibration else {}
        echo_json({"report": str(result.path), "seconds": result.seconds,
                   "results": result.rows, **extra})  # fmt: skip
        return
    index = result.path / "index.html"
    click.echo(f"report: {result.path}  (open {index}; {result.seconds:.1f} s)")
    print_results(result.rows, "contiplan demo")
    c = result.calibration
    if c is not None:
        click.echo(
            f"calibration: held-out tip prediction RMS {c['validation_rms_before_mm']:.2f} -> "
            f"{c['validation_rms_after_mm']:.3f} mm; a new compensated plan on the hidden "
            f"robot {c['plan_before']['max_error_mm']:.2f} -> "
            f"{c['plan_after']['max_error_mm']:.2f} mm, contacts "
            f"{c['plan_before']['contacts']} -> {c['plan_after']['contacts']}"
        )


@click.command(name="plot")
@click.argument("plan_file", metavar="PLAN_JSON",
                type=click.Path(dir_okay=False, path_type=Path))  # fmt: skip
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Folder of the figures (default: <plan>-figures beside PLAN_JSON).")  # fmt: skip
@force_option
def plot(plan_file: Path, out: Path | None, force: bool) -> None:
    """Redraw the figures (PNG and SVG) of a plan saved by `contiplan plan --json`
    (or a report's plan.json; a track.json beside it adds the tracking figure)."""
    from contiplan.viz.report import redraw

    folder = redraw(plan_file, out, force)
    click.echo(f"figures: {folder}")
    for path in sorted(folder.glob("*.png")):
        click.echo(f"  {path.name}")
