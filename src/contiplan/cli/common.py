"""What the commands share: exit statuses, the scenario and angle types, JSON on stdout,
``KEY=VALUE`` options, and option decorators (planner, cable limits, physics, output)."""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, NoReturn

import click
import numpy as np

from contiplan.cli import interrupts
from contiplan.errors import ContiplanError, InputError
from contiplan.io.records import dumps
from contiplan.io.scenario import Scenario
from contiplan.io.scenario_files import load_scenario
from contiplan.robot.kinematics import Robot
from contiplan.validate import configuration_angles, positive

#: Exit status for bad input, the same as click's usage errors.
EXIT_BAD_INPUT = 2
#: Exit status of a well-formed problem that was not solved.
EXIT_NOT_REACHED = 1
#: Exit status after Ctrl-C (128 + SIGINT), as shells report it.
EXIT_INTERRUPTED = interrupts.EXIT_INTERRUPTED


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
    """``angles`` as a configuration of ``robot``, shape (dof,): [rad] (a stage's s first,
    [mm]). InputError on a bad count, or for a bend beyond one turn or a bend direction
    beyond two (degrees given for radians)."""
    q = robot.check_configuration(np.asarray(angles, dtype=float), flag)
    configuration_angles(flag, [float(v) for v in q], robot.stage)
    return q


def outside_limits(robot: Robot, q: np.ndarray, name: str = "--angles") -> str | None:
    """Where the configuration q (dof,) leaves the robot's joint limits, in words (the
    first coordinate that does), or None when it is within them."""
    for j, (v, lo, hi) in enumerate(zip(q, robot.lower, robot.upper, strict=True)):
        if not lo <= v <= hi:
            unit = "mm" if j < robot.stage else "rad"
            return f"{name}[{j}] = {num(v)} is outside the limits [{num(lo)}, {num(hi)}] {unit}"
    return None


def echo_json(value: Any) -> None:
    """Print ``value`` as one JSON object on one line of stdout (see
    :func:`contiplan.io.records.jsonable`)."""
    click.echo(dumps(value))


def key_values(flag: str, items: Sequence[str]) -> dict[str, Any]:
    """``KEY=VALUE`` items as a dict, VALUE parsed as JSON where it can be (numbers,
    lists, booleans) and kept as text otherwise; InputError naming ``flag`` for an item
    without ``=``."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise InputError(flag, item, "must be KEY=VALUE")
        try:
            out[key.strip()] = json.loads(text)
        except json.JSONDecodeError:
            out[key.strip()] = text
    return out


def planner_overrides(options: Sequence[str], time_limit: float | None) -> dict[str, Any]:
    """``--option key=value`` pairs and ``--time-limit``, as planner option overrides."""
    out = key_values("--option", options)
    if time_limit is not None:
        out["time_limit"] = positive("--time-limit", time_limit, "s")
    return out


def planner_options(function: Callable) -> Callable:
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


def cable_limit_options(function: Callable) -> Callable:
    """--max-cable-speed and --max-cable-accel: limits the commands are slowed down to."""
    function = click.option(
        "--max-cable-accel", type=float, default=None, metavar="MM_S2",
        help="Largest cable acceleration [mm/s^2]; slows the motion.",
    )(function)  # fmt: skip
    return click.option(
        "--max-cable-speed", type=float, default=None, metavar="MM_S",
        help="Fastest cable length change [mm/s]; slows the motion.",
    )(function)  # fmt: skip


def cable_limits(max_speed: float | None, max_accel: float | None) -> Any:
    """The :class:`contiplan.control.commands.CableLimits` of the two options, checked."""
    from contiplan.control.commands import CableLimits

    if max_speed is not None:
        positive("--max-cable-speed", max_speed, "mm/s")
    if max_accel is not None:
        positive("--max-cable-accel", max_accel, "mm/s^2")
    return CableLimits(max_speed, max_accel)


def physics_option(function: Callable) -> Callable:
    """--physics KEY=VALUE (repeatable): physics parameters over the [physics] table."""
    return click.option(
        "--physics", "physics", multiple=True, metavar="KEY=VALUE",
        help="A physics parameter (repeatable), e.g. cable_stiffness=200; wins over the "
        "scenario's [physics] table.",
    )(function)  # fmt: skip


def recording_option(function: Callable) -> Callable:
    """--recording MAP.toml: read recordings in a lab's own columns through a recording map
    (:mod:`contiplan.sim.calibration.recording_map`)."""
    return click.option(
        "--recording", default=None, metavar="MAP.toml",
        type=click.Path(dir_okay=False, path_type=Path),
        help="A recording map: which column is the time, the tip, and which cable each "
             "other column drives, with its sign and unit (docs/calibration.md).",
    )(function)  # fmt: skip


def force_option(function: Callable) -> Callable:
    """--force: replace an output that contiplan did not write (see :mod:`contiplan.io.outputs`)."""
    return click.option(
        "--force", is_flag=True,
        help="Replace the output file or folder even if contiplan did not write it.",
    )(function)  # fmt: skip


# --------------------------------------------------------------------------------------------
# Formatting
# --------------------------------------------------------------------------------------------


def num(value: float, digits: int = 6) -> str:
    return f"{float(value):.{digits}g}"


def vec(values: Sequence[float] | np.ndarray, digits: int = 6) -> str:
    # Rounding first avoids printing -0 for tiny negative values such as 1e-14.
    return "[" + ", ".join(num(round(float(v), 9) + 0.0, digits) for v in values) + "]"


def clearance_text(value: float) -> str:
    return "infinite (no obstacles)" if not math.isfinite(value) else f"{value:.3f} mm"


@contextmanager
def step_bar(
    total: int, width: int = 44, transient: bool = False
) -> Iterator[Callable[[str], None]]:
    """A progress bar on stderr of ``total`` steps: yields the callback that starts the next
    step (its description shown, the last one counted done); at the end the bar is full and
    reads "done" (or is erased, ``transient``)."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        SpinnerColumn,
        TextColumn,
        TimeElapsedColumn,
    )

    columns = (SpinnerColumn(), TextColumn(f"{{task.description:<{width}}}"), BarColumn(),
               MofNCompleteColumn(), TimeElapsedColumn())  # fmt: skip
    with Progress(*columns, console=Console(stderr=True), transient=transient) as bar:
        task = bar.add_task("starting", total=total)
        begun = False

        def step(description: str) -> None:
            nonlocal begun
            if begun:
                bar.advance(task)
            bar.update(task, description=description)
            begun = True

        yield step
        bar.update(task, completed=total, description="done")
