"""`contiplan calibrate --model arc` end to end on the FTDCR v4 recording (skipped without
the shared folder), the calibrated scenario read back, the replay's at-rest tips from its
model, the ``[calibration.arc]`` table's checks, a fit that does not converge, the
calibrated margin, and a plan with it executed on the calibrated model without contact."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from contiplan.cli import main
from contiplan.errors import InputError
from contiplan.io.scenario import Calibration, Scenario
from contiplan.io.scenario_files import load_scenario, scenario_from_dict, scenario_to_dict
from contiplan.sim.calibration.arc_scenario import errors, predict_tracker
from contiplan.sim.calibration.recording_map import load_recording, read_map
from tests.ftdcr_files import FTDCR, FTDCR_MAP, ROOT, SHARED, needs_shared

SCENARIO = FTDCR
#: The same robot among two spheres: the one calibrated (calibrate keeps the obstacles).
SPHERES = ROOT / "examples" / "scenarios" / "ftdcr-v4-spheres.toml"
MAP = FTDCR_MAP
SKIP = "pattern_label=_tendon[0-9]+_"
#: The held-out target on val.csv [mm], mean offset removed.
TARGET_MM = 6.0


def arguments(out: Path, *extra: str) -> list[str]:
    return ["calibrate", str(SPHERES), str(SHARED / "train.csv"), "--recording", str(MAP),
            "--validate", str(SHARED / "val.csv"), "--model", "arc", "--skip-tips", SKIP,
            "--out", str(out), "--json", *extra]  # fmt: skip


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    """The one real fit: its JSON and the calibrated scenario's path."""
    if not (SHARED / "train.csv").exists():
        pytest.skip("the FTDCR v4 recording is not here")
    out = tmp_path_factory.mktemp("arc") / "calibrated.toml"
    done = CliRunner().invoke(main, arguments(out))
    assert done.exit_code == 0, done.output
    return json.loads(done.stdout), out


@needs_shared
def test_calibrate_arc_reports_every_key_and_beats_the_target(calibrated):
    record, _ = calibrated
    for key in ("rms_before_mm", "rms_after_mm", "validation_rms_before_mm",
                "validation_rms_after_mm", "rms_aligned_mm", "validation_rms_aligned_mm",
                "held_out_p99_mm", "tracker_noise_mm"):  # fmt: skip
        assert np.isfinite(record[key]), key
    assert record["converged"] is True
    assert record["validation_rms_aligned_mm"] <= TARGET_MM
    assert record["validation_rms_after_mm"] < record["validation_rms_before_mm"]
    held = record["validation"]["after"]
    assert held["samples"] == 443
    assert held["mean_mm"] <= held["rms_mm"] <= held["p99_mm"] <= held["max_mm"]
    assert held["p95_aligned_mm"] <= held["p99_aligned_mm"]
    for name, p in record["parameters"].items():
        assert {"value", "std", "identifiable"} <= set(p), name
        assert np.isfinite(p["value"]) and np.isfinite(p["std"]), name


@needs_shared
def test_the_calibrated_file_predicts_what_calibrate_reported(calibrated):
    """Read back, the scenario's model predicts val.csv with the reported errors."""
    record, out = calibrated
    scenario = load_scenario(out)
    assert scenario.calibration is not None and scenario.calibration.arc is not None
    assert scenario.calibration.held_out_p99_mm == pytest.approx(record["held_out_p99_mm"])
    val = load_recording(SHARED / "val.csv", scenario.robot, True, read_map(MAP))
    again = errors(predict_tracker(scenario, val.changes), val.tip)
    assert again["rms_mm"] == pytest.approx(record["validation_rms_after_mm"], rel=1e-9)
    assert again["rms_aligned_mm"] == pytest.approx(record["validation_rms_aligned_mm"], rel=1e-9)
    assert scenario_from_dict(scenario_to_dict(scenario)).calibration == scenario.calibration


@needs_shared
def test_the_replay_at_rest_is_the_arc_models_prediction(calibrated, tmp_path):
    pytest.importorskip("mujoco")
    _, out = calibrated
    lines = (SHARED / "val.csv").read_text(encoding="utf-8").splitlines()
    short = tmp_path / "val6.csv"
    short.write_text("\n".join(lines[:7]) + "\n", encoding="utf-8")
    done = CliRunner().invoke(main, ["simulate", "--commands", str(short), "--recording",
                                     str(MAP), str(out), "--json"])  # fmt: skip
    assert done.exit_code == 0, done.output
    at_rest = np.array(json.loads(done.stdout)["executed"]["quasi_static_tip_tracker"])
    scenario = load_scenario(out)
    commands = load_recording(short, scenario.robot, True, read_map(MAP)).changes
    assert np.allclose(at_rest, predict_tracker(scenario, commands[: len(at_rest)]), atol=1e-9)


