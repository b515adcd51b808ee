"""How far the insertion stage may push before its shaft meets an obstacle.

The shaft (:mod:`contiplan.robot.shaft`) only grows with s, so it needs no check of its own at
every configuration: it is free at every s up to the first height where the z axis comes
within ``d + margin`` of an obstacle, and that height is an upper limit on s, found once per
scene (:func:`shaft_limit`).

The axis is sampled every ``step`` mm; a point's clearance is 1-Lipschitz along the axis, so
where two neighbouring samples clear by more than ``step / 2`` everything between them
clears too. Shapes contribute their ``lower_distance`` (a lower bound), so the limit is
certified, if conservative by up to a step.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from contiplan.robot.kinematics import Robot
from contiplan.robot.shaft import SHAFT_STEP, shaft_points
from contiplan.scene.obstacles import Scene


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
