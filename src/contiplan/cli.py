"""The ``contiplan`` command line: parse, call the library, print.

Commands are registered on the :func:`main` group. Shared pieces for them:

* :data:`SCENARIO` — a click parameter type that loads a scenario file or built-in name;
* :data:`ANGLES` — a comma-separated list of angles [rad], checked with
  :func:`configuration` against the scenario's robot;
* :func:`echo_json` — prints one JSON object, non-finite numbers as ``null``;
* error handling in the group itself: any :class:`~contiplan.errors.ContiplanError` raised by a
  command (or while converting its arguments) is printed on stderr as
  ``contiplan: error: <message>`` and exits with status 2, without a traceback and with
  nothing on stdout. Click's own usage errors exit with 2 as well.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.util
import json
import math
import re
from collections.abc import Mapping, Sequence
from typing import Any, NoReturn

import click
import numpy as np

from contiplan.cables import cable_angles, cable_length_changes
from contiplan.errors import ContiplanError, InputError
from contiplan.robot import Robot, disk_centers, tip
from contiplan.scenario import Scenario, builtin_names, load_scenario

#: Exit status for bad input (SPEC §10), the same as click's usage errors.
EXIT_BAD_INPUT = 2
#: Exit status after Ctrl-C (128 + SIGINT), as shells report it.
EXIT_INTERRUPTED = 130


# --------------------------------------------------------------------------------------------
# Shared pieces
# --------------------------------------------------------------------------------------------


#: Commands that live in :mod:`contiplan.commands` modules, imported only when used (so
#: plotting, serial ports or physics are never imported for ``contiplan fk``): name ->
#: "module:attribute" of a click command.
LAZY_COMMANDS: dict[str, str] = {
    "demo": "contiplan.commands.report:demo",
    "plot": "contiplan.commands.report:plot",
    "export": "contiplan.commands.control:export",
    "stream": "contiplan.commands.control:stream",
    "controller-sim": "contiplan.commands.control:controller_sim",
    "suite": "contiplan.commands.bench:suite",
    "bench": "contiplan.commands.bench:bench",
    "ik": "contiplan.commands.ik:ik",
    "simulate": "contiplan.commands.simulate:simulate",
}


class ContiplanGroup(click.Group):
    """A click group that turns ContiplanError into a one-line message and exit status 2,
    and loads the commands of :data:`LAZY_COMMANDS` on first use.

    The subcommand's arguments are converted inside :meth:`invoke`, so errors from
    :data:`SCENARIO` and :data:`ANGLES` are caught here as well as errors from the command.
    """

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except ContiplanError as exc:
            fail(exc)
        except KeyboardInterrupt:
            # outputs are written to temporary names and renamed, so nothing is left half-done
            click.echo("contiplan: interrupted", err=True)
            raise SystemExit(EXIT_INTERRUPTED) from None

    def list_commands(self, ctx: click.Context) -> list[str]:
        lazy = [name for name in LAZY_COMMANDS if _lazy_module_exists(name)]
        return sorted({*super().list_commands(ctx), *lazy})

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        command = super().get_command(ctx, name)
        if command is not None or name not in LAZY_COMMANDS or not _lazy_module_exists(name):
            return command
        module, _, attribute = LAZY_COMMANDS[name].partition(":")
        return getattr(importlib.import_module(module), attribute)


def _lazy_module_exists(name: str) -> bool:
    module = LAZY_COMMANDS[name].partition(":")[0]
    try:
        return importlib.util.find_spec(module) is not None
    except ModuleNotFoundError:
        return False


def fail(exc: ContiplanError | str) -> NoReturn:
    """Print ``contiplan: error: <message>`` on stderr, one line, and exit with status 2."""
    message = " ".join(str(exc).split("\n"))
    click.echo(f"contiplan: error: {message}", err=True)
    raise SystemExit(EXIT_BAD_INPUT)


class ScenarioType(click.ParamType):
    """A scenario file (``.toml``/``.json``) or built-in name, loaded and validated.

    Errors are raised as ContiplanError rather than click's BadParameter, so the message is
    the scenario's own one-liner (field path and value) instead of a usage screen.
    """

    name = "scenario"

    def convert(
        self, value: Any, param: click.Parameter | None, ctx: click.Context | None
    ) -> Scenario:
        if isinstance(value, Scenario):
            return value
        return load_scenario(value)


class AnglesType(click.ParamType):
    """Comma-separated finite angles [rad], e.g. ``0.4,0,0.6,0`` (brackets and spaces allowed).

    The count is checked later, against the scenario's robot, by :func:`configuration`.
    """

    name = "angles"

    def convert(
        self, value: Any, param: click.Parameter | None, ctx: click.Context | None
    ) -> tuple[float, ...]:
        if isinstance(value, tuple):
            return value
        flag = param.opts[0] if param is not None and param.opts else "angles"
        text = str(value).strip().removeprefix("[").removesuffix("]")
        parts = [p for p in re.split(r"[,\s]+", text.strip()) if p]
        if not parts:
            raise InputError(flag, value, "needs comma-separated angles [rad], e.g. 0.4,0,0.6,0")
        try:
            angles = tuple(float(p) for p in parts)
        except ValueError:
            raise InputError(flag, value, "must be comma-separated numbers [rad]") from None
        if not all(math.isfinite(a) for a in angles):
            raise InputError(flag, value, "must be finite numbers (no nan or inf)")
        return angles


SCENARIO = ScenarioType()
ANGLES = AnglesType()


def configuration(robot: Robot, angles: Sequence[float], flag: str = "--angles") -> np.ndarray:
    """``angles`` as a configuration of ``robot``, shape (2N,) [rad]; InputError on a bad count."""
    return robot.check_configuration(np.asarray(angles, dtype=float), flag)


def jsonable(value: Any) -> Any:
    """``value`` with numpy arrays and scalars as plain lists and numbers, +-inf and NaN as None.

    JSON has no infinity or NaN; ``null`` is what other tools can read (SPEC §10: a scene
    without obstacles has clearance ``null``).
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


