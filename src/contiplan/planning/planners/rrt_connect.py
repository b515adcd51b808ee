"""RRT-Connect in configuration space (Kuffner & LaValle 2000): contiplan's own sampling peer,
and the tree search BAS-APF falls back on when it stalls.

Two trees grow towards random samples and towards each other, every edge certified by the
same motion check as BAS-APF's: one from the start (or from a path already
found, each of its waypoints a node), one from goal *configurations*, several roots at once.
The goals are the scenario's ``goal.angles`` hint, or solutions of contiplan's inverse
kinematics with their twins of the same shape (:func:`contiplan.planning.ik.twins`), as the OMPL
peers get theirs. The loop is compiled (numba) and runs in chunks between which the time
limit is checked; the nearest node is found by brute force, which is cheap against a motion
check at these tree sizes.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

from contiplan.kernels.model import model_of, new_work, wire
from contiplan.kernels.motion import motion_check
from contiplan.planning.ik import IKOptions, solve_ik, twins
from contiplan.planning.planners.base import check_options
from contiplan.planning.planners.harness import (
    ITERATION_LIMIT,
    ITERATIONS,
    OWN,
    REACHED,
    RUNNING,
    STATUS,
    TREE_FULL,
    new_state,
    run_compiled,
)
from contiplan.planning.problem import PlanResult, Problem, Status, finish, invalid
from contiplan.planning.trajectory import joint_units

#: RRT-Connect's own slots of the search's state (after the harness's status and
#: iterations): the size of each tree (two slots), the node where the trees met in each (two
#: slots).
_SIZE, _MET = OWN, OWN + 2


class _Trees(NamedTuple):
    """The tree search's parameters as the compiled loop reads them: ``step`` [rad] (see
    :class:`RrtConnectOptions`), ``res`` [mm] the problem's check resolution, ``budget`` the
    sampling rounds; :func:`_trees` builds it."""

    step: float
    res: float
    budget: int


@dataclass(frozen=True)
class RrtConnectOptions:
    """Options of RRT-Connect.

    Attributes:
        step: longest edge [rad] (joint-space Euclidean).
        max_iterations: sampling rounds.
        max_nodes: nodes per tree at most; a full tree ends the run as an iteration limit.
        goal: ``"auto"`` (``goal.angles`` when the scenario has them, else IK), ``"hint"``
            or ``"ik"``.
        ik_solutions: distinct IK solutions sought; each, with its twins, roots the goal
            tree.
        time_limit: wall-time budget [s], IK included.
    """

    step: float = 0.15
    max_iterations: int = 20000
    max_nodes: int = 50000
    goal: str = "auto"
    ik_solutions: int = 2
    time_limit: float = 10.0

    def __post_init__(self) -> None:
        check_options(self, positive=("step", "time_limit"),
                      counts=("max_iterations", "max_nodes", "ik_solutions"),
                      choices={"goal": ("auto", "hint", "ik")})  # fmt: skip


@dataclass(frozen=True)
class Connection:
    """What :func:`connect` found.

    Attributes:
        path: start tree root to goal root [rad], shape (n, 2N), every edge certified; None
            when the trees did not meet.
        iterations: sampling rounds used.
        status: the run's end (REACHED when connected).
        reason: why not, when not.
    """

    path: NDArray[np.float64] | None
    iterations: int
    status: Status
    reason: str


def plan(problem: Problem, options: RrtConnectOptions, rng: np.random.Generator) -> PlanResult:
    """Plan with RRT-Connect from the start to goal configurations (hint or IK)."""
    name = "rrt-connect"
    rejected = problem.check()
    if rejected is not None:
        return invalid(problem, name, *rejected)
    started = time.perf_counter()
    goals, why = goal_configurations(problem, options.goal, options.ik_solutions,
                                     options.time_limit, rng)  # fmt: skip
    if goals is None:
        return finish(problem, name, problem.start[None, :], 0, time.perf_counter() - started,
                      Status.INVALID_GOAL, why)  # fmt: skip
    remaining = max(options.time_limit - (time.perf_counter() - started), 1e-6)
    found = connect(problem, problem.start[None, :], goals, rng, options, remaining)
    seconds = time.perf_counter() - started
    if found.path is None:
        return finish(problem, name, problem.start[None, :], found.iterations, seconds,
                      found.status, found.reason)  # fmt: skip
    return finish(problem, name, found.path, found.iterations, seconds, Status.REACHED, "")


#: IK descents at most when the goal tree's roots are sought (the goal region can be tight).
IK_RESTARTS = 200


def goal_configurations(
    problem: Problem,
    goal: str,
    solutions: int,
    time_limit: float,
    rng: np.random.Generator,
    seeds: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64] | None, str]:
    """(goal configurations (m, 2N) [rad], "") to root a goal tree at, or (None, reason).

    ``goal``: ``"hint"`` the problem's goal configuration; ``"ik"`` IK solutions with their
    twins; ``"auto"`` the hint when there is one, else IK. ``seeds`` (k, 2N) are IK's first
    guesses (default the start).
    """
    hint = problem.goal_configuration
    if goal == "hint" or (goal == "auto" and hint is not None):
        if hint is None:
            return None, "no goal configuration (goal.angles) to plan to"
        if not problem.is_free(hint):
            return None, "the goal configuration is in collision"
        return hint[None, :], ""
    ik_options = IKOptions(solutions=solutions, restarts=IK_RESTARTS, time_limit=time_limit)
    ik = solve_ik(problem, rng, ik_options, seeds=seeds)
    if not ik.success:
        return None, f"inverse kinematics failed: {ik.reason}"
    roots = [twins(problem, q) for q in (ik.q, *ik.alternatives)]
    return np.concatenate(roots), ""


def connect(
    problem: Problem,
    seed_path: NDArray[np.float64],
    goals: NDArray[np.float64],
    rng: np.random.Generator,
    options: RrtConnectOptions,
    time_limit: float,
) -> Connection:
    """Grow a tree from ``seed_path`` (n, 2N) (a certified path: its waypoints are a chain
    of nodes, the first the root) and a tree rooted at every goal (m, 2N) until they meet.

    The path returned runs along the seed path to the node where the trees met, then down
    the goal tree to one of the goals.
    """
    direct = _direct(problem, seed_path, goals)
    if direct is not None:
        return Connection(direct, 0, Status.REACHED, "")
    dof = problem.robot.dof
    cap = max(options.max_nodes, len(seed_path) + 1, len(goals) + 1)
    nodes = (np.empty((cap, dof)), np.empty((cap, dof)))
    parents = (np.full(cap, -1, dtype=np.int64), np.full(cap, -1, dtype=np.int64))
    n_seed = len(seed_path)
    nodes[0][:n_seed] = seed_path
    parents[0][:n_seed] = np.arange(-1, n_seed - 1)
    nodes[1][: len(goals)] = goals
    state = new_state(OWN + 4)
    state[_SIZE], state[_SIZE + 1] = n_seed, len(goals)
    state[_MET], state[_MET + 1] = -1, -1
    # distances with a stage's s in robot lengths, so that a step moves the body alike
    units = joint_units(problem.robot)
    scale = np.ones(dof) if units is None else units
    args = (rng, *nodes, *parents, state, wire(_trees(options, problem)), problem.lower,
            problem.upper, scale, problem.kernel.wired)  # fmt: skip
    run_compiled(_connect_loop, args, state, time_limit)
    iterations, code = int(state[ITERATIONS]), int(state[STATUS])
    if code == REACHED:
        near = _branch(nodes[0], parents[0], int(state[_MET]))
        far = _branch(nodes[1], parents[1], int(state[_MET + 1]))[::-1]
        return Connection(np.concatenate([near, far]), iterations, Status.REACHED, "")
    if code == RUNNING:
        why = f"time limit of {time_limit:.3g} s reached before the trees met"
        return Connection(None, iterations, Status.TIME_LIMIT, why)
    why = ("a tree reached max_nodes" if code == TREE_FULL
           else f"{options.max_iterations} iterations without connecting the trees")  # fmt: skip
    return Connection(None, iterations, Status.ITERATION_LIMIT, why)


def _trees(options: RrtConnectOptions, problem: Problem) -> _Trees:
    """The compiled loop's parameters from the options and the problem."""
    return _Trees(step=float(options.step), res=float(problem.resolution),
                  budget=int(options.max_iterations))  # fmt: skip


