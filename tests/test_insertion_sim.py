"""The physics model of a robot on an insertion stage (SPEC §14): a slide joint along the
base's z axis carries the whole chain, a position servo drives it to the plan's s, and the
shaft from (0, 0, min) to the carriage collides like the body tubes.

The replayed plan is the insertion demo of the stage's brief, planned with
``contiplan plan --json``. Its robot is small (4 mm cable radius) for the default backbone
(EI = 2e5 N mm^2): holding its 1.2 rad bend takes ~600 N, beyond the drives' 200 N, so the
scenario's ``[physics]`` table softens the backbone to EI = 2e4 N mm^2 (~50 N), a robot the
cables can hold, as the paper's prototype is.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from contiplan.cli import main
from contiplan.io.scenario_files import load_scenario
from contiplan.robot.kinematics import disk_frames
from contiplan.sim import geometry

mujoco = pytest.importorskip("mujoco")

from contiplan.io.records import read_plan  # noqa: E402
from contiplan.sim import simulate_trajectory  # noqa: E402
from contiplan.sim.mjcf import sliding_mass  # noqa: E402
from contiplan.sim.model import build_model  # noqa: E402
from contiplan.sim.stability import step_growth  # noqa: E402
from tests.checks import insertion_demo  # noqa: E402

PHYSICS = """\
[physics]
bending_stiffness = 20000.0
settle_time = 0.2
hold_time = 0.5
"""
SPEC_KEYS = {"max_error_mm", "max_axis_error_mm", "relative_error", "contacts",
             "real_time_factor"}  # fmt: skip
STAGE_KEYS = {"stage_max_error_mm", "stage_final_error_mm", "final_insertion_mm",
              "planned_final_insertion_mm", "insertion_range_mm"}  # fmt: skip
#: What the stage-less tests accept for a replay without gravity (tests/test_sim.py:
#: the short plan's simulate --json, the cable limits' slowed plan).
TIP_BOUND_MM = 1.0
#: The stage's final position against the commanded s. With the weight fed forward in the
#: servo's bias the only static load on the slide is what has not settled of the chain, and
#: at kp ~ 14 N/mm a 0.1 N residue is 0.007 mm; measured: below 1e-6 mm.
FINAL_STAGE_MM = 0.01
#: The stage's error while moving: the acceleration term a / w^2 of the 30 Hz servo
#: (0.03 mm at 1 m/s^2); measured: 0.023 mm.
MOVING_STAGE_MM = 0.1


def invoke(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture(scope="module")
def stage_plan(tmp_path_factory):
    """The demo's scenario file and its plan (``plan --json``), saved."""
    folder = tmp_path_factory.mktemp("stage")
    scenario = folder / "demo.toml"
    scenario.write_text(insertion_demo() + PHYSICS)
    result = invoke("plan", scenario, "--json")
    assert result.exit_code == 0, result.output
    record = json.loads(result.stdout)
    assert record["status"] == "reached"
    plan = folder / "plan.json"
    plan.write_text(result.stdout)
    return scenario, plan, record


@pytest.fixture(scope="module")
def replay(stage_plan):
    _, plan, _ = stage_plan
    result = invoke("simulate", plan, "--no-gravity", "--json")
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


def test_the_replay_follows_the_plan_and_the_stage_its_s(stage_plan, replay):
    _, _, record = stage_plan
    out = replay
    assert out["status"] == "completed" and out["contacts"] == 0
    assert set(out) >= SPEC_KEYS | STAGE_KEYS
    assert out["max_error_mm"] < TIP_BOUND_MM, out["max_error_mm"]
    final_s = record["trajectory"]["angles"][-1][0]
    assert final_s > 50.0  # the plan does use the stage
    assert out["planned_final_insertion_mm"] == pytest.approx(final_s, abs=1e-9)
    assert abs(out["final_insertion_mm"] - final_s) < FINAL_STAGE_MM
    assert abs(out["stage_final_error_mm"]) < FINAL_STAGE_MM
    assert out["stage_max_error_mm"] < MOVING_STAGE_MM
    low, high = out["insertion_range_mm"]
    assert low == pytest.approx(0.0, abs=FINAL_STAGE_MM) and high < 150.0
    # the executed tip really rose with the stage: the planned tip is the plan's FK with s
    tips = np.array(out["series"]["tip"])
    assert tips[-1, 2] > 250.0
    assert out["executed_min_body_clearance_mm"] > 0


def test_under_gravity_the_stage_holds_its_s(stage_plan):
    """The sliding weight is fed forward in the servo's bias: gravity bends the chain, not
    the stage."""
    _, plan, _ = stage_plan
    out = json.loads(invoke("simulate", plan, "--gravity", "--json").stdout)
    assert out["status"] == "completed"
    assert abs(out["stage_final_error_mm"]) < FINAL_STAGE_MM
    assert out["stage_max_error_mm"] < MOVING_STAGE_MM
    assert out["max_error_mm"] > 1.0  # the chain does sag


def test_gravity_compensation_works_on_a_stage(stage_plan):
    _, plan, _ = stage_plan
    scenario, _, trajectory = read_plan(plan)
    plain = simulate_trajectory(scenario, trajectory, gravity=True).summary()
    fixed = simulate_trajectory(scenario, trajectory, gravity=True, compensate=True).summary()
    assert fixed["compensated"] and fixed["status"] == "completed"
    assert fixed["max_error_mm"] < TIP_BOUND_MM < plain["max_error_mm"]
    assert abs(fixed["stage_final_error_mm"]) < FINAL_STAGE_MM


