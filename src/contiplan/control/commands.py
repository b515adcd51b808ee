"""Cable-length command trajectories for a controller: cable rates, time scaling, resampling.

The paper executes a plan "by sending the cable length to the controller". A controller runs at a
fixed rate and its cable drives have speed and acceleration limits, so the smoothed joint trajectory
``q(tau)`` of a plan (:class:`~contiplan.planning.trajectory.Trajectory`, duration T) is turned into
a command trajectory in three steps:

1. **Cable rates.** Along the plan, the cable length changes ``l(tau) = l(q(tau))``
   (:func:`~contiplan.robot.cables.cable_length_changes`) have the derivatives
   ``dl/dtau = J(q) q'`` and ``d2l/dtau2 = J(q) q'' + q'^T H(q) q'``, with ``q'`` and ``q''``
   the spline's exact derivatives. The Jacobian and Hessian terms are taken as central
   finite differences of ``cable_length_changes`` along the directions ``q'`` and ``q''``
   (directional derivatives, so no full Jacobian is formed); their error is far below 1e-6
   of the values.
2. **Uniform time scaling.** The command at time t is the plan at ``tau = t / s``. Then every
   cable speed is divided by s and every acceleration by s^2, so the smallest slow-down that
   respects the limits is ``s = max(1, v_peak / v_max, sqrt(a_peak / a_max))``, the peaks
   taken over all cables on a dense sampling of the plan (at least 64 samples per knot
   interval). s is then rounded up so that the scaled duration ``s T`` is a whole number of
   control periods: the last command falls exactly on the plan's end. s is never below 1
   (the plan is never sped up). A scaled trajectory starts and ends at rest like the plan.
3. **Resampling and verification.** Commands are the plan at ``t_j = j / rate``,
   j = 0 .. s T rate. The limits are verified on this grid, both with the analytic rates at
   the samples and with the finite differences a controller sees (``(l[j+1] - l[j]) / dt``
   and the second differences over ``dt^2``); if any exceeds a limit (a peak between the
   dense samples), s grows by the excess ratio and the grid is rebuilt.

The command files (CSV, JSON) are made and read by :mod:`contiplan.control.command_files`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.errors import InputError
from contiplan.planning.trajectory import Trajectory
from contiplan.robot.cables import cable_length_changes, straight_cable_lengths
from contiplan.robot.kinematics import DEFAULT_CABLES, Robot
from contiplan.validate import number, positive

#: Finite-difference step [rad] of the directional first derivative of the cable lengths.
FIRST_STEP = 1e-5
#: Finite-difference step [rad] of the directional second derivative (larger: it divides by h^2).
SECOND_STEP = 1e-4
#: Dense samples per knot interval of the plan when looking for the peak cable rates.
SAMPLES_PER_KNOT = 64
#: Rounds of "grow s and re-verify" before giving up (each one fixes the worst excess).
MAX_ROUNDS = 20
#: Relative tolerance of the verification (floating-point noise of the differences).
TOLERANCE = 1e-9
#: Highest control rate accepted [Hz]; beyond it the grid gets unreasonably large.
MAX_RATE_HZ = 100_000.0
#: Most command rows an export may have (a guard against a rate/limit typo).
MAX_ROWS = 10_000_000


@dataclass(frozen=True)
class CableLimits:
    """Limits of the cable drives; None means unlimited.

    Attributes:
        max_speed: the fastest any cable may change length [mm/s].
        max_accel: the largest cable acceleration [mm/s^2].
    """

    max_speed: float | None = None
    max_accel: float | None = None

    def __post_init__(self) -> None:
        for name, unit in (("max_speed", "mm/s"), ("max_accel", "mm/s^2")):
            value = getattr(self, name)
            number(name, value, unit, minimum=0.0, allow_none=True)
            if value is not None:
                object.__setattr__(self, name, float(value))


@dataclass(frozen=True)
class CommandTrajectory:
    """The cable-length commands of a plan at a fixed control rate.

    Attributes:
        rate_hz: control rate [Hz]; commands are ``1 / rate_hz`` apart.
        time_scale: the slow-down s >= 1: command time t is plan time ``t / s``.
        source_duration_s: duration of the plan's trajectory T [s]; the commands last s T.
        t: command times [s], shape (n,), ``j / rate_hz``.
        angles: the plan's configurations at those times, shape (n, dof): the 2N attitude
            angles [rad], after the insertion s [mm] when the robot has a stage (see
            :attr:`insertion_mm` and :attr:`attitude`).
        changes: cable length changes [mm], shape (n, nN), segment-major order (segment-major,
            positive = shortened).
        lengths: absolute cable lengths [mm], shape (n, nN): straight length minus change.
        limits: the limits the commands respect.
        peak_speed: the fastest cable speed of the scaled motion [mm/s] (analytic, dense).
        peak_accel: the largest cable acceleration of the scaled motion [mm/s^2].
        name: the scenario's name (for headers).
        compensated: True when the changes were corrected for gravity by the physics model
            (:func:`contiplan.sim.compensate_export`).
        predicted_max_error_mm: for compensated commands, the max tip error [mm] the
            physics model predicts for them.
        cable_angles: the robot's ``cable_angles`` [deg] (segment 1's holes); None
            means the paper's four.
        insertion: the robot's insertion stage range ``(min, max)`` [mm], or None
            without a stage.
        peak_insertion_speed: the fastest the stage moves in the scaled motion [mm/s]
            (analytic, dense), or None without a stage.
    """

    rate_hz: float
    time_scale: float
    source_duration_s: float
    t: NDArray[np.float64]
    angles: NDArray[np.float64]
    changes: NDArray[np.float64]
    lengths: NDArray[np.float64]
    limits: CableLimits
    peak_speed: float
    peak_accel: float
    name: str = ""
    compensated: bool = False
    predicted_max_error_mm: float | None = None
    cable_angles: tuple[float, ...] | None = None
    insertion: tuple[float, float] | None = None
    peak_insertion_speed: float | None = None

    @property
    def stage(self) -> int:
        """1 when the robot stands on an insertion stage (``angles[:, 0]`` is s), else 0."""
        return 0 if self.insertion is None else 1

    @property
    def insertion_mm(self) -> NDArray[np.float64] | None:
        """The stage's position s [mm] at each command, shape (n,), or None without a stage."""
        return self.angles[:, 0] if self.stage else None

    @property
    def attitude(self) -> NDArray[np.float64]:
        """The attitude angles [rad] at each command, shape (n, 2N) (no s)."""
        return self.angles[:, self.stage :]

    @property
    def duration(self) -> float:
        """Duration of the commands [s], ``s T``."""
        return float(self.t[-1])

    @property
    def n_cables(self) -> int:
        """nN, the number of values per command."""
        return int(self.changes.shape[1])

    @property
    def cables_per_segment(self) -> int:
        """n, the number of cables of each segment."""
        return DEFAULT_CABLES if self.cable_angles is None else len(self.cable_angles)

    @property
    def n_segments(self) -> int:
        """N, the number of segments."""
        return self.n_cables // self.cables_per_segment


