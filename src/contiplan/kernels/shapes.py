"""Compiled distances to obstacle shapes (SPEC §13) and between the robot's own segments.

The body's distance to a sphere has a closed form (:mod:`contiplan.kernels.model`). For the
other shapes the body axis is *sampled*: every piece (disk to disk) of segment i is cut into
``m = ceil(piece / step)`` equal parts and their midpoints are taken, so every point of the
axis is within ``piece / (2 m) <= step / 2`` of a sample. A signed distance is 1-Lipschitz,
so the body's clearance is at least the samples' minimum minus that half spacing: a lower
bound, which is all the certified motion check needs. Shapes give their signed distance in
closed form (capsule, box) or as grids with a proven error (:class:`contiplan.scene.shapes.SdfGrid`,
subtracted here).

The packed scene is a :class:`~contiplan.kernels.model.Shapes`: per shape its kind and
parameters (each kind's own layout, written by its class's ``pack``, and at the offsets
below what the packing adds: its limit ``d + margin``, and where its grids or its polyline
points start and how many there are); per grid its origin, spacing, counts, error and
outside bound, and where its values start; the sampling step; the self-collision limit; the
tubes' centerlines one after another.
"""

from __future__ import annotations

import math

import numpy as np

from contiplan.kernels.clearance import body_distance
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
from contiplan.scene.shapes import Box, Capsule, Shape, Tube

#: The kind codes of the shapes evaluated here (each class holds its own).
CAPSULE, BOX, GRID, TUBE = Capsule.kind, Box.kind, Shape.kind, Tube.kind
#: Offsets in a shape's packed parameters: the first of its grids (or of its polyline's
#: points) and their count, and its limit ``d + margin`` [mm].
FIRST, COUNT, LIMIT = 0, 1, 15


@inline
def _capsule(p, x, y, z):
    ax, ay, az = p[0], p[1], p[2]
    ex, ey, ez = p[3] - ax, p[4] - ay, p[5] - az
    fx, fy, fz = x - ax, y - ay, z - az
    length2 = ex * ex + ey * ey + ez * ez
    t = 0.0 if length2 <= 0.0 else min(max((fx * ex + fy * ey + fz * ez) / length2, 0.0), 1.0)
    gx, gy, gz = fx - t * ex, fy - t * ey, fz - t * ez
    return math.sqrt(gx * gx + gy * gy + gz * gz) - p[6]


@inline
def _box(p, x, y, z):
    dx, dy, dz = x - p[0], y - p[1], z - p[2]
    # R^T (x - c): the rotation is row-major in p[6:15]
    lx = p[6] * dx + p[9] * dy + p[12] * dz
    ly = p[7] * dx + p[10] * dy + p[13] * dz
    lz = p[8] * dx + p[11] * dy + p[14] * dz
    qx, qy, qz = abs(lx) - p[3], abs(ly) - p[4], abs(lz) - p[5]
    ox, oy, oz = max(qx, 0.0), max(qy, 0.0), max(qz, 0.0)
    return math.sqrt(ox * ox + oy * oy + oz * oz) + min(max(qx, max(qy, qz)), 0.0)


@inline
def _grid(meta, start, values, g, x, y, z):
    """Lower bound of a grid's signed distance at (x, y, z) (see SdfGrid.lookup)."""
    h = meta[g, 3]
    nx, ny, nz = int(meta[g, 4]), int(meta[g, 5]), int(meta[g, 6])
    fx, fy, fz = (x - meta[g, 0]) / h, (y - meta[g, 1]) / h, (z - meta[g, 2]) / h
    if fx < 0.0 or fy < 0.0 or fz < 0.0 or fx > nx - 1 or fy > ny - 1 or fz > nz - 1:
        gx = max(max(-fx, fx - (nx - 1)), 0.0)
        gy = max(max(-fy, fy - (ny - 1)), 0.0)
        gz = max(max(-fz, fz - (nz - 1)), 0.0)
        return meta[g, 8] + h * math.sqrt(gx * gx + gy * gy + gz * gz)
    i, j, k = min(int(fx), nx - 2), min(int(fy), ny - 2), min(int(fz), nz - 2)
    u, v, w = fx - i, fy - j, fz - k
    base = start[g] + (i * ny + j) * nz + k
    sy, sx = nz, ny * nz
    c000, c001 = values[base], values[base + 1]
    c010, c011 = values[base + sy], values[base + sy + 1]
    c100, c101 = values[base + sx], values[base + sx + 1]
    c110, c111 = values[base + sx + sy], values[base + sx + sy + 1]
    c00 = c000 + w * (c001 - c000)
    c01 = c010 + w * (c011 - c010)
    c10 = c100 + w * (c101 - c100)
    c11 = c110 + w * (c111 - c110)
    c0 = c00 + v * (c01 - c00)
    c1 = c10 + v * (c11 - c10)
    return c0 + u * (c1 - c0) - meta[g, 7]


