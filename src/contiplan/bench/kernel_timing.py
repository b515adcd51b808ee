"""Timing of the hot path and of planning: medians of repeated runs, measured in one process.

Used by ``contiplan bench-kernels``. Every figure is a median over repeats after a warm-up
(compilation or cache loading excluded); ratios are only meaningful within one run.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass

import numba
import numpy as np

from contiplan.io.scenario_files import load_scenario
from contiplan.kernels.kernel import Kernel
from contiplan.kernels.potential import evaluate
from contiplan.planning.planners import get_planner
from contiplan.planning.potential import PotentialField
from contiplan.planning.problem import Problem
from contiplan.robot.kinematics import Robot
from contiplan.scene.obstacles import Obstacle, Scene


@dataclass(frozen=True)
class Timing:
    """A measured figure: median seconds per unit over ``repeats`` repeats."""

    name: str
    median_s: float
    unit: str
    repeats: int


def median_time(function: Callable[[], object], repeats: int, inner: int = 1) -> float:
    """Median wall time [s] of ``inner`` calls of function, over repeats, divided by inner."""
    function()  # warm-up: compilation, caches
    samples = []
    for _ in range(repeats):
        started = time.perf_counter()
        for _ in range(inner):
            function()
        samples.append((time.perf_counter() - started) / inner)
    return statistics.median(samples)


@numba.njit(cache=True)
def _evaluate_many(qs, model, work):
    total = 0.0
    for i in range(qs.shape[0]):
        u, rho, clear = evaluate(qs[i], model, model.target, work)
        total += rho + clear
    return total


def paper_kernel() -> tuple[Robot, Scene, PotentialField, np.ndarray]:
    """The issue's kernel case: N = 2, k = 5, the two obstacles of paper-double."""
    scenario = load_scenario("paper-double")
    return scenario.robot, scenario.scene, scenario.field, np.asarray(scenario.goal.position)


def kernel_timings(repeats: int = 15, batch: int = 100_000) -> list[Timing]:
    """FK + clearance + potential of one configuration, and of a batch."""
    robot, scene, field, goal = paper_kernel()
    kernel = Kernel.pack(robot, scene, field, goal)
    rng = np.random.default_rng(0)
    qs = rng.uniform(robot.lower, robot.upper, (batch, robot.dof))
    q = qs[0].copy()
    inside = qs[:10_000]
    return [
        Timing("evaluate, one configuration, called from Python",
               median_time(lambda: kernel.evaluate(q), repeats, 2000), "s/eval", repeats),
        Timing("evaluate, inside compiled code (planner loops)",
               median_time(lambda: _evaluate_many(inside, kernel.model, kernel.work), repeats) /
               len(inside), "s/eval", repeats),
        Timing(f"compiled batch of {batch:,}, {numba.get_num_threads()} threads",
               median_time(lambda: kernel.evaluate_batch(qs), repeats) / batch, "s/eval",
               repeats),
        Timing(f"numpy batch of {batch:,} (FK + clearance + potential)",
               median_time(lambda: (field.potential(robot, scene, goal, qs),
                                    scene.clearance(robot, qs)), max(3, repeats // 5)) / batch,
               "s/eval", max(3, repeats // 5)),
    ]  # fmt: skip


def planning_timing(scenario: str = "paper-single", seeds: int = 50) -> Timing:
    """Median BAS-APF planning time [s] over seeds, in-process, after a warm-up."""
    problem = Problem.from_scenario(load_scenario(scenario))
    spec = get_planner("bas-apf")
    options = spec.make_options()
    spec.plan(problem, options, np.random.default_rng(10**6))  # warm-up
    times = [spec.plan(problem, options, np.random.default_rng(s)).planning_time_s
             for s in range(seeds)]  # fmt: skip
    return Timing(f"BAS-APF planning, {scenario}", statistics.median(times), "s/plan", seeds)


def iteration_time(n_segments: int, k: int, n_obstacles: int, iterations: int = 2000,
                   repeats: int = 5) -> float:  # fmt: skip
    """Median time [s] per BAS-APF iteration for a robot of N segments, k disks per
    segment, among M obstacles kept out of its reach (so every iteration does the full work
    and none ends the run early)."""
    robot = Robot((500.0 / n_segments,) * n_segments, k, 10.0, 5.0)
    rng = np.random.default_rng(n_segments * 1000 + k * 10 + n_obstacles)
    directions = rng.normal(size=(n_obstacles, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    obstacles = [Obstacle(tuple(800.0 * d), 20.0) for d in directions]
    problem = Problem(robot, Scene(obstacles), PotentialField(d_0=60.0), np.zeros(robot.dof),
                      np.array([150.0, 50.0, 400.0]), tolerance=1e-9)  # fmt: skip
    spec = get_planner("bas-apf")
    options = spec.make_options({"max_iterations": iterations, "patience": 10**9})
    spec.plan(problem, options, np.random.default_rng(0))  # warm-up
    runs = [spec.plan(problem, options, np.random.default_rng(s)) for s in range(repeats)]
    return statistics.median(r.planning_time_s / r.iterations for r in runs)


def scaling_table(segments=(2, 4, 8), disks=(5, 10, 20), obstacles=(1, 10, 100)) -> list[dict]:
    """Time per iteration over the grid N x k x M (paper's Remark 3: O(k M N))."""
    rows = []
    for n in segments:
        for k in disks:
            for m in obstacles:
                seconds = iteration_time(n, k, m)
                rows.append({"segments": n, "disks_per_segment": k, "obstacles": m,
                             "time_per_iteration_s": seconds,
                             "per_disk_obstacle_s": seconds / (n * k * m)})  # fmt: skip
    return rows


def fit_scaling(rows: list[dict]) -> dict[str, float]:
    """Fits of time per iteration t against the work w = N k M of the paper's Remark 3.

    Returns ``intercept_s`` and ``slope_s`` of the least-squares line ``t = a + b w``, its
    coefficient of determination ``r2``, and ``exponent``: the slope of log t against
    log w over the upper half of w, where the fixed cost per iteration no longer dominates
    (1 means linear).
    """
    work = np.array([r["segments"] * r["disks_per_segment"] * r["obstacles"] for r in rows],
                    dtype=float)  # fmt: skip
    seconds = np.array([r["time_per_iteration_s"] for r in rows])
    slope, intercept = np.polyfit(work, seconds, 1)
    predicted = intercept + slope * work
    r2 = 1.0 - np.sum((seconds - predicted) ** 2) / np.sum((seconds - seconds.mean()) ** 2)
    upper = work >= np.median(work)
    exponent = np.polyfit(np.log(work[upper]), np.log(seconds[upper]), 1)[0]
    return {"intercept_s": float(intercept), "slope_s": float(slope), "r2": float(r2),
            "exponent": float(exponent)}  # fmt: skip
