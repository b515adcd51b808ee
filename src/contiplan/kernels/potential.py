"""Compiled potential field of one configuration (paper eq. 9-12): attraction of the tip,
repulsion of the body by every obstacle, and the clearance found on the way."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from contiplan.kernels.clearance import (
    arc_local,
    arc_position,
    base_distance,
    chain_piece,
    lower_gap,
    point_distance,
)
from contiplan.kernels.forward import frames_into
from contiplan.kernels.model import SEG_ARC, Gains, Model, Work, inline, jit
from contiplan.kernels.shape_clearance import has_shapes, shape_potential


@jit
def potential_of(
    work: Work,
    k: int,
    reach: NDArray,
    centers: NDArray,
    limits: NDArray,
    target: NDArray,
    gains: Gains,
    chain: bool,
    body: bool,
) -> tuple[float, float, float]:
    """(U, rho, clearance) for the FK in ``work``: eq. 9-12, of the disks or the whole body.

    The repulsion acts on each disk centre (``body`` False, eq. 11) or on the nearest point
    of each of the N*k pieces of the body axis between two disks. Segments that provably
    neither repel, collide nor set the clearance are skipped, as in
    :func:`segment_clearances_into`.
    """
    disks, segs, joints = work
    ka, kr, d_att, d_0, paper = gains.k_a, gains.k_r, gains.d_att, gains.d_0, gains.paper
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
            lower = lower_gap(segs, i, reach, c)
            if lower > influence and lower - limits[m] >= clear:
                continue
            # the body's pieces: where along the arc the nearest point lies (none: -1)
            nearest_s, nearest_d, piece = -1.0, np.inf, segs[i, SEG_ARC] / k
            previous = 0.0
            if body:
                if not chain:
                    u_c, w_c, nearest_d = arc_local(disks, segs, i, k, c)
                    if nearest_d > influence:
                        # no piece repels or collides: only the clearance can change
                        if nearest_d - limits[m] < clear:
                            if arc_position(segs, i, u_c, w_c) < 0.0:
                                end = point_distance(disks, (i + 1) * k - 1, c)
                                nearest_d = min(base_distance(segs, i, c), end)
                            clear = min(clear, nearest_d - limits[m])
                        continue
                    nearest_s = arc_position(segs, i, u_c, w_c)
                previous = base_distance(segs, i, c)
            for row in range(i * k, (i + 1) * k):
                dist = point_distance(disks, row, c)
                if body:
                    here = dist
                    if chain:
                        dist = chain_piece(disks, segs, joints, row, i, k, c)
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


@inline
def evaluate(q: NDArray, model: Model, target: NDArray, work: Work) -> tuple[float, float, float]:
    """(U, rho [mm], clearance [mm]) of configuration q (2N,) pulled towards ``target``
    (3,) [mm] (usually ``model.target``; a planner may pull elsewhere)."""
    body, spheres, shapes = model.body, model.spheres, model.shapes
    frames_into(q, body, work)
    u, rho, clear = potential_of(work, body.k, body.lengths, spheres.centers, spheres.limits,
                                 target, model.gains, body.chain, body.whole)  # fmt: skip
    if has_shapes(shapes):
        u, clear = shape_potential(work, body.k, body.chain, body.whole, shapes, model.gains, u,
                                   clear)  # fmt: skip
    return u, rho, clear
