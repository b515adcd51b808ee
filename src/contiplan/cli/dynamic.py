"""``contiplan dynamic``: closed-loop runs among moving obstacles.

One scenario: observe, replan, execute at the control rate until the goal or a safe stop;
``--json`` prints one object (its fields: docs/commands.md). Exit status 0 reached, 1
stopped or collided (the JSON is still printed), 2 bad input. With ``--suite`` the argument
is a suite (a built-in name such as ``dynamic-100`` or a JSON-lines file) run with each
``--strategies`` entry; exit 1 if any run collided.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from contiplan.cli.common import EXIT_NOT_REACHED, SCENARIO, echo_json, force_option
from contiplan.errors import InputError
from contiplan.io import outputs as files
from contiplan.validate import positive


@click.command(name="dynamic")
@click.argument("scenario", metavar="SCENARIO")
@click.option("--rate", type=float, default=100.0, show_default=True, metavar="HZ",
              help="Control rate [Hz]: one observe-plan-command cycle per tick.")  # fmt: skip
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="Seed of the replanner's random generator.")  # fmt: skip
@click.option("--duration", type=float, default=30.0, show_default=True, metavar="S",
              help="Simulated time [s] after which a run that has not arrived stops.")  # fmt: skip
@click.option("--joint-speed", type=float, default=0.5, show_default=True, metavar="RAD_S",
              help="The robot's joint-speed limit [rad/s].")  # fmt: skip
@click.option("--horizon", type=float, default=2.0, show_default=True, metavar="S",
              help="How far ahead [s] each committed motion is certified.")  # fmt: skip
@click.option("--strategy", default="repair", show_default=True, metavar="NAME",
              help="repair, or scratch-PLANNER (replan from scratch every cycle, e.g. "
                   "scratch-bas-apf, scratch-ompl-bitstar).")  # fmt: skip
@click.option("--observations", default=None, metavar="SOURCE",
              help="Obstacle positions from outside: udp://127.0.0.1:PORT (live), a file "
                   "of JSON lines, or - for stdin (recordings); default: the scenario's "
                   "own motions.")  # fmt: skip
@click.option("--stale-after", type=float, default=0.25, show_default=True, metavar="S",
              help="An observation older than this [s] ends the run in a safe stop.")  # fmt: skip
@click.option("--suite", "as_suite", is_flag=True,
              help="SCENARIO is a suite (built-in name or JSON-lines file): run every "
                   "scenario with every --strategies entry and summarise.")  # fmt: skip
@click.option("--strategies", default=None, metavar="A,B,...",
              help="With --suite: the strategies to compare (default: --strategy).")  # fmt: skip
@click.option("--limit", type=click.IntRange(min=1), default=None,
              help="With --suite: only the first N scenarios.")  # fmt: skip
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Folder for dynamic.json, the animation and the viewer page.")  # fmt: skip
@force_option
def dynamic(
    scenario: str,
    rate: float,
    seed: int,
    duration: float,
    joint_speed: float,
    horizon: float,
    strategy: str,
    observations: str | None,
    stale_after: float,
    as_suite: bool,
    strategies: str | None,
    limit: int | None,
    as_json: bool,
    out: Path | None,
    force: bool,
) -> None:
    """Run SCENARIO's robot in closed loop among its moving obstacles.

    Each control tick the obstacles are observed and predicted; the committed motion is
    kept while it stays certified collision-free in space and time, otherwise repaired
    (waiting), replanned, or the robot stops safely with a reason.
    """
    from contiplan.bench.dynamic_runs import strategy_options
    from contiplan.dynamic.replanner import ReplannerOptions

    positive("--duration", duration, "s")
    positive("--stale-after", stale_after, "s")
    base = _options(ReplannerOptions, rate=rate, joint_speed=joint_speed, horizon=horizon)
    if out is not None:
        files.check_folder(out, "--out", force)
    if as_suite:
        if observations is not None:
            raise InputError("--observations", observations, "cannot be used with --suite")
        names = [s.strip() for s in (strategies or strategy).split(",") if s.strip()]
        for name in names:
            strategy_options(name, base)
        _suite(scenario, names, base, seed, duration, limit, as_json, out, force)
        return
    loaded = SCENARIO.convert(scenario, None, None)
    options = strategy_options(strategy, base)
    record = _single(loaded, options, seed, duration, observations, stale_after)
    result, summary = record
    if out is not None:
        _write_run(out, loaded, result, summary, force)
    if as_json:
        echo_json(summary)
    else:
        _print_run(loaded.name, summary)
    if result.status != "reached":
        raise SystemExit(EXIT_NOT_REACHED)


def _options(cls: Any, **values: Any) -> Any:
    """The options dataclass, its field errors named as the flags."""
    try:
        return cls(**values)
    except InputError as exc:
        raise InputError("--" + exc.field.replace("_", "-"), exc.value, exc.problem) from None


def _single(scenario, options, seed, duration, observations, stale_after):
    from contiplan.dynamic.closed_loop import run_dynamic

    feed = None
    if observations is not None:
        from contiplan.dynamic.feeds import open_feed

        feed = open_feed(observations, max(1, len(scenario.scene.obstacles)))
    try:
        result = run_dynamic(scenario, options, seed, duration, feed, stale_after)
    finally:
        if feed is not None:
            feed.close()
    summary = {**result.to_json(), "scenario": scenario.name, "seed": seed,
               "rate_hz": options.rate, "strategy": options.planner if not options.reuse
               else "repair"}  # fmt: skip
    return result, summary


def _write_run(out: Path, scenario, result, summary, force: bool) -> None:
    from contiplan.io.records import record_json

    with files.atomic_folder(out, files.manifest("dynamic", scenario=scenario.name,
                                                 status=result.status),
                             force=force) as folder:  # fmt: skip
        (folder / "dynamic.json").write_text(record_json(summary), encoding="utf-8")
        from rich.console import Console

        from contiplan.viz.dynamic import write_dynamic_figures

        with Console(stderr=True).status("drawing the animation, clearance and viewer page"):
            write_dynamic_figures(folder, scenario, result)


def _print_run(name: str, summary: dict[str, Any]) -> None:
    cycles = summary["cycle_time_s"]
    goal = summary["time_to_goal_s"]
    lines = [
        f"{name}: {summary['status']}" + (f" - {summary['reason']}" if summary["reason"] else ""),
        f"  time to goal   {'-' if goal is None else f'{goal:.2f} s'}",
        f"  min clearance  {summary['min_clearance_mm']:.2f} mm (obstacles where they were)",
        f"  cycle time     p50 {1e3 * cycles['p50']:.3f} ms, p99 {1e3 * cycles['p99']:.3f} ms, "
        f"max {1e3 * cycles['max']:.3f} ms over {summary['cycles']} cycles",
        f"  replans        {summary['replans']} {summary['actions']}",
    ]
    click.echo("\n".join(lines))


def _suite(name, strategies, base, seed, duration, limit, as_json, out, force):
    from contiplan.bench.dynamic_runs import run_suite, summarise
    from contiplan.bench.dynamic_suites import load_dynamic_suite
    from contiplan.cli.bench import _with_progress

    scenarios = load_dynamic_suite(name)[:limit]
    work = [None] * (len(scenarios) * len(strategies))
    results = _with_progress(work, lambda report: run_suite(scenarios, strategies, base, seed,
                                                            duration, report))  # fmt: skip
    summary = {"suite": name, "rate_hz": base.rate, **summarise(results)}
    if out is not None:
        from contiplan.io.records import record_json

        with files.atomic_folder(out, files.manifest("dynamic-suite", suite=name),
                                 force=force) as folder:  # fmt: skip
            (folder / "dynamic-suite.json").write_text(record_json(summary), encoding="utf-8")
    if as_json:
        echo_json(summary)
    else:
        for strategy, s in summary["strategies"].items():
            c = s["cycle_time_s"]
            click.echo(f"{strategy:24s} reached {s['reached']}/{s['runs']}, stopped "
                       f"{s['stopped']}, collided {s['collided']}; min clearance "
                       f"{s['min_clearance_mm']:.2f} mm; cycle p50 {1e3 * c['p50']:.3f} ms, "
                       f"p99 {1e3 * c['p99']:.3f} ms, max {1e3 * c['max']:.3f} ms")  # fmt: skip
    if any(s["collided"] for s in summary["strategies"].values()):
        raise SystemExit(EXIT_NOT_REACHED)
