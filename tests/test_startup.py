"""Start-up: ``contiplan --help`` and ``import contiplan`` load none of the numerics, the
listed summaries are the commands' own, and a compile is announced once on stderr."""

from __future__ import annotations

import importlib
import os
import subprocess
import sys

import numpy as np
import pytest
from click.testing import CliRunner

import contiplan
from contiplan import kernels
from contiplan.cli import COMMANDS, COMPILING, SUMMARIES, main, say_compiling

HEAVY = ("numpy", "scipy", "numba", "matplotlib", "pydantic")


def _fresh(code: str, **env: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=600, env={**os.environ, **env})  # fmt: skip


@pytest.mark.parametrize("code", [
    "import contiplan",
    "from click.testing import CliRunner\n"
    "from contiplan.cli import main\n"
    "result = CliRunner().invoke(main, ['--help'])\n"
    "assert result.exit_code == 0 and 'Commands:' in result.output, result.output\n",
])  # fmt: skip
def test_the_package_and_the_help_load_no_numerics(code):
    check = f"import sys\nassert not [m for m in {HEAVY!r} if m in sys.modules], sys.modules\n"
    done = _fresh(code + "\n" + check)
    assert done.returncode == 0, done.stderr


def test_every_public_name_of_the_package_resolves_to_its_home():
    for name in contiplan.__all__:
        value = getattr(contiplan, name)
        module = importlib.import_module(contiplan._HOME_OF[name])
        assert value is getattr(module, name)
    assert set(contiplan.__all__) <= set(dir(contiplan))
    with pytest.raises(AttributeError, match="no_such_name"):
        contiplan.no_such_name  # noqa: B018


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_the_listed_summary_is_the_command_s_own(name):
    module, _, attribute = COMMANDS[name].partition(":")
    command = getattr(importlib.import_module(module), attribute)
    assert SUMMARIES[name] == command.get_short_help_str(limit=10**6)


def test_the_help_lists_every_command_with_its_summary():
    output = CliRunner().invoke(main, ["--help"], terminal_width=400).output
    for name in COMMANDS:
        assert f"  {name} " in output
        assert SUMMARIES[name] in " ".join(output.split())


def test_a_compile_is_announced_once_on_stderr(capsys):
    """numba compiles a new function: the command line's listener says so, once."""
    import numba

    kernels.compile_listeners.append(say_compiling)
    try:
        first = numba.njit(lambda x: x + 1.0)
        second = numba.njit(lambda x: x * 2.0)
        assert first(1.0) == 2.0 and second(np.float64(2.0)) == 4.0
    finally:
        kernels.compile_listeners.clear()
    assert capsys.readouterr().err == f"contiplan: {COMPILING}\n"


def test_the_command_line_announces_a_cold_compile_and_not_a_warm_one(tmp_path):
    """A new numba cache: the first ``fk`` says it is compiling; the next one does not."""
    code = (
        "import sys\n"
        "from contiplan.cli import main\n"
        "sys.argv = ['contiplan', 'fk', 'paper-single', '--angles', '0.1,0,0.2,0']\n"
        "main()\n"
    )
    cache = str(tmp_path / "numba-cache")
    cold = _fresh(code, NUMBA_CACHE_DIR=cache)
    warm = _fresh(code, NUMBA_CACHE_DIR=cache)
    assert cold.returncode == 0 and warm.returncode == 0, cold.stderr + warm.stderr
    assert cold.stderr.count(COMPILING) == 1
    assert COMPILING not in warm.stderr
