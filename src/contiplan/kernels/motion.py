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
from contiplan.kernels.shape_clearance import has_shapes, shape_clearances_into

#: The least clearance [mm] beyond the extra margin that a certified motion keeps at its
#: samples: a motion that clears by more everywhere is certified.
CERTIFY_FLOOR = 0.05
#: How far above the lowest clearance so far [mm] a gap is refined when a path is scanned
#: for its lowest clearance (beyond the largest a cheap shape bound can be below the truth).
REFINE_SPAN = 5.0
#: The branch and bound of :func:`path_lowest`: its default tolerance [mm], its stack, the
#: narrowest interval of the motion parameter it splits, and the golden-section rounds that
#: then refine the lowest sample (the bracket shrinks to 0.618^rounds of two intervals).
PATH_TOLERANCE = 0.05
PATH_STACK = 128
MIN_WIDTH = 1e-9
GOLDEN_ROUNDS = 30


@inline
def segment_clearances_at(
    q: NDArray, model: Model, work: Work, out: NDArray, refine_below: float
) -> float:
    """Per-segment clearances [mm] of configuration q (2N,) into out (N,) (see
    :func:`~contiplan.kernels.clearance.segment_clearances_into`); returns their minimum,
    the clearance. Shape gaps below ``refine_below`` [mm] are refined to their true value
    (:func:`~contiplan.kernels.shape_clearance.shape_clearances_into`)."""
    body, spheres, shapes = model.body, model.spheres, model.shapes
    frames_into(q, body, work)
    segment_clearances_into(work, body.k, body.lengths, spheres.centers, spheres.limits,
                            body.chain, body.whole, out)  # fmt: skip
    if has_shapes(shapes):
        shape_clearances_into(work, body.k, body.chain, body.whole, shapes, out, refine_below)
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

    Conservative advancement, segment by segment: along the motion no point of segment i moves
    faster than the bound B_i of :func:`segment_rates_into` (mm per unit of the motion parameter),
    so from a sample where segment i clears by c_i the next sample may be placed ``s_i / B_i``
    further as long as ``c_i - s_i`` stays above ``extra_margin``: everything in between then clears
    by more than ``extra_margin``, however thin the obstacle. With ``margin = resolution / 2 +
    extra_margin``, a segment clearing by more than the margin steps ``max(c_i - margin, resolution
    / 2)``: far from obstacles the samples are sparse, close to them ``resolution / 2`` of travel
    apart. A segment clearing by less (but by more than ``extra_margin + CERTIFY_FLOOR``) is not
    given up on: its gap to the shapes is refined to the true one (:mod:`contiplan.kernels.refine`)
    and it steps what it clears beyond ``extra_margin + CERTIFY_FLOOR / 2``, so a motion that clears
    by CERTIFY_FLOOR everywhere is certified, in more samples where it passes close.
    ``extra_margin`` [mm] is for callers whose true motion strays that far from the straight one.

    With ``stop_early`` the scan ends at the first sample that fails and the clearance
    returned is the lowest seen so far; without it, steps are also kept below
    ``(c_i - lowest) / B_i``, so the true minimum is at least the returned one minus
    ``resolution / 2`` (:func:`path_lowest` finds it).
    """
    clear = np.empty(model.body.lengths.shape[0])
    start = segment_clearances_at(qa, model, work, clear, 0.5 * resolution + extra_margin)
    return _advance(qa, qb, resolution, model, work, stop_early, extra_margin, clear, start,
                    np.empty(3))  # fmt: skip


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
    bracket: NDArray,
) -> tuple[bool, float]:
    """:func:`motion_check` from its first sample: ``clear`` (N,) holds the segments'
    clearances at qa on entry (``start`` their minimum), and at the last sample on return
    (qb's when the motion is free), so that a chain of motions evaluates each joint once.
    ``bracket`` (3,) receives the motion parameters of the samples before, at and after the
    lowest one."""
    body = model.body
    n = body.lengths.shape[0]
    rates = np.empty(n)
    segment_rates_into(qa, qb, body.lengths, body.chain, body.half, body.whole, rates)
    q = np.empty_like(qa)
    lowest = np.inf
    margin = 0.5 * resolution + extra_margin
    floor = extra_margin + CERTIFY_FLOOR
    moving = rates.max() > 0.0
    free = True
    t = 0.0
    previous = 0.0
    c = start
    if c <= margin:  # a chained first sample may not have been refined for this margin
        c = segment_clearances_at(qa, model, work, clear, margin)
    bracket[0], bracket[1], bracket[2] = 0.0, 0.0, 0.0
    while True:
        if c < lowest:
            lowest = c
            bracket[0], bracket[1], bracket[2] = previous, t, t
        elif bracket[2] == bracket[1]:
            bracket[2] = t  # the sample after the lowest
        if c <= (floor if stop_early else margin):
            free = False
            if stop_early:
                break
        if t >= 1.0 or not moving:
            break
        step = np.inf
        for i in range(n):
            if rates[i] > 0.0:
                if not stop_early:
                    gap = max(min(clear[i] - margin, clear[i] - lowest), 0.5 * resolution)
                elif clear[i] > margin:
                    gap = max(clear[i] - margin, 0.5 * resolution)
                else:  # refined, and more than the floor: keep half the floor
                    gap = clear[i] - floor + 0.5 * CERTIFY_FLOOR
                step = min(step, gap / rates[i])
        previous, t = t, min(1.0, t + step)
        for j in range(qa.shape[0]):
            q[j] = qa[j] + t * (qb[j] - qa[j])
        refine = margin if stop_early else max(margin, lowest + REFINE_SPAN)
        c = segment_clearances_at(q, model, work, clear, refine)
    return free, lowest


@jit
def path_lowest(qs: NDArray, tolerance: float, model: Model, work: Work) -> float:
    """The lowest clearance [mm] along the straight motions qs[0] -> qs[1] -> ... (qs (n,
    2N)): at most ``tolerance`` [mm] above the true one (and a shape refinement's
    tolerance), in practice equal to it.

    Branch and bound on each motion's parameter t in [0, 1]: along the motion segment i's
    clearance changes by at most its rate B_i per unit of t (:func:`segment_rates_into`), so
    over an interval of width w whose ends clear by a_i and b_i it stays above ``(a_i + b_i
    - B_i w) / 2``. An interval whose bound (the least over the segments) is within the
    tolerance of the lowest clearance found is done; any other is split at its midpoint.
    Samples refine the shape gaps below the lowest found (a cheap gap is a lower bound, so
    it only tightens the bound where it could set the minimum). Last, a golden-section
    search between the neighbours of the lowest sample, ``GOLDEN_ROUNDS`` rounds, finds a
    smooth minimum to well under 0.001 mm.
    """
    n = model.body.lengths.shape[0]
    m = qs.shape[0]
    ends = np.empty((m, n))
    clear = np.empty(n)
    best = np.inf
    for s in range(m):
        best = min(best, segment_clearances_at(qs[s], model, work, clear, best))
        ends[s] = clear
    rates = np.empty(n)
    q = np.empty(qs.shape[1])
    lo = np.empty(PATH_STACK)
    hi = np.empty(PATH_STACK)
    c_lo = np.empty((PATH_STACK, n))
    c_hi = np.empty((PATH_STACK, n))
    body = model.body
    where, near, width = -1, 0.0, 0.0  # the motion, parameter and bracket of the lowest
    for s in range(m - 1):
        qa, qb = qs[s], qs[s + 1]
        segment_rates_into(qa, qb, body.lengths, body.chain, body.half, body.whole, rates)
        lo[0], hi[0] = 0.0, 1.0
        c_lo[0], c_hi[0] = ends[s], ends[s + 1]
        top = 1
        while top > 0:
            top -= 1
            a, b = lo[top], hi[top]
            if _interval_lower(c_lo[top], c_hi[top], rates, b - a) >= best - tolerance:
                continue
            if top + 2 > PATH_STACK:
                continue  # cannot happen: the depth is at most PATH_STACK / 2
            mid = 0.5 * (a + b)
            for j in range(qa.shape[0]):
                q[j] = qa[j] + mid * (qb[j] - qa[j])
            c = segment_clearances_at(q, model, work, clear, best)
            if c < best:
                best, where, near, width = c, s, mid, 0.5 * (b - a)
            if b - a <= MIN_WIDTH:
                continue
            lo[top + 1] = mid  # [a, mid] stays at top, [mid, b] goes above it
            hi[top + 1] = b
            c_lo[top + 1] = clear
            c_hi[top + 1] = c_hi[top]
            hi[top] = mid
            c_hi[top] = clear
            top += 2
    if where < 0:
        return best
    return min(best, _golden(qs[where], qs[where + 1], max(0.0, near - width),
                             min(1.0, near + width), model, work, clear, q, best))  # fmt: skip


@jit
def _golden(qa, qb, lo, hi, model, work, clear, q, best):
    """The lowest clearance [mm] found by golden-section search of the motion qa -> qb
    between parameters lo and hi, ``GOLDEN_ROUNDS`` rounds."""
    ratio = 0.6180339887498949
    x1, x2 = hi - ratio * (hi - lo), lo + ratio * (hi - lo)
    f1 = _clearance_along(qa, qb, x1, model, work, clear, q, best)
    f2 = _clearance_along(qa, qb, x2, model, work, clear, q, best)
    for _ in range(GOLDEN_ROUNDS):
        if f1 <= f2:
            hi, x2, f2 = x2, x1, f1
            x1 = hi - ratio * (hi - lo)
            f1 = _clearance_along(qa, qb, x1, model, work, clear, q, best)
        else:
            lo, x1, f1 = x1, x2, f2
            x2 = lo + ratio * (hi - lo)
            f2 = _clearance_along(qa, qb, x2, model, work, clear, q, best)
    return min(f1, f2)


@jit
def _clearance_along(qa, qb, t, model, work, clear, q, best):
    """The clearance [mm] at parameter t of the motion qa -> qb, gaps near ``best`` refined."""
    for j in range(qa.shape[0]):
        q[j] = qa[j] + t * (qb[j] - qa[j])
    return segment_clearances_at(q, model, work, clear, best + REFINE_SPAN)


@jit
def _interval_lower(c_a: NDArray, c_b: NDArray, rates: NDArray, width: float) -> float:
    """The least clearance [mm] over an interval of the motion parameter of this width whose
    ends clear by c_a and c_b (N,), segment i changing at most ``rates[i]`` per unit."""
    lower = np.inf
    for i in range(c_a.shape[0]):
        lower = min(lower, 0.5 * (c_a[i] + c_b[i] - rates[i] * width))
    return lower


@jit
def first_failing_chord(
    qs: NDArray, extras: NDArray, resolution: float, model: Model, work: Work
) -> int:
    """Index of the first motion ``qs[s] -> qs[s + 1]`` (qs (n, 2N)) that is not certified
    free with ``extras[s]`` [mm] of extra margin (see :func:`motion_check`), or -1."""
    clear = np.empty(model.body.lengths.shape[0])
    start = segment_clearances_at(qs[0], model, work, clear, 0.5 * resolution + extras[0])
    bracket = np.empty(3)
    for s in range(qs.shape[0] - 1):
        free, _ = _advance(qs[s], qs[s + 1], resolution, model, work, True, extras[s], clear,
                           start, bracket)  # fmt: skip
        if not free:
            return s
        start = clear.min()  # the chord ended on qs[s + 1]: its clearances are in clear
    return -1
