"""Compiled distances to obstacle shapes: at a point, and along a segment.

Shapes give their signed distance at a point in closed form (capsule, box, tube) or as
grids with a proven error (:class:`contiplan.scene.sdf_grids.SdfGrid`, subtracted here), and
a lower bound of it along a straight segment (:func:`chord_gap`: closed forms for capsules,
boxes and tubes). Where the robot's body samples them: :mod:`contiplan.kernels.shape_clearance`.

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
#: Offsets of each kind's own parameters, as its class's ``pack`` writes them.
CAPSULE_A, CAPSULE_B, CAPSULE_RADIUS = Capsule.A, Capsule.B, Capsule.RADIUS
BOX_CENTER, BOX_HALF, BOX_ROTATION = Box.CENTER, Box.HALF, Box.ROTATION
TUBE_RADIUS = Tube.RADIUS


@inline
def _capsule(p, x, y, z):
    a, b = CAPSULE_A, CAPSULE_B
    ax, ay, az = p[a], p[a + 1], p[a + 2]
    ex, ey, ez = p[b] - ax, p[b + 1] - ay, p[b + 2] - az
    fx, fy, fz = x - ax, y - ay, z - az
    length2 = ex * ex + ey * ey + ez * ez
    t = 0.0 if length2 <= 0.0 else min(max((fx * ex + fy * ey + fz * ez) / length2, 0.0), 1.0)
    gx, gy, gz = fx - t * ex, fy - t * ey, fz - t * ez
    return math.sqrt(gx * gx + gy * gy + gz * gz) - p[CAPSULE_RADIUS]


@inline
def _box(p, x, y, z):
    c, h, r = BOX_CENTER, BOX_HALF, BOX_ROTATION
    dx, dy, dz = x - p[c], y - p[c + 1], z - p[c + 2]
    # R^T (x - c): the rotation is row-major in p[r : r + 9]
    lx = p[r] * dx + p[r + 3] * dy + p[r + 6] * dz
    ly = p[r + 1] * dx + p[r + 4] * dy + p[r + 7] * dz
    lz = p[r + 2] * dx + p[r + 5] * dy + p[r + 8] * dz
    qx, qy, qz = abs(lx) - p[h], abs(ly) - p[h + 1], abs(lz) - p[h + 2]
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
    ``poly[p[FIRST] : p[FIRST] + p[COUNT]]``: positive inside the lumen."""
    best = np.inf
    first, count = int(p[FIRST]), int(p[COUNT])
    for j in range(first, first + count - 1):
        ax, ay, az = poly[j, 0], poly[j, 1], poly[j, 2]
        ex, ey, ez = poly[j + 1, 0] - ax, poly[j + 1, 1] - ay, poly[j + 1, 2] - az
        fx, fy, fz = x - ax, y - ay, z - az
        t = min(max((fx * ex + fy * ey + fz * ez) / (ex * ex + ey * ey + ez * ez), 0.0), 1.0)
        gx, gy, gz = fx - t * ex, fy - t * ey, fz - t * ez
        best = min(best, gx * gx + gy * gy + gz * gz)
    return p[TUBE_RADIUS] - math.sqrt(best)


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
def segment_pair(ax, ay, az, bx, by, bz, cx, cy, cz, dx, dy, dz):
    """Distance [mm] between segments a-b and c-d (either may be a point): the closest
    points by the clamped closed form (Ericson, Real-Time Collision Detection, 5.1.9)."""
    d1x, d1y, d1z = bx - ax, by - ay, bz - az
    d2x, d2y, d2z = dx - cx, dy - cy, dz - cz
    rx, ry, rz = ax - cx, ay - cy, az - cz
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    tiny = 1e-18
    if a <= tiny and e <= tiny:
        s, t = 0.0, 0.0
    elif a <= tiny:
        s, t = 0.0, min(max(f / e, 0.0), 1.0)
    else:
        c = d1x * rx + d1y * ry + d1z * rz
        if e <= tiny:
            s, t = min(max(-c / a, 0.0), 1.0), 0.0
        else:
            b = d1x * d2x + d1y * d2y + d1z * d2z
            denom = a * e - b * b
            s = min(max((b * f - c * e) / denom, 0.0), 1.0) if denom > tiny else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                s, t = min(max(-c / a, 0.0), 1.0), 0.0
            elif t > 1.0:
                s, t = min(max((b - c) / a, 0.0), 1.0), 1.0
    gx = ax + s * d1x - (cx + t * d2x)
    gy = ay + s * d1y - (cy + t * d2y)
    gz = az + s * d1z - (cz + t * d2z)
    return math.sqrt(gx * gx + gy * gy + gz * gz)