@needs_shared
def test_a_fit_out_of_time_says_so_and_writes_nothing(tmp_path):
    out = tmp_path / "calibrated.toml"
    done = CliRunner().invoke(main, arguments(out, "--time-limit", "0.5"))
    assert done.exit_code == 1
    assert json.loads(done.stdout)["converged"] is False
    assert "did not converge" in done.stderr
    assert not out.exists()


@needs_shared
@pytest.mark.parametrize(("rule", "named"), [("pattern_label", "COLUMN=REGEX"),
                                             ("no_such=x", "no_such"),
                                             ("pattern_label=(", "(")])  # fmt: skip
def test_a_bad_skip_rule_is_refused_naming_it(tmp_path, rule, named):
    args = arguments(tmp_path / "c.toml")
    args[args.index(SKIP)] = rule
    done = CliRunner().invoke(main, args)
    assert done.exit_code == 2
    assert "--skip-tips" in done.stderr and named in done.stderr


def test_the_arc_table_is_checked_naming_field_and_value():
    base = scenario_to_dict(load_scenario(SCENARIO))
    arc = {"hole_turn": [0.0] * 3, "bending_stiffness": [4.0, 1.5, 3.0],
           "cable_offset": [0.0] * 9, "friction": [0.01, 0.0, 0.0]}  # fmt: skip
    good = scenario_from_dict({**base, "calibration": {"arc": arc, "held_out_p99_mm": 14.0}})
    assert good.calibration is not None and good.calibration.arc is not None
    for change, field, value in (({"friction": [-0.1, 0.0, 0.0]}, "friction[0]", "-0.1"),
                                 ({"bending_stiffness": [4.0, 1.5]}, "bending_stiffness",
                                  "[4.0, 1.5]"),
                                 ({"marker": "far"}, "marker", "far")):  # fmt: skip
        with pytest.raises(InputError) as caught:
            scenario_from_dict({**base, "calibration": {"arc": {**arc, **change}}})
        assert f"calibration.arc.{field}" in str(caught.value) and value in str(caught.value)
    with pytest.raises(InputError, match="held_out_p99_mm"):
        scenario_from_dict({**base, "calibration": {"held_out_p99_mm": -1.0}})


def calibrated_dict(**safety) -> dict:
    """The FTDCR v4 with a calibration that measured its held-out error, among no
    obstacles (its goal straight ahead)."""
    base = scenario_to_dict(load_scenario(SCENARIO))
    table = {"held_out_p99_mm": 14.0, "tracker_noise_mm": 1.5}
    return {**base, "calibration": table, **({"safety": safety} if safety else {})}


def test_a_calibrated_margin_is_the_held_out_p99_plus_the_tracker_noise():
    scenario = scenario_from_dict(calibrated_dict(margin="calibrated"))
    assert scenario.safety.margin == pytest.approx(15.5)
    assert scenario.safety.source == "calibrated"
    again = scenario_from_dict(scenario_to_dict(scenario))
    assert again.safety == scenario.safety
    for margin, named in (("guessed", "guessed"), (-1.0, "-1.0")):
        with pytest.raises(InputError) as caught:
            scenario_from_dict(calibrated_dict(margin=margin))
        assert "safety.margin" in str(caught.value) and named in str(caught.value)
    plain = {**scenario_to_dict(load_scenario(SCENARIO)), "safety": {"margin": "calibrated"}}
    with pytest.raises(InputError, match="held_out_p99_mm"):
        scenario_from_dict(plain)


@pytest.mark.parametrize("where", ["option", "file"])
def test_plan_states_its_calibrated_margin(tmp_path, where):
    from contiplan.io.toml_writer import to_toml

    data = calibrated_dict(**({"margin": "calibrated"} if where == "file" else {}))
    path = tmp_path / "calibrated.toml"
    path.write_text(to_toml(data), encoding="utf-8")
    args = ["plan", str(path), "--json"] + (["--margin", "calibrated"] if where == "option" else [])
    done = CliRunner().invoke(main, args)
    assert done.exit_code in (0, 1), done.output
    record = json.loads(done.stdout)
    assert record["margin_mm"] == pytest.approx(15.5)
    assert record["margin_source"] == "calibrated"
    assert record["margin_basis"] == {"held_out_p99_mm": 14.0, "tracker_noise_mm": 1.5}


def test_plan_refuses_a_calibrated_margin_without_a_calibration():
    done = CliRunner().invoke(main, ["plan", str(SCENARIO), "--margin", "calibrated", "--json"])
    assert done.exit_code == 2
    assert "--margin" in done.stderr and "held_out_p99_mm" in done.stderr
    done = CliRunner().invoke(main, ["plan", str(SCENARIO), "--margin", "lots"])
    assert done.exit_code == 2 and "lots" in done.stderr
    done = CliRunner().invoke(main, ["plan", str(SCENARIO), "--margin", "2.5", "--json"])
    record = json.loads(done.stdout)
    assert (record["margin_mm"], record["margin_source"]) == (2.5, "option")


