"""Timed joint-space motions: quintic splines and rest-to-rest blends through
configurations, at rest at both ends.

A :class:`Trajectory` is what a plan delivers: its exact knots, points and method are what
plan records keep, and :func:`rebuild` makes the same motion again from them.
:func:`sample` gives ``plan --json``'s ``trajectory`` object. Making a *collision-free* trajectory
out of a planner's path is :mod:`contiplan.planning.smoothing`'s job; nothing here knows the
obstacles (so reading or drawing a saved plan needs no planner and no compiled code).

Configurations are the robot's (``dof`` values): with an insertion stage the
first is the stage's s [mm], the rest the attitude angles [rad]. Speeds that mix the two are
measured in :func:`joint_units`: s divided by the robot's length, the unit in which a
stage move shifts the tip as much as a rad of bend can (the IK's scaling too).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.errors import InputError
from contiplan.robot.cables import cable_length_changes
from contiplan.robot.kinematics import Robot, tip

if TYPE_CHECKING:
    from scipy.interpolate import BSpline


@dataclass(frozen=True)
class Trajectory:
    """A timed joint-space motion.

    Attributes:
        knots: times [s], shape (m,), of the configurations it passes exactly.
        points: those configurations, shape (m, dof): [rad], with the insertion s [mm]
            first when the robot has a stage.
        spline: the motion q(t), a callable with ``derivative()``, on [0, duration].
        method: ``"quintic-spline"`` (C4) or ``"quintic-blend"`` (rest at every knot, C2).
    """

    knots: NDArray[np.float64]
    points: NDArray[np.float64]
    spline: BSpline | _Blend
    method: str

    @property
    def duration(self) -> float:
        """Length of the motion [s]."""
        return float(self.knots[-1])

    def angles(self, t: ArrayLike) -> NDArray[np.float64]:
        """Configurations, shape (..., dof), at times t [s] (clipped to the motion)."""
        return self.spline(np.clip(np.asarray(t, dtype=float), 0.0, self.duration))

    def velocity(self, t: ArrayLike) -> NDArray[np.float64]:
        """Joint velocities [rad/s; mm/s for s], shape (..., dof)."""
        return self._speeds(np.clip(np.asarray(t, dtype=float), 0, self.duration))

    def acceleration(self, t: ArrayLike) -> NDArray[np.float64]:
        """Joint accelerations [rad/s^2; mm/s^2 for s], shape (..., dof)."""
        return self._accelerations(np.clip(np.asarray(t, dtype=float), 0, self.duration))

    # made once: a plan's checks and record ask for speeds many times, and each
    # derivative() builds a new spline
    @cached_property
    def _speeds(self) -> BSpline | _Blend:
        return self.spline.derivative(1)

    @cached_property
    def _accelerations(self) -> BSpline | _Blend:
        return self._speeds.derivative(1)

    def times(self, samples: int) -> NDArray[np.float64]:
        """``samples`` evenly spaced times [s] from 0 to the end."""
        return np.linspace(0.0, self.duration, max(int(samples), 2))


@dataclass(frozen=True)
class _Blend:
    """Rest-to-rest quintic blends between consecutive knots (C2; stops at every knot)."""

    knots: NDArray[np.float64]
    points: NDArray[np.float64]
    order: int = 0

    def __call__(self, t: ArrayLike) -> NDArray[np.float64]:
        t = np.asarray(t, dtype=float)
        i = np.clip(np.searchsorted(self.knots, t, side="right") - 1, 0, len(self.knots) - 2)
        h = self.knots[i + 1] - self.knots[i]
        s = (t - self.knots[i]) / h
        delta = self.points[i + 1] - self.points[i]
        if self.order == 0:
            blend = s**3 * (10 - 15 * s + 6 * s**2)
            return self.points[i] + blend[..., None] * delta
        if self.order == 1:
            blend = 30 * s**2 * (1 - s) ** 2 / h
        else:
            blend = 60 * s * (1 - s) * (1 - 2 * s) / h**2
        return blend[..., None] * delta

    def derivative(self, n: int = 1) -> _Blend:
        if self.order + n > 2:
            raise ValueError("blends are differentiated at most twice")
        return _Blend(self.knots, self.points, self.order + n)


def sample(robot: Robot, trajectory: Trajectory, samples: int = 201) -> dict[str, list]:
    """The trajectory at evenly spaced times, as ``plan --json``'s ``trajectory`` object.

    Returns ``{"t": [s], "angles": [[dof]], "cable_length_changes": [[nN]], "tip": [[3]]}``;
    ``angles`` are the configurations as the plan's waypoints are (2N angles, after the
    insertion s when the robot has a stage). With a stage the object also holds
    ``insertion_mm`` [n], the stage's s [mm] at each sample (the same as ``angles[j][0]``);
    without one it is as it always was.
    """
    t = trajectory.times(samples)
    q = trajectory.angles(t)
    out = {
        "t": t.tolist(),
        "angles": q.tolist(),
        "cable_length_changes": cable_length_changes(robot, q).tolist(),
        "tip": tip(robot, q).tolist(),
    }
    if robot.stage:
        out["insertion_mm"] = robot.insertion_of(q).tolist()
    return out


def joint_units(robot: Robot) -> NDArray[np.float64] | None:
    """The unit of each coordinate in which joint speeds are measured, shape (dof,), or None
    without an insertion stage (then every coordinate is an angle and counts as it is).

    The angles count in rad; the stage's s [mm] in units of the robot's straight length: a
    rad of bend moves the tip by up to that length, so a joint speed limit of w rad/s lets
    the stage move at ``w * total_length`` mm/s.
    """
    if not robot.stage:
        return None
    units = np.ones(robot.dof)
    units[0] = robot.total_length
    return units


def still(q: NDArray[np.float64]) -> Trajectory:
    points = np.stack([q, q])
    knots = np.array([0.0, 1e-9])
    return Trajectory(knots, points, _Blend(knots, points), "quintic-blend")


def dedupe(path: NDArray[np.float64]) -> NDArray[np.float64]:
    """Consecutive repeated waypoints removed (a spline cannot pass one point twice)."""
    keep = np.ones(len(path), dtype=bool)
    keep[1:] = np.any(np.abs(np.diff(path, axis=0)) > 1e-12, axis=1)
    return path[keep]


def _knot_times(points: NDArray[np.float64]) -> NDArray[np.float64]:
    """Chord-length times: proportional to the joint-space distance between points."""
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    steps = np.maximum(steps, 1e-9)
    return np.concatenate([[0.0], np.cumsum(steps)])


def _in_units(points: NDArray[np.float64], units: NDArray[np.float64] | None) -> NDArray:
    return points if units is None else points / units


def fit_spline(
    points: NDArray[np.float64], max_speed: float, units: NDArray[np.float64] | None = None
) -> Trajectory:
    """A quintic spline through ``points`` (m, dof), timed so that the fastest coordinate,
    measured in ``units`` (:func:`joint_units`; None: as they are), moves at ``max_speed``."""
    if len(points) < 3:
        return fit_blend(points, max_speed, units)
    scaled = _in_units(points, units)
    # the spline is linear in its data: the scaled points' spline is the scaled spline
    draft = rebuild(_knot_times(scaled), scaled, "quintic-spline")
    speed = np.abs(draft.velocity(np.linspace(0, draft.duration, 40 * len(points)))).max()
    scale = max(speed / max_speed, 1e-12)  # time stretch so the fastest joint hits max_speed
    return rebuild(draft.knots * scale, points, "quintic-spline")


def rebuild(knots: ArrayLike, points: ArrayLike, method: str) -> Trajectory:
    """The trajectory through ``points`` (m, dof) at ``knots`` (m,) [s], by ``method``:
    ``"quintic-spline"`` (C4, at rest at both ends) or ``"quintic-blend"``. Rebuilds a saved
    trajectory exactly (plan records keep knots, points and method)."""
    knots = np.asarray(knots, dtype=float)
    points = np.asarray(points, dtype=float)
    if method == "quintic-blend" or len(points) < 3:
        return Trajectory(knots, points, _Blend(knots, points), "quintic-blend")
    if method != "quintic-spline":
        raise InputError("spline.method", method, "must be quintic-spline or quintic-blend")
    at_rest = ([(1, np.zeros(points.shape[1])), (2, np.zeros(points.shape[1]))],) * 2
    from scipy.interpolate import make_interp_spline  # scipy.interpolate is slow to import

    spline = make_interp_spline(knots, points, k=5, bc_type=at_rest)
    return Trajectory(knots, points, spline, "quintic-spline")


#: Fastest joint acceleration [rad/s^2] of the rest-to-rest blends (the splines at 0.2 rad/s
#: stay below about 0.5 rad/s^2 on the paper's scenarios): without it a short edge would be
#: a jerk that a real robot, or the physics model, cannot follow.
MAX_BLEND_ACCEL = 0.5


def fit_blend(
    points: NDArray[np.float64], max_speed: float, units: NDArray[np.float64] | None = None
) -> Trajectory:
    """Rest-to-rest quintic blends through ``points`` (m, dof), each as short as
    ``max_speed`` and :data:`MAX_BLEND_ACCEL` allow, measured in ``units``
    (:func:`joint_units`; None: as they are)."""
    # a rest-to-rest quintic over a step D in time h peaks at 15/8 D/h in speed and at
    # 10/sqrt(3) D/h^2 in acceleration
    steps = np.abs(np.diff(_in_units(points, units), axis=0)).max(axis=1)
    durations = np.maximum(steps * 15 / 8 / max_speed,
                           np.sqrt(10 / math.sqrt(3) * steps / MAX_BLEND_ACCEL))  # fmt: skip
    durations = np.maximum(durations, 1e-9)
    knots = np.concatenate([[0.0], np.cumsum(durations)])
    return Trajectory(knots, points, _Blend(knots, points), "quintic-blend")
