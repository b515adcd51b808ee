"""Fitting :mod:`.arc_model` to a real robot's recording: least squares with a deadline.

:func:`fit_arc_model` fits every parameter of :class:`.arc_model.ArcParameters` (but the
cable stiffness, the unit of the others) to measured tips by scipy's ``least_squares``
(trust-region reflective within bounds), in the parameters' scales (SCALES: a good guess of
how far the start may be off). The Jacobian is by forward differences, cheaply: the
parameters that do not move the mechanics (the base's pose, the marker, the friction)
re-use the rest poses, the others settle again from them (a few Newton steps).

It never runs away: each rest pose is a convex minimisation with a bounded number of
Newton steps, the fit has at most ``max_evaluations`` Jacobians and stops at
``time_limit_s``, and the result says whether it converged and why not.

Standard errors are the least-squares ones, ``s^2 (J^T J)^-1`` with s the residuals'
RMS per coordinate: they see the noise, not what the model leaves out (the residuals of a
real robot are correlated along its motion, so they are optimistic).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from contiplan.errors import InputError
from contiplan.robot.kinematics import Robot
from contiplan.sim.calibration.arc_model import (
    ArcParameters,
    check_commands,
    held_bends,
    rest,
    tips_of_bends,
)

#: Scales of the fit [per unit of each group]: mm, deg, deg, log of the stiffness, mm,
#: mm, rad.
SCALES = {"base_position": 10.0, "base_tilt": 2.0, "hole_turn": 5.0,
          "bending_stiffness": 0.3, "cable_offset": 0.5, "marker": 2.0, "friction": 0.02,
          "hole_offset": 5.0, "stiffening": 0.1}  # fmt: skip
#: The groups that change the rest poses (the others only what the tracker sees of them).
MECHANICS = (
    "hole_turn",
    "bending_stiffness",
    "cable_offset",
    "hole_offset",
    "stiffening",
)
#: The step of the forward differences, in scales.
DIFFERENCE = 1e-4
#: Bounds: hole turns and tilt [deg], offsets [mm], friction [rad], the marker [mm].
TURN_DEG, TILT_DEG, OFFSET_MM, FRICTION_RAD, MARKER_MM = 45.0, 20.0, 20.0, 0.3, 100.0
#: Bound of the stiffening [1/rad^2]: the moment at most 11 times the linear one at 1 rad.
STIFFENING = 10.0
#: Fewer measured samples than this identify nothing.
MIN_SAMPLES = 20


@dataclass(frozen=True)
class FitOptions:
    """How :func:`fit_arc_model` fits.

    Attributes:
        friction: fit each segment's friction (play width); False keeps it at the start's.
        hole_offsets: fit every cable's hole angle (instead of one turn per segment).
        stiffening: fit each segment's stiffening at large bends.
        time_limit_s: wall time [s] after which the fit stops with the best so far (> 0).
        max_evaluations: Jacobians at most (each ~P + 1 predictions), >= 1.
        tolerance: the relative change of the cost, step and gradient to stop at.
    """

    friction: bool = True
    hole_offsets: bool = False
    stiffening: bool = False
    time_limit_s: float = 240.0
    max_evaluations: int = 60
    tolerance: float = 1e-6

    def __post_init__(self) -> None:
        if not self.time_limit_s > 0:
            raise InputError("time_limit_s", self.time_limit_s, "must be > 0 [s]")
        if self.max_evaluations < 1:
            raise InputError("max_evaluations", self.max_evaluations, "must be >= 1")


@dataclass(frozen=True)
class ArcFit:
    """What :func:`fit_arc_model` found.

    Attributes:
        parameters: the fitted parameters.
        std: the standard error of each fitted parameter in its unit, by name
            (``bending_stiffness[1]``, ...; module docstring).
        rms_mm: RMS of the 3-D tip error on the fitted samples [mm].
        converged: whether the fit met its tolerance (False: stopped by the limits).
        message: why it stopped.
        evaluations: predictions made; seconds: wall time [s].
    """

    parameters: ArcParameters
    std: dict[str, float]
    rms_mm: float
    converged: bool
    message: str
    evaluations: int
    seconds: float


class _OutOfTime(Exception):
    """The fit's deadline passed (caught by :func:`fit_arc_model`)."""


def layout(robot: Robot, options: FitOptions) -> list[tuple[str, int]]:
    """The fitted groups and their sizes, in the vector's order."""
    n = robot.n_segments
    holes = ("hole_offset", robot.n_cables) if options.hole_offsets else ("hole_turn", n)
    groups = [("base_position", 3), ("base_tilt", 2), holes, ("bending_stiffness", n),
              ("cable_offset", robot.n_cables), ("marker", 1)]  # fmt: skip
    if options.friction:
        groups.append(("friction", n))
    if options.stiffening:
        groups.append(("stiffening", n))
    return groups


