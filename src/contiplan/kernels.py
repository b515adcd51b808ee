"""Compiled single-configuration kernels: the planners' hot path.

FK of the disk centres, clearance, potential and the certified straight-motion check, for one
configuration at a time, compiled with numba. They compute the same quantities as the batched
numpy functions of :mod:`contiplan.robot`, :mod:`contiplan.scene` and
:mod:`contiplan.potential` (the tests hold them to each other), without Python overhead.

A model is packed once into plain arrays by :class:`Kernel` so the compiled functions, and
compiled planner loops, can take it as arguments:

- ``lengths`` (N,) straight arc lengths [mm], ``k`` disks per segment, ``chain`` True for the
  disk-chain model, ``half`` its disk half-spacing l [mm];
- ``centers`` (M, 3) obstacle centres [mm], ``limits`` (M,) their ``D + d`` [mm];
- ``target`` (3,) [mm] and ``gains`` = [k_a, k_r, d_att, d_0, paper attraction? 1 : 0].

Compiled code is cached on disk per source file (numba ``cache=True``). Numba does not see
that compiled callers in other modules (the planners) inlined these functions: after
editing this file in a working copy, delete the ``*.nbi``/``*.nbc`` files under ``src/``.
Installed releases replace every file, which renews every cache.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.potential import PotentialField
from contiplan.robot import SERIES_BELOW, Robot
from contiplan.scene import Scene

_jit = numba.njit(cache=True, fastmath=False, nogil=True)


@_jit
def _quotients(b: float) -> tuple[float, float]:
    """(1 - cos b)/b and sin b / b, exact and finite through 0 (as robot._arc_quotients)."""
    if abs(b) < SERIES_BELOW:
        return 0.5 * b, 1.0 - b * b / 6.0
    s = math.sin(0.5 * b)
    return 2.0 * s * s / b, math.sin(b) / b


@_jit
def _arc_length(length: float, beta: float, k: int, chain: bool) -> float:
    if not chain:
        return length
    x = beta / (2.0 * k)
    if abs(x) < SERIES_BELOW:
        return length * (1.0 - x * x / 3.0)
    return length * x * math.cos(x) / math.sin(x)


@_jit
def disk_centers_into(q: NDArray, lengths: NDArray, k: int, chain: bool, out: NDArray) -> None:
    """Write the disk centres [mm] of configuration q (2N,) into out (N*k, 3).

    Constant curvature makes every disk the previous one moved by the same relative
    transform ``T(beta/k, gamma, L/k)``, so each segment costs one set of trigonometric
    calls and k small matrix products.
    """
    # the frame's rotation, row by row, and origin
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    px, py, pz = 0.0, 0.0, 0.0
    row = 0
    for i in range(lengths.shape[0]):
        beta, gamma = q[2 * i], q[2 * i + 1]
        step = _arc_length(lengths[i], beta, k, chain) / k
        x = beta / k
        cg, sg = math.cos(gamma), math.sin(gamma)
        f, h = _quotients(x)
        lx, ly, lz = step * cg * f, step * sg * f, step * h
        sx = math.sin(0.5 * x)
        vers = 2.0 * sx * sx
        sb, cb = math.sin(x), math.cos(x)
        a00, a01, a02 = 1.0 - cg * cg * vers, -cg * sg * vers, cg * sb
        a10, a11, a12 = -cg * sg * vers, 1.0 - sg * sg * vers, sg * sb
        a20, a21, a22 = -cg * sb, -sg * sb, cb
        for _ in range(k):
            px += r00 * lx + r01 * ly + r02 * lz
            py += r10 * lx + r11 * ly + r12 * lz
            pz += r20 * lx + r21 * ly + r22 * lz
            out[row, 0], out[row, 1], out[row, 2] = px, py, pz
            row += 1
            r00, r01, r02 = (r00 * a00 + r01 * a10 + r02 * a20, r00 * a01 + r01 * a11 + r02 * a21,
                             r00 * a02 + r01 * a12 + r02 * a22)  # fmt: skip
            r10, r11, r12 = (r10 * a00 + r11 * a10 + r12 * a20, r10 * a01 + r11 * a11 + r12 * a21,
                             r10 * a02 + r11 * a12 + r12 * a22)  # fmt: skip
            r20, r21, r22 = (r20 * a00 + r21 * a10 + r22 * a20, r20 * a01 + r21 * a11 + r22 * a21,
                             r20 * a02 + r21 * a12 + r22 * a22)  # fmt: skip


@_jit
def _segment_base(disks: NDArray, i: int, k: int) -> tuple[float, float, float]:
    """Base point of segment i: the origin, or the last disk of segment i - 1."""
    if i == 0:
        return 0.0, 0.0, 0.0
    return disks[i * k - 1, 0], disks[i * k - 1, 1], disks[i * k - 1, 2]


@_jit
def _lower_gap(disks: NDArray, i: int, k: int, reach: NDArray, q: NDArray) -> float:
    """A lower bound [mm] on the distance from point q to any disk of segment i: every disk
    lies within the segment's arc length (at most ``reach[i]``) of the segment's base."""
    bx, by, bz = _segment_base(disks, i, k)
    dx, dy, dz = q[0] - bx, q[1] - by, q[2] - bz
    return math.sqrt(dx * dx + dy * dy + dz * dz) - reach[i]


@_jit
def clearance_of(
    disks: NDArray, k: int, reach: NDArray, centers: NDArray, limits: NDArray
) -> float:
    """min |p - Q| - (D + d) [mm] over disks (N*k, 3) and obstacles; +inf with none.

    A segment is skipped for an obstacle when the bound of :func:`_lower_gap` shows none of
    its disks can lower the minimum: exact, and k times less work for far obstacles.
    """
    best = np.inf
    for m in range(centers.shape[0]):
        for i in range(reach.shape[0]):
            if _lower_gap(disks, i, k, reach, centers[m]) - limits[m] >= best:
                continue
            for row in range(i * k, (i + 1) * k):
                dx = disks[row, 0] - centers[m, 0]
                dy = disks[row, 1] - centers[m, 1]
                dz = disks[row, 2] - centers[m, 2]
                gap = math.sqrt(dx * dx + dy * dy + dz * dz) - limits[m]
                if gap < best:
                    best = gap
    return best


@_jit
def potential_of(
    disks: NDArray,
    k: int,
    reach: NDArray,
    centers: NDArray,
    limits: NDArray,
    target: NDArray,
    gains: NDArray,
) -> tuple[float, float, float]:
    """(U, rho, clearance) for the disk centres (N*k, 3): eq. 9-12 and SPEC §4-5.

    Segments that provably neither repel, collide nor set the clearance are skipped, as in
    :func:`clearance_of`.
    """
    ka, kr, d_att, d_0, paper = gains[0], gains[1], gains[2], gains[3], gains[4]
    n = disks.shape[0]
    tx = disks[n - 1, 0] - target[0]
    ty = disks[n - 1, 1] - target[1]
    tz = disks[n - 1, 2] - target[2]
    rho = math.sqrt(tx * tx + ty * ty + tz * tz)
    if rho <= d_att:
        u = ka * rho * rho
    elif paper > 0.5:
        u = ka * rho
    else:
        u = ka * (2.0 * d_att * rho - d_att * d_att)
    clear = np.inf
    for m in range(centers.shape[0]):
        influence = max(d_0, limits[m])
        for i in range(reach.shape[0]):
            lower = _lower_gap(disks, i, k, reach, centers[m])
            if lower > influence and lower - limits[m] >= clear:
                continue
            for row in range(i * k, (i + 1) * k):
                dx = disks[row, 0] - centers[m, 0]
                dy = disks[row, 1] - centers[m, 1]
                dz = disks[row, 2] - centers[m, 2]
                dist = math.sqrt(dx * dx + dy * dy + dz * dz)
                if dist - limits[m] < clear:
                    clear = dist - limits[m]
                if dist <= limits[m]:
                    u = np.inf
                elif dist <= d_0:
                    u += kr * (1.0 / dist - 1.0 / d_0)
    return u, rho, clear


@_jit
def evaluate(
    q: NDArray,
    lengths: NDArray,
    k: int,
    chain: bool,
    centers: NDArray,
    limits: NDArray,
    target: NDArray,
    gains: NDArray,
    scratch: NDArray,
) -> tuple[float, float, float]:
    """(U, rho [mm], clearance [mm]) of configuration q (2N,); scratch is (N*k, 3)."""
    disk_centers_into(q, lengths, k, chain, scratch)
    return potential_of(scratch, k, lengths, centers, limits, target, gains)


@numba.njit(cache=True, nogil=True, parallel=True)
def evaluate_batch(
    qs: NDArray,
    lengths: NDArray,
    k: int,
    chain: bool,
    centers: NDArray,
    limits: NDArray,
    target: NDArray,
    gains: NDArray,
    out: NDArray,
) -> None:
    """(U, rho, clearance) of every configuration qs (n, 2N) into out (n, 3), in parallel."""
    for i in numba.prange(qs.shape[0]):
        scratch = np.empty((lengths.shape[0] * k, 3))
        disk_centers_into(qs[i], lengths, k, chain, scratch)
        u, rho, clear = potential_of(scratch, k, lengths, centers, limits, target, gains)
        out[i, 0] = u
        out[i, 1] = rho
        out[i, 2] = clear


@_jit
def motion_rate_sum(qa: NDArray, qb: NDArray, lengths: NDArray, chain: bool, half: float) -> float:
    """Bound [mm] on any disk's displacement along qa -> qb (as robot.motion_bound)."""
    n = lengths.shape[0]
    total = 0.0
    reach = 0.0
    for i in range(n - 1, -1, -1):
        reach += lengths[i]
        rate_beta = reach + (0.5 * math.pi * half if chain else 0.0)
        beta_max = max(abs(qa[2 * i]), abs(qb[2 * i]))
        total += rate_beta * abs(qb[2 * i] - qa[2 * i])
        total += beta_max * reach * abs(qb[2 * i + 1] - qa[2 * i + 1])
    return total


