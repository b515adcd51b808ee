"""The quasi-static prediction of calibration against the physics model it stands for:
MuJoCo's own forces, MuJoCo run to rest, the drive of contiplan.sim.statics, finite
differences, and the dynamic run of a slow excitation."""

from __future__ import annotations

import numpy as np
import pytest

from contiplan import Robot, load_scenario
from contiplan.io.scenario_files import scenario_from_dict, scenario_to_dict
from contiplan.robot.cables import cable_length_changes
from contiplan.robot.kinematics import tip

mujoco = pytest.importorskip("mujoco")

from contiplan.sim import physics_options  # noqa: E402
from contiplan.sim.calibration.chain import Chain, forces, pose, settle  # noqa: E402
from contiplan.sim.calibration.drive import holding_tensions  # noqa: E402
from contiplan.sim.calibration.excitation import excitation  # noqa: E402
from contiplan.sim.calibration.parameters import parameters  # noqa: E402
from contiplan.sim.calibration.prediction import Predictor, Samples  # noqa: E402
from contiplan.sim.model import M, build_model  # noqa: E402
from contiplan.sim.run import CableCommands, simulate  # noqa: E402
from contiplan.sim.statics import holding_tensions as mujoco_holding  # noqa: E402

BEND = np.array([0.5, 0.4, 0.7, -1.1])


def scenario_with(robot: dict | None = None, physics: dict | None = None):
    data = scenario_to_dict(load_scenario("paper-single"))
    data["robot"] |= robot or {}
    data["physics"] = physics or {}
    data["goal"].pop("angles", None)
    return scenario_from_dict(data)


