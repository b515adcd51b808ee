"""BAS-APF: beetle-antennae search over the artificial potential field (paper Algorithm 1).

Each iteration draws an isotropic unit direction ``b`` in the 2N-dimensional configuration
space, smells the potential at the two antennae ``q +- lambda b`` (eq. 13-14; an antenna in
collision is replaced by ``q``, eq. 15), moves ``delta`` towards the better one (eq. 16) and
keeps the move only if it lowers the potential (eq. 17) and the straight motion to it is
certified collision-free. Only forward kinematics is used.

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
    far, then ``escape_steps`` iterations of the same search pulled towards a virtual goal,
    the tip of a random configuration, then descent to the goal again.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

from contiplan.errors import InputError
from contiplan.kernels.forward import disk_centers_into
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
    STATUS,
    new_state,
    run_compiled,
)
from contiplan.planning.planners.rrt_connect import RrtConnectOptions, connect, goal_configurations
from contiplan.planning.problem import PlanResult, Problem, Status, finish, invalid

#: BAS-APF's own slots of the search's state (after the harness's status and iterations),
#: kept between chunks: waypoints so far, iterations since progress, escapes made, index of
#: the best waypoint, escape iterations left.
_N, _SINCE, _ESCAPES, _BEST, _ESCAPING = range(OWN, OWN + 5)


class _Search(NamedTuple):
    """The search's parameters as the compiled loop reads them (see :class:`BasApfOptions`;
    ``tol`` [mm] and ``res`` [mm] are the problem's goal tolerance and check resolution,
    ``budget`` the iteration budget); :func:`_search` builds it."""

    step0: float
    a1: float
    a2: float
    tol: float
    res: float
    paper: bool
    t_max: int
    halvings: int
    patience: int
    escape_steps: int
    max_escapes: int
    budget: int
    posture_weight: float
    terminal_distance: float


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
        escape_steps: default mode: iterations of an escape, spent descending towards a
            virtual goal (the tip of a random configuration).
        max_escapes: default mode: escapes before the run ends as a local minimum.
        posture_weight: w [1/rad^2] of an extra term ``w |q - q_start|^2`` in U. It is flat
            where the attraction is steep but decides among the configurations the
            attraction cannot tell apart, so the robot's redundancy is spent close to the
            start; used by line tracking, 0 (off) for planning.
        terminal_distance: default mode: within this distance [mm] of the goal each
            iteration first tries a Gauss-Newton step on the tip error (its Jacobian by
            finite differences of the forward kinematics), kept on the same terms as a
            beetle's move; 0 turns it off.
        fallback: default mode: when the search ends in a local minimum, grow RRT-Connect
            trees from its path and from goal configurations of the inverse kinematics
            (:func:`contiplan.planning.planners.rrt_connect.connect`) to finish the path.
        time_limit: wall-time budget [s].
    """

    mode: Literal["default", "paper"] = "default"
    step0: float = 0.4
    a1: float = 10.0
    a2: float = 1.0
    t_max: int = 2000
    max_iterations: int = 50000
    halvings: int = 1
    patience: int = 30
    escape_steps: int = 100
    max_escapes: int = 0
    posture_weight: float = 0.0
    terminal_distance: float = 60.0
    fallback: bool = True
    time_limit: float = 10.0

    def __post_init__(self) -> None:
        check_options(
            self,
            positive=("step0", "a1", "a2", "time_limit"),
            counts=("t_max", "max_iterations", "patience", "escape_steps"),
            non_negative=("halvings", "max_escapes"),
            non_negative_numbers=("posture_weight", "terminal_distance"),
            choices={"mode": ("default", "paper")},
        )
        if not isinstance(self.fallback, bool):
            raise InputError("planner.fallback", self.fallback, "must be true or false")


