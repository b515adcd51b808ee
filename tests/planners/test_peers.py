"""The traversal APF baseline and the RRT-Connect peer."""

from __future__ import annotations

import numpy as np

from contiplan import load_scenario
from contiplan.planners import PLANNERS, get_planner
from contiplan.problem import Problem, Status
from tests.checks import assert_path_free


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
    from contiplan.pipeline import plan_scenario
    from contiplan.records import plan_record
    from contiplan.scenario import scenario_from_dict, scenario_to_dict

    doc = scenario_to_dict(load_scenario("paper-double"))
    del doc["goal"]["angles"]
    scenario = scenario_from_dict(doc)
    record = plan_record(plan_scenario(scenario, "rrt-connect", 0))
    assert record["status"] == "reached"
    assert record["tip_error_mm"] <= scenario.goal.tolerance
    assert_path_free(scenario.robot, scenario.scene, np.array(record["waypoints"]))
