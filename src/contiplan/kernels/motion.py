"""The compiled, certified check of a straight joint-space motion (conservative advancement).

Along the motion qa -> qb no point of segment i moves faster than the bound of
:func:`segment_rates_into`; from a sample where each segment's clearance is known, the next
sample is placed where no segment can yet have closed its gap. A motion whose every sample
clears by more than the margin is then certified free everywhere in between, however thin
the obstacle.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from contiplan.kernels.clearance import segment_clearances_into
from contiplan.kernels.forward import frames_into
from contiplan.kernels.model import Model, Work, inline, jit
from contiplan.kernels.shapes import has_shapes, shape_clearances_into


@inline
def segment_clearances_at(q: NDArray, model: Model, work: Work, out: NDArray) -> float:
    """Per-segment clearances [mm] of configuration q (2N,) into out (N,) (see
    :func:`~contiplan.kernels.clearance.segment_clearances_into`); returns their minimum,
    the clearance."""
    body, spheres, shapes = model.body, model.spheres, model.shapes
    frames_into(q, body, work)
    segment_clearances_into(work, body.k, body.lengths, spheres.centers, spheres.limits,
                            body.chain, body.whole, out)  # fmt: skip
    if has_shapes(shapes):
        shape_clearances_into(work, body.k, body.chain, body.whole, shapes, out)
    return out.min()


@jit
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


@jit
def motion_check(
    qa: NDArray,
    qb: NDArray,
    resolution: float,
    model: Model,
    work: Work,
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
    clear = np.empty(model.body.lengths.shape[0])
    start = segment_clearances_at(qa, model, work, clear)
    return _advance(qa, qb, resolution, model, work, stop_early, extra_margin, clear, start)


@jit
def _advance(
    qa: NDArray,
    qb: NDArray,
    resolution: float,
    model: Model,
    work: Work,
    stop_early: bool,
    extra_margin: float,
    clear: NDArray,
    start: float,
) -> tuple[bool, float]:
    """:func:`motion_check` from its first sample: ``clear`` (N,) holds the segments'
    clearances at qa on entry (``start`` their minimum), and at the last sample on return
    (qb's when the motion is free), so that a chain of motions evaluates each joint once."""
    body = model.body
    n = body.lengths.shape[0]
    rates = np.empty(n)
    segment_rates_into(qa, qb, body.lengths, body.chain, body.half, body.whole, rates)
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


@jit
def first_failing_chord(
    qs: NDArray, extras: NDArray, resolution: float, model: Model, work: Work
) -> int:
    """Index of the first motion ``qs[s] -> qs[s + 1]`` (qs (n, 2N)) that is not certified
    free with ``extras[s]`` [mm] of extra margin (see :func:`motion_check`), or -1."""
    clear = np.empty(model.body.lengths.shape[0])
    start = segment_clearances_at(qs[0], model, work, clear)
    for s in range(qs.shape[0] - 1):
        free, _ = _advance(qs[s], qs[s + 1], resolution, model, work, True, extras[s], clear,
                           start)  # fmt: skip
        if not free:
            return s
        start = clear.min()  # the chord ended on qs[s + 1]: its clearances are in clear
    return -1
