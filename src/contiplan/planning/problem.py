"""What a planner sees: start, goal, limits and the collision and potential queries.

A :class:`Problem` joins a robot, a scene and a potential field with a start configuration
and a goal position. Planners ask it ``is_free``, ``clearance``, ``potential`` and ``tip`` for
single configurations (compiled, see :mod:`contiplan.kernels`) and ``motion_is_free`` for the
straight joint-space motion between two configurations. A safety margin
grows every obstacle's envelope: "free" then means clear by more than the margin, while the
clearances reported stay those against ``D + d``. A planner result is a
:class:`PlanResult` whatever happens: failure is a status, not an exception.
"""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.errors import InputError
from contiplan.kernels.kernel import Kernel
from contiplan.kernels.motion import CERTIFY_FLOOR, PATH_TOLERANCE
from contiplan.planning.potential import PotentialField
from contiplan.planning.stage_limit import shaft_limit
from contiplan.robot.kinematics import Robot
from contiplan.scene.obstacles import Scene
from contiplan.scene.shapes import Shape
from contiplan.validate import non_negative, positive

if TYPE_CHECKING:
    from contiplan.io.scenario import Scenario

#: Default spacing [mm] of the certified motion check: no disk moves farther than this
#: between two checked configurations.
DEFAULT_RESOLUTION = 1.0


class Status(enum.StrEnum):
    """How a planner run ended."""

    REACHED = "reached"
    LOCAL_MINIMUM = "local minimum"
    ITERATION_LIMIT = "iteration limit"
    TIME_LIMIT = "time limit"
    INVALID_START = "invalid start"
    INVALID_GOAL = "invalid goal"


