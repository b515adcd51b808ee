"""The disk chain of the physics model: its links, joints and joint angles (pure numpy).

Adjacent disks of the simulated robot (the base counts as disk 0) are joined by rigid links and
universal joints. Every gap is a tilt ``R = Rz(g) Ry(b) Rz(-g)`` by ``b = beta_i / k`` about the
bending axis ``(-sin g, cos g, 0)``, shared equally by the gap's joints, and the kinematics require
the gap to be ``T(b, g, s) = R(b/2) * Trans(0, 0, c) * R(b/2)``, ``s = L_i / k``, with the chord ``c
= s sin(b/2) / (b/2)`` of an arc of length s (fixed-arc) or ``c = 2 l cos(b/2)`` (disk-chain, paper
eq. 1-3).

* Disk-chain robots: one joint in the middle of the gap, ``l`` from each disk:
  ``Trans(l) R(b) Trans(l)`` is exactly ``T(b, g, s)`` for every bend.
* Fixed-arc robots: an arc's chord shortens more slowly than a one-joint chain's (by
  0.06 mm a gap at the paper's largest bend, 0.4 mm along a cable: enough to slacken a stiff
  cable). Two joints, each turning b/2, ``a`` from the disks and ``w`` apart give
  ``Trans(a) R(b/2) Trans(w) R(b/2) Trans(a) = R(b/2) Trans(2 a cos(b/2) + w) R(b/2)``;
  ``a = s/6, w = 2s/3`` match the chord to fourth order (error ``s b^4 / 2880``: 4e-6 mm a
  gap at b = 0.12). Fitting ``a, w`` to a reference bend ``b_0`` instead
  (``2a + w = s``, ``2 a cos(b_0/2) + w = c(b_0)``) makes the chain exact there as well as
  straight.

The tilt ``R`` carries no twist about the disk axis: its quaternion is
``(cos b/2, -sin g sin b/2, cos g sin b/2, 0)``. A Hooke joint (hinge x, then hinge y)
composes ``Rx(u) Ry(v)``, whose quaternion has the z part ``sin(u/2) sin(v/2)``: it twists
the next disk whenever the bend is not in the x-z or y-z plane, so no two hinge angles
reproduce a diagonal bend. The mirrored pair of Hooke joints of a double-Cardan
(constant-velocity) joint, ``Rx(u) Ry(v) * Ry(v) Rx(u)``, has the quaternion
``(cos v cos u, cos v sin u, sin v, 0)``, which is twist-free and reaches every tilt with
``sin v = cos g sin(b/2)`` and ``tan u = -sin g tan(b/2)``. The two inner y hinges of the
pair sit at the same point and merge into one hinge of angle ``2 v``; so a ``"cv"`` joint is
three hinges (x, y, x) with the two x angles tied equal, exact for every bend. ``"hooke"``
keeps the plain two-hinge universal joint (disk axes exact, twist not).
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.errors import InputError
from contiplan.robot.kinematics import Robot

Joint = Literal["cv", "hooke"]
JOINTS: tuple[str, ...] = ("cv", "hooke")

#: Hinge axes of each joint type, in order of composition (each in the frame turned by the
#: hinges before it, as MuJoCo composes the joints of one body).
HINGE_AXES: dict[str, tuple[tuple[float, float, float], ...]] = {
    "cv": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (1.0, 0.0, 0.0)),
    "hooke": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
}


def joints_per_gap(robot: Robot) -> int:
    """Universal joints between two disks: 1 (disk-chain) or 2 (fixed-arc)."""
    return 1 if robot.model == "disk-chain" else 2


def gap_links(robot: Robot, reference: ArrayLike | None = None) -> NDArray[np.float64]:
    """Link lengths [mm] of every segment's gaps, shape (N, 2): ``(a, w)``.

    ``a`` is the distance from a disk to the nearest joint, ``w`` the distance between the
    gap's two joints (0 for a disk chain, whose one joint sits ``a = l`` from both disks).

    Args:
        robot: the robot.
        reference: fixed-arc robots only: a configuration (dof,) at which the chain is to
            be exact (module docstring; its insertion s, if any, plays no part); default
            the fourth-order fit ``(s/6, 2s/3)``.
    """
    n = robot.n_segments
    if robot.model == "disk-chain":
        assert robot.disk_half_spacing is not None
        return np.column_stack([np.full(n, float(robot.disk_half_spacing)), np.zeros(n)])
    s = np.asarray(robot.segment_lengths) / robot.disks_per_segment
    a = s / 6
    if reference is not None:
        q = robot.check_configuration(reference, "physics.reference_angles")
        if q.shape != (robot.dof,):
            raise InputError("physics.reference_angles", q.tolist(), f"needs {robot.dof} values")
        b = np.abs(robot.angles(q)[0::2]) / robot.disks_per_segment
        if np.any(b >= math.pi):
            raise InputError("physics.reference_angles", q.tolist(), "bends a gap by pi or more")
        fit = b > 1e-3  # below, the fourth-order fit is exact to 1e-13 of s
        half = np.where(fit, 0.5 * b, 1.0)
        chord = s * np.sin(half) / half
        a = np.where(fit, (s - chord) / (2 * (1 - np.cos(half))), a)
    return np.column_stack([a, s - 2 * a])


def gap_segments(robot: Robot) -> NDArray[np.int64]:
    """Segment index (0-based) of every gap, shape (N*k,): gap j joins disk j-1 to disk j."""
    return np.repeat(np.arange(robot.n_segments), robot.disks_per_segment)


def hinge_angles(robot: Robot, q: ArrayLike, joint: Joint = "cv") -> NDArray[np.float64]:
    """Hinge angles [rad] that bend every gap as configuration q does, (..., N*k, G, J).

    For q of shape (..., dof) (an insertion s, if any, bends nothing);
    G = :func:`joints_per_gap`, each joint turning ``b = beta_i / (k G)`` about
    ``(-sin gamma_i, cos gamma_i, 0)``; J = 3 hinges for ``"cv"`` (x, y, x; the two x
    equal) and 2 for ``"hooke"`` (x, y). The cv angles
    reproduce the tilt exactly; the Hooke angles point the next disk's axis the same way
    (``Rx(u) Ry(v) z = R z``) but leave the twist described in the module docstring.
    """
    if joint not in JOINTS:
        raise InputError("physics.joint", joint, f"must be one of {', '.join(JOINTS)}")
    angles = robot.angles(robot.check_configuration(q))
    k, per_gap = robot.disks_per_segment, joints_per_gap(robot)
    b = np.repeat(angles[..., 0::2] / (k * per_gap), k, axis=-1)  # (..., N*k)
    g = np.repeat(angles[..., 1::2], k, axis=-1)
    if joint == "cv":
        half = 0.5 * b
        u = np.arctan2(-np.sin(g) * np.sin(half), np.cos(half))
        v = np.arcsin(np.clip(np.cos(g) * np.sin(half), -1.0, 1.0))
        angles = np.stack([u, 2.0 * v, u], axis=-1)
    else:
        # Rx(u) Ry(v) z = (sin v, -sin u cos v, cos u cos v) has two solutions, (u, v) and
        # (u + pi, pi - v); the smaller one is the Hooke joint's for bends beyond pi/2 too.
        v = np.arcsin(np.clip(np.cos(g) * np.sin(b), -1.0, 1.0))
        u = np.arctan2(-np.sin(g) * np.sin(b), np.cos(b))
        u2 = np.angle(np.exp(1j * (u + np.pi)))
        v2 = np.sign(v + (v == 0)) * np.pi - v
        other = np.abs(u2) + np.abs(v2) < np.abs(u) + np.abs(v)
        angles = np.stack([np.where(other, u2, u), np.where(other, v2, v)], axis=-1)
    return np.repeat(angles[..., None, :], per_gap, axis=-2)


def chain_rotation(angles: ArrayLike, joint: Joint = "cv") -> NDArray[np.float64]:
    """Rotation matrices of one joint's hinges composed in order, shape (..., 3, 3).

    ``angles`` [rad] has shape (..., J). An independent way (matrices, not quaternions) to
    check :func:`hinge_angles` against ``Rz(g) Ry(b) Rz(-g)``.
    """
    angles = np.asarray(angles, dtype=float)
    out = np.broadcast_to(np.eye(3), angles.shape[:-1] + (3, 3)).copy()
    for j, axis in enumerate(HINGE_AXES[joint]):
        out = out @ _axis_rotation(np.asarray(axis), angles[..., j])
    return out


def _axis_rotation(axis: NDArray, angle: NDArray) -> NDArray:
    """Rodrigues' rotation about a unit axis by ``angle`` [rad], shape angle.shape + (3, 3)."""
    c, s = np.cos(angle)[..., None, None], np.sin(angle)[..., None, None]
    cross = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return c * np.eye(3) + s * cross + (1 - c) * np.outer(axis, axis)


