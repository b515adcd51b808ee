"""OMPL's geometric planners as contiplan peers (RRT-Connect, RRT*, BIT*, KPIECE).

The planners of the Open Motion Planning Library (Sucan, Moll & Kavraki 2012) search the
joint space ``[phi_min, phi_max]`` (a ``RealVectorStateSpace`` of dimension 2N, Euclidean
distance in radians) with contiplan's own model:

* state validity is :meth:`Problem.is_free` (compiled FK and clearance);
* motion validity is :meth:`Problem.motion_is_free`, the *certified* straight-motion check
  BAS-APF uses, through a ``MotionValidator`` subclass, so every edge OMPL accepts, its path
  simplifier's shortcuts included, is certified — not merely sampled at OMPL's resolution;
* the goal is a configuration from contiplan's inverse kinematics (:mod:`contiplan.planning.ik`),
  whose time counts in the planning time, so the peers are compared with BAS-APF, which
  needs no goal configuration, on the same footing. ``goal = "hint"`` uses the scenario's
  ``goal.angles`` instead. With ``twins`` the goal states include the configurations of the
  same shape (each segment's ``(beta, gamma)`` and ``(-beta, gamma +- pi)``, see
  :func:`contiplan.planning.ik.twins`): without them an IK solution on the far side of the joint
  space can be out of a tree's reach while its twin is next to the start.

A run: IK, then ``SimpleSetup.solve`` within the rest of ``time_limit``, then (``simplify``)
``simplifySolution`` within ``simplify_time``; the returned path is verified once more with
:meth:`Problem.path_is_free` (the unsimplified path is the fallback). Only OMPL's
``EXACT_SOLUTION`` counts as reached — ``bool(status)`` is also true for an approximate one.
The asymptotically optimal planners (RRT*, BIT*) stop at their first solution (an infinite
cost threshold) and then improve it for ``optimize_time`` seconds (none by default).

OMPL is optional (``pip install 'contiplan[baselines]'``) and imported only when one of these
planners runs. Its random generator is process-wide: the first OMPL run of a process seeds it
from the run's ``numpy.random.Generator``; later runs cannot re-seed it, so OMPL's results
are reproducible per process (the same runs in the same order in a fresh process), not per
run. Its log output is silenced below errors (it would otherwise print on stdout and spoil
``--json``).

Binding facts this module relies on (the nanobind-based ``ompl`` 2.x wheels): the modules are
``ompl.base``, ``ompl.geometric``, ``ompl.util``; a validity checker may be a Python callable
but must return a Python ``bool`` (a ``numpy.bool_`` raises ``std::bad_cast``); states from
``SpaceInformation.allocState`` are owned by Python and must not be passed to ``freeState``
(a double free); ``MotionValidator`` can be subclassed in Python, and its ``checkMotion(a, b)``
also serves the planners that ask for the last valid state (they then just lose the partial
motion); a state's values are read with an explicit slice ``state[0:n]``. ``solve`` keeps
the GIL, so a planner that calls the checkers from a thread of its own deadlocks: PRM (its
roadmap grows in one thread while another looks for a solution) hangs for ever, and is not
offered.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from contiplan.errors import InputError
from contiplan.planning.ik import IKOptions, solve_ik, twins
from contiplan.planning.planners.base import check_options
from contiplan.planning.problem import PlanResult, Problem, Status, finish, invalid
from contiplan.planning.trajectory import joint_units
from contiplan.validate import number

#: The message of the InputError raised when the optional package is missing.
MISSING = "needs the optional 'ompl' package: pip install 'contiplan[baselines]'"

#: OMPL's process-wide seed, once set (see the module docstring); None before the first run.
_process_seed: int | None = None


@dataclass(frozen=True)
class OmplOptions:
    """Options every OMPL peer shares.

    Attributes:
        time_limit: wall-time budget [s] of IK plus OMPL's search (simplification and
            ``optimize_time`` come on top).
        simplify: run OMPL's path simplifier on the solution.
        simplify_time: budget [s] of the simplifier (it stops earlier when it stalls).
        goal: ``"ik"`` (a goal configuration from contiplan's IK) or ``"hint"`` (the
            scenario's ``goal.angles``).
        ik_restarts: IK descents at most (see :class:`contiplan.planning.ik.IKOptions`).
        ik_tolerance: tip tolerance [mm] of the IK solution; None: a tenth of the problem's.
        ik_clearance: IK stops once a solution clears the obstacles by this much [mm].
        ik_solutions: distinct IK solutions sought; each becomes a goal state.
        twins: add each solution's twins of the same shape (:func:`contiplan.planning.ik.twins`) as
            goal states too.
        max_iterations: budget of motion checks (the peers' iterations, see ``_Run.done``);
            the search ends as an iteration limit when it is spent.
    """

    time_limit: float = 10.0
    simplify: bool = True
    simplify_time: float = 1.0
    goal: str = "ik"
    ik_restarts: int = 30
    ik_tolerance: float | None = None
    ik_clearance: float = 5.0
    ik_solutions: int = 1
    twins: bool = True
    max_iterations: int = 1_000_000

    #: The contiplan name and the class in ``ompl.geometric``.
    name: ClassVar[str] = ""
    ompl_class: ClassVar[str] = ""
    #: True for the asymptotically optimal planners (first solution, then optimize_time).
    optimizing: ClassVar[bool] = False

    def __post_init__(self) -> None:
        check_options(
            self,
            positive=("time_limit", "simplify_time"),
            counts=("ik_restarts", "ik_solutions", "max_iterations"),
            non_negative_numbers=("ik_clearance",),
            choices={"goal": ("ik", "hint")},
        )
        for flag in ("simplify", "twins"):
            if not isinstance(getattr(self, flag), bool):
                raise InputError(f"planner.{flag}", getattr(self, flag), "must be true or false")
        tolerance = self.ik_tolerance
        number("planner.ik_tolerance", tolerance, "mm", 0.0, allow_none=True)

    def configure(self, planner: Any) -> None:
        """Set the planner's own parameters on an ``ompl.geometric`` planner."""


@dataclass(frozen=True)
class OmplRrtConnectOptions(OmplOptions):
    """OMPL's RRT-Connect (Kuffner & LaValle 2000).

    Attributes:
        range: longest edge [rad] a tree grows by (joint-space Euclidean); 0: OMPL's
            default, a fifth of the joint space's diagonal (about 2 rad for two segments
            with the default limits), which measured as fast as any shorter range here.
    """

    range: float = 0.0

    name: ClassVar[str] = "ompl-rrtconnect"
    ompl_class: ClassVar[str] = "RRTConnect"

    def __post_init__(self) -> None:
        super().__post_init__()
        check_options(self, non_negative_numbers=("range",))

    def configure(self, planner: Any) -> None:
        planner.setRange(self.range)


@dataclass(frozen=True)
class OmplRrtStarOptions(OmplOptions):
    """OMPL's RRT* (Karaman & Frazzoli 2011), stopped at its first solution and then improved.

    Attributes:
        range: longest edge [rad]; 0: OMPL's default (see OmplRrtConnectOptions).
        goal_bias: probability of sampling the goal.
        rewire_factor: scale of the rewiring radius (>= 1 keeps asymptotic optimality).
        optimize_time: time [s] spent improving the first solution (path length); 0 stops
            at the first solution, as the other planners do.
    """

    range: float = 0.0
    goal_bias: float = 0.05
    rewire_factor: float = 1.1
    optimize_time: float = 0.0

    name: ClassVar[str] = "ompl-rrtstar"
    ompl_class: ClassVar[str] = "RRTstar"
    optimizing: ClassVar[bool] = True

    def __post_init__(self) -> None:
        super().__post_init__()
        check_options(self, positive=("rewire_factor",),
                      non_negative_numbers=("range", "goal_bias", "optimize_time"))  # fmt: skip
        if self.goal_bias > 1:
            raise InputError("planner.goal_bias", self.goal_bias, "must be in [0, 1]")

    def configure(self, planner: Any) -> None:
        planner.setRange(self.range)
        planner.setGoalBias(self.goal_bias)
        planner.setRewireFactor(self.rewire_factor)


@dataclass(frozen=True)
class OmplBitStarOptions(OmplOptions):
    """OMPL's BIT* (Gammell, Srinivasa & Barfoot 2015), stopped at its first solution and
    then improved.

    Attributes:
        samples_per_batch: states sampled per batch.
        rewire_factor: scale of the connection radius.
        optimize_time: time [s] spent improving the first solution (path length); 0 stops
            at the first solution, as the other planners do.
    """

    samples_per_batch: int = 100
    rewire_factor: float = 1.1
    optimize_time: float = 0.0

    name: ClassVar[str] = "ompl-bitstar"
    ompl_class: ClassVar[str] = "BITstar"
    optimizing: ClassVar[bool] = True

    def __post_init__(self) -> None:
        super().__post_init__()
        check_options(self, positive=("rewire_factor",), counts=("samples_per_batch",),
                      non_negative_numbers=("optimize_time",))  # fmt: skip

    def configure(self, planner: Any) -> None:
        planner.setSamplesPerBatch(self.samples_per_batch)
        planner.setRewireFactor(self.rewire_factor)


@dataclass(frozen=True)
class OmplKpieceOptions(OmplOptions):
    """OMPL's KPIECE1 (Sucan & Kavraki 2009): a tree guided by a grid on a projection of the
    joint space (OMPL's default projection of a real vector space).

    Attributes:
        range: longest edge [rad]; 0: OMPL's default (see OmplRrtConnectOptions).
        goal_bias: probability of sampling the goal.
        border_fraction: fraction of expansions from the exterior cells of the grid.
    """

    range: float = 0.0
    goal_bias: float = 0.05
    border_fraction: float = 0.9

    name: ClassVar[str] = "ompl-kpiece"
    ompl_class: ClassVar[str] = "KPIECE1"

    def __post_init__(self) -> None:
        super().__post_init__()
        check_options(self, positive=("border_fraction",),
                      non_negative_numbers=("range", "goal_bias"))  # fmt: skip
        for name in ("goal_bias", "border_fraction"):
            if getattr(self, name) > 1:
                raise InputError(f"planner.{name}", getattr(self, name), "must be in [0, 1]")

    def configure(self, planner: Any) -> None:
        planner.setRange(self.range)
        planner.setGoalBias(self.goal_bias)
        planner.setBorderFraction(self.border_fraction)


#: The peers, by the options class that selects them.
OPTIONS: tuple[type[OmplOptions], ...] = (
    OmplRrtConnectOptions,
    OmplRrtStarOptions,
    OmplBitStarOptions,
    OmplKpieceOptions,
)


def available() -> bool:
    """True when the optional ``ompl`` package can be imported."""
    try:
        _import_ompl("ompl")
    except InputError:
        return False
    return True


def plan(problem: Problem, options: OmplOptions, rng: np.random.Generator) -> PlanResult:
    """Plan with the OMPL planner that ``options`` (its class) selects.

    Args:
        problem: the problem; its start must be free (checked first, as for every planner).
        options: one of the options classes of this module.
        rng: draws OMPL's process seed (used by the first run only, see the module
            docstring) and the IK's restarts.

    Raises:
        InputError: when the ``ompl`` package is not installed.
    """
    name = options.name
    ob, og = _import_ompl(name)
    # Drawn on every run, so the generator is used the same way whether or not this run is
    # the one that seeds OMPL. OMPL ignores a seed of 0.
    seed = int(rng.integers(1, 2**31 - 1))
    rejected = problem.check()
    if rejected is None and options.goal == "hint":
        if problem.goal_configuration is None:
            rejected = (Status.INVALID_GOAL, f"{name} with goal = hint needs goal.angles")
        elif not problem.is_free(problem.goal_configuration):
            rejected = (Status.INVALID_GOAL, "the goal configuration is in collision")
    if rejected is not None:
        return invalid(problem, name, *rejected)
    _load_compiled(problem)
    run = _Run(problem, name, {"ompl_seed": _seed_process(seed)})
    goals = _goal_configurations(problem, options, rng, run)
    if goals is None:
        return run.done(problem.start[None, :], Status.INVALID_GOAL, run.extra.pop("ik_reason"))
    run.extra["goal_configurations"] = goals.tolist()
    setup, checks, objective = _setup(ob, og, problem, options, goals)
    run.checks = checks

    remaining = options.time_limit - run.elapsed()
    solve_started = time.perf_counter()
    # A termination condition that reads the clock when the planner asks: solve(seconds)
    # would start a thread to watch the clock for budgets of 1 s or more, whose start and
    # wake-ups cost up to a millisecond on a busy machine - as much as a whole search here.
    status = None
    if remaining > 0:
        spent = ob.PlannerTerminationCondition(lambda: checks.motions >= options.max_iterations)
        ending = ob.plannerOrTerminationCondition(
            ob.timedPlannerTerminationCondition(remaining), spent
        )
        status = setup.solve(ending)
    kind = ob.PlannerStatus.PlannerStatusType
    exact = status is not None and status.getStatus() == kind.EXACT_SOLUTION
    optimize_time = float(getattr(options, "optimize_time", 0.0))  # the optimising peers'
    if exact and objective is not None and optimize_time > 0:
        objective.setCostThreshold(ob.Cost(0.0))  # now no path is good enough: optimise
        setup.solve(ob.timedPlannerTerminationCondition(optimize_time))
        exact = setup.haveExactSolutionPath()
    run.extra["solve_time_s"] = time.perf_counter() - solve_started
    run.extra["ompl_status"] = "not run: no time left" if status is None else status.asString()
    if not exact:
        partial = (
            _states(setup.getSolutionPath(), checks.units) if setup.haveSolutionPath() else None
        )
        outcome, reason = _failure(None if status is None else status.getStatus(), kind, options)
        if checks.motions >= options.max_iterations:
            outcome = Status.ITERATION_LIMIT
            reason = f"{options.max_iterations} motion checks used without an exact solution"
        # an approximate path is kept as the partial result if it is certified free
        # (PlanResult promises certified edges whatever the status)
        if partial is not None and _anchored(problem, partial) and problem.path_is_free(partial):
            return run.done(partial, outcome, reason)
        return run.done(problem.start[None, :], outcome, reason)

    path = _states(setup.getSolutionPath(), checks.units)
    if options.simplify:
        simplify_started = time.perf_counter()
        setup.simplifySolution(options.simplify_time)
        run.extra["simplify_time_s"] = time.perf_counter() - simplify_started
        simplified = _states(setup.getSolutionPath(), checks.units)
        # The simplifier's edges went through the certified validator too; checked again
        # so that a surprise in the bindings cannot slip a colliding path through.
        run.extra["simplified"] = _verified(problem, simplified, goals)
        if run.extra["simplified"]:
            path = simplified
    if not _verified(problem, path, goals):
        return run.done(problem.start[None, :], Status.ITERATION_LIMIT,
                        "OMPL's path failed contiplan's certified motion check")  # fmt: skip
    return run.done(path, Status.REACHED, "")


class Checks:
    """:meth:`Problem.is_free` and :meth:`Problem.motion_is_free` for OMPL's callbacks, with
    counters.

    The same compiled kernels, without the input checks of :class:`Problem` (OMPL always
    passes 2N floats), whose Python overhead would otherwise be most of an OMPL planner's
    time. They return Python bools: the bindings raise ``std::bad_cast`` on a
    ``numpy.bool_``.
    """

    def __init__(self, problem: Problem) -> None:
        self.kernel = problem.kernel
        self.resolution = problem.resolution
        self.bounds = tuple(zip(problem.lower.tolist(), problem.upper.tolist(), strict=True))
        #: What one unit of an OMPL coordinate is: 1, or for a stage's s the robot's length
        #: [mm] (:func:`contiplan.planning.trajectory.joint_units`), so that OMPL's distances and
        #: steps move the body alike in every coordinate.
        units = joint_units(problem.robot)
        self.units = np.ones(problem.robot.dof) if units is None else units
        self.states = 0
        self.motions = 0

    def state_is_free(self, x: Sequence[float]) -> bool:
        """Problem.is_free(q) for the OMPL state x (dof floats, in ``units``)."""
        self.states += 1
        q = np.array(x, dtype=np.float64) * self.units
        if not all(lo <= v <= hi for v, (lo, hi) in zip(q.tolist(), self.bounds, strict=True)):
            return False
        return bool(self.kernel.evaluate(q)[2] > 0)

    def motion_is_free(self, a: Sequence[float], b: Sequence[float]) -> bool:
        """Problem.motion_is_free(qa, qb) for the OMPL states a, b (in ``units``)."""
        self.motions += 1
        qa = np.array(a, dtype=np.float64) * self.units
        qb = np.array(b, dtype=np.float64) * self.units
        return bool(self.kernel.motion_check(qa, qb, self.resolution)[0])


def warm(problem: Problem) -> None:
    """Load OMPL and the compiled code it calls, before a clock starts."""
    _import_ompl("ompl")
    _load_compiled(problem)


def _load_compiled(problem: Problem) -> None:
    """Load (or, in a fresh checkout, compile) the compiled IK and motion check before the
    clock starts, so that planning time is planning, as for contiplan's own planners."""
    solve_ik(problem, np.random.default_rng(0), IKOptions(max_iterations=1, restarts=1))
    problem.kernel.motion_check(problem.start, problem.start, problem.resolution)


class _Run:
    """The bookkeeping of one run: its clock, its extras, its end."""

    def __init__(self, problem: Problem, name: str, extra: dict[str, Any]) -> None:
        self.problem = problem
        self.name = name
        self.extra = extra
        self.checks: Checks | None = None
        self.started = time.perf_counter()

    def elapsed(self) -> float:
        return time.perf_counter() - self.started

    def done(self, waypoints: NDArray[np.float64], status: Status, reason: str) -> PlanResult:
        """The verified result (:func:`contiplan.planning.problem.finish`) with the run's extras.

        Iterations are the motion checks OMPL asked for: RRT-Connect and its kin report no
        iteration count, and the motion checks are where their time goes.
        """
        seconds = self.elapsed()
        motions = 0 if self.checks is None else self.checks.motions
        if self.checks is not None:
            self.extra.update(state_checks=self.checks.states, motion_checks=motions)
        result = finish(self.problem, self.name, waypoints, motions, seconds, status, reason)
        return dataclasses.replace(result, extra=self.extra)


def _goal_configurations(
    problem: Problem, options: OmplOptions, rng: np.random.Generator, run: _Run
) -> NDArray[np.float64] | None:
    """The goal states (m, 2N) [rad], the preferred one first; None when IK failed (its
    reason is left in ``run.extra["ik_reason"]``)."""
    if options.goal == "hint":
        assert problem.goal_configuration is not None
        solutions = [problem.goal_configuration]
    else:
        ik = solve_ik(problem, rng, _ik_options(options))
        run.extra.update(ik_time_s=ik.time_s, ik_iterations=ik.iterations,
                         ik_restarts=ik.restarts)  # fmt: skip
        if not ik.success:
            run.extra["ik_reason"] = f"inverse kinematics failed: {ik.reason}"
            return None
        solutions = [ik.q, *ik.alternatives]
    # in this order: RRT-Connect roots its goal tree at the goals as it samples them
    return np.concatenate([twins(problem, q) if options.twins else q[None, :] for q in solutions])


def _setup(
    ob: Any, og: Any, problem: Problem, options: OmplOptions, goals: NDArray[np.float64]
) -> tuple[Any, Checks, Any]:
    """(SimpleSetup, its Checks, the optimisation objective or None) for one run."""
    dof = problem.robot.dof
    checks = Checks(problem)
    space = ob.RealVectorStateSpace(dof)
    bounds = ob.RealVectorBounds(dof)
    limits = zip((problem.lower / checks.units).tolist(), (problem.upper / checks.units).tolist(),
                 strict=True)  # fmt: skip
    for j, (lo, hi) in enumerate(limits):
        bounds.setLow(j, lo)
        bounds.setHigh(j, hi)
    space.setBounds(bounds)
    setup = og.SimpleSetup(space)
    info = setup.getSpaceInformation()
    setup.setStateValidityChecker(lambda state: checks.state_is_free(state[0:dof]))
    # set before setup(), which installs OMPL's discrete validator only when none is set
    info.setMotionValidator(_certified_validator(ob, info, checks, dof))
    setup.setStartState(_state(info, problem.start / checks.units))
    goal_states = ob.GoalStates(info)
    for q in goals:
        goal_states.addState(_state(info, q / checks.units))  # copied in
    setup.setGoal(goal_states)
    planner = getattr(og, options.ompl_class)(info)
    options.configure(planner)
    setup.setPlanner(planner)
    objective = None
    if options.optimizing:
        # Any path meets an infinite cost threshold, so the planner stops at its first
        # solution; plan() then lowers the threshold and lets it optimise.
        objective = ob.PathLengthOptimizationObjective(info)
        objective.setCostThreshold(ob.Cost(math.inf))
        setup.setOptimizationObjective(objective)
    return setup, checks, objective


def _state(info: Any, q: NDArray[np.float64]) -> Any:
    """An OMPL state holding q. Allocated through Python, which owns it: never pass it to
    ``freeState`` (a double free)."""
    state = info.allocState()
    for j, value in enumerate(q.tolist()):
        state[j] = value
    return state


def _certified_validator(ob: Any, info: Any, checks: Checks, dof: int) -> Any:
    """A MotionValidator that runs contiplan's certified straight-motion check."""

    class CertifiedMotionValidator(ob.MotionValidator):
        def checkMotion(self, a: Any, b: Any, *last_valid: Any) -> bool:  # noqa: N802 (OMPL's)
            # With a last-valid argument (KPIECE, ...) nothing is reported back: the
            # planner then drops the partial motion, which costs it progress, not safety.
            return checks.motion_is_free(a[0:dof], b[0:dof])

    return CertifiedMotionValidator(info)


def _states(path: Any, units: NDArray[np.float64]) -> NDArray[np.float64]:
    """The configurations of an OMPL PathGeometric's states (in ``units``), shape (n, dof)."""
    dof = len(units)
    states = [state[0:dof] for state in path.getStates()]
    return np.array(states, dtype=float).reshape(-1, dof) * units


def _anchored(problem: Problem, path: NDArray[np.float64]) -> bool:
    """True when the path (n, 2N) has an edge and starts at the start configuration."""
    return len(path) >= 2 and bool(np.all(np.abs(path[0] - problem.start) <= 1e-12))


def _verified(problem: Problem, path: NDArray[np.float64], goals: NDArray[np.float64]) -> bool:
    """True when the path runs from the start to one of the goals (m, 2N) and every edge
    passes the certified motion check."""
    at_goal = bool(np.any(np.all(np.abs(goals - path[-1]) <= 1e-12, axis=1)))
    return _anchored(problem, path) and at_goal and problem.path_is_free(path)


def _failure(status_type: Any, kind: Any, options: OmplOptions) -> tuple[Status, str]:
    """The status and reason of a run without an exact solution: never reached, whatever
    ``bool(status)`` says (it is true for an approximate solution too)."""
    if status_type is None or status_type in (kind.TIMEOUT, kind.APPROXIMATE_SOLUTION):
        reason = f"time limit of {options.time_limit} s reached without an exact solution"
        if status_type == kind.APPROXIMATE_SOLUTION:
            reason += " (OMPL found an approximate one)"
        return Status.TIME_LIMIT, reason
    if status_type == kind.INVALID_START:
        return Status.INVALID_START, "OMPL rejected the start state"
    if status_type == kind.INVALID_GOAL:
        return Status.INVALID_GOAL, "OMPL rejected the goal states"
    return Status.ITERATION_LIMIT, f"OMPL ended with status {status_type.name}"


def _ik_options(options: OmplOptions) -> IKOptions:
    return IKOptions(
        tolerance=options.ik_tolerance,
        restarts=options.ik_restarts,
        clearance_goal=options.ik_clearance,
        solutions=options.ik_solutions,
        time_limit=options.time_limit,
    )


def _seed_process(seed: int) -> int:
    """Seed OMPL's process-wide generator and silence its log on the first run; the seed in
    force (the first run's) either way."""
    global _process_seed
    if _process_seed is None:
        from ompl import util as ou

        ou.setLogLevel(ou.LogLevel.LOG_ERROR)
        ou.RNG.setSeed(seed)
        _process_seed = seed
    return _process_seed


def _import_ompl(name: str) -> tuple[Any, Any]:
    """(ompl.base, ompl.geometric); InputError naming the planner when ompl is missing."""
    try:
        from ompl import base, geometric
    except ImportError:
        raise InputError("planner", name, MISSING) from None
    return base, geometric
