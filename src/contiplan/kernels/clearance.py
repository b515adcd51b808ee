"""Compiled clearance of the robot's body to spheres, and distances to its segments.

For each segment the distance from a sphere's centre to the body has a closed form: to the
arc of the fixed-arc model (the point's distance to the arc's circle in the bending plane,
or to an end of the arc when the circle's nearest point is not on it, see
:mod:`contiplan.robot.backbone`), to the links of the disk chain, or to the disk centres
alone (the paper's eq. 8). All read the FK in a :class:`~contiplan.kernels.model.Work`.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from contiplan.kernels.model import (
    SEG_ARC,
    SEG_BASE,
    SEG_COS_GAMMA,
    SEG_CURVATURE,
    SEG_ROTATION,
    SEG_SIN_GAMMA,
    inline,
    jit,
)
from contiplan.robot.backbone import STRAIGHT_BELOW


@jit
def segment_base(segs: NDArray, i: int) -> tuple[float, float, float]:
    """Base point of segment i: the stage's top (the origin without one), or the last disk
    of segment i - 1."""
    return segs[i, SEG_BASE], segs[i, SEG_BASE + 1], segs[i, SEG_BASE + 2]


@jit
def lower_gap(segs: NDArray, i: int, reach: NDArray, q: NDArray) -> float:
    """A lower bound [mm] on the distance from point q to segment i's body axis: every point
    of it lies within the segment's straight length ``reach[i]`` of the segment's base (an
    arc, or the chain's links, is no longer than that)."""
    bx, by, bz = segment_base(segs, i)
    dx, dy, dz = q[0] - bx, q[1] - by, q[2] - bz
    return math.sqrt(dx * dx + dy * dy + dz * dz) - reach[i]


@jit
def point_distance(disks: NDArray, row: int, c: NDArray) -> float:
    dx, dy, dz = disks[row, 0] - c[0], disks[row, 1] - c[1], disks[row, 2] - c[2]
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@jit
def base_distance(segs: NDArray, i: int, c: NDArray) -> float:
    """|segment i's base - c| [mm]."""
    bx, by, bz = segment_base(segs, i)
    return math.sqrt((bx - c[0]) ** 2 + (by - c[1]) ** 2 + (bz - c[2]) ** 2)


@inline
def arc_local(disks, segs, i, k, c):
    """(u, w, d): point c in segment i's bending plane (u towards the bend, w along the
    base's axis) and its distance d [mm] to the arc's full circle (or line), a lower bound
    on its distance to the arc (see :mod:`contiplan.robot.backbone` for the closed form)."""
    bx, by, bz = segment_base(segs, i)
    dx, dy, dz = c[0] - bx, c[1] - by, c[2] - bz
    r = SEG_ROTATION
    x0 = segs[i, r] * dx + segs[i, r + 3] * dy + segs[i, r + 6] * dz  # R^T (c - base)
    x1 = segs[i, r + 1] * dx + segs[i, r + 4] * dy + segs[i, r + 7] * dz
    w = segs[i, r + 2] * dx + segs[i, r + 5] * dy + segs[i, r + 8] * dz
    cg, sg, kappa = segs[i, SEG_COS_GAMMA], segs[i, SEG_SIN_GAMMA], segs[i, SEG_CURVATURE]
    u = cg * x0 + sg * x1
    v = cg * x1 - sg * x0
    if abs(kappa) < STRAIGHT_BELOW:
        kappa = 0.0
    e = (kappa * (u * u + w * w) - 2.0 * u) / (
        math.sqrt((1.0 - kappa * u) ** 2 + (kappa * w) ** 2) + 1.0
    )
    return u, w, math.sqrt(v * v + e * e)


@inline
def arc_position(segs, i, u, w):
    """Arc length s [mm] along segment i of the circle's point nearest to the in-plane point
    (u, w) (:func:`arc_local`), when it lies on the arc; else -1."""
    kappa, arc = segs[i, SEG_CURVATURE], segs[i, SEG_ARC]
    if abs(kappa) < STRAIGHT_BELOW:
        s = w
    else:
        s = math.atan2(kappa * w, 1.0 - kappa * u) / kappa
        period = 2.0 * math.pi / abs(kappa)
        s += math.floor((arc - s) / period) * period  # the last whole turn before the end
    return s if 0.0 <= s <= arc else -1.0


@jit
def link_distance(ax, ay, az, bx, by, bz, c):
    """Distance [mm] from point c to the segment from a to b."""
    ex, ey, ez = bx - ax, by - ay, bz - az
    fx, fy, fz = c[0] - ax, c[1] - ay, c[2] - az
    length2 = ex * ex + ey * ey + ez * ez
    t = 0.0 if length2 <= 0.0 else min(max((fx * ex + fy * ey + fz * ez) / length2, 0.0), 1.0)
    gx, gy, gz = fx - t * ex, fy - t * ey, fz - t * ez
    return math.sqrt(gx * gx + gy * gy + gz * gz)


@inline
def chain_piece(disks, segs, joints, row, i, k, c):
    """Distance [mm] from c to the chain's links of piece ``row`` (disk row-1 to disk row)."""
    if row == i * k:
        ax, ay, az = segment_base(segs, i)
    else:
        ax, ay, az = disks[row - 1, 0], disks[row - 1, 1], disks[row - 1, 2]
    jx, jy, jz = joints[row, 0], joints[row, 1], joints[row, 2]
    first = link_distance(ax, ay, az, jx, jy, jz, c)
    second = link_distance(jx, jy, jz, disks[row, 0], disks[row, 1], disks[row, 2], c)
    return min(first, second)


@jit
def segment_clearances_into(
    work: tuple, k: int, reach: NDArray, centers: NDArray, limits: NDArray, chain: bool,
    body: bool, out: NDArray,
) -> None:  # fmt: skip
    """Per segment i, min distance - (D + d) [mm] over its part of the robot and every
    obstacle, into out (N,); +inf with no obstacle.

    The robot is its disk centres (``body`` False, eq. 8) or its whole body axis
    of the FK in ``work``; segment i holds its k disks, or its arc (or links) from its base.
    A segment is skipped for an obstacle when the bound of :func:`lower_gap` shows it
    cannot lower that segment's minimum: exact, and less work for far obstacles.
    """
    disks, segs, joints = work
    for i in range(reach.shape[0]):
        out[i] = np.inf
    for m in range(centers.shape[0]):
        c = centers[m]
        for i in range(reach.shape[0]):
            best = out[i]
            if lower_gap(segs, i, reach, c) - limits[m] >= best:
                continue
            if body and chain:
                for row in range(i * k, (i + 1) * k):
                    best = min(best, chain_piece(disks, segs, joints, row, i, k, c) - limits[m])
            elif body:
                u, w, dist = arc_local(disks, segs, i, k, c)
                if dist - limits[m] >= best:
                    continue  # not even the full circle comes closer
                # on the arc, or else at one of its ends (the distance is unimodal)
                if arc_position(segs, i, u, w) < 0.0:
                    dist = min(base_distance(segs, i, c), point_distance(disks, (i + 1) * k - 1, c))
                best = min(best, dist - limits[m])
            else:
                for row in range(i * k, (i + 1) * k):
                    best = min(best, point_distance(disks, row, c) - limits[m])
            out[i] = best


@inline
def body_distance(disks, segs, joints, o, k, chain, c):
    """Exact distance [mm] from point c (3,) to segment o's body axis."""
    if chain:
        best = np.inf
        for row in range(o * k, (o + 1) * k):
            best = min(best, chain_piece(disks, segs, joints, row, o, k, c))
        return best
    u, w, dist = arc_local(disks, segs, o, k, c)
    if arc_position(segs, o, u, w) < 0.0:
        return min(base_distance(segs, o, c), point_distance(disks, (o + 1) * k - 1, c))
    return dist
