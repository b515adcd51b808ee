"""The insertion stage's shaft: its axis, and distances between straight pieces.

With an insertion stage the body includes the rigid shaft from ``(0, 0, min)`` to the
segments' base ``(0, 0, s)``: a straight tube of radius d along the base's z axis that only
grows with s (how far it may grow in a scene: :mod:`contiplan.planning.stage_limit`).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from contiplan.robot.backbone import segment_pair_distances
from contiplan.robot.kinematics import Robot

#: Spacing [mm] of the samples along the stage's axis.
SHAFT_STEP = 0.5


def shaft_points(robot: Robot, s: float, step: float = SHAFT_STEP) -> NDArray[np.float64]:
    """Points [mm] along the shaft's axis at insertion s, at most ``step`` apart, shape (n, 3)
    (none without a stage or at s = min)."""
    if robot.insertion is None or s <= robot.insertion[0]:
        return np.empty((0, 3))
    low = robot.insertion[0]
    z = np.linspace(low, s, max(2, math.ceil((s - low) / step) + 1))
    return np.column_stack([np.zeros_like(z), np.zeros_like(z), z])


def segment_distance(p0: NDArray, p1: NDArray, q0: NDArray, q1: NDArray) -> float:
    """Distance [mm] between the segments p0-p1 and q0-q1 (each (3,); a segment may be a
    point)."""
    return float(
        segment_pair_distances(
            np.asarray(p0, dtype=float),
            np.asarray(p1, dtype=float),
            np.asarray(q0, dtype=float),
            np.asarray(q1, dtype=float),
        )
    )
