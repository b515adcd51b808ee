"""How long a new user waits: the install, and the command line's first and warm calls.

Creates a virtual environment, installs this checkout into it with pip (as the README does;
the install compiles the kernels into the package), and times, each with a new HOME:

- the install itself;
- the first ``contiplan plan paper-single --json`` after it (the install's compiled kernels);
- the same on an empty numba cache (``NUMBA_CACHE_DIR`` new): what a machine waits where the
  install's cache does not apply (another numba release or CPU), or after an editable
  install;
- a warm ``contiplan plan paper-single --json`` and ``contiplan --help`` (median of 5);
- ``contiplan demo``, first after the install, then again.

Usage::

    python3 benchmarks/startup.py [--venv DIR] [--skip-demo] [--json]

``--venv DIR`` reuses an environment that already has contiplan installed (no install is
timed, and its "first" calls are not first). Wall times in seconds; the machine's load shows
in them, so quote them with the load (``uptime``) of the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WARM_REPEATS = 5


def install(folder: Path) -> tuple[Path, float]:
    """A new virtual environment in ``folder`` with this checkout installed: its python and
    the install's wall time [s]."""
    venv.EnvBuilder(with_pip=True).create(folder)
    python = folder / "bin" / "python"
    started = time.perf_counter()
    subprocess.run([python, "-m", "pip", "install", "-q", str(ROOT)], check=True)
    return python, time.perf_counter() - started


def timed(command: list[str], env: dict[str, str], cwd: Path) -> float:
    """Wall time [s] of one run of ``command`` (which must succeed)."""
    started = time.perf_counter()
    done = subprocess.run(command, env=env, cwd=cwd, capture_output=True, text=True)
    took = time.perf_counter() - started
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed ({done.returncode}):\n{done.stderr}")
    return took


def fresh_env(base: Path, name: str, empty_cache: bool = False) -> dict[str, str]:
    """The environment of a new user: a new HOME and, with ``empty_cache``, a new, empty
    numba cache instead of the installed package's."""
    home = base / name / "home"
    home.mkdir(parents=True)
    env = {key: value for key, value in os.environ.items() if key != "NUMBA_CACHE_DIR"}
    env["HOME"] = str(home)
    if empty_cache:
        env["NUMBA_CACHE_DIR"] = str(base / name / "numba")
    return env


def measure(python: Path, base: Path, demo: bool) -> dict[str, float]:
    contiplan = [str(python), "-m", "contiplan"]
    plan = [*contiplan, "plan", "paper-single", "--json"]
    out: dict[str, float] = {}
    env = fresh_env(base, "plan")
    out["first_plan_s"] = timed(plan, env, base)
    out["empty_cache_plan_s"] = timed(plan, fresh_env(base, "cold", empty_cache=True), base)
    out["warm_plan_s"] = statistics.median(timed(plan, env, base) for _ in range(WARM_REPEATS))
    out["help_s"] = statistics.median(
        timed([*contiplan, "--help"], env, base) for _ in range(WARM_REPEATS)
    )
    if demo:
        env = fresh_env(base, "demo")
        out["first_demo_s"] = timed([*contiplan, "demo", "--out", "report-1"], env, base)
        out["warm_demo_s"] = timed([*contiplan, "demo", "--out", "report-2"], env, base)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--venv", type=Path, help="reuse this environment (no install)")
    parser.add_argument("--skip-demo", action="store_true", help="time plan and --help only")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    figures: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="contiplan-startup-") as folder:
        base = Path(folder)
        if args.venv:
            python = args.venv / "bin" / "python"
        else:
            print("installing into a fresh environment ...", file=sys.stderr)
            python, figures["install_s"] = install(base / "venv")
        figures.update(measure(python, base, demo=not args.skip_demo))
    figures["load_average_1min"] = os.getloadavg()[0]
    if args.json:
        print(json.dumps(figures))
        return
    for name, value in figures.items():
        print(f"{name:20s} {value:8.2f}")


if __name__ == "__main__":
    main()