def echo_json(value: Any) -> None:
    """Print ``value`` as one JSON object on one line of stdout (see :func:`jsonable`)."""
    click.echo(json.dumps(jsonable(value), allow_nan=False))


# --------------------------------------------------------------------------------------------
# The group and its commands
# --------------------------------------------------------------------------------------------


@click.group(cls=ContiplanGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="contiplan", prog_name="contiplan")
def main() -> None:
    """Collision-free motion planning for cable-driven continuum robots (BAS-APF).

    SCENARIO is a .toml/.json scenario file or a built-in name (see `contiplan scenarios`).
    Units are millimetres and radians. Bad input exits with status 2.
    """


@main.command()
def scenarios() -> None:
    """List the built-in scenarios."""
    loaded = [load_scenario(name) for name in builtin_names()]
    width = max((len(s.name) for s in loaded), default=0)
    for s in loaded:
        click.echo(f"{s.name:<{width}}  {s.description}".rstrip())


@main.command()
@click.argument("scenario", type=SCENARIO)
def show(scenario: Scenario) -> None:
    """Summarise SCENARIO: robot, obstacles, goal, start and the straight robot."""
    click.echo("\n".join(summary(scenario)))


#: What each collision model (SPEC §11) checks, for ``show``.
COLLISION_LABELS = {
    "body": "the whole body (tube of radius d around the backbone)",
    "disks": "the disk centres (paper eq. 8)",
}


