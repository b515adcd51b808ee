"""Clearance and the certified motion check (SPEC §4)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from contiplan import InputError, Obstacle, PotentialField, Robot, Scene, disk_centers
from contiplan.planning.problem import Problem
from contiplan.robot.backbone import backbone_samples
from tests.conftest import PAPER_DISKS, PAPER_ROBOT, SINGLE, configurations, robots

#: Points per piece of the densely sampled backbone (brute force for the body model).
DENSE = 400


def brute_clearance(robot: Robot, scene: Scene, q) -> tuple[float, float]:
    """(clearance, how far below it the true one may be) by brute force: over the disk
    centres (exact), or over a dense sampling of the backbone, whose every point is within
    half a sample spacing of a sample."""
    if robot.collision == "disks":
        points, slack = disk_centers(robot, q), 0.0
    else:
        points = backbone_samples(robot, q, DENSE)
        slack = np.linalg.norm(np.diff(points, axis=0), axis=1).max() / 2
    if not scene.obstacles:
        return math.inf, slack
    gaps = np.linalg.norm(points[:, None, :] - scene.centers, axis=-1) - scene.radii
    return float(gaps.min()) - robot.body_radius, slack


def test_reference_clearance():
    """SPEC §9 (the disk centres), and the whole body, which comes closer between disks."""
    q = [0.4, 0, 0.6, 0]
    assert SINGLE.clearance(PAPER_DISKS, q) == pytest.approx(32.198, abs=1e-3)
    axis = backbone_samples(PAPER_ROBOT, q, 5000)
    dense = np.linalg.norm(axis - SINGLE.centers[0], axis=1).min() - 50.0
    assert dense - 1e-5 <= SINGLE.clearance(PAPER_ROBOT, q) <= dense
    assert SINGLE.clearance(PAPER_ROBOT, q) == pytest.approx(30.654, abs=1e-3)


@st.composite
def scenes(draw, max_obstacles=5):
    n = draw(st.integers(0, max_obstacles))
    coord = st.floats(-300, 600)
    return Scene(
        [
            Obstacle((draw(coord), draw(coord), draw(coord)), draw(st.floats(1, 60)))
            for _ in range(n)
        ]
    )


@given(st.data())
def test_clearance_matches_brute_force(data):
    robot = data.draw(robots(max_segments=3))
    scene = data.draw(scenes())
    q = data.draw(configurations(robot))
    expected, slack = brute_clearance(robot, scene, q)
    got = scene.clearance(robot, q)
    if math.isinf(expected):
        assert math.isinf(got)
    else:
        assert expected - slack - 1e-9 <= got <= expected + 1e-9
    if slack == 0.0:
        assert scene.is_free(robot, q) == (expected > 0)


def test_straight_line_to_the_paper_goal_collides_in_the_middle():
    q_goal = np.array([0.4, 0, 0.6, 0])
    assert SINGLE.is_free(PAPER_ROBOT, np.zeros(4))
    assert SINGLE.is_free(PAPER_ROBOT, q_goal)
    # SPEC §8 says "about -26 mm at its middle": the deepest point is -28.57 mm at t = 0.65
    t = np.linspace(0, 1, 2001)[:, None]
    assert SINGLE.clearance(PAPER_ROBOT, t * q_goal).min() == pytest.approx(-28.574, abs=1e-3)
    assert not SINGLE.motion_is_free(PAPER_ROBOT, np.zeros(4), q_goal)


@pytest.mark.parametrize("resolution", [0.25, 1.0, 3.0])
@pytest.mark.parametrize("t_hit", [0.5, 0.3137, 0.9])
def test_motion_check_catches_a_thin_obstacle_between_free_samples(resolution, t_hit):
    """A sphere of radius 0.01 mm right on a disk's path at some time is caught, although both
    end poses are far from it and the sampled poses need not touch it."""
    robot = Robot((250.0, 250.0), 5, 0.0, 20.0)
    a, b = np.array([0.0, 0.0, 0.0, 0.0]), np.array([0.9, 0.4, -0.7, 1.2])
    hit = disk_centers(robot, a + t_hit * (b - a))[7]
    scene = Scene([Obstacle(tuple(hit), 0.01)])
    assert scene.is_free(robot, a) and scene.is_free(robot, b)
    assert not scene.motion_is_free(robot, a, b, resolution)
    assert scene.motion_clearance(robot, a, b, resolution) <= resolution / 2


@given(st.data())
def test_certified_free_motion_is_free_when_sampled_densely(data):
    robot = data.draw(robots(max_segments=3))
    scene = data.draw(scenes())
    a = data.draw(configurations(robot, special=False))
    b = data.draw(configurations(robot, special=False))
    if scene.motion_is_free(robot, a, b, 2.0):
        t = np.linspace(0, 1, 2001)[:, None]
        assert np.all(np.asarray(scene.clearance(robot, a + t * (b - a))) > 0)


def test_empty_scene_has_infinite_clearance():
    assert math.isinf(Scene().clearance(PAPER_ROBOT, np.zeros(4)))
    assert Scene().motion_is_free(PAPER_ROBOT, np.zeros(4), np.ones(4))


@pytest.mark.parametrize(
    ("center", "radius", "field"),
    [((0, 0), 1.0, "center"), ((0, 0, float("inf")), 1.0, "center[2]"), ((0, 0, 0), 0.0, "radius")],
)
def test_bad_obstacle(center, radius, field):
    with pytest.raises(InputError) as err:
        Obstacle(center, radius)
    assert err.value.field == field


@given(st.data())
def test_chained_chord_check_agrees_with_one_motion_check_per_chord(data):
    """The smoothing verifier's compiled chain (each joint evaluated once) fails at the same
    chord as certified motion checks run chord by chord with the same extra margins."""
    robot = data.draw(robots(max_segments=3))
    scene = data.draw(scenes())
    chords = data.draw(st.integers(1, 6))
    qs = np.array([data.draw(configurations(robot, special=False)) for _ in range(chords + 1)])
    extras = np.array([data.draw(st.floats(0.0, 20.0)) for _ in range(chords)])
    problem = Problem(robot, scene, PotentialField(), qs[0], np.zeros(3), 1.0, 2.0)
    expected = next(
        (s for s in range(chords)
         if not problem.motion_is_free(qs[s], qs[s + 1], float(extras[s]))),
        -1,
    )  # fmt: skip
    assert problem.kernel.first_failing_chord(qs, extras, problem.resolution) == expected


def test_chained_chord_check_judges_each_joint_by_the_margin_of_the_chord_it_starts():
    """A joint shared by two chords is judged again with the second chord's margin: the
    start clears paper-single's obstacle by 100 mm, enough for no extra margin, not for 150."""
    problem = Problem(PAPER_ROBOT, SINGLE, PotentialField(), np.zeros(4), np.zeros(3), 1.0, 2.0)
    still = np.zeros((3, 4))
    assert problem.kernel.first_failing_chord(still, np.array([0.0, 150.0]), 2.0) == 1
    assert problem.kernel.first_failing_chord(still, np.array([0.0, 90.0]), 2.0) == -1