@inline
def _tube(p, poly, x, y, z):
    """Radius minus the distance from (x, y, z) to the polyline of points
    ``poly[p[0] : p[0] + p[1]]``: positive inside the lumen."""
    best = np.inf
    first, count = int(p[FIRST]), int(p[COUNT])
    for j in range(first, first + count - 1):
        ax, ay, az = poly[j, 0], poly[j, 1], poly[j, 2]
        ex, ey, ez = poly[j + 1, 0] - ax, poly[j + 1, 1] - ay, poly[j + 1, 2] - az
        fx, fy, fz = x - ax, y - ay, z - az
        t = min(max((fx * ex + fy * ey + fz * ez) / (ex * ex + ey * ey + ez * ez), 0.0), 1.0)
        gx, gy, gz = fx - t * ex, fy - t * ey, fz - t * ez
        best = min(best, gx * gx + gy * gy + gz * gz)
    return p[2] - math.sqrt(best)


@jit
def shape_gap(shapes, x, y, z):
    """min over shapes of (lower bound of its signed distance at (x, y, z)) - its limit [mm];
    +inf with no shape."""
    kinds, params, meta = shapes.kinds, shapes.params, shapes.grid_meta
    start, values = shapes.grid_start, shapes.grid_values
    best = np.inf
    for s in range(kinds.shape[0]):
        p = params[s]
        if kinds[s] == CAPSULE:
            d = _capsule(p, x, y, z)
        elif kinds[s] == BOX:
            d = _box(p, x, y, z)
        elif kinds[s] == TUBE:
            d = _tube(p, shapes.polylines, x, y, z)
        else:
            d = -np.inf
            for g in range(int(p[FIRST]), int(p[FIRST]) + int(p[COUNT])):  # the best of its grids
                d = max(d, _grid(meta, start, values, g, x, y, z))
        best = min(best, d - p[LIMIT])
    return best


@inline
def arc_point(segs, disks, i, k, s):
    """Point [mm] at arc length s of segment i's arc (fixed-arc model)."""
    bx, by, bz = segs[i, SEG_BASE], segs[i, SEG_BASE + 1], segs[i, SEG_BASE + 2]
    kappa = segs[i, SEG_CURVATURE]
    b = kappa * s
    if abs(b) < 1e-8:
        u, w = 0.5 * b * s, s * (1.0 - b * b / 6.0)
    else:
        sh = math.sin(0.5 * b)
        u, w = 2.0 * sh * sh / kappa, math.sin(b) / kappa
    lx, ly, lz = u * segs[i, SEG_COS_GAMMA], u * segs[i, SEG_SIN_GAMMA], w
    r = SEG_ROTATION
    return (bx + segs[i, r] * lx + segs[i, r + 1] * ly + segs[i, r + 2] * lz,
            by + segs[i, r + 3] * lx + segs[i, r + 4] * ly + segs[i, r + 5] * lz,
            bz + segs[i, r + 6] * lx + segs[i, r + 7] * ly + segs[i, r + 8] * lz)  # fmt: skip


@inline
def piece_parts(segs, disks, joints, i, j, k, chain, step):
    """(number of sample parts, half spacing [mm]) of piece j of segment i."""
    if chain:
        return 2 * max(1, math.ceil(segs[i, SEG_ARC] / (2.0 * k * step))), 0.5 * step
    piece = segs[i, SEG_ARC] / k
    m = max(1, math.ceil(piece / step))
    return m, 0.5 * piece / m


