"""The insertion stage's shaft (SPEC §14): its axis, and distances between straight pieces.

With an insertion stage the body includes the rigid shaft from ``(0, 0, min)`` to the
segments' base ``(0, 0, s)``: a straight tube of radius d along the base's z axis that only
grows with s (how far it may grow in a scene: :mod:`contiplan.planning.stage_limit`).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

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
    point): the closest points by the clamped closed form (Ericson, Real-Time Collision
    Detection, 5.1.9)."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e, f = float(d1 @ d1), float(d2 @ d2), float(d2 @ r)
    if a <= 1e-18 and e <= 1e-18:
        return float(np.linalg.norm(r))
    if a <= 1e-18:
        s, t = 0.0, min(max(f / e, 0.0), 1.0)
    else:
        c = float(d1 @ r)
        if e <= 1e-18:
            s, t = min(max(-c / a, 0.0), 1.0), 0.0
        else:
            b = float(d1 @ d2)
            denom = a * e - b * b
            s = min(max((b * f - c * e) / denom, 0.0), 1.0) if denom > 1e-18 else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                s, t = min(max(-c / a, 0.0), 1.0), 0.0
            elif t > 1.0:
                s, t = min(max((b - c) / a, 0.0), 1.0), 1.0
    return float(np.linalg.norm(p0 + s * d1 - (q0 + t * d2)))
