"""From a jagged waypoint path to a smooth, timed, verified trajectory; tip tracking (SPEC §7).

``shortcut`` drops the waypoints a certified straight motion can skip; ``smooth`` fits a
quintic spline in time through what is left (C4, at rest at both ends: velocity and
acceleration zero) and verifies it against the obstacles along its whole length. Where the
spline strays into an obstacle it is refitted through more points of the certified straight
edges; if that never clears, the trajectory falls back to rest-to-rest quintic blends along
those edges, whose image is the certified polyline itself, so a certified path always comes
back as a verified trajectory. ``track`` follows the scenario's straight
line with the tip (paper eq. 21).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import BSpline, make_interp_spline

from contiplan.cables import cable_length_changes
from contiplan.errors import InputError
from contiplan.problem import Problem
from contiplan.robot import motion_rates, tip

#: Rounds of refitting with more waypoints before falling back to rest-to-rest blends.
MAX_REFITS = 6


@dataclass(frozen=True)
class Trajectory:
    """A timed joint-space motion.

    Attributes:
        knots: times [s], shape (m,), of the configurations it passes exactly.
        points: those configurations [rad], shape (m, 2N).
        spline: the motion q(t) [rad], a callable with ``derivative()``, on [0, duration].
        method: ``"quintic-spline"`` (C4) or ``"quintic-blend"`` (rest at every knot, C2).
    """

    knots: NDArray[np.float64]
    points: NDArray[np.float64]
    spline: BSpline | _Blend
    method: str

    @property
    def duration(self) -> float:
        """Length of the motion [s]."""
        return float(self.knots[-1])

    def angles(self, t: ArrayLike) -> NDArray[np.float64]:
        """Configurations [rad], shape (..., 2N), at times t [s] (clipped to the motion)."""
        return self.spline(np.clip(np.asarray(t, dtype=float), 0.0, self.duration))

    def velocity(self, t: ArrayLike) -> NDArray[np.float64]:
        """Joint velocities [rad/s], shape (..., 2N)."""
        return self.spline.derivative(1)(np.clip(np.asarray(t, dtype=float), 0, self.duration))

    def acceleration(self, t: ArrayLike) -> NDArray[np.float64]:
        """Joint accelerations [rad/s^2], shape (..., 2N)."""
        return self.spline.derivative(2)(np.clip(np.asarray(t, dtype=float), 0, self.duration))

    def times(self, samples: int) -> NDArray[np.float64]:
        """``samples`` evenly spaced times [s] from 0 to the end."""
        return np.linspace(0.0, self.duration, max(int(samples), 2))


@dataclass(frozen=True)
class _Blend:
    """Rest-to-rest quintic blends between consecutive knots (C2; stops at every knot)."""

    knots: NDArray[np.float64]
    points: NDArray[np.float64]
    order: int = 0

    def __call__(self, t: ArrayLike) -> NDArray[np.float64]:
        t = np.asarray(t, dtype=float)
        i = np.clip(np.searchsorted(self.knots, t, side="right") - 1, 0, len(self.knots) - 2)
        h = self.knots[i + 1] - self.knots[i]
        s = (t - self.knots[i]) / h
        delta = self.points[i + 1] - self.points[i]
        if self.order == 0:
            blend = s**3 * (10 - 15 * s + 6 * s**2)
            return self.points[i] + blend[..., None] * delta
        if self.order == 1:
            blend = 30 * s**2 * (1 - s) ** 2 / h
        else:
            blend = 60 * s * (1 - s) * (1 - 2 * s) / h**2
        return blend[..., None] * delta

    def derivative(self, n: int = 1) -> _Blend:
        if self.order + n > 2:
            raise ValueError("blends are differentiated at most twice")
        return _Blend(self.knots, self.points, self.order + n)


#: Clearance [mm], beyond the certified one, that a shortcut must keep from the obstacles:
#: room for the spline through the shortcut's corners to stray from its chords.
SHORTCUT_BUFFER = 0.0


def shortcut(
    problem: Problem, path: ArrayLike, buffer: float = SHORTCUT_BUFFER
) -> NDArray[np.float64]:
    """The path (n, 2N) with every waypoint a certified straight motion can skip removed.

    Greedy: from each kept waypoint, jump to the farthest later one found by doubling the
    jump until the motion check fails (O(n log n) checks). Endpoints are kept. A jump over
    waypoints must clear the obstacles by ``buffer`` [mm] more than certified; the path's
    own edges, already certified, are kept as they are.
    """
    path = np.atleast_2d(np.asarray(path, dtype=float))
    kept = [0]
    i = 0
    last = len(path) - 1
    while i < last:
        if i + 1 == last or problem.motion_is_free(path[i], path[last], buffer):
            kept.append(last)
            break
        best, jump = i + 1, 1
        while i + 2 * jump <= last and problem.motion_is_free(path[i], path[i + 2 * jump],
                                                              buffer):  # fmt: skip
            jump *= 2
            best = i + jump
        i = best
        kept.append(i)
    return path[kept]


def smooth(
    problem: Problem,
    path: ArrayLike,
    max_speed: float = 0.2,
    shortcut_first: bool = True,
) -> Trajectory:
    """A smooth trajectory through the path (n, 2N) [rad], verified collision-free.

    Args:
        problem: gives the obstacles and the motion-check resolution.
        path: a path whose straight edges are certified free (a planner's waypoints).
        max_speed: the fastest any joint moves [rad/s]; sets the duration.
        shortcut_first: drop skippable waypoints before fitting.
    """
    return smooth_verified(problem, path, max_speed, shortcut_first)[0]


def smooth_verified(
    problem: Problem,
    path: ArrayLike,
    max_speed: float = 0.2,
    shortcut_first: bool = True,
) -> tuple[Trajectory, bool]:
    """:func:`smooth`, and whether the trajectory was verified by :func:`first_collision`
    (True unless the path's own edges were not certified)."""
    if not (math.isfinite(max_speed) and max_speed > 0):
        raise InputError("max_speed", max_speed, "must be a finite number > 0 [rad/s]")
    original = _dedupe(np.atleast_2d(np.asarray(path, dtype=float)))
    if len(original) == 1:
        still = _still(original[0])
        return still, first_collision(problem, still) is None
    certified = shortcut(problem, original) if shortcut_first else original
    points = certified
    for _ in range(MAX_REFITS):
        trajectory = _fit_spline(points, max_speed)
        bad = first_collision(problem, trajectory)
        if bad is None:
            return trajectory, True
        points = _densify(points, trajectory, bad)
    # Blends through the certified waypoints move along exactly the edges that were
    # certified (by the planner or the shortcut), so their check repeats those and passes.
    blend = _fit_blend(certified, max_speed)
    return blend, first_collision(problem, blend) is None


def first_collision(
    problem: Problem, trajectory: Trajectory, samples_per_knot: int = 64
) -> float | None:
    """The first time [s] where the trajectory is not certified free, or None.

    Rest-to-rest blends move along the straight edges between their knots and nowhere else,
    so their image is the polyline: each edge gets the certified motion check as it is.

    A spline is cut into short pieces; each piece's straight chord is checked with the
    certified motion check, with the margin widened by how far the curve can stray from the
    chord: ``h^2/8 max|q''|`` per joint, turned into displacement of the robot's points by
    the motion rates. ``max|q''|`` is taken from the samples at both ends and the middle of
    each piece, with a safety factor 1.5 (the pieces are short against the curve's bends),
    and never below twice the curve's measured distance from the chord at the middle.
    """
    if trajectory.method == "quintic-blend":
        return _first_edge_collision(problem, trajectory)
    n = max(2, samples_per_knot * (len(trajectory.knots) - 1) + 1)
    t = np.linspace(0.0, trajectory.duration, n)
    q = trajectory.angles(t)
    if not (np.all(q >= problem.lower - 1e-12) and np.all(q <= problem.upper + 1e-12)):
        outside = np.any((q < problem.lower - 1e-12) | (q > problem.upper + 1e-12), axis=1)
        return float(t[np.argmax(outside)])
    mid = trajectory.angles(0.5 * (t[1:] + t[:-1]))
    acc = np.abs(trajectory.acceleration(np.concatenate([t, 0.5 * (t[1:] + t[:-1])])))
    acc_ends, acc_mid = acc[:n], acc[n:]
    h = t[1] - t[0]
    peak = np.maximum(np.maximum(acc_ends[:-1], acc_ends[1:]), acc_mid) * 1.5
    # never trust the estimate below what the midpoint shows
    seen = 2.0 * np.abs(mid - 0.5 * (q[:-1] + q[1:]))
    stray = np.maximum(h * h / 8.0 * peak, seen)  # (n - 1, 2N)
    extras = np.sum(motion_rates(problem.robot, q[:-1], q[1:]) * stray, axis=1)
    bad = problem.kernel.first_failing_chord(q, extras, problem.resolution)
    return None if bad < 0 else float(t[bad])


def _first_edge_collision(problem: Problem, trajectory: Trajectory) -> float | None:
    """The start time [s] of the first edge of a blend trajectory that is not certified free
    (or outside the limits, which are convex: the ends decide), or None."""
    points = trajectory.points
    inside = np.all((points >= problem.lower) & (points <= problem.upper), axis=1)
    for i in range(len(points) - 1):
        if not (inside[i] and inside[i + 1] and problem.motion_is_free(points[i], points[i + 1])):
            return float(trajectory.knots[i])
    return None if inside[-1] else float(trajectory.knots[-1])


def sample(problem: Problem, trajectory: Trajectory, samples: int = 201) -> dict[str, list]:
    """The trajectory at evenly spaced times, as SPEC §10's ``trajectory`` object.

    Returns ``{"t": [s], "angles": [[2N]], "cable_length_changes": [[4N]], "tip": [[3]]}``.
    """
    t = trajectory.times(samples)
    q = trajectory.angles(t)
    return {
        "t": t.tolist(),
        "angles": q.tolist(),
        "cable_length_changes": cable_length_changes(problem.robot, q).tolist(),
        "tip": tip(problem.robot, q).tolist(),
    }


def _still(q: NDArray[np.float64]) -> Trajectory:
    points = np.stack([q, q])
    knots = np.array([0.0, 1e-9])
    return Trajectory(knots, points, _Blend(knots, points), "quintic-blend")


def _dedupe(path: NDArray[np.float64]) -> NDArray[np.float64]:
    """Consecutive repeated waypoints removed (a spline cannot pass one point twice)."""
    keep = np.ones(len(path), dtype=bool)
    keep[1:] = np.any(np.abs(np.diff(path, axis=0)) > 1e-12, axis=1)
    return path[keep]


def _densify(points: NDArray, trajectory: Trajectory, bad_time: float) -> NDArray:
    """Split the straight edges around the knot interval that failed at their midpoints.

    The new points lie on the same (certified) polyline, so the refitted spline is pulled
    towards it where it strayed.
    """
    i = int(np.searchsorted(trajectory.knots, bad_time, side="right") - 1)
    split = {j for j in (i - 1, i, i + 1) if 0 <= j < len(points) - 1}
    out = []
    for j in range(len(points) - 1):
        out.append(points[j])
        if j in split:
            out.append(0.5 * (points[j] + points[j + 1]))
    out.append(points[-1])
    return np.array(out)


def _knot_times(points: NDArray[np.float64]) -> NDArray[np.float64]:
    """Chord-length times: proportional to the joint-space distance between points."""
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    steps = np.maximum(steps, 1e-9)
    return np.concatenate([[0.0], np.cumsum(steps)])


def _fit_spline(points: NDArray[np.float64], max_speed: float) -> Trajectory:
    if len(points) < 3:
        return _fit_blend(points, max_speed)
    draft = rebuild(_knot_times(points), points, "quintic-spline")
    speed = np.abs(draft.velocity(np.linspace(0, draft.duration, 40 * len(points)))).max()
    scale = max(speed / max_speed, 1e-12)  # time stretch so the fastest joint hits max_speed
    return rebuild(draft.knots * scale, points, "quintic-spline")


def rebuild(knots: ArrayLike, points: ArrayLike, method: str) -> Trajectory:
    """The trajectory through ``points`` (m, 2N) [rad] at ``knots`` (m,) [s], by ``method``:
    ``"quintic-spline"`` (C4, at rest at both ends) or ``"quintic-blend"``. Rebuilds a saved
    trajectory exactly (plan records keep knots, points and method)."""
    knots = np.asarray(knots, dtype=float)
    points = np.asarray(points, dtype=float)
    if method == "quintic-blend" or len(points) < 3:
        return Trajectory(knots, points, _Blend(knots, points), "quintic-blend")
    if method != "quintic-spline":
        raise InputError("spline.method", method, "must be quintic-spline or quintic-blend")
    at_rest = ([(1, np.zeros(points.shape[1])), (2, np.zeros(points.shape[1]))],) * 2
    spline = make_interp_spline(knots, points, k=5, bc_type=at_rest)
    return Trajectory(knots, points, spline, "quintic-spline")


#: Fastest joint acceleration [rad/s^2] of the rest-to-rest blends (the splines at 0.2 rad/s
#: stay below about 0.5 rad/s^2 on the paper's scenarios): without it a short edge would be
#: a jerk that a real robot, or the physics model, cannot follow.
MAX_BLEND_ACCEL = 0.5


def _fit_blend(points: NDArray[np.float64], max_speed: float) -> Trajectory:
    # a rest-to-rest quintic over a step D in time h peaks at 15/8 D/h in speed and at
    # 10/sqrt(3) D/h^2 in acceleration
    steps = np.abs(np.diff(points, axis=0)).max(axis=1)
    durations = np.maximum(steps * 15 / 8 / max_speed,
                           np.sqrt(10 / math.sqrt(3) * steps / MAX_BLEND_ACCEL))  # fmt: skip
    durations = np.maximum(durations, 1e-9)
    knots = np.concatenate([[0.0], np.cumsum(durations)])
    return Trajectory(knots, points, _Blend(knots, points), "quintic-blend")


@dataclass(frozen=True)
class TrackingResult:
    """The tip following a straight line (paper eq. 21).

    Attributes:
        reached: True when every reference point was reached and the interpolated tip stays
            within ``bound`` of the reference everywhere.
        reason: why not, when not.
        reference_t: reference times [s], shape (steps + 1,).
        reference: reference points [mm], shape (steps + 1, 3).
        trajectory: the interpolated joint motion along the line.
        max_error_mm: max over the samples of |tip(t) - x_r(t)| [mm].
        max_line_error_mm: max distance of the sampled tip from the line [mm].
        bound_mm: the error bound asked for [mm].
    """

    reached: bool
    reason: str
    reference_t: NDArray[np.float64]
    reference: NDArray[np.float64]
    trajectory: Trajectory
    max_error_mm: float
    max_line_error_mm: float
    bound_mm: float


def track(
    problem: Problem,
    q_start: ArrayLike,
    direction: ArrayLike,
    step: float,
    steps: int,
    step_time: float,
    solve,
    bound: float = 0.2,
    samples_per_step: int = 10,
    max_refinements: int = 4,
) -> TrackingResult:
    """Follow ``x_r(t) = x_0 + direction * step * t / step_time`` from the tip at q_start.

    Each reference point is reached from the previous configuration by ``solve(problem)``, a
    function that plans on a :class:`Problem` and returns a :class:`PlanResult` (BAS-APF:
    forward kinematics only); the configurations are interpolated by a quintic spline in
    time, at rest at both ends. Intervals where the interpolated tip strays more than
    ``bound`` [mm] from the reference get a reference point in their middle, up to
    ``max_refinements`` times.

    Args:
        problem: the scene; its goal is the line's first point x_0 [mm].
        q_start: a configuration whose tip is near x_0 [rad], shape (2N,).
        direction: unit vector of the line, shape (3,).
        step: distance [mm] per reference step; steps: number of steps;
        step_time: time [s] per reference step.
        solve: the planner for each reference point.
        bound: error bound [mm] on the interpolated tip.
        samples_per_step: error samples per reference step (>= 10 in SPEC §10's output).
    """
    direction = np.asarray(direction, dtype=float)
    x0 = problem.goal
    ref_t = np.arange(steps + 1) * step_time
    ref = x0 + np.outer(np.arange(steps + 1) * step, direction)

    def reference(t: NDArray) -> NDArray:
        return x0 + np.outer(np.asarray(t) / step_time * step, direction)

    # the sub-problems ask for a tenth of the bound, so interpolation has room
    tight = bound / 10.0
    times = [0.0]
    configs = [np.asarray(q_start, dtype=float)]
    failure = ""

    def reach(t: float, q_from: NDArray) -> NDArray | None:
        sub = Problem(
            problem.robot,
            problem.scene,
            problem.field,
            q_from,
            reference(np.array([t]))[0],
            tight,
            problem.resolution,
        )
        result = solve(sub)
        return result.waypoints[-1] if result.reached else None

    first = reach(0.0, configs[0])
    if first is None:
        failure = "could not settle on the line's first point"
    else:
        configs[0] = first
        for t in ref_t[1:]:
            q = reach(float(t), configs[-1])
            if q is None:
                failure = f"could not reach the reference point at t = {t:g} s"
                break
            times.append(float(t))
            configs.append(q)
    for _ in range(max_refinements + 1):
        knots = np.array(times)
        traj = _still(configs[0]) if len(knots) < 2 else rebuild(knots, configs, "quintic-spline")
        t = np.linspace(
            0.0, knots[-1], max(2, int(round(knots[-1] / step_time)) * samples_per_step + 1)
        )
        err = np.linalg.norm(tip(problem.robot, traj.angles(t)) - reference(t), axis=1)
        worst = err.max()
        if worst <= bound or failure:
            break
        bad_intervals = np.unique(
            np.clip(np.searchsorted(knots, t[err > bound]) - 1, 0, len(knots) - 2)
        )
        new_times, new_configs = list(times), list(configs)
        for i in sorted(bad_intervals, reverse=True):
            mid = 0.5 * (times[i] + times[i + 1])
            q = reach(mid, configs[i])
            if q is None:
                failure = f"could not reach the reference point at t = {mid:g} s"
                break
            new_times.insert(i + 1, mid)
            new_configs.insert(i + 1, q)
        times, configs = new_times, new_configs
    tips = tip(problem.robot, traj.angles(t))
    rel = tips - x0
    line_err = np.linalg.norm(rel - np.outer(rel @ direction, direction), axis=1).max()
    reason = failure
    if not reason and worst > bound:
        reason = f"interpolated tip strays {worst:.3f} mm from the reference (> {bound} mm)"
    if not reason:
        bad = first_collision(problem, traj)
        if bad is not None:
            reason = f"the tracking motion collides at t = {bad:.3f} s"
    return TrackingResult(
        reached=not reason,
        reason=reason,
        reference_t=ref_t,
        reference=ref,
        trajectory=traj,
        max_error_mm=float(worst),
        max_line_error_mm=float(line_err),
        bound_mm=bound,
    )
