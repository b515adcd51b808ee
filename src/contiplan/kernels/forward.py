"""Compiled forward kinematics of one configuration: the disk centres and each segment's
frame, as :mod:`contiplan.robot.kinematics` computes them for batches (the tests hold the two
to each other)."""

from __future__ import annotations

import math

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
from contiplan.robot.kinematics import SERIES_BELOW


@jit
def _quotients(b: float) -> tuple[float, float]:
    """(1 - cos b)/b and sin b / b, exact and finite through 0 (as robot._arc_quotients)."""
    if abs(b) < SERIES_BELOW:
        return 0.5 * b, 1.0 - b * b / 6.0
    s = math.sin(0.5 * b)
    return 2.0 * s * s / b, math.sin(b) / b


@jit
def _arc_length(length: float, beta: float, k: int, chain: bool) -> float:
    if not chain:
        return length
    x = beta / (2.0 * k)
    if abs(x) < SERIES_BELOW:
        return length * (1.0 - x * x / 3.0)
    return length * x * math.cos(x) / math.sin(x)


@jit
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
            r = SEG_ROTATION
            segs[i, r], segs[i, r + 1], segs[i, r + 2] = r00, r01, r02
            segs[i, r + 3], segs[i, r + 4], segs[i, r + 5] = r10, r11, r12
            segs[i, r + 6], segs[i, r + 7], segs[i, r + 8] = r20, r21, r22
            segs[i, SEG_COS_GAMMA], segs[i, SEG_SIN_GAMMA] = cg, sg
            segs[i, SEG_CURVATURE], segs[i, SEG_ARC] = beta / arc, arc
            segs[i, SEG_BASE], segs[i, SEG_BASE + 1], segs[i, SEG_BASE + 2] = px, py, pz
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


@jit
def disk_centers_into(q: NDArray, lengths: NDArray, k: int, chain: bool, out: NDArray) -> None:
    """Write the disk centres [mm] of configuration q (dof,) into out (N*k, 3)."""
    _forward(q, lengths, k, chain, 0.0, out, out, out, False)


@inline
def frames_into(q, body, work):
    """FK of q (dof,) for the :class:`~contiplan.kernels.model.Body` into the
    :class:`~contiplan.kernels.model.Work` (see :func:`_forward`)."""
    _forward(q, body.lengths, body.k, body.chain, body.half, work.disks, work.segs, work.joints,
             True)  # fmt: skip
