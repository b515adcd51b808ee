"""Inverse kinematics: free solutions at the goal, within the limits, checked with numpy FK."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from contiplan import (
    InputError,
    Obstacle,
    PotentialField,
    Robot,
    Scene,
    disk_centers,
    load_scenario,
    tip,
)
from contiplan.bench.suites import SuiteSpec, generate
from contiplan.planning.ik import IKOptions, _jacobian, _tip, solve_ik, twins
from contiplan.planning.problem import Problem
from tests.conftest import PAPER_ROBOT
from tests.test_cli import invoke, run, write_scenario


def paper(name: str) -> Problem:
    return Problem.from_scenario(load_scenario(name))


def assert_solution(problem: Problem, q: np.ndarray, tolerance: float) -> None:
    """Independently of the compiled kernels: within limits, tip at the goal, free with the
    certified margin (numpy FK and clearance)."""
    robot, scene = problem.robot, problem.scene
    assert q.shape == (robot.dof,)
    assert np.all(q >= robot.lower) and np.all(q <= robot.upper)
    assert np.linalg.norm(tip(robot, q) - problem.goal) <= tolerance
    if scene.obstacles:
        assert scene.clearance(robot, q) > problem.resolution / 2


@pytest.mark.parametrize("name", ["paper-single", "paper-double"])
def test_paper_goals_are_solved_free_and_within_a_tenth_of_the_tolerance(name):
    problem = paper(name)
    for seed in range(5):
        result = solve_ik(problem, np.random.default_rng(seed))
        assert result.success and result.reason == "", result.reason
        assert_solution(problem, result.q, problem.tolerance / 10)
        assert result.tip_error_mm == pytest.approx(
            np.linalg.norm(tip(problem.robot, result.q) - problem.goal), abs=1e-9
        )
        assert result.clearance_mm == pytest.approx(
            problem.scene.clearance(problem.robot, result.q), abs=1e-9
        )
        assert result.clearance_mm >= IKOptions().clearance_goal
        assert result.iterations >= 1 and result.restarts >= 1


def test_it_is_fast_on_the_paper_scenarios():
    problem = paper("paper-double")
    solve_ik(problem, np.random.default_rng(0))  # loads the compiled code
    times = []
    for seed in range(11):
        started = time.perf_counter()
        solve_ik(problem, np.random.default_rng(seed))
        times.append(time.perf_counter() - started)
    assert np.median(times) < 0.02  # measured about 0.1 ms; a shared machine is slower


def test_random_suite_goals_are_solved():
    for scenario in generate(SuiteSpec(), 12, seed=5):
        problem = Problem.from_scenario(scenario)
        result = solve_ik(problem, np.random.default_rng(1))
        assert result.success, (scenario.name, result.reason)
        assert_solution(problem, result.q, problem.tolerance / 10)


def test_same_seed_same_solution_bit_for_bit():
    problem = Problem.from_scenario(generate(SuiteSpec(), 1, seed=7)[0])
    options = IKOptions(solutions=3)
    a = solve_ik(problem, np.random.default_rng(4), options)
    b = solve_ik(problem, np.random.default_rng(4), options)
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.alternatives, b.alternatives)
    assert a.iterations == b.iterations


def test_a_solution_in_collision_is_rejected_for_a_free_one():
    """The descent from the straight start ends at about [0.4, 0, 0.6, 0] on the paper goal;
    an obstacle on that configuration's middle disks forces another solution."""
    base = paper("paper-single")
    first = solve_ik(base, np.random.default_rng(0)).q
    middle = disk_centers(PAPER_ROBOT, first)[4]  # the end of segment 1
    scene = Scene([*base.scene.obstacles, Obstacle(tuple(middle), 10.0)])
    problem = Problem(PAPER_ROBOT, scene, PotentialField(), base.start, base.goal, 0.5)
    assert problem.clearance(first) < 0
    result = solve_ik(problem, np.random.default_rng(0))
    assert result.success, result.reason
    assert_solution(problem, result.q, 0.05)
    assert result.restarts > 1