#: Golden-section rounds of the search along a segment for a box's lowest distance (the
#: bracket shrinks to 0.618^rounds of the segment).
GOLDEN_ROUNDS = 40


@inline
def _box_chord(p, ax, ay, az, bx, by, bz):
    """The lowest signed distance of a box along the segment a-b: convex, so golden-section
    search finds it (less 1e-9 mm for what the search leaves)."""
    ratio = 0.6180339887498949
    dx, dy, dz = bx - ax, by - ay, bz - az
    lo, hi = 0.0, 1.0
    x1, x2 = hi - ratio * (hi - lo), lo + ratio * (hi - lo)
    f1 = _box(p, ax + x1 * dx, ay + x1 * dy, az + x1 * dz)
    f2 = _box(p, ax + x2 * dx, ay + x2 * dy, az + x2 * dz)
    for _ in range(GOLDEN_ROUNDS):
        if f1 <= f2:
            hi, x2, f2 = x2, x1, f1
            x1 = hi - ratio * (hi - lo)
            f1 = _box(p, ax + x1 * dx, ay + x1 * dy, az + x1 * dz)
        else:
            lo, x1, f1 = x1, x2, f2
            x2 = lo + ratio * (hi - lo)
            f2 = _box(p, ax + x2 * dx, ay + x2 * dy, az + x2 * dz)
    ends = min(_box(p, ax, ay, az), _box(p, bx, by, bz))
    return min(min(f1, f2), ends) - 1e-9


@inline
def _tube_chord(p, poly, ax, ay, az, bx, by, bz):
    """A lower bound of a tube's signed distance along the segment a-b: each point of it is
    within max(dist(a, sigma), dist(b, sigma)) of any piece sigma of the centerline."""
    best = np.inf
    first, count = int(p[FIRST]), int(p[COUNT])
    for j in range(first, first + count - 1):
        cx, cy, cz = poly[j, 0], poly[j, 1], poly[j, 2]
        dx, dy, dz = poly[j + 1, 0], poly[j + 1, 1], poly[j + 1, 2]
        reach = max(segment_pair(ax, ay, az, ax, ay, az, cx, cy, cz, dx, dy, dz),
                    segment_pair(bx, by, bz, bx, by, bz, cx, cy, cz, dx, dy, dz))  # fmt: skip
        best = min(best, reach)
    return p[TUBE_RADIUS] - best


@jit
def chord_gap(shapes, ax, ay, az, bx, by, bz):
    """min over shapes of (a lower bound of its signed distance along the segment a-b) - its
    limit [mm]: closed forms for capsules, boxes and tubes; -inf for a shape packed as
    grids (no better bound than its points' Lipschitz one)."""
    best = np.inf
    for s in range(shapes.kinds.shape[0]):
        p = shapes.params[s]
        kind = shapes.kinds[s]
        if kind == CAPSULE:
            a, b = CAPSULE_A, CAPSULE_B
            d = segment_pair(ax, ay, az, bx, by, bz, p[a], p[a + 1], p[a + 2], p[b], p[b + 1],
                             p[b + 2]) - p[CAPSULE_RADIUS]  # fmt: skip
        elif kind == BOX:
            d = _box_chord(p, ax, ay, az, bx, by, bz)
        elif kind == TUBE:
            d = _tube_chord(p, shapes.polylines, ax, ay, az, bx, by, bz)
        else:
            return -np.inf
        best = min(best, d - p[LIMIT])
    return best
