"""Cable-length command trajectories (`contiplan export`): time scaling within the cable
limits, rest at both ends, SPEC §3 values at the resampled angles, files and bad arguments."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from contiplan import cable_length_changes
from contiplan.control.command_files import meta_from_comment, read_csv
from contiplan.control.commands import CableLimits, cable_rates, command_trajectory, grid_rates
from contiplan.errors import InputError
from contiplan.io.outputs import write_text
from contiplan.io.records import read_plan
from contiplan.robot.cables import straight_cable_lengths
from tests.test_cli import invoke

RATE = 100.0


@pytest.fixture(scope="module")
def plan(plan_path):
    scenario, _, trajectory = read_plan(plan_path)
    return scenario.robot, trajectory


def independent_rates(robot, trajectory, scale, t, h=1e-4):
    """Cable speeds and accelerations [mm/s, mm/s^2] of the scaled motion at times t, by
    central differences in time of cable_length_changes (no chain rule)."""

    def at(times):
        return cable_length_changes(robot, trajectory.angles(np.asarray(times) / scale))

    plus, mid, minus = at(t + h), at(t), at(t - h)
    return (plus - minus) / (2 * h), (plus - 2 * mid + minus) / (h * h)


# --------------------------------------------------------------------------------------------
# Time scaling
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "limits",
    [CableLimits(max_speed=2.0), CableLimits(max_accel=1.0), CableLimits(3.0, 2.0)],
    ids=["speed", "accel", "both"],
)
def test_time_scaling_respects_the_limits_at_every_sample(plan, limits):
    robot, trajectory = plan
    commands = command_trajectory(robot, trajectory, RATE, limits)
    s = commands.time_scale
    assert s > 1.0  # the limits are tighter than the plan: it must be slowed down
    assert commands.duration == pytest.approx(s * trajectory.duration, rel=1e-12)
    speed, accel = independent_rates(robot, trajectory, s, commands.t[1:-1])
    seen_speed, seen_accel = grid_rates(commands)
    peaks = []
    if limits.max_speed is not None:
        assert np.abs(speed).max() <= limits.max_speed * (1 + 1e-6)
        assert np.abs(seen_speed).max() <= limits.max_speed * (1 + 1e-9)
        peaks.append(np.abs(speed).max() / limits.max_speed)
    if limits.max_accel is not None:
        assert np.abs(accel).max() <= limits.max_accel * (1 + 1e-5)
        assert np.abs(seen_accel).max() <= limits.max_accel * (1 + 1e-9)
        peaks.append(np.abs(accel).max() / limits.max_accel)
    # and no slower than needed: the binding limit is reached (up to the whole-period rounding)
    assert max(peaks) >= 0.98


def test_unlimited_export_keeps_the_plans_pace(plan):
    robot, trajectory = plan
    commands = command_trajectory(robot, trajectory, RATE)
    # s only rounds the duration up to whole control periods
    assert 1.0 <= commands.time_scale < 1.0 + 1.0 / (RATE * trajectory.duration) + 1e-12
    periods = commands.duration * RATE
    assert periods == pytest.approx(round(periods), abs=1e-9)
    np.testing.assert_allclose(commands.t, np.arange(len(commands.t)) / RATE, rtol=0, atol=1e-12)


@pytest.mark.parametrize("limits", [CableLimits(), CableLimits(2.0, 1.0)], ids=["none", "both"])
def test_commands_start_and_end_at_rest(plan, limits):
    robot, trajectory = plan
    commands = command_trajectory(robot, trajectory, RATE, limits)
    np.testing.assert_allclose(commands.angles[0], trajectory.angles(0.0), atol=1e-12)
    np.testing.assert_allclose(commands.angles[-1], trajectory.angles(trajectory.duration),
                               atol=1e-12)  # fmt: skip
    ends = np.array([0.0, trajectory.duration])
    speed, accel = cable_rates(robot, trajectory, ends)
    assert np.abs(speed).max() < 1e-9 and np.abs(accel).max() < 1e-6
    # from rest, the first and last steps are tiny: at most a_peak dt^2 / 2 each
    dt = 1.0 / RATE
    first, last = (
        np.abs(commands.changes[1] - commands.changes[0]),
        np.abs(commands.changes[-1] - commands.changes[-2]),
    )
    bound = commands.peak_accel * dt * dt / 2 * (1 + 1e-6)
    assert first.max() <= bound and last.max() <= bound


def test_cable_rates_match_differences_in_time(plan):
    robot, trajectory = plan
    tau = np.linspace(0.05, trajectory.duration - 0.05, 37)
    speed, accel = cable_rates(robot, trajectory, tau)
    fd_speed, fd_accel = independent_rates(robot, trajectory, 1.0, tau, h=1e-3)
    np.testing.assert_allclose(speed, fd_speed, rtol=0, atol=1e-6 * np.abs(speed).max())
    np.testing.assert_allclose(accel, fd_accel, rtol=0, atol=1e-4 * np.abs(accel).max())


def test_bad_rates_and_limits_are_input_errors(plan):
    robot, trajectory = plan
    for rate in (0.0, -5.0, float("nan"), float("inf")):
        with pytest.raises(InputError, match="rate_hz"):
            command_trajectory(robot, trajectory, rate)
    with pytest.raises(InputError, match="max_speed = -1"):
        CableLimits(max_speed=-1.0)
    with pytest.raises(InputError, match="max_accel = 0"):
        CableLimits(max_accel=0.0)


# --------------------------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------------------------


def test_csv_values_are_the_spec_cable_changes_at_the_resampled_angles(plan, plan_path, tmp_path):
    robot, trajectory = plan
    out = tmp_path / "cmd.csv"
    result = invoke("export", str(plan_path), "--rate", "50", "--max-cable-speed", "2.5",
                    "--out", str(out))  # fmt: skip
    assert result.exit_code == 0, result.output
    comment, names, table = read_csv(out)
    meta = meta_from_comment(comment)
    assert comment.startswith("# contiplan") and "units in the column names" in comment
    assert float(meta["rate_hz"]) == 50.0 and meta["max_cable_speed_mm_s"] == "2.5"
    assert int(meta["commands"]) == len(table)
    assert names[:2] == ["t_s", "dl_1_1_mm"] and names[9] == "len_1_1_mm"
    assert names[-4:] == ["beta_1_rad", "gamma_1_rad", "beta_2_rad", "gamma_2_rad"]
    assert len(names) == table.shape[1] == 1 + 8 + 8 + 4
    t, changes, lengths, angles = table[:, 0], table[:, 1:9], table[:, 9:17], table[:, 17:]
    np.testing.assert_array_equal(t, np.arange(len(t)) / 50.0)
    # the angles are the plan's at t / s, and the values SPEC §3's at those angles
    s = float(meta["time_scale"])
    np.testing.assert_allclose(angles, trajectory.angles(t / s), rtol=0, atol=1e-12)
    np.testing.assert_allclose(changes, cable_length_changes(robot, angles), rtol=0, atol=1e-9)
    np.testing.assert_allclose(lengths, straight_cable_lengths(robot) - changes, atol=1e-9)
    assert np.abs(np.diff(changes, axis=0)).max() * 50.0 <= 2.5 * (1 + 1e-9)


def test_json_export_has_units_and_the_same_values(plan, plan_path):
    robot, _ = plan
    result = invoke("export", str(plan_path), "--rate", "20", "--format", "json",
                    "--max-cable-accel", "3")  # fmt: skip
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert doc["format"] == "contiplan-cable-commands" and doc["rate_hz"] == 20.0
    assert doc["units"]["t"] == "s" and doc["units"]["cable_length_changes"] == "mm"
    assert doc["units"]["angles"] == "rad" and doc["time_scale"] >= 1.0
    assert [c["segment"] for c in doc["cables"]] == [1, 1, 1, 1, 2, 2, 2, 2]
    assert doc["max_cable_accel_mm_s2"] == 3.0 and doc["max_cable_speed_mm_s"] is None
    angles = np.array(doc["angles"])
    assert len(doc["t"]) == doc["commands"] == len(angles)
    np.testing.assert_allclose(doc["cable_length_changes"], cable_length_changes(robot, angles),
                               rtol=0, atol=1e-9)  # fmt: skip


def test_export_to_stdout_without_lengths(plan_path):
    result = invoke("export", str(plan_path), "--rate", "10", "--no-lengths")
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    assert lines[0].startswith("# contiplan-cable-commands") and "len_" not in lines[1]
    assert len(lines[1].split(",")) == 1 + 8 + 4


def test_a_failed_plan_is_refused_unless_allowed(plan_path, tmp_path):
    record = json.loads(plan_path.read_text())
    record["status"], record["reason"] = "failed", "local minimum"
    failed = tmp_path / "failed.json"
    failed.write_text(json.dumps(record))
    refused = invoke("export", str(failed))
    assert refused.exit_code == 2 and "did not reach its goal (local minimum)" in refused.stderr
    assert refused.stdout == ""
    assert invoke("export", str(failed), "--allow-failed", "--rate", "5").exit_code == 0


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--rate", "-5"], "--rate = -5.0: must be a finite number > 0"),
        (["--rate", "0"], "--rate = 0.0: must be"),
        (["--rate", "nan"], "--rate = nan: must be"),
        (["--rate", "1e9"], "--rate = 1000000000.0: must be <="),
        (["--max-cable-speed", "-1"], "--max-cable-speed = -1.0: must be"),
        (["--max-cable-accel", "0"], "--max-cable-accel = 0.0: must be"),
        (["--format", "xml"], "'xml' is not one of"),
    ],
)
def test_bad_arguments_exit_2_without_output(plan_path, tmp_path, args, message):
    out = tmp_path / "cmd.csv"
    result = invoke("export", str(plan_path), *args, "--out", str(out))
    assert result.exit_code == 2, result.output
    assert message in result.stderr and "Traceback" not in result.output
    assert result.stdout == ""
    assert list(tmp_path.iterdir()) == []  # no file, not even a temporary one


@pytest.mark.parametrize(
    "content", [None, "not json", '{"a": 1}'], ids=["missing", "text", "other"]
)
def test_unreadable_plans_exit_2(tmp_path, content):
    path = tmp_path / "plan.json"
    if content is not None:
        path.write_text(content)
    result = invoke("export", str(path))
    assert result.exit_code == 2
    assert result.stderr.startswith(f"contiplan: error: plan = '{path}'")


def test_unwritable_output_exits_2(plan_path, tmp_path):
    out = tmp_path / "no such dir" / "cmd.csv"
    result = invoke("export", str(plan_path), "--out", str(out))
    assert (
        result.exit_code == 2
        and "--out = " in result.stderr
        and "does not exist" in result.stderr
        and result.stdout == ""
    )


def test_bad_arguments_in_a_real_process(plan_path, tmp_path):
    out = tmp_path / "cmd.csv"
    done = subprocess.run(
        [sys.executable, "-m", "contiplan", "export", str(plan_path), "--rate", "-5",
         "--out", str(out)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 2
    assert done.stderr == "contiplan: error: --rate = -5.0: must be a finite number > 0 [Hz]\n"
    assert done.stdout == "" and not out.exists()


def test_atomic_write_leaves_the_old_file_when_interrupted(tmp_path, monkeypatch):
    target = tmp_path / "cmd.csv"
    target.write_text("# contiplan-cable-commands old\n")

    def interrupted(*_):
        raise KeyboardInterrupt

    monkeypatch.setattr("contiplan.io.outputs.os.replace", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_text(target, "# contiplan new\n" * 1000)
    assert target.read_text() == "# contiplan-cable-commands old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["cmd.csv"]
    monkeypatch.undo()
    write_text(target, "# contiplan new\n")
    assert target.read_text() == "# contiplan new\n" and len(list(tmp_path.iterdir())) == 1
