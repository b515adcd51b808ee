"""The tracker: the latest observation of each moving obstacle, on the run's clock, and a
constant-velocity prediction from the last two.

A closed-loop planner runs at a control rate; each tick it asks a :class:`Tracker` where the
moving obstacles are. The tracker is fed the
:class:`~contiplan.dynamic.observations.Observation` records of a feed
(:mod:`contiplan.dynamic.feeds`), or of the scenario's own motions, and holds each one back
until its clock (:meth:`Tracker.advance`) passes the observation's ``t``.
"""

from __future__ import annotations

import heapq

import numpy as np

import contiplan.validate as validate
from contiplan.dynamic.observations import Observation
from contiplan.errors import InputError


class Tracker:
    """The latest observation of each moving obstacle, and a constant-velocity prediction.

    The tracker has a clock (:attr:`now` [s], starting at 0). An observation is *applied*
    (becomes the obstacle's latest) once the clock reaches its ``t``; one from the future is
    held back until :meth:`advance` moves the clock past it. For each obstacle the velocity
    [mm/s] is the finite difference of its last two applied observations (zero until there
    are two), and :meth:`position` extrapolates the latest centre with it.

    Args:
        n_obstacles: how many moving obstacles (ids ``0 .. n_obstacles - 1``).
        stale_after: age [s] beyond which an obstacle counts as stale (:meth:`stale`).
        max_pending: most observations held back for the future; one more is dropped and
            counted in :attr:`overflowed` (a bound on memory against a flood).

    Attributes:
        out_of_order: observations dropped because they were no newer than the latest (or a
            held-back one) of the same obstacle.
        overflowed: future observations dropped because ``max_pending`` were held already.

    Raises:
        InputError: ``n_obstacles`` not a whole number >= 1, ``stale_after`` not finite > 0.
    """

    def __init__(
        self, n_obstacles: int, stale_after: float, *, max_pending: int = 1_000_000
    ) -> None:
        self.n_obstacles = validate.count("n_obstacles", n_obstacles)
        self.stale_after = validate.positive("stale_after", stale_after, "s")
        self.max_pending = validate.count("max_pending", max_pending, minimum=0)
        self.out_of_order = 0
        self.overflowed = 0
        m = self.n_obstacles
        self._now = 0.0
        self._t = np.full(m, -np.inf)
        self._center = np.full((m, 3), np.nan)
        self._velocity = np.zeros((m, 3))
        self._pending: list[tuple[float, int, Observation]] = []
        self._pending_keys: set[tuple[int, float]] = set()
        self._arrivals = 0

    @property
    def now(self) -> float:
        """The tracker's clock [s]: observations up to this time are applied."""
        return self._now

    @property
    def pending(self) -> int:
        """How many observations are held back for the future."""
        return len(self._pending)

    def add(self, obs: Observation) -> bool:
        """Take ``obs``: apply it now if ``obs.t <= now``, else hold it back.

        Returns False (and counts it in :attr:`out_of_order`) when ``obs.t`` is not strictly
        greater than the latest ``t`` of the same obstacle, applied or held back with the
        same ``t``; also False when the hold-back buffer is full (:attr:`overflowed`).

        Raises:
            InputError: ``obs.id`` is not below ``n_obstacles``.
        """
        index = self._index(obs.id)
        if obs.t <= self._t[index] or (index, obs.t) in self._pending_keys:
            self.out_of_order += 1
            return False
        if obs.t <= self._now:
            self._apply(obs)
            return True
        if len(self._pending) >= self.max_pending:
            self.overflowed += 1
            return False
        self._arrivals += 1
        heapq.heappush(self._pending, (obs.t, self._arrivals, obs))
        self._pending_keys.add((index, obs.t))
        return True

    def advance(self, now: float) -> None:
        """Move the clock to ``now`` [s] and apply the held-back observations with
        ``t <= now``, in order of ``t``.

        Raises:
            InputError: ``now`` not finite, or earlier than the clock.
        """
        value = validate.number("now", now, "s")
        assert value is not None
        if value < self._now:
            raise InputError("now", now, f"must be >= the tracker's clock {self._now:g} [s]")
        self._now = value
        while self._pending and self._pending[0][0] <= value:
            _, _, obs = heapq.heappop(self._pending)
            self._pending_keys.discard((obs.id, obs.t))
            if obs.t > self._t[obs.id]:
                self._apply(obs)
            else:  # cannot happen by construction; kept so the latest never goes back
                self.out_of_order += 1

    def observed(self, id: int) -> bool:
        """Whether obstacle ``id`` has an applied observation."""
        return bool(np.isfinite(self._t[self._index(id)]))

    @property
    def observed_all(self) -> bool:
        """Whether every obstacle has an applied observation."""
        return bool(np.isfinite(self._t).all())

    def position(self, id: int, t: float) -> np.ndarray:
        """Predicted centre [mm], shape (3,), of obstacle ``id`` at time ``t`` [s]: the
        latest centre plus velocity times the time since it.

        Raises:
            InputError: a bad ``id``, or obstacle ``id`` was never observed.
        """
        index = self._index(id)
        if not np.isfinite(self._t[index]):
            raise InputError("id", id, "not observed yet (see Tracker.observed)")
        return self._center[index] + self._velocity[index] * (float(t) - self._t[index])

    def velocity(self, id: int) -> np.ndarray:
        """Velocity estimate [mm/s], shape (3,), of obstacle ``id`` (zero until it has been
        observed twice)."""
        return self._velocity[self._index(id)].copy()

    def age(self, id: int, now: float) -> float:
        """``now`` minus the time of the latest observation of ``id`` [s]; inf if never
        observed."""
        return float(now) - float(self._t[self._index(id)])

    def stale(self, now: float) -> list[int]:
        """Ids whose age at ``now`` [s] exceeds ``stale_after`` (never observed included),
        ascending."""
        ages = float(now) - self._t
        return [int(i) for i in np.flatnonzero(ages > self.stale_after)]

    def state(self, now: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """What the planner needs at ``now`` [s]; the clock is advanced to ``now`` first.

        Returns:
            ``(centers, times, velocities)``: the latest centres [mm], shape (M, 3) (NaN for
            an obstacle never observed), their times [s], shape (M,) (``-inf`` when never
            observed), and the velocity estimates [mm/s], shape (M, 3). Copies: the caller
            may change them.
        """
        self.advance(now)
        return self._center.copy(), self._t.copy(), self._velocity.copy()

    def _apply(self, obs: Observation) -> None:
        index = obs.id
        center = np.asarray(obs.center, dtype=float)
        if np.isfinite(self._t[index]):
            self._velocity[index] = (center - self._center[index]) / (obs.t - self._t[index])
        self._t[index] = obs.t
        self._center[index] = center

    def _index(self, id: int) -> int:
        if isinstance(id, bool) or not isinstance(id, int | np.integer):
            raise InputError("id", id, f"must be a whole number in [0, {self.n_obstacles})")
        if not 0 <= id < self.n_obstacles:
            raise InputError("id", id, f"must be a whole number in [0, {self.n_obstacles})")
        return int(id)


__all__ = ["Tracker"]