def test_the_clearance_goal_picks_a_clearer_solution():
    problem = paper("paper-double")
    options = IKOptions(clearance_goal=1e6, restarts=12)  # never met: keep the clearest
    result = solve_ik(problem, np.random.default_rng(2), options)
    assert result.success and result.restarts == 12
    assert all(problem.clearance(q) <= result.clearance_mm for q in result.alternatives)


def test_alternatives_are_distinct_free_solutions():
    problem = paper("paper-double")
    result = solve_ik(problem, np.random.default_rng(3), IKOptions(solutions=4))
    assert result.success and result.alternatives.shape == (3, 4)
    found = np.vstack([result.q, result.alternatives])
    for i, q in enumerate(found):
        assert_solution(problem, q, 0.05)
        for other in found[i + 1 :]:
            assert np.linalg.norm(q - other) > 0.05


def test_joint_limits_hold_with_tight_limits():
    robot = Robot((250.0, 250.0), 5, 30.0, 20.0, angle_min=(0.0, -0.3, 0.0, -0.3),
                  angle_max=(0.8, 0.3, 0.8, 0.3))  # fmt: skip
    goal = tip(robot, [0.7, 0.2, 0.75, -0.25])
    problem = Problem(robot, Scene(), PotentialField(), np.zeros(4), goal, 0.5)
    for seed in range(5):
        result = solve_ik(problem, np.random.default_rng(seed))
        assert result.success, result.reason
        assert_solution(problem, result.q, 0.05)


def test_disk_chain_robots_are_solved():
    robot = Robot((250.0, 250.0), 5, 30.0, 20.0, model="disk-chain", disk_half_spacing=25.0)
    goal = tip(robot, [0.9, 1.0, -0.6, 0.4])
    problem = Problem(robot, Scene(), PotentialField(), np.zeros(4), goal, 0.5)
    result = solve_ik(problem, np.random.default_rng(0))
    assert result.success, result.reason
    assert_solution(problem, result.q, 0.05)


@pytest.mark.parametrize("stage", [False, True])
@pytest.mark.parametrize("chain", [False, True])
def test_compiled_tip_and_jacobian_match_numpy_fk(chain, stage):
    insertion = (-50.0, 100.0) if stage else None
    if chain:
        robot = Robot((200.0,) * 3, 4, 20.0, 15.0, model="disk-chain", disk_half_spacing=25.0,
                      insertion=insertion)  # fmt: skip
    else:
        robot = Robot((250.0, 180.0, 120.0), 6, 20.0, 15.0, insertion=insertion)
    dof = robot.dof
    problem = Problem(robot, Scene(), PotentialField(), np.zeros(dof), [0, 0, 300.0], 0.5)
    k = robot.disks_per_segment if chain else 1  # the tip-only shortcut of solve_ik
    scratch = np.empty((robot.n_segments * k, 3))
    rng = np.random.default_rng(0)
    h = 1e-5
    units = np.linspace(1.0, 2.0, dof)  # the descent's units: q * units is the configuration
    for q in [*rng.uniform(robot.lower, robot.upper, (5, dof)), np.zeros(dof)]:
        u = q / units
        np.testing.assert_allclose(
            _tip(u, units, problem.kernel.model.body.lengths, k, chain, scratch),
            tip(robot, q),
            atol=1e-9,
        )
        jac = _jacobian(u, units, problem.kernel.model.body.lengths, k, chain, scratch)
        steps = np.eye(dof) * h
        numeric = (tip(robot, q + steps) - tip(robot, q - steps)).T / (2 * h) * units
        np.testing.assert_allclose(jac, numeric, atol=1e-4)


def test_twins_have_the_same_shape():
    robot = Robot((250.0, 200.0, 150.0), 5, 20.0, 15.0)
    problem = Problem(robot, Scene(), PotentialField(), np.zeros(6), [0, 0, 300.0], 0.5)
    q = np.array([0.5, 2.0, -0.3, -2.5, 0.8, 0.1])
    found = twins(problem, q)
    assert found.shape == (8, 6)  # every segment can flip with the default limits
    np.testing.assert_array_equal(found[0], q)
    assert len({tuple(np.round(t, 12)) for t in found}) == 8
    for t in found:
        assert np.all(t >= robot.lower) and np.all(t <= robot.upper)
        np.testing.assert_allclose(disk_centers(robot, t), disk_centers(robot, q), atol=1e-9)


