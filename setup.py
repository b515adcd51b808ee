"""The build step that compiles contiplan's kernels into the package being installed.

Everything else about the package is declared in pyproject.toml. After setuptools has
copied the package into its build folder, ``python -m contiplan.bench.precompile`` runs
there, and numba writes the compiled kernels into the copy's ``__pycache__`` folders, which
the wheel (and so the installed package) carries. The first command after ``pip install``
then loads the kernels in about a second instead of compiling them for a minute or more.

numba accepts that cache only from the same numba release on the same kind of CPU (it keys
each entry on them and on a hash of the source file); a wheel taken to another machine
compiles on first use instead, exactly as without it. Editable installs skip the step (the
kernels are cached beside the sources on first use), as does ``CONTIPLAN_NO_PRECOMPILE=1``.
If the step fails, the build goes on without the cache and says so.
"""

import os
import subprocess
import sys

from setuptools import setup
from setuptools.command.build_py import build_py


class BuildWithKernels(build_py):
    """setuptools' build_py, then the kernels compiled into the built package."""

    def run(self) -> None:
        super().run()
        if self.editable_mode or os.environ.get("CONTIPLAN_NO_PRECOMPILE"):
            return
        env = {key: value for key, value in os.environ.items() if key != "NUMBA_CACHE_DIR"}
        # in front of pip's own path to the isolated build environment (numba, numpy, ...)
        paths = [os.path.abspath(self.build_lib), os.environ.get("PYTHONPATH", "")]
        env["PYTHONPATH"] = os.pathsep.join(path for path in paths if path)
        env["PYTHONDONTWRITEBYTECODE"] = "1"  # pip compiles the installed sources itself
        done = subprocess.run([sys.executable, "-m", "contiplan.bench.precompile"], env=env)
        if done.returncode != 0:
            print("contiplan: the kernels were not compiled ahead of time; the first command "
                  "will compile them", file=sys.stderr)  # fmt: skip


setup(cmdclass={"build_py": BuildWithKernels})
