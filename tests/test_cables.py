"""Cable length changes against hole-to-hole distances (SPEC §3, §9)."""

from __future__ import annotations

import numpy as np
from hypothesis import assume, given
from hypothesis import strategies as st

from contiplan import Robot, cable_length_changes, hole_positions
from contiplan.robot.cables import cable_angles, straight_cable_lengths
from tests.conftest import PAPER_ROBOT, configurations, robots


def lengths_from_holes(robot: Robot, q: np.ndarray) -> np.ndarray:
    """Each cable's length: distances between its holes on consecutive disks it passes."""
    holes = hole_positions(robot, q)  # (N*k+1, 4N, 3)
    gaps = np.linalg.norm(holes[1:] - holes[:-1], axis=-1)  # (N*k, 4N)
    k = robot.disks_per_segment
    out = np.empty(robot.n_cables)
    for c in range(robot.n_cables):
        segment = c // 4
        out[c] = gaps[: (segment + 1) * k, c].sum()
    return out


def test_reference_cable_changes():
    q = [0.4, 0.0, 0.6, 0.0]
    expected = [8.0645, 0.0667, -7.9312, 0.0667, 14.3522, -13.9189, -13.9189, 14.3522]
    np.testing.assert_allclose(cable_length_changes(PAPER_ROBOT, q), expected, atol=1e-4)


def test_hole_angles_use_the_segment_index():
    quarter = np.pi / 2
    expected = [0, quarter, 2 * quarter, 3 * quarter]
    expected += [np.pi / 4 + m * quarter for m in range(4)]
    np.testing.assert_allclose(cable_angles(2), expected)


@given(st.data())
def test_changes_equal_hole_to_hole_distances(data):
    robot = data.draw(robots())
    q = data.draw(configurations(robot))
    # The formula is a chord length only while the bend radius L/beta exceeds the hole
    # radius r; tighter bends would pass the inner cable across the bending axis.
    assume(np.all(np.abs(q[0::2]) * robot.cable_radius < 0.99 * robot.arc_lengths(q)))
    measured = straight_cable_lengths(robot) - lengths_from_holes(robot, q)
    np.testing.assert_allclose(cable_length_changes(robot, q), measured, atol=1e-9)


def test_straight_robot_changes_nothing():
    robot = Robot((100.0, 80.0, 60.0), 6, 5.0, 8.0)
    np.testing.assert_allclose(cable_length_changes(robot, np.zeros(6)), 0.0, atol=1e-12)


@given(beta=st.floats(0.01, 1.5), gamma=st.floats(-3.14, 3.14))
def test_cable_inside_the_bend_shortens(beta, gamma):
    """The cable whose hole faces the bending direction is pulled; the opposite one slackens."""
    robot = Robot((200.0,), 5, 10.0, 15.0)
    dl = cable_length_changes(robot, [beta, gamma])
    psi = cable_angles(1)
    facing = np.cos(gamma - psi)
    assert dl[np.argmax(facing)] > 0
    assert dl[np.argmin(facing)] < 0
    # more facing, more shortening
    order = np.argsort(facing)
    distinct = np.diff(facing[order]) > 1e-9
    assert np.all(np.diff(dl[order])[distinct] > 0)


def test_batched_shape():
    q = np.zeros((3, 5, 4))
    assert cable_length_changes(PAPER_ROBOT, q).shape == (3, 5, 8)