def _direct(
    problem: Problem, seed_path: NDArray[np.float64], goals: NDArray[np.float64]
) -> NDArray[np.float64] | None:
    """The seed path's end (or its start) joined straight to a goal, when that motion is
    certified free: the path that a tree would otherwise take iterations to find."""
    for index in dict.fromkeys((len(seed_path) - 1, 0)):
        for goal in goals:
            if problem.motion_is_free(seed_path[index], goal):
                return np.concatenate([seed_path[: index + 1], goal[None, :]])
    return None


def _branch(nodes: NDArray, parents: NDArray, index: int) -> NDArray[np.float64]:
    """Nodes from the root to ``index``."""
    out = []
    while index >= 0:
        out.append(nodes[index])
        index = int(parents[index])
    return np.array(out[::-1])


@numba.njit(cache=True, nogil=True)
def _connect_loop(rng, nodes_a, nodes_b, parents_a, parents_b, state, trees, lower, upper,
                  units, wired, chunk):  # fmt: skip
    """Up to ``chunk`` rounds of RRT-Connect, resuming from ``state`` (its own slots: the two
    trees' sizes, the meeting node in each tree); the trees' nodes and parents, the tree
    search's parameters and the kernel's model as :func:`~contiplan.kernels.model.wire`
    makes them of a :class:`_Trees` and of the model."""
    model = model_of(wired)
    nodes, parents = (nodes_a, nodes_b), (parents_a, parents_b)
    params = _Trees(*trees)
    step, res, budget = params.step, params.res, params.budget
    dof = lower.shape[0]
    work = new_work(model.body.lengths, model.body.k)
    sample = np.empty(dof)
    end = state[ITERATIONS] + chunk
    while state[ITERATIONS] < end:
        if state[ITERATIONS] >= budget:
            state[STATUS] = ITERATION_LIMIT
            return
        state[ITERATIONS] += 1
        grow = state[ITERATIONS] % 2  # alternate: tree 0 (start side) and tree 1 (goals)
        other = 1 - grow
        for j in range(dof):
            sample[j] = lower[j] + (upper[j] - lower[j]) * rng.random()
        new = _extend(nodes[grow], parents[grow], state, _SIZE + grow, sample, step, res, model,
                      work, units)  # fmt: skip
        if new == -2:
            state[STATUS] = TREE_FULL
            return
        if new < 0:
            continue
        met = _reach(nodes[other], parents[other], state, _SIZE + other, nodes[grow][new], step,
                     res, model, work, units)  # fmt: skip
        if met == -2:
            state[STATUS] = TREE_FULL
            return
        if met >= 0:
            state[_MET + grow], state[_MET + other] = new, met
            state[STATUS] = REACHED
            return


