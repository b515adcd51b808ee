"""Shortcut, quintic smoothing and line tracking (SPEC §7)."""

from __future__ import annotations

import numpy as np
import pytest

from contiplan import load_scenario, tip
from contiplan.pipeline import plan_scenario, track_scenario
from contiplan.planning.problem import Problem
from contiplan.planning.smoothing import shortcut, smooth
from contiplan.planning.trajectory import fit_blend
from tests.checks import assert_path_free


@pytest.fixture(scope="module", params=[("paper-single", 0), ("paper-double", 3)])
def planned(request):
    name, seed = request.param
    return plan_scenario(load_scenario(name), "bas-apf", seed)


def test_shortcut_keeps_the_endpoints_and_stays_free(planned):
    problem, path = planned.problem, planned.result.waypoints
    short = shortcut(problem, path)
    assert len(short) <= len(path)
    np.testing.assert_array_equal(short[0], path[0])
    np.testing.assert_array_equal(short[-1], path[-1])
    assert_path_free(problem.robot, problem.scene, short)


def test_smoothed_trajectory_is_free_ends_at_the_goal_and_rests(planned):
    problem, traj = planned.problem, planned.trajectory
    t = np.linspace(0.0, traj.duration, 4001)
    q = traj.angles(t)
    assert np.min(problem.scene.clearance(problem.robot, q)) > 0
    assert np.all(q >= problem.lower) and np.all(q <= problem.upper)
    np.testing.assert_allclose(q[0], planned.result.waypoints[0], atol=1e-12)
    end_error = np.linalg.norm(tip(problem.robot, q[-1]) - problem.goal)
    assert end_error <= problem.tolerance
    for edge in (0.0, traj.duration):
        np.testing.assert_allclose(traj.velocity(edge), 0.0, atol=1e-9)
        np.testing.assert_allclose(traj.acceleration(edge), 0.0, atol=1e-8)


def test_smoothed_trajectory_is_twice_continuously_differentiable(planned):
    traj = planned.trajectory
    eps = 1e-7 * traj.duration
    for knot in traj.knots[1:-1]:
        for derivative in (traj.angles, traj.velocity, traj.acceleration):
            before, after = derivative(knot - eps), derivative(knot + eps)
            scale = 1.0 + np.abs(derivative(np.linspace(0, traj.duration, 200))).max()
            np.testing.assert_allclose(before, after, atol=1e-4 * scale)


def test_speed_limit_is_respected():
    outcome = plan_scenario(load_scenario("paper-single"), "bas-apf", 0)
    traj = smooth(outcome.problem, outcome.result.waypoints, max_speed=0.05)
    speed = np.abs(traj.velocity(np.linspace(0, traj.duration, 5000))).max()
    assert speed <= 0.05 * 1.01


def test_rest_to_rest_blends_stay_on_the_polyline():
    points = np.array([[0.0, 0.0, 0.0, 0.0], [0.3, 1.0, 0.2, 0.0], [0.5, 1.0, 0.6, -0.5]])
    traj = fit_blend(points, 0.2)
    t = np.linspace(0, traj.duration, 1001)
    q = traj.angles(t)
    for i in range(2):
        inside = (t >= traj.knots[i]) & (t <= traj.knots[i + 1])
        a, b = points[i], points[i + 1]
        s = (q[inside] - a) @ (b - a) / np.dot(b - a, b - a)
        np.testing.assert_allclose(q[inside], a + s[:, None] * (b - a), atol=1e-12)
    np.testing.assert_allclose(traj.velocity(traj.knots), 0.0, atol=1e-12)


def test_a_single_waypoint_gives_a_motion_at_rest():
    problem = Problem.from_scenario(load_scenario("paper-single"))
    traj = smooth(problem, problem.start[None, :])
    np.testing.assert_allclose(traj.angles([0.0, traj.duration]), [problem.start] * 2)


@pytest.mark.parametrize("name", ["paper-single", "paper-double"])
def test_tracking_stays_within_0_2_mm_of_the_reference(name):
    scenario = load_scenario(name)
    outcome = plan_scenario(scenario, "bas-apf", 0)
    tracked = track_scenario(outcome)
    assert tracked.reached, tracked.reason
    tracking = scenario.tracking
    traj = tracked.trajectory
    assert traj.duration == pytest.approx(tracking.steps * tracking.step_time)
    t = np.linspace(0.0, traj.duration, 20 * tracking.steps + 1)
    tips = tip(scenario.robot, traj.angles(t))  # numpy FK, not the planner's kernel
    reference = np.asarray(scenario.goal.position) + np.outer(
        t / tracking.step_time * tracking.step, tracking.direction
    )
    # 20 samples per step here, twice as dense as the tracker's own check
    assert np.linalg.norm(tips - reference, axis=1).max() <= 0.2 + 1e-3
    assert tracked.max_error_mm <= 0.2
    q = traj.angles(t)
    assert np.min(scenario.scene.clearance(scenario.robot, q)) > 0


def test_the_blend_fallback_of_a_certified_path_is_verified(planned, monkeypatch):
    """With no spline allowed, the rest-to-rest blends through the certified waypoints are
    the answer, and they verify: their image is the certified polyline, however close it
    passes an obstacle (no widening for a curve's stray)."""
    import contiplan.planning.smoothing as trajectory

    monkeypatch.setattr(trajectory, "MAX_REFITS", 0)
    problem, path = planned.problem, planned.result.waypoints
    blended = trajectory.smooth(problem, path)
    assert blended.method == "quintic-blend"
    assert trajectory.first_collision(problem, blended) is None
    q = blended.angles(np.linspace(0.0, blended.duration, 4001))
    assert_path_free(problem.robot, problem.scene, q)
