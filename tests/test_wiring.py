"""`contiplan wiring`: which column drives which cable, from a recording of single pulls;
checked against the mapping the lab's own pipeline reads off the same file, and on
recordings of a model whose wiring is known."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from contiplan import load_scenario
from contiplan.cli import main
from contiplan.robot.cables import cable_angles, cable_length_changes
from contiplan.robot.kinematics import tip
from contiplan.sim.calibration.recording_map import read_map
from contiplan.sim.calibration.wiring import Unclear, identify, model_gains
from tests.ftdcr_files import FTDCR, FTDCR_MAP, SHARED, needs_shared

PARTIAL = 'time = "timestamp"\ntip = ["tip_x", "tip_y", "tip_z"]\nignore = ["pattern_label"]\n'


def _lab_wiring() -> dict[str, list[int]]:
    """The lab's mapping, as its pipeline reads it off the labels of the pull file
    (``rep<r>_tendon<k>_id<servo>_pull``): tendon k is tendon k % 3 of segment k // 3
    (counted from 0, segment 0 at the base), every servo pulling with a positive value."""
    found = {}
    for line in (SHARED / "tendon_pull.csv").read_text().splitlines()[1:]:
        match = re.match(r"rep\d+_tendon(\d+)_id(\d+)_pull", line.split(",")[1])
        if match:
            k = int(match[1])
            found[f"servo_{match[2]}_mm"] = [k // 3 + 1, k % 3 + 1, 1]
    return found


@needs_shared
def test_the_identified_wiring_is_the_lab_s(tmp_path):
    partial = tmp_path / "partial.toml"
    partial.write_text(PARTIAL)
    out = tmp_path / "map.toml"
    done = CliRunner().invoke(
        main,
        [
            "wiring",
            str(FTDCR),
            str(SHARED / "tendon_pull.csv"),
            "--recording",
            str(partial),
            "--out",
            str(out),
            "--json",
        ],
    )
    assert done.exit_code == 0, done.output
    record = json.loads(done.stdout)
    lab = _lab_wiring()
    assert len(lab) == 9 and record["cables"] == lab
    assert record["status"] == "identified" and min(record["confidence"].values()) >= 0.5
    assert set(record["confidence"]) == set(lab)
    # the holes' angles: within 6 degrees of the lab's identified ones (its nominal
    # description: the segment's offset, 120 degrees a cable, the cable's deviation)
    nominal = json.loads((SHARED / "robot-nominal.json").read_text())
    for s, (offset, deltas) in enumerate(
        zip(nominal["seg_offsets"], nominal["tendon_angle_deltas"], strict=True)
    ):
        for m, delta in enumerate(deltas):
            theirs = math.degrees(offset + m * 2 * math.pi / 3 + delta)
            ours = record["hole_angles_deg"][s][m]
            assert abs((ours - theirs + 180.0) % 360.0 - 180.0) < 6.0, (s, m, ours, theirs)
    written = read_map(out)
    assert {k: list(v) for k, v in written.cables.items()} == lab
    shipped = read_map(FTDCR_MAP)
    assert {k: list(v) for k, v in shipped.cables.items()} == lab
    assert (shipped.time, shipped.tip, shipped.ignore) == (written.time, written.tip,
                                                           written.ignore)  # fmt: skip


@needs_shared
def test_a_mis_signed_column_is_refused_naming_it(tmp_path):
    """A complete map given to wiring is checked against the pulls: servo_3_mm with the
    wrong sign is named, with what the recording shows."""
    wrong = tmp_path / "wrong.toml"
    wrong.write_text(FTDCR_MAP.read_text().replace('"servo_3_mm" = [1, 2, 1]',
                                                   '"servo_3_mm" = [1, 2, -1]'))  # fmt: skip
    done = CliRunner().invoke(main, ["wiring", str(FTDCR), str(SHARED / "tendon_pull.csv"),
                                     "--recording", str(wrong)])  # fmt: skip
    assert done.exit_code == 2, done.output
    assert "cables.servo_3_mm = [1, 2, -1]" in done.stderr
    assert "[segment, cable, sign] = [1, 2, 1]" in done.stderr
    swapped = tmp_path / "swapped.toml"
    swapped.write_text(FTDCR_MAP.read_text().replace('"servo_4_mm" = [1, 1, 1]',
                                                     '"servo_4_mm" = [1, 9, 1]'))  # fmt: skip
    done = CliRunner().invoke(main, ["wiring", str(FTDCR), str(SHARED / "tendon_pull.csv"),
                                     "--recording", str(swapped)])  # fmt: skip
    assert done.exit_code == 2 and "cables.servo_4_mm" in done.stderr


def _pulls(scenario, seed: int = 0, flat: int | None = None):
    """A pull recording of the model: each cable in turn pulled by up to 3 mm and released
    (segments 1..k at one curvature towards its hole), the others held 10 mm slack; tips
    with 0.2 mm noise. ``flat``: that cable's pull moves the tip by a hundredth."""
    robot = scenario.robot
    n = robot.n_segments
    psi = cable_angles(robot)
    lengths = np.asarray(robot.segment_lengths)
    rows, tips = [], []
    ramp = np.concatenate([np.linspace(0.0, 1.0, 8), np.linspace(1.0, 0.0, 8)[1:]])
    for c in range(robot.n_cables):
        k = c // robot.cables_per_segment + 1
        for level in ramp:
            q = np.zeros(2 * n)
            q[0 : 2 * k : 2] = 0.5 * level * lengths[:k] / lengths[:k].sum()
            q[1 : 2 * k : 2] = psi[c]
            command = np.full(robot.n_cables, -10.0)
            command[c] = cable_length_changes(robot, q)[c]
            here = tip(robot, q)
            if c == flat:
                here = tip(robot, np.zeros(2 * n)) + 0.01 * (here - tip(robot, np.zeros(2 * n)))
            rows.append(command)
            tips.append(here)
    tips = np.array(tips) + np.random.default_rng(seed).normal(0.0, 0.2, (len(tips), 3))
    return np.array(rows), tips


