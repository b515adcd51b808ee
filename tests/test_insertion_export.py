"""Commands of a robot on an insertion stage (SPEC §14): the stage's s in exported files
(`insertion_mm`), in the streamed lines (`STAGE 1`, s after the cable values) and back out
of the simulated controller; the cable lengths do not depend on s; robots without a stage
get what they always got."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import serial
from click.testing import CliRunner

from contiplan.cli import main
from contiplan.control.command_files import (
    column_names,
    meta_from_comment,
    read_csv,
    render,
    to_json,
)
from contiplan.control.commands import cable_rates, commands_from_plan
from contiplan.control.stream import (
    DEFAULT_STAGE_TEMPLATE,
    ActuatorModel,
    LineChannel,
    check_template,
    command_lines,
    greeting,
)
from contiplan.errors import InputError
from contiplan.io.records import read_plan
from contiplan.planning.trajectory import fit_blend, fit_spline, joint_units, rebuild
from contiplan.robot.cables import cable_angles, cable_length_changes, straight_cable_lengths
from contiplan.robot.kinematics import disk_frames
from tests.checks import insertion_demo
from tests.test_stream import SimThread, pty_pair

RATE = 20.0
STAGE_STATS = ("insertion_max_error_mm", "insertion_rms_error_mm", "insertion_final_error_mm")


def invoke(*args: str):
    return CliRunner().invoke(main, list(args))


@pytest.fixture(scope="module")
def stage_plan(tmp_path_factory):
    """`contiplan plan --json` of the insertion demo, saved as a file."""
    folder = tmp_path_factory.mktemp("stage")
    scenario = folder / "demo.toml"
    scenario.write_text(insertion_demo())
    result = invoke("plan", str(scenario), "--json")
    assert result.exit_code == 0, result.output
    record = json.loads(result.stdout)
    assert record["status"] == "reached"
    path = folder / "plan.json"
    path.write_text(result.stdout)
    return path


@pytest.fixture(scope="module")
def stage_commands(stage_plan):
    return commands_from_plan(stage_plan, RATE)


def plan_motion(path):
    """(robot, configurations at the commands' times) of a saved plan, rebuilt from its
    record's spline on its own (not through contiplan.control.commands)."""
    record = json.loads(path.read_text())
    scenario = read_plan(path)[0]
    spline = record["spline"]
    trajectory = rebuild(spline["knots"], spline["points"], spline["method"])
    return scenario.robot, trajectory


def csv_of(path, *args):
    result = invoke("export", str(path), "--rate", f"{RATE:g}", *args)
    assert result.exit_code == 0, result.output
    return result.stdout


# --------------------------------------------------------------------------------------------
# Command files
# --------------------------------------------------------------------------------------------


def test_the_csv_has_an_insertion_column_equal_to_the_plans_s(stage_plan, tmp_path):
    target = tmp_path / "cmd.csv"
    target.write_text(csv_of(stage_plan))
    comment, names, table = read_csv(target)
    assert names.count("insertion_mm") == 1
    assert names.index("insertion_mm") == names.index("len_2_4_mm") + 1
    assert names.index("beta_1_rad") == names.index("insertion_mm") + 1
    assert table.shape[1] == len(names) == 1 + 8 + 8 + 1 + 4
    meta = meta_from_comment(comment)
    assert meta["insertion_min_mm"] == "0.0" and meta["insertion_max_mm"] == "150.0"
    assert "insertion_mm insertion stage position" in comment
    robot, trajectory = plan_motion(stage_plan)
    scale = float(meta["time_scale"])
    q = trajectory.angles(np.minimum(table[:, 0] / scale, trajectory.duration))
    col = {name: table[:, j] for j, name in enumerate(names)}
    np.testing.assert_allclose(col["insertion_mm"], q[:, 0], rtol=0, atol=1e-9)
    attitude = np.column_stack([col[f"{a}_{i}_rad"] for i in (1, 2) for a in ("beta", "gamma")])
    np.testing.assert_allclose(attitude, q[:, 1:], rtol=0, atol=1e-12)
    # the stage really moves in this plan, so the column carries information
    assert col["insertion_mm"].max() - col["insertion_mm"].min() > 10.0
    assert np.all(col["insertion_mm"] >= -1e-9) and np.all(col["insertion_mm"] <= 150 + 1e-9)
    peak = np.abs(np.diff(col["insertion_mm"])).max() * RATE
    assert peak <= float(meta["peak_insertion_speed_mm_s"]) * (1 + 1e-6)


def test_cable_lengths_with_a_stage_are_those_without_it(stage_commands, stage_plan):
    """The stage moves the whole robot: the commanded changes equal those of the same robot
    without a stage at the same angles, and the absolute lengths equal the distances between
    consecutive holes of the robot lifted by s (computed from the disk frames here)."""
    robot, _ = plan_motion(stage_plan)
    bare = dataclasses.replace(robot, insertion=None)
    np.testing.assert_allclose(
        stage_commands.changes,
        cable_length_changes(bare, stage_commands.attitude),
        rtol=0,
        atol=1e-12,
    )
    np.testing.assert_array_equal(straight_cable_lengths(bare), straight_cable_lengths(robot))
    rows = np.linspace(0, len(stage_commands.t) - 1, 7).astype(int)
    psi = cable_angles(robot)
    k = robot.disks_per_segment
    for j in rows:
        q = stage_commands.angles[j]
        frames = np.concatenate([robot.root_frames(q)[None], disk_frames(robot, q)])
        assert frames[0, 2, 3] == pytest.approx(stage_commands.insertion_mm[j])
        for c, angle in enumerate(psi):
            local = np.array([robot.cable_radius * np.cos(angle),
                              robot.cable_radius * np.sin(angle), 0.0, 1.0])  # fmt: skip
            holes = np.array([f @ local for f in frames[: (c // 4 + 1) * k + 1]])[:, :3]
            length = np.linalg.norm(np.diff(holes, axis=0), axis=1).sum()
            assert stage_commands.lengths[j, c] == pytest.approx(length, abs=1e-9)


def test_cable_rates_ignore_the_stage(stage_plan):
    """The time scaling's cable speeds and accelerations are those of the angles alone."""
    robot, trajectory = plan_motion(stage_plan)
    bare = dataclasses.replace(robot, insertion=None)
    angles_only = rebuild(trajectory.knots, trajectory.points[:, 1:], trajectory.method)
    tau = np.linspace(0.0, trajectory.duration, 301)
    speed, accel = cable_rates(robot, trajectory, tau)
    bare_speed, bare_accel = cable_rates(bare, angles_only, tau)
    np.testing.assert_allclose(speed, bare_speed, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(accel, bare_accel, rtol=1e-9, atol=1e-9)


def test_the_json_file_carries_insertion_mm(stage_plan, stage_commands):
    result = invoke("export", str(stage_plan), "--rate", f"{RATE:g}", "--format", "json")
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    n = len(stage_commands.t)
    assert np.shape(doc["insertion_mm"]) == (n,)
    assert np.shape(doc["angles"]) == (n, 4)  # the attitude angles, like the CSV's columns
    assert doc["units"]["insertion_mm"] == "mm" and doc["units"]["angles"] == "rad"
    assert doc["insertion_min_mm"] == 0.0 and doc["insertion_max_mm"] == 150.0
    assert doc["peak_insertion_speed_mm_s"] > 0
    np.testing.assert_array_equal(doc["insertion_mm"], stage_commands.angles[:, 0])
    np.testing.assert_array_equal(doc["angles"], stage_commands.angles[:, 1:])
    # the CSV's column is the same numbers, written exactly
    lines = csv_of(stage_plan).splitlines()
    at = lines[1].split(",").index("insertion_mm")
    column = [float(row.split(",")[at]) for row in lines[2:]]
    assert column == doc["insertion_mm"]


def test_files_of_robots_without_a_stage_have_no_stage_entries(plan_path):
    commands = commands_from_plan(plan_path, RATE)
    assert commands.stage == 0 and commands.insertion_mm is None
    assert commands.peak_insertion_speed is None
    text = render(commands, "csv")
    assert "insertion" not in text
    assert text.splitlines()[1].split(",") == column_names(2)
    doc = to_json(commands)
    assert not [key for key in doc if "insertion" in key] and "insertion_mm" not in doc["units"]
    assert np.shape(doc["angles"]) == (len(commands.t), 4)
    assert "cable_angles_deg" not in text and "cable_angles_deg" not in doc


def test_the_cable_layout_is_named_only_when_it_is_not_the_papers(plan_path, tmp_path):
    """Writing the paper's holes out changes nothing; other layouts say theirs."""
    record = json.loads(plan_path.read_text())
    default = csv_of(plan_path)
    files = {}
    for name, holes in (("four", [0, 90, 180, 270]), ("turned", [45, 135, 225, 315]),
                        ("three", [0, 120, 240])):  # fmt: skip
        changed = json.loads(json.dumps(record))
        changed["scenario"]["robot"]["cable_angles"] = holes
        path = tmp_path / f"{name}.json"
        path.write_text(json.dumps(changed))
        files[name] = csv_of(path)
    assert files["four"] == default
    for name, holes in (("turned", "45.0,135.0,225.0,315.0"), ("three", "0.0,120.0,240.0")):
        target = tmp_path / f"{name}.csv"
        target.write_text(files[name])
        comment, names, _ = read_csv(target)
        assert meta_from_comment(comment)["cable_angles_deg"] == holes
        # the rest of the comment is what it was
        rest = comment.replace(f" cable_angles_deg={holes}", "")
        assert rest.split(";")[1:] == default.splitlines()[0].split(";")[1:]
    assert files["turned"].splitlines()[1:] != default.splitlines()[1:]  # other holes


def test_the_plan_records_trajectory_names_s(stage_plan, plan_path):
    trajectory = json.loads(stage_plan.read_text())["trajectory"]
    q = np.array(trajectory["angles"])
    assert q.shape[1] == 5
    np.testing.assert_array_equal(trajectory["insertion_mm"], q[:, 0])
    assert "insertion_mm" not in json.loads(plan_path.read_text())["trajectory"]


# --------------------------------------------------------------------------------------------
# Joint speeds: s counts in units of the robot's length
# --------------------------------------------------------------------------------------------


def test_the_stage_moves_at_the_joint_speed_in_length_units(stage_plan):
    """Timing a path by its fastest coordinate in rad/s would make a 135 mm insertion take
    minutes at 0.2 rad/s; in units of the robot's length (200 mm) s moves at up to 40 mm/s."""
    robot, trajectory = plan_motion(stage_plan)
    units = joint_units(robot)
    assert units is not None and units.tolist() == [200.0, 1.0, 1.0, 1.0, 1.0]
    t = np.linspace(0.0, trajectory.duration, 4001)
    speed = np.abs(trajectory.velocity(t)) / units
    assert speed.max() <= 0.2 * (1 + 1e-3)
    assert trajectory.duration < 60.0
    assert joint_units(dataclasses.replace(robot, insertion=None)) is None


def test_fit_spline_and_blend_time_s_in_length_units():
    rng = np.random.default_rng(3)
    points = np.column_stack([np.linspace(0.0, 120.0, 6), rng.uniform(-1, 1, (6, 4))])
    units = np.array([200.0, 1, 1, 1, 1])
    for fit in (fit_spline, fit_blend):
        timed = fit(points, 0.2, units)
        t = np.linspace(0.0, timed.duration, 6001)
        assert (np.abs(timed.velocity(t)) / units).max() <= 0.2 * (1 + 1e-3)
        # without units the same points are timed by the mm of s, far slower
        assert fit(points, 0.2).duration > 5 * timed.duration
        np.testing.assert_array_equal(fit(points, 0.2).knots, fit(points, 0.2, None).knots)
    # units of one are the points as they are
    angles = points[:, 1:]
    np.testing.assert_allclose(
        fit_spline(angles, 0.2, np.ones(4)).knots, fit_spline(angles, 0.2).knots, rtol=1e-12
    )


# --------------------------------------------------------------------------------------------
# Streaming
# --------------------------------------------------------------------------------------------


def test_host_to_simulated_controller_carries_s_and_the_cables(stage_plan, stage_commands):
    """`contiplan stream` to the simulated controller over a pty: the controller parses every
    command's s and cable values back, and its stage drive tracks s."""
    with pty_pair() as (controller_end, device):
        sim = SimThread(controller_end, actuator=ActuatorModel(time_constant_s=0.0))
        result = invoke("stream", str(stage_plan), "--port", device, "--rate", f"{RATE:g}",
                        "--no-realtime", "--timeout", "2")  # fmt: skip
        report = sim.join()
    assert result.exit_code == 0, result.output
    controller = sim.controller
    assert controller.received[0].endswith(" STAGE 1")
    assert report.completed and report.stage == 1 and report.cables == 8
    executed = controller.executed
    n = len(stage_commands.t)
    assert [c.seq for c in executed] == list(range(n))
    s = np.array([c.insertion for c in executed])
    values = np.array([c.values for c in executed])
    np.testing.assert_allclose(s, stage_commands.insertion_mm, rtol=0, atol=5e-7)
    np.testing.assert_allclose(values, stage_commands.changes, rtol=0, atol=5e-7)
    np.testing.assert_allclose([c.t for c in executed], stage_commands.t, rtol=0, atol=5e-7)
    # an ideal drive lags exactly one tick of the zero-order hold (SPEC: docs/protocol.md)
    assert report.insertion_max_error_mm == pytest.approx(np.abs(np.diff(s)).max(), abs=1e-12)
    assert report.last_insertion_mm == s[-1]
    assert len(report.max_error_mm) == 8
    np.testing.assert_allclose(report.max_error_mm, np.abs(np.diff(values, axis=0)).max(axis=0),
                               atol=1e-12)  # fmt: skip
    summary = report.to_dict()
    assert summary["stage"] == 1 and all(summary[key] is not None for key in STAGE_STATS)
    from contiplan.cli.control import _report_text

    assert "stage" in _report_text(report, "pty")


def test_the_dry_run_lines_end_in_s(stage_plan, stage_commands):
    result = invoke("stream", str(stage_plan), "--dry-run", "--rate", f"{RATE:g}")
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    n = len(stage_commands.t)
    assert lines[0] == f"HELLO contiplan 1 CABLES 8 RATE 20 COUNT {n} VALUES changes STAGE 1"
    assert lines[-1] == f"END {n}"
    words = [line.split() for line in lines[1:-1]]
    assert {len(w) for w in words} == {3 + 8 + 1}
    np.testing.assert_allclose([float(w[-1]) for w in words], stage_commands.insertion_mm,
                               rtol=0, atol=5e-7)  # fmt: skip
    absolute = invoke("stream", str(stage_plan), "--dry-run", "--rate", f"{RATE:g}",
                      "--values", "lengths", "--format", "L{seq};{s:.2f};{values_csv}")  # fmt: skip
    assert absolute.exit_code == 0, absolute.output
    first = absolute.stdout.splitlines()[1].split(";")
    assert first[1] == f"{stage_commands.insertion_mm[0]:.2f}"
    np.testing.assert_allclose([float(v) for v in first[2].split(",")],
                               stage_commands.lengths[0], atol=5e-7)  # fmt: skip


def test_streams_of_robots_without_a_stage_are_unchanged(plan_path):
    commands = commands_from_plan(plan_path, RATE)
    result = invoke("stream", str(plan_path), "--dry-run", "--rate", f"{RATE:g}")
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    assert "STAGE" not in lines[0]
    assert lines[0] == greeting(8, RATE, len(commands.t))
    assert lines[1:-1] == command_lines(commands.t, commands.changes, "CMD {seq} {t:.6f} {values}")


@pytest.mark.parametrize(
    ("plan", "template", "message"),
    [
        ("stage", "C{seq},{values_csv}", "must carry the insertion stage's s"),
        ("paper", "C{seq},{s},{values_csv}", "unknown field {s}"),
        ("paper", "C{seq},{insertion}", "unknown field {insertion}"),
    ],
)
def test_templates_must_fit_the_stage(stage_plan, plan_path, plan, template, message):
    path = stage_plan if plan == "stage" else plan_path
    result = invoke("stream", str(path), "--dry-run", "--format", template)
    assert result.exit_code == 2, result.output
    assert "--format" in result.stderr and message in result.stderr
    assert "Traceback" not in result.output and result.stdout == ""


def test_protocol_helpers_with_a_stage():
    check_template(DEFAULT_STAGE_TEMPLATE, 8, stage=1)
    lines = command_lines([0.0, 0.1], np.zeros((2, 2)), insertion=[-1e-12, 12.3456789])
    assert lines == ["CMD 0 0.000000 0.000000 0.000000 0.000000",
                     "CMD 1 0.100000 0.000000 0.000000 12.345679"]  # fmt: skip
    assert greeting(6, 10.0, 2, per_segment=3, stage=1).endswith(" PER_SEGMENT 3 STAGE 1")
    with pytest.raises(InputError, match="insertion"):
        command_lines([0.0, 0.1], np.zeros((2, 2)), insertion=[1.0])


def session(*host_lines):
    """The controller's replies to host lines over a pty, and its report."""
    replies = []
    with pty_pair() as (controller_end, device):
        sim = SimThread(controller_end)
        host = LineChannel(serial.Serial(device, timeout=0, write_timeout=1.0))
        for line in host_lines:
            host.send(line)
            replies.append(host.receive(5.0))
            if replies[-1] is None or replies[-1].startswith("ERR"):
                break
        report = sim.join()
        host.close()
    return replies, report


def test_the_controller_checks_the_stage_value():
    replies, report = session("HELLO contiplan 1 CABLES 4 RATE 10 STAGE 1",
                              "CMD 0 0.0 1 2 3 4 50.5", "CMD 1 0.1 1 2 3 4", )  # fmt: skip
    assert replies[0] == "READY CABLES 4 STAGE 1" and replies[1] == "ACK 0"
    assert replies[2] == "ERR 1 command 1 has 4 values, expected 4 and the stage's s"
    assert report.status == "protocol error" and report.last_insertion_mm == 50.5
    replies, report = session("HELLO contiplan 1 CABLES 4 RATE 10 STAGE 2")
    assert replies[0].startswith("ERR STAGE must be 0 or 1")
    assert report.status == "protocol error"
    # without STAGE a fifth value is one too many, and the report has no stage entries
    replies, report = session("HELLO contiplan 1 CABLES 4 RATE 10", "CMD 0 0.0 1 2 3 4 50.5")
    assert replies == ["READY CABLES 4", "ERR 0 command 0 has 5 values, expected 4"]
    assert report.stage == 0 and "stage" not in report.to_dict()
    assert not [key for key in report.to_dict() if key.startswith("insertion")]
