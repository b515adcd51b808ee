"""``contiplan suite``, ``bench`` and ``bench-kernels``: random suites, planners compared on
them, the hot path timed."""

from __future__ import annotations

import csv
import dataclasses
import os
import shutil
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import click

from contiplan.cli.common import echo_json, force_option
from contiplan.errors import InputError
from contiplan.io import outputs as files
from contiplan.io.records import record_json


def _int_list(flag: str, text: str) -> tuple[int, ...]:
    try:
        values = tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise InputError(flag, text, "must be comma-separated whole numbers") from None
    if not values or any(v < 1 for v in values):
        raise InputError(flag, text, "must be whole numbers >= 1")
    return values


def _range(flag: str, text: str) -> tuple[int, int]:
    low, sep, high = text.partition("-")
    try:
        pair = (int(low), int(high) if sep else int(low))
    except ValueError:
        raise InputError(flag, text, "must be a count or a range like 1-5") from None
    if pair[0] < 0 or pair[1] < pair[0]:
        raise InputError(flag, text, "must be a range low-high with 0 <= low <= high")
    return pair


@click.command(name="suite")
@click.option("--n", "count", type=int, default=100, show_default=True,
              help="Number of scenarios.")  # fmt: skip
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the draw.")
@click.option("--segments", default="2,3", show_default=True, help="Segment counts N to draw.")
@click.option("--obstacles", default="1-5", show_default=True, help="Obstacles per scenario.")
@click.option(
    "--builtin",
    "builtin",
    default=None,
    metavar="NAME",
    help="Draw a built-in suite from its definition instead (cluttered-200, ...).",
)
@click.option("--out", type=click.Path(dir_okay=False), required=True,
              help="The JSON-lines file to write.")  # fmt: skip
@force_option
def suite(count: int, seed: int, segments: str, obstacles: str, builtin: str | None,
          out: str, force: bool) -> None:  # fmt: skip
    """Write a suite of random solvable scenarios, one scenario (as JSON) a line.

    Obstacles are placed across the body's sweep along the straight joint-space motion from
    start to goal; the goal configuration is kept as `goal.angles`; every scenario is kept
    only once RRT-Connect has solved it.
    """
    from contiplan.bench.deploy_suites import DEPLOY_SUITES, deploy_suite
    from contiplan.bench.narrow_suites import NARROW_SUITES, draw_narrow
    from contiplan.bench.suites import (
        BUILTIN_SUITES,
        SuiteSpec,
        draw_builtin,
        generate,
        write_jsonl,
    )

    if count < 1:
        raise InputError("--n", count, "must be >= 1")
    if seed < 0:
        raise InputError("--seed", seed, "must be >= 0")
    files.check_file(out, "--out", force)  # before the work, not after
    if builtin in DEPLOY_SUITES:
        scenarios = deploy_suite(builtin)
    elif builtin in NARROW_SUITES:
        scenarios = draw_narrow(builtin)
    elif builtin is not None:
        if builtin not in BUILTIN_SUITES:
            known = ", ".join([*BUILTIN_SUITES, *DEPLOY_SUITES, *NARROW_SUITES])
            raise InputError("--builtin", builtin, f"unknown suite ({known})")
        scenarios = draw_builtin(builtin)
    else:
        spec = SuiteSpec(segments=_int_list("--segments", segments),
                         obstacles=_range("--obstacles", obstacles))  # fmt: skip
        scenarios = generate(spec, count, seed)
    files.write_with(out, lambda path: write_jsonl(scenarios, path), "--out", force)
    click.echo(f"wrote {len(scenarios)} scenarios to {out}", err=True)


@click.command(name="bench")
@click.argument("suite_name", metavar="SUITE")
@click.option("--planners", default="bas-apf", show_default=True,
              help="Comma-separated planner names; ratios are against the first.")  # fmt: skip
@click.option("--seeds", type=int, default=1, show_default=True,
              help="Seeds per scenario and planner (0..N-1).")  # fmt: skip
@click.option("--workers", type=int, default=None,
              help="Local worker processes [default: the number of cores].")  # fmt: skip
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Run on a Dask cluster at this scheduler address instead.")  # fmt: skip
@click.option("--dense-check", is_flag=True,
              help="Also re-check every reached path and trajectory by sampling the body "
                   "densely (numpy, independent of the planners' collision code).")  # fmt: skip