def to_vector(params: ArcParameters, groups: list[tuple[str, int]]) -> NDArray[np.float64]:
    """The parameters as the fit's vector (stiffnesses as logarithms)."""
    parts = []
    for name, _ in groups:
        value = np.atleast_1d(np.asarray(getattr(params, name), dtype=float))
        parts.append(np.log(value) if name == "bending_stiffness" else value)
    return np.concatenate(parts)


def from_vector(x: NDArray, groups: list[tuple[str, int]], base: ArcParameters) -> ArcParameters:
    """The parameters of the fit's vector x (the groups not in it as in ``base``)."""
    values: dict[str, object] = {}
    at = 0
    for name, size in groups:
        part = x[at : at + size]
        at += size
        if name == "bending_stiffness":
            part = np.exp(part)
        values[name] = float(part[0]) if name == "marker" else tuple(part)
    return replace(base, **values)  # type: ignore[arg-type]


def fit_arc_model(
    robot: Robot,
    commands: ArrayLike,
    tips: ArrayLike,
    start: ArcParameters | None = None,
    options: FitOptions = FitOptions(),
    progress: Callable[[str], None] | None = None,
) -> ArcFit:
    """Fit the model to measured tips (module docstring).

    Args:
        robot: the robot as drawn (segment lengths, hole radii and angles).
        commands: cable commands [mm], shape (S, nN), in the cables' order (+ = shortened),
            in the order they were sent.
        tips: the tracked tips [mm] in the tracker's frame, shape (S, 3), NaN where not
            measured.
        start: where the fit starts (default :func:`initial_guess`).
        options: limits and what is fitted.
        progress: called with one line per Jacobian (the fit's RMS so far).

    Raises:
        InputError: mis-shaped or non-finite commands, mis-shaped tips, too few measured.
    """
    started = time.perf_counter()
    u = check_commands(robot, commands)
    measured = np.asarray(tips, dtype=float)
    if measured.shape != (len(u), 3):
        raise InputError("tips", f"shape {measured.shape}", f"needs shape ({len(u)}, 3) [mm]")
    seen = np.isfinite(measured).all(axis=1)
    if seen.sum() < MIN_SAMPLES:
        raise InputError("tips", f"{int(seen.sum())} measured",
                         f"too few to fit (at least {MIN_SAMPLES})")  # fmt: skip
    base = start if start is not None else initial_guess(robot, u, measured)
    base.check(robot)
    base = _started(robot, base, options)
    groups = layout(robot, options)
    scales, lower, upper = _bounds(groups)
    x0 = np.clip(to_vector(base, groups), lower, upper)
    mechanics = np.concatenate([[name in MECHANICS] * size for name, size in groups])
    state: dict[str, object] = {"bends": None, "evaluations": 0, "best": (np.inf, x0),
                                "deadline": started + options.time_limit_s}  # fmt: skip

    def settle(x: NDArray) -> NDArray:
        if time.perf_counter() > state["deadline"]:  # type: ignore[operator]
            raise _OutOfTime
        params = from_vector(x, groups, base)
        warm = state["bends"]
        done = rest(robot, params, u, warm if isinstance(warm, np.ndarray) else None)
        state["evaluations"] = int(state["evaluations"]) + 1  # type: ignore[call-overload]
        state["unsettled"] = int((~done.converged).sum())
        return done.bends

    def observe(x: NDArray, bends: NDArray) -> NDArray:
        params = from_vector(x, groups, base)
        predicted = tips_of_bends(robot, params, held_bends(params, bends))
        return (predicted - measured)[seen].ravel()

    def residuals(x: NDArray) -> NDArray:
        bends = settle(x)
        state["bends"] = bends
        r = observe(x, bends)
        cost = float(r @ r)
        if cost < state["best"][0]:  # type: ignore[index]
            state["best"] = (cost, x.copy())
        return r

    def jacobian(x: NDArray) -> NDArray:
        bends = settle(x)
        state["bends"] = bends
        here = observe(x, bends)
        out = np.empty((len(here), len(x)))
        for j in range(len(x)):
            h = (
                DIFFERENCE
                * scales[j]
                * (1.0 if x[j] + DIFFERENCE * scales[j] <= upper[j] else -1.0)
            )
            step = x.copy()
            step[j] += h
            moved = settle(step) if mechanics[j] else bends
            out[:, j] = (observe(step, moved) - here) / h
        if progress is not None:
            progress(f"fit: RMS {np.sqrt(np.mean(here**2) * 3):.3f} mm, "
                     f"{time.perf_counter() - started:.0f} s")  # fmt: skip
        return out

    tol = options.tolerance
    try:
        result = least_squares(residuals, x0, jac=jacobian, bounds=(lower, upper),
                               x_scale=scales, max_nfev=options.max_evaluations,
                               ftol=tol, xtol=tol, gtol=tol)  # fmt: skip
        x, jac = result.x, result.jac
        converged = result.status > 0
        message = result.message if converged else (
            f"not converged: stopped after {options.max_evaluations} evaluations")  # fmt: skip
    except _OutOfTime:
        state["deadline"] = np.inf  # what follows is one prediction and one Jacobian
        x = state["best"][1]  # type: ignore[index]
        jac = None
        converged = False
        message = f"not converged: stopped at the time limit of {options.time_limit_s:g} s"
    fitted = from_vector(x, groups, base)
    r = observe(x, settle(x))
    if state["unsettled"]:  # Newton's step limit: the prediction there is not at rest
        converged = False
        message += f"; {state['unsettled']} rest poses did not converge"
    if not np.all(np.isfinite(r)):  # cannot happen for finite inputs; say so if it does
        raise RuntimeError("the fitted model predicts a non-finite tip")
    std = _standard_errors(groups, x, r, jac if jac is not None else jacobian(x))
    return ArcFit(fitted, std, float(np.sqrt(np.mean(r**2) * 3)), converged, message,
                  int(state["evaluations"]), time.perf_counter() - started)  # type: ignore[call-overload]  # fmt: skip