def plan(problem: Problem, options: BasApfOptions, rng: np.random.Generator) -> PlanResult:
    """Plan with BAS-APF; ``rng`` drives every random choice (same seed, same path)."""
    name = "bas-apf-paper" if options.mode == "paper" else "bas-apf"
    rejected = problem.check()
    if rejected is not None:
        return invalid(problem, name, *rejected)
    search = _search(options, problem)
    capacity = search.budget + 2
    path = np.empty((capacity, problem.robot.dof))
    stamps = np.zeros(capacity, dtype=np.int64)  # the iteration that added each waypoint
    values = np.empty((capacity, 2))  # potential, rho
    path[0] = problem.start
    values[0] = problem.evaluate(problem.start)[:2]  # the posture term is 0 at the start
    state = new_state(OWN + 5)
    state[_N] = 1
    aim = problem.goal.copy()
    args = (rng, path, stamps, values, state, aim, wire(search), problem.lower, problem.upper,
            problem.kernel.wired)  # fmt: skip
    elapsed = run_compiled(_bas_loop, args, state, options.time_limit)
    started = time.perf_counter() - elapsed  # when the search's clock started
    n = int(state[_N])
    status, reason = _outcome(int(state[STATUS]), options, search.budget,
                              float(values[n - 1, 1]))  # fmt: skip
    history = {
        "iteration": stamps[:n].astype(float),
        "potential": values[:n, 0].copy(),
        "rho": values[:n, 1].copy(),
    }
    waypoints = path[:n].copy()
    iterations = int(state[ITERATIONS])
    extra: dict = {"fallback": False}
    if status is Status.LOCAL_MINIMUM and options.fallback and not search.paper:
        searched = time.perf_counter()
        waypoints, status, reason, more = _fall_back(problem, waypoints, rng, options, started,
                                                     reason)  # fmt: skip
        iterations += more
        extra = {"fallback": True, "fallback_iterations": more,
                 "fallback_time_s": time.perf_counter() - searched}  # fmt: skip
    elapsed = time.perf_counter() - started
    result = finish(problem, name, waypoints, iterations, elapsed, status, reason, history)
    return dataclasses.replace(result, extra=extra)


def warm(problem: Problem) -> None:
    """Load (or compile) the search loop and its fallback's IK and tree search, once per
    process, so that a later run's time is planning alone (an online replanner's first
    fallback would otherwise pay for it)."""
    rng = np.random.default_rng(0)
    plan(problem, BasApfOptions(time_limit=1.0), rng)
    goals, _ = goal_configurations(problem, "ik", 1, 1.0, rng, problem.start[None, :])
    if goals is not None:
        start = problem.start[None, :]
        connect(problem, start, goals, rng, RrtConnectOptions(max_iterations=8, time_limit=1.0),
                1.0)  # fmt: skip


def _fall_back(
    problem: Problem,
    waypoints: NDArray[np.float64],
    rng: np.random.Generator,
    options: BasApfOptions,
    started: float,
    reason: str,
) -> tuple[NDArray[np.float64], Status, str, int]:
    """RRT-Connect from the stalled search's path to an IK goal configuration and its twins
    (and the scenario's goal configuration, when it gives a free one), within what is left
    of the time limit: (waypoints, status, reason, iterations used)."""
    left = options.time_limit - (time.perf_counter() - started)
    if left <= 0:
        return waypoints, Status.TIME_LIMIT, f"time limit of {options.time_limit} s reached", 0
    # one IK solution (and its twins), as the OMPL peers use: on cluttered-200 a second one
    # cost more than it saved (median 6.9 -> 5.6 ms, every run still reached)
    tree = RrtConnectOptions(max_iterations=options.max_iterations, time_limit=left,
                             ik_solutions=1)  # fmt: skip
    # IK starts where the search got to, then from the start
    seeds = np.stack([waypoints[-1], problem.start])
    goals, why = goal_configurations(problem, "ik", tree.ik_solutions, left, rng, seeds)
    hint = problem.goal_configuration
    if hint is not None and problem.is_free(hint):  # the scenario's own goal configuration
        goals = hint[None, :] if goals is None else np.concatenate([hint[None, :], goals])
    if goals is None:
        return waypoints, Status.LOCAL_MINIMUM, f"{reason}; no fallback: {why}", 0
    left = options.time_limit - (time.perf_counter() - started)
    found = connect(problem, waypoints, goals, rng, tree, max(left, 1e-6))
    if found.path is None:
        return waypoints, found.status, f"{reason}; fallback: {found.reason}", found.iterations
    return found.path, Status.REACHED, "", found.iterations


