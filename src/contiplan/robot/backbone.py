"""The robot's body: the curve along its axis, and distances from points to it.

The body is the tube of radius d around the backbone. With the fixed-arc model the backbone
of segment i is a circular arc (constant curvature ``kappa = beta_i / L_i``) from the
segment's base to its last disk; with the disk-chain model it is the chain of rigid links
through the joints, ``l`` along each disk's axis from the disk (base, joint, disk 1, joint,
disk 2, ...). Either way the spacer disks cut it into N*k *pieces*, piece j of segment i
running from disk j - 1 to disk j (disk 0 is the segment's base).

The distance from a point to an arc has a closed form. In the segment's base frame, with the
bending plane spanned by ``(cos gamma, sin gamma, 0)`` and z, let ``(u, v, w)`` be the point's
coordinates (in-plane u, w; v off the plane). The arc's circle has its centre at ``u = 1/kappa``;
the point of the full circle nearest to the point is at arc length ``s0 = atan2(kappa w,
1 - kappa u) / kappa`` (``w`` when straight), and its in-plane distance is

    e = (kappa (u^2 + w^2) - 2 u) / (sqrt((1 - kappa u)^2 + (kappa w)^2) + 1),

exact and without cancellation as ``kappa -> 0`` (then ``e -> -u``, the distance to the z
axis). The distance to the circle is ``sqrt(v^2 + e^2)``. Along the circle the distance rises
monotonically from ``s0`` up to the antipode, so on a piece that does not contain ``s0`` (up
to whole turns) the nearest point is one of the piece's ends. A link is a line segment.

:mod:`contiplan.kernels` computes the same in compiled code for the planners; this module is
the batched numpy form, and :func:`backbone_samples` samples the backbone densely from the
forward kinematics alone, for checks that share nothing with the closed form.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.robot.kinematics import Robot, disk_frames, segment_end_frames, segment_transform

#: Below this curvature [1/mm] an arc is taken as straight: it then strays from its chord by
#: at most ``kappa L^2 / 8``, under 1e-8 mm for any segment shorter than 10 m.
STRAIGHT_BELOW = 1e-15


def segment_bases(robot: Robot, q: ArrayLike) -> NDArray[np.float64]:
    """Base frame of every segment, shape (..., N, 4, 4): the stage's frame (the identity
    without a stage), then ``0T_{i-1}``."""
    q = robot.check_configuration(q)
    ends = segment_end_frames(robot, q)
    first = robot.root_frames(q)[..., None, :, :]
    return np.concatenate([first, ends[..., :-1, :, :]], axis=-3)


def piece_distances(robot: Robot, q: ArrayLike, points: ArrayLike) -> NDArray[np.float64]:
    """Distance [mm] from every point to every piece of the backbone, shape (..., N*k, M).

    Args:
        robot: the robot (its model says whether the backbone is arcs or links).
        q: configurations, shape (..., dof).
        points: the points [mm], shape (M, 3).
    """
    q = robot.check_configuration(q)
    c = np.asarray(points, dtype=float).reshape(-1, 3)
    frames = disk_frames(robot, q)  # (..., N*k, 4, 4)
    lead = q.shape[:-1]
    k = robot.disks_per_segment
    base_frames = segment_bases(robot, q)  # (..., N, 4, 4)
    starts = np.repeat(base_frames, k, axis=-3)  # frame at the start of each piece's segment
    # the frame at the lower end of each piece: the segment's base, then disks 1..k-1
    lower = frames.copy()
    lower[..., 1:, :, :] = frames[..., :-1, :, :]
    lower[..., ::k, :, :] = base_frames
    ends_lo = lower[..., :3, 3][..., :, None, :]  # (..., N*k, 1, 3)
    ends_hi = frames[..., :3, 3][..., :, None, :]
    to_lo = np.linalg.norm(c - ends_lo, axis=-1)
    to_hi = np.linalg.norm(c - ends_hi, axis=-1)
    if robot.model == "disk-chain":
        assert robot.disk_half_spacing is not None
        joint = ends_lo + robot.disk_half_spacing * lower[..., :3, 2][..., :, None, :]
        first, second = segment_distances(c, ends_lo, joint), segment_distances(c, joint, ends_hi)
        return np.minimum(first, second)
    angles = robot.angles(q)
    beta = np.repeat(angles[..., 0::2], k, axis=-1)  # (..., N*k)
    gamma = np.repeat(angles[..., 1::2], k, axis=-1)
    arc = np.repeat(robot.arc_lengths(q), k, axis=-1)
    j = np.broadcast_to(np.tile(np.arange(k), robot.n_segments), lead + (robot.n_disks,))
    s_lo, s_hi = (j * arc / k)[..., None], ((j + 1) * arc / k)[..., None]
    rot = starts[..., :3, :3]
    local = np.einsum("...ba,...mb->...ma", rot, c - starts[..., None, :3, 3])  # R^T (c - p)
    cg, sg = np.cos(gamma)[..., None], np.sin(gamma)[..., None]
    u = cg * local[..., 0] + sg * local[..., 1]
    v = -sg * local[..., 0] + cg * local[..., 1]
    w = local[..., 2]
    kappa = (beta / arc)[..., None] * np.ones_like(u)
    straight = np.abs(kappa) < STRAIGHT_BELOW
    safe = np.where(straight, 1.0, kappa)
    s0 = np.where(straight, w, np.arctan2(safe * w, 1.0 - safe * u) / safe)
    period = 2.0 * np.pi / np.abs(safe)
    candidate = np.where(straight, s0, s0 + np.floor((s_hi - s0) / period) * period)
    inside = (candidate >= s_lo) & (candidate <= s_hi)
    kap = np.where(straight, 0.0, kappa)
    e = (kap * (u * u + w * w) - 2.0 * u) / (np.hypot(1.0 - kap * u, kap * w) + 1.0)
    return np.where(inside, np.hypot(v, e), np.minimum(to_lo, to_hi))


def segment_distances(c: NDArray, a: NDArray, b: NDArray) -> NDArray:
    """Distance [mm] from points c to segments a-b, broadcast over the leading axes: points
    (M, 3) and segments (..., 1, 3) give shape (..., M); points and segments (n, 3) give each
    point's distance to its own segment, shape (n,)."""
    ab = b - a
    length2 = np.maximum(np.sum(ab * ab, axis=-1), 1e-300)
    s = np.clip(np.sum((c - a) * ab, axis=-1) / length2, 0.0, 1.0)
    return np.linalg.norm(a + s[..., None] * ab - c, axis=-1)


