"""The physics model (contiplan.sim) and `contiplan simulate`.

The model's geometry is checked against SPEC §2-3 (disk frames, cable lengths) and against
independent constructions (rotation matrices, hole-to-hole distances); its statics against
the principle of virtual work; its execution against the plan with gravity off; contacts
against an obstacle moved into the planned path; the command's contract and its message
when mujoco is missing.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest
from click.testing import CliRunner

from contiplan import Obstacle, Robot, cable_length_changes, hole_positions
from contiplan.cli import main
from contiplan.errors import InputError
from contiplan.io.records import read_plan
from contiplan.io.scenario_files import scenario_from_dict, scenario_to_dict
from contiplan.planning.trajectory import rebuild
from contiplan.robot.cables import straight_cable_lengths
from contiplan.robot.kinematics import disk_frames, tip
from contiplan.sim import geometry
from contiplan.sim.model import spec_cable_lengths
from contiplan.sim.mujoco_import import MISSING_MUJOCO
from contiplan.sim.options import PhysicsOptions

mujoco = pytest.importorskip("mujoco")

from contiplan.sim import simulate_trajectory  # noqa: E402
from contiplan.sim.model import build_model  # noqa: E402
from contiplan.sim.run import CableCommands, plan_commands, simulate  # noqa: E402
from contiplan.sim.stability import step_growth  # noqa: E402


def scenario_of(robot: Robot, obstacles=(), physics=None, start=None):
    """A scenario around ``robot``: goal at the straight tip, the given obstacles."""
    doc = {
        "name": "sim-test",
        "robot": {
            "segment_lengths": list(robot.segment_lengths),
            "disks_per_segment": robot.disks_per_segment,
            "body_radius": robot.body_radius,
            "cable_radius": robot.cable_radius,
            "model": robot.model,
            **({"disk_half_spacing": robot.disk_half_spacing} if robot.disk_half_spacing else {}),
        },
        "start": {"angles": [0.0] * robot.dof if start is None else list(start)},
        "goal": {"position": [0.0, 0.0, robot.total_length]},
        "obstacles": [{"center": list(o.center), "radius": o.radius} for o in obstacles],
        "physics": physics or {},
    }
    return scenario_from_dict(doc)


def chain(n=2, k=3, half=20.0, d=12.0, r=12.0) -> Robot:
    return Robot((2 * k * half,) * n, k, d, r, model="disk-chain", disk_half_spacing=half)


def motion(q0, q1, duration):
    """A rest-to-rest quintic from q0 to q1 [rad] in ``duration`` [s]."""
    return rebuild([0.0, duration], np.array([q0, q1], dtype=float), "quintic-blend")


# Poses: straight, planar bends, diagonal and negative bends, unequal segments.
POSES = {
    1: [[0.0, 0.0], [0.5, 0.0], [0.7, np.pi / 2], [-0.6, 0.9], [1.2, -2.4]],
    2: [[0.0] * 4, [0.4, 0.0, 0.6, 0.0], [0.4, 0.7, -0.6, 2.0], [1.0, -1.1, 0.3, 2.9]],
    3: [[0.0] * 6, [0.3, 0.4, -0.5, 1.0, 0.8, -2.0], [0.9, 3.0, 0.2, -0.3, -0.7, 0.5]],
}
ROBOTS = [
    Robot((250.0, 250.0), 5, 30.0, 20.0),  # the paper's
    Robot((120.0,), 1, 10.0, 8.0),
    Robot((200.0, 150.0, 100.0), 4, 15.0, 10.0),
    Robot((300.0,), 8, 20.0, 25.0, model="disk-chain", disk_half_spacing=18.75),
    Robot((60.0, 60.0), 3, 10.0, 9.0, model="disk-chain", disk_half_spacing=10.0),
    Robot((140.0,) * 3, 7, 12.0, 6.0, model="disk-chain", disk_half_spacing=10.0),
]


def robot_id(robot: Robot) -> str:
    return f"{robot.model}-N{robot.n_segments}-k{robot.disks_per_segment}"


# --------------------------------------------------------------------------------------------
# Joint angles: the cv joint is exact, the Hooke joint is not (numpy, no MuJoCo)
# --------------------------------------------------------------------------------------------


def tilt(b, g):
    """Rz(g) Ry(b) Rz(-g), written out from SPEC §2's rotation."""
    cb, sb, cg, sg = np.cos(b), np.sin(b), np.cos(g), np.sin(g)
    return np.array(
        [
            [cg * cg * cb + sg * sg, cg * sg * (cb - 1), cg * sb],
            [cg * sg * (cb - 1), sg * sg * cb + cg * cg, sg * sb],
            [-cg * sb, -sg * sb, cb],
        ]
    )


