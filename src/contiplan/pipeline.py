"""Scenario in, verified results out: the steps every front end (CLI, demo, bench, the
planning service) shares.

``plan_scenario`` turns a scenario into a problem, plans with the chosen planner and seed,
and smooths the path into a verified trajectory; ``track_scenario`` then follows the
scenario's line with the tip. Their JSON records are :mod:`contiplan.io.records`'.
``fk_record`` and ``ik_record`` are the objects of ``contiplan fk --json`` and
``contiplan ik --json``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from contiplan.errors import InputError
from contiplan.io.scenario import MarginChoice, Scenario, choose_margin
from contiplan.planning.ik import IKOptions, solve_ik
from contiplan.planning.measures import measure_plan
from contiplan.planning.planners import get_planner
from contiplan.planning.problem import PlanResult, Problem
from contiplan.planning.report import PlanReport
from contiplan.planning.smoothing import TrackingResult, smooth_verified, track
from contiplan.planning.trajectory import Trajectory
from contiplan.robot.cables import cable_length_changes
from contiplan.robot.kinematics import disk_centers
from contiplan.validate import number

DEFAULT_PLANNER = "bas-apf"
#: Joint speed limit [rad/s] of the smoothed trajectory.
MAX_JOINT_SPEED = 0.2
#: The posture weight [1/rad^2] of BAS-APF while tracking (see BasApfOptions).
TRACKING_POSTURE_WEIGHT = 1.0


@dataclass(frozen=True)
class PlanOutcome:
    """A plan and what was made of it.

    Attributes:
        scenario: the scenario planned.
        problem: the problem the planner saw.
        planner: the planner's name; seed: the seed of its generator.
        options: the planner's options (a frozen dataclass).
        result: the planner's result.
        trajectory: the smoothed, verified trajectory along the result's waypoints.
        trajectory_clear: True when the trajectory was verified collision-free.
        smoothing_time_s: wall time [s] of the shortcut, the smoothing and the trajectory's
            verification (after ``result.planning_time_s``).
        wall_time_s: wall time [s] of the whole of :func:`plan_scenario`: building the
            problem, planning, the check of the planner's path and its lowest clearance,
            smoothing and verification (None when not measured).
        max_joint_speed: the joint speed limit [rad/s] the trajectory was timed with: a
            spline is stretched in time until its fastest joint peaks at exactly this speed;
            rest-to-rest blends take each edge as fast as this speed and
            :data:`~contiplan.planning.trajectory.MAX_BLEND_ACCEL` allow.
        margin: the safety margin asked for and where it came from (the margin used is
            ``problem.margin``).
    """

    scenario: Scenario
    problem: Problem
    planner: str
    seed: int
    options: Any
    result: PlanResult
    trajectory: Trajectory
    trajectory_clear: bool
    smoothing_time_s: float = 0.0
    max_joint_speed: float = MAX_JOINT_SPEED
    wall_time_s: float | None = None
    margin: MarginChoice = MarginChoice(None, "scenario")

    @functools.cached_property
    def report(self) -> PlanReport:
        """The plan's report: both motions' figures and the verification, what every front
        end writes; measured once, when first read (after :func:`plan_scenario`'s timing,
        and never for a caller that does not read it)."""
        return measure_plan(self.problem, self.result, self.trajectory, self.trajectory_clear,
                            self.max_joint_speed)  # fmt: skip

    @property
    def reached(self) -> bool:
        """True when the user gets a verified trajectory to the goal (the report's
        ``verification.delivered``, known without measuring it)."""
        return self.result.reached and self.trajectory_clear

    @property
    def total_time_s(self) -> float:
        """What the user waited for [s]: :attr:`wall_time_s`, else planning and smoothing
        together."""
        if self.wall_time_s is not None:
            return self.wall_time_s
        return self.result.planning_time_s + self.smoothing_time_s


def plan_scenario(
    scenario: Scenario,
    planner: str | None = None,
    seed: int | None = None,
    overrides: Mapping[str, Any] | None = None,
    margin: float | str | None = None,
) -> PlanOutcome:
    """Plan a scenario. Precedence: arguments > the scenario's ``[planner]`` table > defaults.

    Args:
        scenario: the scenario.
        planner: planner name; default the table's ``name``, else ``bas-apf``.
        seed: seed of the planner's ``numpy.random.Generator``; default the table's, else 0.
        overrides: planner options that win over the table's.
        margin: safety margin [mm], or "calibrated" (the scenario's calibration's held-out
            error plus the tracker's noise); default the scenario's ``[safety]`` margin.

    The table's options are those of the table's planner: they apply only when that is the
    planner used (``--planner`` naming another one does not inherit them).
    """
    table = dict(scenario.planner)
    table_name = table.pop("name", None) or DEFAULT_PLANNER
    name = planner or table_name
    table_seed = table.pop("seed", 0)
    if name != table_name:
        table = {}
    seed = table_seed if seed is None else seed
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError("seed", seed, "must be a whole number >= 0")
    spec = get_planner(name)
    options = spec.make_options(table, overrides or {})
    choice = choose_margin(scenario, margin, "margin")
    began = time.perf_counter()
    problem = Problem.from_scenario(scenario, margin=choice.value)
    result = spec.plan(problem, options, np.random.default_rng(seed))
    started = time.perf_counter()
    trajectory, clear = smooth_verified(problem, result.waypoints, max_speed=MAX_JOINT_SPEED,
                                        shortcut_first=spec.shortcut)  # fmt: skip
    ended = time.perf_counter()
    return PlanOutcome(scenario, problem, name, seed, options, result, trajectory, clear,
                       ended - started, MAX_JOINT_SPEED, ended - began, choice)  # fmt: skip


def track_scenario(outcome: PlanOutcome, bound: float = 0.2) -> TrackingResult | None:
    """Follow the scenario's tracking line from the end of a reached plan (paper eq. 21).

    None when the scenario has no ``[tracking]`` table. Each reference point is reached by
    BAS-APF from the previous configuration, with a posture term that spends the redundancy
    close to where the robot is, and a generator seeded from the plan's seed.
    """
    tracking = outcome.scenario.tracking
    if tracking is None:
        return None
    spec = get_planner("bas-apf")
    # each step stays close to the last configuration: the posture term, escapes towards
    # virtual goals rather than a tree search to some other solution of the IK
    options = spec.make_options({"posture_weight": TRACKING_POSTURE_WEIGHT, "fallback": False,
                                 "max_escapes": 100, "patience": 200})  # fmt: skip
    rng = np.random.default_rng([outcome.seed, 1])
    return track(
        outcome.problem,
        outcome.result.waypoints[-1],
        tracking.direction,
        tracking.step,
        tracking.steps,
        tracking.step_time,
        solve=lambda sub: spec.plan(sub, options, rng),
        bound=bound,
    )


def fk_record(scenario: Scenario, angles: Any, field: str = "--angles") -> dict[str, Any]:
    """The object of ``contiplan fk --json`` for one configuration (2N,) [rad] of the
    scenario's robot: tip and disk centres [mm], cable-length changes [mm], the clearance
    [mm] of the body (None without obstacles) and of the disk centres alone.

    Raises:
        InputError: ``angles`` is not a configuration of the robot (its count), named
            ``field``.
    """
    return fk_records(scenario, [angles], [field])[0]


def fk_records(
    scenario: Scenario, configurations: Sequence[Any], fields: Sequence[str]
) -> list[dict[str, Any]]:
    """:func:`fk_record` of each configuration, the problem built once; ``fields`` name
    them in errors."""
    robot = scenario.robot
    qs = [robot.check_configuration(np.asarray(a, dtype=float), f)
          for a, f in zip(configurations, fields, strict=True)]  # fmt: skip
    problem = Problem.from_scenario(scenario)
    disks_only = dataclasses.replace(robot, collision="disks", self_collision=False)
    disks_problem = (
        problem if disks_only == robot else dataclasses.replace(problem, robot=disks_only)
    )
    out = []
    for q in qs:
        centers = disk_centers(robot, q)
        clearance = _finite(problem.clearance(q))
        out.append({
            "scenario": scenario.name,
            "angles": q,
            "within_limits": bool(np.all((q >= robot.lower) & (q <= robot.upper))),
            "tip": centers[-1],
            "disk_centers": centers,
            "cable_length_changes": cable_length_changes(robot, q),
            "clearance_mm": clearance,
            "free": None if clearance is None else clearance > 0,
            "collision": robot.collision,
            "clearance_disks_mm": _finite(disks_problem.clearance(q)),
        })  # fmt: skip
    return out


def ik_record(scenario: Scenario, seed: int | None, tolerance: float | None) -> dict[str, Any]:
    """The object of ``contiplan ik --json``: a free configuration whose tip is at the goal.

    Args:
        scenario: the scenario (its goal and obstacles).
        seed: seed of the random restarts; default the scenario's planner seed, else 0.
        tolerance: largest tip error [mm]; default a tenth of the goal's tolerance.

    Raises:
        InputError: a tolerance that is not a finite number > 0, a bad planner seed.
    """
    number("--tolerance", tolerance, "mm", 0.0, allow_none=True)
    if seed is None:
        seed = scenario.planner.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise InputError("planner.seed", seed, "must be a whole number >= 0")
    problem = Problem.from_scenario(scenario)
    # load the compiled code first, so that time_s is the search's and not the loading's
    solve_ik(problem, np.random.default_rng(0), IKOptions(max_iterations=1, restarts=1))
    result = solve_ik(problem, np.random.default_rng(seed), IKOptions(tolerance=tolerance))
    return {
        "status": "reached" if result.success else "failed",
        "reason": result.reason,
        "angles": result.q,
        "tip": problem.tip(result.q),
        "tip_error_mm": result.tip_error_mm,
        "clearance_mm": result.clearance_mm,
        "iterations": result.iterations,
        "time_s": result.time_s,
        # extras
        "scenario": scenario.name,
        "seed": seed,
        "restarts": result.restarts,
        "goal": problem.goal,
        "tolerance_mm": problem.tolerance / 10 if tolerance is None else tolerance,
    }


def _finite(value: float) -> float | None:
    """A clearance [mm], or None when there is nothing to clear (+inf)."""
    return float(value) if math.isfinite(value) else None
