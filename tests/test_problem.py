"""What planners see (Problem) and the checks a result passes (finish)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from contiplan import InputError, Obstacle, PotentialField, Scene, load_scenario
from contiplan.planning.problem import PlanResult, Problem, Status, finish
from tests.conftest import PAPER_ROBOT

GOAL = np.array([207.96, 0.0, 431.75])
SCENE = Scene([Obstacle((150.0, 0.0, 490.0), 20.0)])


def problem(**kwargs) -> Problem:
    return Problem(PAPER_ROBOT, SCENE, PotentialField(), np.zeros(4), GOAL, **kwargs)


def test_clearances_are_against_d_plus_d_and_free_means_beyond_the_margin():
    q = np.array([0.4, 0.0, 0.6, 0.0])
    plain, safe = problem(), problem(margin=40.0)
    clearance = SCENE.clearance(PAPER_ROBOT, q)
    assert plain.clearance(q) == pytest.approx(clearance, abs=1e-9)
    assert safe.clearance(q) == pytest.approx(clearance, abs=1e-9)  # the margin not subtracted
    assert safe.evaluate(q)[2] == pytest.approx(clearance, abs=1e-9)
    assert plain.is_free(q) and not safe.is_free(q)  # 30.65 mm: free, but not by 40 mm
    straight = np.zeros(4)
    assert safe.is_free(straight)  # clears by 100 mm
    assert plain.motion_is_free(straight, q) is False  # the obstacle is across the line


def test_an_extra_margin_makes_the_motion_check_stricter():
    p = problem()
    a, b = np.array([0.0, 0.0, 0.0, 0.0]), np.array([0.0, 0.0, -0.5, 0.0])
    low = p.motion_clearance(a, b)
    assert p.motion_is_free(a, b)
    assert not p.motion_is_free(a, b, extra_margin=low + 1.0)


def test_outside_the_limits_is_not_free_and_paths_are_checked_edge_by_edge():
    p = problem()
    beyond = np.array([4.0, 0.0, 0.0, 0.0])  # beta_1 past pi/2
    assert not p.is_free(beyond)
    assert not p.path_is_free(np.array([np.zeros(4), beyond]))
    around = np.array([np.zeros(4), [0.0, 0.0, -0.5, 0.0], [0.4, 0.0, 0.6, 0.0]])
    through = np.array([np.zeros(4), [0.4, 0.0, 0.6, 0.0]])
    assert not p.path_is_free(through)
    assert p.path_clearance(through) < 0 < SCENE.clearance(PAPER_ROBOT, through[-1])
    assert p.path_clearance(around) <= min(
        p.motion_clearance(a, b) for a, b in zip(around[:-1], around[1:], strict=True)
    )


def test_findings_list_every_reason_and_check_returns_the_first():
    scene = Scene([Obstacle((0.0, 0.0, 250.0), 10.0), Obstacle((0.0, 0.0, 600.0), 5.0)])
    bad = Problem(PAPER_ROBOT, scene, PotentialField(), np.zeros(4), [0.0, 0.0, 600.0], 0.5)
    found = bad.findings()
    assert [status for status, _ in found] == [Status.INVALID_START, Status.INVALID_GOAL,
                                                Status.INVALID_GOAL]  # fmt: skip
    assert "in collision" in found[0][1] and "beyond the robot's reach" in found[1][1]
    assert "obstacles[1]" in found[2][1]
    assert bad.check() == found[0]
    assert problem().check() is None


def test_from_scenario_takes_the_margin_of_the_table_unless_given():
    scenario = load_scenario("paper-single")
    assert Problem.from_scenario(scenario).margin == 0.0
    assert Problem.from_scenario(scenario, margin=3.0).margin == 3.0
    hinted = Problem.from_scenario(scenario)
    np.testing.assert_array_equal(hinted.goal_configuration, scenario.goal.angles)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [({"tolerance": 0.0}, "tolerance"), ({"resolution": math.nan}, "resolution"),
     ({"margin": -1.0}, "safety.margin"), ({"goal": [1.0, 2.0]}, "goal.position")],
)  # fmt: skip
def test_bad_problems_name_the_field(kwargs, field):
    args = {"robot": PAPER_ROBOT, "scene": SCENE, "field": PotentialField(),
            "start": np.zeros(4), "goal": GOAL} | kwargs  # fmt: skip
    with pytest.raises(InputError) as err:
        Problem(**args)
    assert err.value.field == field


def test_finish_does_not_let_a_planner_claim_what_is_not_so():
    p = problem()
    short = finish(p, "liar", np.array([np.zeros(4)]), 1, 0.0, Status.REACHED, "")
    assert isinstance(short, PlanResult) and short.status is Status.ITERATION_LIMIT
    assert "tolerance" in short.reason
    through = np.array([np.zeros(4), [0.4, 0.0, 0.6, 0.0]])
    with pytest.raises(AssertionError):
        finish(p, "liar", through, 1, 0.0, Status.REACHED, "")


@pytest.mark.parametrize("name", ["paper-double", "shelf", "vessel"])
def test_the_batch_clearance_is_each_configuration_s(name):
    """``Problem.clearances`` (one compiled call; numpy for grid shapes) gives exactly what
    ``Problem.clearance`` gives configuration by configuration."""
    scenario = load_scenario(name)
    problem = Problem.from_scenario(scenario)
    rng = np.random.default_rng(3)
    qs = rng.uniform(problem.lower, problem.upper, size=(25, problem.robot.dof))
    expected = np.array([problem.clearance(q) for q in qs])
    np.testing.assert_array_equal(problem.clearances(qs), expected)
