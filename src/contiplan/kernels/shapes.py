"""Compiled distances to obstacle shapes (SPEC §13) and between the robot's own segments.

The body's distance to a sphere has a closed form (:mod:`contiplan.kernels.model`). For the
other shapes the body axis is *sampled*: every piece (disk to disk) of segment i is cut into
``m = ceil(piece / step)`` equal parts and their midpoints are taken, so every point of the
axis is within ``piece / (2 m) <= step / 2`` of a sample. A signed distance is 1-Lipschitz,
so the body's clearance is at least the samples' minimum minus that half spacing: a lower
bound, which is all the certified motion check needs. Shapes give their signed distance in
closed form (capsule, box) or as grids with a proven error (:class:`contiplan.scene.shapes.SdfGrid`,
subtracted here).

The packed scene is ``shapes = (kinds (S,), params (S, 16), grid_meta (G, 9), grid_start
(G,), grid_values (flat float32), step, self_limit, shape_limit, polylines (P, 3))``: per
shape its kind and parameters
(``params[s, 15]`` its limit ``d + margin``, ``params[s, 0:2]`` the first grid and count for
grids); per grid its origin, spacing, counts, error and outside bound, and where its values
start; ``step`` [mm] the sampling step; ``self_limit`` [mm] ``2 d + margin`` when
non-adjacent segments must clear each other (``[robot] self_collision``), else 0;
``shape_limit`` [mm] ``d + margin``; ``polylines`` the tubes' centerlines, one after another
(a tube's ``params[s, 0:2]`` say where its points start and how many).
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np

from contiplan.scene.shapes import Box, Capsule, Shape, Tube

_jit: Any = numba.njit(cache=True, fastmath=False, nogil=True)
_inline: Any = numba.njit(cache=True, fastmath=False, nogil=True, inline="always")

#: The kind codes of the shapes evaluated here (each class holds its own).
CAPSULE, BOX, GRID, TUBE = Capsule.kind, Box.kind, Shape.kind, Tube.kind


@_inline
def _capsule(p, x, y, z):
    ax, ay, az = p[0], p[1], p[2]
    ex, ey, ez = p[3] - ax, p[4] - ay, p[5] - az
    fx, fy, fz = x - ax, y - ay, z - az
    length2 = ex * ex + ey * ey + ez * ez
    t = 0.0 if length2 <= 0.0 else min(max((fx * ex + fy * ey + fz * ez) / length2, 0.0), 1.0)
    gx, gy, gz = fx - t * ex, fy - t * ey, fz - t * ez
    return math.sqrt(gx * gx + gy * gy + gz * gz) - p[6]


@_inline
def _box(p, x, y, z):
    dx, dy, dz = x - p[0], y - p[1], z - p[2]
    # R^T (x - c): the rotation is row-major in p[6:15]
    lx = p[6] * dx + p[9] * dy + p[12] * dz
    ly = p[7] * dx + p[10] * dy + p[13] * dz
    lz = p[8] * dx + p[11] * dy + p[14] * dz
    qx, qy, qz = abs(lx) - p[3], abs(ly) - p[4], abs(lz) - p[5]
    ox, oy, oz = max(qx, 0.0), max(qy, 0.0), max(qz, 0.0)
    return math.sqrt(ox * ox + oy * oy + oz * oz) + min(max(qx, max(qy, qz)), 0.0)


@_inline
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


@_inline
def _tube(p, poly, x, y, z):
    """Radius minus the distance from (x, y, z) to the polyline of points
    ``poly[p[0] : p[0] + p[1]]``: positive inside the lumen."""
    best = np.inf
    first, count = int(p[0]), int(p[1])
    for j in range(first, first + count - 1):
        ax, ay, az = poly[j, 0], poly[j, 1], poly[j, 2]
        ex, ey, ez = poly[j + 1, 0] - ax, poly[j + 1, 1] - ay, poly[j + 1, 2] - az
        fx, fy, fz = x - ax, y - ay, z - az
        t = min(max((fx * ex + fy * ey + fz * ez) / (ex * ex + ey * ey + ez * ez), 0.0), 1.0)
        gx, gy, gz = fx - t * ex, fy - t * ey, fz - t * ez
        best = min(best, gx * gx + gy * gy + gz * gz)
    return p[2] - math.sqrt(best)


@_jit
def shape_gap(shapes, x, y, z):
    """min over shapes of (lower bound of its signed distance at (x, y, z)) - its limit [mm];
    +inf with no shape."""
    kinds, params, meta, start, values = shapes[0], shapes[1], shapes[2], shapes[3], shapes[4]
    best = np.inf
    for s in range(kinds.shape[0]):
        p = params[s]
        if kinds[s] == CAPSULE:
            d = _capsule(p, x, y, z)
        elif kinds[s] == BOX:
            d = _box(p, x, y, z)
        elif kinds[s] == TUBE:
            d = _tube(p, shapes[8], x, y, z)
        else:
            d = -np.inf
            for g in range(int(p[0]), int(p[0]) + int(p[1])):  # the best of its grids
                d = max(d, _grid(meta, start, values, g, x, y, z))
        best = min(best, d - p[15])
    return best


@_inline
def arc_point(segs, disks, i, k, s):
    """Point [mm] at arc length s of segment i's arc (fixed-arc model)."""
    bx, by, bz = segs[i, 13], segs[i, 14], segs[i, 15]  # the segment's base point
    kappa = segs[i, 11]
    b = kappa * s
    if abs(b) < 1e-8:
        u, w = 0.5 * b * s, s * (1.0 - b * b / 6.0)
    else:
        sh = math.sin(0.5 * b)
        u, w = 2.0 * sh * sh / kappa, math.sin(b) / kappa
    lx, ly, lz = u * segs[i, 9], u * segs[i, 10], w
    return (bx + segs[i, 0] * lx + segs[i, 1] * ly + segs[i, 2] * lz,
            by + segs[i, 3] * lx + segs[i, 4] * ly + segs[i, 5] * lz,
            bz + segs[i, 6] * lx + segs[i, 7] * ly + segs[i, 8] * lz)  # fmt: skip


@_inline
def piece_parts(segs, disks, joints, i, j, k, chain, step):
    """(number of sample parts, half spacing [mm]) of piece j of segment i."""
    if chain:
        return 2 * max(1, math.ceil(segs[i, 12] / (2.0 * k * step))), 0.5 * step
    piece = segs[i, 12] / k
    m = max(1, math.ceil(piece / step))
    return m, 0.5 * piece / m


@_inline
def piece_sample(segs, disks, joints, i, j, k, chain, m, at):
    """Sample ``at`` of m on piece j of segment i: a midpoint of its arc, or of its links (the
    first half of the samples on the link to the joint, the second on the next one)."""
    if chain:
        row = i * k + j
        if row == i * k:
            ax, ay, az = segs[i, 13], segs[i, 14], segs[i, 15]  # the segment's base point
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
    piece = segs[i, 12] / k
    return arc_point(segs, disks, i, k, (j + (at + 0.5) / m) * piece)
