"""Forward kinematics against independent constructions (SPEC §2, §9)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from contiplan import InputError, Robot, disk_centers, disk_frames, tip
from contiplan.robot.kinematics import motion_bound, segment_end_frames, segment_transform
from tests.conftest import PAPER_ROBOT, configurations, robots


def integrated_disks(robot: Robot, q: np.ndarray, pieces: int = 1000) -> np.ndarray:
    """Disk centres by integrating the backbone: many tiny rotations about the bending axis.

    Independent of segment_transform: the arc is walked in `pieces` midpoint steps per segment,
    rotations composed with scipy's rotation vectors.
    """
    rot = Rotation.identity()
    pos = np.zeros(3)
    centers = []
    k = robot.disks_per_segment
    arcs = robot.arc_lengths(q)
    for i in range(robot.n_segments):
        beta, gamma = q[2 * i], q[2 * i + 1]
        axis = np.array([-math.sin(gamma), math.cos(gamma), 0.0])
        per_disk = pieces // k
        h = arcs[i] / (per_disk * k)
        turn = Rotation.from_rotvec(axis * beta / (per_disk * k))
        half = Rotation.from_rotvec(axis * beta / (2 * per_disk * k))
        for _ in range(k):
            for _ in range(per_disk):
                pos = pos + (rot * half).apply([0.0, 0.0, h])
                rot = rot * turn
            centers.append(pos.copy())
    return np.array(centers)


def chain_disks(robot: Robot, q: np.ndarray) -> np.ndarray:
    """Disk centres of the disk chain: each disk 2 half-links l from the next, joints turning
    by beta/k about the bending axis (paper eq. 1-3, Fig. 3b)."""
    half_link = robot.disk_half_spacing
    k = robot.disks_per_segment
    rot = Rotation.identity()
    pos = np.zeros(3)
    out = []
    for i in range(robot.n_segments):
        beta, gamma = q[2 * i], q[2 * i + 1]
        axis = np.array([-math.sin(gamma), math.cos(gamma), 0.0])
        joint = Rotation.from_rotvec(axis * beta / k)
        for _ in range(k):
            # half-link along this disk's normal, turn at the joint, half-link along the next
            pos = pos + rot.apply([0.0, 0.0, half_link])
            rot = rot * joint
            pos = pos + rot.apply([0.0, 0.0, half_link])
            out.append(pos.copy())
    return np.array(out)


def test_reference_tip():
    q = [0.4, 0.0, 0.6, 0.0]
    np.testing.assert_allclose(tip(PAPER_ROBOT, q), [207.98633, 0.0, 431.74173], atol=1e-5)


def test_straight_robot_is_a_line_of_disks():
    q = np.zeros(4)
    expected = np.array([[0, 0, 50.0 * j] for j in range(1, 11)])
    np.testing.assert_allclose(disk_centers(PAPER_ROBOT, q), expected, atol=1e-12)


@given(st.data())
def test_fk_matches_integrated_backbone(data):
    robot = data.draw(robots(chain=False))
    q = data.draw(configurations(robot))
    np.testing.assert_allclose(disk_centers(robot, q), integrated_disks(robot, q), atol=2e-3)


@pytest.mark.parametrize("beta", [0.0, 1e-12, -1e-12, 1e-8, 1e-6, math.pi - 1e-9, -math.pi + 1e-9])
@pytest.mark.parametrize("gamma", [0.0, 0.7, -2.5])
def test_fk_exact_at_special_bends(beta, gamma):
    robot = Robot((250.0, 120.0), 4, 10.0, 5.0, angle_min=[-4, -4] * 2, angle_max=[4, 4] * 2)
    q = np.array([beta, gamma, 0.3, 1.0])
    np.testing.assert_allclose(disk_centers(robot, q), integrated_disks(robot, q), atol=2e-3)


def test_fk_is_smooth_through_zero():
    """Tiny bends move the tip by amounts of their own order: no 0/0 or series seams."""
    robot = Robot((250.0,), 5, 0.0, 0.0)
    betas = np.array([-1e-7, -1e-9, -1e-12, 0.0, 1e-12, 1e-9, 1e-7])
    q = np.stack([betas, np.full_like(betas, 0.3)], axis=-1)
    p = tip(robot, q)
    # x = L (1 - cos b) / b cos g ~ L b / 2 cos g, z = L sin b / b ~ L (1 - b^2 / 6)
    np.testing.assert_allclose(p[:, 0], 250 * betas / 2 * math.cos(0.3), rtol=1e-6, atol=1e-18)
    np.testing.assert_allclose(p[:, 2], 250.0, rtol=0, atol=1e-12)


@given(st.data())
def test_disk_chain_matches_chain_of_links(data):
    robot = data.draw(robots(chain=True))
    q = data.draw(configurations(robot))
    np.testing.assert_allclose(disk_centers(robot, q), chain_disks(robot, q), atol=1e-9)


@given(st.data())
def test_rotations_are_orthonormal_and_untwisted(data):
    robot = data.draw(robots())
    q = data.draw(configurations(robot))
    frames = disk_frames(robot, q)
    rot = frames[..., :3, :3]
    np.testing.assert_allclose(
        rot @ np.swapaxes(rot, -1, -2), np.broadcast_to(np.eye(3), rot.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-12)
    # the last disk of each segment is the segment's end frame
    ends = segment_end_frames(robot, q)
    np.testing.assert_allclose(
        frames[..., robot.disks_per_segment - 1 :: robot.disks_per_segment, :, :], ends, atol=1e-9
    )


def test_segment_transform_entry_2_1_is_corrected():
    """Entry (2,1) is cg sg (cb - 1) (the paper prints cg sg (cg - 1))."""
    b, g = 0.8, 0.5
    t = segment_transform(b, g, 100.0)
    assert t[1, 0] == pytest.approx(math.cos(g) * math.sin(g) * (math.cos(b) - 1))
    expected = (
        Rotation.from_rotvec([0, 0, g])
        * Rotation.from_rotvec([0, b, 0])
        * Rotation.from_rotvec([0, 0, -g])
    )
    np.testing.assert_allclose(t[:3, :3], expected.as_matrix(), atol=1e-14)


@given(st.data())
def test_batched_equals_one_at_a_time(data):
    robot = data.draw(robots(max_segments=3))
    qs = np.array([data.draw(configurations(robot)) for _ in range(4)]).reshape(2, 2, -1)
    batched = disk_centers(robot, qs)
    assert batched.shape == (2, 2, robot.n_disks, 3)
    for idx in np.ndindex(2, 2):
        np.testing.assert_allclose(batched[idx], disk_centers(robot, qs[idx]), atol=1e-12)


@given(st.data())
def test_motion_bound_covers_every_disk_displacement(data):
    """No disk moves farther than motion_bound, for finite steps and in the limit."""
    robot = data.draw(robots(max_segments=3))
    a = data.draw(configurations(robot, special=False))
    b = data.draw(configurations(robot, special=False))
    t = np.linspace(0.0, 1.0, 201)[:, None]
    centers = disk_centers(robot, a + t * (b - a))
    moved = np.linalg.norm(centers[1:] - centers[:-1], axis=-1).max(axis=-1)
    for s in range(200):
        bound = motion_bound(robot, a + t[s] * (b - a), a + t[s + 1] * (b - a))
        assert moved[s] <= bound * (1 + 1e-9) + 1e-12


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"segment_lengths": (250.0, -5.0)}, "segment_lengths[1]"),
        ({"segment_lengths": ()}, "segment_lengths"),
        ({"segment_lengths": (float("nan"),)}, "segment_lengths[0]"),
        ({"disks_per_segment": 0}, "disks_per_segment"),
        ({"body_radius": -1.0}, "body_radius"),
        ({"model": "bendy"}, "model"),
        ({"model": "disk-chain"}, "disk_half_spacing"),
        ({"angle_min": (0.5, 0, 0, 0), "angle_max": (0.4, 1, 1, 1)}, "angle_min[0]"),
        ({"angle_min": (0.0, 0.0)}, "angle_min"),
    ],
)
def test_bad_robot_names_the_field(kwargs, field):
    args = {
        "segment_lengths": (250.0, 250.0),
        "disks_per_segment": 5,
        "body_radius": 30.0,
        "cable_radius": 20.0,
    } | kwargs
    with pytest.raises(InputError) as err:
        Robot(**args)
    assert err.value.field == field
    assert str(err.value).startswith(field + " = ")


def test_configuration_of_wrong_length_is_rejected():
    with pytest.raises(InputError, match=r"angles = \[0.1, 0.2\]: needs 4 values"):
        tip(PAPER_ROBOT, [0.1, 0.2])
