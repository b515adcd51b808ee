"""The figures of a plan, measured once: :func:`measure_plan` makes its
:class:`~contiplan.planning.report.PlanReport` from what the planning and the verification
produced, and the path measures it is made of.

Each figure keeps the sampling it has always had, so that reports stay comparable from one
release to the next: the trajectory's clearance every :data:`CLEARANCE_STEP` rad of its
fastest joint, its tip's path every ``0.01`` rad, its peak speed and joint length at
``max(200, 40 x knots)`` times; the fastest-joint estimate that sets the first two is made
once for both.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from contiplan.planning.dense_check import dense_path
from contiplan.planning.problem import PlanResult, Problem
from contiplan.planning.report import (
    FAILED,
    REACHED,
    UNVERIFIED,
    Delivered,
    PlanReport,
    RawPath,
    ShapeDeviation,
    Verification,
)
from contiplan.planning.shape_deviation import path_deviation, trajectory_deviation
from contiplan.planning.trajectory import Trajectory, joint_units
from contiplan.robot.kinematics import Robot, tip

#: Largest joint move [rad] between the samples of :func:`trajectory_clearance`.
CLEARANCE_STEP = 0.005
#: Fewest and most samples of :func:`trajectory_clearance`.
CLEARANCE_SAMPLES = (201, 4001)
#: Largest joint move [rad] between the samples of the tip's path.
TIP_STEP = 0.01
#: Most samples of :func:`trajectory_tip_path`.
TIP_SAMPLES = 20_000
#: Times at which the fastest joint is estimated, to space the samples of the others.
SPEED_SAMPLES = 200
#: Times per knot (at least :data:`SPEED_SAMPLES`) of the peak speed and the joint length.
PEAK_SAMPLES_PER_KNOT = 40


def measure_plan(
    problem: Problem,
    result: PlanResult,
    trajectory: Trajectory,
    trajectory_certified: bool,
    speed_limit: float,
) -> PlanReport:
    """The report of a plan: ``result`` the planner's (checked by
    :func:`contiplan.planning.problem.finish`), ``trajectory`` the smoothed motion,
    ``trajectory_certified`` its verification, ``speed_limit`` [rad/s] the joint speed it
    was timed with."""
    verification = Verification(
        path_certified=result.reached,  # finish certified it, or did not call it reached
        tip_error_mm=result.tip_error_mm,
        tolerance_mm=problem.tolerance,
        trajectory_certified=bool(trajectory_certified),
        margin_mm=problem.margin,
    )
    reason = UNVERIFIED if result.reached and not trajectory_certified else result.reason
    return PlanReport(
        status=REACHED if verification.delivered else FAILED,
        reason=reason,
        raw=RawPath(
            waypoints=int(len(result.waypoints)),
            tip_path_mm=tip_path_length(problem.robot, result.waypoints),
            joint_path_rad=joint_path_length(result.waypoints, problem.robot),
            min_clearance_mm=result.min_clearance_mm,
            tip_error_mm=result.tip_error_mm,
        ),
        delivered=_delivered(problem, trajectory, speed_limit),
        verification=verification,
        shape_deviation=_deviation(problem.robot, result, trajectory, verification.delivered),
    )


def _delivered(problem: Problem, trajectory: Trajectory, speed_limit: float) -> Delivered:
    robot = problem.robot
    estimate = fastest_joint_speed(robot, trajectory, SPEED_SAMPLES)
    dense = max(SPEED_SAMPLES, PEAK_SAMPLES_PER_KNOT * len(trajectory.knots))
    peak = estimate if dense == SPEED_SAMPLES else fastest_joint_speed(robot, trajectory, dense)
    return Delivered(
        method=trajectory.method,
        knots=int(len(trajectory.knots)),
        duration_s=float(trajectory.duration),
        speed_limit_rad_s=float(speed_limit),
        peak_joint_speed_rad_s=peak,
        tip_path_mm=trajectory_tip_path(robot, trajectory, estimate),
        joint_path_rad=joint_path_length(trajectory.angles(trajectory.times(dense)), robot),
        min_clearance_mm=trajectory_clearance(problem, trajectory, estimate),
    )


def _deviation(
    robot: Robot, result: PlanResult, trajectory: Trajectory, delivered: bool
) -> ShapeDeviation | None:
    """Of the trajectory the user gets, else of the planner's path; None without a stage."""
    if not robot.stage:
        return None
    if delivered:
        found = trajectory_deviation(robot, trajectory)
    else:
        found = path_deviation(robot, result.waypoints)
    return ShapeDeviation(found.mean, found.max)


