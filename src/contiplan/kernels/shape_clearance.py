"""Compiled gaps of the robot's body to the shapes and to its own segments, per piece.

The body's distance to a sphere has a closed form (:mod:`contiplan.kernels.clearance`). For
the other shapes the body axis is first *sampled*: every piece (disk to disk) of segment i
is cut into ``m = ceil(piece / step)`` equal parts and their midpoints are taken, so every
point of the axis is within ``piece / (2 m) <= step / 2`` of a sample. A signed distance is
1-Lipschitz, so the piece's gap is at least the samples' minimum less that half spacing: a
cheap lower bound. Where it is too low to decide, the piece is refined by branch and bound
along its arc (:mod:`contiplan.kernels.refine`), to the true gap within 0.001 mm for
closed-form shapes. Non-adjacent segments (``[robot] self_collision``) are obstacles of one
another alike.
"""

from __future__ import annotations

import numpy as np

from contiplan.kernels.clearance import body_distance
from contiplan.kernels.model import inline, jit
from contiplan.kernels.refine import REFINE_TOLERANCE, refined_gap
from contiplan.kernels.shapes import piece_parts, piece_sample, shape_gap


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
        if self_limit >= 0.0:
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
    return shapes.kinds.shape[0] > 0 or shapes.self_limit >= 0.0


@jit
def shape_clearances_into(work, k, chain, body, shapes, out, refine_below):
    """Lower each segment's clearance in out (N,) [mm] by its gap to the shapes and, with
    self-collision, to the non-adjacent segments: a pair's gap closes at most at the sum
    of both segments' motion rates, at most twice the outer one's (rates grow outwards),
    so half the gap goes to the outer segment. A piece whose cheap gap is below
    ``refine_below`` [mm] (and below what its segment already has) is refined
    (:func:`contiplan.kernels.refine.refined_gap`). Call it when :func:`has_shapes`."""
    n = work.segs.shape[0]
    point = np.empty(3)
    for i in range(n):
        for j in range(k):
            to_shapes, to_self, o = _piece_gaps(work, i, j, k, chain, body, shapes, point)
            if body and to_shapes < min(refine_below, out[i]):
                to_shapes = refined_gap(work, i, j, k, chain, shapes, -1, REFINE_TOLERANCE)
            if to_shapes < out[i]:
                out[i] = to_shapes
            if o < 0:
                continue
            if body and 0.5 * to_self < refine_below:
                for outer in range(i + 2, n):  # each outer segment on its own: half to it
                    gap = refined_gap(work, i, j, k, chain, shapes, outer, REFINE_TOLERANCE)
                    if 0.5 * gap < out[outer]:
                        out[outer] = 0.5 * gap
            elif 0.5 * to_self < out[o]:
                out[o] = 0.5 * to_self


@jit
def shape_potential(work, k, chain, body, shapes, gains, u, clear):
    """(U, clearance) with the shapes' and self-collision's repulsion added: each piece
    repelled as by a sphere touching the shape where its gap is (distance ``gap + d +
    margin`` from the body axis, eq. 11). A piece whose cheap gap shows no clearance is
    refined first, so that only a true contact makes U infinite. Call it when
    :func:`has_shapes`."""
    kr, d_0 = gains.k_r, gains.d_0
    n = work.segs.shape[0]
    point = np.empty(3)
    for i in range(n):
        for j in range(k):
            to_shapes, to_self, o = _piece_gaps(work, i, j, k, chain, body, shapes, point)
            if body and to_shapes <= 0.0:
                to_shapes = refined_gap(work, i, j, k, chain, shapes, -1, REFINE_TOLERANCE)
            if body and o >= 0 and to_self <= 0.0:
                to_self = np.inf
                for outer in range(i + 2, n):
                    gap = refined_gap(work, i, j, k, chain, shapes, outer, REFINE_TOLERANCE)
                    to_self = min(to_self, gap)
            for gap, limit in ((to_shapes, shapes.shape_limit), (to_self, shapes.self_limit)):
                if gap < clear:
                    clear = gap
                if gap <= 0.0:
                    u = np.inf
                elif gap + limit <= d_0:
                    u += kr * (1.0 / (gap + limit) - 1.0 / d_0)
    return u, clear
