"""The excitation: a slow, collision-free motion through the robot's workspace, to record.

Calibration compares the tip a tracker measured with the tip the model predicts for the
same cable commands; the commands should therefore bend every segment by small and large
angles in every direction, in many combinations, slowly enough that the robot is at rest
at every instant (the model's prediction is quasi-static). :func:`excitation` makes it:

1. **Waypoints.** Every ``WAYPOINT_SPACING_S`` of the duration, each segment's bend sits
   on a Lissajous curve: its direction gamma_i swings about the start's by up to
   ``GAMMA_SWEEP`` of its range, ``S (i + 2)`` half periods of a sine (the first
   segment up first, the second down, ...; gamma cannot wrap round), its bend beta_i swings
   between ``BEND_LOW`` and 1 of the segment's amplitude (``BEND_AMPLITUDE`` rad, or less
   where the joint limits say so) ``S (i + 1.5)`` times (S sweeps, one every
   ``SWEEP_S`` of the duration); the bending vectors
   ``beta_i (cos gamma_i, sin gamma_i)`` grow from the scenario's start configuration
   and shrink back to it under a smooth envelope, after and before HOLD_S at rest there.
2. **Certified.** Every waypoint is pulled towards the start until the straight motion
   from the start to it is certified free by the margin, the pull smoothed over its
   neighbours (SMOOTHING) so that the motion stays smooth; where the straight motion from
   one waypoint to the next, or the quintic spline through them at their own times
   (verified like any plan's trajectory, :func:`contiplan.planning.smoothing.first_collision`),
   comes too close, the waypoints around are pulled in further (REFIT_PULL) and it is
   tried again. After MAX_REFITS tries the motion goes out to every waypoint and back to
   the start along certified straight motions instead, stopping at each.
3. **Commands.** The trajectory's cable commands are made as ``contiplan export`` makes
   them (:func:`contiplan.control.commands.command_trajectory`), at the control rate, within
   cable speed and acceleration limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from contiplan.control.commands import CableLimits, CommandTrajectory, command_trajectory
from contiplan.errors import InputError
from contiplan.io.scenario import Scenario
from contiplan.planning.problem import Problem
from contiplan.planning.smoothing import first_collision, smooth_verified
from contiplan.planning.trajectory import Trajectory, rebuild

#: Default duration [s] of an excitation, and the shortest accepted.
DURATION_S = 60.0
MIN_DURATION_S = 10.0
#: Time [s] between two waypoints of the Lissajous curve: close enough that the spline
#: through them stays near their certified straight edges.
WAYPOINT_SPACING_S = 0.5
#: The joint speed [rad/s] of the certified blends (the fallback) before they are slowed
#: down to the duration (a uniform slow-down keeps the curve, and so its verification).
FIT_SPEED = 1.0
#: The largest bend [rad] of a segment, and the smallest, as a fraction of it, it swings to.
BEND_AMPLITUDE = 0.8
BEND_LOW = 0.15
#: One sweep of the Lissajous curve every SWEEP_S of the duration (at least one): more sweeps
#: visit more combinations of the segments' bends; a sweep's length keeps the motion as slow
#: in a short excitation as in a long one.
SWEEP_S = 30.0
#: The part of the duration over which the motion grows from the start and shrinks back.
RAMP = 0.1
#: How long [s] the robot rests at the start configuration before the motion and after it
#: (a tenth of the duration at most): the tracker sees it settled.
HOLD_S = 3.0
#: How much of the gamma range (a fraction of its half width) the sweep covers.
GAMMA_SWEEP = 0.95
#: Clearance [mm] the excitation keeps from the obstacles beyond the scenario's margin: an
#: uncalibrated robot can be this far from where its model puts it.
MARGIN_MM = 10.0
#: Fractions of a waypoint's way from the start tried, largest first, until it is free.
SHRINK = (1.0, 0.8, 0.6, 0.4, 0.2, 0.0)
#: Refits of the spline at most, each pulling the targets near where it strayed in by
#: REFIT_PULL; after them the motion comes to rest at every waypoint (certified blends).
MAX_REFITS = 12
REFIT_PULL = 0.7
#: Waypoints over which the reach towards the targets is smoothed (each side).
SMOOTHING = 6


@dataclass(frozen=True)
class Excitation:
    """An excitation motion and its cable commands.

    Attributes:
        waypoints: the certified waypoints, shape (m, dof).
        trajectory: the smooth motion through them, verified collision-free, lasting at
            least the duration asked for.
        commands: its cable commands at the control rate (as ``contiplan export``).
        margin_mm: the clearance the motion keeps from the obstacles [mm].
        min_clearance_mm: the lowest clearance of the waypoint path [mm] (edges included).
        shrunk: how many waypoints were pulled towards the start to stay free.
    """

    waypoints: NDArray[np.float64]
    trajectory: Trajectory
    commands: CommandTrajectory
    margin_mm: float
    min_clearance_mm: float
    shrunk: int


def _ray_reach(problem: Problem, targets: NDArray[np.float64]) -> NDArray[np.float64]:
    """For every target (m, dof), the largest fraction of SHRINK such that the straight
    motion from the start (``targets[0]``) that far towards it is certified free, (m,)."""
    start = targets[0]
    out = np.zeros(len(targets))
    for j, target in enumerate(targets):
        for fraction in SHRINK:
            if problem.motion_is_free(start, start + fraction * (target - start)):
                out[j] = fraction
                break
    return out


def _smoothed(reach: NDArray[np.float64], width: int = SMOOTHING) -> NDArray[np.float64]:
    """A profile at most ``reach`` (m,) that changes gradually: the lowest value within
    ``width`` of each point, then averaged over the same window (each average is of values
    no higher than the point's own)."""
    m = len(reach)
    low = np.array([reach[max(0, j - width) : j + width + 1].min() for j in range(m)])
    return np.array([low[max(0, j - width) : j + width + 1].mean() for j in range(m)])


def lissajous(scenario: Scenario, duration: float) -> NDArray[np.float64]:
    """The excitation's waypoints before any obstacle is considered, shape (m, dof): one
    every WAYPOINT_SPACING_S, the first and last the scenario's start (module docstring)."""
    robot = scenario.robot
    start = np.asarray(scenario.start, dtype=float)
    count = max(20, int(round(duration / WAYPOINT_SPACING_S)))
    t = np.linspace(0.0, 1.0, count + 1)[:, None]  # fraction of the duration
    n = robot.n_segments
    i = np.arange(n)[None, :]
    low, high = robot.angles(robot.lower), robot.angles(robot.upper)
    amplitude = np.minimum(BEND_AMPLITUDE, 0.9 * np.minimum(high[0::2], -low[0::2]))
    first = robot.angles(start)
    sweeps = max(1, round(duration / SWEEP_S))
    # gamma sweeps about the start's (it cannot wrap round), i + 2 half turns of a sine a sweep
    sign = np.where(i % 2 == 0, 1.0, -1.0)
    room = GAMMA_SWEEP * np.minimum(high[1::2] - first[1::2], first[1::2] - low[1::2])
    room = np.where(room > 0.5 * GAMMA_SWEEP * (high[1::2] - low[1::2]), room,
                    0.5 * GAMMA_SWEEP * (high[1::2] - low[1::2]))  # fmt: skip
    gamma = np.clip(first[1::2] + room * np.sin(sign * math.pi * (i + 2) * sweeps * t),
                    low[1::2], high[1::2])  # fmt: skip
    beta = amplitude * (BEND_LOW + (1 - BEND_LOW) * np.sin(math.pi * (i + 1.5) * sweeps * t) ** 2)
    rest = min(HOLD_S / duration, 0.1)  # at rest at the start and at the end
    ramp = np.clip((np.minimum(t, 1 - t) - rest) / RAMP, 0.0, 1.0)
    envelope = ramp**3 * (10 - 15 * ramp + 6 * ramp**2)  # from rest, to rest
    # the bends grow from the start's: blend the bending vectors beta (cos gamma, sin gamma)
    own = first[0::2, None] * np.stack([np.cos(first[1::2]), np.sin(first[1::2])], axis=-1)
    swept = beta[..., None] * np.stack([np.cos(gamma), np.sin(gamma)], axis=-1)
    bend = (1 - envelope[..., None]) * own + envelope[..., None] * swept  # (m, N, 2)
    out = np.repeat(start[None], len(t), axis=0)
    angles = robot.angles(out)
    angles[:, 0::2] = np.hypot(bend[..., 0], bend[..., 1])
    turned = np.arctan2(bend[..., 1], bend[..., 0])
    # where the bend vanishes its direction is the sweep's (no turn of a straight segment)
    angles[:, 1::2] = np.where(angles[:, 0::2] > 1e-9, _nearest(turned, gamma), gamma)
    out[0], out[-1] = start, start
    return np.clip(out, robot.lower, robot.upper)


def _nearest(angle: NDArray[np.float64], reference: NDArray[np.float64]) -> NDArray[np.float64]:
    """``angle`` [rad] plus the multiple of 2 pi that brings it nearest ``reference``."""
    return reference + np.angle(np.exp(1j * (angle - reference)))


def excitation(
    scenario: Scenario,
    duration: float = DURATION_S,
    rate: float = 100.0,
    limits: CableLimits | None = None,
    margin: float = MARGIN_MM,
) -> Excitation:
    """A certified excitation motion of the scenario's robot and its cable commands.

    Args:
        scenario: the robot and its obstacles (the motion starts and ends at its start).
        duration: how long the motion lasts [s] (at least MIN_DURATION_S); cable limits
            may make it longer.
        rate: the commands' rate [Hz].
        limits: cable speed [mm/s] and acceleration [mm/s^2] limits of the commands.
        margin: clearance [mm] kept from the obstacles beyond the scenario's own margin.

    Raises:
        InputError: a duration or margin out of range, or a start that is not free by
            the margin.
    """
    if not (math.isfinite(duration) and duration >= MIN_DURATION_S):
        raise InputError("--duration", duration, f"must be at least {MIN_DURATION_S:g} s")
    if not (math.isfinite(margin) and margin >= 0):
        raise InputError("--margin", margin, "must be a finite number >= 0 [mm]")
    keep = scenario.safety.margin + margin
    problem = Problem.from_scenario(scenario, margin=keep)
    start = np.asarray(scenario.start, dtype=float)
    if not problem.is_free(start):
        clear = problem.clearance(start)
        raise InputError("start.angles", list(scenario.start),
                         f"clears the obstacles by {clear:.3f} mm, not more than the "
                         f"excitation's margin of {keep:g} mm")  # fmt: skip
    targets = lissajous(scenario, duration)
    times = np.linspace(0.0, duration, len(targets))
    limit = _ray_reach(problem, targets)
    reach = _smoothed(limit)
    for _ in range(MAX_REFITS):
        waypoints = targets[0] + reach[:, None] * (targets - targets[0])
        edges = [problem.motion_is_free(a, b) for a, b in zip(waypoints[:-1], waypoints[1:],
                                                               strict=True)]  # fmt: skip
        if all(edges):
            trajectory = rebuild(times, waypoints, "quintic-spline")
            bad = first_collision(problem, trajectory)
            if bad is None:
                break
            where = bad / duration * (len(targets) - 1)  # the target index at that time
        else:
            where = float(edges.index(False)) + 0.5
        # pull the targets around the trouble in, gradually
        near = np.abs(np.arange(len(targets)) - where) <= SMOOTHING
        reach = _smoothed(np.where(near, REFIT_PULL * reach, reach))
    else:
        # rest-to-rest blends along certified rays: to each waypoint and back to the start
        waypoints = np.repeat(targets[:1], 2 * len(targets) - 1, axis=0)
        waypoints[1::2] = targets[0] + limit[1:, None] * (targets[1:] - targets[0])
        trajectory, clear = smooth_verified(problem, waypoints, FIT_SPEED,
                                            shortcut_first=False)  # fmt: skip
        if not clear:
            raise AssertionError("the excitation's certified edges did not verify")
    shrunk = int(np.sum(reach < 1.0 - 1e-12))
    if trajectory.duration < duration:  # the blends' own timing: slow them down
        slow = duration / trajectory.duration
        trajectory = rebuild(trajectory.knots * slow, trajectory.points, trajectory.method)
    commands = command_trajectory(scenario.robot, trajectory, rate, limits,
                                  f"{scenario.name} excitation")  # fmt: skip
    return Excitation(waypoints, trajectory, commands, keep,
                      problem.path_clearance(waypoints), shrunk)  # fmt: skip
