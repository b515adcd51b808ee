"""From a jagged waypoint path to a smooth, timed, verified trajectory; tip tracking.

``shortcut`` drops the waypoints a certified straight motion can skip; ``smooth`` fits a
quintic spline in time through what is left (C4, at rest at both ends: velocity and
acceleration zero) and verifies it against the obstacles along its whole length. Where the
spline strays into an obstacle it is refitted through more points of the certified straight
edges; if that never clears, the trajectory falls back to rest-to-rest quintic blends along
those edges, whose image is the certified polyline itself, so a certified path always comes
back as a verified trajectory. ``track`` follows the scenario's straight line with the tip
(paper eq. 21).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.planning.problem import PlanResult, Problem
from contiplan.planning.trajectory import (
    Trajectory,
    dedupe,
    fit_blend,
    fit_spline,
    joint_units,
    rebuild,
    still,
)
from contiplan.robot.kinematics import Robot, motion_rates, tip
from contiplan.validate import positive

#: Rounds of refitting with more waypoints before falling back to rest-to-rest blends.
MAX_REFITS = 6

#: How far [rad] inside the joint limits tracking plans its reference configurations, so that
#: the spline through those that rest on a limit does not overshoot it.
LIMIT_ROOM = 0.01

#: Clearance [mm], beyond the certified one, that a shortcut must keep from the obstacles:
#: room for the spline through the shortcut's corners to stray from its chords.
SHORTCUT_BUFFER = 0.0


def shortcut(
    problem: Problem, path: ArrayLike, buffer: float = SHORTCUT_BUFFER
) -> NDArray[np.float64]:
    """The path (n, dof) with every waypoint a certified straight motion can skip removed.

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
    """A smooth trajectory through the path (n, dof), verified collision-free.

    Args:
        problem: gives the obstacles and the motion-check resolution.
        path: a path whose straight edges are certified free (a planner's waypoints).
        max_speed: the fastest any joint moves [rad/s]; sets the duration. An insertion
            stage's s counts in units of the robot's length
            (:func:`~contiplan.planning.trajectory.joint_units`): it moves at up to
            ``max_speed * total_length`` [mm/s].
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
    positive("max_speed", max_speed, "rad/s")
    original = dedupe(np.atleast_2d(np.asarray(path, dtype=float)))
    if len(original) == 1:
        motionless = still(original[0])
        return motionless, first_collision(problem, motionless) is None
    certified = shortcut(problem, original) if shortcut_first else original
    units = joint_units(problem.robot)
    points = certified
    for _ in range(MAX_REFITS):
        trajectory = fit_spline(points, max_speed, units)
        bad = first_collision(problem, trajectory)
        if bad is None:
            return trajectory, True
        points = _densify(points, trajectory, bad)
    # Blends through the certified waypoints move along exactly the edges that were
    # certified (by the planner or the shortcut), so their check repeats those and passes.
    blend = fit_blend(certified, max_speed, units)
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
    stray = np.maximum(h * h / 8.0 * peak, seen)  # (n - 1, dof)
    extras = np.sum(motion_rates(problem.robot, q[:-1], q[1:]) * stray, axis=1)
    bad = problem.kernel.first_failing_chord(q, extras, problem.resolution)
    return None if bad < 0 else float(t[bad])


def _within_limits(robot: Robot, room: float) -> Robot:
    """The robot with its angle limits moved ``room`` [rad] inwards (at most a quarter of
    each range): the spline through configurations that rest on a limit overshoots it a
    little, and the certified check refuses the smallest excursion."""
    lo, hi = np.asarray(robot.angle_min), np.asarray(robot.angle_max)
    inset = np.minimum(room, (hi - lo) / 4.0)
    return dataclasses.replace(robot, angle_min=tuple(lo + inset), angle_max=tuple(hi - inset))


def _outside_limits(
    problem: Problem, trajectory: Trajectory, samples_per_knot: int = 64
) -> float | None:
    """The first time [s], sampled as :func:`first_collision` samples, where the trajectory
    leaves the joint limits, or None where it stays within them."""
    n = max(2, samples_per_knot * (len(trajectory.knots) - 1) + 1)
    t = np.linspace(0.0, trajectory.duration, n)
    q = trajectory.angles(t)
    out = np.any((q < problem.lower - 1e-12) | (q > problem.upper + 1e-12), axis=1)
    return float(t[np.argmax(out)]) if out.any() else None


def _first_edge_collision(problem: Problem, trajectory: Trajectory) -> float | None:
    """The start time [s] of the first edge of a blend trajectory that is not certified free
    (or outside the limits, which are convex: the ends decide), or None."""
    points = trajectory.points
    inside = np.all((points >= problem.lower) & (points <= problem.upper), axis=1)
    for i in range(len(points) - 1):
        if not (inside[i] and inside[i + 1] and problem.motion_is_free(points[i], points[i + 1])):
            return float(trajectory.knots[i])
    return None if inside[-1] else float(trajectory.knots[-1])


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
    solve: Callable[[Problem], PlanResult],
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
        q_start: a configuration whose tip is near x_0, shape (dof,).
        direction: unit vector of the line, shape (3,).
        step: distance [mm] per reference step; steps: number of steps;
        step_time: time [s] per reference step.
        solve: the planner for each reference point.
        bound: error bound [mm] on the interpolated tip.
        samples_per_step: error samples per reference step (at least 10 in ``track --json``).
    """
    direction = np.asarray(direction, dtype=float)
    x0 = problem.goal
    ref_t = np.arange(steps + 1, dtype=np.float64) * step_time
    ref = x0 + np.outer(np.arange(steps + 1) * step, direction)

    def reference(t: NDArray) -> NDArray:
        return x0 + np.outer(np.asarray(t) / step_time * step, direction)

    # the sub-problems ask for a tenth of the bound, so interpolation has room
    tight = bound / 10.0
    times = [0.0]
    configs = [np.asarray(q_start, dtype=float)]
    failure = ""

    inner = _within_limits(problem.robot, LIMIT_ROOM)

    def reach(t: float, q_from: NDArray) -> NDArray | None:
        # the margin too: the tracking motion is certified against it at the end
        sub = Problem(
            inner,
            problem.scene,
            problem.field,
            q_from,
            reference(np.array([t]))[0],
            tight,
            problem.resolution,
            margin=problem.margin,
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
        traj = still(configs[0]) if len(knots) < 2 else rebuild(knots, configs, "quintic-spline")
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
    outside = None if reason else _outside_limits(problem, traj)
    if outside is not None:
        reason = f"the interpolated tracking motion leaves the joint limits at t = {outside:.3f} s"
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