def test_the_text_output_and_the_folder_show_the_stage(stage_plan, tmp_path):
    _, plan, _ = stage_plan
    target = tmp_path / "sim"
    result = invoke("simulate", plan, "--no-gravity", "--out", target)
    assert result.exit_code == 0, result.output
    assert "insertion stage   final s" in result.output
    names = sorted(p.name for p in target.iterdir())
    assert names == ["coordinates.png", "errors.png", "report.json", "simulate.json",
                     "stage.png", "tensions.png"]  # fmt: skip
    saved = json.loads((target / "simulate.json").read_text())
    series = saved["series"]
    assert len(series["insertion"]) == len(series["t"]) == len(series["planned_insertion"])


# --------------------------------------------------------------------------------------------
# The model: the slide, the shaft, the chain on the carriage
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def stage_model(stage_plan):
    scenario = load_scenario(stage_plan[0])
    return scenario, build_model(scenario)


@pytest.mark.parametrize("s", [0.0, 42.5, 150.0])
def test_the_model_at_a_stage_configuration_is_the_spec_robot(stage_model, s):
    scenario, model = stage_model
    robot = scenario.robot
    q = np.array([s, 0.4, 0.7, -0.6, 2.0])
    data = model.data_at(q)
    assert model.insertion(data) == pytest.approx(s, abs=1e-12)
    # the default fixed-arc chain is within 1e-4 mm of SPEC at such bends (tests/test_sim.py)
    np.testing.assert_allclose(model.disk_frames(data), disk_frames(robot, q), atol=1e-4)
    body = model.body_polyline(data)
    np.testing.assert_allclose(body[:2], [[0.0, 0.0, 0.0], [0.0, 0.0, s]], atol=1e-12)
    planned = geometry.body_polyline(robot, disk_frames(robot, q), insertion=s)
    np.testing.assert_allclose(body, planned, atol=1e-4)
    # the base the disk frames imply is the stage's s (up to the chain's fourth-order fit
    # of the arcs, s b^4 / 2880 a gap: 3e-7 mm here)
    np.testing.assert_allclose(geometry.body_polyline(robot, disk_frames(robot, q)), planned,
                               atol=1e-6)  # fmt: skip
    np.testing.assert_allclose(geometry.chain_frames(robot, q)[..., :3, 3],
                               disk_frames(robot, q)[..., :3, 3], atol=1e-4)  # fmt: skip
    # the shaft runs from (0, 0, min) to the carriage (data_at sized it)
    g = model.shaft_geom
    assert model.model.geom_size[g, 1] == pytest.approx(s / 2 * 1e-3, abs=1e-15)
    assert data.geom_xpos[g, 2] == pytest.approx(s / 2 * 1e-3, abs=1e-15)
    # cable lengths do not depend on s
    flat = model.cable_lengths(model.data_at(np.concatenate([[0.0], q[1:]])))
    np.testing.assert_allclose(model.cable_lengths(data), flat, atol=1e-9)


def test_the_stage_model_is_stable_and_weighs_what_slides(stage_model):
    scenario, model = stage_model
    m = model.model
    assert model.stage_joint >= 0 and m.jnt_type[model.stage_joint] == mujoco.mjtJoint.mjJNT_SLIDE
    assert m.nq == 1 + len(model.qpos(np.zeros(5))) - 1
    carriage = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "stage")
    assert m.body_subtreemass[carriage] == pytest.approx(
        sliding_mass(scenario.robot, model.options)
    )
    assert step_growth(model, model.options.timestep) <= 1.0 + 1e-9


def test_the_shaft_touches_what_is_on_its_axis_and_nothing_below_min(stage_plan, tmp_path):
    """An obstacle grazing the axis halfway up the shaft's travel is touched by the shaft
    (contact events name it disk 0); one on the axis below the stage's foot is not: the
    shaft is the body above (0, 0, min) only."""
    _, plan, record = stage_plan
    doc = json.loads(plan.read_text())
    doc["scenario"]["obstacles"] = [
        {"center": [6.0, 0.0, 60.0], "radius": 2.0},  # 1 mm into the shaft's tube
        {"center": [0.0, 0.0, -30.0], "radius": 5.0},  # below min = 0
    ]
    moved = tmp_path / "moved.json"
    moved.write_text(json.dumps(doc))
    out = json.loads(invoke("simulate", moved, "--no-gravity", "--json").stdout)
    assert out["contacts"] >= 1
    touched = {(e["disk"], e["obstacle"]) for e in out["contact_events"]}
    assert (0, 0) in touched
    assert all(obstacle == 0 for _, obstacle in touched)
    assert out["planned_min_body_clearance_mm"] < 0  # the shaft is part of the body


def test_a_robot_without_a_stage_has_none(stage_plan):
    scenario = load_scenario("paper-single")
    model = build_model(scenario, check_step=False)
    assert (model.stage_joint, model.stage_actuator, model.shaft_geom) == (-1, -1, -1)
    assert "stage" not in model.xml and "shaft" not in model.xml
    assert model.model.nq == len(model.qpos(np.zeros(scenario.robot.dof)))