def fastest_joint_speed(robot: Robot, trajectory: Trajectory, samples: int) -> float:
    """The fastest joint speed [rad/s] of the trajectory at ``samples`` evenly spaced times
    (a stage's s in robot lengths per second)."""
    units = joint_units(robot)
    rates = np.abs(trajectory.velocity(trajectory.times(samples)))
    return float((rates if units is None else rates / units).max())


def trajectory_clearance(
    problem: Problem, trajectory: Trajectory, speed: float | None = None
) -> float:
    """Lowest clearance [mm] of the trajectory's configurations, sampled every
    :data:`CLEARANCE_STEP` rad of the fastest joint (``speed`` [rad/s], estimated at
    :data:`SPEED_SAMPLES` times when not given), within :data:`CLEARANCE_SAMPLES`; +inf
    without obstacles."""
    if speed is None:
        speed = fastest_joint_speed(problem.robot, trajectory, SPEED_SAMPLES)
    fewest, most = CLEARANCE_SAMPLES
    samples = int(np.clip(np.ceil(speed * trajectory.duration / CLEARANCE_STEP) + 1, fewest, most))
    return float(problem.clearances(trajectory.angles(trajectory.times(samples))).min())


def trajectory_tip_path(robot: Robot, trajectory: Trajectory, speed: float | None = None) -> float:
    """Length [mm] of the tip's path along a timed trajectory, sampled so that no joint
    moves more than about :data:`TIP_STEP` [rad] between samples (``speed`` [rad/s] the
    fastest joint's, estimated at :data:`SPEED_SAMPLES` times when not given)."""
    if speed is None:
        speed = fastest_joint_speed(robot, trajectory, SPEED_SAMPLES)
    samples = int(np.clip(np.ceil(speed * trajectory.duration / TIP_STEP), 2, TIP_SAMPLES))
    tips = tip(robot, trajectory.angles(trajectory.times(samples + 1)))
    return float(np.linalg.norm(np.diff(tips, axis=0), axis=1).sum())


def tip_path_length(robot: Robot, waypoints: NDArray[np.float64], step: float = TIP_STEP) -> float:
    """Length [mm] of the tip's path along the straight joint-space edges of a path (n, dof).

    Each edge is cut so that no joint moves more than ``step`` [rad] between samples (a
    stage's s counted in robot lengths, :func:`contiplan.planning.trajectory.joint_units`).
    """
    path = np.atleast_2d(waypoints)
    if len(path) < 2:
        return 0.0
    tips = tip(robot, dense_path(path, step, joint_units(robot)))
    return float(np.linalg.norm(np.diff(tips, axis=0), axis=1).sum())


def joint_path_length(waypoints: NDArray[np.float64], robot: Robot | None = None) -> float:
    """Euclidean length [rad] of a joint-space path (n, dof); with a robot on a stage, its
    s counted in robot lengths (:func:`contiplan.planning.trajectory.joint_units`)."""
    path = np.atleast_2d(waypoints)
    units = None if robot is None else joint_units(robot)
    steps = np.diff(path, axis=0) if units is None else np.diff(path, axis=0) / units
    return float(np.linalg.norm(steps, axis=1).sum())