@dataclass(frozen=True, eq=False)
class Problem:
    """A planning problem.

    Attributes:
        robot: the robot (its joint limits bound every configuration).
        scene: the obstacles.
        field: the potential field's gains.
        start: start configuration, shape (dof,): [rad], after the insertion s [mm] when the
            robot has a stage.
        goal: goal position of the tip [mm], shape (3,).
        tolerance: ``r_th`` [mm]: the goal is reached when the tip is within it.
        resolution: spacing [mm] of the certified motion check (see :meth:`motion_is_free`).
        margin: safety margin [mm]: a configuration or motion is free only when it
            clears every obstacle by more than this.
        goal_configuration: a free configuration [rad] (2N,) whose tip is at the goal, when
            one is known (the scenario's ``goal.angles``); planners that need a goal
            configuration use it.
    """

    robot: Robot
    scene: Scene
    field: PotentialField
    start: NDArray[np.float64]
    goal: NDArray[np.float64]
    tolerance: float = 0.5
    resolution: float = DEFAULT_RESOLUTION
    goal_configuration: NDArray[np.float64] | None = None
    margin: float = 0.0
    kernel: Kernel = dataclasses.field(init=False, repr=False)
    #: The largest insertion s [mm] whose shaft clears the obstacles (:mod:`contiplan.robot.shaft`):
    #: the stage's upper limit as far as planners are concerned; +inf without a stage.
    shaft_limit: float = dataclasses.field(init=False, repr=False)

    def __post_init__(self) -> None:
        start = self.robot.check_configuration(self.start, "start.angles").reshape(-1).copy()
        goal = np.asarray(self.goal, dtype=float).reshape(-1).copy()
        if goal.shape != (3,) or not np.all(np.isfinite(goal)):
            raise InputError("goal.position", goal.tolist(), "must be 3 finite numbers [mm]")
        for name in ("tolerance", "resolution"):
            positive(name, getattr(self, name))
        non_negative("safety.margin", self.margin, "mm")
        if self.goal_configuration is not None:
            hint = self.robot.check_configuration(self.goal_configuration, "goal.angles")
            object.__setattr__(self, "goal_configuration", hint.reshape(-1).copy())
        start.setflags(write=False)
        goal.setflags(write=False)
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "goal", goal)
        kernel = Kernel.pack(self.robot, self.scene, self.field, goal, self.margin)
        kernel.warm()
        object.__setattr__(self, "kernel", kernel)
        limit = shaft_limit(self.robot, self.scene, self.margin)
        object.__setattr__(self, "shaft_limit", limit)
        upper = self.robot.upper
        if self.robot.stage:
            upper[0] = min(upper[0], limit)
        upper.setflags(write=False)
        object.__setattr__(self, "_upper", upper)

    @classmethod
    def from_scenario(
        cls,
        scenario: Scenario,
        resolution: float = DEFAULT_RESOLUTION,
        margin: float | None = None,
    ) -> Problem:
        """The problem a scenario states; ``margin`` [mm] wins over its ``[safety]`` table."""
        return cls(
            robot=scenario.robot,
            scene=scenario.scene,
            field=scenario.field,
            start=np.asarray(scenario.start, dtype=float),
            goal=np.asarray(scenario.goal.position, dtype=float),
            tolerance=scenario.goal.tolerance,
            resolution=resolution,
            goal_configuration=None
            if scenario.goal.angles is None
            else np.asarray(scenario.goal.angles, dtype=float),
            margin=scenario.safety.margin if margin is None else margin,
        )

    @property
    def lower(self) -> NDArray[np.float64]:
        """Lower joint limits, shape (dof,) (:attr:`Robot.lower`)."""
        return self.robot.lower

    @property
    def upper(self) -> NDArray[np.float64]:
        """Upper joint limits, shape (dof,): the robot's, the stage's cut at
        :attr:`shaft_limit`."""
        return self._upper  # type: ignore[attr-defined]

    def _q(self, q: ArrayLike) -> NDArray[np.float64]:
        return np.ascontiguousarray(self.robot.check_configuration(q), dtype=np.float64)

    def evaluate(self, q: ArrayLike) -> tuple[float, float, float]:
        """(U, tip distance to the goal [mm], clearance [mm]) of one configuration (2N,)."""
        u, rho, spare = self.kernel.evaluate(self._q(q))
        return u, rho, spare + self.margin

    def potential(self, q: ArrayLike) -> float:
        """U(q) (eq. 9-12); +inf in collision."""
        return self.evaluate(q)[0]

    def clearance(self, q: ArrayLike) -> float:
        """Clearance [mm] of one configuration (against ``D + d``, the margin not
        subtracted): the true distance of the body to the obstacles, within 0.001 mm (a
        mesh or a cloud: within 0.05 mm near it); +inf with no obstacle. Compiled, or for
        shapes packed as grids and for an insertion stage's shaft computed in numpy
        (:func:`contiplan.scene.body_clearance.body_clearance`)."""
        q = self._q(q)
        if self._exact_in_numpy:
            return float(self.scene.clearance(self.robot, q))
        return self.kernel.clearance(q) + self.margin

    @property
    def _exact_in_numpy(self) -> bool:
        """True when the compiled clearance is a bound only (grids, the stage's shaft)."""
        return bool(self.robot.stage) or any(s.kind == Shape.kind for s in self.scene.shapes)

    def is_free(self, q: ArrayLike) -> bool:
        """True when the configuration is within the joint limits and clears every obstacle
        by more than the margin."""
        q = self._q(q)
        within = bool(np.all(q >= self.lower) and np.all(q <= self.upper))
        return within and self.kernel.evaluate(q)[2] > 0

    def tip(self, q: ArrayLike) -> NDArray[np.float64]:
        """Tip position [mm], shape (3,)."""
        return self.kernel.disk_centers(self._q(q))[-1]

    def tip_error(self, q: ArrayLike) -> float:
        """|tip(q) - goal| [mm]."""
        return self.evaluate(q)[1]

    def motion_is_free(self, q_from: ArrayLike, q_to: ArrayLike, extra_margin: float = 0.0) -> bool:
        """True if the straight joint-space motion is certified collision-free.

        Samples are spaced so that no point of the robot moves more than ``resolution`` [mm]
        between neighbours where it clears by more than the margin plus ``resolution / 2``,
        and closer together, its gaps to the shapes refined to the true ones, where it
        passes nearer: a motion that clears by more than the margin plus 0.05 mm everywhere
        is certified (:func:`contiplan.kernels.motion.motion_check`). ``extra_margin`` [mm]
        asks for that much more clearance.
        """
        a, b = self._q(q_from), self._q(q_to)
        return self.kernel.motion_check(a, b, self.resolution, True, extra_margin)[0]

    def motion_clearance(self, q_from: ArrayLike, q_to: ArrayLike) -> float:
        """Lowest clearance [mm] along the straight motion (see :meth:`path_clearance`)."""
        return self.path_clearance(np.stack([self._q(q_from), self._q(q_to)]))

    def path_clearance(self, waypoints: ArrayLike) -> float:
        """Lowest clearance [mm] along a waypoint path (n, 2N), edges included: found by
        branch and bound along each motion and a local search around the lowest sample (the
        true minimum is at least the value less 0.05 mm, in practice equal to it; shapes
        packed as grids: less their error)."""
        path = np.atleast_2d(self._q(waypoints))
        if len(path) == 1:
            return self.clearance(path[0])
        return self.kernel.path_lowest(path) + self.margin

    def path_is_free(self, waypoints: ArrayLike, lowest: float | None = None) -> bool:
        """True if every edge of the path (n, 2N) is certified free and within the limits.

        ``lowest`` [mm] is the path's :meth:`path_clearance` when the caller has it: a path
        that provably clears by more than the certification's floor needs no second scan.
        """
        path = np.atleast_2d(self._q(waypoints))
        if not (np.all(path >= self.lower) and np.all(path <= self.upper)):
            return False
        if lowest is not None and lowest - self.margin - PATH_TOLERANCE > CERTIFY_FLOOR:
            return True
        if len(path) == 1:
            return self.is_free(path[0])
        return all(self.motion_is_free(a, b) for a, b in zip(path[:-1], path[1:], strict=True))

    def check(self) -> tuple[Status, str] | None:
        """Why the problem cannot be solved, found up front; None when nothing is found.

        The first of :meth:`findings`: a start outside the limits or in collision (or
        within the safety margin), a goal beyond the robot's reach, a goal inside an
        obstacle's envelope (the tip could not get within the tolerance without
        colliding).
        """
        found = self.findings()
        return found[0] if found else None

    def findings(self) -> list[tuple[Status, str]]:
        """Every reason found up front why the problem cannot be solved, start first."""
        out: list[tuple[Status, str]] = []
        q = self.start
        stage = self.robot.stage
        for j, (v, lo, hi) in enumerate(zip(q, self.lower, self.upper, strict=True)):
            if stage and j == 0 and self.robot.lower[0] <= v <= self.robot.upper[0] and v > hi:
                out.append((Status.INVALID_START,
                            f"start insertion s = {v} mm pushes the stage's shaft into an "
                            f"obstacle (its shaft is free up to s = {hi:g} mm)"))  # fmt: skip
                break
            if not lo <= v <= hi:
                out.append((Status.INVALID_START, f"start angle {j} = {v} is outside [{lo}, {hi}]"))
                break
        else:
            # the compiled bound is enough to clear a start that clears by far
            quick = self.kernel.clearance(np.ascontiguousarray(q)) + self.margin
            clear = quick if quick > self.margin + 1.0 else self.clearance(q)
            if clear <= 0:
                out.append((Status.INVALID_START,
                            f"start is in collision (clearance {clear:.3f} mm)"))  # fmt: skip
            elif clear <= self.margin:
                out.append((Status.INVALID_START,
                            f"start clears the obstacles by {clear:.3f} mm, not more than the "
                            f"safety margin of {self.margin:g} mm"))  # fmt: skip
        reach = self.robot.total_length
        base = np.zeros(3)
        if stage:  # the nearest base the stage can offer
            base[2] = min(max(self.goal[2], self.lower[0]), self.upper[0])
        distance = float(np.linalg.norm(self.goal - base))
        if distance > reach + self.tolerance:
            where = "the base" if not stage else f"the nearest base (0, 0, {base[2]:g})"
            out.append((Status.INVALID_GOAL,
                        f"goal is {distance:.3f} mm from {where}, beyond the robot's reach "
                        f"of {reach:.3f} mm"))  # fmt: skip
        inflated = self.kernel.model.spheres.limits
        gaps = np.linalg.norm(self.scene.centers - self.goal, axis=1) - inflated
        envelope = "D + d + margin" if self.margin > 0 else "D + d"
        for m, gap in enumerate(gaps):
            if gap + self.tolerance <= 0:
                out.append((Status.INVALID_GOAL,
                            f"goal is inside the envelope {envelope} = {inflated[m]:.3f} mm of "
                            f"obstacles[{m}] (by {-gap:.3f} mm)"))  # fmt: skip
                break
        return out