@inline
def piece_sample(segs, disks, joints, i, j, k, chain, m, at):
    """Sample ``at`` of m on piece j of segment i: a midpoint of its arc, or of its links (the
    first half of the samples on the link to the joint, the second on the next one)."""
    if chain:
        row = i * k + j
        if row == i * k:
            ax, ay, az = segs[i, SEG_BASE], segs[i, SEG_BASE + 1], segs[i, SEG_BASE + 2]
        else:
            ax, ay, az = disks[row - 1, 0], disks[row - 1, 1], disks[row - 1, 2]
        jx, jy, jz = joints[row, 0], joints[row, 1], joints[row, 2]
        half = m // 2
        if at < half:
            f = (at + 0.5) / half
            return ax + f * (jx - ax), ay + f * (jy - ay), az + f * (jz - az)
        f = (at - half + 0.5) / half
        return (jx + f * (disks[row, 0] - jx), jy + f * (disks[row, 1] - jy),
                jz + f * (disks[row, 2] - jz))  # fmt: skip
    piece = segs[i, SEG_ARC] / k
    return arc_point(segs, disks, i, k, (j + (at + 0.5) / m) * piece)


@inline
def _piece_gaps(work, i, j, k, chain, body, shapes, point):
    """(gap to the shapes, gap to the non-adjacent outer segments, their index) [mm] of
    piece j of segment i: lower bounds over its samples (their half spacing subtracted);
    the self gap is the smallest over segments o >= i + 2 (inf without self-collision)."""
    disks, segs, joints = work
    n = segs.shape[0]
    self_limit = shapes.self_limit
    to_shapes, to_self, which = np.inf, np.inf, -1
    if body:
        m, slack = piece_parts(segs, disks, joints, i, j, k, chain, shapes.step)
    else:
        m, slack = 1, 0.0
    for sample in range(m):
        if body:
            x, y, z = piece_sample(segs, disks, joints, i, j, k, chain, m, sample)
        else:
            row = i * k + j
            x, y, z = disks[row, 0], disks[row, 1], disks[row, 2]
        if shapes.kinds.shape[0] > 0:
            to_shapes = min(to_shapes, shape_gap(shapes, x, y, z) - slack)
        if self_limit > 0.0:
            point[0], point[1], point[2] = x, y, z
            for o in range(i + 2, n):
                gap = body_distance(disks, segs, joints, o, k, chain, point) - self_limit - slack
                if gap < to_self:
                    to_self, which = gap, o
    return to_shapes, to_self, which


@inline
def has_shapes(shapes) -> bool:
    """True when the packed shapes hold a shape or ask for self-collision: else the shape
    code has nothing to do, and its callers skip the call (and the passing of its tuple)."""
    return shapes.kinds.shape[0] > 0 or shapes.self_limit > 0.0


@jit
def shape_clearances_into(work, k, chain, body, shapes, out):
    """Lower each segment's clearance in out (N,) [mm] by its gap to the shapes and, with
    self-collision, to the non-adjacent segments: a pair's gap closes at most at the sum
    of both segments' motion rates, at most twice the outer one's (rates grow outwards),
    so half the gap goes to the outer segment (see the module docstring). Call
    it when :func:`has_shapes`."""
    n = work.segs.shape[0]
    point = np.empty(3)
    for i in range(n):
        for j in range(k):
            to_shapes, to_self, o = _piece_gaps(work, i, j, k, chain, body, shapes, point)
            if to_shapes < out[i]:
                out[i] = to_shapes
            if o >= 0 and 0.5 * to_self < out[o]:
                out[o] = 0.5 * to_self


@jit
def shape_potential(work, k, chain, body, shapes, gains, u, clear):
    """(U, clearance) with the shapes' and self-collision's repulsion added: each piece
    repelled as by a sphere touching the shape where its gap is (distance ``gap + d +
    margin`` from the body axis, eq. 11). Call it when :func:`has_shapes`."""
    kr, d_0 = gains.k_r, gains.d_0
    n = work.segs.shape[0]
    point = np.empty(3)
    for i in range(n):
        for j in range(k):
            to_shapes, to_self, o = _piece_gaps(work, i, j, k, chain, body, shapes, point)
            for gap, limit in ((to_shapes, shapes.shape_limit), (to_self, shapes.self_limit)):
                if gap < clear:
                    clear = gap
                if gap <= 0.0:
                    u = np.inf
                elif gap + limit <= d_0:
                    u += kr * (1.0 / (gap + limit) - 1.0 / d_0)
    return u, clear
