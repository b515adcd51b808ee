"""Random suites: well-formed, solvable, and BAS-APF's success rate on them (issue 3)."""

from __future__ import annotations

import numpy as np
import pytest

from contiplan import tip
from contiplan.planners import get_planner
from contiplan.problem import Problem
from contiplan.suites import SuiteSpec, generate, read_jsonl, write_jsonl
from tests.checks import assert_path_free, path_min_clearance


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
