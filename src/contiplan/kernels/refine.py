"""Compiled refinement of a piece's gap: branch and bound along the piece's arc.

The cheap gap of a piece (:mod:`contiplan.kernels.shape_clearance`) samples the body's axis
and subtracts half the sample spacing. Where that bound is too low to decide (a piece near
a wall), the piece is refined here: its distance to the shapes is minimised along its arc
length by branch and bound, an interval discarded once a lower bound over it is no lower
than the best value found less the tolerance, split in two otherwise. The lower bounds are
the Lipschitz one, ``(f_a + f_b - w) / 2`` over an interval of length w (a signed distance
changes by at most the distance travelled), and the chord one, the lowest gap along the
chord between the interval's ends (:func:`contiplan.kernels.shapes.chord_gap`) less the
sagitta by which the arc strays from it. The result is a lower bound of the piece's true
gap within the tolerance of it for closed-form shapes, and within a grid's error for a
shape packed as grids.

A disk-chain piece is two straight links, searched one after the other; the sagitta of a
straight link is 0, so a chord bound is exact there.
"""

from __future__ import annotations

import math

import numpy as np

from contiplan.kernels.clearance import body_distance
from contiplan.kernels.model import SEG_ARC, SEG_BASE, SEG_CURVATURE, jit
from contiplan.kernels.shapes import arc_point, chord_gap, shape_gap

#: Tolerance [mm] of a refined gap: the lower bound is within it of the true gap.
REFINE_TOLERANCE = 1e-3
#: The most intervals kept at once per piece; beyond it an interval keeps its lower bound.
STACK = 256


@jit
def _link_ends(work, i, j, k, link):
    """The ends (a, b) of link ``link`` (0 or 1) of a disk-chain piece j of segment i."""
    disks, segs, joints = work.disks, work.segs, work.joints
    row = i * k + j
    if link == 0:
        if j == 0:
            ax, ay, az = segs[i, SEG_BASE], segs[i, SEG_BASE + 1], segs[i, SEG_BASE + 2]
        else:
            ax, ay, az = disks[row - 1, 0], disks[row - 1, 1], disks[row - 1, 2]
        return ax, ay, az, joints[row, 0], joints[row, 1], joints[row, 2]
    return (joints[row, 0], joints[row, 1], joints[row, 2], disks[row, 0], disks[row, 1],
            disks[row, 2])  # fmt: skip


@jit
def _point(work, i, j, k, chain, link, s):
    """The point [mm] at arc length s from the start of the piece's arc (or of its link)."""
    if chain:
        ax, ay, az, bx, by, bz = _link_ends(work, i, j, k, link)
        length = math.sqrt((bx - ax) ** 2 + (by - ay) ** 2 + (bz - az) ** 2)
        f = 0.0 if length <= 0.0 else s / length
        return ax + f * (bx - ax), ay + f * (by - ay), az + f * (bz - az)
    piece = work.segs[i, SEG_ARC] / k
    return arc_point(work.segs, work.disks, i, k, j * piece + s)


@jit
def _span(work, i, j, k, chain, link):
    """(length [mm], curvature [1/mm]) of the piece's arc, or of its link."""
    if chain:
        ax, ay, az, bx, by, bz = _link_ends(work, i, j, k, link)
        return math.sqrt((bx - ax) ** 2 + (by - ay) ** 2 + (bz - az) ** 2), 0.0
    return work.segs[i, SEG_ARC] / k, work.segs[i, SEG_CURVATURE]


@jit
def _sagitta(kappa, width):
    """How far [mm] a sub-arc of length ``width`` and curvature kappa strays from its chord."""
    if kappa == 0.0:
        return 0.0
    s = math.sin(0.25 * abs(kappa) * width)
    return 2.0 * s * s / abs(kappa)


@jit
def _gap(work, i, j, k, chain, link, s, shapes, target, point):
    """The gap [mm] at arc length s: to the shapes (``target`` < 0), or to outer segment
    ``target`` (its axis less the self-collision limit)."""
    x, y, z = _point(work, i, j, k, chain, link, s)
    if target < 0:
        return shape_gap(shapes, x, y, z)
    point[0], point[1], point[2] = x, y, z
    return (body_distance(work.disks, work.segs, work.joints, target, k, chain, point)
            - shapes.self_limit)  # fmt: skip


@jit
def refined_gap(work, i, j, k, chain, shapes, target, tolerance):
    """A lower bound [mm] of the gap of piece j of segment i, within ``tolerance`` of the
    true one for closed-form shapes: to the shapes when ``target`` < 0, else to outer
    segment ``target`` (see the module docstring)."""
    point = np.empty(3)
    lo = np.empty(STACK)
    hi = np.empty(STACK)
    f_lo = np.empty(STACK)
    f_hi = np.empty(STACK)
    best, kept = np.inf, np.inf  # best value seen; lowest bound of intervals not searched
    for link in range(2 if chain else 1):
        length, kappa = _span(work, i, j, k, chain, link)
        fa = _gap(work, i, j, k, chain, link, 0.0, shapes, target, point)
        fb = _gap(work, i, j, k, chain, link, length, shapes, target, point)
        best = min(best, fa, fb)
        lo[0], hi[0], f_lo[0], f_hi[0] = 0.0, length, fa, fb
        n = 1
        while n > 0:
            n -= 1
            a, b, fa, fb = lo[n], hi[n], f_lo[n], f_hi[n]
            width = b - a
            lower = 0.5 * (fa + fb - width)
            if lower < best - tolerance and target < 0:
                ax, ay, az = _point(work, i, j, k, chain, link, a)
                bx, by, bz = _point(work, i, j, k, chain, link, b)
                chord = chord_gap(shapes, ax, ay, az, bx, by, bz) - _sagitta(kappa, width)
                lower = max(lower, chord)
            if lower >= best - tolerance:
                continue
            if n + 2 > STACK or width <= tolerance:
                kept = min(kept, lower)
                continue
            mid = 0.5 * (a + b)
            fm = _gap(work, i, j, k, chain, link, mid, shapes, target, point)
            best = min(best, fm)
            lo[n], hi[n], f_lo[n], f_hi[n] = a, mid, fa, fm
            lo[n + 1], hi[n + 1], f_lo[n + 1], f_hi[n + 1] = mid, b, fm, fb
            n += 2
    return min(best - tolerance, kept)
