"""``contiplan plan`` and ``contiplan track``: plan a scenario, then follow its tracking
line."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import click

from contiplan.cli.common import (
    EXIT_NOT_REACHED,
    SCENARIO,
    clearance_text,
    echo_json,
    force_option,
    planner_options,
    planner_overrides,
    vec,
)
from contiplan.errors import ContiplanError, InputError
from contiplan.io import outputs as files
from contiplan.io.scenario import Scenario
from contiplan.validate import positive


@click.command()
@click.argument("scenario", type=SCENARIO)
@planner_options
@click.option("--margin", "margin_given", default=None, metavar="MM|calibrated",
              help="Safety margin [mm]: the path and trajectory clear every obstacle by at "
                   "least this (default: the scenario's [safety] margin, else 0); "
                   "'calibrated': the scenario's calibrated error (held-out 99th percentile "
                   "plus the tracker's noise).")  # fmt: skip
@click.option(
    "--verify-execution",
    is_flag=True,
    help="Also run the plan on the physics model (optional mujoco), plain and "
    "gravity-compensated: predicted drift and contacts before hardware.",
)
@click.option("--json", "as_json", is_flag=True,
              help="Print one JSON object (its fields: docs/commands.md).")  # fmt: skip
@click.option("--out", type=click.Path(file_okay=False), default=None,
              help="Also write a report folder: plan.json (the --json object), "
                   "trajectory.csv, figures, animation, index.html.")  # fmt: skip
@force_option
@click.option("--server", default=None, metavar="URL",
              help="Plan on a running `contiplan serve` (e.g. http://127.0.0.1:8750) instead "
                   "of here; the output is the same.")  # fmt: skip
@click.option("--token-file", type=click.Path(dir_okay=False), default=None, metavar="FILE",
              help="With --server: a file holding the service's token.")  # fmt: skip
def plan(
    scenario: Scenario,
    planner: str | None,
    seed: int | None,
    options: tuple[str, ...],
    time_limit: float | None,
    as_json: bool,
    margin_given: str | float | None = None,
    verify_execution: bool = False,
    out: str | None = None,
    force: bool = False,
    server: str | None = None,
    token_file: str | None = None,
) -> None:
    """Plan a collision-free motion of SCENARIO's robot to its goal.

    The planner's path is shortcut, smoothed into a timed trajectory (at rest at both ends,
    the fastest joint at 0.2 rad/s) and verified collision-free; the summary and --json
    describe that trajectory, beside the planner's raw path. Exit status 0 when the goal is
    reached, 1 when it is not (the result is still printed, and the report written), 2 for
    bad input, 130 after Ctrl-C.
    """
    if server is not None and verify_execution:
        raise InputError("--verify-execution", True, "runs the physics here: not with --server")
    if token_file is not None and server is None:
        raise InputError("--token-file", token_file, "is the service's token: give --server too")
    if out is not None:
        from contiplan.viz.report import write_plan_report

        files.check_folder(out, "--out", force)  # before the planning, not after
    from contiplan.io.scenario import choose_margin

    margin = choose_margin(scenario, margin_given, "--margin")  # bad input before any work
    if verify_execution:
        from contiplan.sim.mujoco_import import require_mujoco

        require_mujoco()  # the install hint before any work
    overrides = planner_overrides(options, time_limit)
    if server is not None:
        record: dict[str, Any] = _plan_on(server, token_file, scenario, planner, seed, overrides,
                                          margin.value)  # fmt: skip
        # the service was sent a number: where it came from is known here
        record.update(margin_source=margin.source, margin_basis=margin.basis)
    else:
        from contiplan.io.records import plan_record
        from contiplan.pipeline import plan_scenario  # numba and scipy: not for --server

        outcome = plan_scenario(scenario, planner, seed, overrides, margin=margin_given)
        record = plan_record(outcome)
        if verify_execution and outcome.reached:
            from contiplan.sim import execution_check

            record["execution"] = execution_check(outcome.scenario, outcome.trajectory)
    if out is not None:
        # before printing, so a report that cannot be written is exit 2 with stdout empty
        folder = write_plan_report(out, scenario, record, force=force)
        click.echo(f"report: {folder}", err=True)
    if as_json:
        echo_json(record)
    else:
        _print_plan(record)
    if record["status"] != "reached":
        raise SystemExit(EXIT_NOT_REACHED)


def _plan_on(
    server: str,
    token_file: str | None,
    scenario: Scenario,
    planner: str | None,
    seed: int | None,
    overrides: dict[str, Any],
    margin: float | None,
) -> dict[str, Any]:
    """The plan record from a running service: a built-in scenario by its name, another
    one as its document and files (it was read and checked here first)."""
    from contiplan.client import Client, ServiceError
    from contiplan.io.scenario_files import builtin_names

    token = None
    if token_file is not None:
        from contiplan.service.auth import read_token

        token = read_token(token_file)
    sent: Any = scenario.source if scenario.source in builtin_names() else scenario
    with Client(server, token) as client:
        try:
            record = client.plan(sent, planner=planner, seed=seed, options=overrides or None,
                                 margin=margin)  # fmt: skip
        except ServiceError as exc:
            where = "" if exc.status in (None, 422) else f"the service at {client.url}: "
            raise ContiplanError(where + exc.message) from None
    return dict(record)


def _print_plan(record: Mapping[str, Any]) -> None:
    margin = f"; margin {record['margin_mm']:g} mm" if record["margin_mm"] else ""
    if record.get("margin_source") == "calibrated":  # the held-out p99 + the tracker's noise
        margin = f"; calibrated margin {record['margin_mm']:.4g} mm"
    if record["trajectory_method"] == "quintic-spline":
        method = f"a quintic spline through {record['trajectory_knots']} knots"
        timing = (f"timed so that the fastest joint peaks at "
                  f"{record['trajectory_max_joint_speed_rad_s']:g} rad/s")  # fmt: skip
    else:
        method = f"quintic blends, at rest at each of {record['trajectory_knots']} knots"
        timing = (f"each edge as fast as {record['trajectory_max_joint_speed_rad_s']:g} rad/s "
                  "and the blends' acceleration limit allow")  # fmt: skip
    verified = ("certified collision-free" + (" with the margin" if margin else "")
                if record["trajectory_verified"] else "NOT verified collision-free")  # fmt: skip
    lines = [
        f"{record['scenario']['name']}: {record['planner']} (seed {record['seed']}): "
        f"{record['status'].upper()}" + (f" - {record['reason']}" if record["reason"] else ""),
        f"  iterations       {record['iterations']}",
        f"  planning time    {record['planning_time_s'] * 1e3:.2f} ms, then "
        f"{record['smoothing_time_s'] * 1e3:.2f} ms to smooth and verify",
        f"  tip error        {record['tip_error_mm']:.4f} mm "
        f"(tolerance {record['scenario']['goal']['tolerance']:g} mm)",
        f"  trajectory       what you get: {method}, {record['trajectory_duration_s']:.2f} s",
        f"                   ({timing}); {verified}",
        f"                   tip path {record['trajectory_tip_path_mm']:.1f} mm, joint path "
        f"{record['trajectory_joint_path_rad']:.3f} rad, min clearance "
        f"{clearance_text(record['trajectory_min_clearance_mm'])} (sampled{margin})",
        f"  planner's path   {record['raw_waypoints']} waypoints, before shortcut and smoothing: "
        f"tip path {record['tip_path_mm']:.1f} mm,",
        f"                   joint path {record['joint_path_rad']:.3f} rad, min clearance "
        f"{clearance_text(record['min_clearance_mm'])} (waypoints and edges{margin})",
    ]
    execution = record.get("execution")
    if execution:
        gravity = "with gravity" if execution["gravity"] else "without gravity"
        for name in ("uncompensated", "compensated"):
            run = execution[name]
            lines.append(
                f"  physics, {name:<13} {gravity}: tip error {run['max_error_mm']:.3f} mm, "
                f"{run['contacts']} contacts, body clearance "
                f"{run['executed_min_body_clearance_mm']:.3f} mm"
            )
    click.echo("\n".join(lines))


@click.command(name="track")
@click.argument("scenario", type=SCENARIO)
@planner_options
@click.option("--bound", type=float, default=0.2, show_default=True,
              help="Error bound of the interpolated tip [mm].")  # fmt: skip
@click.option("--json", "as_json", is_flag=True,
              help="Print one JSON object (its fields: docs/commands.md).")  # fmt: skip
def track_command(
    scenario: Scenario,
    planner: str | None,
    seed: int | None,
    options: tuple[str, ...],
    time_limit: float | None,
    bound: float,
    as_json: bool,
) -> None:
    """Reach SCENARIO's goal, then follow its [tracking] line with the tip.

    The line is followed as in the paper's eq. 21: each reference point reached from the last.
    """
    from contiplan.io.records import track_record
    from contiplan.pipeline import plan_scenario, track_scenario

    if scenario.tracking is None:
        raise InputError("tracking", None, f"scenario {scenario.name!r} has no [tracking] table")
    positive("--bound", bound, "mm")
    outcome = plan_scenario(scenario, planner, seed, planner_overrides(options, time_limit))
    tracked = track_scenario(outcome, bound) if outcome.reached else None
    record = track_record(outcome, tracked)
    if as_json:
        echo_json(record)
    else:
        _print_track(record)
    if record["status"] != "reached":
        raise SystemExit(EXIT_NOT_REACHED)


def _print_track(record: Mapping[str, Any]) -> None:
    approach = record["approach"]
    lines = [
        f"approach         {approach['status']} in {approach['iterations']} iterations, "
        f"{approach['planning_time_s'] * 1e3:.2f} ms, tip error {approach['tip_error_mm']:.4f} mm",
    ]
    if "reference" in record:
        ref = record["reference"]
        lines += [
            f"tracking         {record['status'].upper()}"
            + (f" - {record['reason']}" if record["reason"] else ""),
            f"  line           {len(ref['t']) - 1} steps over {ref['t'][-1]:g} s, from "
            f"{vec(ref['points'][0])} to {vec(ref['points'][-1])} mm",
            f"  max error      {record['max_error_mm']:.4f} mm from the reference "
            f"(bound {record['bound_mm']:g} mm), {record['max_line_error_mm']:.4f} mm from "
            "the line",
        ]
    else:
        lines.append(f"tracking         FAILED - {record['reason']}")
    click.echo("\n".join(lines))
