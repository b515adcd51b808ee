"""The workspace the joint limits allow: how close the tip can come to a point.

The total length of the robot bounds its reach, but joint limits can shrink the workspace
far inside that sphere (bends limited to a few degrees cannot curl the tip back to the
side). :func:`closest_reach` answers numerically, obstacles not counted: it samples
configurations uniformly within the limits, then refines the best few by bounded least
squares on the tip's error. A distance it finds is one the robot can achieve (the
configuration is returned); the search can miss a better one, so "outside" is the finding
of a thorough search, not a proof.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.robot.kinematics import Robot, tip

#: Configurations sampled within the limits.
SAMPLES = 4096
#: The best samples refined by least squares.
STARTS = 8


@dataclass(frozen=True)
class Reach:
    """The closest the tip was found to come to a point.

    Attributes:
        distance_mm: |tip - point| [mm] at ``angles``.
        angles: the configuration, within the joint limits, shape (dof,) [rad] (a stage's s
            [mm] first).
        tip: its tip [mm], shape (3,).
    """

    distance_mm: float
    angles: NDArray[np.float64]
    tip: NDArray[np.float64]


def closest_reach(
    robot: Robot,
    point: ArrayLike,
    enough: float = 1e-6,
    samples: int = SAMPLES,
    starts: int = STARTS,
    seed: int = 0,
) -> Reach:
    """The closest the tip comes to ``point`` [mm] within the robot's joint limits (see the
    module docstring); deterministic for a given ``seed``.

    Args:
        robot: the robot; its ``lower``/``upper`` limits bound the search.
        point: the point [mm], 3 values.
        enough: stop as soon as the tip is found this close [mm].
        samples: configurations sampled uniformly within the limits.
        starts: how many of the best samples are refined.
        seed: seed of the sampling's generator.
    """
    from scipy.optimize import least_squares

    target = np.asarray(point, dtype=float).reshape(3)
    lo, hi = robot.lower, robot.upper
    rng = np.random.default_rng(seed)
    q = lo + (hi - lo) * rng.random((samples, robot.dof))
    q[0] = np.clip(np.zeros(robot.dof), lo, hi)  # the straight robot (retracted on a stage)
    gaps = np.linalg.norm(tip(robot, q) - target, axis=1)
    order = np.argsort(gaps)[:starts]
    best = Reach(float(gaps[order[0]]), q[order[0]].copy(), tip(robot, q[order[0]]))
    free = hi > lo  # coordinates fixed by equal limits stay as they are
    if not free.any() or best.distance_mm <= enough:
        return best
    for start in q[order]:

        def error(x: NDArray[np.float64], start: NDArray[np.float64] = start) -> NDArray:
            full = start.copy()
            full[free] = x
            return tip(robot, full) - target

        found = least_squares(error, start[free], bounds=(lo[free], hi[free]), xtol=1e-10,
                              ftol=1e-10, max_nfev=200)  # fmt: skip
        full = start.copy()
        full[free] = np.clip(found.x, lo[free], hi[free])
        reached = tip(robot, full)
        gap = float(np.linalg.norm(reached - target))
        if gap < best.distance_mm:
            best = Reach(gap, full, reached)
        if best.distance_mm <= enough:
            break
    return best
