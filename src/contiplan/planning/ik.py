"""Collision-aware inverse kinematics of the tip: a configuration whose tip is at the goal.

Levenberg–Marquardt on the tip position (3 equations, 2N unknowns), compiled with numba:

* the residual is ``e = goal - tip(q)`` [mm] and the Jacobian ``J = d tip / d q`` (3, 2N)
  [mm/rad] is taken by central finite differences of the compiled FK
  (:func:`contiplan.kernels.forward.disk_centers_into`), so it follows whatever model the robot
  uses;
* the step is the damped least-squares one, ``dq = J^T (J J^T + mu I)^-1 e``: with more
  unknowns than equations it is the smallest joint move that cuts the error, and the damping
  ``mu`` [mm^2] keeps it finite at singular configurations (the straight robot, where the
  bend directions ``gamma_i`` do not move the tip). ``mu`` shrinks after an accepted step
  and grows after a rejected one (a step is accepted only if the tip error falls);
* joint limits: a coordinate held at a limit that the step would push further out is left
  out of the step (its Jacobian column zeroed, the step recomputed), and every candidate is
  put back within the limits: clamped, except for coordinates whose range spans a full turn
  (the bend directions, ``[-pi, pi]`` by default), which are wrapped.

Collision awareness: a converged configuration is kept only if it clears every obstacle by
more than the problem's safety margin plus half its certified-check resolution — otherwise
no certified motion could end there; ``clearance_goal`` counts beyond the
margin. The first restart starts from the problem's start configuration (a solution near it
makes for short paths), the others from configurations drawn uniformly within the limits by
the caller's ``numpy.random.Generator``. The search ends once ``solutions`` distinct free
solutions are found and one of them clears the obstacles by ``clearance_goal``; the first
such is returned (else the one with most clearance), the others as alternatives. On the
paper's scenarios it takes about 0.1 ms (one descent, 4 iterations).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.errors import InputError
from contiplan.kernels.forward import disk_centers_into
from contiplan.planning.problem import Problem
from contiplan.planning.trajectory import joint_units
from contiplan.validate import number, positive

_jit = numba.njit(cache=True, fastmath=False, nogil=True)

#: Finite-difference step [rad] of the Jacobian: central differences are then accurate to
#: about 1e-9 mm/rad, far below what the descent needs.
FD_STEP = 1e-6

#: A coordinate whose range spans at least this much [rad] is a full turn and is wrapped.
FULL_TURN = 2.0 * math.pi - 1e-9

#: Solutions closer than this [rad] (joint-space Euclidean) count as one.
DISTINCT = 0.05


@dataclass(frozen=True)
class IKOptions:
    """Options of :func:`solve_ik`.

    Attributes:
        tolerance: largest tip error [mm] of a solution; None: a tenth of the problem's
            tolerance, so a planner that ends at the solution is well inside the goal.
        max_iterations: Levenberg–Marquardt iterations (Jacobian evaluations) per restart.
        restarts: descents at most, the first from the start configuration.
        damping: initial damping ``mu`` relative to the mean of ``diag(J J^T)`` [1].
        max_step: longest joint step of one iteration [rad] (Euclidean), a trust region.
        clearance_goal: the search ends once a solution clears the obstacles by this much
            [mm] (and ``solutions`` are found); the first such solution is returned, or
            else the one with most clearance.
        solutions: distinct free solutions to find before the search ends; the others
            are returned as ``alternatives`` (goal regions for sampling planners).
        time_limit: wall-time budget [s].
    """

    tolerance: float | None = None
    max_iterations: int = 100
    restarts: int = 30
    damping: float = 1e-3
    max_step: float = 0.5
    clearance_goal: float = 5.0
    solutions: int = 1
    time_limit: float = 1.0

    def __post_init__(self) -> None:
        number("ik.tolerance", self.tolerance, "mm", 0.0, allow_none=True)
        for name in ("max_iterations", "restarts", "solutions"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise InputError(f"ik.{name}", value, "must be a whole number >= 1")
        for name in ("damping", "max_step", "time_limit"):
            positive(f"ik.{name}", getattr(self, name))
        value = self.clearance_goal
        if isinstance(value, bool) or not isinstance(value, int | float) or not value >= 0:
            raise InputError("ik.clearance_goal", value, "must be a number >= 0 [mm]")


@dataclass(frozen=True)
class IKResult:
    """What :func:`solve_ik` returns, found or not.

    Attributes:
        q: the configuration [rad], shape (2N,): the solution, or when none was found the
            best attempt (lowest tip error), which may be in collision.
        success: True when ``q`` is free, within the limits, clear of the obstacles by more
            than the certified margin and its tip within the tolerance of the goal.
        tip_error_mm: ``|tip(q) - goal|`` [mm].
        clearance_mm: clearance of ``q`` [mm]; +inf without obstacles.
        iterations: Levenberg–Marquardt iterations over all restarts.
        restarts: descents run.
        time_s: wall time [s].
        reason: why no solution was found ("" on success).
        alternatives: the other distinct free solutions found [rad], shape (m, 2N), in the
            order found (see ``IKOptions.solutions``).
    """

    q: NDArray[np.float64]
    success: bool
    tip_error_mm: float
    clearance_mm: float
    iterations: int
    restarts: int
    time_s: float
    reason: str
    alternatives: NDArray[np.float64] = field(default_factory=lambda: np.empty((0, 0)))


def solve_ik(
    problem: Problem,
    rng: np.random.Generator,
    options: IKOptions | None = None,
    goal: ArrayLike | None = None,
    seeds: ArrayLike | None = None,
) -> IKResult:
    """A free configuration whose tip is at the goal (see the module docstring).

    Args:
        problem: robot, scene, limits, goal, tolerance and certified-check resolution.
        rng: draws the random restarts.
        options: the solver's options; default :class:`IKOptions()`.
        goal: the tip's target [mm], shape (3,); default ``problem.goal``.
        seeds: initial guesses [rad], shape (m, 2N), tried before the random restarts;
            default the start configuration.

    Returns:
        An :class:`IKResult`; failure is a result with a reason, not an exception.
    """
    options = options or IKOptions()
    started = time.perf_counter()
    robot = problem.robot
    target = problem.goal if goal is None else np.asarray(goal, dtype=float).reshape(-1)
    if target.shape != (3,) or not np.all(np.isfinite(target)):
        raise InputError("goal", target.tolist(), "must be 3 finite numbers [mm]")
    target = np.ascontiguousarray(target, dtype=np.float64)
    tolerance = problem.tolerance / 10 if options.tolerance is None else options.tolerance
    first = problem.start[None, :] if seeds is None else robot.check_configuration(seeds, "seeds")
    first = np.atleast_2d(first)
    lower, upper = problem.lower, problem.upper
    wrap = (upper - lower) >= FULL_TURN
    wrap[: robot.stage] = False  # the stage's s [mm] is no angle
    # The tip depends only on the segment ends; with the fixed-arc model FK of one disk per
    # segment gives it k times faster (the disk-chain arc length depends on k: keep it).
    chain = problem.kernel.model.body.chain
    k = problem.kernel.model.body.k if chain else 1
    scratch = np.empty((robot.n_segments * k, 3))
    lengths = problem.kernel.model.body.lengths
    # no certified motion can end closer than this to an obstacle
    margin = problem.margin + 0.5 * problem.resolution

    reach = robot.total_length
    base = np.zeros(3)
    if robot.stage:  # the nearest base the stage can offer
        base[2] = min(max(target[2], lower[0]), upper[0])
    distance = float(np.linalg.norm(target - base))
    if distance > reach + tolerance:
        where = "the base" if not robot.stage else f"the nearest base (0, 0, {base[2]:g})"
        return _result(problem, target, np.array(problem.start), False, 0, 0, started,
                       f"goal is {distance:.3f} mm from {where}, beyond the robot's reach "
                       f"of {reach:.3f} mm")  # fmt: skip
    # The descent works in units where every coordinate moves the tip alike: the stage's s
    # [mm] divided by the robot's length, so that its trust region and damping match the
    # angles' (a rad of bend moves the tip by up to that length).
    units = joint_units(robot)
    scale = np.ones(robot.dof) if units is None else units
    lower, upper = lower / scale, upper / scale

    found: list[tuple[float, NDArray[np.float64]]] = []  # free solutions: (clearance, q)
    best_any: tuple[float, NDArray[np.float64]] | None = None  # (tip error, q)
    iterations = 0
    converged = 0
    restarts = 0
    reason = ""
    for restarts in range(1, options.restarts + 1):
        if restarts <= len(first):
            q0 = np.clip(first[restarts - 1] / scale, lower, upper)
        else:
            q0 = rng.uniform(lower, upper)
        q = np.ascontiguousarray(q0, dtype=np.float64).copy()
        error, used = _descend(q, scale, target, lower, upper, wrap, lengths, k, chain,
                               tolerance, options.max_iterations, options.damping,
                               options.max_step, scratch)  # fmt: skip
        q *= scale
        iterations += used
        if best_any is None or error < best_any[0]:
            best_any = (error, q.copy())
        if error <= tolerance:
            converged += 1
            clearance = problem.kernel.clearance(q)  # beyond the margin, compiled and refined
            if clearance + problem.margin > margin and all(_distinct(q, o) for _, o in found):
                found.append((clearance, q))
                if len(found) >= options.solutions and any(
                    c >= options.clearance_goal for c, _ in found
                ):
                    break
        if time.perf_counter() - started > options.time_limit:
            reason = f"time limit of {options.time_limit} s reached after {restarts} restarts"
            break
    if found:
        # the first that clears by clearance_goal (the earliest: nearest the start), else the
        # one with most clearance
        good = [i for i, (c, _) in enumerate(found) if c >= options.clearance_goal]
        chosen = good[0] if good else max(range(len(found)), key=lambda i: found[i][0])
        others = [q for i, (_, q) in enumerate(found) if i != chosen]
        return _result(problem, target, found[chosen][1], True, iterations, restarts, started,
                       "", others)  # fmt: skip
    assert best_any is not None
    if not reason:
        if converged:
            reason = (f"{converged} of {restarts} descents reached the goal, all in collision "
                      f"or closer than {margin:g} mm to an obstacle")  # fmt: skip
        else:
            reason = (f"no descent of {restarts} came within {tolerance:g} mm of the goal "
                      f"(best {best_any[0]:.4f} mm)")  # fmt: skip
    return _result(problem, target, best_any[1], False, iterations, restarts, started, reason)


def twins(problem: Problem, q: ArrayLike) -> NDArray[np.float64]:
    """The configurations with the same shape as q (2N,): shape (m, 2N), q first.

    ``(beta_i, gamma_i)`` and ``(-beta_i, gamma_i +- pi)`` bend segment i identically (the
    rotation ``Rz(g) Ry(b) Rz(-g)``, the arc's position and the cable lengths are all
    unchanged), so each solution stands for up to ``2^N`` points of the joint space: those
    within the limits are returned (every combination of flipped segments). They have the
    same tip, disks and clearance, but a sampling planner may reach one far more easily
    than another.
    """
    q = problem.robot.check_configuration(q).reshape(-1)
    lower, upper = problem.lower, problem.upper
    out = [q.copy()]
    stage = problem.robot.stage
    for i in range(problem.robot.n_segments):
        b, g = stage + 2 * i, stage + 2 * i + 1
        flipped = []
        for p in out:
            twin = p.copy()
            twin[b] = -p[b]
            for turn in (math.pi, -math.pi):
                twin[g] = p[g] + turn
                if np.all(twin >= lower) and np.all(twin <= upper):
                    flipped.append(twin.copy())
                    break
        out.extend(flipped)
    return np.array(out)


def _result(
    problem: Problem,
    target: NDArray[np.float64],
    q: NDArray[np.float64],
    success: bool,
    iterations: int,
    restarts: int,
    started: float,
    reason: str,
    others: list[NDArray[np.float64]] | None = None,
) -> IKResult:
    q = np.array(q, dtype=float)
    q.setflags(write=False)
    alternatives = np.array(others or [], dtype=float).reshape(-1, q.size)
    alternatives.setflags(write=False)
    return IKResult(
        q=q,
        success=success,
        tip_error_mm=float(np.linalg.norm(problem.tip(q) - target)),
        clearance_mm=float(problem.kernel.clearance(q) + problem.margin),
        iterations=int(iterations),
        restarts=int(restarts),
        time_s=time.perf_counter() - started,
        reason=reason,
        alternatives=alternatives,
    )


def _distinct(a: NDArray[np.float64], b: NDArray[np.float64]) -> bool:
    return float(np.linalg.norm(a - b)) > DISTINCT


@_jit
def _tip(q: NDArray, units: NDArray, lengths: NDArray, k: int, chain: bool, scratch: NDArray
         ) -> NDArray:  # fmt: skip
    """Tip [mm] of the configuration ``q * units`` (q in the descent's units)."""
    disk_centers_into(q * units, lengths, k, chain, scratch)
    return scratch[scratch.shape[0] - 1].copy()


@_jit
def _limit(q: NDArray, lower: NDArray, upper: NDArray, wrap: NDArray) -> None:
    """Put q back within the limits in place: wrap full-turn coordinates, clamp the rest."""
    for j in range(q.shape[0]):
        if wrap[j]:
            turn = 2.0 * math.pi
            q[j] = lower[j] + (q[j] - lower[j]) % turn
        elif q[j] < lower[j]:
            q[j] = lower[j]
        elif q[j] > upper[j]:
            q[j] = upper[j]


@_jit
def _jacobian(q: NDArray, units: NDArray, lengths: NDArray, k: int, chain: bool,
              scratch: NDArray) -> NDArray:  # fmt: skip
    """d tip / d q [mm per unit], shape (3, dof), by central differences."""
    n = q.shape[0]
    jac = np.empty((3, n))
    probe = q.copy()
    for j in range(n):
        probe[j] = q[j] + FD_STEP
        plus = _tip(probe, units, lengths, k, chain, scratch)
        probe[j] = q[j] - FD_STEP
        minus = _tip(probe, units, lengths, k, chain, scratch)
        probe[j] = q[j]
        for a in range(3):
            jac[a, j] = (plus[a] - minus[a]) / (2.0 * FD_STEP)
    return jac


@_jit
def _step(
    q: NDArray,
    jac: NDArray,
    e: NDArray,
    mu: float,
    lower: NDArray,
    upper: NDArray,
    wrap: NDArray,
) -> NDArray:
    """The damped least-squares step [rad] (2N,), with the coordinates held at a joint limit
    that the step would push further out left out (their Jacobian columns zeroed) and the
    step recomputed: clamping such a step afterwards would waste most of it, and the
    descent would crawl along the limit."""
    n = q.shape[0]
    active = np.zeros(n, dtype=np.bool_)
    reduced = jac.copy()
    step = np.zeros(n)
    for _ in range(n + 1):
        system = reduced @ reduced.T + mu * np.eye(3)
        step = reduced.T @ np.linalg.solve(system, e)
        changed = False
        for j in range(n):
            if active[j] or wrap[j]:
                continue
            if (q[j] <= lower[j] and step[j] < 0.0) or (q[j] >= upper[j] and step[j] > 0.0):
                active[j] = True
                reduced[:, j] = 0.0
                changed = True
        if not changed:
            break
    return step


@_jit
def _descend(
    q: NDArray,
    units: NDArray,
    target: NDArray,
    lower: NDArray,
    upper: NDArray,
    wrap: NDArray,
    lengths: NDArray,
    k: int,
    chain: bool,
    tolerance: float,
    max_iterations: int,
    damping: float,
    max_step: float,
    scratch: NDArray,
) -> tuple[float, int]:
    """Levenberg–Marquardt from q (changed in place; in units of ``scale``, the configuration
    being ``q * units``) towards the target [mm].

    Returns (tip error [mm], iterations). Ends within ``tolerance``, at the iteration limit,
    or when the damping has grown so large that no step lowers the error (a stall).
    """
    _limit(q, lower, upper, wrap)
    e = target - _tip(q, units, lengths, k, chain, scratch)
    error = math.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2)
    mu = -1.0
    candidate = np.empty_like(q)
    for iteration in range(max_iterations):
        if error <= tolerance:
            return error, iteration
        jac = _jacobian(q, units, lengths, k, chain, scratch)
        normal = jac @ jac.T
        scale = (normal[0, 0] + normal[1, 1] + normal[2, 2]) / 3.0 + 1e-12
        if mu < 0.0:
            mu = damping * scale
        accepted = False
        while mu < 1e8 * scale:
            step = _step(q, jac, e, mu, lower, upper, wrap)
            length = math.sqrt(np.sum(step * step))
            if length > max_step:
                step *= max_step / length
            for j in range(q.shape[0]):
                candidate[j] = q[j] + step[j]
            _limit(candidate, lower, upper, wrap)
            e_new = target - _tip(candidate, units, lengths, k, chain, scratch)
            new_error = math.sqrt(e_new[0] ** 2 + e_new[1] ** 2 + e_new[2] ** 2)
            if new_error < error:
                q[:] = candidate
                e = e_new
                error = new_error
                mu = max(mu / 3.0, 1e-12 * scale)
                accepted = True
                break
            mu *= 4.0
        if not accepted:
            return error, iteration + 1
    return error, max_iterations
