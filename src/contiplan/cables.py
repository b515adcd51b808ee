"""Cable routing and cable-length changes (SPEC §3, paper eq. 6 corrected).

Each segment i carries 4 cables m = 1..4 at radius r and angle
``psi_im = (i - 1) pi / (2N) + (m - 1) pi / 2``, measured like gamma. A cable of segment i runs
through the disks of segments 1..i and is straight between adjacent disks; the base counts as
disk 0. Cable arrays are segment-major, shape (..., 4N): cables 1..4 of segment 1, then of
segment 2, and so on.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.robot import SERIES_BELOW, Robot, disk_frames


def cable_angles(n_segments: int) -> NDArray[np.float64]:
    """Hole angles ``psi_im`` [rad], shape (4N,), segment-major."""
    i = np.repeat(np.arange(n_segments), 4)
    m = np.tile(np.arange(4), n_segments)
    return i * np.pi / (2 * n_segments) + m * np.pi / 2


def cable_length_changes(robot: Robot, q: ArrayLike) -> NDArray[np.float64]:
    """Length change of every cable from the straight robot [mm], shape (..., 4N).

    Positive when the cable is shortened (pulled): a cable on the inside of a bend shortens.
    For configurations q [rad] of shape (..., 2N). SPEC §3:
    ``dl_im = sum_{n<=i} [L_n - k 2 sin(b_n/2k) (L_n(b_n)/b_n - r cos(g_n - psi_im))]``.
    Valid while every bend radius ``L_n / |b_n|`` exceeds r (a tighter bend would take the
    inner cable across the bending axis).
    """
    q = robot.check_configuration(q)
    n, k, r = robot.n_segments, robot.disks_per_segment, robot.cable_radius
    beta, gamma = q[..., 0::2], q[..., 1::2]  # (..., N)
    x = beta / (2 * k)
    sin_x = np.sin(x)
    small = np.abs(x) < SERIES_BELOW
    sinc = np.where(small, 1.0 - x * x / 6.0, sin_x / np.where(small, 1.0, x))
    # k * 2 sin(x) * L(b)/b = L(b) * sin(x)/x, finite at b = 0.
    arc_part = robot.arc_lengths(q) * sinc  # (..., N)
    psi = cable_angles(n)  # (4N,)
    # gap length summed over the k gaps of segment n, for every cable: (..., N, 4N)
    offset = 2 * k * r * sin_x[..., :, None] * np.cos(gamma[..., :, None] - psi)
    through = arc_part[..., :, None] - offset
    per_segment = robot.straight_lengths[:, None] - through
    # cable of segment i runs through segments n <= i
    runs_through = np.arange(n)[:, None] <= np.repeat(np.arange(n), 4)[None, :]
    return np.sum(np.where(runs_through, per_segment, 0.0), axis=-2)


def hole_positions(robot: Robot, q: ArrayLike) -> NDArray[np.float64]:
    """Position of every cable's hole on every disk [mm], shape (..., N*k + 1, 4N, 3).

    Disk index 0 is the base. Holes are at radius r and angle psi in each disk frame (disk
    frames carry no twist, so the angle is the same in every frame). Only holes on disks a
    cable passes (disks 0..i*k for a cable of segment i) are on its path.
    """
    q = robot.check_configuration(q)
    frames = disk_frames(robot, q)
    base = np.broadcast_to(np.eye(4), q.shape[:-1] + (1, 4, 4))
    frames = np.concatenate([base, frames], axis=-3)  # (..., N*k+1, 4, 4)
    psi = cable_angles(robot.n_segments)
    local = robot.cable_radius * np.stack([np.cos(psi), np.sin(psi), np.zeros_like(psi)], -1)
    rot, origin = frames[..., :3, :3], frames[..., :3, 3]
    return origin[..., None, :] + np.einsum("...ij,cj->...ci", rot, local)


def straight_cable_lengths(robot: Robot) -> NDArray[np.float64]:
    """Length of every cable in the straight robot from the base to its last disk [mm], (4N,)."""
    per_segment = np.cumsum(robot.straight_lengths)
    return np.repeat(per_segment, 4)
