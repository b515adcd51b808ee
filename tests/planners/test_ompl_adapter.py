"""OMPL's planners as peers: certified paths to an IK goal, approximate never "reached"."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from contiplan import (
    InputError,
    Obstacle,
    PotentialField,
    Scene,
    load_scenario,
)
from contiplan.bench.suites import SuiteSpec, generate
from contiplan.planning.planners import PLANNERS, get_planner
from contiplan.planning.planners.ompl_adapter import MISSING, OPTIONS, Checks
from contiplan.planning.problem import Problem, Status
from tests.checks import assert_path_free, assert_reaches
from tests.conftest import PAPER_ROBOT, caged_start_problem

OMPL_PLANNERS = [options.name for options in OPTIONS]


@pytest.fixture(scope="module")
def ompl():
    return pytest.importorskip("ompl")


def plan(problem: Problem, name: str, seed: int = 0, **options):
    spec = get_planner(name)
    return spec.plan(problem, spec.make_options(options), np.random.default_rng(seed))


def assert_reached(problem: Problem, result) -> None:
    """Reached, and checked independently: numpy FK, dense sampling of every edge, the goal
    configuration a tenth of the tolerance from the goal (IK's default)."""
    assert result.status is Status.REACHED, result.reason
    assert result.extra["ompl_status"] == "Exact solution"
    np.testing.assert_array_equal(result.waypoints[0], problem.start)
    assert_reaches(problem.robot, problem.goal, result.waypoints[-1], problem.tolerance / 10)
    assert_path_free(problem.robot, problem.scene, result.waypoints)
    assert 0 < result.extra["ik_time_s"] <= result.planning_time_s


def test_the_peers_are_registered_and_configurable_without_ompl():
    assert set(OMPL_PLANNERS) >= {"ompl-rrtconnect", "ompl-rrtstar", "ompl-bitstar"}
    assert set(OMPL_PLANNERS) <= set(PLANNERS)
    for name in OMPL_PLANNERS:
        options = get_planner(name).make_options({"time_limit": "2.5", "simplify": "false"})
        assert options.time_limit == 2.5 and options.simplify is False


def test_a_missing_ompl_is_bad_input_naming_the_planner(monkeypatch):
    monkeypatch.setitem(sys.modules, "ompl", None)  # import ompl now raises ImportError
    problem = Problem.from_scenario(load_scenario("paper-single"))
    with pytest.raises(InputError) as caught:
        plan(problem, "ompl-rrtconnect")
    assert caught.value.field == "planner" and caught.value.value == "ompl-rrtconnect"
    assert caught.value.problem == MISSING
    assert "pip install 'contiplan[baselines]'" in str(caught.value)


@pytest.mark.parametrize("name", OMPL_PLANNERS)
@pytest.mark.parametrize("scenario", ["paper-single", "paper-double"])
def test_every_peer_reaches_the_paper_goals(ompl, name, scenario):
    problem = Problem.from_scenario(load_scenario(scenario))
    for seed in range(3):
        result = plan(problem, name, seed)
        assert_reached(problem, result)


def test_rrt_connect_solves_random_suite_scenarios(ompl):
    for scenario in generate(SuiteSpec(), 8, seed=3):
        problem = Problem.from_scenario(scenario)
        assert_reached(problem, plan(problem, "ompl-rrtconnect"))


def test_the_certified_check_is_the_problems(ompl):
    """The fast callbacks agree with Problem.is_free and Problem.motion_is_free."""
    problem = Problem.from_scenario(load_scenario("paper-double"))
    checks = Checks(problem)
    rng = np.random.default_rng(0)
    samples = rng.uniform(problem.lower - 0.1, problem.upper + 0.1, (300, 4))
    for q in samples:
        assert checks.state_is_free(q.tolist()) is problem.is_free(q)
    near = samples[:150] * 0.2  # short motions near the straight robot, some of them free
    for a, b in zip(near[:-1], near[1:], strict=True):
        assert checks.motion_is_free(a.tolist(), b.tolist()) is problem.motion_is_free(a, b)
    assert checks.states == 300 and checks.motions == 149


@pytest.mark.parametrize("name", ["ompl-rrtconnect", "ompl-kpiece", "ompl-rrtstar"])
def test_approximate_solutions_are_not_reached(ompl, name):
    problem = caged_start_problem()
    assert problem.check() is None and problem.is_free(problem.goal_configuration)
    result = plan(problem, name, time_limit=0.3)
    assert result.status is Status.TIME_LIMIT and not result.reached
    assert "without an exact solution" in result.reason
    assert result.extra["ompl_status"] != "Exact solution"
    assert result.tip_error_mm > problem.tolerance
    # the partial path, when there is one, is still certified free
    np.testing.assert_array_equal(result.waypoints[0], problem.start)
    assert_path_free(problem.robot, problem.scene, result.waypoints)


@pytest.mark.parametrize("name", ["ompl-rrtconnect", "ompl-kpiece"])
def test_the_iteration_budget_ends_a_search(ompl, name):
    problem = caged_start_problem()
    result = plan(problem, name, time_limit=20.0, max_iterations=300)
    assert result.status is Status.ITERATION_LIMIT and not result.reached
    assert "300 motion checks" in result.reason
    # checked between the planner's iterations: a few checks past the budget at most
    assert 300 <= result.iterations < 1000
    assert_path_free(problem.robot, problem.scene, result.waypoints)


def test_an_ik_failure_is_an_invalid_goal(ompl):
    # within 500 mm of the base, but out of reach of the +-pi/2 bends
    problem = Problem(PAPER_ROBOT, Scene(), PotentialField(), np.zeros(4), [200, 0, 380.0], 0.5)
    result = plan(problem, "ompl-rrtconnect", ik_restarts=5)
    assert result.status is Status.INVALID_GOAL
    assert result.reason.startswith("inverse kinematics failed")
    assert result.waypoints.shape == (1, 4) and result.planning_time_s > 0


def test_problems_rejected_up_front(ompl):
    blocked = Scene([Obstacle((0.0, 0.0, 250.0), 10.0)])
    start_hit = Problem(PAPER_ROBOT, blocked, PotentialField(), np.zeros(4), [200, 0, 400], 0.5)
    assert plan(start_hit, "ompl-rrtconnect").status is Status.INVALID_START
    no_hint = Problem.from_scenario(generate(SuiteSpec(), 1, seed=3)[0])
    no_hint = Problem(no_hint.robot, no_hint.scene, no_hint.field, no_hint.start, no_hint.goal)
    result = plan(no_hint, "ompl-rrtconnect", goal="hint")
    assert result.status is Status.INVALID_GOAL and "goal.angles" in result.reason


def test_the_hint_goal_is_used_when_asked(ompl):
    problem = Problem.from_scenario(load_scenario("paper-double"))
    result = plan(problem, "ompl-rrtconnect", goal="hint", twins=False)
    assert result.reached and "ik_time_s" not in result.extra
    np.testing.assert_array_equal(result.waypoints[0], problem.start)
    np.testing.assert_array_equal(result.waypoints[-1], problem.goal_configuration)
    assert_path_free(problem.robot, problem.scene, result.waypoints)


def test_the_optimizing_planners_stop_at_the_first_solution_unless_told(ompl):
    problem = Problem.from_scenario(load_scenario("paper-single"))
    first = plan(problem, "ompl-bitstar", 1)
    assert_reached(problem, first)
    optimized = plan(problem, "ompl-bitstar", 1, optimize_time=0.3)
    assert_reached(problem, optimized)
    assert optimized.extra["solve_time_s"] >= 0.3


def test_unsimplified_paths_are_certified_too(ompl):
    problem = Problem.from_scenario(load_scenario("paper-single"))
    result = plan(problem, "ompl-rrtconnect", 2, simplify=False)
    assert_reached(problem, result)
    assert "simplify_time_s" not in result.extra


@pytest.mark.parametrize(
    ("name", "options", "field"),
    [
        ("ompl-rrtconnect", {"range": -1.0}, "planner.range"),
        ("ompl-rrtconnect", {"goal": "somewhere"}, "planner.goal"),
        ("ompl-rrtconnect", {"time_limit": 0}, "planner.time_limit"),
        ("ompl-rrtconnect", {"ik_tolerance": -0.1}, "planner.ik_tolerance"),
        ("ompl-rrtstar", {"goal_bias": 2.0}, "planner.goal_bias"),
        ("ompl-bitstar", {"samples_per_batch": 0}, "planner.samples_per_batch"),
        ("ompl-kpiece", {"border_fraction": 0.0}, "planner.border_fraction"),
        ("ompl-kpiece", {"stepsize": 1.0}, "planner.stepsize"),
    ],
)
def test_bad_options_name_the_field(name, options, field):
    with pytest.raises(InputError) as caught:
        get_planner(name).make_options(options)
    assert caught.value.field == field


RUNS = """
import json, numpy as np
from contiplan import load_scenario
from contiplan.planning.planners import get_planner
from contiplan.planning.problem import Problem
problem = Problem.from_scenario(load_scenario("paper-double"))
spec = get_planner("ompl-rrtconnect")
paths = [spec.plan(problem, spec.make_options(), np.random.default_rng(seed)).waypoints.tolist()
         for seed in (5, 6)]
print(json.dumps(paths))
"""


def test_runs_are_reproducible_per_process(ompl):
    """OMPL's seed is process-wide: the same runs in the same order in a fresh process give
    the same paths."""
    code = textwrap.dedent(RUNS)
    outputs = [
        subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
        ).stdout  # fmt: skip
        for _ in range(2)
    ]
    assert json.loads(outputs[0]) == json.loads(outputs[1])


def test_plan_json_stays_clean_with_ompl(ompl):
    done = subprocess.run(
        [sys.executable, "-m", "contiplan", "plan", "paper-double", "--planner",
         "ompl-rrtconnect", "--json"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    record = json.loads(done.stdout)  # one JSON object: nothing else on stdout
    assert record["status"] == "reached" and record["planner"] == "ompl-rrtconnect"
    scenario = load_scenario("paper-double")
    assert_path_free(scenario.robot, scenario.scene, np.array(record["waypoints"]))
