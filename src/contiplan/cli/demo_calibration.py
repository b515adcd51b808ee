"""The demo's calibration section: a robot that differs from its file, measured with noise,
calibrated, and a new plan executed on it with the file's model and with the calibrated one
(docs/calibration.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from contiplan.io.records import record_json
from contiplan.io.scenario import Scenario
from contiplan.io.scenario_files import load_scenario, scenario_from_dict, scenario_to_dict
from contiplan.io.toml_writer import to_toml
from contiplan.viz.report import Progress, quiet

#: The demo's robot, the seed of its hidden differences, the excitation's length [s].
SCENARIO = "paper-double"
SEED = 3
EXCITATION_S = 60.0
#: Progress steps of :func:`write_calibration`.
STEPS = 3


def demo_scenario() -> Scenario:
    """The demo's scenario file as a user would have it: paper-double, its tracker level."""
    data = scenario_to_dict(load_scenario(SCENARIO))
    data["calibration"] = {"level": True}
    return scenario_from_dict(data, source=SCENARIO)


def write_calibration(folder: Path, progress: Progress = quiet) -> tuple[Any, dict[str, Any]]:
    """Write the calibration section's files into the existing, empty ``folder``: the file's
    scenario, the measurement file, the calibrated scenario, ``calibrate.json`` (what
    ``contiplan calibrate --json`` prints), the hidden robot (for comparison) and a figure.

    Returns the page section and a summary (the errors before and after, the plan's).
    """
    from contiplan.sim.calibration.excitation import excitation
    from contiplan.sim.calibration.fit import calibrate
    from contiplan.sim.calibration.measurements import read_recording
    from contiplan.sim.calibration.results import calibrated_scenario, calibration_record
    from contiplan.sim.calibration.synthetic import (
        execute_plan,
        hidden_robot,
        measure,
        measurement_csv,
    )
    from contiplan.viz.viewer import FigureLink, Section

    header = "# contiplan scenario\n"
    scenario = demo_scenario()
    (folder / "robot.toml").write_text(header + to_toml(scenario_to_dict(scenario)))
    progress("calibration: recording a hidden robot")
    rng = np.random.default_rng(SEED)
    hidden = hidden_robot(scenario, rng)
    (folder / "hidden-robot.toml").write_text(header + to_toml(scenario_to_dict(hidden.scenario)))
    made = excitation(scenario, EXCITATION_S)
    measured = folder / "measured.csv"
    measured.write_text(measurement_csv(made.commands, measure(hidden.scenario, made.commands,
                                                                rng)))  # fmt: skip
    progress("calibration: fitting the model")
    recording = read_recording(measured, scenario.robot)
    result = calibrate(scenario, [recording])
    calibrated, notes = calibrated_scenario(scenario, result)
    (folder / "calibrated.toml").write_text(header + to_toml(scenario_to_dict(calibrated)))
    record = {**calibration_record(result), "notes": notes}
    (folder / "calibrate.json").write_text(record_json(record))
    progress("calibration: a new plan on the hidden robot")
    before = execute_plan(scenario, hidden.scenario)
    after = execute_plan(calibrated, hidden.scenario)
    figure = folder / "errors.png"
    _draw(scenario, calibrated, recording, figure)
    unidentified = [e.parameter.name for e in result.estimates if not e.identifiable]
    summary: dict[str, Any] = {
        "validation_rms_before_mm": result.validation.rms_before,
        "validation_rms_after_mm": result.validation.rms_after,
        "rms_before_mm": result.fit.rms_before,
        "rms_after_mm": result.fit.rms_after,
        "plan_before": vars(before),
        "plan_after": vars(after),
        "not_identifiable": unidentified,
    }
    lines = [
        f"A {SCENARIO} robot whose hidden parameters differ from its file (segment lengths, "
        "hole radii and turns, base tilt and position, stiffnesses, pretension, disk mass, "
        f"cable slack), run through contiplan excite's {EXCITATION_S:g} s motion and "
        "measured with 0.2 mm of tracker noise; contiplan calibrate fitted the file's "
        "robot to the recording.",
        f"Tip prediction error on the held-out tenth: RMS {result.validation.rms_before:.2f} "
        f"mm with the file's robot, {result.validation.rms_after:.3f} mm calibrated (the "
        "noise alone is 0.35 mm).",
        f"A new plan, compensated for gravity with each model and executed on the hidden "
        f"robot: max tip error {before.max_error_mm:.2f} mm and {before.contacts} contacts "
        f"with the file's model, {after.max_error_mm:.2f} mm and {after.contacts} contacts "
        f"calibrated (as a tracker sees it; {after.base_max_error_mm:.2f} mm in the base "
        "frame).",
        "Not identifiable from the recording (kept near the file's values): "
        + (", ".join(summary["not_identifiable"]) or "none")
        + ".",
    ]
    files = {name: f"calibration/{name}" for name in ("robot.toml", "measured.csv",
                                                       "calibrated.toml", "calibrate.json",
                                                       "hidden-robot.toml")}  # fmt: skip
    caption = "Tip prediction error along the recording, file's robot and calibrated"
    section = Section("calibration", None, [FigureLink(caption, figure)], (), files, lines)
    return section, summary


def _draw(file: Scenario, calibrated: Scenario, recording: Any, path: Path) -> None:
    """The prediction error |predicted - measured| [mm] along the recording, before and after."""
    from contiplan.sim.calibration.prediction import Predictor, Samples
    from contiplan.sim.figures import pyplot

    rows = np.flatnonzero(recording.measured)[::10]
    samples = Samples(recording.changes[rows], recording.angles[rows])
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(9, 3.5))
    try:
        for scenario, label in ((file, "the file's robot"), (calibrated, "calibrated")):
            tips = Predictor(scenario, [], samples).tips(np.zeros(0))
            error = np.linalg.norm(tips - recording.tip[rows], axis=1)
            ax.plot(recording.t[rows], error, label=label, lw=1)
        ax.set_yscale("log")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("tip error [mm]")
        ax.grid(True, alpha=0.3)
        ax.legend()
        fig.tight_layout()
        fig.savefig(path, dpi=110)
    finally:
        plt.close(fig)
