"""The whole-body collision model (SPEC §11): closed-form distances to the backbone against
dense sampling, the motion bound for every point of the body, and the certified check."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from contiplan import Obstacle, PotentialField, Robot, Scene
from contiplan.kernels.kernel import Kernel
from contiplan.robot.backbone import backbone_samples, piece_distances
from contiplan.robot.kinematics import disk_centers, motion_bound
from tests.conftest import configurations, robots

#: Samples per piece of the dense, independent backbone.
DENSE = 300


def dense_pieces(robot: Robot, q: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, float]:
    """(distance from each point to each piece (N*k, M), by brute force over dense samples;
    the largest half spacing of the samples, which bounds how far below it the truth is)."""
    samples = backbone_samples(robot, q, DENSE)  # base, then DENSE points per piece
    gaps = np.linalg.norm(samples[:, None, :] - points, axis=-1)  # (1 + P, M)
    per_piece = np.stack(
        [gaps[j * DENSE : (j + 1) * DENSE + 1].min(axis=0) for j in range(robot.n_disks)]
    )
    half_spacing = np.linalg.norm(np.diff(samples, axis=0), axis=1).max() / 2
    return per_piece, float(half_spacing)


@st.composite
def points(draw, count: int = 4) -> np.ndarray:
    coord = st.floats(-500, 800)
    return np.array([[draw(coord), draw(coord), draw(coord)] for _ in range(count)])


@given(st.data())
def test_piece_distances_match_dense_sampling(data):
    robot = data.draw(robots(max_segments=3, collision="body"))
    q = data.draw(configurations(robot))
    c = data.draw(points())
    closed = piece_distances(robot, q, c)
    dense, slack = dense_pieces(robot, q, c)
    assert closed.shape == (robot.n_disks, len(c))
    assert np.all(closed <= dense + 1e-9)
    assert np.all(closed >= dense - slack - 1e-9)


@pytest.mark.parametrize("bend", [0.0, 1e-14, 1e-9, 1e-5, 0.3, 2.9])
def test_piece_distances_are_exact_through_a_straight_segment(bend):
    """Straight, the distance to the axis is the distance to the z axis: no 0/0 on the way."""
    robot = Robot((300.0,), 3, 5.0, 2.0, angle_min=(-3.1, -3.2), angle_max=(3.1, 3.2))
    c = np.array([[40.0, 30.0, 120.0]])
    q = np.array([bend, 0.7])
    dense, slack = dense_pieces(robot, q, c)
    closed = piece_distances(robot, q, c)
    assert np.all(closed <= dense + 1e-9) and np.all(closed >= dense - slack - 1e-9)
    if bend == 0.0:
        assert closed[1, 0] == pytest.approx(50.0, abs=1e-12)


@given(st.data())
def test_body_clearance_is_at_most_the_disk_clearance(data):
    body = data.draw(robots(max_segments=3, collision="body"))
    disks = Robot(body.segment_lengths, body.disks_per_segment, body.body_radius,
                  body.cable_radius, body.model, body.disk_half_spacing, body.angle_min,
                  body.angle_max, collision="disks")  # fmt: skip
    q = data.draw(configurations(body))
    scene = Scene([Obstacle(tuple(p), 5.0) for p in data.draw(points())])
    assert scene.clearance(body, q) <= scene.clearance(disks, q) + 1e-9


@given(st.data())
def test_motion_bound_covers_every_point_of_the_body(data):
    """No sampled point of the backbone (arcs, or the chain's links) moves farther than
    motion_bound with the body model."""
    robot = data.draw(robots(max_segments=3, collision="body"))
    a = data.draw(configurations(robot, special=False))
    b = data.draw(configurations(robot, special=False))
    t = np.linspace(0.0, 1.0, 101)[:, None]
    pts = backbone_samples(robot, a + t * (b - a), 6)
    moved = np.linalg.norm(pts[1:] - pts[:-1], axis=-1).max(axis=-1)
    for s in range(100):
        bound = motion_bound(robot, a + t[s] * (b - a), a + t[s + 1] * (b - a))
        assert moved[s] <= bound * (1 + 1e-9) + 1e-12


def thin_obstacle_between_disks(robot: Robot, q: np.ndarray) -> Scene:
    """A 1 mm sphere touching the body halfway between disks 2 and 3, nowhere near a disk."""
    axis = backbone_samples(robot, q, 2)  # base, then a midpoint and a disk per piece
    middle = axis[5]  # halfway along piece 3 (disk 2 to disk 3)
    return Scene([Obstacle(tuple(middle + [0.0, robot.body_radius + 0.5, 0.0]), 1.0)])


@pytest.mark.parametrize("model", ["fixed-arc", "disk-chain"])
def test_body_between_two_disks_is_a_collision_the_disk_model_misses(model):
    kwargs = {"disk_half_spacing": 25.0} if model == "disk-chain" else {}
    body = Robot((200.0,), 4, 10.0, 5.0, model=model, **kwargs)
    disks = Robot((200.0,), 4, 10.0, 5.0, model=model, collision="disks", **kwargs)
    q = np.array([0.2, 0.0])
    scene = thin_obstacle_between_disks(body, q)
    assert scene.clearance(disks, q) > 15.0  # the disks are 50 mm apart
    assert scene.clearance(body, q) < 0.0
    for robot in (body, disks):
        kernel = Kernel.pack(robot, scene, PotentialField(), np.zeros(3))
        assert kernel.evaluate(q)[2] == pytest.approx(scene.clearance(robot, q), abs=1e-9)
        assert math.isinf(kernel.evaluate(q)[0]) == (robot is body)


@pytest.mark.parametrize("t_hit", [0.21, 0.5, 0.87])
def test_motion_check_catches_the_body_sweeping_through_a_thin_obstacle(t_hit):
    """A 0.01 mm sphere on the axis between two disks at one instant of a motion whose end
    poses are free: the certified check (body model) finds it."""
    robot = Robot((250.0, 250.0), 4, 0.0, 20.0)
    a, b = np.array([0.0, 0.0, 0.0, 0.0]), np.array([0.9, 0.4, -0.7, 1.2])
    hit = backbone_samples(robot, a + t_hit * (b - a), 2)[9]  # mid-piece of segment 2
    scene = Scene([Obstacle(tuple(hit), 0.01)])
    assert scene.is_free(robot, a) and scene.is_free(robot, b)
    assert disk_centers(robot, a + t_hit * (b - a)).shape == (8, 3)
    kernel = Kernel.pack(robot, scene, PotentialField(), np.zeros(3))
    assert not kernel.motion_check(a, b, 1.0)[0]


@given(st.data())
def test_certified_body_motion_is_free_sampled_densely_in_time_and_space(data):
    robot = data.draw(robots(max_segments=2, collision="body"))
    a = data.draw(configurations(robot, special=False))
    b = data.draw(configurations(robot, special=False))
    centers = data.draw(points(3))
    scene = Scene([Obstacle(tuple(p), 15.0) for p in centers])
    kernel = Kernel.pack(robot, scene, PotentialField(), np.zeros(3))
    if not kernel.motion_check(a, b, 2.0)[0]:
        return
    t = np.linspace(0.0, 1.0, 801)[:, None]
    axis = backbone_samples(robot, a + t * (b - a), 20)  # (801, P, 3)
    gaps = np.linalg.norm(axis[..., None, :] - scene.centers, axis=-1) - scene.radii
    assert gaps.min() - robot.body_radius > 0.0
