"""Kernels compiled ahead of time: what ``contiplan.bench.precompile`` runs covers what the commands
run, and numba takes a cache written in one folder from another (how setup.py ships the
kernels compiled at build time inside the installed package)."""

from __future__ import annotations

import json
import os
import pickle
import shutil
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numba
import pytest

from contiplan.bench.dynamic_suites import load_dynamic_suite
from contiplan.cli import COMPILING
from contiplan.io.scenario_files import save_scenario

ROOT = Path(__file__).resolve().parents[1]

#: compile_kernels(), then the commands a user runs first, in the same process. Prints the
#: compiled functions' signatures (compiled or loaded from the cache: either way, in memory)
#: that the commands needed and compile_kernels() had not: numba's disk cache does not hide
#: a missing one.
COVERAGE = """
    import contextlib, io, json, sys
    from numba.core.dispatcher import Dispatcher
    from contiplan.cli import main
    import contiplan.bench.precompile as precompile

    precompile.STEPS = precompile.STEPS[:len(precompile.STEPS) - DROP]

    def signatures():
        return {f"{name}.{attr}{sig}" for name, module in list(sys.modules.items())
                if name.startswith("contiplan") for attr, value in vars(module).items()
                if isinstance(value, Dispatcher) for sig in value.overloads}

    precompile.compile_kernels()
    before = signatures()
    for args in COMMANDS:
        with contextlib.redirect_stdout(io.StringIO()):
            try:
                main(args, standalone_mode=False)
            except SystemExit:
                pass
    print(json.dumps(sorted(signatures() - before)))
"""


def _uncovered(commands: list[list[str]], cwd: Path, drop: int = 0) -> list[str]:
    """The signatures ``commands`` needed that compile_kernels() (without its last ``drop``
    steps) did not load."""
    code = f"COMMANDS = {commands!r}\nDROP = {drop}\n" + textwrap.dedent(COVERAGE)
    done = subprocess.run([sys.executable, "-c", code], cwd=cwd, timeout=1200,
                          capture_output=True, text=True)  # fmt: skip
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.splitlines()[-1])


def test_the_precompiled_kernels_cover_the_commands(tmp_path):
    """Every planner, a robot with three segments, box obstacles, fk, ik, tracking, the
    closed loop and a bench run: nothing left to compile after compile_kernels()."""
    dynamic = tmp_path / "dynamic.json"
    save_scenario(load_dynamic_suite("dynamic-100")[1], dynamic)
    commands = [
        ["plan", "paper-double", "--json"],
        ["plan", "shelf", "--json"],
        *(["plan", "paper-single", "--planner", name, "--json"]
          for name in ("bas-apf-paper", "apf-traverse", "rrt-connect")),
        ["fk", "paper-double", "--angles", "0.3,0.1,0.2,-1.0"],
        ["ik", "paper-double"],
        ["track", "paper-single", "--json"],
        ["dynamic", str(dynamic), "--duration", "1", "--json"],
        ["bench", "random-3seg", "--workers", "1", "--json"],
    ]  # fmt: skip
    assert _uncovered(commands, tmp_path) == []


def test_the_coverage_check_sees_a_missing_step(tmp_path):
    """Without its last step (the dynamic replanner), compile_kernels() leaves the closed
    loop's functions to the command: the check above would fail."""
    dynamic = tmp_path / "dynamic.json"
    save_scenario(load_dynamic_suite("dynamic-100")[1], dynamic)
    missing = _uncovered([["dynamic", str(dynamic), "--duration", "1", "--json"]], tmp_path, 1)
    assert any("spacetime_check" in name for name in missing), missing


MODULE = """
import numba

@numba.njit(cache=True)
def twice(x):
    return 2.0 * x
"""

