"""Can the kernels be compiled ahead of time, and what would a command then wait for?

A warm ``contiplan plan`` spends about a second importing numba and loading its cached
kernels, before any planning. This probe compiles one real entry point, the clearance of a
configuration (the model read back from its wire form, every shape's gap refined, as
:meth:`contiplan.kernels.kernel.Kernel.clearance` does), into an extension module with
numba's ahead-of-time compiler (``numba.pycc``, which needs a C compiler), for the argument
types of ``paper-single``. It then reports:

- the compile time;
- the largest difference from the just-in-time kernel over random configurations within the
  joint limits;
- the wall time of a new process that calls the module (numpy and the module only: numba is
  not imported), beside one that calls the same kernel from numba's cache.

Usage::

    PYTHONPATH=src python3 benchmarks/aot_probe.py [--configurations 200]
"""

from __future__ import annotations

import argparse
import os
import pickle
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numba
import numpy as np
from numba.pycc import CC

from contiplan.io.scenario_files import load_scenario
from contiplan.kernels.kernel import Work, segment_clearances_at
from contiplan.kernels.model import model_of
from contiplan.planning.problem import Problem

MODULE = "contiplan_aot_probe"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--configurations", type=int, default=200)
    args = parser.parse_args()
    problem = Problem.from_scenario(load_scenario("paper-single"))
    kernel = problem.kernel
    members = (*kernel.work, *_leaves(kernel.wired))
    with tempfile.TemporaryDirectory() as folder:
        started = time.perf_counter()
        module = _compile(np.zeros(problem.robot.dof), members, kernel.wired, Path(folder))
        compiled = time.perf_counter() - started
        rng = np.random.default_rng(0)
        worst = 0.0
        for _ in range(args.configurations):
            q = rng.uniform(problem.lower, problem.upper)
            worst = max(worst, abs(module.clearance(q, *members) - kernel.clearance(q)))
        np.save(Path(folder) / "args.npy", np.array((q, *members), dtype=object))
        # the just-in-time entry point takes the model wired (nested tuples), as Kernel does
        with open(Path(folder) / "wired.pkl", "wb") as file:
            pickle.dump((q, *kernel.work, kernel.wired), file)
        load = "import numpy as np; a = np.load('args.npy', allow_pickle=True); "
        aot = _fresh_call(folder, load + f"import {MODULE} as m; m.clearance(*a)")
        jit = _fresh_call(folder, "import pickle; a = pickle.load(open('wired.pkl', 'rb')); "
                                  "from contiplan.kernels.kernel import _clearance_py; "
                                  "_clearance_py(*a)")  # fmt: skip
    print(f"compiled ahead of time in {compiled:.1f} s")
    print(f"largest |ahead of time - just in time| over {args.configurations} "
          f"configurations: {worst:.3g} mm")  # fmt: skip
    print(f"a new process calling the module: {aot:.3f} s")
    print(f"a new process calling the cached just-in-time kernel (numba): {jit:.3f} s")


def _leaves(wired: tuple) -> list:
    """The arrays and numbers of a wired model, depth first."""
    return [leaf for part in wired
            for leaf in (_leaves(part) if isinstance(part, tuple) else [part])]  # fmt: skip


def _nested(wired: tuple, names: list[str]) -> str:
    """Source of the wired model's nesting with ``names`` for its leaves, in order."""
    parts = [_nested(part, names) if isinstance(part, tuple) else names.pop(0) for part in wired]
    return f"({', '.join(parts)},)"


def _compile(q: np.ndarray, members: tuple, wired: tuple, folder: Path):
    """The extension module with ``clearance(q, disks, segs, joints, *leaves)`` (the wired
    model's leaves), built in ``folder``."""
    names = [f"m{i}" for i in range(len(members))]
    # pycc exports fixed signatures: the model's leaves are spelled out, nested back inside
    source = (
        f"def clearance(q, {', '.join(names)}):\n"
        f"    model = model_of({_nested(wired, names[3:])})\n"
        "    clear = np.empty(model.body.lengths.shape[0])\n"
        f"    return segment_clearances_at(q, model, Work({', '.join(names[:3])}), clear, np.inf)\n"
    )
    scope = {"model_of": model_of, "Work": Work, "np": np,
             "segment_clearances_at": segment_clearances_at}  # fmt: skip
    exec(source, scope)
    cc = CC(MODULE)
    cc.output_dir = str(folder)
    signature = numba.float64(*(numba.typeof(a) for a in (q, *members)))
    cc.export("clearance", signature)(scope["clearance"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # pycc's pending deprecation
        cc.compile()
    sys.path.insert(0, str(folder))
    return __import__(MODULE)


def _fresh_call(folder: str, code: str) -> float:
    """Wall time [s] of a new Python process that runs ``code`` in ``folder`` (median of 3)."""
    paths = [
        folder,
        *(os.path.abspath(p) for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p),
    ]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(paths)}
    times = []
    for _ in range(3):
        started = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True, cwd=folder, env=env)
        times.append(time.perf_counter() - started)
    return float(np.median(times))


if __name__ == "__main__":
    main()