@dataclass(frozen=True)
class PlanResult:
    """What a planner returns, reached or not.

    Attributes:
        status: how the run ended.
        reason: a short explanation when not reached ("" when reached).
        waypoints: the path [rad], shape (n, 2N); first row = start. Every edge is
            certified collision-free, whatever the status.
        iterations: planner iterations.
        planning_time_s: wall time of planning alone [s].
        tip_error_mm: |tip(last waypoint) - goal| [mm].
        min_clearance_mm: lowest sampled clearance along the path, edges included [mm].
        planner: the planner's name.
        history: per-iteration records for plots (e.g. ``"potential"``, ``"rho"``), arrays.
    """

    status: Status
    reason: str
    waypoints: NDArray[np.float64]
    iterations: int
    planning_time_s: float
    tip_error_mm: float
    min_clearance_mm: float
    planner: str
    history: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def reached(self) -> bool:
        """True when the goal was reached."""
        return self.status is Status.REACHED


def finish(
    problem: Problem,
    planner: str,
    waypoints: ArrayLike,
    iterations: int,
    seconds: float,
    status: Status,
    reason: str,
    history: dict[str, NDArray[np.float64]] | None = None,
) -> PlanResult:
    """A verified :class:`PlanResult` for a path a planner produced.

    A "reached" path is checked here once more, with the certified motion check and the tip
    error, so that no planner can return a reached path that is not free or not at the goal.
    """
    path = np.atleast_2d(np.asarray(waypoints, dtype=float))
    error = problem.tip_error(path[-1])
    lowest = float(problem.path_clearance(path))
    if status is Status.REACHED:
        if error > problem.tolerance:
            status, reason = Status.ITERATION_LIMIT, f"tip error {error:.4f} mm > tolerance"
        elif not problem.path_is_free(path, lowest):
            raise AssertionError(f"{planner} produced a path that fails the motion check")
    return PlanResult(
        status=status,
        reason="" if status is Status.REACHED else reason,
        waypoints=path,
        iterations=int(iterations),
        planning_time_s=float(seconds),
        tip_error_mm=float(error),
        min_clearance_mm=lowest,
        planner=planner,
        history=history or {},
    )


def invalid(problem: Problem, planner: str, status: Status, reason: str) -> PlanResult:
    """The result for a problem that :meth:`Problem.check` rejected."""
    start = problem.start[None, :]
    return PlanResult(
        status=status,
        reason=reason,
        waypoints=start,
        iterations=0,
        planning_time_s=0.0,
        tip_error_mm=float(problem.tip_error(problem.start)),
        min_clearance_mm=float(problem.clearance(problem.start)),
        planner=planner,
    )
