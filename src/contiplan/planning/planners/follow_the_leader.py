"""Follow-the-leader deployment: insertion and bending together, the body on the
path its tip has traced.

The leader's path is a curve (:func:`contiplan.planning.planners.leader_curve.leader_curve`: a
tube's centerline, or the body of a free goal configuration). The stage's s runs from the start's to
the value that brings the tip to the goal, in steps of at most ``step`` mm; at each s the bends are
fitted so that the body lies on the curve: every sample of the body, at arc length u from the
segments' base, is pulled towards the curve's point ``sigma_0 + (s - min) + u``, the tip with the
weight ``tip_weight`` (it is the leader: the rest follows where it went). The fit is a
Levenberg–Marquardt least-squares descent, warm-started from the previous step, on each segment's
*bending vector* ``beta (cos gamma, sin gamma)``: smooth through the straight segment, where (beta,
gamma) is singular and a descent in gamma would stall. Each fit is turned back into the (beta,
gamma) nearest the previous waypoint, and every motion between neighbouring fits is certified; one
that is not is split at its middle s, up to ``refine`` times.

A least-squares fit is the natural inner search here: its objective is a sum of squares
with a smooth Jacobian and a warm start one insertion step away, where Levenberg–Marquardt
converges in a few iterations; the beetle's random antennae would spend hundreds of
evaluations per step on the same objective.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from contiplan.errors import InputError
from contiplan.kernels.forward import disk_centers_into
from contiplan.planning.planners.base import check_options
from contiplan.planning.planners.leader_curve import Curve, leader_curve
from contiplan.planning.problem import PlanResult, Problem, Status, finish, invalid

#: Finite-difference step of the fit's Jacobian [rad of bending vector].
FD_STEP = 1e-6
#: A fit has converged when its step is shorter than this [rad of bending vector]: it then
#: moves no body point by more than about L * STILL, a few nanometres.
STILL = 1e-7


@dataclass(frozen=True)
class FollowOptions:
    """Options of the follow-the-leader planner.

    Attributes:
        step: largest insertion step [mm] between fitted configurations.
        per_piece: body samples per disk-to-disk piece in the fit.
        tip_weight: weight of the tip's residual against the other samples' 1.
        slip: weight of a sample's offset along the curve against its offset across it
            (in [0, 1]; the tip's offset counts in full whatever it is).
        goal_weight: the tip's weight at the last step, which must end at the goal.
        iterations: Levenberg–Marquardt iterations per fit at most.
        refine: halvings of a step whose motion is not certified free.
        ik_time: time budget [s] of the goal configuration when there is no tube.
        time_limit: wall-time budget [s].
    """

    step: float = 2.0
    per_piece: int = 2
    tip_weight: float = 10.0
    slip: float = 0.3
    goal_weight: float = 1000.0
    iterations: int = 30
    refine: int = 4
    ik_time: float = 2.0
    time_limit: float = 10.0

    def __post_init__(self) -> None:
        check_options(self, positive=("step", "tip_weight", "goal_weight", "ik_time",
                                      "time_limit"),
                      counts=("per_piece", "iterations"), non_negative=("refine",))  # fmt: skip


def plan(problem: Problem, options: FollowOptions, rng: np.random.Generator) -> PlanResult:
    """Deploy the robot along the leader's path to the goal (see the module docstring)."""
    name = "follow-the-leader"
    started = time.perf_counter()
    robot = problem.robot
    if robot.insertion is None:
        raise InputError("robot.insertion", None, "follow-the-leader needs an insertion stage")
    if robot.model != "fixed-arc":
        raise InputError("robot.model", robot.model, "follow-the-leader needs the fixed-arc model")
    found = problem.check()
    if found is not None:
        return invalid(problem, name, *found)
    curve = leader_curve(problem, rng, options.ik_time)
    fitter = BodyFit(problem, curve, options)
    s_goal = fitter.s_at_goal
    if not problem.lower[0] <= s_goal <= problem.upper[0]:
        why = (f"the goal is {curve.length:.1f} mm along the leader's path: the stage would "
               f"need s = {s_goal:.2f} mm, outside [{problem.lower[0]:g}, "
               f"{problem.upper[0]:g}]")  # fmt: skip
        return finish(problem, name, problem.start[None, :], 0, _since(started),
                      Status.INVALID_GOAL, why)  # fmt: skip
    s0 = float(problem.start[0])
    count = max(1, math.ceil(abs(s_goal - s0) / options.step))
    stations = np.linspace(s0, s_goal, count + 1)
    path = [problem.start.copy()]
    bend = fitter.bending_vectors(problem.start)
    status, reason = Status.REACHED, ""
    for i, s in enumerate(stations):
        last = i == count
        weight = options.goal_weight if last else options.tip_weight
        ok, bend = _advance(fitter, path, float(s), bend, weight, options.refine)
        if not ok:
            status = Status.LOCAL_MINIMUM
            reason = (f"the body cannot follow the leader's path past s = {path[-1][0]:.2f} mm "
                      f"(no certified motion to s = {s:.2f} mm)")  # fmt: skip
            break
        if _since(started) > options.time_limit and not last:
            status = Status.TIME_LIMIT
            reason = f"time limit of {options.time_limit:g} s at s = {s:.2f} mm"
            break
    result = finish(problem, name, np.array(path), fitter.evaluations, _since(started),
                    status, reason)  # fmt: skip
    result.extra["leader_path"] = curve.points
    return result


def _advance(fitter: BodyFit, path: list[NDArray], s: float, bend: NDArray, weight: float,
             depth: int) -> tuple[bool, NDArray]:  # fmt: skip
    """Fit the body at insertion s, and append it to ``path`` if the motion there from the
    last waypoint is certified; a motion that is not is split at its middle s, ``depth``
    times at most. Returns (appended?, the bending vectors of the last waypoint)."""
    bend_new = fitter.fit(s, bend, weight)
    q = fitter.configuration(s, bend_new, path[-1])
    if fitter.problem.is_free(q) and fitter.problem.motion_is_free(path[-1], q):
        path.append(q)
        return True, bend_new
    if depth == 0:
        return False, bend
    middle = 0.5 * (float(path[-1][0]) + s)
    ok, bend_mid = _advance(fitter, path, middle, bend, fitter.options.tip_weight, depth - 1)
    if not ok:
        return False, bend
    return _advance(fitter, path, s, bend_mid, weight, depth - 1)


class BodyFit:
    """The body's least-squares fit to the leader's curve at a given insertion: the
    residuals, their Levenberg–Marquardt descent (:meth:`fit`) and their size
    (:meth:`rms`), for the planner and for benchmarks of other inner searches."""

    def __init__(self, problem: Problem, curve: Curve, options: FollowOptions) -> None:
        self.problem = problem
        self.curve = curve
        self.options = options
        robot = problem.robot
        assert robot.insertion is not None
        self.bottom = robot.insertion[0]
        self.sigma_0 = curve.project([0.0, 0.0, self.bottom])[0]
        k, m = robot.disks_per_segment, options.per_piece
        fractions = np.arange(1, k * m + 1) / (k * m)
        lengths = robot.straight_lengths
        before = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
        # arc length [mm] from the segments' base of each body sample
        self.offsets = (before[:, None] + lengths[:, None] * fractions).reshape(-1)
        self.limit = np.minimum(np.abs(robot.lower[robot.stage :: 2]),
                                np.abs(robot.upper[robot.stage :: 2]))  # fmt: skip
        self.evaluations = 0
        self.lengths = np.ascontiguousarray(lengths, dtype=np.float64)
        self.samples = k * m

    @property
    def s_at_goal(self) -> float:
        """The insertion [mm] that puts the tip at the curve's end."""
        return self.bottom + self.curve.length - self.sigma_0 - float(self.offsets[-1])

    def bending_vectors(self, q: NDArray) -> NDArray:
        """``beta_i (cos gamma_i, sin gamma_i)`` of configuration q, shape (2N,)."""
        angles = self.problem.robot.angles(q)
        beta, gamma = angles[0::2], angles[1::2]
        return np.column_stack([beta * np.cos(gamma), beta * np.sin(gamma)]).reshape(-1)

    def _configurations(self, s: float, bend: NDArray) -> NDArray:
        """Configurations (..., dof) of insertion s and bending vectors (..., 2N)."""
        ux, uy = bend[..., 0::2], bend[..., 1::2]
        q = np.empty(bend.shape[:-1] + (bend.shape[-1] + 1,))
        q[..., 0] = s
        q[..., 1::2] = np.hypot(ux, uy)
        q[..., 2::2] = np.arctan2(uy, ux)
        return q

    def _residuals(self, s: float, bends: NDArray, target: NDArray, weights: NDArray,
                   tangents: NDArray) -> NDArray:  # fmt: skip
        """Weighted body-minus-curve offsets, shape (m, 3P), of bending vectors (m, 2N): across
        the curve in full, along it by ``slip`` (a sample a little ahead or behind along the
        curve is still on it)."""
        self.evaluations += len(bends)
        qs = self._configurations(s, bends)
        body = np.empty((len(bends), len(self.offsets), 3))
        for row, q in enumerate(qs):
            # the compiled FK with per_piece times the disks: its disks are the samples
            disk_centers_into(q, self.lengths, self.samples, False, body[row])
        offset = body - target
        along = np.sum(offset * tangents, axis=-1, keepdims=True)
        offset -= (1.0 - self.options.slip) * along * tangents
        return (offset * weights[:, None]).reshape(len(bends), -1)

    def targets(self, s: float, tip_weight: float) -> tuple[NDArray, NDArray, NDArray]:
        """(curve points (P, 3) [mm], unit tangents (P, 3), weights (P,)) of the body's
        samples at insertion s [mm]."""
        sigma = self.sigma_0 + (s - self.bottom) + self.offsets
        target = self.curve.at(sigma)
        tangents = self.curve.at(sigma + 0.5) - self.curve.at(sigma - 0.5)
        tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
        weights = np.ones(len(sigma))
        weights[-1] = tip_weight
        return target, tangents, weights

    def rms(self, s: float, bends: NDArray, tip_weight: float) -> NDArray:
        """Root mean square of the weighted residuals [mm] of bending vectors (m, 2N) at
        insertion s, shape (m,): what :meth:`fit` lowers."""
        target, tangents, weights = self.targets(s, tip_weight)
        rows = self._residuals(s, np.atleast_2d(bends), target, weights, tangents)
        return np.sqrt(np.mean(rows * rows, axis=1) * 3.0)

    def fit(self, s: float, bend: NDArray, tip_weight: float) -> NDArray:
        """Bending vectors (2N,) that lay the body on the curve at insertion s [mm],
        from ``bend`` by Levenberg–Marquardt."""
        target, tangents, weights = self.targets(s, tip_weight)
        x = self._clip(np.array(bend, dtype=float))
        n = len(x)
        probes = x + np.vstack([np.zeros(n), FD_STEP * np.eye(n)])
        mu = -1.0
        for _ in range(self.options.iterations):
            rows = self._residuals(s, probes, target, weights, tangents)
            r = rows[0]
            jac = ((rows[1:] - r) / FD_STEP).T  # (3P, 2N)
            normal = jac.T @ jac
            if mu < 0:
                mu = 1e-3 * float(np.trace(normal)) / n + 1e-12
            gradient = jac.T @ r
            cost = float(r @ r)
            while True:
                step = np.linalg.solve(normal + mu * np.eye(n), -gradient)
                trial = self._clip(x + step)
                new = self._residuals(s, trial[None, :], target, weights, tangents)[0]
                if float(new @ new) < cost:
                    x, mu = trial, max(mu / 3.0, 1e-15)
                    break
                mu *= 4.0
                if mu > 1e12 * (float(np.trace(normal)) / n + 1e-12):
                    return x  # no step lowers the cost: a minimum
            if float(np.linalg.norm(step)) < STILL:
                break
            probes = x + np.vstack([np.zeros(n), FD_STEP * np.eye(n)])
        return x

    def _clip(self, bend: NDArray) -> NDArray:
        """Bending vectors no longer than the bend limits."""
        pairs = bend.reshape(-1, 2)
        length = np.hypot(pairs[:, 0], pairs[:, 1])
        scale = np.where(length > self.limit, self.limit / np.maximum(length, 1e-300), 1.0)
        return (pairs * scale[:, None]).reshape(-1)

    def configuration(self, s: float, bend: NDArray, previous: NDArray) -> NDArray:
        """The configuration (dof,) of insertion s and bending vectors ``bend``, each
        segment's (beta, gamma) the one of its equivalents nearest ``previous`` (within the
        limits): ``(b, g + 2 pi n)`` or ``(-b, g + pi + 2 pi n)``."""
        robot = self.problem.robot
        q = self._configurations(s, bend)
        lower, upper = self.problem.lower, self.problem.upper
        for i in range(robot.n_segments):
            b, g = 1 + 2 * i, 2 + 2 * i
            best: tuple[float, float, float] | None = None
            for sign, turn in ((1.0, 0.0), (-1.0, math.pi)):
                beta = sign * q[b]
                gamma = q[g] + turn
                # the turn of gamma nearest the previous waypoint's
                gamma += 2.0 * math.pi * round((previous[g] - gamma) / (2.0 * math.pi))
                for candidate in (gamma, gamma - 2.0 * math.pi, gamma + 2.0 * math.pi):
                    if not (lower[b] <= beta <= upper[b] and lower[g] <= candidate <= upper[g]):
                        continue
                    # gamma matters as much as the bend makes it move the body
                    cost = (beta - previous[b]) ** 2 + (
                        max(abs(beta), abs(previous[b])) * (candidate - previous[g])
                    ) ** 2
                    if best is None or cost < best[0]:
                        best = (cost, beta, candidate)
            if best is not None:
                q[b], q[g] = best[1], best[2]
        return q


def _since(started: float) -> float:
    return time.perf_counter() - started
