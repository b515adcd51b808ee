"""Cable routing and cable-length changes (paper eq. 6 corrected).

Each segment i carries n cables m = 1..n at radius r and angle
``psi_im = psi_1m + (i - 1) 2 pi / (n N)``, measured like gamma, where ``psi_1m`` are the
robot's ``cable_angles`` (by default n = 4 and ``psi_1m = (m - 1) pi / 2``, so
``psi_im = (i - 1) pi / (2N) + (m - 1) pi / 2``). A calibrated robot may run the
cables of segment i at a radius ``r_i`` of their own (``cable_radius`` as N values) and
turn their holes by ``tau_i`` (``hole_turn`` [deg]); a cable keeps its radius and angle on
every disk it passes, so the formulas below hold cable by cable with ``r_i`` and
``psi_im + tau_i``. A cable of segment i runs through
the disks of segments 1..i and is straight between adjacent disks; the base counts as disk 0.
Cable arrays are segment-major, shape (..., nN): cables 1..n of segment 1, then of segment 2,
and so on.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.robot.kinematics import SERIES_BELOW, Robot, disk_frames


def cable_angles(
    robot: Robot | int, holes_deg: Sequence[float] | None = None
) -> NDArray[np.float64]:
    """Hole angles ``psi_im`` [rad], shape (nN,), segment-major.

    Args:
        robot: the robot (its N and ``cable_angles``), or just N, the number of segments.
        holes_deg: with N given, segment 1's hole angles [deg]; None means the paper's four
            (0, 90, 180, 270). Ignored when ``robot`` is a Robot.
    """
    turn = None
    if isinstance(robot, Robot):
        n_segments, holes_deg, turn = robot.n_segments, robot.cable_angles, robot.hole_turn
    else:
        n_segments = int(robot)
    if holes_deg is None:
        first = np.arange(4) * np.pi / 2  # exact multiples of pi / 2
    else:
        first = np.radians(np.asarray(holes_deg, dtype=float))
    n = len(first)
    i = np.repeat(np.arange(n_segments), n)
    # i 2pi / (nN): for n = 4 bit for bit the layout's i pi / (2N) (scaling by 2 is exact)
    out = i * (2 * np.pi) / (n * n_segments) + np.tile(first, n_segments)
    if turn is not None:
        out = out + np.radians(np.repeat(np.asarray(turn, dtype=float), n))
    return out


def cable_radii(robot: Robot) -> NDArray[np.float64]:
    """Hole radius [mm] of every cable, shape (nN,), segment-major (``r_i`` of its segment)."""
    return np.repeat(robot.segment_cable_radii, robot.cables_per_segment)


def cable_segments(robot: Robot) -> NDArray[np.intp]:
    """The 0-based segment of every cable, shape (nN,), segment-major."""
    return np.repeat(np.arange(robot.n_segments), robot.cables_per_segment)


def cable_length_changes(robot: Robot, q: ArrayLike) -> NDArray[np.float64]:
    """Length change of every cable from the straight robot [mm], shape (..., nN).

    Positive when the cable is shortened (pulled): a cable on the inside of a bend shortens.
    For configurations q of shape (..., dof) (the insertion stage moves no cable):
    ``dl_im = sum_{n<=i} [L_n - k 2 sin(b_n/2k) (L_n(b_n)/b_n - r cos(g_n - psi_im))]``.
    Valid while every bend radius ``L_n / |b_n|`` exceeds r (a tighter bend would take the
    inner cable across the bending axis).
    """
    q = robot.check_configuration(q)
    n, k, r = robot.n_segments, robot.disks_per_segment, cable_radii(robot)
    angles = robot.angles(q)
    beta, gamma = angles[..., 0::2], angles[..., 1::2]  # (..., N)
    x = beta / (2 * k)
    sin_x = np.sin(x)
    small = np.abs(x) < SERIES_BELOW
    sinc = np.where(small, 1.0 - x * x / 6.0, sin_x / np.where(small, 1.0, x))
    # k * 2 sin(x) * L(b)/b = L(b) * sin(x)/x, finite at b = 0.
    arc_part = robot.arc_lengths(q) * sinc  # (..., N)
    psi = cable_angles(robot)  # (nN,)
    # gap length summed over the k gaps of segment n, for every cable: (..., N, nN)
    offset = 2 * k * r * sin_x[..., :, None] * np.cos(gamma[..., :, None] - psi)
    through = arc_part[..., :, None] - offset
    per_segment = robot.straight_lengths[:, None] - through
    # cable of segment i runs through segments n <= i
    runs_through = np.arange(n)[:, None] <= cable_segments(robot)[None, :]
    return np.sum(np.where(runs_through, per_segment, 0.0), axis=-2)


def hole_positions(robot: Robot, q: ArrayLike) -> NDArray[np.float64]:
    """Position of every cable's hole on every disk [mm], shape (..., N*k + 1, nN, 3).

    Disk index 0 is the base. Holes are at radius r and angle psi in each disk frame (disk
    frames carry no twist, so the angle is the same in every frame). Only holes on disks a
    cable passes (disks 0..i*k for a cable of segment i) are on its path.
    """
    q = robot.check_configuration(q)
    frames = disk_frames(robot, q)
    base = np.broadcast_to(np.eye(4), q.shape[:-1] + (1, 4, 4))
    frames = np.concatenate([base, frames], axis=-3)  # (..., N*k+1, 4, 4)
    psi = cable_angles(robot)
    r = cable_radii(robot)[:, None]
    local = r * np.stack([np.cos(psi), np.sin(psi), np.zeros_like(psi)], -1)
    rot, origin = frames[..., :3, :3], frames[..., :3, 3]
    return origin[..., None, :] + np.einsum("...ij,cj->...ci", rot, local)


def straight_cable_lengths(robot: Robot) -> NDArray[np.float64]:
    """Length of every cable in the straight robot from the base to its last disk [mm], (nN,)."""
    per_segment = np.cumsum(robot.straight_lengths)
    return np.repeat(per_segment, robot.cables_per_segment)