def segment_pair_distances(
    p0: NDArray, p1: NDArray, q0: NDArray, q1: NDArray
) -> NDArray[np.float64]:
    """Distance [mm] between segments p0-p1 and q0-q1 (a segment may be a point), broadcast
    over the leading axes of the (..., 3) arrays: the closest points by the clamped closed
    form (Ericson, Real-Time Collision Detection, 5.1.9)."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a = np.sum(d1 * d1, axis=-1)
    e = np.sum(d2 * d2, axis=-1)
    f = np.sum(d2 * r, axis=-1)
    c = np.sum(d1 * r, axis=-1)
    b = np.sum(d1 * d2, axis=-1)
    tiny = 1e-18
    safe_a, safe_e = np.where(a > tiny, a, 1.0), np.where(e > tiny, e, 1.0)
    denom = a * e - b * b
    s = np.where(denom > tiny, np.clip((b * f - c * e) / np.where(denom > tiny, denom, 1.0),
                                       0.0, 1.0), 0.0)  # fmt: skip
    t = (b * s + f) / safe_e
    # t outside [0, 1]: clamp it and take the closest s for it
    s = np.where(t < 0.0, np.clip(-c / safe_a, 0.0, 1.0), np.where(
        t > 1.0, np.clip((b - c) / safe_a, 0.0, 1.0), s))  # fmt: skip
    t = np.clip(t, 0.0, 1.0)
    # degenerate segments: a point against the other segment
    s = np.where(a <= tiny, 0.0, np.where(e <= tiny, np.clip(-c / safe_a, 0.0, 1.0), s))
    t = np.where(e <= tiny, 0.0, np.where(a <= tiny, np.clip(f / safe_e, 0.0, 1.0), t))
    return np.linalg.norm(p0 + s[..., None] * d1 - (q0 + t[..., None] * d2), axis=-1)


def backbone_samples(robot: Robot, q: ArrayLike, per_piece: int = 30) -> NDArray[np.float64]:
    """Points [mm] along the segments' backbone, shape (..., N*k*per_piece + 1, 3), the
    segments' base first (the insertion stage's shaft below it is not sampled).

    Computed from the forward kinematics alone (no closed form): arc points are the ends of
    shorter arcs ``T(t beta, gamma, t L)`` from each segment's base; links are sampled
    evenly from the disk frames.
    """
    q = robot.check_configuration(q)
    k = robot.disks_per_segment
    fractions = np.arange(1, k * per_piece + 1) / (k * per_piece)  # (P,)
    root = robot.root_frames(q)[..., None, :, :]
    if robot.model == "disk-chain":
        assert robot.disk_half_spacing is not None
        frames = disk_frames(robot, q)
        lower = np.concatenate([root, frames[..., :-1, :, :]], -3)
        a, b = lower[..., :3, 3], frames[..., :3, 3]
        joint = a + robot.disk_half_spacing * lower[..., :3, 2]
        t = (np.arange(1, per_piece + 1) / per_piece)[:, None]  # (per_piece, 1)
        two = 2.0 * t
        first = a[..., :, None, :] + np.minimum(two, 1.0) * (joint - a)[..., :, None, :]
        rest = np.maximum(two - 1.0, 0.0) * (b - joint)[..., :, None, :]
        pts = (first + rest).reshape(q.shape[:-1] + (-1, 3))
        return np.concatenate([root[..., :3, 3], pts], axis=-2)
    bases = segment_bases(robot, q)  # (..., N, 4, 4)
    angles = robot.angles(q)
    beta, gamma = angles[..., 0::2, None], angles[..., 1::2, None]
    arc = robot.arc_lengths(q)[..., None]
    local = segment_transform(beta * fractions, gamma, arc * fractions)  # (..., N, P, 4, 4)
    pts = (bases[..., :, None, :, :] @ local)[..., :3, 3]
    pts = pts.reshape(q.shape[:-1] + (-1, 3))
    return np.concatenate([root[..., :3, 3], pts], axis=-2)