CASES = {
    "paper": scenario_with(),
    "calibrated": scenario_with(
        {"segment_lengths": [245.0, 256.0], "cable_radius": [19.0, 21.0], "hole_turn": [4.0, -3.0]},
        {
            "cable_slack": [0.3, 0.0, 0.1, 0.0, 0.5, 0.2, 0.0, 0.1],
            "gravity": [300.0, -200.0, -9800.0],
        },
    ),
    "hooke": scenario_with(physics={"joint": "hooke"}),
    "disk-chain": scenario_with(
        {"segment_lengths": [250.0, 250.0], "model": "disk-chain", "disk_half_spacing": 25.0}
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_the_chains_forces_are_mujocos(case):
    """At random poses and servo targets (cables taut, slack and at the force limit), the
    energy's gradient is minus MuJoCo's joint forces (springs, servos, gravity), the cable
    lengths and the disks are MuJoCo's, and the Hessian is the gradient's derivative."""
    scenario = CASES[case]
    model = build_model(scenario, physics_options(scenario, True), check_step=False)
    chain = Chain.of(scenario.robot, model.options)
    rng = np.random.default_rng(3)
    for trial in range(3):
        theta = chain.free_angles(BEND * rng.uniform(0.3, 1.2))[None]
        theta = theta + rng.normal(0.0, 0.02, theta.shape)
        data = model.data_at(BEND)
        data.qpos[model.stage_qpos + 1 if model.stage_qpos >= 0 else 0 :] = (
            theta @ chain.expand.T
        )[0]
        mujoco.mj_fwdPosition(model.model, data)
        stretch = rng.uniform(-0.2, 1.5, scenario.robot.n_cables) * (1 + 3 * (trial == 2))
        targets = model.cable_lengths(data) - stretch
        data.ctrl[model.actuators] = targets * M
        mujoco.mj_forward(model.model, data)
        state = forces(chain, theta, targets[None])
        np.testing.assert_allclose(state.lengths[0], model.cable_lengths(data), atol=1e-9)
        np.testing.assert_allclose(state.tensions[0], model.tensions(data), atol=1e-6)
        np.testing.assert_allclose(
            pose(chain, theta).origins[0, 1:],
            np.asarray(data.xpos)[model.disk_bodies] / M,
            atol=1e-9,
        )
        force = (data.qfrc_passive + data.qfrc_actuator - data.qfrc_bias) / M  # N mm
        np.testing.assert_allclose(
            state.gradient[0], -(force @ chain.expand), atol=1e-7 * np.abs(force).max()
        )
        h, f = 1e-6, chain.n_free
        numeric = np.empty((f, f))
        for j in range(f):
            step = np.zeros(f)
            step[j] = h
            up = forces(chain, theta + step, targets[None], hessian=False).gradient[0]
            down = forces(chain, theta - step, targets[None], hessian=False).gradient[0]
            numeric[:, j] = (up - down) / (2 * h)
        assert state.hessian is not None
        scale = np.abs(numeric).max()
        np.testing.assert_allclose(state.hessian[0], numeric, atol=1e-6 * scale)


def test_the_rest_pose_is_where_mujoco_comes_to_rest():
    scenario = CASES["calibrated"]
    options = physics_options(scenario, True)
    model = build_model(scenario, options)
    chain = Chain.of(scenario.robot, model.options)
    q = BEND[None]
    targets = model.commanded_lengths(cable_length_changes(scenario.robot, q)) - 0.1
    rest = settle(chain, targets, chain.free_angles(q))
    assert rest.converged.all()
    data = model.data_at(BEND)
    data.qpos[:] = (rest.theta @ chain.expand.T)[0] + 5e-4  # nudged off the rest
    data.ctrl[model.actuators] = targets[0] * M
    for _ in range(int(16.0 / model.options.timestep)):
        mujoco.mj_step(model.model, data)
    settled = np.asarray(data.xpos)[model.disk_bodies] / M
    np.testing.assert_allclose(pose(chain, rest.theta).origins[0, 1:], settled, atol=1e-3)


@pytest.mark.parametrize("case", ["paper", "calibrated"])
def test_the_drives_holding_tensions_are_the_physics_models(case):
    scenario = CASES[case]
    model = build_model(scenario, physics_options(scenario, True), check_step=False)
    chain = Chain.of(scenario.robot, model.options)
    qs = np.array([[0.0, 0.0, 0.0, 0.0], BEND, [1.2, 2.0, -0.9, 0.3], [0.05, -3.0, 1.4, 1.0]])
    expected = np.array([mujoco_holding(model, q, False) for q in qs])
    np.testing.assert_allclose(holding_tensions(chain, qs), expected, atol=1e-7)


def test_the_predictions_derivatives_are_its_differences():
    scenario = scenario_from_dict(
        {**scenario_to_dict(CASES["calibrated"]), "calibration": {"level": True}}
    )
    rng = np.random.default_rng(5)
    q = BEND * rng.uniform(0.2, 1.3, (12, 1))
    samples = Samples(cable_length_changes(scenario.robot, q), q)
    fitted = parameters(scenario)
    values = np.array([p.nominal + 0.3 * p.scale for p in fitted])
    jac = Predictor(scenario, fitted, samples).jacobian(values)
    for k, parameter in enumerate(fitted):
        h = 1e-3 * parameter.scale
        up, down = values.copy(), values.copy()
        up[k] += h
        down[k] -= h
        numeric = (
            Predictor(scenario, fitted, samples).tips(up)
            - Predictor(scenario, fitted, samples).tips(down)
        ) / (2 * h)
        size = max(np.abs(numeric).max(), 1e-9)
        assert np.abs(jac[:, :, k] - numeric).max() <= 1e-4 * size + 1e-9, parameter.name


def test_slow_excitations_are_quasi_static():
    """The excitation run dynamically on the physics model stays near the prediction at rest
    (the quasi-static premise of the fit), and the prediction of the straight robot is the
    straight robot."""
    scenario = load_scenario("paper-double")
    made = excitation(scenario, 60.0)
    c = made.commands
    options = physics_options(scenario, True)
    run = simulate(scenario, CableCommands(c.t, c.changes, c.angles, "export"), options)
    executed = run.tip[run.moving][: len(c.t)]
    rows = np.arange(0, len(c.t), 30)
    predicted = Predictor(scenario, [], Samples(c.changes[rows], c.angles[rows])).base_tips(
        np.zeros(0)
    )
    error = np.linalg.norm(executed[rows] - predicted, axis=1)
    assert np.sqrt(np.mean(error**2)) < 0.1 and error.max() < 0.6
    np.testing.assert_allclose(predicted[0], tip(scenario.robot, c.angles[0]), atol=1e-9)


def test_a_robot_on_a_stage_rests_on_its_stage():
    robot = Robot((100.0, 100.0), 5, 5.0, 4.0, insertion=(0.0, 150.0))
    data = scenario_to_dict(load_scenario("paper-single"))
    data["robot"] = {
        **scenario_to_dict(load_scenario("paper-single"))["robot"],
        "segment_lengths": [100.0, 100.0],
        "body_radius": 5.0,
        "cable_radius": 4.0,
        "insertion": [0.0, 150.0],
        "angle_min": list(robot.angle_min),
        "angle_max": list(robot.angle_max),
    }
    data["start"] = {"angles": [20.0, 0.0, 0.0, 0.0, 0.0]}
    data["goal"] = {"position": [0.0, 0.0, 250.0]}
    data["obstacles"] = []
    data["physics"] = {"gravity": [0.0, 0.0, 0.0], "bending_stiffness": 2e4}  # a thin robot
    scenario = scenario_from_dict(data)
    q = np.array([[30.0, 0.4, 0.2, 0.3, -1.0], [120.0, 0.2, 1.0, 0.5, 2.0]])
    samples = Samples(cable_length_changes(scenario.robot, q), q)
    predicted = Predictor(scenario, [], samples).base_tips(np.zeros(0))
    # without gravity the calibrated drive holds the planned shape, on the stage's s (up to
    # what the least-squares holding tensions leave unbalanced)
    np.testing.assert_allclose(predicted, tip(scenario.robot, q), atol=0.05)