# --------------------------------------------------------------------------------------------
# Cable rates along a plan
# --------------------------------------------------------------------------------------------


def cable_rates(
    robot: Robot, trajectory: Trajectory, tau: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Cable speeds [mm/s] and accelerations [mm/s^2] of the plan at plan times tau [s].

    ``dl/dtau = J q'`` and ``d2l/dtau2 = J q'' + q'^T H q'`` (chain rule), each directional
    term a central difference of :func:`cable_length_changes` along ``q'`` or ``q''``. The
    cable lengths do not depend on an insertion stage's s, so the directions leave it out
    (and the steps stay in rad).

    Returns:
        Two arrays of shape (n, nN) for tau of shape (n,).
    """
    tau = np.atleast_1d(np.asarray(tau, dtype=float))
    q = trajectory.angles(tau)
    qd = _bends_only(robot, trajectory.velocity(tau))
    qdd = _bends_only(robot, trajectory.acceleration(tau))
    speed = _directional(robot, q, qd)
    accel = _directional(robot, q, qdd) + _second_directional(robot, q, qd)
    return speed, accel


def _bends_only(robot: Robot, d: NDArray[np.float64]) -> NDArray[np.float64]:
    """Joint-space directions d (..., dof) without their insertion part (J's column for s
    is zero): as they are without a stage."""
    if not robot.stage:
        return d
    d = d.copy()
    d[..., : robot.stage] = 0.0
    return d


def _unit(d: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Unit directions and their norms; a zero direction stays zero (its rate is zero)."""
    norm = np.linalg.norm(d, axis=-1, keepdims=True)
    return d / np.where(norm > 0, norm, 1.0), norm


def _directional(robot: Robot, q: NDArray, d: NDArray) -> NDArray[np.float64]:
    # stepping a fixed distance in joint space along the unit direction keeps the
    # difference's rounding and truncation errors independent of how fast the plan moves
    u, norm = _unit(d)
    h = FIRST_STEP
    plus = cable_length_changes(robot, q + h * u)
    minus = cable_length_changes(robot, q - h * u)
    return (plus - minus) / (2 * h) * norm


def _second_directional(robot: Robot, q: NDArray, d: NDArray) -> NDArray[np.float64]:
    u, norm = _unit(d)
    h = SECOND_STEP
    plus = cable_length_changes(robot, q + h * u)
    mid = cable_length_changes(robot, q)
    minus = cable_length_changes(robot, q - h * u)
    return (plus - 2 * mid + minus) / (h * h) * norm**2


# --------------------------------------------------------------------------------------------
# Time scaling and resampling
# --------------------------------------------------------------------------------------------


def command_trajectory(
    robot: Robot,
    trajectory: Trajectory,
    rate_hz: float,
    limits: CableLimits | None = None,
    name: str = "",
) -> CommandTrajectory:
    """The plan's cable-length commands at ``rate_hz``, slowed down to respect ``limits``.

    Uniform time scaling (see the module docstring): ``s = max(1, v_peak / v_max,
    sqrt(a_peak / a_max))`` from the analytic cable rates on a dense sampling of the plan,
    rounded up to a whole number of control periods, then verified on the command grid
    (analytic rates and the grid's finite differences) and grown while that shows an excess.

    Args:
        robot: the plan's robot.
        trajectory: the plan's smoothed trajectory, at rest at both ends.
        rate_hz: control rate [Hz], > 0.
        limits: cable speed [mm/s] and acceleration [mm/s^2] limits; default none.
        name: the scenario's name, kept for headers.
    """
    positive("rate_hz", rate_hz, "Hz")
    if rate_hz > MAX_RATE_HZ:
        raise InputError("rate_hz", rate_hz, f"must be <= {MAX_RATE_HZ:g} Hz")
    limits = limits or CableLimits()
    duration = trajectory.duration
    dense = np.linspace(0.0, duration, SAMPLES_PER_KNOT * max(1, len(trajectory.knots) - 1) + 1)
    speed, accel = cable_rates(robot, trajectory, dense)
    scale = max(1.0, _needed_scale(np.abs(speed).max(), np.abs(accel).max(), limits))
    for _ in range(MAX_ROUNDS):
        intervals = _intervals(scale, duration, rate_hz)
        scale = intervals / (duration * rate_hz)  # rounded up to whole control periods
        t = np.arange(intervals + 1) / rate_hz
        tau = np.minimum(t / scale, duration)
        grid_speed, grid_accel = cable_rates(robot, trajectory, tau)
        changes = cable_length_changes(robot, trajectory.angles(tau))
        excess = _excess(changes, grid_speed / scale, grid_accel / scale**2, rate_hz, limits)
        if excess <= 1.0 + TOLERANCE:
            break
        scale *= excess * (1.0 + 1e-6)
    else:
        raise InputError("limits", limits, "could not be met by time scaling (check the values)")
    peak_speed = max(np.abs(speed).max(), np.abs(grid_speed).max()) / scale
    peak_accel = max(np.abs(accel).max(), np.abs(grid_accel).max()) / scale**2
    stage_speed = None
    if robot.stage:
        stage_rate = trajectory.velocity(np.concatenate([dense, tau]))[:, 0]
        stage_speed = float(np.abs(stage_rate).max()) / scale
    return CommandTrajectory(
        rate_hz=float(rate_hz),
        time_scale=float(scale),
        source_duration_s=duration,
        t=t,
        angles=trajectory.angles(tau),
        changes=changes,
        lengths=straight_cable_lengths(robot) - changes,
        limits=limits,
        peak_speed=float(peak_speed),
        peak_accel=float(peak_accel),
        name=name,
        cable_angles=robot.cable_angles,
        insertion=robot.insertion,
        peak_insertion_speed=stage_speed,
    )


def _needed_scale(v_peak: float, a_peak: float, limits: CableLimits) -> float:
    """The slow-down that brings the peaks down to the limits (speed ~ 1/s, accel ~ 1/s^2)."""
    scale = 1.0
    if limits.max_speed is not None:
        scale = max(scale, v_peak / limits.max_speed)
    if limits.max_accel is not None:
        scale = max(scale, math.sqrt(a_peak / limits.max_accel))
    return scale


def _intervals(scale: float, duration: float, rate_hz: float) -> int:
    """Control periods of the scaled motion: at least one, rounded up (never faster)."""
    periods = scale * duration * rate_hz
    count = max(1, math.ceil(periods - 1e-9 * max(1.0, periods)))
    if count > MAX_ROWS:
        raise InputError(
            "rate_hz", rate_hz, f"gives {count} commands (> {MAX_ROWS}); lower the rate or limits"
        )
    return count


def _excess(
    changes: NDArray, speed: NDArray, accel: NDArray, rate_hz: float, limits: CableLimits
) -> float:
    """The factor by which s must grow for the grid to respect the limits (1 when it does).

    Both what the plan does at the samples (analytic rates) and what a controller sees
    (first and second differences of the commands) are checked.
    """
    excess = 1.0
    if limits.max_speed is not None:
        seen = np.abs(np.diff(changes, axis=0)) * rate_hz
        peak = max(np.abs(speed).max(), seen.max(initial=0.0))
        excess = max(excess, peak / limits.max_speed)
    if limits.max_accel is not None:
        seen = np.abs(np.diff(changes, 2, axis=0)) * rate_hz**2
        peak = max(np.abs(accel).max(), seen.max(initial=0.0))
        excess = max(excess, math.sqrt(peak / limits.max_accel))
    return excess


def grid_rates(commands: CommandTrajectory) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """What a controller sees: finite-difference speeds [mm/s], shape (n-1, nN), and
    accelerations [mm/s^2], shape (n-2, nN), of the commanded changes."""
    dt = 1.0 / commands.rate_hz
    return np.diff(commands.changes, axis=0) / dt, np.diff(commands.changes, 2, axis=0) / dt**2


# --------------------------------------------------------------------------------------------
# Plans in
# --------------------------------------------------------------------------------------------


def commands_from_plan(
    path: str | os.PathLike,
    rate_hz: float,
    limits: CableLimits | None = None,
    allow_failed: bool = False,
) -> CommandTrajectory:
    """The command trajectory of a plan saved by ``contiplan plan --json``.

    A plan whose status is not ``reached`` is refused (InputError naming the plan) unless
    ``allow_failed``: its trajectory may not have been verified collision-free.
    """
    from contiplan.io.records import read_plan

    scenario, record, trajectory = read_plan(path)
    if record.get("status") != "reached" and not allow_failed:
        reason = record.get("reason") or "no reason given"
        raise InputError(
            "plan", str(path), f"did not reach its goal ({reason}); refusing to drive it"
        )
    return command_trajectory(scenario.robot, trajectory, rate_hz, limits, scenario.name)