def chain_frames(
    robot: Robot, q: ArrayLike, joint: Joint = "cv", reference: ArrayLike | None = None
) -> NDArray[np.float64]:
    """Disk frames of the chain [mm], shape (..., N*k, 4, 4), its hinges set for q (..., dof).

    What the physics model's bodies are at :func:`hinge_angles` (and its stage's slide at
    the insertion s), computed with matrices (numpy, no MuJoCo), to compare with
    :func:`contiplan.robot.kinematics.disk_frames`.
    """
    q = robot.check_configuration(q)
    links = gap_links(robot, reference)[gap_segments(robot)]  # (N*k, 2)
    rot = chain_rotation(hinge_angles(robot, q, joint), joint)  # (..., N*k, G, 3, 3)
    lead = q.shape[:-1]
    frame = robot.root_frames(q)
    out = np.empty(lead + (robot.n_disks, 4, 4))
    for j in range(robot.n_disks):
        a, w = links[j]
        steps = [a] + [w] * (rot.shape[-3] - 1) + [a]
        frame = frame @ _lift(steps[0])
        for g in range(rot.shape[-3]):
            turn = np.broadcast_to(np.eye(4), lead + (4, 4)).copy()
            turn[..., :3, :3] = rot[..., j, g, :, :]
            frame = frame @ turn @ _lift(steps[g + 1])
        out[..., j, :, :] = frame
    return out