def _search(options: BasApfOptions, problem: Problem) -> _Search:
    """The compiled loop's parameters from the options and the problem (paper mode: twice
    ``t_max`` iterations, no terminal step)."""
    paper = options.mode == "paper"
    return _Search(
        step0=float(options.step0),
        a1=float(options.a1),
        a2=float(options.a2),
        tol=float(problem.tolerance),
        res=float(problem.resolution),
        paper=paper,
        t_max=int(options.t_max),
        halvings=int(options.halvings),
        patience=int(options.patience),
        escape_steps=int(options.escape_steps),
        max_escapes=int(options.max_escapes),
        budget=int(2 * options.t_max if paper else options.max_iterations),
        posture_weight=float(options.posture_weight),
        terminal_distance=0.0 if paper else float(options.terminal_distance),
    )


def _outcome(code: int, options: BasApfOptions, budget: int, rho: float) -> tuple[Status, str]:
    if code == REACHED:
        return Status.REACHED, ""
    if code == LOCAL_MINIMUM:
        return Status.LOCAL_MINIMUM, (
            f"trapped in a local minimum {rho:.3f} mm from the goal after "
            f"{options.max_escapes} escapes"
        )
    if code == ITERATION_LIMIT:
        return Status.ITERATION_LIMIT, (
            f"{budget} iterations used; tip still {rho:.3f} mm from the goal"
        )
    return Status.TIME_LIMIT, (
        f"time limit of {options.time_limit} s reached; tip {rho:.3f} mm from the goal"
    )


@numba.njit(cache=True, nogil=True)
def _bas_loop(rng, path, stamps, values, state, aim, search, lower, upper, wired, chunk):
    """Run up to ``chunk`` iterations of BAS-APF, resuming from ``state`` (see plan); the
    search's parameters and the kernel's model as :func:`~contiplan.kernels.model.wire` makes
    them of a :class:`_Search` and of the model.

    ``aim`` is the point the attraction pulls the tip to: the goal, or during an escape a
    virtual goal (the tip of a random configuration).
    """
    model = model_of(wired)
    params = _Search(*search)
    bounds = (lower, upper)
    lengths, k, chain, target = model.body.lengths, model.body.k, model.body.chain, model.target
    step0, a1, a2, tol = params.step0, params.a1, params.a2, params.tol
    paper = params.paper
    t_max, patience = params.t_max, params.patience
    escape_steps, max_escapes, budget = params.escape_steps, params.max_escapes, params.budget
    dof = lower.shape[0]
    work = new_work(lengths, k)
    n, t, since, escapes = state[_N], state[ITERATIONS], state[_SINCE], state[_ESCAPES]
    best, escaping = state[_BEST], state[_ESCAPING]
    q = path[n - 1].copy()
    rho = values[n - 1, 1]  # distance to the goal
    u, gap = _potential_at(q, aim, params, model, path[0], work)  # gap: distance to aim
    end = t + chunk
    while t < end:
        if rho <= tol:
            state[STATUS] = REACHED
            break
        if t >= budget:
            state[STATUS] = ITERATION_LIMIT
            break
        t += 1
        lam = step0 * (math.exp(-a1 / gap) if paper else 1.0 - math.exp(-gap / a1))
        moved = False
        if escaping == 0 and gap < params.terminal_distance:
            moved, u, gap = _terminal_step(q, u, gap, lam, aim, params, bounds, model, path[0],
                                           work)  # fmt: skip
        if not moved:
            moved, u, gap = _bas_step(rng, q, u, gap, lam, a2, aim, params, bounds, model,
                                      path[0], work)  # fmt: skip
        if moved:
            rho = gap if escaping == 0 else _distance_to(q, target, model, work)
            n = _record(path, stamps, values, n, q, t, u, rho)
        if paper:
            if t == t_max and rho > tol and n > 1:
                n -= 1  # the trap rule: back to the previous position
                q[:] = path[n - 1]
                rho = values[n - 1, 1]
                u, gap = _potential_at(q, aim, params, model, path[0], work)
            continue
        if escaping > 0:
            escaping -= 1
            if escaping == 0:  # the escape is over: back to the goal
                aim[:] = target
                u, gap = _potential_at(q, aim, params, model, path[0], work)
                since = 0
                if rho < values[best, 1]:
                    best = n - 1
            continue
        if rho < values[best, 1] * (1.0 - 1e-3):
            best = n - 1
            since = 0
        else:
            since += 1
        if since < patience:
            continue
        if escapes >= max_escapes:
            state[STATUS] = LOCAL_MINIMUM
            break
        escapes += 1
        if rho > values[best, 1]:
            n = best + 1  # rewind along the path to the best point found
            q[:] = path[best]
            rho = values[best, 1]
        # escape: descend towards the tip of a random configuration for a while
        virtual = lower + (upper - lower) * rng.random(dof)
        disks = work.disks
        disk_centers_into(virtual, lengths, k, chain, disks)
        aim[:] = disks[disks.shape[0] - 1]
        u, gap = _potential_at(q, aim, params, model, path[0], work)
        escaping = escape_steps
    state[_N], state[ITERATIONS], state[_SINCE], state[_ESCAPES] = n, t, since, escapes
    state[_BEST], state[_ESCAPING] = best, escaping


