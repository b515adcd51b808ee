"""BAS-APF (SPEC §6): reaches the paper's goals, deterministic, never a colliding path."""

from __future__ import annotations

import numpy as np
import pytest

from contiplan import InputError, Obstacle, PotentialField, Scene, load_scenario
from contiplan.planning.planners import get_planner
from contiplan.planning.planners.bas_apf import BasApfOptions
from contiplan.planning.problem import Problem, Status
from tests.checks import assert_path_free, assert_reaches
from tests.conftest import PAPER_ROBOT

SEEDS = range(20)


def paper_problem(name: str, tolerance: float | None = None) -> Problem:
    scenario = load_scenario(name)
    problem = Problem.from_scenario(scenario)
    if tolerance is None:
        return problem
    return Problem(problem.robot, problem.scene, problem.field, problem.start, problem.goal,
                   tolerance)  # fmt: skip


def plan(problem: Problem, seed: int, name: str = "bas-apf", **options):
    spec = get_planner(name)
    return spec.plan(problem, spec.make_options(options), np.random.default_rng(seed))


@pytest.mark.parametrize("name", ["paper-single", "paper-double"])
def test_reaches_the_paper_goal_for_every_seed(name):
    problem = paper_problem(name)
    for seed in SEEDS:
        result = plan(problem, seed)
        assert result.status is Status.REACHED, (seed, result.reason)
        assert result.tip_error_mm <= problem.tolerance
        assert_reaches(problem.robot, problem.goal, result.waypoints[-1], problem.tolerance)
        assert_path_free(problem.robot, problem.scene, result.waypoints)
        np.testing.assert_array_equal(result.waypoints[0], problem.start)


def test_a_tighter_tolerance_works_too():
    problem = paper_problem("paper-single", tolerance=0.05)
    for seed in range(5):
        result = plan(problem, seed)
        assert result.reached and result.tip_error_mm <= 0.05


def test_same_seed_same_path_bit_for_bit():
    problem = paper_problem("paper-double")
    a, b = plan(problem, 7), plan(problem, 7)
    np.testing.assert_array_equal(a.waypoints, b.waypoints)
    assert a.iterations == b.iterations
    assert not np.array_equal(a.waypoints, plan(problem, 8).waypoints)


def test_paper_mode_cannot_close_the_last_millimetre():
    """Eq. 18 with a1 = 10 mm shrinks the step by e^-10 at 1 mm: the faithful rule stalls."""
    problem = paper_problem("paper-single")
    result = plan(problem, 0, "bas-apf-paper")
    assert result.status is Status.ITERATION_LIMIT
    assert 0.5 < result.tip_error_mm < 2.0
    assert result.iterations == 2 * BasApfOptions().t_max
    assert_path_free(problem.robot, problem.scene, result.waypoints)


def test_every_accepted_step_is_a_free_motion_not_only_a_free_pose():
    """The straight line to the paper's goal collides; the planner must go around."""
    problem = paper_problem("paper-single")
    assert not problem.motion_is_free(problem.start, [0.4, 0, 0.6, 0])
    result = plan(problem, 3)
    assert len(result.waypoints) > 2
    assert_path_free(problem.robot, problem.scene, result.waypoints)


def enclosed_goal_problem() -> Problem:
    """The goal sits inside a closed shell of spheres: reachable in free space, but no
    collision-free path leads there."""
    goal = np.array([200.0, 0.0, 380.0])
    directions = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1],
                           [1, 1, 1], [1, 1, -1], [1, -1, 1], [1, -1, -1], [-1, 1, 1],
                           [-1, 1, -1], [-1, -1, 1], [-1, -1, -1]], dtype=float)  # fmt: skip
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    # envelopes D + d = 55 mm at 75 mm from the goal: overlapping, 20 mm clear of the goal
    shell = [Obstacle(tuple(goal + 75.0 * d), 25.0) for d in directions]
    scene = Scene(shell)
    return Problem(PAPER_ROBOT, scene, PotentialField(), np.zeros(4), goal, 0.5)


