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

from contiplan.cli.common import fail  # noqa: E402
from contiplan.errors import ContiplanError  # noqa: E402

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
            fail(exc)
        except KeyboardInterrupt:
            # only where Ctrl-C is a KeyboardInterrupt (contiplan.cli.interrupts.raising, or
            # a program that runs the command line in-process); outputs are written to
            # temporary names and renamed, so nothing is left half-done
            interrupts.exit_interrupted()

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(name for name in COMMANDS if _module_exists(name))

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
