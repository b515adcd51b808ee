"""BAS-APF: beetle-antennae search over the artificial potential field (SPEC §6, Algorithm 1).

Each iteration draws an isotropic unit direction ``b`` in the 2N-dimensional configuration
space, smells the potential at the two antennae ``q +- lambda b`` (eq. 13-14; an antenna in
collision is replaced by ``q``, eq. 15), moves ``delta`` towards the better one (eq. 16) and
keeps the move only if it lowers the potential (eq. 17) and the straight motion to it is
certified collision-free (SPEC §4). Only forward kinematics is used.

Two modes:

``paper``
    Eq. 18 as printed, ``lambda = lambda_0 exp(-a1 / rho)``, and the paper's trap rule: if the
    goal is not reached at ``t_max`` go back one step and search on up to ``2 t_max``. With
    ``a1 = 10 mm`` the step shrinks by ``e^-10`` at 1 mm, so it stalls short of the goal.
``default``
    The step decays linearly near the goal instead, ``lambda = lambda_0 (1 - exp(-rho/a1))``
    (about ``lambda_0 rho / a1`` close in), so it closes the last millimetre geometrically;
    a rejected move is retried at half the length (``halvings`` times); and a stall (no
    progress in ``patience`` iterations) starts an escape: back to the best point found so
    far, then a random walk of collision-free steps, then descent again.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Literal

import numba
import numpy as np

from contiplan.kernels import clearance_of, disk_centers_into, evaluate, motion_check
from contiplan.planners.base import check_options
from contiplan.problem import PlanResult, Problem, Status, finish, invalid

#: Iterations run by the compiled loop between two checks of the time limit.
CHUNK = 512

_RUNNING, _REACHED, _LOCAL_MINIMUM, _ITERATIONS = 0, 1, 2, 3


@dataclass(frozen=True)
class BasApfOptions:
    """Options of BAS-APF.

    Attributes:
        mode: ``"default"`` (reaches the goal) or ``"paper"`` (Algorithm 1 as printed).
        step0: ``lambda_0`` [rad], the antenna length far from the goal (eq. 18).
        a1: decay distance [mm] of the step size (eq. 18; the paper's 10 mm).
        a2: ``delta = a2 lambda`` (eq. 19; the paper's 1).
        t_max: the paper's ``t_max``; paper mode stops at ``2 t_max`` iterations.
        max_iterations: iteration budget of the default mode.
        halvings: default mode: times a rejected move is retried at half its length.
        patience: default mode: iterations without progress before an escape.
        escape_steps: default mode: random collision-free steps per escape.
        escape_step: default mode: length [rad] of an escape step.
        max_escapes: default mode: escapes before the run ends as a local minimum.
        time_limit: wall-time budget [s].
    """

    mode: Literal["default", "paper"] = "default"
    step0: float = 0.2
    a1: float = 10.0
    a2: float = 1.0
    t_max: int = 2000
    max_iterations: int = 20000
    halvings: int = 3
    patience: int = 200
    escape_steps: int = 20
    escape_step: float = 0.1
    max_escapes: int = 30
    time_limit: float = 10.0

    def __post_init__(self) -> None:
        check_options(
            self,
            positive=("step0", "a1", "a2", "escape_step", "time_limit"),
            counts=("t_max", "max_iterations", "patience", "escape_steps"),
            non_negative=("halvings", "max_escapes"),
            choices={"mode": ("default", "paper")},
        )


def plan(problem: Problem, options: BasApfOptions, rng: np.random.Generator) -> PlanResult:
    """Plan with BAS-APF; ``rng`` drives every random choice (same seed, same path)."""
    name = "bas-apf-paper" if options.mode == "paper" else "bas-apf"
    rejected = problem.check()
    if rejected is not None:
        return invalid(problem, name, *rejected)
    paper = options.mode == "paper"
    budget = 2 * options.t_max if paper else options.max_iterations
    capacity = budget + options.max_escapes * options.escape_steps + 2
    kernel = problem.kernel
    path = np.empty((capacity, problem.robot.dof))
    stamps = np.empty(capacity, dtype=np.int64)
    values = np.empty((capacity, 2))  # potential, rho
    path[0] = problem.start
    stamps[0] = 0
    state = np.zeros(6, dtype=np.int64)  # n_path, t, status, since, escapes, best_index
    state[0] = 1
    u, rho, _ = problem.evaluate(problem.start)
    values[0] = u, rho
    params = np.array(
        [
            options.step0,
            options.a1,
            options.a2,
            problem.tolerance,
            problem.resolution,
            options.escape_step,
            float(paper),
            float(options.t_max),
            float(options.halvings),
            float(options.patience),
            float(options.escape_steps),
            float(options.max_escapes),
            float(budget),
        ]
    )
    started = time.perf_counter()
    while True:
        _bas_loop(
            rng,
            path,
            stamps,
            values,
            state,
            params,
            problem.lower,
            problem.upper,
            kernel.lengths,
            kernel.k,
            kernel.chain,
            kernel.half,
            kernel.centers,
            kernel.limits,
            kernel.target,
            kernel.gains,
            CHUNK,
        )
        elapsed = time.perf_counter() - started
        if state[2] != _RUNNING:
            break
        if elapsed > options.time_limit:
            break
    n = int(state[0])
    status, reason = _outcome(int(state[2]), options, budget, float(values[n - 1, 1]))
    history = {
        "iteration": stamps[:n].astype(float),
        "potential": values[:n, 0].copy(),
        "rho": values[:n, 1].copy(),
    }
    return finish(problem, name, path[:n].copy(), int(state[1]), elapsed, status, reason, history)


def _outcome(code: int, options: BasApfOptions, budget: int, rho: float) -> tuple[Status, str]:
    if code == _REACHED:
        return Status.REACHED, ""
    if code == _LOCAL_MINIMUM:
        return Status.LOCAL_MINIMUM, (
            f"trapped in a local minimum {rho:.3f} mm from the goal after "
            f"{options.max_escapes} escapes"
        )
    if code == _ITERATIONS:
        return Status.ITERATION_LIMIT, (
            f"{budget} iterations used; tip still {rho:.3f} mm from the goal"
        )
    return Status.TIME_LIMIT, (
        f"time limit of {options.time_limit} s reached; tip {rho:.3f} mm from the goal"
    )


@numba.njit(cache=True, nogil=True)
def _bas_loop(
    rng,
    path,
    stamps,
    values,
    state,
    params,
    lower,
    upper,
    lengths,
    k,
    chain,
    half,
    centers,
    limits,
    target,
    gains,
    chunk,
):
    """Run up to ``chunk`` iterations of BAS-APF, resuming from ``state`` (see plan)."""
    step0, a1, a2, tol, res, esc_step = (
        params[0],
        params[1],
        params[2],
        params[3],
        params[4],
        params[5],
    )
    paper = params[6] > 0.5
    t_max, halvings, patience = int(params[7]), int(params[8]), int(params[9])
    escape_steps, max_escapes, budget = int(params[10]), int(params[11]), int(params[12])
    dof = lower.shape[0]
    scratch = np.empty((lengths.shape[0] * k, 3))
    n, t, since, escapes, best = state[0], state[1], state[3], state[4], state[5]
    q = path[n - 1].copy()
    u, rho = values[n - 1, 0], values[n - 1, 1]
    trial = np.empty(dof)
    end = t + chunk
    while t < end:
        if rho <= tol:
            state[2] = _REACHED
            break
        if t >= budget:
            state[2] = _ITERATIONS
            break
        b = rng.standard_normal(dof)
        b /= math.sqrt(np.sum(b * b))
        lam = step0 * (math.exp(-a1 / rho) if paper else 1.0 - math.exp(-rho / a1))
        u_left = _antenna(
            q,
            b,
            lam,
            u,
            lower,
            upper,
            lengths,
            k,
            chain,
            centers,
            limits,
            target,
            gains,
            scratch,
            trial,
        )
        u_right = _antenna(
            q,
            b,
            -lam,
            u,
            lower,
            upper,
            lengths,
            k,
            chain,
            centers,
            limits,
            target,
            gains,
            scratch,
            trial,
        )
        t += 1
        direction = 0.0 if u_left == u_right else (1.0 if u_left < u_right else -1.0)
        step = a2 * lam * direction
        for _ in range(halvings + 1):
            if direction == 0.0:
                break
            for j in range(dof):
                trial[j] = min(max(q[j] + step * b[j], lower[j]), upper[j])
            u_new, rho_new, clear = evaluate(
                trial, lengths, k, chain, centers, limits, target, gains, scratch
            )
            if clear > 0.0 and u_new < u:
                free, _ = motion_check(
                    q, trial, res, lengths, k, chain, half, centers, limits, scratch, True
                )
                if free:
                    q[:] = trial
                    u, rho = u_new, rho_new
                    path[n] = q
                    stamps[n] = t
                    values[n, 0], values[n, 1] = u, rho
                    n += 1
                    break
            step *= 0.5
        if paper:
            if t == t_max and rho > tol and n > 1:
                n -= 1  # the trap rule: back to the previous position
                q[:] = path[n - 1]
                u, rho = values[n - 1, 0], values[n - 1, 1]
            continue
        if rho < values[best, 1] * (1.0 - 1e-3):
            best = n - 1
            since = 0
        else:
            since += 1
        if since >= patience:
            if escapes >= max_escapes:
                state[2] = _LOCAL_MINIMUM
                break
            escapes += 1
            since = 0
            if rho > values[best, 1]:
                n = best + 1  # rewind along the path to the best point found
                q[:] = path[best]
                u, rho = values[best, 0], values[best, 1]
            for _ in range(escape_steps):
                b = rng.standard_normal(dof)
                b /= math.sqrt(np.sum(b * b))
                for j in range(dof):
                    trial[j] = min(max(q[j] + esc_step * b[j], lower[j]), upper[j])
                disk_centers_into(trial, lengths, k, chain, scratch)
                if clearance_of(scratch, centers, limits) <= 0.0:
                    continue
                free, _ = motion_check(
                    q, trial, res, lengths, k, chain, half, centers, limits, scratch, True
                )
                if free:
                    q[:] = trial
                    u, rho, _ = evaluate(
                        q, lengths, k, chain, centers, limits, target, gains, scratch
                    )
                    path[n] = q
                    stamps[n] = t
                    values[n, 0], values[n, 1] = u, rho
                    n += 1
            if rho < values[best, 1]:
                best = n - 1
    state[0], state[1], state[3], state[4], state[5] = n, t, since, escapes, best


@numba.njit(cache=True, nogil=True)
def _antenna(
    q, b, lam, u_here, lower, upper, lengths, k, chain, centers, limits, target, gains, scratch, out
):
    """U at the antenna ``Lambda(q + lam b)`` (eq. 13, 15): U(q) when the antenna collides."""
    for j in range(q.shape[0]):
        out[j] = min(max(q[j] + lam * b[j], lower[j]), upper[j])
    u, _, clear = evaluate(out, lengths, k, chain, centers, limits, target, gains, scratch)
    return u if clear > 0.0 else u_here