def test_enclosed_goal_ends_in_a_local_minimum_with_a_free_path():
    problem = enclosed_goal_problem()
    assert problem.check() is None  # nothing is wrong up front
    result = plan(problem, 0, max_escapes=3)
    assert result.status is Status.LOCAL_MINIMUM
    assert "local minimum" in result.reason
    assert result.tip_error_mm > problem.tolerance
    assert_path_free(problem.robot, problem.scene, result.waypoints)


def test_budgets_end_the_run_with_a_status():
    problem = enclosed_goal_problem()
    by_iterations = plan(problem, 0, max_iterations=50)
    assert by_iterations.status is Status.ITERATION_LIMIT and by_iterations.iterations == 50
    by_time = plan(problem, 0, time_limit=0.01, max_escapes=10**6, max_iterations=10**7)
    assert by_time.status is Status.TIME_LIMIT
    assert by_time.iterations < 10**7  # the clock, not the iterations, ended it


def test_invalid_start_and_goals_are_detected_up_front():
    robot = PAPER_ROBOT
    blocked = Scene([Obstacle((0.0, 0.0, 250.0), 10.0)])
    start_hit = Problem(robot, blocked, PotentialField(), np.zeros(4), [200, 0, 400], 0.5)
    assert plan(start_hit, 0).status is Status.INVALID_START
    far = Problem(robot, Scene(), PotentialField(), np.zeros(4), [0, 0, 600], 0.5)
    assert plan(far, 0).status is Status.INVALID_GOAL
    inside = Problem(robot, Scene([Obstacle((200, 0, 400), 20)]), PotentialField(),
                     np.zeros(4), [205, 0, 400], 0.5)  # fmt: skip
    result = plan(inside, 0)
    assert result.status is Status.INVALID_GOAL and "envelope" in result.reason


@pytest.mark.parametrize(
    ("options", "field"),
    [
        ({"step0": -1.0}, "planner.step0"),
        ({"mode": "fast"}, "planner.mode"),
        ({"patience": 0}, "planner.patience"),
        ({"posture_weight": -1.0}, "planner.posture_weight"),
        ({"stepsize": 1.0}, "planner.stepsize"),
    ],  # fmt: skip
)
def test_bad_options_name_the_option(options, field):
    with pytest.raises(InputError) as err:
        get_planner("bas-apf").make_options(options)
    assert err.value.field == field


def test_history_records_the_descent():
    result = plan(paper_problem("paper-single"), 0)
    history = result.history
    assert len(history["rho"]) == len(result.waypoints)
    assert history["rho"][-1] == pytest.approx(result.tip_error_mm)
    assert np.all(np.diff(history["iteration"]) >= 0)


def _near_goal_iterations(result) -> int:
    """Iterations spent after the tip first came within 10 mm of the goal."""
    rho, stamps = result.history["rho"], result.history["iteration"]
    return int(result.iterations - stamps[np.argmax(rho < 10.0)])


def test_the_terminal_step_closes_the_last_centimetres_in_a_few_iterations():
    problem = paper_problem("paper-double")
    with_step = [plan(problem, seed) for seed in range(5)]
    without = [plan(problem, seed, terminal_distance=0.0) for seed in range(5)]
    assert all(r.reached for r in with_step + without)
    assert max(_near_goal_iterations(r) for r in with_step) <= 3
    assert min(_near_goal_iterations(r) for r in without) > 10


def _stalling_scenario():
    """The first scenario of cluttered-200 where the beetle stalls (seed 0)."""
    from contiplan.bench.suites import builtin_suite

    for scenario in builtin_suite("cluttered-200")[:60]:
        problem = Problem.from_scenario(scenario)
        if plan(problem, 0, fallback=False).status is Status.LOCAL_MINIMUM:
            return problem
    pytest.fail("no stalling scenario among the first 60")


def test_the_tree_fallback_finishes_where_the_search_stalls():
    problem = _stalling_scenario()
    result = plan(problem, 0)
    assert result.reached and result.extra["fallback"] is True
    assert result.tip_error_mm <= problem.tolerance
    assert_path_free(problem.robot, problem.scene, result.waypoints)
    np.testing.assert_array_equal(result.waypoints[0], problem.start)