def summary(scenario: Scenario) -> list[str]:
    """Lines of a readable summary of the scenario (the ``show`` command)."""
    robot, scene, goal = scenario.robot, scenario.scene, scenario.goal
    n = robot.n_segments
    title = f"{scenario.name}: {scenario.description}" if scenario.description else scenario.name
    lines = [title, f"  source     {scenario.source}"]

    model = robot.model
    if robot.disk_half_spacing is not None:
        model += f" (l = {_num(robot.disk_half_spacing)} mm)"
    lines += [
        f"  robot      N = {n} segments, k = {robot.disks_per_segment} disks each, "
        f"L = {_vec(robot.segment_lengths)} mm (total {_num(robot.total_length)} mm)",
        f"             body radius d = {_num(robot.body_radius)} mm, "
        f"cable radius r = {_num(robot.cable_radius)} mm, model {model}",
        f"  collision  {COLLISION_LABELS[robot.collision]}"
        + (f"; safety margin {_num(scenario.safety.margin)} mm" if scenario.safety.margin else ""),
    ]
    for i in range(n):
        lo, hi = robot.angle_min, robot.angle_max
        assert lo is not None and hi is not None
        lines.append(
            f"  limits     segment {i + 1}: beta in [{_num(lo[2 * i])}, {_num(hi[2 * i])}], "
            f"gamma in [{_num(lo[2 * i + 1])}, {_num(hi[2 * i + 1])}] rad"
        )

    if not scene.obstacles:
        lines.append("  obstacles  none")
    for j, o in enumerate(scene.obstacles):
        label = "obstacles " if j == 0 else "          "
        lines.append(f"  {label} {j + 1}: centre {_vec(o.center)} mm, radius {_num(o.radius)} mm")

    position = np.asarray(goal.position)
    distance = float(np.linalg.norm(position))
    reach = (
        "not obviously unreachable"
        if distance <= robot.total_length
        else f"beyond reach (longer than the robot's {_num(robot.total_length)} mm)"
    )
    lines.append(
        f"  goal       {_vec(goal.position)} mm, tolerance {_num(goal.tolerance)} mm; "
        f"{_num(distance)} mm from the base: {reach}"
    )
    for j, o in enumerate(scene.obstacles):
        # The tip is a disk centre, so it can never come closer than D + d to a centre.
        if float(np.linalg.norm(position - o.center)) <= o.radius + robot.body_radius:
            lines.append(
                f"             inside obstacle {j + 1} grown by the body radius: unreachable"
            )
    if goal.angles is not None:
        lines.append(f"             goal angles (hint) {_vec(goal.angles)} rad")

    start_clear = scene.clearance(robot, scenario.start)
    lines.append(
        f"  start      {_vec(scenario.start)} rad: "
        + ("free" if start_clear > 0 else "IN COLLISION")
        + f", clearance {_clearance(start_clear)}"
    )
    straight = np.zeros(robot.dof)
    lines.append(
        f"  straight   tip {_vec(tip(robot, straight))} mm, "
        f"clearance {_clearance(scene.clearance(robot, straight))}"
    )

    f = scenario.field
    lines.append(
        f"  potential  k_a = {_num(f.k_a)}, k_r = {_num(f.k_r)}, d_att = {_num(f.d_att)} mm, "
        f"d_0 = {_num(f.d_0)} mm, attraction {f.attraction}"
    )
    if scenario.planner:
        options = ", ".join(f"{k} = {v!r}" for k, v in scenario.planner.items())
        lines.append(f"  planner    {options}")
    if scenario.tracking is not None:
        t = scenario.tracking
        lines.append(
            f"  tracking   direction {_vec(t.direction)}, {t.steps} steps of "
            f"{_num(t.step)} mm, {_num(t.step_time)} s each"
        )
    return lines