@pytest.mark.parametrize("b", [1e-9, 0.05, 0.4, -0.9, 2.5])
@pytest.mark.parametrize("g", [0.0, 0.3, np.pi / 4, np.pi / 2, 2.0, -2.8, np.pi])
def test_cv_hinges_reproduce_the_tilt_and_hooke_hinges_only_its_axis(b, g):
    robot = Robot((100.0,), 1, 10.0, 10.0, model="disk-chain", disk_half_spacing=50.0)
    q = [b, g]
    want = tilt(b, g)
    cv = geometry.chain_rotation(geometry.hinge_angles(robot, q, "cv")[0, 0], "cv")
    np.testing.assert_allclose(cv, want, atol=1e-13)
    hooke = geometry.chain_rotation(geometry.hinge_angles(robot, q, "hooke")[0, 0], "hooke")
    np.testing.assert_allclose(hooke[:, 2], want[:, 2], atol=1e-13)  # the disk axis
    # the twist left by a Hooke joint: zero only for bends about the x or y axis
    twist = np.abs(hooke - want).max()
    if min(abs(np.sin(2 * g)), 1.0) * abs(np.sin(b)) ** 2 > 1e-3:
        assert twist > 1e-4
    if abs(np.sin(2 * g)) < 1e-12:
        assert twist < 1e-12


@pytest.mark.parametrize("robot", ROBOTS, ids=robot_id)
def test_chain_frames_are_the_spec_disk_frames(robot):
    for q in POSES[robot.n_segments]:
        if robot.model == "disk-chain":
            want = disk_frames(robot, q)
            np.testing.assert_allclose(geometry.chain_frames(robot, q), want, atol=1e-9)
        else:
            # exact at the reference the chain is fitted to, and within the fourth-order
            # bound s b^4 / 2880 per gap (summed along the robot) elsewhere
            want = disk_frames(robot, q)
            np.testing.assert_allclose(geometry.chain_frames(robot, q, "cv", q), want, atol=1e-9)
            s = np.asarray(robot.segment_lengths) / robot.disks_per_segment
            b = np.abs(np.asarray(q)[0::2]) / robot.disks_per_segment
            bound = robot.disks_per_segment * np.sum(s * b**4 / 2880) * 1.01 + 1e-9
            error = np.abs(geometry.chain_frames(robot, q)[..., :3, 3] - want[..., :3, 3]).max()
            assert error <= bound


