"""The ``contiplan`` command line: parse, call the library, print.

The group :func:`main` loads each command from its module in this package on first use
(so plotting, serial ports or physics are never imported for ``contiplan fk``). Any
:class:`~contiplan.errors.ContiplanError` raised by a command (or while converting its
arguments) is printed on stderr as ``contiplan: error: <message>`` and exits with status 2,
without a traceback and with nothing on stdout; click's own usage errors exit with 2 as well.
Warnings (a value that looks like a unit mistake) are printed as ``contiplan: warning:
<message>`` on stderr.
Ctrl-C ends any command with status 130 and ``contiplan: interrupted``, leaving no partial
output (:mod:`contiplan.cli.interrupts`).
Shared option types and decorators are in :mod:`contiplan.cli.common`. No library module
imports this package.
"""

from __future__ import annotations

# First: from here on Ctrl-C ends the command cleanly, whatever it is doing.
from contiplan.cli import interrupts

interrupts.install()

import importlib  # noqa: E402
import importlib.util  # noqa: E402
import warnings  # noqa: E402
from typing import Any, TextIO  # noqa: E402

import click  # noqa: E402

from contiplan.errors import ContiplanError  # noqa: E402
from contiplan.kernels import compile_listeners  # noqa: E402  (light: no numba)

#: Every command: name -> "module:attribute" of a click command in this package.
COMMANDS: dict[str, str] = {
    "scenarios": "contiplan.cli.scenarios:scenarios",
    "show": "contiplan.cli.scenarios:show",
    "fk": "contiplan.cli.scenarios:fk",
    "plan": "contiplan.cli.planning:plan",
    "track": "contiplan.cli.planning:track_command",
    "ik": "contiplan.cli.ik:ik",
    "suite": "contiplan.cli.bench:suite",
    "bench": "contiplan.cli.bench:bench",
    "bench-kernels": "contiplan.cli.bench:bench_kernels",
    "demo": "contiplan.cli.report:demo",
    "plot": "contiplan.cli.report:plot",
    "export": "contiplan.cli.control:export",
    "stream": "contiplan.cli.control:stream",
    "controller-sim": "contiplan.cli.control:controller_sim",
    "simulate": "contiplan.cli.simulate:simulate",
    "dynamic": "contiplan.cli.dynamic:dynamic",
    "serve": "contiplan.cli.serve:serve",
    "excite": "contiplan.cli.calibrate:excite",
    "calibrate": "contiplan.cli.calibrate:calibrate",
    "wiring": "contiplan.cli.wiring:wiring",
}

#: Each command's one-line help as ``contiplan --help`` lists it, so that listing them
#: imports none of them (tests check these against the commands' own help).
SUMMARIES: dict[str, str] = {
    "scenarios": "List the built-in scenarios.",
    "show": (
        "Summarise SCENARIO: robot, obstacles (every shape with its size, and its clearance at "
        "the start and goal), goal, start and the straight robot."
    ),
    "fk": "Forward kinematics of one configuration of SCENARIO's robot.",
    "plan": "Plan a collision-free motion of SCENARIO's robot to its goal.",
    "track": "Reach SCENARIO's goal, then follow its [tracking] line with the tip.",
    "ik": "Inverse kinematics: a free configuration of SCENARIO's robot with its tip at the goal.",
    "suite": "Write a suite of random solvable scenarios, one scenario (as JSON) a line.",
    "bench": "Run every planner on every scenario of SUITE and seed; verify and compare.",
    "bench-kernels": "Time FK + clearance + potential and BAS-APF planning (medians, one process).",
    "demo": (
        "Plan the paper's scenarios with BAS-APF and traversal APF, track the line, and write a "
        "report folder: figures (PNG, SVG), animation, data files and an interactive index.html."
    ),
    "plot": (
        "Redraw the figures (PNG and SVG) of a plan saved by `contiplan plan --json` (or a "
        "report's plan.json; a track.json beside it adds the tracking figure)."
    ),
    "export": "Write PLAN.json's cable-length commands at a control rate, within cable limits.",
    "stream": "Stream PLAN.json's cable commands to a controller over a serial port.",
    "controller-sim": (
        "A simulated controller: serve one streaming session, then report the tracking error."
    ),
    "simulate": "Execute PLAN_JSON (saved by `contiplan plan --json`) on the simulated robot.",
    "dynamic": "Run SCENARIO's robot in closed loop among its moving obstacles.",
    "serve": "Serve planning over HTTP/JSON: /v1/plan answers what `plan --json` prints.",
    "excite": "Write a slow excitation motion's cable commands for SCENARIO's robot.",
    "calibrate": "Fit SCENARIO's robot to MEASUREMENTS (cable commands and measured tips).",
    "wiring": "Identify which column of PULLS.csv drives which cable of SCENARIO's robot.",
}