@main.command()
@click.argument("scenario", type=SCENARIO)
@click.option(
    "--angles",
    "angles",
    type=ANGLES,
    required=True,
    help="Configuration [rad]: beta_1,gamma_1,...,beta_N,gamma_N (2N values).",
)
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def fk(scenario: Scenario, angles: tuple[float, ...], as_json: bool) -> None:
    """Forward kinematics of one configuration of SCENARIO's robot.

    Tip and disk centres [mm], cable-length changes [mm] (segment-major, positive =
    shortened) and clearance to the obstacles [mm] (SPEC §2-4, §11: of the whole body by
    default; the disk centres' alone as clearance_disks_mm).
    """
    robot, scene = scenario.robot, scenario.scene
    q = configuration(robot, angles)
    centers = disk_centers(robot, q)
    changes = cable_length_changes(robot, q)
    clearance = float(scene.clearance(robot, q)) if scene.obstacles else None
    disks = float(scene.disk_distances(robot, q).min()) if scene.obstacles else None
    within = bool(np.all((q >= robot.lower) & (q <= robot.upper)))
    result = {
        "scenario": scenario.name,
        "angles": q,
        "within_limits": within,
        "tip": centers[-1],
        "disk_centers": centers,
        "cable_length_changes": changes,
        "clearance_mm": clearance,
        "free": None if clearance is None else clearance > 0,
        "collision": robot.collision,
        "clearance_disks_mm": disks,
    }
    if as_json:
        echo_json(result)
        return
    _print_fk(robot, q, centers, changes, clearance, disks, within)