@_jit
def motion_check(
    qa: NDArray,
    qb: NDArray,
    resolution: float,
    lengths: NDArray,
    k: int,
    chain: bool,
    half: float,
    centers: NDArray,
    limits: NDArray,
    scratch: NDArray,
    stop_early: bool,
    extra_margin: float = 0.0,
) -> tuple[bool, float]:
    """(certified free?, lowest sampled clearance [mm]) of the straight motion qa -> qb.

    Conservative advancement: along the motion no disk moves faster than the bound B of
    :func:`motion_rate_sum` (mm per unit of the motion parameter), so from a sample with
    clearance c the next sample is placed ``max(c - margin, resolution / 2) / B`` further,
    with ``margin = resolution / 2 + extra_margin``. Everything in between then clears by
    more than ``extra_margin`` as long as every sample clears by more than ``margin``: the
    motion is certified free, however thin the obstacle. ``extra_margin`` [mm] is for
    callers whose true motion strays that far from the straight one. Far from obstacles the
    samples are sparse; close to them they are ``resolution / 2`` of disk travel apart.

    With ``stop_early`` the scan ends at the first sample that fails and the clearance
    returned is the lowest seen so far; without it, steps are also kept below
    ``(c - lowest) / B``, so the true minimum is at least the returned one minus
    ``resolution / 2``.
    """
    bound = motion_rate_sum(qa, qb, lengths, chain, half)
    q = np.empty_like(qa)
    lowest = np.inf
    margin = 0.5 * resolution + extra_margin
    free = True
    t = 0.0
    while True:
        for j in range(qa.shape[0]):
            q[j] = qa[j] + t * (qb[j] - qa[j])
        disk_centers_into(q, lengths, k, chain, scratch)
        c = clearance_of(scratch, k, lengths, centers, limits)
        if c < lowest:
            lowest = c
        if c <= margin:
            free = False
            if stop_early:
                break
        if t >= 1.0 or bound == 0.0:
            break
        gap = c - margin if stop_early else min(c - margin, c - lowest)
        t = min(1.0, t + max(gap, 0.5 * resolution) / bound)
    return free, lowest


