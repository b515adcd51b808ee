"""The ``contiplan`` command line: parse, call the library, print.

The group :func:`main` loads each command from its module in this package on first use
(so plotting, serial ports or physics are never imported for ``contiplan fk``). Any
:class:`~contiplan.errors.ContiplanError` raised by a command (or while converting its
arguments) is printed on stderr as ``contiplan: error: <message>`` and exits with status 2,
without a traceback and with nothing on stdout; click's own usage errors exit with 2 as well.
Shared option types and decorators are in :mod:`contiplan.cli.common`. No library module
imports this package.
"""

from __future__ import annotations

import importlib
import importlib.util
from typing import Any

import click

from contiplan.cli.common import EXIT_INTERRUPTED, fail
from contiplan.errors import ContiplanError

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
        try:
            return super().invoke(ctx)
        except ContiplanError as exc:
            fail(exc)
        except KeyboardInterrupt:
            # outputs are written to temporary names and renamed, so nothing is left half-done
            click.echo("contiplan: interrupted", err=True)
            raise SystemExit(EXIT_INTERRUPTED) from None

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(name for name in COMMANDS if _module_exists(name))

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in COMMANDS or not _module_exists(name):
            return None
        module, _, attribute = COMMANDS[name].partition(":")
        return getattr(importlib.import_module(module), attribute)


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