def initial_guess(robot: Robot, commands: NDArray, tips: NDArray) -> ArcParameters:
    """A start for the fit: the robot as drawn, its base below the tip measured with the
    smallest commands by the robot's length (the tracker's z axis along the base's, as a
    tracker is usually set up; pass a ``start`` otherwise)."""
    seen = np.flatnonzero(np.isfinite(tips).all(axis=1))
    quiet = seen[np.argmin(np.abs(commands[seen]).sum(axis=1))]
    position = tips[quiet] - np.array([0.0, 0.0, robot.total_length])
    return replace(ArcParameters.nominal(robot), base_position=tuple(position))


def _started(robot: Robot, base: ArcParameters, options: FitOptions) -> ArcParameters:
    """The start with every fitted group present, off the bounds it starts on (a fit
    started on a bound cannot tell which way the data pull)."""
    n, c = robot.n_segments, robot.n_cables
    friction = base.friction if any(base.friction) or not options.friction else (0.005,) * n
    stiffening = base.stiffening or (0.0,) * n
    if options.stiffening and not any(stiffening):
        stiffening = (0.1,) * n
    return replace(base, friction=friction, stiffening=stiffening,
                   hole_offset=base.hole_offset or (0.0,) * c)  # fmt: skip


def _bounds(groups: list[tuple[str, int]]) -> tuple[NDArray, NDArray, NDArray]:
    """The scales, lower and upper bounds of the fit's vector."""
    scales, lower, upper = [], [], []
    limits = {"base_tilt": (-TILT_DEG, TILT_DEG), "hole_turn": (-TURN_DEG, TURN_DEG),
              "bending_stiffness": (-np.inf, np.inf), "cable_offset": (-OFFSET_MM, OFFSET_MM),
              "marker": (-MARKER_MM, MARKER_MM), "friction": (0.0, FRICTION_RAD),
              "hole_offset": (-TURN_DEG, TURN_DEG), "stiffening": (0.0, STIFFENING),
              "base_position": (-np.inf, np.inf)}  # fmt: skip
    for name, size in groups:
        scales += [SCALES[name]] * size
        lower += [limits[name][0]] * size
        upper += [limits[name][1]] * size
    return np.array(scales), np.array(lower), np.array(upper)


def parameter_names(groups: list[tuple[str, int]]) -> list[str]:
    """The fit vector's entries by name: ``base_position[0]``, ..., ``marker``."""
    return [name if size == 1 and name == "marker" else f"{name}[{i}]"
            for name, size in groups for i in range(size)]  # fmt: skip


def _standard_errors(groups: list[tuple[str, int]], x: NDArray, r: NDArray,
                     jac: NDArray) -> dict[str, float]:  # fmt: skip
    """The least-squares standard errors in each parameter's unit (module docstring)."""
    dof = max(len(r) - len(x), 1)
    variance = float(r @ r) / dof
    covariance = variance * np.linalg.pinv(jac.T @ jac)
    std = np.sqrt(np.maximum(np.diag(covariance), 0.0))
    names = parameter_names(groups)
    out = {}
    for i, name in enumerate(names):
        # the stiffnesses are fitted as logarithms: d K = K d log K
        out[name] = float(std[i] * np.exp(x[i]) if name.startswith("bending") else std[i])
    return out