# --------------------------------------------------------------------------------------------
# The MuJoCo model at its own configuration: tendon lengths are SPEC §3's cable lengths
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("robot", ROBOTS, ids=robot_id)
def test_tendon_lengths_are_the_spec_cable_lengths(robot):
    """At the model's own configuration (hinges set for q; a fixed-arc chain fitted at q),
    MuJoCo's tendon lengths equal straight length - SPEC §3 change to 1e-6 mm, and the hole
    to hole distances of SPEC's hole positions; the disks sit on SPEC's frames."""
    shared = build_model(scenario_of(robot), check_step=False)
    for q in POSES[robot.n_segments]:
        if robot.model == "disk-chain":
            model = shared
        else:
            options = PhysicsOptions(reference_angles=tuple(q))
            model = build_model(scenario_of(robot), options, check_step=False)
        data = model.data_at(q)
        lengths = model.cable_lengths(data)
        np.testing.assert_allclose(lengths, spec_cable_lengths(robot, q), rtol=0, atol=1e-6)
        holes = hole_positions(robot, q)  # (N*k + 1, 4N, 3), base first
        hops = np.linalg.norm(np.diff(holes, axis=0), axis=-1)  # (N*k, 4N)
        passes = (
            np.arange(robot.n_disks)[:, None]
            < (np.arange(robot.n_cables) // 4 + 1)[None, :] * robot.disks_per_segment
        )
        np.testing.assert_allclose(lengths, (hops * passes).sum(axis=0), rtol=0, atol=1e-6)
        np.testing.assert_allclose(model.disk_frames(data), disk_frames(robot, q), atol=1e-6)
        np.testing.assert_allclose(
            model.body_polyline(data),
            geometry.body_polyline(robot, disk_frames(robot, q), q if robot.model == "fixed-arc"
                                   else None),
            atol=1e-6,
        )  # fmt: skip
    straight = shared.cable_lengths(shared.data_at(np.zeros(robot.dof)))
    np.testing.assert_allclose(straight, straight_cable_lengths(robot), atol=1e-9)


def test_the_default_fixed_arc_chain_is_within_1e_4_mm_of_spec_at_the_papers_bends():
    robot = ROBOTS[0]
    model = build_model(scenario_of(robot), check_step=False)
    for q in ([0.4, 0.0, 0.6, 0.0], [0.41, 0.53, 0.59, -0.25], [-0.6, 2.0, 0.6, -1.0]):
        error = model.cable_lengths(model.data_at(q)) - spec_cable_lengths(robot, q)
        assert np.abs(error).max() < 1e-4
        assert np.abs(error).max() > 1e-7  # not exact: the fit is, to fourth order


def test_a_hooke_chain_is_exact_for_planar_bends_only():
    robot = ROBOTS[4]
    model = build_model(scenario_of(robot), PhysicsOptions(joint="hooke"), check_step=False)
    for q, exact in (([0.5, 0.0, -0.4, np.pi / 2], True), ([0.5, 0.8, -0.4, 2.0], False)):
        error = model.cable_lengths(model.data_at(q)) - spec_cable_lengths(robot, q)
        assert (np.abs(error).max() < 1e-9) == exact, np.abs(error).max()


# --------------------------------------------------------------------------------------------
# Statics: the cable tensions hold the backbone's springs (virtual work)
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("gamma", "rel"), [(0.0, 1e-4), (np.pi / 2, 1e-4), (0.7, 2e-3)])
def test_tensions_balance_the_backbone_by_virtual_work(gamma, rel):
    """At rest without gravity, for the uniform bending mode of a disk chain:
    sum_c T_c dL_c/dbeta = -K beta / k (K = EI / 2l per joint), with the tensions MuJoCo's
    servos report and dL/dbeta from SPEC §3; and no work along gamma. Bends about the y
    hinge (gamma = 0) and the two x hinges (pi/2) are exact; a diagonal one is isotropic to
    second order in the bend."""
    robot = Robot((160.0,), 4, 10.0, 15.0, model="disk-chain", disk_half_spacing=20.0)
    scenario = scenario_of(robot)
    options = PhysicsOptions(gravity=(0, 0, 0), settle_time=1.5, hold_time=0.0)
    q = np.array([0.5, gamma])
    commands = CableCommands(np.zeros(1), cable_length_changes(robot, q)[None], q[None])
    result = simulate(scenario, commands, options)
    tensions = result.tensions[-1]
    assert tensions.min() > 0  # every cable taut (pretensioned)
    # the pose the robot settled in: the configuration whose FK tip it reached
    from scipy.optimize import least_squares

    reached = least_squares(lambda x: tip(robot, x) - result.tip[-1], q).x
    assert 0.4 < reached[0] < 0.5  # the servos' compliance leaves it a little short
    h = 1e-6
    d_beta = (spec_cable_lengths(robot, reached + [h, 0]) -
              spec_cable_lengths(robot, reached - [h, 0])) / (2 * h)  # fmt: skip
    d_gamma = (spec_cable_lengths(robot, reached + [0, h]) -
               spec_cable_lengths(robot, reached - [0, h])) / (2 * h)  # fmt: skip
    joint = options.bending_stiffness / (2 * robot.disk_half_spacing)  # N mm / rad
    assert tensions @ d_beta == pytest.approx(-joint * reached[0] / 4, rel=rel)
    assert abs(tensions @ d_gamma) < rel * joint * reached[0]


# --------------------------------------------------------------------------------------------
# Execution
# --------------------------------------------------------------------------------------------

