"""Timed joint-space paths: straight between knots, as a speed-limited kinematic robot runs them.

A :class:`TimedPath` is configurations ``angles`` (n, 2N) [rad] at ``times`` (n,) [s],
straight in joint space in between; equal neighbours are a hold. It is what the online
replanner commits to and what :mod:`contiplan.dynamic.spacetime_check` certifies piece by piece.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True, eq=False)
class TimedPath:
    """Configurations ``angles`` (n, 2N) [rad] at non-decreasing ``times`` (n,) [s]."""

    times: NDArray[np.float64]
    angles: NDArray[np.float64]

    @classmethod
    def hold(cls, q: ArrayLike, t0: float, t1: float) -> TimedPath:
        """Standing at q (2N,) from t0 to t1 [s]."""
        q = np.asarray(q, dtype=float)
        return cls(np.array([t0, max(t0, t1)]), np.stack([q, q]))

    @classmethod
    def through(
        cls, waypoints: ArrayLike, t0: float, speed: float, units: ArrayLike | None = None
    ) -> TimedPath:
        """Waypoints (n, dof) run from t0 [s], each piece as fast as the joint-speed limit
        ``speed`` [rad/s] allows (the slowest joint sets the piece's duration; a coordinate
        counted in its ``units``, :func:`contiplan.planning.trajectory.joint_units`)."""
        w = np.atleast_2d(np.asarray(waypoints, dtype=float))
        scale = 1.0 if units is None else np.asarray(units, dtype=float)
        steps = (np.abs(np.diff(w, axis=0)) / scale).max(axis=1) / speed if len(w) > 1 \
            else np.zeros(0)  # fmt: skip
        keep = np.concatenate([[True], steps > 0])
        w, steps = w[keep], steps[keep[1:]]
        return cls(t0 + np.concatenate([[0.0], np.cumsum(steps)]), w)

    @property
    def start(self) -> float:
        """First time [s]."""
        return float(self.times[0])

    @property
    def end(self) -> float:
        """Last time [s]."""
        return float(self.times[-1])

    @property
    def final(self) -> NDArray[np.float64]:
        """The last configuration (2N,)."""
        return self.angles[-1]

    def at(self, t: float) -> NDArray[np.float64]:
        """Configuration (2N,) at time t [s]; held before the start and after the end."""
        if t <= self.times[0]:
            return self.angles[0].copy()
        if t >= self.times[-1]:
            return self.angles[-1].copy()
        j = int(np.searchsorted(self.times, t, side="right")) - 1
        span = self.times[j + 1] - self.times[j]
        w = 0.0 if span <= 0 else (t - self.times[j]) / span
        return self.angles[j] + w * (self.angles[j + 1] - self.angles[j])

    def between(self, t0: float, t1: float) -> TimedPath:
        """The part from t0 to t1 [s] (t0 <= t1), its ends interpolated, held past the end."""
        inside = (self.times > t0) & (self.times < t1)
        times = np.concatenate([[t0], self.times[inside], [t1]])
        angles = np.concatenate([[self.at(t0)], self.angles[inside], [self.at(t1)]])
        return TimedPath(times, angles)

    def then(self, other: TimedPath) -> TimedPath:
        """This path followed by ``other`` shifted to start at this one's end (its first
        configuration must be this one's last)."""
        shifted = other.times - other.times[0] + self.times[-1]
        return TimedPath(np.concatenate([self.times, shifted[1:]]),
                         np.concatenate([self.angles, other.angles[1:]]))  # fmt: skip

    def delayed(self, wait: float) -> TimedPath:
        """Hold the first configuration for ``wait`` [s], then run this path."""
        if wait <= 0:
            return self
        return TimedPath.hold(self.angles[0], self.start, self.start + wait).then(self)