@numba.njit(cache=True, nogil=True)
def _nearest(nodes, size, q, units):
    best, index = np.inf, 0
    for i in range(size):
        d = 0.0
        for j in range(q.shape[0]):
            d += ((nodes[i, j] - q[j]) / units[j]) ** 2
        if d < best:
            best, index = d, i
    return index


@numba.njit(cache=True, nogil=True)
def _steer(a, b, step, out, units):
    """``out`` = b, or the point ``step`` [rad] from a towards b (each coordinate in its
    ``units``); True when it is b."""
    length = np.sqrt(np.sum(((b - a) / units) ** 2))
    if length <= step:
        out[:] = b
        return True
    out[:] = a + (b - a) * (step / length)
    return False


@numba.njit(cache=True, nogil=True)
def _add(nodes, parents, state, slot, q, parent):
    """Append q to a tree (size in state[slot]); its index, or -2 when the tree is full."""
    size = state[slot]
    if size >= nodes.shape[0]:
        return -2
    nodes[size] = q
    parents[size] = parent
    state[slot] = size + 1
    return size


@numba.njit(cache=True, nogil=True)
def _extend(nodes, parents, state, slot, target, step, res, model, work, units):
    """One step of a tree towards target: the new node's index, -1 blocked, -2 full."""
    near = _nearest(nodes, state[slot], target, units)
    q = np.empty(target.shape[0])
    _steer(nodes[near], target, step, q, units)
    free, _ = motion_check(nodes[near], q, res, model, work, True)
    if not free:
        return -1
    return _add(nodes, parents, state, slot, q, near)


@numba.njit(cache=True, nogil=True)
def _reach(nodes, parents, state, slot, target, step, res, model, work, units):
    """Grow a tree straight towards target until it gets there (its node's index), is
    blocked (-1) or is full (-2)."""
    index = _nearest(nodes, state[slot], target, units)
    q = np.empty(target.shape[0])
    while True:
        arrived = _steer(nodes[index], target, step, q, units)
        free, _ = motion_check(nodes[index], q, res, model, work, True)
        if not free:
            return -1
        index = _add(nodes, parents, state, slot, q, index)
        if index < 0 or arrived:
            return index
