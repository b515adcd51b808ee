"""pytest-benchmark timings of the hot path and of planning.

Run: ``python -m pytest benchmarks --benchmark-enable`` (not part of the test suite; the
machines are shared and noisy, so no test asserts a time). ``contiplan bench-kernels`` prints
the same figures without pytest.
"""

from __future__ import annotations

import numpy as np
import pytest

from contiplan.bench.kernel_timing import paper_kernel
from contiplan.io.scenario_files import load_scenario
from contiplan.kernels.kernel import Kernel
from contiplan.planning.planners import get_planner
from contiplan.planning.problem import Problem


@pytest.fixture(scope="module")
def kernel():
    robot, scene, field, goal = paper_kernel()
    return robot, scene, field, goal, Kernel.pack(robot, scene, field, goal)


def test_evaluate_one_configuration(benchmark, kernel):
    *_, packed = kernel
    q = np.array([0.4, 0.0, 0.6, 0.0])
    benchmark(packed.evaluate, q)


def test_evaluate_batch_compiled(benchmark, kernel):
    robot, *_, packed = kernel
    qs = np.random.default_rng(0).uniform(robot.lower, robot.upper, (100_000, robot.dof))
    benchmark(packed.evaluate_batch, qs)


def test_evaluate_batch_numpy(benchmark, kernel):
    robot, scene, field, goal, _ = kernel
    qs = np.random.default_rng(0).uniform(robot.lower, robot.upper, (100_000, robot.dof))
    benchmark.pedantic(field.potential, (robot, scene, goal, qs), rounds=3)


@pytest.mark.parametrize("name", ["paper-single", "paper-double"])
def test_plan_paper_scenario(benchmark, name):
    problem = Problem.from_scenario(load_scenario(name))
    spec = get_planner("bas-apf")
    options = spec.make_options()
    seeds = iter(range(10**6))
    spec.plan(problem, options, np.random.default_rng(10**7))  # warm-up
    benchmark(lambda: spec.plan(problem, options, np.random.default_rng(next(seeds))))


# What the unit tests used to time (issue 16): measured here, never asserted.


def test_plan_smooth_and_verify_through_the_pipeline(benchmark):
    from contiplan.pipeline import plan_scenario

    scenario = load_scenario("paper-single")
    seeds = iter(range(10**6))
    plan_scenario(scenario, "bas-apf", 10**7)  # warm-up
    benchmark(lambda: plan_scenario(scenario, "bas-apf", next(seeds)))


def test_inverse_kinematics(benchmark):
    from contiplan.planning.ik import solve_ik

    problem = Problem.from_scenario(load_scenario("paper-double"))
    seeds = iter(range(10**6))
    solve_ik(problem, np.random.default_rng(10**7))
    benchmark(lambda: solve_ik(problem, np.random.default_rng(next(seeds))))


@pytest.mark.parametrize("name", ["ompl-rrtconnect", "ompl-bitstar"])
def test_ompl_peer_on_the_paper_scenario(benchmark, name):
    pytest.importorskip("ompl")
    problem = Problem.from_scenario(load_scenario("paper-single"))
    spec = get_planner(name)
    options = spec.make_options()
    seeds = iter(range(1, 10**6))
    spec.plan(problem, options, np.random.default_rng(10**7))
    benchmark(lambda: spec.plan(problem, options, np.random.default_rng(next(seeds))))