@click.option("--ompl-log", "ompl_log", type=click.Path(dir_okay=False), default=None,
              metavar="FILE",
              help="Also write the runs in OMPL's benchmark log format (for "
                   "ompl_benchmark_statistics and Planner Arena).")  # fmt: skip
@click.option("--json", "as_json", is_flag=True,
              help="Print one JSON object (its fields: docs/commands.md).")  # fmt: skip
@click.option(
    "--out",
    type=click.Path(file_okay=False),
    default=None,
    help="Write bench.json, runs.csv and box plots (PNG, SVG) into this folder.",
)
@force_option
def bench(suite_name: str, planners: str, seeds: int, workers: int | None,
          scheduler: str | None, dense_check: bool, ompl_log: str | None, as_json: bool,
          out: str | None, force: bool) -> None:  # fmt: skip
    """Run every planner on every scenario of SUITE and seed; verify and compare.

    Each run is the whole pipeline a user gets (plan, smooth, verify): success is a
    verified trajectory, and times are totals (planning alone in extra columns). SUITE is a
    JSON-lines file, a built-in suite (random-100, random-200, cluttered-200, long-100, ...,
    deploy-120 for follow-the-leader, narrow-100 for passages of 0.3-2 mm) or a single
    scenario. Every reached plan is re-verified
    with the certified motion check; robots on an insertion stage also get their shape
    deviation (how far the body strays from the tip's trace).
    """
    from contiplan.bench import runs as lib

    names = [p.strip() for p in planners.split(",") if p.strip()]
    if not names:
        raise InputError("--planners", planners, "needs at least one planner name")
    if seeds < 1:
        raise InputError("--seeds", seeds, "must be >= 1")
    if workers is not None and workers < 1:
        raise InputError("--workers", workers, "must be >= 1")
    if out:
        files.check_folder(out, "--out", force)  # before the work, not after
    if ompl_log:
        files.check_file(ompl_log, "--ompl-log", force)
    scenarios = lib.load_suite(suite_name)
    work = lib.tasks(scenarios, names, seeds, dense_check)
    started = time.perf_counter()
    runs = _with_progress(work, lambda report: lib.run_tasks(
        work, workers or os.cpu_count() or 1, scheduler, report))  # fmt: skip
    record = lib.bench_record(runs, names, suite_name, seeds)
    if ompl_log:
        from contiplan.bench import ompl_log as log

        text = log.render(record, names, [s.name for s in scenarios], files.contiplan_version(),
                          DEFAULT_TIME_LIMIT, time.perf_counter() - started)  # fmt: skip
        files.write_text(ompl_log, text, "--ompl-log", force)
    if out:
        _write_report(Path(out), record, names, force)
    if as_json:
        echo_json(record)
    else:
        _print_table(record, names)


#: The planners' default time budget per run [s], the log's "seconds per run".
DEFAULT_TIME_LIMIT = 10.0


def _with_progress(work, run):
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    columns = ("[progress.description]{task.description}", BarColumn(), MofNCompleteColumn(),
               TimeElapsedColumn())  # fmt: skip
    with Progress(*columns, console=_stderr(), transient=True) as progress:
        bar = progress.add_task("planning", total=len(work))
        return run(lambda done: progress.update(bar, completed=done))


def _stderr():
    from rich.console import Console

    return Console(stderr=True)


def _print_table(record: dict[str, Any], names: list[str]) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"{record['suite']}: {record['seeds']} seed(s) per scenario")
    columns = ("planner", "success", "median total", "p90 total", "median planning",
               "lost after planning", "tip path", "min clearance", "wrong",
               "time ratio")  # fmt: skip
    for column in columns:
        table.add_column(column, justify="right")
    for name in names:
        s = record["planners"][name]
        table.add_row(
            name,
            f"{s['reached']}/{s['runs']} ({100 * s['success_rate']:.1f}%)",
            _ms(s["median_time_s"]), _ms(s["p90_time_s"]), _ms(s["median_planning_time_s"]),
            str(s["lost_after_planning"]), _fmt(s["median_tip_path_mm"], "mm"),
            _fmt(s["min_clearance_mm"], "mm"), str(s["wrong_answers"]),
            _fmt(s["ratios_to_first"]["median_time_s"], "x"),
        )  # fmt: skip
    width = max(120, shutil.get_terminal_size().columns)
    console = Console(highlight=False, markup=False, width=width)
    console.print(table)
    for name in names:
        s = record["planners"][name]
        if "mean_shape_deviation_mm" in s:
            console.print(f"{name}: shape deviation mean {s['mean_shape_deviation_mm']:.2f} mm "
                          f"({s['mean_shape_deviation_pct']:.2f}% of length), max "
                          f"{s['max_shape_deviation_mm']:.2f} mm "
                          f"({s['max_shape_deviation_pct']:.2f}%)")  # fmt: skip


