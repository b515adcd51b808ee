"""The real-robot model (:mod:`.arc_model`) fitted to recordings and kept in a scenario.

``contiplan calibrate --model arc`` fits :func:`.arc_fit.fit_arc_model` to the commands and
tracked tips of the recordings (concatenated in the order given: friction follows the
recording), predicts the held-out ones, and writes the result into the scenario's
``[calibration]`` table: the base's pose as ``base_position`` / ``base_rotation`` (the
tracker's frame, as the disk-chain calibration writes it), the model's other values as
``[calibration.arc]``, and the held-out error's 99th percentile and the tracker's noise,
from which ``[safety] margin = "calibrated"`` is made.

A scenario with ``[calibration.arc]`` predicts with that model (:func:`predict_tracker`,
:func:`held_shapes`): in the base frame without the base pose, the tracker's frame through
the scenario's ``[calibration]`` (:meth:`~contiplan.io.scenario.Calibration.to_measuring`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.errors import InputError
from contiplan.io.scenario import ArcCalibration, Calibration, Scenario
from contiplan.sim.calibration.arc_fit import (
    SCALES,
    ArcFit,
    FitOptions,
    fit_arc_model,
    initial_guess,
    layout,
    parameter_names,
)
from contiplan.sim.calibration.arc_model import ArcParameters, held_bends, predict, rest
from contiplan.sim.calibration.measurements import Recording
from contiplan.sim.calibration.parameters import tilt_rotation

#: The model fitted by ``calibrate --model arc``: friction, every cable's hole angle and the
#: segments' stiffening (chosen on splits of the FTDCR v4's training recording).
OPTIONS = FitOptions(friction=True, hole_offsets=True, stiffening=True, time_limit_s=240.0)
#: A parameter whose standard error exceeds this share of its fit scale is not identifiable.
IDENTIFIABLE = 0.5
#: The units of the parameters' groups, as reported.
UNITS = {"base_position": "mm", "base_tilt": "deg", "hole_turn": "deg", "hole_offset": "deg",
         "bending_stiffness": "N mm/rad per N/mm", "cable_offset": "mm", "marker": "mm",
         "friction": "rad", "stiffening": "1/rad^2"}  # fmt: skip


@dataclass(frozen=True)
class ArcCalibrationResult:
    """A fitted real-robot model and its errors.

    Attributes:
        fit: what the fit found.
        start: the parameters it started from (the robot as drawn).
        fitted: errors on the fitted samples (:func:`errors`), before and after.
        held_out: errors on the held-out files' samples, before and after (empty dicts
            without held-out files).
        tracker_noise_mm: the tracker's noise used for the margin [mm].
    """

    fit: ArcFit
    start: ArcParameters
    fitted: dict[str, dict[str, float]]
    held_out: dict[str, dict[str, float]]
    tracker_noise_mm: float


def errors(predicted: NDArray, measured: NDArray) -> dict[str, float]:
    """The 3-D tip errors [mm] of predictions against measurements (S, 3), the rows with a
    measured tip: RMS, mean, 95th and 99th percentile and max, raw and with the mean offset
    between the two removed (``*_aligned_mm``), and the number of samples."""
    seen = np.all(np.isfinite(measured), axis=1)
    gap = predicted[seen] - measured[seen]
    out: dict[str, float] = {"samples": int(seen.sum())}
    if not len(gap):
        return out
    for suffix, e in (("", gap), ("_aligned", gap - gap.mean(axis=0))):
        size = np.linalg.norm(e, axis=1)
        out.update({f"rms{suffix}_mm": float(np.sqrt(np.mean(size**2))),
                    f"mean{suffix}_mm": float(size.mean()),
                    f"p95{suffix}_mm": float(np.percentile(size, 95)),
                    f"p99{suffix}_mm": float(np.percentile(size, 99)),
                    f"max{suffix}_mm": float(size.max())})  # fmt: skip
    return out


def calibrate_arc(
    scenario: Scenario,
    recordings: Sequence[Recording],
    held_out: Sequence[Recording] = (),
    options: FitOptions = OPTIONS,
    progress: Callable[[str], None] | None = None,
    tracker_noise_mm: float | None = None,
) -> ArcCalibrationResult:
    """Fit the scenario's robot to ``recordings`` and predict ``held_out`` (module
    docstring). ``tracker_noise_mm`` None: estimated by :func:`noise_bound`.

    Raises:
        InputError: too few measured tips, commands that are not finite numbers.
    """
    robot = scenario.robot
    u = np.vstack([r.changes for r in recordings])
    tips = np.vstack([r.tip for r in recordings])
    start = initial_guess(robot, u, tips)
    fit = fit_arc_model(robot, u, tips, start, options, progress)
    fitted = {"before": errors(predict(robot, start, u), tips),
              "after": errors(predict(robot, fit.parameters, u), tips)}  # fmt: skip
    checked: dict[str, dict[str, float]] = {}
    residuals = [predict(robot, fit.parameters, u) - tips]
    if held_out:
        before = np.vstack([predict(robot, start, r.changes) for r in held_out])
        after = [predict(robot, fit.parameters, r.changes) for r in held_out]
        measured = np.vstack([r.tip for r in held_out])
        checked = {"before": errors(before, measured), "after": errors(np.vstack(after), measured)}
        residuals = [a - r.tip for a, r in zip(after, held_out, strict=True)]
    noise = noise_bound(residuals) if tracker_noise_mm is None else float(tracker_noise_mm)
    return ArcCalibrationResult(fit, start, fitted, checked, noise)


def noise_bound(residuals: Sequence[NDArray]) -> float:
    """An upper bound of the tracker's noise [mm] (as a 3-D distance) from prediction
    residuals (S, 3) in recording order: the RMS of successive differences over sqrt 2.
    White noise gives its own RMS; the model's error changes along the motion too and only
    adds to it, so the bound errs on the safe side."""
    steps = []
    for r in residuals:
        seen = r[np.all(np.isfinite(r), axis=1)]
        steps.append(np.linalg.norm(np.diff(seen, axis=0), axis=1))
    joined = np.concatenate(steps) if steps else np.empty(0)
    return float(np.sqrt(np.mean(joined**2)) / np.sqrt(2.0)) if len(joined) else 0.0


def arc_record(result: ArcCalibrationResult, robot_groups: list[tuple[str, int]]) -> dict:
    """The JSON object of ``calibrate --model arc --json`` (docs/calibration.md)."""
    fit = result.fit
    before = _flat(result.start)
    after = _flat(fit.parameters)
    parameters = {}
    for name in parameter_names(robot_groups):
        group = name.partition("[")[0]
        std = fit.std.get(name, float("nan"))
        # the stiffnesses are fitted as logarithms: their scale is relative
        spread = std / after[name] if group == "bending_stiffness" else std
        parameters[name] = {"value": after[name], "std": std,
                            "identifiable": bool(spread <= IDENTIFIABLE * SCALES[group]),
                            "before": before.get(name, 0.0), "unit": UNITS[group],
                            "group": group}  # fmt: skip
    fitted, held = result.fitted, result.held_out
    check = held or fitted  # without held-out files the fitted part is all there is
    record: dict[str, Any] = {
        "model": "arc",
        "rms_before_mm": fitted["before"]["rms_mm"],
        "rms_after_mm": fitted["after"]["rms_mm"],
        "validation_rms_before_mm": check["before"]["rms_mm"] if held else None,
        "validation_rms_after_mm": check["after"]["rms_mm"] if held else None,
        "rms_aligned_mm": fitted["after"]["rms_aligned_mm"],
        "validation_rms_aligned_mm": check["after"]["rms_aligned_mm"] if held else None,
        "parameters": parameters,
        "fit": fitted,
        "validation": held,
        "held_out_p99_mm": held["after"]["p99_mm"] if held else None,
        "tracker_noise_mm": result.tracker_noise_mm,
        "converged": fit.converged,
        "message": fit.message,
        "evaluations": fit.evaluations,
        "time_s": fit.seconds,
        "along_body": "tip only: the recordings track the tip, not the body",
    }
    return record


def _flat(params: ArcParameters) -> dict[str, float]:
    """Every parameter by its fit name (``hole_offset[3]``, ``marker``, ...)."""
    out: dict[str, float] = {"marker": float(params.marker)}
    for name, value in vars(params).items():
        if isinstance(value, tuple):
            out.update({f"{name}[{i}]": float(v) for i, v in enumerate(value)})
    return out


def arc_scenario(scenario: Scenario, result: ArcCalibrationResult) -> Scenario:
    """The scenario with the fitted model as its ``[calibration]`` table (module docstring);
    the robot, its physics and everything else as they were."""
    p = result.fit.parameters
    arc = ArcCalibration(hole_turn=p.hole_turn, bending_stiffness=p.bending_stiffness,
                         cable_offset=p.cable_offset, friction=p.friction, marker=p.marker,
                         hole_offset=p.hole_offset, stiffening=p.stiffening,
                         cable_stiffness=p.cable_stiffness)  # fmt: skip
    held = result.held_out
    frame = Calibration(base_position=p.base_position,  # type: ignore[arg-type]
                        base_rotation=tilt_rotation(p.base_tilt), level=False, arc=arc,
                        held_out_p99_mm=held["after"]["p99_mm"] if held else None,
                        tracker_noise_mm=result.tracker_noise_mm)  # fmt: skip
    return dataclasses.replace(scenario, calibration=frame)


def groups_of(scenario: Scenario, options: FitOptions = OPTIONS) -> list[tuple[str, int]]:
    """The fitted groups of ``calibrate --model arc`` for the scenario's robot."""
    return layout(scenario.robot, options)