def _lift(z: float) -> NDArray[np.float64]:
    out = np.eye(4)
    out[2, 3] = z
    return out


def body_polyline(
    robot: Robot,
    frames: ArrayLike,
    reference: ArrayLike | None = None,
    insertion: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """The chain's axis [mm] through its joints and disks, shape (..., P, 3),
    ``P = (G + 1) N*k + 1 + stage``.

    With an insertion stage the foot of the shaft ``(0, 0, min)`` comes first (the shaft
    is the polyline's first piece); then the segments' base, the joints of gap 1,
    disk 1, the joints of gap 2, disk 2, ...; ``frames`` are disk frames (..., N*k, 4, 4).
    A gap's first joint sits ``a`` above the disk below it, its last ``a`` below the disk
    above it. The robot's body is this polyline grown by d.

    Args:
        robot: the robot.
        frames: its disk frames.
        reference: as for :func:`gap_links`.
        insertion: the insertion s [mm] of each set of frames, shape (...) (stage robots:
            the base is at ``(0, 0, s)``); default the one the first disk's frame implies.
    """
    frames = np.asarray(frames, dtype=float)
    links = gap_links(robot, reference)[gap_segments(robot)]
    per_gap = joints_per_gap(robot)
    centres, axes = frames[..., :3, 3], frames[..., :3, 2]
    base = np.zeros_like(centres[..., :1, :])  # the segments' base (0, 0, s)
    if robot.insertion is not None:
        if insertion is None:
            # disk 1 = base + a z + w R(b/2) z + a R(b) z: R(b) z is disk 1's axis and
            # R(b/2) z, a tilt without twist, the unit bisector of z and that axis
            a, w = links[0]
            half = axes[..., 0, :] + np.array([0.0, 0.0, 1.0])
            half /= np.linalg.norm(half, axis=-1, keepdims=True)
            insertion = (centres[..., 0, :] - a * axes[..., 0, :] - w * half)[..., 2] - a
        base[..., 0, 2] = insertion
    below = np.concatenate([base, centres[..., :-1, :]], -2)
    below_axes = np.concatenate(
        [np.broadcast_to([0.0, 0.0, 1.0], axes[..., :1, :].shape), axes[..., :-1, :]], -2
    )
    upper = centres - links[:, 0, None] * axes  # the joint under each disk
    pieces = [upper] if per_gap == 1 else [below + links[:, 0, None] * below_axes, upper]
    stacked = np.stack([*pieces, centres], axis=-2)  # (..., N*k, G + 1, 3)
    out = stacked.reshape(stacked.shape[:-3] + (-1, 3))
    if robot.insertion is None:
        return np.concatenate([base, out], axis=-2)
    foot = np.zeros_like(base)
    foot[..., 0, 2] = robot.insertion[0]
    return np.concatenate([foot, base, out], axis=-2)


def body_clearance(
    points: ArrayLike, centers: ArrayLike, radii: ArrayLike, body_radius: float
) -> NDArray[np.float64]:
    """Clearance [mm] between the body (a polyline grown by d) and spheres, shape (...,).

    ``points`` (..., P, 3) is a :func:`body_polyline`; ``centers`` (M, 3) and ``radii``
    (M,) the obstacles. ``min over segments and spheres of distance - (D + d)``; < 0 means
    the body overlaps an obstacle, which is what the physics model's contacts see.
    """
    p = np.asarray(points, dtype=float)
    c = np.asarray(centers, dtype=float).reshape(-1, 3)
    if len(c) == 0:
        return np.full(p.shape[:-2], np.inf)
    a, b = p[..., :-1, None, :], p[..., 1:, None, :]  # (..., P-1, 1, 3)
    ab = b - a
    length2 = np.maximum(np.sum(ab * ab, axis=-1), 1e-300)
    s = np.clip(np.sum((c - a) * ab, axis=-1) / length2, 0.0, 1.0)  # (..., P-1, M)
    nearest = a + s[..., None] * ab
    gap = np.linalg.norm(nearest - c, axis=-1) - (np.asarray(radii, dtype=float) + body_radius)
    return gap.min(axis=(-2, -1))
