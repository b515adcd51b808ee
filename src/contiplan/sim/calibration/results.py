"""What calibration gives back: the calibrated scenario and the JSON record of the fit."""

from __future__ import annotations

import copy
import dataclasses
from typing import Any

import numpy as np

from contiplan.io.scenario import Scenario
from contiplan.robot.kinematics import tip
from contiplan.sim.calibration.fit import CalibrationResult, Errors


def calibrated_scenario(
    scenario: Scenario, result: CalibrationResult
) -> tuple[Scenario, list[str]]:
    """The scenario with the calibrated robot, ``[physics]`` values and ``[calibration]``
    table, in the same format: every value the calibration moved (the identifiable ones,
    and those the fit's prior let the measurements move a little), the rest as the file
    has it, so that the file's values are the reported ones; and notes on what else had to
    change (the goal's hint ``goal.angles`` is dropped when the calibrated robot's tip
    misses the goal with it)."""
    made = result.candidate
    moved = {e.parameter.name for e in result.estimates if e.value != e.parameter.nominal}
    physics = copy.deepcopy(scenario.physics)
    o = made.options
    for key in ("bending_stiffness", "cable_stiffness", "pretension"):
        if f"physics.{key}" in moved:
            physics[key] = float(getattr(o, key))
    if any(name.startswith("physics.cable_slack") for name in moved):
        physics["cable_slack"] = [float(v) for v in o.slack_of(scenario.robot.n_cables)]
    frame = made.frame
    if frame.level and any(n.startswith("calibration.base_tilt") for n in moved):
        physics["gravity"] = [float(v) for v in o.gravity]
    notes: list[str] = []
    goal = scenario.goal
    if goal.angles is not None:
        miss = float(np.linalg.norm(tip(made.robot, np.asarray(goal.angles)) - goal.position))
        if miss > goal.tolerance:
            goal = dataclasses.replace(goal, angles=None)
            notes.append(f"goal.angles dropped: with the calibrated robot its tip is {miss:.3g} "
                         f"mm from goal.position (more than goal.tolerance = "
                         f"{scenario.goal.tolerance:g})")  # fmt: skip
    out = dataclasses.replace(scenario, robot=made.robot, physics=physics, calibration=frame,
                              goal=goal)  # fmt: skip
    return out, notes


def _errors(errors: Errors) -> dict[str, Any]:
    return {"rms_before_mm": errors.rms_before, "rms_after_mm": errors.rms_after,
            "max_before_mm": errors.max_before, "max_after_mm": errors.max_after,
            "samples": errors.samples, "rms_aligned_before_mm": errors.rms_aligned_before,
            "rms_aligned_after_mm": errors.rms_aligned_after}  # fmt: skip


def calibration_record(result: CalibrationResult) -> dict[str, Any]:
    """The JSON object of ``contiplan calibrate --json``: the fitted part's and the
    held-out part's prediction errors before and after, and every parameter with its
    value, standard error and whether the measurements identify it."""
    parameters = {}
    for e in result.estimates:
        p = e.parameter
        parameters[p.name] = {
            "value": e.value,
            "std": e.std,
            "identifiable": e.identifiable,
            "before": p.nominal,
            "unit": p.unit,
            "group": p.group,
            "worst_correlation": {
                "with": e.correlated_with or None,
                "value": e.correlation,
            },  # fmt: skip
            "reason": e.reason or None,
        }
    return {
        "rms_before_mm": result.fit.rms_before,
        "rms_after_mm": result.fit.rms_after,
        "validation_rms_before_mm": result.validation.rms_before,
        "validation_rms_after_mm": result.validation.rms_after,
        "rms_aligned_mm": result.fit.rms_aligned_after,
        "validation_rms_aligned_mm": result.validation.rms_aligned_after,
        "parameters": parameters,
        # extras
        "max_before_mm": result.fit.max_before,
        "max_after_mm": result.fit.max_after,
        "validation_max_before_mm": result.validation.max_before,
        "validation_max_after_mm": result.validation.max_after,
        "rms_aligned_before_mm": result.fit.rms_aligned_before,
        "validation_rms_aligned_before_mm": result.validation.rms_aligned_before,
        "fit": _errors(result.fit),
        "validation": _errors(result.validation),
        "noise_mm": result.noise_mm,
        "fitted_samples": result.fitted_samples,
        "warnings": list(result.warnings),
        "evaluations": result.evaluations,
        "time_s": result.seconds,
    }
