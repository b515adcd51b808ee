"""The traversal APF baseline and the RRT-Connect peer."""

from __future__ import annotations

import numpy as np

from contiplan import load_scenario
from contiplan.planning.planners import PLANNERS, get_planner
from contiplan.planning.problem import Problem, Status
from tests.checks import assert_path_free
from tests.conftest import caged_start_problem


def run(name: str, scenario: str, seed: int = 0, **options):
    problem = Problem.from_scenario(load_scenario(scenario))
    spec = get_planner(name)
    return problem, spec.plan(problem, spec.make_options(options), np.random.default_rng(seed))


def test_traversal_is_deterministic_and_free():
    problem, a = run("apf-traverse", "paper-single", 0)
    _, b = run("apf-traverse", "paper-single", 99)
    np.testing.assert_array_equal(a.waypoints, b.waypoints)
    assert_path_free(problem.robot, problem.scene, a.waypoints)
    moves = np.diff(a.waypoints, axis=0)
    # each move changes exactly one coordinate
    assert np.all(np.count_nonzero(np.abs(moves) > 0, axis=1) == 1)


def test_traversal_stops_at_a_lattice_minimum_on_the_paper_scenario():
    _, result = run("apf-traverse", "paper-single")
    assert result.status is Status.LOCAL_MINIMUM
    assert result.tip_error_mm > 10


def test_rrt_connect_reaches_the_goal_configuration():
    problem, result = run("rrt-connect", "paper-double", 4)
    assert result.reached
    np.testing.assert_array_equal(result.waypoints[-1], problem.goal_configuration)
    assert_path_free(problem.robot, problem.scene, result.waypoints)


def test_every_planner_is_listed():
    assert {"bas-apf", "bas-apf-paper", "apf-traverse", "rrt-connect"} <= set(PLANNERS)


def test_rrt_connect_takes_its_goal_from_ik_when_the_scenario_gives_a_position_only():
    """Issue 12: a scenario with no goal.angles is solved (goal configurations from IK)."""
    from contiplan import load_scenario
    from contiplan.io.records import plan_record
    from contiplan.io.scenario_files import scenario_from_dict, scenario_to_dict
    from contiplan.pipeline import plan_scenario

    doc = scenario_to_dict(load_scenario("paper-double"))
    del doc["goal"]["angles"]
    scenario = scenario_from_dict(doc)
    record = plan_record(plan_scenario(scenario, "rrt-connect", 0))
    assert record["status"] == "reached"
    assert record["tip_error_mm"] <= scenario.goal.tolerance
    assert_path_free(scenario.robot, scenario.scene, np.array(record["waypoints"]))


def _run_on(problem, name: str, **options):
    spec = get_planner(name)
    return spec.plan(problem, spec.make_options(options), np.random.default_rng(0))


def test_rrt_connect_budgets_end_the_run_with_a_status():
    """Issue 16: the iteration, node and time budgets of rrt-connect each end a search that
    cannot succeed (start and goal in different components of the free space)."""
    problem = caged_start_problem()
    by_iterations = _run_on(problem, "rrt-connect", max_iterations=200, goal="hint")
    assert by_iterations.status is Status.ITERATION_LIMIT
    assert by_iterations.iterations == 200 and "200 iterations" in by_iterations.reason
    by_nodes = _run_on(problem, "rrt-connect", max_nodes=50, goal="hint")
    assert by_nodes.status is Status.ITERATION_LIMIT and "max_nodes" in by_nodes.reason
    by_time = _run_on(problem, "rrt-connect", time_limit=0.05, max_iterations=10**7, goal="hint")
    assert by_time.status is Status.TIME_LIMIT and by_time.iterations < 10**7
    for result in (by_iterations, by_nodes, by_time):
        np.testing.assert_array_equal(result.waypoints, problem.start[None, :])


def test_apf_traverse_budgets_end_the_run_with_a_status():
    problem = Problem.from_scenario(load_scenario("paper-double"))
    by_iterations = _run_on(problem, "apf-traverse", max_iterations=3)
    assert by_iterations.status is Status.ITERATION_LIMIT and by_iterations.iterations == 3
    assert "3 iterations" in by_iterations.reason
    assert_path_free(problem.robot, problem.scene, by_iterations.waypoints)
    by_time = _run_on(problem, "apf-traverse", time_limit=1e-6, max_iterations=10**6)
    assert by_time.status is Status.TIME_LIMIT and "time limit" in by_time.reason
    assert by_time.iterations < 10**6