PAPER = Robot((250.0, 250.0), 5, 30.0, 20.0)
BEND = [0.45, 0.5, 0.5, -0.4]  # diagonal bends of both segments, like the paper's plans


@pytest.fixture(scope="module")
def paper_motion():
    # as fast as the planner's trajectories go (0.2 rad/s at most)
    return motion(np.zeros(4), BEND, 4.7)


@pytest.mark.parametrize(
    ("robot", "physics", "bound"),
    [
        (PAPER, {}, 1.5),
        (PAPER, {"cable_stiffness": 200.0}, 0.8),
        (chain(), {"cable_stiffness": 200.0}, 1.0),
    ],
    ids=["paper-default", "paper-stiff", "chain-stiff"],
)
def test_without_gravity_the_tip_follows_the_plan(robot, physics, bound, paper_motion):
    """What is left without gravity is the servos' compliance (the bend they need to pull
    against the backbone) and the commands' hold between updates: ~1 mm with the default
    50 N/mm cables, less with stiffer ones."""
    scenario = scenario_of(robot)
    table = {"settle_time": 0.2, "hold_time": 0.5, **physics}
    result = simulate_trajectory(scenario, paper_motion, gravity=False, physics=table)
    summary = result.summary()
    assert result.status == "completed"
    assert summary["max_error_mm"] <= bound, summary["max_error_mm"]
    # the planned tip is the plan's FK, and the motion really moved (by ~200 mm)
    np.testing.assert_allclose(result.planned_tip[-1], tip(robot, BEND), atol=1e-9)
    assert np.linalg.norm(result.tip[-1] - result.tip[0]) > 0.3 * robot.total_length
    assert summary["contacts"] == 0
    assert summary["start_error_mm"] < 1e-6  # straight and unloaded: nothing to sag


@pytest.mark.parametrize("kp", [25.0, 100.0])
def test_the_drive_allows_for_the_cables_stretch_at_any_stiffness(paper_motion, kp):
    """At rest without gravity the cables' stretch (inversely proportional to their gain:
    2.5 mm at the tip with 25 N/mm, 0.64 mm with 100, when the drive allowed for the
    pretension alone) is taken out by the drive's holding tensions, whatever the gain."""
    scenario = scenario_of(PAPER)
    table = {"settle_time": 0.2, "hold_time": 0.5, "cable_stiffness": kp}
    result = simulate_trajectory(scenario, paper_motion, gravity=False, physics=table)
    assert result.summary()["final_error_mm"] < 0.02  # measured: 0.004 mm


def test_gravity_bends_the_robot_off_the_plan(paper_motion):
    scenario = scenario_of(PAPER)
    table = {"settle_time": 0.2, "hold_time": 0.5}
    on = simulate_trajectory(scenario, paper_motion, gravity=True, physics=table).summary()
    off = simulate_trajectory(scenario, paper_motion, gravity=False, physics=table).summary()
    assert on["max_error_mm"] > 3 * off["max_error_mm"] and on["max_error_mm"] > 2.0
    assert on["max_axis_error_mm"][0] > 1.0  # the bent robot sags outwards...
    assert on["axis_error_range_mm"][0][2] < -1.0  # ...and down
    assert on["relative_error"] == pytest.approx(on["max_error_mm"] / 500.0)


def test_a_stiff_model_needs_and_gets_a_shorter_step():
    scenario = scenario_of(PAPER)
    model = build_model(scenario, PhysicsOptions(cable_stiffness=500.0))
    assert model.options.timestep < 1e-3
    assert step_growth(model, model.options.timestep) <= 1.0
    assert step_growth(model, 1e-3) > 1.0
    with pytest.raises(InputError, match=r"physics.timestep = 0.001: is unstable"):
        build_model(scenario, PhysicsOptions(cable_stiffness=500.0, timestep=1e-3))