#: Imports the module, calls it, and prints how many functions numba compiled.
CALL = """
    import numba.core.event as event
    compiled = []

    class Record(event.Listener):
        def on_start(self, e):
            compiled.append(e)
        def on_end(self, e):
            pass

    event.register("numba:compile", Record())
    import kernelmod
    assert kernelmod.twice(2.0) == 4.0
    print(len(compiled))
"""


def test_a_cache_written_in_the_build_folder_serves_the_installed_copy(tmp_path):
    """The build compiles the kernels in its own copy of the package; the installed copy is
    another folder, its files written later. numba keys its cache on the source's content,
    so the copy loads the cache instead of compiling (and compiles once a source changes)."""
    build, installed = tmp_path / "build", tmp_path / "site"
    build.mkdir()
    (build / "kernelmod.py").write_text(MODULE)
    # the cache beside the sources, as in an installed package (no NUMBA_CACHE_DIR)
    env = {key: value for key, value in os.environ.items() if key != "NUMBA_CACHE_DIR"}
    env["PYTHONDONTWRITEBYTECODE"] = "1"

    def run(folder: Path) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-c", textwrap.dedent(CALL)], cwd=tmp_path,
                              capture_output=True, text=True, timeout=600,
                              env={**env, "PYTHONPATH": str(folder)})  # fmt: skip

    first = run(build)
    assert first.returncode == 0, first.stderr
    assert first.stdout.split() == ["1"]
    assert list((build / "__pycache__").glob("*.nbi"))

    shutil.copytree(build, installed, copy_function=shutil.copy)  # new files, new times
    loaded = run(installed)
    assert loaded.returncode == 0, loaded.stderr
    assert loaded.stdout.split() == ["0"]

    (installed / "kernelmod.py").write_text(MODULE.replace("2.0 * x", "x + x"))
    changed = run(installed)
    assert changed.returncode == 0, changed.stderr
    assert changed.stdout.split() == ["1"]


def test_an_installed_wheel_plans_without_compiling(tmp_path):
    """pip builds the wheel in its isolated environment (setup.py compiles the kernels into
    it); installed, its first plan compiles nothing."""
    source = tmp_path / "source"
    shutil.copytree(ROOT / "src", source / "src", ignore=shutil.ignore_patterns(
        "__pycache__", "*.egg-info"))  # fmt: skip
    for name in ("pyproject.toml", "setup.py", "README.md"):
        shutil.copy(ROOT / name, source / name)
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w",
                            str(tmp_path / "wheels"), str(source)], capture_output=True,
                           text=True, timeout=1800)  # fmt: skip
    assert build.returncode == 0, build.stderr
    (wheel,) = (tmp_path / "wheels").glob("contiplan-*.whl")
    with zipfile.ZipFile(wheel) as archive:
        indexes = [name for name in archive.namelist() if name.endswith(".nbi")]
        assert any("bas_apf._bas_loop" in name for name in indexes), indexes
        with archive.open(indexes[0]) as handle:
            built_with = pickle.load(handle)
    if built_with != numba.__version__:
        pytest.skip(f"pip built with numba {built_with}, this environment has "
                    f"{numba.__version__}: the cache cannot apply here")  # fmt: skip

    site = tmp_path / "site"
    install = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q",
                              "--target", str(site), str(wheel)], capture_output=True,
                             text=True, timeout=600)  # fmt: skip
    assert install.returncode == 0, install.stderr
    env = {key: value for key, value in os.environ.items() if key != "NUMBA_CACHE_DIR"}
    env |= {"PYTHONPATH": str(site), "HOME": str(tmp_path)}
    where = subprocess.run(
        [sys.executable, "-c", "import contiplan; print(contiplan.__file__)"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert Path(where.stdout.strip()).is_relative_to(site), where  # the wheel's, not ours
    plan = subprocess.run([sys.executable, "-m", "contiplan", "plan", "paper-single", "--json"],
                          cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=600)  # fmt: skip
    assert plan.returncode == 0, plan.stderr
    assert json.loads(plan.stdout)["status"] == "reached"
    assert COMPILING not in plan.stderr
