"""Execution safety on the physics model (SPEC §11): the drive's stretch allowance, the
statics behind gravity compensation, `simulate --compensate`, `export --compensate` and
`plan --verify-execution`."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from contiplan import load_scenario
from contiplan.cli import main
from contiplan.control.command_files import read_csv
from contiplan.io.records import plan_record
from contiplan.pipeline import plan_scenario

mujoco = pytest.importorskip("mujoco")

from contiplan.sim import physics_options, simulate_trajectory  # noqa: E402
from contiplan.sim.model import build_model  # noqa: E402
from contiplan.sim.run import CableCommands, simulate  # noqa: E402
from contiplan.sim.stability import free_basis, tendon_jacobian  # noqa: E402
from contiplan.sim.statics import holding_tensions  # noqa: E402

BEND = np.array([0.4, 0.3, 0.6, -0.2])


@pytest.fixture(scope="module")
def plans(tmp_path_factory):
    """The demo's plans (seed 0) of both paper scenarios, saved as `plan --json` saves them."""
    folder = tmp_path_factory.mktemp("plans")
    out = {}
    for name in ("paper-single", "paper-double"):
        outcome = plan_scenario(load_scenario(name), seed=0)
        path = folder / f"{name}.json"
        path.write_text(json.dumps(plan_record(outcome), default=float))
        out[name] = (outcome, path)
    return out


@pytest.mark.parametrize("gravity", [False, True])
def test_holding_tensions_balance_the_model_where_cables_can(gravity):
    """Independent of the solver: the tensions' moments, J^T T, match the springs' and
    gravity's on every joint motion the ties allow, up to what cables cannot do (none
    without gravity); straight and unloaded, every cable carries the pretension."""
    scenario = load_scenario("paper-single")
    model = build_model(scenario, physics_options(scenario, gravity, None))
    tensions = holding_tensions(model, BEND, gravity)
    data = model.data_at(BEND)
    basis = free_basis(model)
    load = np.asarray(data.qfrc_passive) - (np.asarray(data.qfrc_bias) if gravity else 0.0)
    residual = basis.T @ (tendon_jacobian(model, data).T @ tensions - load)
    assert np.all(tensions >= 1.0) and np.all(tensions <= model.options.max_tension)
    relative = np.linalg.norm(residual) / np.linalg.norm(basis.T @ load)
    assert relative < (1e-3 if not gravity else 0.2)
    straight = holding_tensions(model, np.zeros(4), False)
    np.testing.assert_allclose(straight, model.options.pretension, atol=1e-6)


def test_without_gravity_the_executed_tip_follows_every_plan_within_half_a_millimetre():
    """The plan-dependent error of gravity-off runs was the cables' stretch at the tensions
    that hold each bend (2.02 mm for seed 2, 0.77 for seed 0): the drive now allows for it,
    and each command is the setpoint for its own time."""
    scenario = load_scenario("paper-single")
    for seed in (0, 2):
        outcome = plan_scenario(scenario, seed=seed)
        result = simulate_trajectory(scenario, outcome.trajectory, gravity=False)
        assert result.summary()["max_error_mm"] <= 0.5
        assert result.contacts == 0


@pytest.mark.parametrize("name", ["paper-single", "paper-double"])
def test_compensated_commands_follow_the_plan_under_gravity(plans, name):
    outcome, _ = plans[name]
    scenario = outcome.scenario
    plain = simulate_trajectory(scenario, outcome.trajectory, gravity=True).summary()
    fixed = simulate_trajectory(scenario, outcome.trajectory, gravity=True, compensate=True)
    summary = fixed.summary()
    assert plain["compensated"] is False and summary["compensated"] is True
    assert plain["max_error_mm"] > 5.0  # the sag it undoes
    assert summary["max_error_mm"] <= 1.0
    assert summary["contacts"] == 0 and summary["executed_min_body_clearance_mm"] > 0
    # the run reported is the best round of the compensation
    assert summary["max_error_mm"] == min(summary["compensation_round_errors_mm"])


def test_simulate_compensate_json_keeps_the_contract(plans):
    _, path = plans["paper-single"]
    result = CliRunner().invoke(main, ["simulate", str(path), "--gravity", "--compensate",
                                       "--json"])  # fmt: skip
    assert result.exit_code == 0, result.output
    record = json.loads(result.stdout)
    for key in ("max_error_mm", "max_axis_error_mm", "relative_error", "contacts",
                "real_time_factor", "compensated"):  # fmt: skip
        assert key in record
    assert record["compensated"] is True and record["max_error_mm"] <= 1.0


def test_the_compensated_command_file_is_what_the_model_follows(plans, tmp_path):
    """`export --compensate` writes commands that, read back from the file and executed on
    the model with gravity, keep the tip within 1 mm of the plan and touch nothing."""
    outcome, path = plans["paper-double"]
    target = tmp_path / "commands.csv"
    done = CliRunner().invoke(main, ["export", str(path), "--compensate", "--out", str(target)])
    assert done.exit_code == 0, done.output
    comment, names, table = read_csv(target)
    assert "compensated=True" in comment
    dl = [i for i, n in enumerate(names) if n.startswith("dl_")]
    beta = names.index("beta_1_rad")
    commands = CableCommands(table[:, 0], table[:, dl], table[:, beta : beta + 4])
    scenario = outcome.scenario
    result = simulate(scenario, commands, physics_options(scenario, True, None))
    assert result.summary()["max_error_mm"] <= 1.0 and result.contacts == 0
    plain = CliRunner().invoke(main, ["export", str(path), "--format", "json"])
    plain_changes = np.array(json.loads(plain.stdout)["cable_length_changes"])
    assert np.abs(table[:, dl] - plain_changes).max() > 0.1  # the corrections are real


def test_plan_verify_execution_reports_both_runs():
    result = CliRunner().invoke(main, ["plan", "paper-single", "--json", "--verify-execution"])
    assert result.exit_code == 0, result.output
    execution = json.loads(result.stdout)["execution"]
    assert execution["gravity"] is True
    assert execution["uncompensated"]["max_error_mm"] > 5.0  # the robot sags
    assert execution["compensated"]["contacts"] == 0
    assert execution["compensated"]["max_error_mm"] <= 1.0


def test_export_physics_needs_compensate(plans):
    _, path = plans["paper-single"]
    result = CliRunner().invoke(main, ["export", str(path), "--physics", "pretension=10"])
    assert result.exit_code == 2
    assert "--physics = 'pretension=10': only applies with --compensate" in result.stderr
