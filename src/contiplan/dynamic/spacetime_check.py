"""Certified collision checks of timed motions among moving obstacles.

A timed motion goes straight in joint space from ``qa`` at ``t0`` to ``qb`` at ``t1`` [s]
(``qa == qb``: the robot holds still). It is safe when at every instant the robot's body
clears each obstacle *where that obstacle is at that instant*. The check is the motion check's
conservative advancement in time: between two samples no point of segment i moves farther
than its motion bound B_i (:func:`contiplan.kernels.motion.segment_rates_into`, per unit of the
motion) divided by the duration, and no moving obstacle farther than its speed bound, so the
gap between them shrinks at most by ``(B_i / (t1 - t0) + v_max) dt``. Standing obstacles
shrink it only by the robot's part. Samples are placed so that this never exceeds the
clearance left, exactly as for the static check: the motion is certified, however thin or
fast the obstacle.

Obstacles are *tracks* (:meth:`contiplan.scene.obstacle_motion.Motion.track`): knots with a velocity
before the first and after the last, packed into padded arrays for compiled code. A
:class:`SpaceTime` holds the standing obstacles as a static model and the moving ones as
tracks; :meth:`SpaceTime.predicted` builds one from observations (constant velocity from
each obstacle's latest observation), which is what an online replanner certifies against.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.errors import InputError
from contiplan.kernels.clearance import segment_clearances_into
from contiplan.kernels.forward import frames_into
from contiplan.kernels.kernel import pack_shapes
from contiplan.kernels.model import Body, Shapes, Spheres, Work, jit, new_work, wire
from contiplan.kernels.motion import CERTIFY_FLOOR, segment_rates_into
from contiplan.kernels.shape_clearance import has_shapes, shape_clearances_into
from contiplan.robot.kinematics import Robot
from contiplan.scene.obstacles import Scene
from contiplan.validate import positive


@jit
def place_into(times, points, counts, before, after, t, out):
    """Positions [mm] of M tracks at time t [s] into out (M, 3). ``times`` (M, K) [s] and
    ``points`` (M, K, 3) [mm] hold ``counts[m]`` knots of track m; ``before``/``after``
    (M, 3) [mm/s] are its velocities outside them."""
    for m in range(out.shape[0]):
        last = counts[m] - 1
        if t <= times[m, 0]:
            for a in range(3):
                out[m, a] = points[m, 0, a] + before[m, a] * (t - times[m, 0])
        elif t >= times[m, last]:
            for a in range(3):
                out[m, a] = points[m, last, a] + after[m, a] * (t - times[m, last])
        else:
            j = 0
            while times[m, j + 1] < t:
                j += 1
            w = (t - times[m, j]) / (times[m, j + 1] - times[m, j])
            for a in range(3):
                out[m, a] = points[m, j, a] + w * (points[m, j + 1, a] - points[m, j, a])


@jit
def _step(clear, margin, lowest, stop_early):
    """How far [mm] a segment clearing by ``clear`` may move before the next sample (as
    :func:`contiplan.kernels.motion.motion_check` steps): beyond the margin, what it clears
    beyond it and at least the margin; within it (refined, and above CERTIFY_FLOOR), half
    of what it clears; without ``stop_early``, no farther than ``clear - lowest``."""
    if not stop_early:
        return max(min(clear - margin, clear - lowest), margin)
    if clear > margin:
        return max(clear - margin, margin)
    return 0.5 * clear


@jit
def timed_check(qa, qb, t0, t1, resolution, body, shapes, still, moving, track, speed, work,
                stop_early):  # fmt: skip
    """(certified free?, lowest sampled clearance [mm], time [s] of the first failing
    sample or t1) of the timed motion qa at t0 -> qb at t1.

    ``body`` and ``shapes`` are the robot and the standing shapes
    (:class:`~contiplan.kernels.model.Body`, :class:`~contiplan.kernels.model.Shapes`);
    ``still`` the standing spheres, ``moving`` the moving ones (their centres a work space
    filled at each sample; :class:`~contiplan.kernels.model.Spheres`), ``track`` their
    :class:`Tracks` and ``speed`` [mm/s] a bound on how fast any of them moves. A sample
    passes when it clears by more than ``resolution / 2``.
    """
    lengths, k, chain, half = body.lengths, body.k, body.chain, body.half
    s_centers, s_limits = still.centers, still.limits
    m_centers, m_limits = moving.centers, moving.limits
    times, points, counts, before, after = track
    n = lengths.shape[0]
    rates = np.empty(n)
    segment_rates_into(qa, qb, lengths, chain, half, body.whole, rates)
    duration = t1 - t0
    if duration > 0.0:
        for i in range(n):
            rates[i] /= duration
    cs = np.empty(n)
    cm = np.empty(n)
    q = np.empty_like(qa)
    margin = 0.5 * resolution
    lowest = np.inf
    free = True
    s = 0.0
    while True:
        tau = t0 + s * duration
        for j in range(qa.shape[0]):
            q[j] = qa[j] + s * (qb[j] - qa[j])
        place_into(times, points, counts, before, after, tau, m_centers)
        frames_into(q, body, work)
        segment_clearances_into(work, k, lengths, s_centers, s_limits, chain, body.whole, cs)
        if has_shapes(shapes):
            shape_clearances_into(work, k, chain, body.whole, shapes, cs, margin)
        segment_clearances_into(work, k, lengths, m_centers, m_limits, chain, body.whole, cm)
        c = min(cs.min(), cm.min())
        if c < lowest:
            lowest = c
        if c <= (CERTIFY_FLOOR if stop_early else margin):
            free = False
            if stop_early:
                return free, lowest, tau
        if s >= 1.0 or duration <= 0.0:
            break
        dt = np.inf
        for i in range(n):
            if rates[i] > 0.0:
                dt = min(dt, _step(cs[i], margin, lowest, stop_early) / rates[i])
            rate = rates[i] + speed
            if rate > 0.0:
                dt = min(dt, _step(cm[i], margin, lowest, stop_early) / rate)
        if dt == np.inf:
            break  # nothing moves: one sample holds for the whole motion
        s = min(1.0, s + dt / duration)
    return free, lowest, t1


# The entry points take the obstacles as :func:`~contiplan.kernels.model.wire` makes them of
# a :class:`Timed`.


@jit
def _timed_check_py(qa, qb, t0, t1, resolution, speed, stop_early, disks, segs, joints, wired):
    m = timed_of(wired)
    return timed_check(qa, qb, t0, t1, resolution, m.body, m.shapes, m.still, m.moving, m.track,
                       speed, Work(disks, segs, joints), stop_early)  # fmt: skip


@jit
def _first_unsafe_py(times_q, qs, resolution, speed, disks, segs, joints, wired):
    m = timed_of(wired)
    return first_unsafe(times_q, qs, resolution, m.body, m.shapes, m.still, m.moving, m.track,
                        speed, Work(disks, segs, joints))  # fmt: skip


@jit
def first_unsafe(times_q, qs, resolution, body, shapes, still, moving, track, speed, work):
    """(index s of the first timed motion qs[s]@times_q[s] -> qs[s+1]@times_q[s+1] that is
    not certified free, or -1; the time [s] of its failing sample, or the last time)."""
    for s in range(qs.shape[0] - 1):
        free, _, when = timed_check(qs[s], qs[s + 1], times_q[s], times_q[s + 1], resolution,
                                    body, shapes, still, moving, track, speed, work,
                                    True)  # fmt: skip
        if not free:
            return s, when
    return -1, times_q[-1]


class Tracks(NamedTuple):
    """M obstacles' tracks padded to one length K: ``times`` (M, K) [s] and ``points``
    (M, K, 3) [mm] of ``counts`` (M,) knots each, and ``before``/``after`` (M, 3) [mm/s] the
    velocities before the first knot and after the last."""

    times: NDArray[np.float64]
    points: NDArray[np.float64]
    counts: NDArray[np.int64]
    before: NDArray[np.float64]
    after: NDArray[np.float64]


class Timed(NamedTuple):
    """A robot among standing and moving obstacles as the timed checks read it: ``body``,
    the standing ``shapes`` and spheres (``still``), the ``moving`` spheres (their centres a
    work space, filled at each sample) and their ``track``."""

    body: Body
    shapes: Shapes
    still: Spheres
    moving: Spheres
    track: Tracks


@jit
def timed_of(wired: tuple) -> Timed:
    """The :class:`Timed` that :func:`~contiplan.kernels.model.wire` made ``wired`` of."""
    body, shapes, still, moving, track = wired
    return Timed(Body(*body), Shapes(*shapes), Spheres(*still), Spheres(*moving), Tracks(*track))


def pack_tracks(tracks: Sequence[tuple[NDArray, NDArray, NDArray, NDArray]]) -> Tracks:
    """Tracks (times (K,), points (K, 3), before (3,), after (3,)) padded into
    :class:`Tracks`."""
    m = len(tracks)
    width = max((len(t[0]) for t in tracks), default=1)
    times = np.full((m, width), np.inf)
    points = np.zeros((m, width, 3))
    counts = np.ones(m, dtype=np.int64)
    before = np.zeros((m, 3))
    after = np.zeros((m, 3))
    for i, (t, p, b, a) in enumerate(tracks):
        times[i, : len(t)] = t
        points[i, : len(t)] = p
        counts[i] = len(t)
        before[i], after[i] = b, a
    return Tracks(times, points, counts, before, after)


@dataclass(frozen=True, eq=False)
class SpaceTime:
    """A robot among standing and moving obstacles, packed for the timed checks.

    Attributes:
        robot: the robot.
        resolution: spacing [mm] of the certified check (as
            :class:`contiplan.planning.problem.Problem`).
        speed: bound [mm/s] on the moving obstacles' speed.
    """

    robot: Robot
    resolution: float
    speed: float
    _wired: tuple
    _work: Work

    @classmethod
    def from_scene(
        cls, robot: Robot, scene: Scene, margin: float = 0.0, resolution: float = 1.0
    ) -> SpaceTime:
        """The scene's obstacles as they truly move (their ``motion``); ``margin`` [mm] as in
        in the safety margin's sense."""
        moving = [o for o in scene.obstacles if o.moving]
        standing = Scene((o for o in scene.obstacles if not o.moving), scene.shapes)
        tracks = [o.motion.track(o.center) for o in moving]  # type: ignore[union-attr]
        speed = max((o.motion.max_speed for o in moving), default=0.0)  # type: ignore[union-attr]
        radii = np.array([o.radius for o in moving])
        return cls._build(robot, standing, radii, tracks, speed, margin, margin, resolution)

    @classmethod
    def predicted(
        cls,
        robot: Robot,
        standing: Scene,
        radii: ArrayLike,
        centers: ArrayLike,
        times: ArrayLike,
        velocities: ArrayLike,
        margin: float = 0.0,
        prediction_margin: float = 0.0,
        resolution: float = 1.0,
    ) -> SpaceTime:
        """Standing obstacles, and M moving spheres of ``radii`` (M,) [mm] predicted at
        constant velocity: last seen at ``centers`` (M, 3) [mm] at ``times`` (M,) [s], moving
        at ``velocities`` (M, 3) [mm/s]. The moving ones are grown by ``prediction_margin``
        [mm] besides the safety ``margin``, for the prediction's error."""
        radii = np.asarray(radii, dtype=float).reshape(-1)
        centers = np.asarray(centers, dtype=float).reshape(-1, 3)
        times = np.asarray(times, dtype=float).reshape(-1)
        velocities = np.asarray(velocities, dtype=float).reshape(-1, 3)
        if not (len(radii) == len(centers) == len(times) == len(velocities)):
            raise InputError("centers", centers.shape, "needs one row per moving obstacle")
        tracks = [(times[j : j + 1], centers[j : j + 1], velocities[j], velocities[j])
                  for j in range(len(radii))]  # fmt: skip
        speed = float(np.linalg.norm(velocities, axis=1).max()) if len(radii) else 0.0
        return cls._build(robot, standing, radii, tracks, speed, margin,
                          margin + prediction_margin, resolution)  # fmt: skip

    @classmethod
    def _build(cls, robot, standing, radii, tracks, speed, margin, moving_margin, resolution):
        positive("resolution", resolution, "mm")
        lengths = np.ascontiguousarray(robot.straight_lengths, dtype=np.float64)
        k = robot.disks_per_segment
        body = Body(lengths, k, robot.model == "disk-chain", float(robot.disk_half_spacing or 0.0),
                    robot.collision == "body")  # fmt: skip
        d = robot.body_radius
        still = Spheres(np.ascontiguousarray(standing.centers.reshape(-1, 3)),
                        np.ascontiguousarray(standing.radii + d + margin))  # fmt: skip
        moving = Spheres(np.zeros((len(radii), 3)),
                         np.ascontiguousarray(radii + d + moving_margin))  # fmt: skip
        timed = Timed(body, pack_shapes(standing, robot, margin), still, moving,
                      pack_tracks(tracks))  # fmt: skip
        return cls(robot, float(resolution), float(speed), wire(timed), new_work(lengths, k))

    def check(
        self, qa: ArrayLike, qb: ArrayLike, t0: float, t1: float, stop_early: bool = True
    ) -> tuple[bool, float, float]:
        """(certified free?, lowest sampled clearance [mm] beyond the margins, time [s] of the
        first failing sample or t1) of the motion qa (2N,) at t0 -> qb at t1 [s]."""
        if not t1 >= t0:
            raise InputError("t1", t1, f"must be >= t0 = {t0}")
        a = np.ascontiguousarray(qa, dtype=np.float64)
        b = np.ascontiguousarray(qb, dtype=np.float64)
        free, lowest, when = _timed_check_py(a, b, float(t0), float(t1), self.resolution,
                                             self.speed, stop_early, *self._work,
                                             self._wired)  # fmt: skip
        return bool(free), float(lowest), float(when)

    def first_unsafe(self, times: ArrayLike, qs: ArrayLike) -> tuple[int, float]:
        """(index of the first piece of the timed path, times (n,) [s] and configurations qs
        (n, 2N), not certified free, or -1; the time [s] where it fails, or the end)."""
        t = np.ascontiguousarray(times, dtype=np.float64)
        q = np.ascontiguousarray(qs, dtype=np.float64)
        index, when = _first_unsafe_py(t, q, self.resolution, self.speed, *self._work,
                                       self._wired)  # fmt: skip
        return int(index), float(when)