def _write(path: Path, columns: dict[str, np.ndarray], tips: np.ndarray) -> Path:
    """A pull recording as a lab writes it: time t [s] every 0.5 s, the columns, x, y, z."""
    lines = [",".join(["t", *columns, "x", "y", "z"])]
    for k in range(len(tips)):
        values = [k * 0.5, *[v[k] for v in columns.values()], *tips[k]]
        lines.append(",".join(repr(float(x)) for x in values))
    path.write_text("\n".join(lines) + "\n")
    return path


def test_the_written_map_never_replaces_a_users_file(tmp_path):
    scenario = load_scenario(FTDCR)
    commands, tips = _pulls(scenario)
    pulls = _write(tmp_path / "pulls.csv", {f"m{i}": commands[:, i] for i in range(9)}, tips)
    partial = tmp_path / "partial.toml"
    partial.write_text('time = "t"\ntip = ["x", "y", "z"]\n')
    mine = tmp_path / "mine.toml"
    mine.write_text("my notes\n")
    args = ["wiring", str(FTDCR), str(pulls), "--recording", str(partial), "--out", str(mine)]
    done = CliRunner().invoke(main, args)
    assert done.exit_code == 2 and "--force" in done.stderr
    assert mine.read_text() == "my notes\n"
    done = CliRunner().invoke(main, [*args, "--force"])
    assert done.exit_code == 0, done.output
    assert {k: list(v) for k, v in read_map(mine).cables.items()} == {
        f"m{c}": [c // 3 + 1, c % 3 + 1, 1] for c in range(9)
    }
    again = CliRunner().invoke(main, args)  # its own file now: replaced freely
    assert again.exit_code == 0, again.output


def test_the_wiring_of_a_model_recording_is_found_from_the_motion():
    """Columns in another order, two of them with the sign turned (a positive value
    lengthens): every column's segment, cable and sign."""
    scenario = load_scenario(FTDCR)
    commands, tips = _pulls(scenario)
    rng = np.random.default_rng(3)
    order = rng.permutation(9)
    signs = np.where(np.isin(np.arange(9), [2, 6]), -1, 1)
    columns = {f"m{i}": signs[i] * commands[:, order[i]] for i in range(9)}
    found = identify(scenario, columns, tips)
    for i in range(9):
        c = order[i]
        assert found.cables[f"m{i}"] == (c // 3 + 1, c % 3 + 1, int(signs[i]))
        assert found.confidence[f"m{i}"] > 0.9
    psi = np.degrees(cable_angles(scenario.robot)).reshape(3, 3)
    gap = (np.array(found.hole_angles_deg) - psi + 180.0) % 360.0 - 180.0
    assert np.abs(gap).max() < 3.0
    assert found.gain_factor == pytest.approx(1.0, rel=0.15)


def test_a_proximal_cable_moves_the_tip_more_per_mm():
    gains = model_gains(load_scenario(FTDCR).robot)
    lengths, r = np.array([60.0, 62.5, 64.0]), 4.5
    reach = np.cumsum(lengths)
    np.testing.assert_allclose(gains, np.repeat((reach[-1] - reach / 2) / r, 3), rtol=1e-3)


def test_a_recording_that_cannot_tell_exits_1_naming_the_column(tmp_path):
    scenario = load_scenario(FTDCR)
    commands, tips = _pulls(scenario, flat=4)
    columns = {f"m{i}": commands[:, i] for i in range(9)}
    with pytest.raises(Unclear, match="column m4: its moves deflect the tip by"):
        identify(scenario, columns, tips)
    commands, tips = _pulls(scenario)
    twins = {f"m{i}": commands[:, i] for i in range(9)}
    twins["m5"] = commands[:, 4].copy()  # m4 and m5 always move together
    pulls = _write(tmp_path / "pulls.csv", twins, tips)
    partial = tmp_path / "partial.toml"
    partial.write_text('time = "t"\ntip = ["x", "y", "z"]\n')
    done = CliRunner().invoke(
        main,
        [
            "wiring",
            str(FTDCR),
            str(pulls),
            "--recording",
            str(partial),
            "--json",
            "--out",
            str(tmp_path / "m.toml"),
        ],
    )
    assert done.exit_code == 1, done.output
    record = json.loads(done.stdout)
    assert record["status"] == "unclear" and record["column"] in ("m4", "m5")
    assert "moves alone in 0 steps" in record["reason"]
    assert not (tmp_path / "m.toml").exists()
    assert "contiplan: wiring:" in done.stderr
