"""The certified space-time check (SPEC §12) against the independent dense audit."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from contiplan.dynamic.spacetime_check import SpaceTime
from contiplan.planning.dense_check import sampled_clearance, timed_clearance
from contiplan.scene.obstacle_motion import ConstantVelocity, Waypoints
from contiplan.scene.obstacles import Obstacle, Scene
from tests.conftest import PAPER_ROBOT, SINGLE

STILL = np.zeros(4)


def test_a_fast_thin_obstacle_between_the_ticks_is_caught():
    """A 1 mm sphere at 20 m/s crosses the standing robot between two 10 ms ticks: every
    tick is clear, the dense audit is not, and the certified check says so."""
    v = 20000.0
    obstacle = Obstacle((-v * 0.505, 0.0, 250.0), 1.0, ConstantVelocity((v, 0.0, 0.0)))
    scene = Scene([obstacle])
    ticks = np.arange(0.0, 1.0 + 1e-9, 0.01)
    assert min(sampled_clearance(PAPER_ROBOT, scene.at(t), STILL)[0] for t in ticks) > 60
    assert timed_clearance(PAPER_ROBOT, scene, [0.0, 1.0], [STILL, STILL]) < 0
    free, _, when = SpaceTime.from_scene(PAPER_ROBOT, scene).check(STILL, STILL, 0.0, 1.0)
    assert not free
    assert 0.50 < when <= 0.506  # it fails as the sphere reaches the body (x = -31 mm)


def test_without_moving_obstacles_it_agrees_with_the_static_check():
    from contiplan.planning.potential import PotentialField
    from contiplan.planning.problem import Problem

    problem = Problem(PAPER_ROBOT, SINGLE, PotentialField(), STILL, np.array([207.96, 0, 431.75]))
    space = SpaceTime.from_scene(PAPER_ROBOT, SINGLE)
    rng = np.random.default_rng(3)
    for _ in range(40):
        qa, qb = rng.uniform(-1.2, 1.2, (2, 4))
        static = problem.kernel.motion_check(qa, qb, 1.0)[0]
        for duration in (0.1, 3.0):
            assert space.check(qa, qb, 0.0, duration)[0] == static


motions = st.tuples(
    st.lists(st.floats(-1.3, 1.3), min_size=4, max_size=4),
    st.lists(st.floats(-1.3, 1.3), min_size=4, max_size=4),
    st.floats(0.05, 3.0),  # duration [s]
    st.lists(st.floats(-300.0, 300.0), min_size=3, max_size=3),  # centre at t=0 offset [mm]
    st.lists(st.floats(-400.0, 400.0), min_size=3, max_size=3),  # velocity [mm/s]
    st.floats(1.0, 30.0),  # radius [mm]
)


@given(motions)
def test_a_certified_timed_motion_is_free_when_sampled_densely(case):
    """Whenever the check certifies a timed motion, the audit (numpy FK, the backbone
    sampled densely, the obstacle where it truly is at each sample) finds it free."""
    qa, qb, duration, offset, velocity, radius = case
    center = np.array([150.0, 0.0, 350.0]) + offset
    obstacle = Obstacle(tuple(center), radius, ConstantVelocity(tuple(velocity)))
    scene = Scene([obstacle, Obstacle((-200.0, 100.0, 300.0), 15.0)])
    qa, qb = np.asarray(qa), np.asarray(qb)
    free, lowest, _ = SpaceTime.from_scene(PAPER_ROBOT, scene).check(qa, qb, 0.0, duration)
    dense = timed_clearance(PAPER_ROBOT, scene, [0.0, duration], [qa, qb])
    if free:
        assert dense > 0
    if dense < -1.0:
        assert not free


def test_waypoint_tracks_are_checked_where_the_obstacle_is():
    """A sphere that waits beside the goal's side and then sweeps through the robot's
    place: holding still is safe before it comes and unsafe once it does."""
    track = Waypoints([[0.0, 300.0, 0.0, 250.0], [2.0, 300.0, 0.0, 250.0],
                       [3.0, -300.0, 0.0, 250.0]])  # fmt: skip
    scene = Scene([Obstacle((300.0, 0.0, 250.0), 10.0, track)])
    space = SpaceTime.from_scene(PAPER_ROBOT, scene)
    assert space.check(STILL, STILL, 0.0, 2.0)[0]
    free, _, when = space.check(STILL, STILL, 0.0, 3.0)
    assert not free and 2.0 < when < 2.5


def test_a_timed_path_is_checked_piece_by_piece():
    scene = Scene([Obstacle((0.0, 0.0, 250.0), 5.0, Waypoints([[0.0, 0.0, 0.0, 250.0]]))])
    space = SpaceTime.from_scene(PAPER_ROBOT, Scene([Obstacle((400.0, 0.0, 250.0), 5.0)]))
    bent = np.array([0.8, 0.0, 0.8, 0.0])
    assert space.first_unsafe([0.0, 1.0, 2.0], [STILL, bent, bent]) == (-1, 2.0)
    blocked = SpaceTime.from_scene(PAPER_ROBOT, scene)
    index, when = blocked.first_unsafe([0.0, 1.0], [STILL, STILL])
    assert index == 0 and when == 0.0


def test_time_must_not_run_backwards():
    with pytest.raises(ValueError, match="t1"):
        SpaceTime.from_scene(PAPER_ROBOT, SINGLE).check(STILL, STILL, 1.0, 0.5)