class ContiplanGroup(click.Group):
    """A click group that turns ContiplanError into a one-line message and exit status 2,
    and loads the commands of :data:`COMMANDS` on first use.

    The subcommand's arguments are converted inside :meth:`invoke`, so errors from the
    scenario and angle types are caught here as well as errors from the command.
    """

    def invoke(self, ctx: click.Context) -> Any:
        with warnings.catch_warnings():
            warnings.showwarning = show_warning
            return self._invoke(ctx)

    def _invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except ContiplanError as exc:
            from contiplan.cli.common import fail

            fail(exc)
        except KeyboardInterrupt:
            # only where Ctrl-C is a KeyboardInterrupt (contiplan.cli.interrupts.raising, or
            # a program that runs the command line in-process); outputs are written to
            # temporary names and renamed, so nothing is left half-done
            interrupts.exit_interrupted()

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(name for name in COMMANDS if _module_exists(name))

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        """The commands and their :data:`SUMMARIES`, as click lists them, without loading
        any command."""
        names = self.list_commands(ctx)
        if not names:
            return
        limit = formatter.width - 6 - max(len(name) for name in names)
        rows = [(name, _shorten(SUMMARIES.get(name, ""), limit)) for name in names]
        with formatter.section("Commands"):
            formatter.write_dl(rows)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in COMMANDS or not _module_exists(name):
            return None
        module, _, attribute = COMMANDS[name].partition(":")
        return getattr(importlib.import_module(module), attribute)


def show_warning(message: Warning | str, category: type[Warning], filename: str, lineno: int,
                 file: TextIO | None = None, line: str | None = None) -> None:  # fmt: skip
    """Print a warning as ``contiplan: warning: <message>``, one line on stderr (no source
    location: the message names the field)."""
    text = " ".join(str(message).split())
    click.echo(f"contiplan: warning: {text}", err=True)


def _shorten(text: str, limit: int) -> str:
    """``text`` cut at a word to at most ``limit`` characters, "..." marking the cut."""
    if len(text) <= limit:
        return text
    words, kept = text.split(), ""
    for word in words:
        longer = f"{kept} {word}" if kept else word
        if len(longer) + 3 > limit:
            break
        kept = longer
    return kept + "..."


def _module_exists(name: str) -> bool:
    module = COMMANDS[name].partition(":")[0]
    try:
        return importlib.util.find_spec(module) is not None
    except ModuleNotFoundError:
        return False


@click.group(cls=ContiplanGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="contiplan", prog_name="contiplan")
def main() -> None:
    """Collision-free motion planning for cable-driven continuum robots (BAS-APF).

    SCENARIO is a .toml/.json scenario file or a built-in name (see `contiplan scenarios`).
    Units are millimetres and radians. Bad input exits with status 2.
    """
    if say_compiling not in compile_listeners:  # once, however often main() runs in-process
        compile_listeners.append(say_compiling)


def say_compiling() -> None:
    """Tell the user why the first run waits (numba compiles the kernels on first use and
    caches them; once per install)."""
    click.echo(f"contiplan: {COMPILING}", err=True)


#: The notice printed on stderr when the kernels are being compiled.
COMPILING = "compiling contiplan's kernels, once per install (a minute or two)"
