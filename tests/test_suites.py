"""Random suites: well-formed, solvable, and BAS-APF's success rate on them (issue 3)."""

from __future__ import annotations

import numpy as np
import pytest

from contiplan import tip
from contiplan.bench.suites import SuiteSpec, generate, read_jsonl, write_jsonl
from contiplan.io.scenario_files import scenario_to_dict
from contiplan.planning.planners import get_planner
from contiplan.planning.problem import Problem
from tests.checks import assert_path_free, assert_same_data, path_min_clearance


@pytest.fixture(scope="module")
def suite():
    return generate(SuiteSpec(), 100, seed=11)


def test_suite_scenarios_are_well_formed(suite):
    assert len(suite) == 100
    assert {s.robot.n_segments for s in suite} == {2, 3}
    for s in suite:
        assert 1 <= len(s.scene.obstacles) <= 5
        goal_q = np.asarray(s.goal.angles)
        np.testing.assert_allclose(tip(s.robot, goal_q), s.goal.position, atol=1e-9)
        assert s.scene.clearance(s.robot, s.start) >= 3.0
        assert s.scene.clearance(s.robot, goal_q) >= 3.0


def test_suites_are_reproducible_and_round_trip(tmp_path, suite):
    again = generate(SuiteSpec(), 5, seed=11)
    for a, b in zip(again, suite[:5], strict=True):
        assert a.goal.position == b.goal.position and a.scene == b.scene
    path = tmp_path / "suite.jsonl"
    write_jsonl(suite[:5], path)
    back = read_jsonl(path)
    assert [s.goal.position for s in back] == [s.goal.position for s in suite[:5]]


def test_obstacles_get_in_the_way(suite):
    """Most straight start-goal motions collide: the suite is not trivially easy."""
    blocked = sum(
        not Problem.from_scenario(s).motion_is_free(s.start, s.goal.angles) for s in suite
    )
    assert blocked >= 40


def test_bas_apf_succeeds_on_95_percent_and_never_collides(suite):
    spec = get_planner("bas-apf")
    options = spec.make_options()
    reached = 0
    for i, scenario in enumerate(suite):
        problem = Problem.from_scenario(scenario)
        result = spec.plan(problem, options, np.random.default_rng(i))
        assert_path_free(scenario.robot, scenario.scene, result.waypoints)
        assert path_min_clearance(scenario.robot, scenario.scene, result.waypoints) > 0
        if result.reached:
            reached += 1
            assert result.tip_error_mm <= scenario.goal.tolerance
    assert reached >= 95


@pytest.mark.parametrize("name", ["cluttered-200", "long-100"])
def test_shipped_suites_are_what_their_definitions_draw(name):
    """The shipped files are the generator's output for the definition's seed (the first
    scenarios drawn again here, the same within 1e-6 mm: last bits vary by CPU) and are as
    described: segment and obstacle counts, start and goal clear by the margin."""
    from contiplan.bench.suites import BUILTIN_SUITES, builtin_suite, draw_builtin

    shipped = builtin_suite(name)
    spec, count, _ = BUILTIN_SUITES[name]
    assert len(shipped) == count
    for a, b in zip(draw_builtin(name, 2), shipped[:2], strict=True):
        assert_same_data(scenario_to_dict(a), scenario_to_dict(b), atol=1e-6, where=a.name)
    for s in shipped:
        assert s.robot.n_segments in spec.segments
        assert spec.obstacles[0] <= len(s.scene.obstacles) <= spec.obstacles[1]
        assert s.scene.clearance(s.robot, s.start) >= spec.margin
        assert s.scene.clearance(s.robot, np.asarray(s.goal.angles)) >= spec.margin


@pytest.mark.parametrize("planner", ["bas-apf", "rrt-connect"])
def test_no_answer_is_lost_after_planning(planner):
    """Issue 12: every plan the planner reaches on cluttered scenes comes back reached from
    the pipeline (a verified trajectory), and the trajectory is free when sampled densely."""
    from contiplan.bench.suites import builtin_suite
    from contiplan.pipeline import plan_scenario
    from contiplan.planning.dense_check import trajectory_clearance

    reached = 0
    for scenario in builtin_suite("cluttered-200")[:40]:
        outcome = plan_scenario(scenario, planner, 0)
        if outcome.result.reached:
            reached += 1
            assert outcome.reached, scenario.name
            clearance = trajectory_clearance(scenario.robot, scenario.scene, outcome.trajectory)
            assert clearance > 0, scenario.name
    assert reached >= 38
