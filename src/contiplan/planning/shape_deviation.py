"""Shape deviation of a deployment: how far the body strays from the curve its tip
has traced.

The traced curve at a moment is the body as it stood at the start (the stage's shaft, then
the segments' backbone, base to tip) followed by every position the tip has passed through
since. The deviation at that moment is the largest distance from a point of the body
(shaft and backbone, sampled) to that curve; over a motion, its mean (over time) and its
maximum. A body that follows the leader perfectly has deviation 0: every point of it is
where the tip once was.

This is a measurement, computed from the numpy forward kinematics and nothing of the
planner's. Distances are to the traced polyline, found with a k-d tree over the curve
resampled every ``SPACING`` mm and refined on the two pieces beside the nearest vertex:
each is the distance to some point of the curve, so the deviation is never underestimated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.planning.dense_check import JOINT_STEP, dense_path, dense_times
from contiplan.planning.trajectory import joint_units
from contiplan.robot.backbone import backbone_samples, segment_distances
from contiplan.robot.kinematics import Robot
from contiplan.robot.shaft import shaft_points

#: Resampling step [mm] of the traced curve.
SPACING = 0.25
#: Largest joint step [rad] between the motion's samples (a stage's mm scaled by
#: :func:`contiplan.planning.trajectory.joint_units`): the tip moves about L times this between
#: them.
STEP = 5 * JOINT_STEP
#: Backbone samples per disk-to-disk piece, and spacing [mm] of the shaft's samples.
PER_PIECE = 4
SHAFT_SPACING = 2.0


@dataclass(frozen=True)
class Deviation:
    """Shape deviation of a motion [mm]: ``mean`` over time and ``max``; ``per_sample`` (n,)
    the deviation at each sample of the motion."""

    mean: float
    max: float
    per_sample: NDArray[np.float64]

    def to_json(self) -> dict[str, float]:
        """``{"mean": ..., "max": ...}`` [mm], as ``plan --json`` prints it."""
        return {"mean": self.mean, "max": self.max}


def shape_deviation(robot: Robot, motion: ArrayLike) -> Deviation:
    """The shape deviation of ``motion`` (n, dof): configurations in time order, close
    enough that the tip's path between them is a straight line (use :func:`path_deviation`
    for a waypoint path)."""
    qs = np.atleast_2d(robot.check_configuration(motion))
    tips = backbone_samples(robot, qs[:, None, :], 1)[:, 0, -1, :]
    start = _body(robot, qs[0])
    # the traced curve: the start's body, then the tip's positions; each vertex knows the
    # sample from which on it has been traced
    vertices = np.vstack([start, tips[1:]])
    since = np.concatenate([np.zeros(len(start), int), np.arange(1, len(qs))])
    points, traced = _resample(vertices, since)
    from scipy.spatial import cKDTree

    tree = cKDTree(points)
    out = np.empty(len(qs))
    for i, q in enumerate(qs):
        out[i] = _farthest(_body(robot, q), points, traced, tree, i)
    return Deviation(float(out.mean()), float(out.max()), out)


def path_deviation(robot: Robot, path: ArrayLike) -> Deviation:
    """:func:`shape_deviation` of a waypoint path (n, dof), straight in joint space between
    its waypoints, sampled every ``STEP``."""
    return shape_deviation(robot, dense_path(path, STEP, joint_units(robot)))


def trajectory_deviation(robot: Robot, trajectory) -> Deviation:
    """:func:`shape_deviation` of a timed trajectory (a :class:`contiplan.planning.trajectory.
    Trajectory`), sampled every ``STEP``."""
    return shape_deviation(
        robot, trajectory.angles(dense_times(trajectory, STEP, joint_units(robot)))
    )


def _body(robot: Robot, q: NDArray) -> NDArray:
    """Points [mm] along the shaft and the segments' backbone, base to tip, shape (P, 3)."""
    shaft = shaft_points(robot, float(robot.insertion_of(q)), SHAFT_SPACING)
    return np.vstack([shaft, backbone_samples(robot, q, PER_PIECE)])


def _resample(vertices: NDArray, since: NDArray) -> tuple[NDArray, NDArray]:
    """The polyline through vertices (M, 3) with every piece cut into steps of at most
    SPACING; each point carries the sample from which on the piece ending there is traced."""
    pieces, stamps = [vertices[:1]], [since[:1]]
    for a, b, t in zip(vertices[:-1], vertices[1:], since[1:], strict=True):
        count = max(1, math.ceil(float(np.linalg.norm(b - a)) / SPACING))
        w = np.linspace(0.0, 1.0, count + 1)[1:, None]
        pieces.append(a + w * (b - a))
        stamps.append(np.full(count, t))
    return np.concatenate(pieces), np.concatenate(stamps)


def _farthest(body: NDArray, points: NDArray, traced: NDArray, tree: Any, i: int) -> float:
    """The largest distance [mm] from the body's points to the curve traced by sample i."""
    known = int(np.searchsorted(traced, i, side="right"))  # the points traced so far
    _, nearest = tree.query(body)
    late = nearest >= known
    if np.any(late):  # nearest to a part traced later: search the part traced so far
        from scipy.spatial import cKDTree

        _, nearest[late] = cKDTree(points[:known]).query(body[late])
    best = np.linalg.norm(points[nearest] - body, axis=1)
    for a in (nearest - 1, nearest):  # the pieces before and after the nearest point
        b = a + 1
        ok = (a >= 0) & (b < known)
        if np.any(ok):
            pieces = segment_distances(body[ok], points[a[ok]], points[b[ok]])
            best[ok] = np.minimum(best[ok], pieces)
    return float(best.max())