def synthetic() -> Scenario:
    """The FTDCR v4 with a made-up arc calibration (uneven holes, stiffening, friction)."""
    base = scenario_to_dict(load_scenario(SPHERES))
    arc = {"hole_turn": [2.0, -1.0, 3.0], "bending_stiffness": [4.0, 1.5, 3.0],
           "cable_offset": [0.1, -0.2, 0.3, 0.0, 0.4, -0.1, 0.2, 0.1, -0.3],
           "friction": [0.01, 0.005, 0.0], "hole_offset": [5.0, -3.0, 1.0] * 3,
           "stiffening": [0.5, 4.0, 1.0], "marker": 4.0}  # fmt: skip
    return scenario_from_dict({**base, "calibration": {"arc": arc}})


def test_compensated_commands_rest_the_model_at_the_planned_configurations():
    """Independent of how they are made: the model's own rest pose (Newton on its energy)
    for the compensated commands is the configuration asked for, all cables taut."""
    from contiplan.sim.calibration.arc_execution import bends_of, compensated_commands
    from contiplan.sim.calibration.arc_model import rest
    from contiplan.sim.calibration.arc_scenario import scenario_parameters

    scenario = synthetic()
    rng = np.random.default_rng(3)
    q = np.column_stack([rng.uniform(0.0, 1.0, 40), rng.uniform(-3.1, 3.1, 40)] * 3)
    commands = compensated_commands(scenario, q)
    settled = rest(scenario.robot, scenario_parameters(scenario), commands)
    assert settled.converged.all()
    assert np.allclose(settled.bends, bends_of(q), atol=1e-9)


def test_the_clearance_check_is_the_distance_to_each_sphere():
    """A straight robot along z: its backbone is the z axis, a sphere beside it at x = d
    clears it by d - radius - body radius."""
    from contiplan.sim.calibration.arc_execution import backbone, sphere_clearance

    scenario = synthetic()
    straight = np.zeros((1, 6))
    points = backbone(scenario.robot, straight)
    assert np.allclose(points[0, :, :2], 0.0)
    assert points[0, -1, 2] == pytest.approx(sum(scenario.robot.straight_lengths))
    lowest = sphere_clearance(scenario, points)[0]
    top = points[0, -1]
    expected = min(np.hypot(o.center[0], o.center[1]) if 0 <= o.center[2] <= top[2]
                   else np.linalg.norm(np.subtract(o.center, top))
                   for o in scenario.scene.obstacles)  # fmt: skip
    expected -= 8.0 + scenario.robot.body_radius
    assert lowest == pytest.approx(expected, abs=0.05)  # points 2.6 mm apart along z


@needs_shared
def test_a_calibrated_margin_plan_executes_without_contact(calibrated):
    """The plan on the calibrated FTDCR v4 among two spheres, with the margin its
    calibration measured, executed on the calibrated model: no contact, and its lowest
    clearance within the model's friction lag of the planned one."""
    from contiplan.sim.calibration.arc_execution import backbone, execute, sphere_clearance

    record, out = calibrated
    done = CliRunner().invoke(main, ["plan", str(out), "--margin", "calibrated", "--json"])
    assert done.exit_code == 0, done.output
    plan = json.loads(done.stdout)
    margin = record["held_out_p99_mm"] + record["tracker_noise_mm"]
    assert plan["margin_mm"] == pytest.approx(margin)
    scenario = load_scenario(out)
    q = np.asarray(plan["trajectory"]["angles"])
    planned = sphere_clearance(scenario, backbone(scenario.robot, q)).min()
    assert planned >= margin - 0.1  # the planner kept the margin (sampled backbone)
    executed = execute(scenario, q)
    assert executed.contacts == 0
    assert executed.clearance_mm.min() >= planned - executed.deviation_mm.max() - 1e-9