def _print_fk(
    robot: Robot,
    q: np.ndarray,
    centers: np.ndarray,
    changes: np.ndarray,
    clearance: float | None,
    disk_clearance: float | None,
    within: bool,
) -> None:
    from rich.console import Console
    from rich.table import Table

    # markup=False: "[mm]" in titles is a unit here, not a rich style tag.
    console = Console(highlight=False, markup=False)
    k = robot.disks_per_segment
    config = Table(title="configuration [rad]")
    for column in ("segment", "beta", "gamma"):
        config.add_column(column, justify="right")
    for i in range(robot.n_segments):
        config.add_row(str(i + 1), f"{q[2 * i]:.6f}", f"{q[2 * i + 1]:.6f}")
    console.print(config)
    if not within:
        console.print("outside the robot's joint limits")

    disks = Table(title="disk centres [mm]")
    for column in ("segment", "disk", "x", "y", "z"):
        disks.add_column(column, justify="right")
    for index, p in enumerate(centers):
        disks.add_row(str(index // k + 1), str(index % k + 1), *(f"{v:.5f}" for v in p))
    console.print(disks)

    psi = cable_angles(robot.n_segments)
    cables = Table(title="cable length changes [mm] (+ = shortened)")
    for column in ("segment", "cable", "psi [rad]", "change"):
        cables.add_column(column, justify="right")
    for index, change in enumerate(changes):
        cables.add_row(
            str(index // 4 + 1), str(index % 4 + 1), f"{psi[index]:.4f}", f"{change:.5f}"
        )
    console.print(cables)

    console.print("tip [mm]: [" + ", ".join(f"{v:.5f}" for v in centers[-1]) + "]")
    if clearance is None or disk_clearance is None:
        console.print("clearance: no obstacles")
    else:
        console.print(
            f"clearance [mm]: {clearance:.4f} ({'free' if clearance > 0 else 'in collision'}; "
            f"{robot.collision}), disk centres {disk_clearance:.4f}"
        )


# --------------------------------------------------------------------------------------------
# Formatting
# --------------------------------------------------------------------------------------------


def _num(value: float, digits: int = 6) -> str:
    return f"{float(value):.{digits}g}"


def _vec(values: Sequence[float] | np.ndarray, digits: int = 6) -> str:
    # Rounding first avoids printing -0 for tiny negative values such as 1e-14.
    return "[" + ", ".join(_num(round(float(v), 9) + 0.0, digits) for v in values) + "]"


def _clearance(value: float) -> str:
    return "infinite (no obstacles)" if not math.isfinite(value) else f"{value:.3f} mm"


# --------------------------------------------------------------------------------------------
# Planning and tracking
# --------------------------------------------------------------------------------------------

#: Exit status of a well-formed problem that was not solved (SPEC §10).
EXIT_NOT_REACHED = 1


def _planner_overrides(options: Sequence[str], time_limit: float | None) -> dict[str, Any]:
    """``--option key=value`` pairs (values parsed as JSON where they can be) and
    ``--time-limit``, as planner option overrides."""
    out: dict[str, Any] = {}
    for item in options:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise InputError("--option", item, "must be KEY=VALUE")
        try:
            out[key.strip()] = json.loads(text)
        except json.JSONDecodeError:
            out[key.strip()] = text
    if time_limit is not None:
        if not (math.isfinite(time_limit) and time_limit > 0):
            raise InputError("--time-limit", time_limit, "must be a finite number > 0 [s]")
        out["time_limit"] = time_limit
    return out


def planner_options(function):
    """The options every planning command shares: --planner, --seed, --option, --time-limit."""
    function = click.option(
        "--time-limit", type=float, default=None, help="Wall-time budget of the planner [s]."
    )(function)
    function = click.option(
        "--option", "options", multiple=True, metavar="KEY=VALUE",
        help="A planner option (repeatable); wins over the scenario's [planner] table.",
    )(function)  # fmt: skip
    function = click.option(
        "--seed", type=click.IntRange(min=0), default=None,
        help="Seed of the planner's random generator (default: the scenario's, else 0).",
    )(function)  # fmt: skip
    function = click.option(
        "--planner", "planner", default=None, metavar="NAME",
        help="bas-apf (default), bas-apf-paper, apf-traverse, rrt-connect, ompl-rrtconnect, "
        "ompl-rrtstar, ompl-bitstar or ompl-kpiece.",
    )(function)  # fmt: skip
    return function


@main.command()
@click.argument("scenario", type=SCENARIO)
@planner_options
@click.option("--margin", type=float, default=None, metavar="MM",
              help="Safety margin [mm]: the path and trajectory clear every obstacle by at "
                   "least this (default: the scenario's [safety] margin, else 0).")  # fmt: skip
@click.option(
    "--verify-execution",
    is_flag=True,
    help="Also run the plan on the physics model (optional mujoco), plain and "
    "gravity-compensated: predicted drift and contacts before hardware.",
)
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object (SPEC §10).")
@click.option("--out", type=click.Path(file_okay=False), default=None,
              help="Also write a report folder: plan.json (the --json object), "
                   "trajectory.csv, figures, animation, index.html.")  # fmt: skip
def plan(
    scenario: Scenario,
    planner: str | None,
    seed: int | None,
    options: tuple[str, ...],
    time_limit: float | None,
    as_json: bool,
    margin: float | None = None,
    verify_execution: bool = False,
    out: str | None = None,
) -> None:
    """Plan a collision-free motion of SCENARIO's robot to its goal.

    Exit status 0 when the goal is reached, 1 when it is not (the result is still printed,
    and the report written), 2 for bad input.
    """
    from contiplan.pipeline import plan_record, plan_scenario

    if out is not None:
        from contiplan.report import check_target, write_plan_report

        check_target(out)  # a bad --out fails before the planning, not after
    if margin is not None and not (math.isfinite(margin) and margin >= 0):
        raise InputError("--margin", margin, "must be a finite number >= 0 [mm]")
    if verify_execution:
        from contiplan.sim.model import require_mujoco

        require_mujoco()  # the install hint before any work
    overrides = _planner_overrides(options, time_limit)
    outcome = plan_scenario(scenario, planner, seed, overrides, margin=margin)
    record = plan_record(outcome)
    if verify_execution and outcome.reached:
        from contiplan.sim import execution_check

        record["execution"] = execution_check(outcome.scenario, outcome.trajectory)
    if out is not None:
        # before printing, so a report that cannot be written is exit 2 with stdout empty
        folder = write_plan_report(out, outcome.scenario, record)
        click.echo(f"report: {folder}", err=True)
    if as_json:
        echo_json(record)
    else:
        _print_plan(record)
    if record["status"] != "reached":
        raise SystemExit(EXIT_NOT_REACHED)


def _print_plan(record: Mapping[str, Any]) -> None:
    lines = [
        f"{record['scenario']['name']}: {record['planner']} (seed {record['seed']}): "
        f"{record['status'].upper()}" + (f" - {record['reason']}" if record["reason"] else ""),
        f"  iterations       {record['iterations']}",
        f"  planning time    {record['planning_time_s'] * 1e3:.2f} ms",
        f"  tip error        {record['tip_error_mm']:.4f} mm "
        f"(tolerance {record['scenario']['goal']['tolerance']:g} mm)",
        f"  min clearance    {_clearance(record['min_clearance_mm'])} (waypoints and edges"
        + (f"; margin {record['margin_mm']:g} mm)" if record["margin_mm"] else ")"),
        f"  path             {len(record['waypoints'])} waypoints, tip path "
        f"{record['tip_path_mm']:.1f} mm, joint path {record['joint_path_rad']:.3f} rad",
        f"  trajectory       {record['spline']['method']}, "
        f"{record['spline']['duration_s']:.2f} s through {len(record['spline']['knots'])} knots",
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


@main.command(name="track")
@click.argument("scenario", type=SCENARIO)
@planner_options
@click.option("--bound", type=float, default=0.2, show_default=True,
              help="Error bound of the interpolated tip [mm].")  # fmt: skip
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object (SPEC §10).")
def track_command(
    scenario: Scenario,
    planner: str | None,
    seed: int | None,
    options: tuple[str, ...],
    time_limit: float | None,
    bound: float,
    as_json: bool,
) -> None:
    """Reach SCENARIO's goal, then follow its [tracking] line with the tip (paper eq. 21)."""
    from contiplan.pipeline import plan_scenario, track_record, track_scenario

    if scenario.tracking is None:
        raise InputError("tracking", None, f"scenario {scenario.name!r} has no [tracking] table")
    if not (math.isfinite(bound) and bound > 0):
        raise InputError("--bound", bound, "must be a finite number > 0 [mm]")
    outcome = plan_scenario(scenario, planner, seed, _planner_overrides(options, time_limit))
    reached = outcome.result.reached and outcome.trajectory_clear
    tracked = track_scenario(outcome, bound) if reached else None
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
            f"{_vec(ref['points'][0])} to {_vec(ref['points'][-1])} mm",
            f"  max error      {record['max_error_mm']:.4f} mm from the reference "
            f"(bound {record['bound_mm']:g} mm), {record['max_line_error_mm']:.4f} mm from "
            "the line",
        ]
    else:
        lines.append(f"tracking         FAILED - {record['reason']}")
    click.echo("\n".join(lines))


# --------------------------------------------------------------------------------------------
# Benchmarks of the hot path
# --------------------------------------------------------------------------------------------


@main.command(name="bench-kernels")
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
def bench_kernels(repeats: int, scaling: bool, as_json: bool, out: str | None) -> None:
    """Time FK + clearance + potential and BAS-APF planning (medians, one process)."""
    from contiplan import perf

    timings = [*perf.kernel_timings(repeats), perf.planning_timing("paper-single"),
               perf.planning_timing("paper-double")]  # fmt: skip
    rows = perf.scaling_table() if scaling else []
    fit = perf.fit_scaling(rows) if rows else {}
    record = {"timings": [dataclasses.asdict(t) for t in timings], "scaling": rows, "fit": fit}
    if out and rows:
        _write_scaling(out, record)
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


def _write_scaling(out: str, record: Mapping[str, Any]) -> None:
    from pathlib import Path

    from contiplan.viz.bench import scaling_plot

    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "scaling.json").write_text(json.dumps(jsonable(record), allow_nan=False))
    figure = scaling_plot(record["scaling"], record["fit"])
    figure.savefig(folder / "scaling.png", dpi=120)
    figure.savefig(folder / "scaling.svg")
