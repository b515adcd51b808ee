"""The insertion stage's shaft (SPEC §14): how far the stage may push before the shaft meets
an obstacle.

With an insertion stage the body includes the rigid shaft from ``(0, 0, min)`` to the
segments' base ``(0, 0, s)``: a straight tube of radius d along the base's z axis that only
grows with s. So the shaft needs no check of its own at every configuration: it is free at
every s up to the first height where the z axis comes within ``d + margin`` of an obstacle,
and that height is an upper limit on s, found once per scene (:func:`shaft_limit`).

The axis is sampled every ``step`` mm; a point's clearance is 1-Lipschitz along the axis, so
where two neighbouring samples clear by more than ``step / 2`` everything between them
clears too. Shapes contribute their ``lower_distance`` (a lower bound), so the limit is
certified, if conservative by up to a step.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from contiplan.robot import Robot
from contiplan.scene import Scene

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


def axis_clearance(robot: Robot, scene: Scene, points: NDArray[np.float64]) -> NDArray[np.float64]:
    """Clearance [mm] of the shaft's tube (radius d) at axis points (n, 3), shape (n,)."""
    best = np.full(len(points), np.inf)
    if len(points) == 0:
        return best
    if scene.obstacles:
        gaps = np.linalg.norm(points[:, None, :] - scene.centers, axis=-1) - scene.radii
        best = gaps.min(axis=1)
    for shape in scene.shapes:
        best = np.minimum(best, shape.lower_distance(points))
    return best - robot.body_radius


def shaft_limit(robot: Robot, scene: Scene, margin: float = 0.0, step: float = SHAFT_STEP) -> float:
    """The largest insertion s [mm] (at most the stage's max) at which the shaft clears every
    obstacle by more than ``margin``, certified by the sampling argument above; +inf without
    a stage."""
    if robot.insertion is None:
        return math.inf
    low, high = robot.insertion
    points = shaft_points(robot, high, step)
    spacing = float(points[1, 2] - points[0, 2])
    free = axis_clearance(robot, scene, points) > margin + 0.5 * spacing
    if free.all():
        return high
    first = int(np.argmin(free))  # the first sample that does not clear
    # the shaft up to the sample before it is free; at s = min there is no shaft at all
    return low if first == 0 else float(points[first - 1, 2])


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
