"""Compiled single-configuration kernels: the planners' hot path.

FK of the disk centres, clearance, potential and the certified straight-motion check, for one
configuration at a time, compiled with numba. They compute the same quantities as the batched
numpy functions of :mod:`contiplan.robot.kinematics`, :mod:`contiplan.scene.obstacles` and
:mod:`contiplan.planning.potential` (the tests hold them to each other), without Python overhead.

A model is packed once into plain arrays by :class:`Kernel` so the compiled functions, and
compiled planner loops, can take it as arguments:

- ``lengths`` (N,) straight arc lengths [mm], ``k`` disks per segment, ``chain`` True for the
  disk-chain model, ``half`` its disk half-spacing l [mm];
- ``centers`` (M, 3) obstacle centres [mm], ``limits`` (M,) their ``D + d`` plus the safety
  margin [mm];
- ``target`` (3,) [mm] and ``gains`` = [k_a, k_r, d_att, d_0, paper attraction? 1 : 0];
- ``body``: True when the whole body must clear the obstacles (SPEC §11; closed-form
  distances to each segment's arc or the chain's links, see :mod:`contiplan.robot.backbone`),
  False for the disk centres alone (the paper's eq. 8).

Forward kinematics writes into ``work = (disks, segs, joints)`` (:func:`new_work`): the disk
centres, each segment's base frame and curvature, and the disk chain's joints.

Compiled code is cached on disk per source file (numba ``cache=True``). Numba does not see
that compiled callers in other modules (the planners) inlined these functions: after
editing this file in a working copy, delete the ``*.nbi``/``*.nbc`` files under ``src/``.
Installed releases replace every file, which renews every cache.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.kernels.shapes import piece_parts, piece_sample, shape_gap
from contiplan.robot.backbone import STRAIGHT_BELOW
from contiplan.robot.kinematics import SERIES_BELOW, Robot
from contiplan.scene.obstacles import Scene

if TYPE_CHECKING:  # its gains are read by attribute: the kernels need no planning code
    from contiplan.planning.potential import PotentialField

# Typed as Any: numba's dispatchers take whatever their compiled signatures take.
_jit: Any = numba.njit(cache=True, fastmath=False, nogil=True)
#: Small functions called in the hottest loops with arrays or tuples of arrays: inlined into
#: their callers, which saves the reference counting of every array at each call.
_inline: Any = numba.njit(cache=True, fastmath=False, nogil=True, inline="always")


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


#: Floats per segment in the ``segs`` work array: the base frame's rotation (9, row by
#: row), cos and sin of gamma, the curvature [1/mm], the arc length [mm] and the base
#: point [mm] (3).
SEG_FIELDS = 16


@_jit
def _forward(q, lengths, k, chain, half, disks, segs, joints, store):
    """Disk centres of q (dof,) into disks (N*k, 3); with ``store`` also each segment's
    record into segs (N, SEG_FIELDS) and, for the disk chain, the joint below every disk
    into joints (N*k, 3).

    Constant curvature makes every disk the previous one moved by the same relative
    transform ``T(beta/k, gamma, L/k)``, so each segment costs one set of trigonometric
    calls and k small matrix products. A configuration one longer than 2N starts with the
    insertion stage's s, which lifts the segments' base to ``(0, 0, s)``.
    """
    stage = q.shape[0] - 2 * lengths.shape[0]
    # the frame's rotation, row by row, and origin
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    px, py, pz = 0.0, 0.0, q[0] if stage else 0.0
    row = 0
    for i in range(lengths.shape[0]):
        beta, gamma = q[stage + 2 * i], q[stage + 2 * i + 1]
        arc = _arc_length(lengths[i], beta, k, chain)
        step = arc / k
        x = beta / k
        cg, sg = math.cos(gamma), math.sin(gamma)
        if store:
            segs[i, 0], segs[i, 1], segs[i, 2] = r00, r01, r02
            segs[i, 3], segs[i, 4], segs[i, 5] = r10, r11, r12
            segs[i, 6], segs[i, 7], segs[i, 8] = r20, r21, r22
            segs[i, 9], segs[i, 10], segs[i, 11], segs[i, 12] = cg, sg, beta / arc, arc
            segs[i, 13], segs[i, 14], segs[i, 15] = px, py, pz
        f, h = _quotients(x)
        lx, ly, lz = step * cg * f, step * sg * f, step * h
        sx = math.sin(0.5 * x)
        vers = 2.0 * sx * sx
        sb, cb = math.sin(x), math.cos(x)
        a00, a01, a02 = 1.0 - cg * cg * vers, -cg * sg * vers, cg * sb
        a10, a11, a12 = -cg * sg * vers, 1.0 - sg * sg * vers, sg * sb
        a20, a21, a22 = -cg * sb, -sg * sb, cb
        for _ in range(k):
            if store and chain:
                joints[row, 0] = px + half * r02
                joints[row, 1] = py + half * r12
                joints[row, 2] = pz + half * r22
            px += r00 * lx + r01 * ly + r02 * lz
            py += r10 * lx + r11 * ly + r12 * lz
            pz += r20 * lx + r21 * ly + r22 * lz
            disks[row, 0], disks[row, 1], disks[row, 2] = px, py, pz
            row += 1
            r00, r01, r02 = (r00 * a00 + r01 * a10 + r02 * a20, r00 * a01 + r01 * a11 + r02 * a21,
                             r00 * a02 + r01 * a12 + r02 * a22)  # fmt: skip
            r10, r11, r12 = (r10 * a00 + r11 * a10 + r12 * a20, r10 * a01 + r11 * a11 + r12 * a21,
                             r10 * a02 + r11 * a12 + r12 * a22)  # fmt: skip
            r20, r21, r22 = (r20 * a00 + r21 * a10 + r22 * a20, r20 * a01 + r21 * a11 + r22 * a21,
                             r20 * a02 + r21 * a12 + r22 * a22)  # fmt: skip


@_jit
def disk_centers_into(q: NDArray, lengths: NDArray, k: int, chain: bool, out: NDArray) -> None:
    """Write the disk centres [mm] of configuration q (dof,) into out (N*k, 3)."""
    _forward(q, lengths, k, chain, 0.0, out, out, out, False)


@_inline
def frames_into(q, lengths, k, chain, half, work):
    """FK of q (dof,) into ``work = (disks, segs, joints)`` (see :func:`_forward`)."""
    disks, segs, joints = work
    _forward(q, lengths, k, chain, half, disks, segs, joints, True)


@_jit
def _segment_base(segs: NDArray, i: int) -> tuple[float, float, float]:
    """Base point of segment i: the stage's top (the origin without one), or the last disk
    of segment i - 1."""
    return segs[i, 13], segs[i, 14], segs[i, 15]


@_jit
def _lower_gap(segs: NDArray, i: int, reach: NDArray, q: NDArray) -> float:
    """A lower bound [mm] on the distance from point q to segment i's body axis: every point
    of it lies within the segment's straight length ``reach[i]`` of the segment's base (an
    arc, or the chain's links, is no longer than that)."""
    bx, by, bz = _segment_base(segs, i)
    dx, dy, dz = q[0] - bx, q[1] - by, q[2] - bz
    return math.sqrt(dx * dx + dy * dy + dz * dz) - reach[i]


@_jit
def _distance(disks: NDArray, row: int, c: NDArray) -> float:
    dx, dy, dz = disks[row, 0] - c[0], disks[row, 1] - c[1], disks[row, 2] - c[2]
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@_jit
def _base_distance(segs: NDArray, i: int, c: NDArray) -> float:
    """|segment i's base - c| [mm]."""
    bx, by, bz = _segment_base(segs, i)
    return math.sqrt((bx - c[0]) ** 2 + (by - c[1]) ** 2 + (bz - c[2]) ** 2)


@_inline
def _arc_local(disks, segs, i, k, c):
    """(u, w, d): point c in segment i's bending plane (u towards the bend, w along the
    base's axis) and its distance d [mm] to the arc's full circle (or line), a lower bound
    on its distance to the arc (see :mod:`contiplan.robot.backbone` for the closed form)."""
    bx, by, bz = _segment_base(segs, i)
    dx, dy, dz = c[0] - bx, c[1] - by, c[2] - bz
    x0 = segs[i, 0] * dx + segs[i, 3] * dy + segs[i, 6] * dz  # R^T (c - base)
    x1 = segs[i, 1] * dx + segs[i, 4] * dy + segs[i, 7] * dz
    w = segs[i, 2] * dx + segs[i, 5] * dy + segs[i, 8] * dz
    cg, sg, kappa = segs[i, 9], segs[i, 10], segs[i, 11]
    u = cg * x0 + sg * x1
    v = cg * x1 - sg * x0
    if abs(kappa) < STRAIGHT_BELOW:
        kappa = 0.0
    e = (kappa * (u * u + w * w) - 2.0 * u) / (
        math.sqrt((1.0 - kappa * u) ** 2 + (kappa * w) ** 2) + 1.0
    )
    return u, w, math.sqrt(v * v + e * e)


@_inline
def _arc_position(segs, i, u, w):
    """Arc length s [mm] along segment i of the circle's point nearest to the in-plane point
    (u, w) (:func:`_arc_local`), when it lies on the arc; else -1."""
    kappa, arc = segs[i, 11], segs[i, 12]
    if abs(kappa) < STRAIGHT_BELOW:
        s = w
    else:
        s = math.atan2(kappa * w, 1.0 - kappa * u) / kappa
        period = 2.0 * math.pi / abs(kappa)
        s += math.floor((arc - s) / period) * period  # the last whole turn before the end
    return s if 0.0 <= s <= arc else -1.0


@_jit
def _link_distance(ax, ay, az, bx, by, bz, c):
    """Distance [mm] from point c to the segment from a to b."""
    ex, ey, ez = bx - ax, by - ay, bz - az
    fx, fy, fz = c[0] - ax, c[1] - ay, c[2] - az
    length2 = ex * ex + ey * ey + ez * ez
    t = 0.0 if length2 <= 0.0 else min(max((fx * ex + fy * ey + fz * ez) / length2, 0.0), 1.0)
    gx, gy, gz = fx - t * ex, fy - t * ey, fz - t * ez
    return math.sqrt(gx * gx + gy * gy + gz * gz)


@_inline
def _chain_piece(disks, segs, joints, row, i, k, c):
    """Distance [mm] from c to the chain's links of piece ``row`` (disk row-1 to disk row)."""
    if row == i * k:
        ax, ay, az = _segment_base(segs, i)
    else:
        ax, ay, az = disks[row - 1, 0], disks[row - 1, 1], disks[row - 1, 2]
    jx, jy, jz = joints[row, 0], joints[row, 1], joints[row, 2]
    first = _link_distance(ax, ay, az, jx, jy, jz, c)
    second = _link_distance(jx, jy, jz, disks[row, 0], disks[row, 1], disks[row, 2], c)
    return min(first, second)


@_jit
def segment_clearances_into(
    work: tuple, k: int, reach: NDArray, centers: NDArray, limits: NDArray, chain: bool,
    body: bool, out: NDArray,
) -> None:  # fmt: skip
    """Per segment i, min distance - (D + d) [mm] over its part of the robot and every
    obstacle, into out (N,); +inf with no obstacle.

    The robot is its disk centres (``body`` False, eq. 8) or its whole body axis (SPEC §11)
    of the FK in ``work``; segment i holds its k disks, or its arc (or links) from its base.
    A segment is skipped for an obstacle when the bound of :func:`_lower_gap` shows it
    cannot lower that segment's minimum: exact, and less work for far obstacles.
    """
    disks, segs, joints = work
    for i in range(reach.shape[0]):
        out[i] = np.inf
    for m in range(centers.shape[0]):
        c = centers[m]
        for i in range(reach.shape[0]):
            best = out[i]
            if _lower_gap(segs, i, reach, c) - limits[m] >= best:
                continue
            if body and chain:
                for row in range(i * k, (i + 1) * k):
                    best = min(best, _chain_piece(disks, segs, joints, row, i, k, c) - limits[m])
            elif body:
                u, w, dist = _arc_local(disks, segs, i, k, c)
                if dist - limits[m] >= best:
                    continue  # not even the full circle comes closer
                # on the arc, or else at one of its ends (the distance is unimodal)
                if _arc_position(segs, i, u, w) < 0.0:
                    dist = min(_base_distance(segs, i, c), _distance(disks, (i + 1) * k - 1, c))
                best = min(best, dist - limits[m])
            else:
                for row in range(i * k, (i + 1) * k):
                    best = min(best, _distance(disks, row, c) - limits[m])
            out[i] = best


@_inline
def _body_distance(disks, segs, joints, o, k, chain, c):
    """Exact distance [mm] from point c (3,) to segment o's body axis."""
    if chain:
        best = np.inf
        for row in range(o * k, (o + 1) * k):
            best = min(best, _chain_piece(disks, segs, joints, row, o, k, c))
        return best
    u, w, dist = _arc_local(disks, segs, o, k, c)
    if _arc_position(segs, o, u, w) < 0.0:
        return min(_base_distance(segs, o, c), _distance(disks, (o + 1) * k - 1, c))
    return dist


@_inline
def _piece_gaps(work, i, j, k, chain, body, shapes, point):
    """(gap to the shapes, gap to the non-adjacent outer segments, their index) [mm] of
    piece j of segment i: lower bounds over its samples (their half spacing subtracted);
    the self gap is the smallest over segments o >= i + 2 (inf without self-collision)."""
    disks, segs, joints = work
    n = segs.shape[0]
    self_limit = shapes[6]
    to_shapes, to_self, which = np.inf, np.inf, -1
    if body:
        m, slack = piece_parts(segs, disks, joints, i, j, k, chain, shapes[5])
    else:
        m, slack = 1, 0.0
    for sample in range(m):
        if body:
            x, y, z = piece_sample(segs, disks, joints, i, j, k, chain, m, sample)
        else:
            row = i * k + j
            x, y, z = disks[row, 0], disks[row, 1], disks[row, 2]
        if shapes[0].shape[0] > 0:
            to_shapes = min(to_shapes, shape_gap(shapes, x, y, z) - slack)
        if self_limit > 0.0:
            point[0], point[1], point[2] = x, y, z
            for o in range(i + 2, n):
                gap = _body_distance(disks, segs, joints, o, k, chain, point) - self_limit - slack
                if gap < to_self:
                    to_self, which = gap, o
    return to_shapes, to_self, which


@_inline
def has_shapes(shapes: tuple) -> bool:
    """True when the packed shapes hold a shape or ask for self-collision: else the shape
    code has nothing to do, and its callers skip the call (and the passing of its tuple)."""
    return shapes[0].shape[0] > 0 or shapes[6] > 0.0


@_jit
def shape_clearances_into(work, k, chain, body, shapes, out):
    """Lower each segment's clearance in out (N,) [mm] by its gap to the shapes and, with
    self-collision, to the non-adjacent segments: a pair's gap closes at most at the sum
    of both segments' motion rates, at most twice the outer one's (rates grow outwards),
    so half the gap goes to the outer segment (see :mod:`contiplan.kernels.shapes`). Call
    it when :func:`has_shapes`."""
    n = work[1].shape[0]
    point = np.empty(3)
    for i in range(n):
        for j in range(k):
            to_shapes, to_self, o = _piece_gaps(work, i, j, k, chain, body, shapes, point)
            if to_shapes < out[i]:
                out[i] = to_shapes
            if o >= 0 and 0.5 * to_self < out[o]:
                out[o] = 0.5 * to_self


@_jit
def shape_potential(work, k, chain, body, shapes, gains, u, clear):
    """(U, clearance) with the shapes' and self-collision's repulsion added: each piece
    repelled as by a sphere touching the shape where its gap is (distance ``gap + d +
    margin`` from the body axis, eq. 11). Call it when :func:`has_shapes`."""
    kr, d_0 = gains[1], gains[3]
    n = work[1].shape[0]
    point = np.empty(3)
    for i in range(n):
        for j in range(k):
            to_shapes, to_self, o = _piece_gaps(work, i, j, k, chain, body, shapes, point)
            for gap, limit in ((to_shapes, shapes[7]), (to_self, shapes[6])):
                if gap < clear:
                    clear = gap
                if gap <= 0.0:
                    u = np.inf
                elif gap + limit <= d_0:
                    u += kr * (1.0 / (gap + limit) - 1.0 / d_0)
    return u, clear


@_jit
def potential_of(
    work: tuple,
    k: int,
    reach: NDArray,
    centers: NDArray,
    limits: NDArray,
    target: NDArray,
    gains: NDArray,
    chain: bool,
    body: bool,
) -> tuple[float, float, float]:
    """(U, rho, clearance) for the FK in ``work``: eq. 9-12 and SPEC §4-5, §11.

    The repulsion acts on each disk centre (``body`` False, eq. 11) or on the nearest point
    of each of the N*k pieces of the body axis between two disks. Segments that provably
    neither repel, collide nor set the clearance are skipped, as in
    :func:`segment_clearances_into`.
    """
    disks, segs, joints = work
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
        c = centers[m]
        influence = max(d_0, limits[m])
        for i in range(reach.shape[0]):
            lower = _lower_gap(segs, i, reach, c)
            if lower > influence and lower - limits[m] >= clear:
                continue
            # the body's pieces: where along the arc the nearest point lies (none: -1)
            nearest_s, nearest_d, piece = -1.0, np.inf, segs[i, 12] / k
            previous = 0.0
            if body:
                if not chain:
                    u_c, w_c, nearest_d = _arc_local(disks, segs, i, k, c)
                    if nearest_d > influence:
                        # no piece repels or collides: only the clearance can change
                        if nearest_d - limits[m] < clear:
                            if _arc_position(segs, i, u_c, w_c) < 0.0:
                                nearest_d = min(_base_distance(segs, i, c),
                                                _distance(disks, (i + 1) * k - 1, c))  # fmt: skip
                            clear = min(clear, nearest_d - limits[m])
                        continue
                    nearest_s = _arc_position(segs, i, u_c, w_c)
                previous = _base_distance(segs, i, c)
            for row in range(i * k, (i + 1) * k):
                dist = _distance(disks, row, c)
                if body:
                    here = dist
                    if chain:
                        dist = _chain_piece(disks, segs, joints, row, i, k, c)
                    else:
                        j = row - i * k
                        if j * piece <= nearest_s <= (j + 1) * piece:
                            dist = nearest_d
                        elif previous < dist:
                            dist = previous
                    previous = here
                if dist - limits[m] < clear:
                    clear = dist - limits[m]
                if dist <= limits[m]:
                    u = np.inf
                elif dist <= d_0:
                    u += kr * (1.0 / dist - 1.0 / d_0)
    return u, rho, clear


@_inline
def evaluate(q: NDArray, model: tuple, target: NDArray, work: tuple) -> tuple[float, float, float]:
    """(U, rho [mm], clearance [mm]) of configuration q (2N,) pulled towards ``target``
    (3,) [mm]; ``model`` is :attr:`Kernel.args`, ``work`` is :meth:`Kernel.new_work`."""
    lengths, k, chain, half, centers, limits, _, gains, body, shapes = model
    frames_into(q, lengths, k, chain, half, work)
    u, rho, clear = potential_of(work, k, lengths, centers, limits, target, gains, chain, body)
    if has_shapes(shapes):
        u, clear = shape_potential(work, k, chain, body, shapes, gains, u, clear)
    return u, rho, clear


@_inline
def segment_clearances_at(q: NDArray, model: tuple, work: tuple, out: NDArray) -> float:
    """Per-segment clearances [mm] of configuration q (2N,) into out (N,) (see
    :func:`segment_clearances_into`); returns their minimum, the clearance."""
    lengths, k, chain, half, centers, limits, _, _, body, shapes = model
    frames_into(q, lengths, k, chain, half, work)
    segment_clearances_into(work, k, lengths, centers, limits, chain, body, out)
    if has_shapes(shapes):
        shape_clearances_into(work, k, chain, body, shapes, out)
    return out.min()


@_jit
def new_work(lengths: NDArray, k: int) -> tuple:
    """Fresh work arrays ``(disks, segs, joints)`` for a robot of N = len(lengths)."""
    n = lengths.shape[0]
    return np.empty((n * k, 3)), np.empty((n, SEG_FIELDS)), np.empty((n * k, 3))


_parallel: Any = numba.njit(cache=True, nogil=True, parallel=True)


@_parallel
def evaluate_batch(qs, lengths, k, chain, half, centers, limits, target, gains, body, sk, sp, sm,
                   ss, sv, step, self_limit, shape_limit, poly, out):  # fmt: skip
    """(U, rho, clearance) of every configuration qs (n, 2N) into out (n, 3), in parallel;
    the model's members one by one (the parallel back end passes no tuple of arrays into
    its threads: the tuples are made in each)."""
    n = qs.shape[0]
    chunks = min(n, 256)
    for chunk in numba.prange(chunks):
        shapes = (sk, sp, sm, ss, sv, step, self_limit, shape_limit, poly)
        model = (lengths, k, chain, half, centers, limits, target, gains, body, shapes)
        work = new_work(lengths, k)  # per chunk: allocation is dearer than an evaluation
        for i in range(chunk * n // chunks, (chunk + 1) * n // chunks):
            u, rho, clear = evaluate(qs[i], model, target, work)
            out[i, 0] = u
            out[i, 1] = rho
            out[i, 2] = clear


@_jit
def segment_rates_into(
    qa: NDArray, qb: NDArray, lengths: NDArray, chain: bool, half: float, body: bool, out: NDArray
) -> None:
    """Per segment i, a bound [mm] on any of its points' displacement along qa -> qb, into
    out (N,) (as robot.motion_bound, each joint's reach cut at the end of segment i; the
    insertion s, when qa starts with it, moves every point by its own change)."""
    n = lengths.shape[0]
    stage = qa.shape[0] - 2 * n
    lift = abs(qb[0] - qa[0]) if stage else 0.0
    links = half if chain and body else 0.0  # the chain's joints sit l off the disks
    for i in range(n):
        total = lift
        reach = 0.0
        for j in range(i, -1, -1):  # joints j <= i move segment i; reach: base j to end i
            reach += lengths[j]
            rate_beta = reach + (0.5 * math.pi * half if chain else 0.0) + links
            b, g = stage + 2 * j, stage + 2 * j + 1
            beta_max = max(abs(qa[b]), abs(qb[b]))
            total += rate_beta * abs(qb[b] - qa[b])
            total += beta_max * (reach + links) * abs(qb[g] - qa[g])
        out[i] = total


@_jit
def motion_check(
    qa: NDArray,
    qb: NDArray,
    resolution: float,
    model: tuple,
    work: tuple,
    stop_early: bool,
    extra_margin: float = 0.0,
) -> tuple[bool, float]:
    """(certified free?, lowest sampled clearance [mm]) of the straight motion qa -> qb.

    Conservative advancement, segment by segment: along the motion no point of segment i
    moves faster than the bound B_i of :func:`segment_rates_into` (mm per unit of the motion
    parameter), so from a sample where segment i clears by c_i the next sample is placed
    ``min_i max(c_i - margin, resolution / 2) / B_i`` further, with ``margin = resolution /
    2 + extra_margin``. Everything in between then clears by more than ``extra_margin`` as
    long as every sample clears by more than ``margin``: the motion is certified free,
    however thin the obstacle. ``extra_margin`` [mm] is for callers whose true motion
    strays that far from the straight one. Far from obstacles the samples are sparse; close
    to them they are ``resolution / 2`` of travel apart; segments near the base move slower
    than the tip, which the per-segment bounds exploit.

    With ``stop_early`` the scan ends at the first sample that fails and the clearance
    returned is the lowest seen so far; without it, steps are also kept below
    ``(c_i - lowest) / B_i``, so the true minimum is at least the returned one minus
    ``resolution / 2``.
    """
    clear = np.empty(model[0].shape[0])
    start = segment_clearances_at(qa, model, work, clear)
    return _advance(qa, qb, resolution, model, work, stop_early, extra_margin, clear, start)


@_jit
def _advance(
    qa: NDArray,
    qb: NDArray,
    resolution: float,
    model: tuple,
    work: tuple,
    stop_early: bool,
    extra_margin: float,
    clear: NDArray,
    start: float,
) -> tuple[bool, float]:
    """:func:`motion_check` from its first sample: ``clear`` (N,) holds the segments'
    clearances at qa on entry (``start`` their minimum), and at the last sample on return
    (qb's when the motion is free), so that a chain of motions evaluates each joint once."""
    lengths, _, chain, half, _, _, _, _, body, _ = model
    n = lengths.shape[0]
    rates = np.empty(n)
    segment_rates_into(qa, qb, lengths, chain, half, body, rates)
    q = np.empty_like(qa)
    lowest = np.inf
    margin = 0.5 * resolution + extra_margin
    moving = rates.max() > 0.0
    free = True
    t = 0.0
    c = start
    while True:
        if c < lowest:
            lowest = c
        if c <= margin:
            free = False
            if stop_early:
                break
        if t >= 1.0 or not moving:
            break
        step = np.inf
        for i in range(n):
            if rates[i] > 0.0:
                gap = clear[i] - margin
                if not stop_early:
                    gap = min(gap, clear[i] - lowest)
                step = min(step, max(gap, 0.5 * resolution) / rates[i])
        t = min(1.0, t + step)
        for j in range(qa.shape[0]):
            q[j] = qa[j] + t * (qb[j] - qa[j])
        c = segment_clearances_at(q, model, work, clear)
    return free, lowest


@_jit
def first_failing_chord(
    qs: NDArray, extras: NDArray, resolution: float, model: tuple, work: tuple
) -> int:
    """Index of the first motion ``qs[s] -> qs[s + 1]`` (qs (n, 2N)) that is not certified
    free with ``extras[s]`` [mm] of extra margin (see :func:`motion_check`), or -1."""
    clear = np.empty(model[0].shape[0])
    start = segment_clearances_at(qs[0], model, work, clear)
    for s in range(qs.shape[0] - 1):
        free, _ = _advance(qs[s], qs[s + 1], resolution, model, work, True, extras[s], clear,
                           start)  # fmt: skip
        if not free:
            return s
        start = clear.min()  # the chord ended on qs[s + 1]: its clearances are in clear
    return -1


#: Set once the Python entry points are loaded in this process (:meth:`Kernel.warm`).
_WARM = False


# Entry points for Python callers. Numba types a tuple argument in Python on every call
# (microseconds), an array in C: these take the arrays one by one.


@_jit
def _evaluate_py(q, lengths, k, chain, half, centers, limits, target, gains, body, sk, sp, sm, ss,
                 sv, step, self_limit, shape_limit, poly, disks, segs, joints):  # fmt: skip
    shapes = (sk, sp, sm, ss, sv, step, self_limit, shape_limit, poly)
    model = (lengths, k, chain, half, centers, limits, target, gains, body, shapes)
    return evaluate(q, model, target, (disks, segs, joints))


@_jit
def _motion_check_py(qa, qb, resolution, lengths, k, chain, half, centers, limits, target, gains,
                     body, sk, sp, sm, ss, sv, step, self_limit, shape_limit, poly, disks, segs,
                     joints, stop_early, extra_margin):  # fmt: skip
    shapes = (sk, sp, sm, ss, sv, step, self_limit, shape_limit, poly)
    model = (lengths, k, chain, half, centers, limits, target, gains, body, shapes)
    return motion_check(qa, qb, resolution, model, (disks, segs, joints), stop_early,
                        extra_margin)  # fmt: skip


@_jit
def _first_failing_chord_py(qs, extras, resolution, lengths, k, chain, half, centers, limits,
                            target, gains, body, sk, sp, sm, ss, sv, step, self_limit,
                            shape_limit, poly, disks, segs, joints):  # fmt: skip
    shapes = (sk, sp, sm, ss, sv, step, self_limit, shape_limit, poly)
    model = (lengths, k, chain, half, centers, limits, target, gains, body, shapes)
    return first_failing_chord(qs, extras, resolution, model, (disks, segs, joints))


#: Sampling step [mm] of the body axis against shapes other than spheres (and against the
#: robot's own segments): every point of the axis is within half of it of a sample.
SHAPE_STEP = 5.0
#: The step [mm] in a scene with a tube: a lumen leaves the body a few mm of play, of which
#: the sampling would otherwise take up to half of SHAPE_STEP.
TUBE_STEP = 1.0


def pack_shapes(scene: Scene, robot: Robot, margin: float = 0.0) -> tuple:
    """The scene's shapes and the robot's self-collision packed for the compiled code:
    ``(kinds (S,), params (S, 16), grid_meta (G, 9), grid_start (G,), grid_values (flat),
    step, self_limit, shape_limit, polylines (P, 3))`` (see :mod:`contiplan.kernels.shapes`)."""
    from contiplan.scene.shapes import PARAMS

    kinds: list[int] = []
    params: list[NDArray] = []
    polylines: list[NDArray] = []
    points = 0
    meta: list[list[float]] = []
    starts: list[int] = []
    chunks: list[NDArray] = []
    offset = 0
    limit = robot.body_radius + margin
    for shape in scene.shapes:
        kind, p, grids = shape.pack()
        p = p.copy()
        if grids:
            p[0], p[1] = len(meta), len(grids)
            for g in grids:
                nx, ny, nz = g.values.shape
                meta.append([*g.origin, g.spacing, nx, ny, nz, g.error, g.outside])
                starts.append(offset)
                chunks.append(g.values.ravel())
                offset += g.values.size
        line = getattr(shape, "centerline", None)
        if line is not None:  # a tube: its centerline among the packed polylines
            p[0], p[1] = points, len(line)
            polylines.append(np.asarray(line, dtype=np.float64))
            points += len(line)
        p[15] = limit
        kinds.append(kind)
        params.append(p)
    values = np.concatenate(chunks).astype(np.float32) if chunks else np.zeros(1, np.float32)
    self_limit = 2.0 * robot.body_radius + margin if robot.self_collision else 0.0
    return (np.asarray(kinds, dtype=np.int64),
            np.asarray(params, dtype=np.float64).reshape(-1, PARAMS),
            np.asarray(meta, dtype=np.float64).reshape(-1, 9),
            np.asarray(starts, dtype=np.int64), values,
            TUBE_STEP if polylines else SHAPE_STEP, self_limit, limit,
            np.ascontiguousarray(np.concatenate(polylines) if polylines
                                 else np.zeros((1, 3))))  # fmt: skip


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
    body: bool
    shapes: tuple
    work: tuple

    @classmethod
    def pack(
        cls,
        robot: Robot,
        scene: Scene,
        field: PotentialField,
        target: ArrayLike,
        margin: float = 0.0,
    ) -> Kernel:
        """Pack a model; target is the goal position [mm], shape (3,); ``margin`` [mm] is
        added to every obstacle's ``D + d``, so the clearances are beyond the margin."""
        gains = [field.k_a, field.k_r, field.d_att, field.d_0, field.attraction == "paper"]
        lengths = np.ascontiguousarray(robot.straight_lengths, dtype=np.float64)
        k = robot.disks_per_segment
        return cls(
            lengths=lengths,
            k=k,
            chain=robot.model == "disk-chain",
            half=float(robot.disk_half_spacing or 0.0),
            centers=np.ascontiguousarray(scene.centers, dtype=np.float64),
            limits=np.ascontiguousarray(
                scene.radii + robot.body_radius + margin, dtype=np.float64
            ),  # fmt: skip
            target=np.ascontiguousarray(target, dtype=np.float64),
            gains=np.asarray(gains, dtype=np.float64),
            body=robot.collision == "body",
            shapes=pack_shapes(scene, robot, margin),
            work=new_work(lengths, k),
        )

    def warm(self) -> None:
        """Load (or compile) the entry points Python calls, once per process, so that the
        first plan's timings do not include it."""
        global _WARM
        if _WARM:
            return
        q = np.zeros(self.lengths.shape[0] * 2)
        self.evaluate(q)
        self.motion_check(q, q, 1.0)
        self.first_failing_chord(np.stack([q, q]), np.zeros(1), 1.0)
        _WARM = True

    @property
    def args(self) -> tuple:
        """The packed model as one tuple for compiled code:
        ``(lengths, k, chain, half, centers, limits, target, gains, body, shapes)``."""
        return (self.lengths, self.k, self.chain, self.half, self.centers, self.limits,
                self.target, self.gains, self.body, self.shapes)  # fmt: skip

    def evaluate(self, q: NDArray[np.float64]) -> tuple[float, float, float]:
        """(U, rho [mm], clearance [mm]) of one configuration q (2N,)."""
        return _evaluate_py(q, *self.args[:9], *self.shapes, *self.work)

    def evaluate_batch(self, qs: NDArray[np.float64]) -> NDArray[np.float64]:
        """(U, rho [mm], clearance [mm]) of configurations qs (n, 2N), shape (n, 3)."""
        qs = np.ascontiguousarray(qs, dtype=np.float64)
        out = np.empty((qs.shape[0], 3))
        evaluate_batch(qs, *self.args[:9], *self.shapes, out)
        return out

    def disk_centers(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """Disk centres [mm], shape (N*k, 3), of one configuration q (2N,)."""
        out = np.empty((self.lengths.shape[0] * self.k, 3))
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
        return _motion_check_py(qa, qb, resolution, *self.args[:9], *self.shapes, *self.work,
                                stop_early,
                                extra_margin)  # fmt: skip

    def first_failing_chord(self, qs: NDArray, extras: NDArray, resolution: float) -> int:
        """Index of the first motion qs[s] -> qs[s+1] (qs (n, 2N)) not certified free with
        ``extras[s]`` [mm] of extra margin, or -1."""
        qs = np.ascontiguousarray(qs, dtype=np.float64)
        extras = np.ascontiguousarray(extras, dtype=np.float64)
        return int(
            _first_failing_chord_py(
                qs, extras, resolution, *self.args[:9], *self.shapes, *self.work
            )
        )
