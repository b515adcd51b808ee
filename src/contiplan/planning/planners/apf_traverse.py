"""APF by traversal: the deterministic baseline of the paper's Fig. 6.

Each iteration evaluates the potential at the 4N neighbours ``q +- step e_j`` of the current
configuration and moves to the lowest one that is free (the straight motion certified by
:mod:`contiplan.kernels.motion`). At a local minimum of that lattice the step is halved, up to
``refinements`` times, so the walk can settle within the tolerance; when no refinement helps the run
ends as a local minimum. No randomness: the generator is accepted for the common interface only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np

from contiplan.kernels.model import model_of, new_work, wire
from contiplan.kernels.motion import motion_check
from contiplan.kernels.potential import evaluate
from contiplan.planning.planners.base import check_options
from contiplan.planning.planners.harness import (
    ITERATION_LIMIT,
    ITERATIONS,
    LOCAL_MINIMUM,
    OWN,
    REACHED,
    RUNNING,
    STATUS,
    new_state,
    run_compiled,
)
from contiplan.planning.problem import PlanResult, Problem, Status, finish, invalid

#: The traversal's own slots of the search's state (after the harness's status and
#: iterations): waypoints so far, step halvings.
_N, _HALVED = OWN, OWN + 1


class _Walk(NamedTuple):
    """The traversal's parameters as the compiled loop reads them (see
    :class:`TraverseOptions`; ``tol`` [mm] and ``res`` [mm] are the problem's goal tolerance
    and check resolution); :func:`_walk` builds it."""

    step: float
    refinements: int
    budget: int
    tol: float
    res: float


@dataclass(frozen=True)
class TraverseOptions:
    """Options of APF by traversal.

    Attributes:
        step: joint step ``Delta`` [rad] to each neighbour.
        refinements: times the step is halved at a lattice minimum before giving up.
        max_iterations: iteration budget.
        time_limit: wall-time budget [s].
    """

    step: float = 0.01
    refinements: int = 6
    max_iterations: int = 20000
    time_limit: float = 10.0

    def __post_init__(self) -> None:
        check_options(
            self,
            positive=("step", "time_limit"),
            counts=("max_iterations",),
            non_negative=("refinements",),
        )


def plan(problem: Problem, options: TraverseOptions, rng: np.random.Generator) -> PlanResult:
    """Plan by coordinate traversal of the potential field."""
    del rng  # deterministic
    name = "apf-traverse"
    rejected = problem.check()
    if rejected is not None:
        return invalid(problem, name, *rejected)
    capacity = options.max_iterations + 1
    path = np.empty((capacity, problem.robot.dof))
    values = np.empty((capacity, 2))
    stamps = np.empty(capacity, dtype=np.int64)
    path[0] = problem.start
    values[0] = problem.evaluate(problem.start)[:2]
    stamps[0] = 0
    state = new_state(OWN + 2)
    state[_N] = 1
    args = (path, values, stamps, state, wire(_walk(options, problem)), problem.lower,
            problem.upper, problem.kernel.wired)  # fmt: skip
    elapsed = run_compiled(_traverse_loop, args, state, options.time_limit)
    n = int(state[_N])
    rho = float(values[n - 1, 1])
    status, reason = {
        REACHED: (Status.REACHED, ""),
        LOCAL_MINIMUM: (
            Status.LOCAL_MINIMUM,
            f"trapped in a local minimum of the lattice {rho:.3f} mm from the goal",
        ),
        ITERATION_LIMIT: (
            Status.ITERATION_LIMIT,
            f"{options.max_iterations} iterations used; tip {rho:.3f} mm away",
        ),
        RUNNING: (
            Status.TIME_LIMIT,
            f"time limit of {options.time_limit} s reached; tip {rho:.3f} mm away",
        ),
    }[int(state[STATUS])]
    history = {
        "iteration": stamps[:n].astype(float),
        "potential": values[:n, 0].copy(),
        "rho": values[:n, 1].copy(),
    }
    return finish(problem, name, path[:n].copy(), int(state[ITERATIONS]), elapsed, status, reason,
                  history)  # fmt: skip


def _walk(options: TraverseOptions, problem: Problem) -> _Walk:
    """The compiled loop's parameters from the options and the problem."""
    return _Walk(step=float(options.step), refinements=int(options.refinements),
                 budget=int(options.max_iterations), tol=float(problem.tolerance),
                 res=float(problem.resolution))  # fmt: skip


@numba.njit(cache=True, nogil=True)
def _traverse_loop(path, values, stamps, state, walk, lower, upper, wired, chunk):
    """Run up to ``chunk`` traversal iterations, resuming from ``state`` (see plan); the
    traversal's parameters and the kernel's model as
    :func:`~contiplan.kernels.model.wire` makes them of a :class:`_Walk` and of the model."""
    model = model_of(wired)
    params = _Walk(*walk)
    step0, refinements, budget = params.step, params.refinements, params.budget
    tol, res = params.tol, params.res
    target = model.target
    dof = lower.shape[0]
    work = new_work(model.body.lengths, model.body.k)
    n, t, halved = state[_N], state[ITERATIONS], state[_HALVED]
    q = path[n - 1].copy()
    u, rho = values[n - 1, 0], values[n - 1, 1]
    trial = np.empty(dof)
    best_q = np.empty(dof)
    end = t + chunk
    while t < end:
        if rho <= tol:
            state[STATUS] = REACHED
            break
        if t >= budget:
            state[STATUS] = ITERATION_LIMIT
            break
        t += 1
        step = step0 * 0.5**halved
        best_u, best_rho = u, rho
        for j in range(dof):
            for sign in (1.0, -1.0):
                trial[:] = q
                trial[j] = min(max(q[j] + sign * step, lower[j]), upper[j])
                u_new, rho_new, clear = evaluate(trial, model, target, work)
                if clear > 0.0 and u_new < best_u:
                    free, _ = motion_check(q, trial, res, model, work, True)
                    if free:
                        best_u, best_rho = u_new, rho_new
                        best_q[:] = trial
        if best_u < u:
            q[:] = best_q
            u, rho = best_u, best_rho
            path[n] = q
            values[n, 0], values[n, 1] = u, rho
            stamps[n] = t
            n += 1
        elif halved < refinements:
            halved += 1
        else:
            state[STATUS] = LOCAL_MINIMUM
            break
    state[_N], state[ITERATIONS], state[_HALVED] = n, t, halved
