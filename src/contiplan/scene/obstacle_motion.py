"""How an obstacle moves: its position at any time, and the fastest it goes.

An obstacle's ``center`` is where it is at t = 0; its motion gives the rest. A motion is
either a constant velocity [mm/s] or waypoints ``[t_s, x, y, z]`` (linear in between, held
at the ends). Every motion is also a *track* for compiled code: knots (times, points) with a
velocity before the first knot and after the last (see :meth:`Motion.track`), which the
space-time collision check (:mod:`contiplan.dynamic.spacetime_check`) evaluates without Python.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.errors import InputError, within
from contiplan.validate import vector

#: A waypoint track whose position at t = 0 is farther than this [mm] from the obstacle's
#: ``center`` contradicts it.
CENTER_TOLERANCE = 1e-6

Track = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]


class Motion:
    """The base of obstacle motions: a position at every time [s] given the centre at t = 0."""

    def position(self, center: ArrayLike, t: ArrayLike) -> NDArray[np.float64]:
        """Position [mm], shape (..., 3), at times t [s] of shape (...)."""
        times, points, before, after = self.track(center)
        return track_position(times, points, before, after, t)

    @property
    def max_speed(self) -> float:
        """The fastest the obstacle ever moves [mm/s]."""
        raise NotImplementedError

    def track(self, center: ArrayLike) -> Track:
        """``(times (K,), points (K, 3), before (3,), after (3,))``: knots [s], [mm] and the
        velocities [mm/s] before the first knot and after the last."""
        raise NotImplementedError

    def to_dict(self) -> dict[str, list]:
        """The ``motion`` table as a scenario file holds it."""
        raise NotImplementedError


@dataclass(frozen=True)
class ConstantVelocity(Motion):
    """``motion = { velocity = [vx, vy, vz] }`` [mm/s]: the centre moves on a line, for ever."""

    velocity: tuple[float, float, float]

    def __post_init__(self) -> None:
        object.__setattr__(self, "velocity", vector("velocity", self.velocity, 3))

    @property
    def max_speed(self) -> float:
        return math.hypot(*self.velocity)

    def track(self, center: ArrayLike) -> Track:
        v = np.asarray(self.velocity, dtype=float)
        return np.zeros(1), np.asarray(center, dtype=float).reshape(1, 3), v, v.copy()

    def to_dict(self) -> dict[str, list]:
        return {"velocity": list(self.velocity)}


@dataclass(frozen=True)
class Waypoints(Motion):
    """``motion = { waypoints = [[t, x, y, z], ...] }``: rows [s, mm], times increasing;
    linear in between, held before the first row and after the last."""

    rows: tuple[tuple[float, ...], ...]

    def __post_init__(self) -> None:
        if isinstance(self.rows, str | bytes) or not hasattr(self.rows, "__len__"):
            raise InputError("waypoints", self.rows, "must be a list of [t, x, y, z] rows")
        if len(self.rows) == 0:
            raise InputError("waypoints", [], "must hold at least one [t, x, y, z] row")
        rows = tuple(vector(f"waypoints[{i}]", r, 4) for i, r in enumerate(self.rows))
        for i in range(1, len(rows)):
            if not rows[i][0] > rows[i - 1][0]:
                raise InputError(
                    f"waypoints[{i}][0]", rows[i][0],
                    f"times must increase (the row before is at t = {rows[i - 1][0]:g} s)",
                )  # fmt: skip
        object.__setattr__(self, "rows", rows)

    @property
    def max_speed(self) -> float:
        a = np.asarray(self.rows, dtype=float)
        if len(a) < 2:
            return 0.0
        return float(np.max(np.linalg.norm(np.diff(a[:, 1:], axis=0), axis=1) / np.diff(a[:, 0])))

    def track(self, center: ArrayLike) -> Track:
        a = np.asarray(self.rows, dtype=float)
        return a[:, 0].copy(), a[:, 1:].copy(), np.zeros(3), np.zeros(3)

    def to_dict(self) -> dict[str, list]:
        return {"waypoints": [list(r) for r in self.rows]}

    def check_center(self, center: ArrayLike) -> None:
        """InputError unless the track is at ``center`` [mm] at t = 0."""
        at0 = self.position(center, 0.0)
        if np.linalg.norm(at0 - np.asarray(center, dtype=float)) > CENTER_TOLERANCE:
            shown = [round(float(v), 6) for v in at0]
            expected = np.asarray(center, dtype=float).tolist()
            raise InputError("motion.waypoints", shown, "is the position at t = 0, which must "
                             f"be the obstacle's center {expected}")  # fmt: skip


def motion_from_dict(table: object) -> Motion:
    """A motion from its ``motion`` table: exactly one of ``velocity`` or ``waypoints``."""
    if not isinstance(table, dict):
        raise InputError("motion", table, "must be a table: { velocity = [...] } or "
                         "{ waypoints = [[t, x, y, z], ...] }")  # fmt: skip
    keys = sorted(table)
    if keys == ["velocity"]:
        return within("motion", lambda: ConstantVelocity(table["velocity"]))
    if keys == ["waypoints"]:
        return within("motion", lambda: Waypoints(table["waypoints"]))
    unknown = [k for k in keys if k not in ("velocity", "waypoints")]
    if unknown:
        raise InputError(f"motion.{unknown[0]}", table[unknown[0]],
                         "unknown field (known: velocity, waypoints)")  # fmt: skip
    raise InputError("motion", table, "must hold exactly one of velocity or waypoints")


def track_position(
    times: NDArray, points: NDArray, before: NDArray, after: NDArray, t: ArrayLike
) -> NDArray[np.float64]:
    """Position [mm], shape (..., 3), of a track (:meth:`Motion.track`) at times t [s]."""
    t = np.asarray(t, dtype=float)
    flat = t.reshape(-1)
    out = np.empty((flat.size, 3))
    for axis in range(3):
        out[:, axis] = np.interp(flat, times, points[:, axis])
    early, late = flat < times[0], flat > times[-1]
    out[early] += (flat[early] - times[0])[:, None] * before
    out[late] += (flat[late] - times[-1])[:, None] * after
    return out.reshape(t.shape + (3,))