def test_unreachable_goals_fail_with_a_reason():
    far = Problem(PAPER_ROBOT, Scene(), PotentialField(), np.zeros(4), [0, 0, 600.0], 0.5)
    result = solve_ik(far, np.random.default_rng(0))
    assert not result.success and "beyond the robot's reach" in result.reason
    # within 500 mm of the base, but out of reach of the +-pi/2 bends
    limited = Problem(PAPER_ROBOT, Scene(), PotentialField(), np.zeros(4), [200, 0, 380.0], 0.5)
    result = solve_ik(limited, np.random.default_rng(0), IKOptions(restarts=10))
    assert not result.success and "came within" in result.reason
    assert result.restarts == 10 and result.tip_error_mm > 1.0


def test_a_goal_inside_an_obstacle_fails_as_collision():
    goal = tip(PAPER_ROBOT, [0.4, 0.0, 0.6, 0.0])
    scene = Scene([Obstacle(tuple(goal + [0, 0, 20.0]), 20.0)])
    problem = Problem(PAPER_ROBOT, scene, PotentialField(), np.zeros(4), goal, 0.5)
    result = solve_ik(problem, np.random.default_rng(0), IKOptions(restarts=8))
    assert not result.success and "collision" in result.reason


def test_the_time_limit_ends_the_search():
    limited = Problem(PAPER_ROBOT, Scene(), PotentialField(), np.zeros(4), [200, 0, 380.0], 0.5)
    result = solve_ik(limited, np.random.default_rng(0), IKOptions(restarts=10**6,
                                                                  time_limit=0.05))  # fmt: skip
    assert not result.success and "time limit" in result.reason
    assert result.restarts < 10**6  # the limit, not the restarts, ended it


@pytest.mark.parametrize(
    ("options", "field"),
    [
        ({"tolerance": 0.0}, "ik.tolerance"),
        ({"restarts": 0}, "ik.restarts"),
        ({"max_iterations": 1.5}, "ik.max_iterations"),
        ({"damping": -1.0}, "ik.damping"),
        ({"clearance_goal": float("nan")}, "ik.clearance_goal"),
        ({"solutions": 0}, "ik.solutions"),
    ],
)
def test_bad_options_name_the_field(options, field):
    with pytest.raises(InputError) as caught:
        IKOptions(**options)
    assert caught.value.field == field


# --------------------------------------------------------------------------------------------
# contiplan ik
# --------------------------------------------------------------------------------------------

IK_KEYS = {"status", "reason", "angles", "tip", "tip_error_mm", "clearance_mm", "iterations",
           "time_s"}  # fmt: skip


def test_ik_command_json():
    done = run("ik", "paper-single", "--seed", "2", "--json")
    assert done.returncode == 0, done.stderr
    record = json.loads(done.stdout)
    assert set(record) >= IK_KEYS
    assert record["status"] == "reached" and record["reason"] == ""
    scenario = load_scenario("paper-single")
    q = np.array(record["angles"])
    np.testing.assert_allclose(record["tip"], tip(scenario.robot, q), atol=1e-9)
    error = np.linalg.norm(np.array(record["tip"]) - scenario.goal.position)
    assert error == pytest.approx(record["tip_error_mm"], abs=1e-9) and error <= 0.05
    assert record["clearance_mm"] == pytest.approx(scenario.scene.clearance(scenario.robot, q))
    assert record["clearance_mm"] > 0 and record["iterations"] >= 1 and record["time_s"] > 0


def test_ik_command_exit_statuses(tmp_path):
    goal = {"position": [0.0, 0.0, 700.0], "tolerance": 0.5}
    unreachable = write_scenario(tmp_path / "far.toml", goal=goal)
    failed = invoke("ik", str(unreachable), "--json")
    assert failed.exit_code == 1
    record = json.loads(failed.output)
    assert record["status"] == "failed" and "reach" in record["reason"]
    bad = invoke("ik", "paper-single", "--tolerance", "-1")
    assert bad.exit_code == 2 and "--tolerance" in bad.output
    assert invoke("ik", "no-such-scenario").exit_code == 2
    text = invoke("ik", "paper-double", "--seed", "1")
    assert text.exit_code == 0 and "REACHED" in text.output