def test_an_unstable_step_really_rings():
    """What step_growth predicts: at a step it calls unstable the cables ring (tensions
    jump between slack and hundreds of newtons); at the chosen one they stay near the
    pretension."""
    scenario = scenario_of(chain(n=1, k=3))
    q = np.array([0.3, 0.2])
    commands = CableCommands(np.zeros(1), cable_length_changes(chain(n=1, k=3), q)[None],
                             q[None])  # fmt: skip
    options = PhysicsOptions(gravity=(0, 0, 0), cable_stiffness=2000.0, settle_time=0.3,
                             hold_time=0.0)  # fmt: skip
    fine = simulate(scenario, commands, options)
    bad_options = dataclasses.replace(options, timestep=1e-3)
    bad = build_model(scenario, bad_options, check_step=False)
    assert step_growth(bad, 1e-3) > 1.0
    rough = simulate(scenario, commands, bad_options, model=bad)
    spread = np.ptp(fine.tensions[-10:], axis=0).max()
    assert spread < 1.0
    assert rough.status == "diverged" or np.ptp(rough.tensions[-10:], axis=0).max() > 50.0


# --------------------------------------------------------------------------------------------
# Contacts
# --------------------------------------------------------------------------------------------


def grazing_obstacle(robot, trajectory, overlap, radius=15.0):
    """A sphere beside the middle of the motion (off its plane, +y) that the planned body
    tube overlaps by ``overlap`` [mm] at its closest (negative: clears it by that much)."""
    from scipy.optimize import brentq

    t = np.linspace(0.0, trajectory.duration, 201)
    body = geometry.body_polyline(robot, disk_frames(robot, trajectory.angles(t)))
    middle = tip(robot, trajectory.angles(trajectory.duration / 2))

    def clearance(offset):
        centre = middle + [0.0, offset, 0.0]
        return geometry.body_clearance(body, centre[None], [radius], robot.body_radius).min()

    offset = brentq(lambda y: clearance(y) + overlap, 0.0, 300.0)
    return Obstacle(tuple(middle + [0.0, offset, 0.0]), radius)


def test_an_obstacle_moved_into_the_plan_is_touched_and_reported():
    robot = chain()
    trajectory = motion(np.zeros(4), [0.6, 0.0, 0.4, 0.0], 2.0)
    table = {"settle_time": 0.1, "hold_time": 0.2}
    hit = scenario_of(robot, [grazing_obstacle(robot, trajectory, 3.0)])
    miss = scenario_of(robot, [grazing_obstacle(robot, trajectory, -4.0)])
    touched = simulate_trajectory(hit, trajectory, gravity=False, physics=table)
    clear = simulate_trajectory(miss, trajectory, gravity=False, physics=table)
    summary = touched.summary()
    assert summary["planned_min_body_clearance_mm"] == pytest.approx(-3.0, abs=0.5)
    assert summary["contacts"] >= 1
    first = touched.events[0]
    assert first.obstacle == 0 and first.disk >= robot.n_disks - 2
    assert 0.3 < first.start_s < 1.0 < first.end_s  # around the middle of the motion
    assert first.max_force_n > 0 and first.max_penetration_mm > 0
    assert touched.in_contact.any()
    assert clear.summary()["contacts"] == 0 and not clear.in_contact.any()
    assert clear.summary()["executed_min_body_clearance_mm"] > 0


# --------------------------------------------------------------------------------------------
# The command
# --------------------------------------------------------------------------------------------

SPEC_KEYS = {"max_error_mm", "max_axis_error_mm", "relative_error", "contacts",
             "real_time_factor"}  # fmt: skip


@pytest.fixture(scope="module")
def short_plan(tmp_path_factory):
    """A saved plan (``contiplan plan --json``) of a short motion of a small chain robot,
    and the same plan with an obstacle moved into its path afterwards."""
    from contiplan.io.records import plan_record
    from contiplan.pipeline import plan_scenario

    robot = chain()
    goal = tip(robot, [0.5, 0.0, 0.3, 0.0])
    doc = scenario_to_dict(scenario_of(robot))
    doc["goal"] = {"position": goal.tolist(), "tolerance": 0.5}
    doc["physics"] = {"settle_time": 0.1, "hold_time": 0.2, "cable_stiffness": 200.0}
    outcome = plan_scenario(scenario_from_dict(doc), "bas-apf", 0)
    record = json.loads(json.dumps(plan_record(outcome)))
    assert record["status"] == "reached"
    folder = tmp_path_factory.mktemp("plans")
    free = folder / "free.json"
    free.write_text(json.dumps(record))
    obstacle = grazing_obstacle(robot, outcome.trajectory, 2.0)
    record["scenario"]["obstacles"] = [{"center": list(obstacle.center),
                                        "radius": obstacle.radius}]  # fmt: skip
    grazing = folder / "grazing.json"
    grazing.write_text(json.dumps(record))
    return free, grazing, outcome.trajectory.duration