def scenario_parameters(scenario: Scenario) -> ArcParameters:
    """The model of a scenario's ``[calibration.arc]``, in the robot's base frame (the base
    pose is the ``[calibration]`` table's). InputError when the scenario has none."""
    frame = scenario.calibration
    if frame is None or frame.arc is None:
        raise InputError("calibration.arc", None, "missing: calibrate the scenario with "
                         "`contiplan calibrate --model arc`")  # fmt: skip
    a = frame.arc
    return ArcParameters(base_position=(0.0, 0.0, 0.0), base_tilt=(0.0, 0.0),
                         hole_turn=a.hole_turn, bending_stiffness=a.bending_stiffness,
                         cable_offset=a.cable_offset, marker=a.marker, friction=a.friction,
                         hole_offset=a.hole_offset, stiffening=a.stiffening,
                         cable_stiffness=a.cable_stiffness)  # fmt: skip


def predict_tracker(scenario: Scenario, commands: ArrayLike) -> NDArray[np.float64]:
    """The tracked tip [mm] in the tracker's frame, (S, 3), the scenario's arc model
    predicts at rest for cable commands (S, nN) [mm] sent in this order."""
    base = predict(scenario.robot, scenario_parameters(scenario), commands)
    assert scenario.calibration is not None  # scenario_parameters checked it
    return scenario.calibration.to_measuring(base)


def held_shapes(scenario: Scenario, commands: ArrayLike) -> NDArray[np.float64]:
    """The configurations (S, 2N) [rad] (beta_1, gamma_1, ...) the scenario's arc model
    holds at rest, friction included, for cable commands (S, nN) [mm] in the order sent.
    RuntimeError when a rest pose does not converge."""
    params = scenario_parameters(scenario)
    settled = rest(scenario.robot, params, commands)
    if not settled.converged.all():
        bad = int(np.flatnonzero(~settled.converged)[0])
        raise RuntimeError(f"the rest pose of command row {bad} did not converge")
    bends = held_bends(params, settled.bends)
    bx, by = bends[:, 0::2], bends[:, 1::2]
    q = np.empty_like(bends)
    q[:, 0::2] = np.hypot(bx, by)
    q[:, 1::2] = np.arctan2(by, bx)
    return q