@dataclass(frozen=True)
class Kernel:
    """A robot, scene and potential field packed for the compiled functions.

    Attributes are the arrays described in the module docstring. Its methods call the
    compiled functions for one configuration q of shape (2N,) [rad].
    """

    lengths: NDArray[np.float64]
    k: int
    chain: bool
    half: float
    centers: NDArray[np.float64]
    limits: NDArray[np.float64]
    target: NDArray[np.float64]
    gains: NDArray[np.float64]
    scratch: NDArray[np.float64]

    @classmethod
    def pack(cls, robot: Robot, scene: Scene, field: PotentialField, target: ArrayLike) -> Kernel:
        """Pack a model; target is the goal position [mm], shape (3,)."""
        gains = [field.k_a, field.k_r, field.d_att, field.d_0, field.attraction == "paper"]
        return cls(
            lengths=np.ascontiguousarray(robot.straight_lengths, dtype=np.float64),
            k=robot.disks_per_segment,
            chain=robot.model == "disk-chain",
            half=float(robot.disk_half_spacing or 0.0),
            centers=np.ascontiguousarray(scene.centers, dtype=np.float64),
            limits=np.ascontiguousarray(scene.radii + robot.body_radius, dtype=np.float64),
            target=np.ascontiguousarray(target, dtype=np.float64),
            gains=np.asarray(gains, dtype=np.float64),
            scratch=np.empty((robot.n_disks, 3)),
        )

    @property
    def args(self) -> tuple:
        """The packed model as one tuple for compiled planner loops:
        ``(lengths, k, chain, half, centers, limits, target, gains)``."""
        return (self.lengths, self.k, self.chain, self.half, self.centers, self.limits,
                self.target, self.gains)  # fmt: skip

    @property
    def model_args(self) -> tuple:
        """The geometry and field arguments in the order :func:`evaluate` takes them."""
        return (
            self.lengths,
            self.k,
            self.chain,
            self.centers,
            self.limits,
            self.target,
            self.gains,
        )

    def evaluate(self, q: NDArray[np.float64]) -> tuple[float, float, float]:
        """(U, rho [mm], clearance [mm]) of one configuration q (2N,)."""
        return evaluate(q, *self.model_args, self.scratch)

    def evaluate_batch(self, qs: NDArray[np.float64]) -> NDArray[np.float64]:
        """(U, rho [mm], clearance [mm]) of configurations qs (n, 2N), shape (n, 3)."""
        qs = np.ascontiguousarray(qs, dtype=np.float64)
        out = np.empty((qs.shape[0], 3))
        evaluate_batch(qs, *self.model_args, out)
        return out

    def disk_centers(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """Disk centres [mm], shape (N*k, 3), of one configuration q (2N,)."""
        out = np.empty_like(self.scratch)
        disk_centers_into(q, self.lengths, self.k, self.chain, out)
        return out

    def motion_check(
        self,
        qa: NDArray,
        qb: NDArray,
        resolution: float,
        stop_early: bool = True,
        extra_margin: float = 0.0,
    ) -> tuple[bool, float]:
        """(certified free?, lowest sampled clearance [mm]) of the motion qa -> qb."""
        return motion_check(
            qa,
            qb,
            resolution,
            self.lengths,
            self.k,
            self.chain,
            self.half,
            self.centers,
            self.limits,
            self.scratch,
            stop_early,
            extra_margin,
        )