def invoke(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def test_simulate_json_has_the_contract_fields(short_plan):
    free, _, duration = short_plan
    result = invoke("simulate", free, "--no-gravity", "--json")
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    assert set(out) >= SPEC_KEYS
    assert 0 <= out["max_error_mm"] < 1.0
    assert len(out["max_axis_error_mm"]) == 3
    assert max(out["max_axis_error_mm"]) <= out["max_error_mm"] + 1e-12
    assert out["robot_length_mm"] == 240.0
    assert out["relative_error"] == pytest.approx(out["max_error_mm"] / 240.0)
    assert out["contacts"] == 0 and out["real_time_factor"] > 0
    assert out["gravity_mm_s2"] == [0.0, 0.0, 0.0] and out["status"] == "completed"
    series = out["series"]
    t = np.array(series["t"])
    assert t[-1] == pytest.approx(duration + 0.2, abs=0.011)
    errors = np.array(series["tip"]) - np.array(series["planned_tip"])
    np.testing.assert_allclose(errors, series["error"], atol=1e-12)
    moving = t >= 0
    assert np.linalg.norm(errors[moving], axis=1).max() == pytest.approx(out["max_error_mm"])


def test_simulate_reports_a_contact_with_an_obstacle_moved_into_the_path(short_plan):
    _, grazing, _ = short_plan
    result = invoke("simulate", grazing, "--no-gravity", "--json")
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    assert out["contacts"] >= 1
    assert out["planned_min_body_clearance_mm"] < 0
    assert out["contact_events"][0]["obstacle"] == 0
    text = invoke("simulate", grazing, "--no-gravity")
    assert "contacts          " in text.output and "none" not in text.output.split("contacts")[1]


def test_precedence_cli_over_file_over_defaults(short_plan):
    free, _, _ = short_plan
    args = ["--rate", "50", "--physics", "disk_mass=0.01", "--physics", "gravity=[0, 0, -1000]"]
    out = json.loads(invoke("simulate", free, "--json", *args).stdout)
    physics = out["physics"]
    assert out["command_rate_hz"] == 50 and physics["control_rate"] == 50
    assert physics["disk_mass"] == 0.01 and out["gravity_mm_s2"] == [0, 0, -1000]
    assert physics["settle_time"] == 0.1  # from the plan's scenario file
    assert physics["pretension"] == PhysicsOptions().pretension  # the default
    off = json.loads(invoke("simulate", free, "--json", "--no-gravity", "--physics",
                            "gravity=[0, 0, -1000]").stdout)  # fmt: skip
    assert off["gravity_mm_s2"] == [0, 0, 0]


def test_simulate_out_writes_the_folder_atomically(short_plan, tmp_path):
    free, _, _ = short_plan
    target = tmp_path / "sim"
    result = invoke("simulate", free, "--no-gravity", "--out", target)
    assert result.exit_code == 0, result.output
    names = sorted(p.name for p in target.iterdir())
    assert names == ["coordinates.png", "errors.png", "report.json", "simulate.json",
                     "tensions.png"]  # fmt: skip
    for name in ("coordinates.png", "errors.png", "tensions.png"):
        assert (target / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    saved = json.loads((target / "simulate.json").read_text())
    assert set(saved) >= SPEC_KEYS and "tensions" in saved["series"]
    assert [p.name for p in tmp_path.iterdir()] == ["sim"]  # nothing left from the build
    again = invoke("simulate", free, "--no-gravity", "--out", target)  # replaces its own
    assert again.exit_code == 0
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("keep")
    refused = invoke("simulate", free, "--out", other)
    assert refused.exit_code == 2 and "not replacing it" in refused.stderr
    assert (other / "notes.txt").read_text() == "keep"


def test_the_commands_are_the_exports_and_cable_limits_slow_the_plan(short_plan):
    from contiplan.control.commands import commands_from_plan

    free, _, duration = short_plan
    exported = commands_from_plan(free, 100.0)
    scenario, _, trajectory = read_plan(free)
    ours = plan_commands(scenario, trajectory, 100.0)
    assert ours.source == "export"
    np.testing.assert_array_equal(ours.changes, exported.changes)
    np.testing.assert_array_equal(ours.angles, exported.angles)
    out = json.loads(invoke("simulate", free, "--no-gravity", "--json",
                            "--max-cable-speed", "1").stdout)  # fmt: skip
    assert out["command_source"] == "export" and out["time_scale"] > 1.5
    t = np.array(out["series"]["t"])
    assert t[-1] == pytest.approx(out["time_scale"] * duration + 0.2, abs=0.011)
    # the planned tip is the slowed plan's: it ends where the plan ends, later
    planned = np.array(out["series"]["planned_tip"])
    np.testing.assert_allclose(planned[-1], tip(scenario.robot, trajectory.angles(duration)),
                               atol=1e-9)  # fmt: skip
    assert out["max_error_mm"] < 1.0


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--max-cable-speed", "-1"], "--max-cable-speed = -1.0: must be"),
        (["--physics", "disk_mas=0.1"], "physics.disk_mas = 0.1: unknown parameter"),
        (["--physics", "cable_stiffness=-3"], "physics.cable_stiffness = -3: must be > 0"),
        (["--physics", "timestep=0.003"], "physics.timestep = 0.003: must divide"),
        (["--physics", "joint=ball"], "physics.joint = 'ball': must be one of cv, hooke"),
        (["--physics", "nokey"], "--physics = 'nokey': must be KEY=VALUE"),
        (["--rate", "0"], "--rate = 0.0: must be"),
    ],
)
def test_bad_physics_exit_2_naming_the_field(short_plan, args, expected):
    free, _, _ = short_plan
    result = invoke("simulate", free, *args)
    assert result.exit_code == 2
    assert result.stdout == ""
    assert result.stderr.startswith("contiplan: error: " + expected), result.stderr