@numba.njit(cache=True, nogil=True)
def _bas_step(rng, q, u, gap, lam, a2, aim, params, bounds, model, origin, work):
    """One beetle step from q (updated in place) on the field pulling to ``aim``.

    Antennae at ``q +- lam b`` (eq. 13-15), a move of ``a2 lam`` towards the better one
    (eq. 16), kept if it lowers U and its motion is certified free (eq. 17); in
    the default mode a rejected move is retried at half its length. Returns (moved, U,
    distance of the tip to ``aim``).
    """
    lower, upper = bounds
    dof = q.shape[0]
    b = _unit(rng, dof)
    lengths = model.body.lengths
    if dof > 2 * lengths.shape[0]:
        # the stage's s [mm]: a mm of it moves the body as far as a rad of bend moves the tip
        # of a robot of length L by at most L, so it steps L times further
        b[0] *= lengths.sum()
    left, right, trial = np.empty(dof), np.empty(dof), np.empty(dof)
    raw_left, gap_left = _antenna(q, lam, b, aim, params, bounds, model, origin, work, left)
    raw_right, gap_right = _antenna(q, -lam, b, aim, params, bounds, model, origin, work,
                                    right)  # fmt: skip
    # eq. 15: an antenna in collision smells like q itself
    u_left = raw_left if math.isfinite(raw_left) else u
    u_right = raw_right if math.isfinite(raw_right) else u
    if u_left == u_right:
        return False, u, gap
    res = params.res
    toward_left = u_left < u_right
    step = a2 * lam * (1.0 if toward_left else -1.0)
    for attempt in range(params.halvings + 1):
        if attempt == 0 and a2 == 1.0:
            # the first move lands exactly on the better antenna: reuse its evaluation
            trial[:] = left if toward_left else right
            u_new, gap_new = (raw_left, gap_left) if toward_left else (raw_right, gap_right)
        else:
            _clipped_move(q, step, b, lower, upper, trial)
            u_new, gap_new = _potential_at(trial, aim, params, model, origin, work)
        if u_new < u and _motion_free(q, trial, res, model, work):
            q[:] = trial
            return True, u_new, gap_new
        step *= 0.5
    return False, u, gap


