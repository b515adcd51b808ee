"""Calibration against a hidden robot: every parameter off its file's value within its
realistic range, measured over a minute's excitation by the physics model run dynamically,
with 0.2 mm of tracker noise; calibrated by `contiplan calibrate` from the file alone."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from contiplan import load_scenario
from contiplan.cli import main
from contiplan.io.scenario_files import scenario_from_dict, scenario_to_dict
from contiplan.io.toml_writer import to_toml

pytest.importorskip("mujoco")

from contiplan.sim.calibration.excitation import excitation  # noqa: E402
from contiplan.sim.calibration.measurements import read_recording  # noqa: E402
from contiplan.sim.calibration.parameters import parameters  # noqa: E402
from contiplan.sim.calibration.prediction import Predictor  # noqa: E402
from contiplan.sim.calibration.synthetic import (  # noqa: E402
    execute_plan,
    hidden_robot,
    measure,
    measurement_csv,
)
from contiplan.sim.run import physics_options  # noqa: E402

SEED = 7


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    folder = tmp_path_factory.mktemp("calibration")
    data = scenario_to_dict(load_scenario("paper-double"))
    data["calibration"] = {"level": True}  # the tracker stands level
    scenario = scenario_from_dict(data)
    file = folder / "robot.toml"
    file.write_text("# contiplan scenario\n" + to_toml(scenario_to_dict(scenario)))
    rng = np.random.default_rng(SEED)
    hidden = hidden_robot(scenario, rng)
    made = excitation(scenario, 60.0)
    measured = folder / "measured.csv"
    tips = measure(hidden.scenario, made.commands, rng)
    measured.write_text(measurement_csv(made.commands, tips))
    out = folder / "calibrated.toml"
    done = CliRunner().invoke(
        main, ["calibrate", str(file), str(measured), "--out", str(out), "--json"]
    )
    assert done.exit_code == 0, done.output
    return scenario, hidden, measured, json.loads(done.stdout), done.stderr, out


def test_the_calibrated_model_predicts_the_held_out_tips(calibrated):
    _, _, _, record, _, _ = calibrated
    assert record["validation_rms_before_mm"] > 5.0
    # the tracker's noise alone is 0.2 * sqrt(3) = 0.35 mm RMS
    assert record["validation_rms_after_mm"] <= 0.5
    assert record["rms_after_mm"] <= 0.5
    assert record["validation_max_after_mm"] < 1.5
    assert 0.15 < record["noise_mm"] < 0.3


def test_identifiable_parameters_are_recovered_within_three_standard_errors(calibrated):
    """The forces come out relative to the file's disk mass (only their ratios show), so the
    truth's stiffnesses and pretension are compared in the file's unit of force; and the
    slacks relative to the file's pretension (a cable's tension at rest is pretension -
    cable_stiffness * slack: the truth's slacks are those that give its tensions with the
    file's pretension)."""
    scenario, hidden, _, record, _, _ = calibrated
    truth = dict(hidden.truth)
    physics = physics_options(load_scenario("paper-double"))
    unit = physics.disk_mass / truth["physics.disk_mass"]
    for name in ("physics.bending_stiffness", "physics.cable_stiffness", "physics.pretension"):
        truth[name] *= unit
    shift = (physics.pretension - truth["physics.pretension"]) / truth["physics.cable_stiffness"]
    for name in [n for n in truth if n.startswith("physics.cable_slack")]:
        truth[name] += shift
    checked = 0
    for name, p in record["parameters"].items():
        if not p["identifiable"]:
            continue
        z = (p["value"] - truth[name]) / p["std"]
        assert abs(z) <= 3.0, (name, p["value"], truth[name], p["std"])
        checked += 1
    assert checked >= 15  # lengths, radii, turns, the base's pose, stiffnesses, most slacks
    geometry = [n for n, p in record["parameters"].items() if p["group"] == "geometry"]
    assert all(record["parameters"][n]["identifiable"] for n in geometry)


def test_what_the_tip_cannot_show_is_kept_and_said(calibrated):
    scenario, _, _, record, stderr, _ = calibrated
    mass = record["parameters"]["physics.disk_mass"]
    assert not mass["identifiable"] and mass["value"] == mass["before"] and mass["reason"]
    unidentified = [n for n, p in record["parameters"].items() if not p["identifiable"]]
    for name in unidentified:
        p = record["parameters"][name]
        assert f"warning: {name} is not identifiable" in stderr and p["reason"]
        # kept as the file has it, but for a pair of cables whose slacks' difference shows
        mate = p["worst_correlation"]["with"]
        assert p["value"] == p["before"] or ("taut everywhere" in p["reason"] and mate in
                                             unidentified), name  # fmt: skip
    assert len(record["warnings"]) == len(unidentified)


def test_the_calibrated_file_is_a_scenario_like_any(calibrated):
    scenario, hidden, measured, record, _, out = calibrated
    again = load_scenario(out)
    assert isinstance(again.robot.cable_radius, tuple) and again.robot.hole_turn is not None
    assert again.calibration is not None and again.calibration.level
    assert len(again.physics["cable_slack"]) == 8
    for args in (["show", str(out)], ["fk", str(out), "--angles", "0.4,0,0.6,0", "--json"]):
        done = CliRunner().invoke(main, args)
        assert done.exit_code == 0, done.output
    # the file's values are the reported ones
    fitted = parameters(again)
    by_name = {p.name: p.nominal for p in fitted}
    for name, p in record["parameters"].items():
        if name in by_name and not name.startswith("calibration.base_tilt"):
            assert by_name[name] == pytest.approx(p["value"], rel=1e-12, abs=1e-12), name


def test_two_descriptions_of_the_hidden_robot_agree(calibrated):
    """The hidden robot as the synthetic bench builds it (scipy rotations, edited tables)
    and as calibration's parameters build it from its true values predict the same tips:
    the measurements are the physics model run dynamically, within the noise of them."""
    scenario, hidden, measured, _, _, _ = calibrated
    recording = read_recording(measured, scenario.robot)
    rows = np.arange(0, len(recording.t), 25)
    fitted = parameters(scenario)
    values = np.array([hidden.truth[p.name] for p in fitted])
    from contiplan.sim.calibration.prediction import Samples

    samples = Samples(recording.changes[rows], recording.angles[rows])
    predicted = Predictor(scenario, fitted, samples).tips(values)
    error = np.linalg.norm(predicted - recording.tip[rows], axis=1)
    assert np.sqrt(np.mean(error**2)) < 0.45


def test_a_new_plan_compensated_with_the_calibrated_model_follows_on_the_hidden_robot(calibrated):
    scenario, hidden, _, _, _, out = calibrated
    before = execute_plan(scenario, hidden.scenario)
    after = execute_plan(load_scenario(out), hidden.scenario)
    assert before.planned and after.planned
    note = f"before {before}, after {after}"
    assert after.max_error_mm <= 1.0 and after.contacts == 0, note
    assert before.max_error_mm > 5.0, note