def _ms(seconds: float | None) -> str:
    return "-" if seconds is None else f"{seconds * 1e3:.2f} ms"


def _fmt(value: float | None, unit: str) -> str:
    return "-" if value is None else f"{value:.3g} {unit}"


def _write_report(folder: Path, record: dict[str, Any], names: list[str], force: bool) -> None:
    from contiplan.viz.bench import box_plots

    content = files.manifest("bench", suite=str(record["suite"]), seeds=record["seeds"],
                             planners=names)  # fmt: skip
    with files.atomic_folder(folder, content, "--out", force) as tmp:
        (tmp / "bench.json").write_text(record_json(record), encoding="utf-8")
        fields = [k for k in record["runs"][0] if k != "waypoints"] if record["runs"] else []
        with open(tmp / "runs.csv", "w", newline="", encoding="utf-8") as handle:
            writer = csv.DictWriter(handle, fields, extrasaction="ignore")
            writer.writeheader()
            writer.writerows(record["runs"])
        figure = box_plots(record["runs"], names)
        figure.savefig(tmp / "boxplots.png", dpi=120)
        figure.savefig(tmp / "boxplots.svg")


@click.command(name="bench-kernels")
@click.option("--repeats", type=click.IntRange(min=3), default=15, show_default=True,
              help="Repeats per figure (the median is reported).")  # fmt: skip
@click.option(
    "--scaling/--no-scaling",
    default=False,
    help="Also time a BAS-APF iteration over N x k x M (2,4,8 x 5,10,20 x 1,10,100).",
)
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@click.option(
    "--out",
    type=click.Path(file_okay=False),
    default=None,
    help="With --scaling: write scaling.json and the log-log plot (PNG, SVG) here.",
)
@force_option
def bench_kernels(repeats: int, scaling: bool, as_json: bool, out: str | None,
                  force: bool) -> None:  # fmt: skip
    """Time FK + clearance + potential and BAS-APF planning (medians, one process)."""
    from contiplan.bench import kernel_timing as perf

    if out:
        files.check_folder(out, "--out", force)
    timings = [*perf.kernel_timings(repeats), perf.planning_timing("paper-single"),
               perf.planning_timing("paper-double")]  # fmt: skip
    rows = perf.scaling_table() if scaling else []
    fit = perf.fit_scaling(rows) if rows else {}
    record = {"timings": [dataclasses.asdict(t) for t in timings], "scaling": rows, "fit": fit}
    if out and rows:
        _write_scaling(out, record, force)
    if as_json:
        echo_json(record)
        return
    for t in timings:
        scale, unit = (1e6, "us") if t.median_s < 1e-3 else (1e3, "ms")
        click.echo(f"{t.name:<60} {t.median_s * scale:9.3f} {unit}  "
                   f"({t.unit}, median of {t.repeats})")  # fmt: skip
    if rows:
        click.echo("\nBAS-APF time per iteration [us]   (N segments, k disks, M obstacles)")
        for row in rows:
            per_iteration = row["time_per_iteration_s"] * 1e6
            per_pair = row["per_disk_obstacle_s"] * 1e9
            click.echo(f"  N={row['segments']:<2} k={row['disks_per_segment']:<3} "
                       f"M={row['obstacles']:<4} {per_iteration:10.2f}  "
                       f"per disk-obstacle pair {per_pair:8.2f} ns")  # fmt: skip
        click.echo(f"fit: t = {fit['intercept_s'] * 1e6:.2f} us + {fit['slope_s'] * 1e9:.3f} ns"
                   f" x NkM, R^2 = {fit['r2']:.4f}; log-log slope at large NkM "
                   f"{fit['exponent']:.3f}")  # fmt: skip


def _write_scaling(out: str, record: Mapping[str, Any], force: bool) -> None:
    from contiplan.viz.bench import scaling_plot

    with files.atomic_folder(out, files.manifest("bench-kernels"), "--out", force) as folder:
        (folder / "scaling.json").write_text(record_json(record), encoding="utf-8")
        figure = scaling_plot(record["scaling"], record["fit"])
        figure.savefig(folder / "scaling.png", dpi=120)
        figure.savefig(folder / "scaling.svg")