@numba.njit(cache=True, nogil=True)
def _terminal_step(q, u, gap, lam, aim, params, bounds, model, origin, work):
    """A Gauss-Newton step on the tip's error from q (updated in place) towards ``aim``.

    The tip's Jacobian J (3, 2N) comes from forward differences of the forward kinematics;
    the step is the damped least-squares ``J^T (J J^T + mu I)^-1 e``, no longer than the
    beetle's antenna ``lam`` would be far out (``step0``), and it is kept only if it lowers U
    and its motion is certified free, as a beetle's move is. Returns (moved, U, distance of
    the tip to ``aim``).
    """
    lower, upper = bounds
    dof = q.shape[0]
    disks = work.disks
    last = disks.shape[0] - 1
    disk_centers_into(q, model.body.lengths, model.body.k, model.body.chain, disks)
    tip = disks[last].copy()
    err = aim - tip
    jac = np.empty((3, dof))
    probe = q.copy()
    h = 1e-7
    for j in range(dof):
        probe[j] = q[j] + h
        disk_centers_into(probe, model.body.lengths, model.body.k, model.body.chain, disks)
        for a in range(3):
            jac[a, j] = (disks[last, a] - tip[a]) / h
        probe[j] = q[j]
    normal = jac @ jac.T
    mu = 1e-6 * (normal[0, 0] + normal[1, 1] + normal[2, 2]) + 1e-12
    for a in range(3):
        normal[a, a] += mu
    step = jac.T @ np.linalg.solve(normal, err)
    length = math.sqrt(np.sum(step * step))
    if length > params.step0:
        step *= params.step0 / length
    trial = np.empty(dof)
    for j in range(dof):
        trial[j] = min(max(q[j] + step[j], lower[j]), upper[j])
    u_new, gap_new = _potential_at(trial, aim, params, model, origin, work)
    if u_new < u and _motion_free(q, trial, params.res, model, work):
        q[:] = trial
        return True, u_new, gap_new
    return False, u, gap


@numba.njit(cache=True, nogil=True)
def _potential_at(q, aim, params, model, origin, work):
    """(U of q pulled to ``aim``, with the posture term; distance of the tip to ``aim``)."""
    u, gap, _ = evaluate(q, model, aim, work)
    return u + _posture(q, origin, params.posture_weight, model.body.lengths), gap


@numba.njit(cache=True, nogil=True)
def _distance_to(q, point, model, work):
    """|tip(q) - point| [mm]."""
    disks = work.disks
    disk_centers_into(q, model.body.lengths, model.body.k, model.body.chain, disks)
    tip = disks[disks.shape[0] - 1]
    return math.sqrt((tip[0] - point[0]) ** 2 + (tip[1] - point[1]) ** 2
                     + (tip[2] - point[2]) ** 2)  # fmt: skip


@numba.njit(cache=True, nogil=True)
def _unit(rng, dof):
    """An isotropic random unit vector in R^dof (eq. 14)."""
    b = rng.standard_normal(dof)
    return b / math.sqrt(np.sum(b * b))


@numba.njit(cache=True, nogil=True)
def _clipped_move(q, step, b, lower, upper, out):
    """``out = clip(q + step b)`` into the joint limits."""
    for j in range(q.shape[0]):
        out[j] = min(max(q[j] + step * b[j], lower[j]), upper[j])


@numba.njit(cache=True, nogil=True)
def _motion_free(qa, qb, res, model, work):
    free, _ = motion_check(qa, qb, res, model, work, True)
    return free


@numba.njit(cache=True, nogil=True)
def _record(path, stamps, values, n, q, t, u, rho):
    """Append waypoint q (found at iteration t, potential u, distance rho); new count."""
    path[n] = q
    stamps[n] = t
    values[n, 0] = u
    values[n, 1] = rho
    return n + 1


@numba.njit(cache=True, nogil=True)
def _antenna(q, lam, b, aim, params, bounds, model, origin, work, out):
    """(U, tip distance to ``aim``) at the antenna ``out = Lambda(q + lam b)`` (eq. 13):
    U is +inf when the antenna collides (the caller applies eq. 15)."""
    lower, upper = bounds
    _clipped_move(q, lam, b, lower, upper, out)
    return _potential_at(out, aim, params, model, origin, work)


@numba.njit(cache=True, nogil=True)
def _posture(q, origin, weight, lengths):
    """``weight |q - origin|^2``: the posture term of the potential (an insertion stage's
    s counted in robot lengths, as its steps are)."""
    if weight == 0.0:
        return 0.0
    total = 0.0
    start = q.shape[0] - 2 * lengths.shape[0]
    if start:
        total = ((q[0] - origin[0]) / lengths.sum()) ** 2
    for j in range(start, q.shape[0]):
        total += (q[j] - origin[j]) ** 2
    return weight * total
