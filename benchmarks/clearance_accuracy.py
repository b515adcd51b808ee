"""How far the reported clearance is from the true one, per shape: the wall cases of the tests
(a straight robot beside each shape at true gaps of 0.2-5 mm) through the library's exact
clearance (``Scene.clearance``), a problem's (``Problem.clearance``: what ``fk``, ``show`` and
the start and goal checks report) and the compiled kernels' (what the planners' searches
use; a shape packed as grids is a lower bound within the grid's error there).

Usage: ``python3 benchmarks/clearance_accuracy.py`` (run from the repository root).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from contiplan.planning.potential import PotentialField  # noqa: E402
from contiplan.planning.problem import Problem  # noqa: E402
from contiplan.scene.obstacles import Scene  # noqa: E402
from tests.test_exact_clearance import GAPS, Q0, STRAIGHT, _walls  # noqa: E402


def main() -> None:
    print(
        f"{'shape':18s} {'library':>10s} {'Problem':>10s} {'kernels':>10s}"
        "   worst |reported - true|"
    )
    for name in _walls(1.0):
        exact, queried, compiled = [], [], []
        for gap in GAPS:
            wall, _ = _walls(gap)[name]
            scene = Scene([], [wall])
            exact.append(abs(scene.clearance(STRAIGHT, Q0) - gap))
            problem = Problem(STRAIGHT, scene, PotentialField(), Q0, np.zeros(3))
            queried.append(abs(problem.clearance(Q0) - gap))
            compiled.append(abs(problem.kernel.clearance(Q0) - gap))
        figures = " ".join(f"{max(v):7.4f} mm" for v in (exact, queried, compiled))
        print(f"{name:18s} {figures}")


if __name__ == "__main__":
    main()