def test_a_missing_plan_file_exits_2(tmp_path):
    result = invoke("simulate", tmp_path / "nope.json")
    assert result.exit_code == 2 and result.stdout == ""
    assert result.stderr.startswith("contiplan: error: plan = ")


# --------------------------------------------------------------------------------------------
# Without mujoco
# --------------------------------------------------------------------------------------------


def test_without_mujoco_simulate_exits_2_with_the_install_hint(short_plan, monkeypatch):
    free, _, _ = short_plan
    monkeypatch.setitem(sys.modules, "mujoco", None)  # "import mujoco" now fails
    result = invoke("simulate", free, "--json")
    assert result.exit_code == 2
    assert result.stdout == ""
    assert result.stderr == f"contiplan: error: {MISSING_MUJOCO}\n"
    assert MISSING_MUJOCO == ("simulate needs the optional 'mujoco' package: "
                              "pip install 'contiplan[sim]'")  # fmt: skip
    # the rest of contiplan still works
    assert invoke("fk", "paper-single", "--angles", "0,0,0,0", "--json").exit_code == 0


def test_the_rest_of_contiplan_never_imports_mujoco():
    code = (
        "import sys, contiplan, contiplan.cli, contiplan.pipeline, contiplan.sim, "
        "contiplan.sim.geometry, contiplan.cli.simulate\n"
        "from click.testing import CliRunner\n"
        "out = CliRunner().invoke(contiplan.cli.main, ['--help']).output\n"
        "assert 'simulate' in out, out\n"
        "assert 'mujoco' not in sys.modules and 'matplotlib' not in sys.modules\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stderr


def test_scenario_physics_table_survives_a_plan_round_trip():
    robot = chain(n=1)
    scenario = scenario_of(robot, physics={"cable_stiffness": 80.0, "joint": "hooke"})
    again = scenario_from_dict(scenario_to_dict(scenario))
    options = PhysicsOptions.from_table(again.physics)
    assert options.cable_stiffness == 80.0 and options.joint == "hooke"
    assert plan_commands(again, motion([0, 0], [0.2, 0], 1.0), 100.0).changes.shape == (101, 4)
