"""RRT-Connect in configuration space (Kuffner & LaValle 2000): contiplan's own sampling peer.

Two trees, from the start and from a goal *configuration*, grow towards random samples and
towards each other, every edge certified by the same motion check as BAS-APF's (SPEC §4). It
needs the goal as a configuration: the scenario's ``goal.angles`` hint. It is used to show
that generated scenarios are solvable, independently of the potential-field planners, and
as a baseline.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from contiplan.planners.base import check_options
from contiplan.problem import PlanResult, Problem, Status, finish, invalid


@dataclass(frozen=True)
class RrtConnectOptions:
    """Options of RRT-Connect.

    Attributes:
        step: longest edge [rad] (joint-space Euclidean).
        max_iterations: sampling rounds.
        time_limit: wall-time budget [s].
    """

    step: float = 0.15
    max_iterations: int = 20000
    time_limit: float = 10.0

    def __post_init__(self) -> None:
        check_options(self, positive=("step", "time_limit"), counts=("max_iterations",))


class _Tree:
    def __init__(self, root: NDArray[np.float64]) -> None:
        self.nodes = np.empty((256, root.size))
        self.parent = np.empty(256, dtype=np.int64)
        self.nodes[0] = root
        self.parent[0] = -1
        self.size = 1

    def nearest(self, q: NDArray[np.float64]) -> int:
        return int(np.argmin(np.sum((self.nodes[: self.size] - q) ** 2, axis=1)))

    def add(self, q: NDArray[np.float64], parent: int) -> int:
        if self.size == len(self.nodes):  # grow by doubling
            self.nodes = np.concatenate([self.nodes, np.empty_like(self.nodes)])
            self.parent = np.concatenate([self.parent, np.empty_like(self.parent)])
        self.nodes[self.size] = q
        self.parent[self.size] = parent
        self.size += 1
        return self.size - 1

    def branch(self, index: int) -> NDArray[np.float64]:
        """Nodes from the root to ``index``."""
        out = []
        while index >= 0:
            out.append(self.nodes[index])
            index = int(self.parent[index])
        return np.array(out[::-1])


def plan(problem: Problem, options: RrtConnectOptions, rng: np.random.Generator) -> PlanResult:
    """Plan with RRT-Connect to ``problem.goal_configuration``."""
    name = "rrt-connect"
    rejected = problem.check()
    if rejected is None and problem.goal_configuration is None:
        rejected = (Status.INVALID_GOAL, "rrt-connect needs a goal configuration (goal.angles)")
    if rejected is None and not problem.is_free(problem.goal_configuration):
        rejected = (Status.INVALID_GOAL, "the goal configuration is in collision")
    if rejected is not None:
        return invalid(problem, name, *rejected)
    # load (or compile) the motion check first, so the clock times planning alone
    problem.kernel.motion_check(problem.start, problem.start, problem.resolution)
    started = time.perf_counter()
    trees = (_Tree(problem.start), _Tree(problem.goal_configuration))
    lo, hi = problem.lower, problem.upper
    for iteration in range(1, options.max_iterations + 1):
        if time.perf_counter() - started > options.time_limit:
            return _fail(problem, name, iteration, started, Status.TIME_LIMIT,
                         f"time limit of {options.time_limit} s reached")  # fmt: skip
        grow, other = trees if iteration % 2 else trees[::-1]
        sample = rng.uniform(lo, hi)
        new = _extend(problem, grow, sample, options.step)
        if new is None:
            continue
        joint = _connect(problem, other, grow.nodes[new], options.step)
        if joint is not None:
            path = np.concatenate([grow.branch(new), other.branch(joint)[::-1]])
            if grow is trees[1]:
                path = path[::-1]
            seconds = time.perf_counter() - started
            return finish(problem, name, path, iteration, seconds, Status.REACHED, "")
    return _fail(problem, name, options.max_iterations, started, Status.ITERATION_LIMIT,
                 f"{options.max_iterations} iterations without connecting the trees")  # fmt: skip


def _steer(a: NDArray, b: NDArray, step: float) -> NDArray:
    gap = b - a
    length = float(np.linalg.norm(gap))
    return b.copy() if length <= step else a + gap * (step / length)


def _extend(problem: Problem, tree: _Tree, target: NDArray, step: float) -> int | None:
    near = tree.nearest(target)
    q = _steer(tree.nodes[near], target, step)
    if not problem.motion_is_free(tree.nodes[near], q):
        return None
    return tree.add(q, near)


def _connect(problem: Problem, tree: _Tree, target: NDArray, step: float) -> int | None:
    """Grow ``tree`` straight towards ``target`` until it gets there (its index) or is
    blocked (None)."""
    index = tree.nearest(target)
    while True:
        q = _steer(tree.nodes[index], target, step)
        if not problem.motion_is_free(tree.nodes[index], q):
            return None
        index = tree.add(q, index)
        if np.array_equal(q, target):
            return index


def _fail(problem: Problem, name: str, iterations: int, started: float, status: Status,
          reason: str) -> PlanResult:  # fmt: skip
    seconds = time.perf_counter() - started
    return finish(problem, name, problem.start[None, :], iterations, seconds, status, reason)