def synthetic_recording(path: Path, rows: int = 300) -> None:
    """A recording in the export convention of the FTDCR v4 that the arc model with known
    parameters makes (slow random commands, the tip 0.1 mm noisy)."""
    from contiplan.sim.calibration.arc_model import ArcParameters, predict

    robot = load_scenario(SCENARIO).robot
    truth = ArcParameters(base_position=(1.0, -2.0, -3.0), base_tilt=(1.0, -2.0),
                          hole_turn=(2.0, -3.0, 1.0), bending_stiffness=(4.0, 1.5, 3.0),
                          cable_offset=(0.2, 0.1, 0.3, 0.0, 0.2, 0.1, 0.3, 0.2, 0.1),
                          marker=4.0, friction=(0.01, 0.0, 0.0))  # fmt: skip
    rng = np.random.default_rng(5)
    t = np.linspace(0.0, 1.0, rows)[:, None]
    commands = 3.0 * np.sin(2 * np.pi * rng.uniform(2, 6, (1, 9)) * t
                            + rng.uniform(0, 6.3, (1, 9)))  # fmt: skip
    tips = predict(robot, truth, commands) + 0.1 * rng.standard_normal((rows, 3))
    names = [f"dl_{i}_{j}_mm" for i in (1, 2, 3) for j in (1, 2, 3)]
    lines = [",".join(["t_s", *names, "tip_x_mm", "tip_y_mm", "tip_z_mm"])]
    lines += [",".join(f"{v:.6f}" for v in (0.5 * k, *commands[k], *tips[k])) for k in range(rows)]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def test_calibrate_arc_shows_progress_on_a_terminal_and_fits_a_synthetic_robot(
    tmp_path, monkeypatch
):
    """Without the shared folder too: the fit's progress goes to the bar on a terminal
    (one step per Jacobian), stdout keeps the JSON, and the known robot is recovered."""
    import contextlib

    from contiplan.cli import calibrate_arc

    steps: list[str] = []

    @contextlib.contextmanager
    def bar(total, width=44, transient=False):
        yield steps.append

    monkeypatch.setattr("rich.console.Console.is_terminal", property(lambda self: True))
    monkeypatch.setattr(calibrate_arc, "step_bar", bar)
    train, held = tmp_path / "train.csv", tmp_path / "held.csv"
    synthetic_recording(train)
    synthetic_recording(held, 120)
    out = tmp_path / "calibrated.toml"
    args = ["calibrate", str(SCENARIO), str(train), "--validate", str(held), "--model", "arc"]
    done = CliRunner().invoke(main, [*args, "--out", str(out), "--json"])
    assert done.exit_code == 0, done.output
    record = json.loads(done.stdout)
    assert steps and all(s.startswith("fit: RMS") for s in steps)
    assert record["converged"] and record["validation_rms_aligned_mm"] < 0.5
    assert record["parameters"]["marker"]["value"] == pytest.approx(4.0, abs=0.5)
    assert load_scenario(out).calibration.arc is not None  # type: ignore[union-attr]


def test_arc_options_are_refused_with_the_chain_model(tmp_path):
    path = tmp_path / "train.csv"
    synthetic_recording(path, 40)
    for extra in (["--time-limit", "10"], ["--tracker-noise", "1"], ["--skip-tips", "a=b"]):
        done = CliRunner().invoke(main, ["calibrate", str(SCENARIO), str(path), *extra])
        assert done.exit_code == 2 and extra[0] in done.stderr and "--model arc" in done.stderr


def test_the_chain_fits_run_in_time_keeps_a_recordings_gaps(monkeypatch):
    """The disk-chain fit's correction for the motion runs a mapped recording's commands at
    the control rate over its own times (a lab's log has gaps), not one command per median
    step: the simulated commands span the recording's duration."""
    import types

    from contiplan.sim import run
    from contiplan.sim.calibration import fit
    from contiplan.sim.calibration.measurements import Recording, command_configurations

    scenario = load_scenario(SCENARIO)
    t = np.array([0.0, 0.5, 1.0, 1.5, 9.0, 9.5, 10.0])  # a 7.5 s gap
    changes = np.outer(np.sin(t), np.linspace(-1.0, 1.0, 9))
    recording = Recording("gaps.csv", t, changes, command_configurations(scenario.robot,
                          changes), np.zeros((len(t), 3)), False)  # fmt: skip
    sent = {}

    def simulate(robot, commands, options):
        sent["t"], sent["changes"] = commands.t, commands.changes
        return types.SimpleNamespace(moving=np.ones(len(commands.t), bool), t=commands.t,
                                     tip=np.zeros((len(commands.t), 3)))  # fmt: skip

    monkeypatch.setattr(run, "simulate", simulate)
    made = types.SimpleNamespace(robot=scenario.robot, frame=Calibration(),
                                 options=run.physics_options(scenario))  # fmt: skip
    out = fit._in_motion(scenario, made, (), np.empty(0), recording, recording.tip)
    steps = np.diff(sent["t"])
    assert sent["t"][-1] == pytest.approx(10.0) and np.allclose(steps, steps[0])
    at_gap = np.searchsorted(sent["t"], 5.0)
    between = [np.interp(sent["t"][at_gap], t, changes[:, c]) for c in range(9)]
    assert np.allclose(sent["changes"][at_gap], between, atol=1e-9)  # a servo moving on
    assert out.tip.shape == (len(t), 3) and np.isfinite(out.tip).all()
