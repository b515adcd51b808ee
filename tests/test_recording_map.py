"""Recording maps: a lab's recording read as it is (`--recording MAP.toml`), what does not
fit refused naming it, configuration columns of another model never blocking a replay, and
`calibrate --validate` with the errors of the mean offset removed."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from click.testing import CliRunner

from contiplan import load_scenario
from contiplan.cli import main
from contiplan.io.scenario import Calibration
from contiplan.robot.cables import cable_length_changes
from contiplan.robot.kinematics import tip
from contiplan.sim.calibration.excitation import excitation
from contiplan.sim.calibration.fit import split
from contiplan.sim.calibration.measurements import read_recording
from contiplan.sim.calibration.recording_map import (
    map_from_dict,
    map_toml,
    read_map,
    read_mapped,
)
from contiplan.sim.calibration.synthetic import measurement_csv
from tests.ftdcr_files import FTDCR, FTDCR_MAP, SHARED, needs_shared


@pytest.fixture(scope="module")
def excited():
    """A short excitation of paper-double, measured (the planned tips with noise)."""
    scenario = load_scenario("paper-double")
    made = excitation(scenario, 10.0)
    tips = tip(scenario.robot, made.commands.angles)
    tips += np.random.default_rng(0).normal(0.0, 0.2, tips.shape)
    return scenario, made, measurement_csv(made.commands, tips)


def _as_a_lab_writes_it(text: str) -> str:
    """The measurement file in a lab's own columns: epoch seconds, the cables as motors in
    another order (motor_3 lengthens its cable where + shortens it), the tip in metres
    without a unit, a label column, no configuration columns."""
    lines = [line for line in text.splitlines() if not line.startswith("#")]
    names = lines[0].split(",")
    rows = [dict(zip(names, line.split(","), strict=True)) for line in lines[1:]]
    cables = [n for n in names if n.startswith("dl_")]
    order = cables[::-1]  # motor_1 is the last cable
    out = ["label,stamp," + ",".join(f"motor_{i + 1}" for i in range(len(order))) + ",x,y,z"]
    for row in rows:
        motors = [float(row[c]) * (-1.0 if i == 2 else 1.0) for i, c in enumerate(order)]
        tips = [float(row[f"tip_{a}_mm"]) / 1000.0 for a in "xyz"]
        cells = ["lab", repr(1778538602.5 + float(row["t_s"])), *map(repr, motors),
                 *map(repr, tips)]  # fmt: skip
        out.append(",".join(cells))
    return "\n".join(out) + "\n"


def _lab_map(cables: list[str]) -> dict:
    order = cables[::-1]
    table = {}
    for i, name in enumerate(order):
        segment, cable = (int(v) for v in name.split("_")[1:3])
        table[f"motor_{i + 1}"] = [segment, cable, -1 if i == 2 else 1]
    return {"time": "stamp", "tip": ["x", "y", "z"], "tip_unit": "m", "command_unit": "mm",
            "ignore": ["label"], "cables": table}  # fmt: skip


def test_a_mapped_recording_reads_as_the_same_file_in_the_export_convention(excited, tmp_path):
    scenario, _, text = excited
    own = tmp_path / "own.csv"
    own.write_text(text)
    lab = tmp_path / "lab.csv"
    lab.write_text(_as_a_lab_writes_it(text))
    cables = [n for n in text.splitlines()[1].split(",") if n.startswith("dl_")]
    made = map_from_dict(_lab_map(cables), "lab-map.toml")
    mapped = read_mapped(lab, made, scenario.robot)
    direct = read_recording(own, scenario.robot)
    np.testing.assert_allclose(mapped.t, direct.t - direct.t[0], atol=1e-6)  # epoch -> 0
    np.testing.assert_allclose(mapped.changes, direct.changes, atol=1e-12)
    np.testing.assert_allclose(mapped.tip, direct.tip, atol=1e-9)
    np.testing.assert_allclose(tip(scenario.robot, mapped.angles),
                               tip(scenario.robot, direct.angles), atol=1e-6)  # fmt: skip
    written = tmp_path / "written.toml"
    written.write_text(map_toml(made))
    again = read_map(written)
    assert (again.time, again.tip, again.tip_unit, again.ignore) == (made.time, made.tip,
                                                                     "m", ("label",))  # fmt: skip
    assert dict(again.cables) == dict(made.cables)


def _bad(change):
    def edit(data: dict) -> dict:
        data = json.loads(json.dumps(data))
        change(data)
        return data

    return edit


def _rename(data: dict, old: str, new: str) -> None:
    data["cables"][new] = data["cables"].pop(old)


@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        (_bad(lambda d: _rename(d, "motor_2", "motor_9")),
         "column motor_9 = None: missing: the map"),
        (_bad(lambda d: d["cables"].pop("motor_4")),
         "cables = 'dl_2_1': no column drives these cables of the scenario's robot"),
        (_bad(lambda d: d["cables"].update(motor_4=[1, 1, 1])),
         "cable dl_1_1 is already driven by column"),
        (_bad(lambda d: d["cables"].update(motor_3=[2, 2, 2])),
         "cables.motor_3 = [2, 2, 2]: sign 2: must be 1"),
        (_bad(lambda d: d["cables"].update(motor_3=[3, 1, 1])),
         "cables.motor_3 = [3, 1]: the scenario's robot has 2 segments of 4 cables"),
        (_bad(lambda d: d["cables"].update(motor_3=[2, 5, 1])),
         "cables.motor_3 = [2, 5]: the scenario's robot has 2 segments"),
        (_bad(lambda d: d.update(tip_unit="cm")), "tip_unit = 'cm': must be \"mm\" or \"m\""),
        (_bad(lambda d: d.update(command_unit="inch")), "command_unit = 'inch': must be"),
        (_bad(lambda d: d.update(ignore=[])), "column label = 'label': the recording map does"),
        (_bad(lambda d: d.update(tip_unit="mm")), "are the tips in mm?"),
        (_bad(lambda d: d.update(speed=3)), "speed = 3: not a key of a recording map"),
    ],
)  # fmt: skip
def test_a_map_that_does_not_fit_is_refused_naming_it(excited, tmp_path, edit, expected):
    _, _, text = excited
    lab = tmp_path / "lab.csv"
    lab.write_text(_as_a_lab_writes_it(text))
    cables = [n for n in text.splitlines()[1].split(",") if n.startswith("dl_")]
    path = tmp_path / "map.toml"
    path.write_text(_toml(edit(_lab_map(cables))))
    out = tmp_path / "calibrated.toml"
    done = CliRunner().invoke(main, ["calibrate", "paper-double", str(lab), "--recording",
                                     str(path), "--out", str(out), "--json"])  # fmt: skip
    assert done.exit_code == 2, done.output
    assert done.stdout == "" and not out.exists()
    assert done.stderr.startswith("contiplan: error: ") and expected in done.stderr, done.stderr


def _toml(data: dict) -> str:
    """A map written by hand (map_toml refuses what is not a map)."""
    lines = []
    for key, value in data.items():
        if key != "cables":
            lines.append(f"{key} = {json.dumps(value)}")
    lines.append("[cables]")
    lines += [f"{k} = {json.dumps(v)}" for k, v in data.get("cables", {}).items()]
    return "\n".join(lines) + "\n"


def test_a_map_that_is_not_a_map_is_refused(excited, tmp_path):
    _, _, text = excited
    lab = tmp_path / "lab.csv"
    lab.write_text(_as_a_lab_writes_it(text))
    cables = [n for n in text.splitlines()[1].split(",") if n.startswith("dl_")]
    data = _lab_map(cables)
    for change, expected in (
        (lambda d: d["cables"].update(motor_1=[1, 1, 0.5]), "[segment, cable, sign] are whole"),
        (lambda d: d["cables"].update(motor_1=[0, 1, 1]), "numbered from 1"),
        (lambda d: d.pop("time"), "time = None: missing"),
        (lambda d: d["cables"].update(motor_1="dl_1_1"), "must be [segment, cable, sign]"),
    ):
        edited = json.loads(json.dumps(data))
        change(edited)
        path = tmp_path / "map.toml"
        path.write_text(_toml(edited))
        done = CliRunner().invoke(main, ["calibrate", "paper-double", str(lab),
                                         "--recording", str(path)])  # fmt: skip
        assert done.exit_code == 2 and expected in done.stderr, done.stderr
    path.write_text("time = [unclosed\n")
    done = CliRunner().invoke(main, ["calibrate", "paper-double", str(lab), "--recording",
                                     str(path)])  # fmt: skip
    assert done.exit_code == 2 and "invalid TOML" in done.stderr


@needs_shared
@pytest.mark.parametrize("name", ["train.csv", "val.csv", "tendon_pull.csv"])
def test_the_lab_s_files_read_without_conversion(name):
    scenario = load_scenario(FTDCR)
    made = read_map(FTDCR_MAP)
    recording = read_mapped(SHARED / name, made, scenario.robot)
    header = (SHARED / name).read_text().splitlines()[0].split(",")
    first = [float(v) for v in (SHARED / name).read_text().splitlines()[1].split(",")[2:]]
    assert recording.t[0] == 0.0 and np.all(np.diff(recording.t) > 0)
    assert recording.measured.all() and len(recording.t) > 100
    servo = dict(zip(header[2:], first, strict=False))
    for column, (segment, cable, sign) in made.cables.items():
        assert recording.changes[0, (segment - 1) * 3 + cable - 1] == sign * servo[column]
    np.testing.assert_allclose(recording.tip[0], [servo["tip_x"], servo["tip_y"],
                                                  servo["tip_z"]])  # fmt: skip


@needs_shared
def test_a_mis_mapped_lab_column_is_refused_naming_it(tmp_path):
    text = FTDCR_MAP.read_text().replace('"servo_7_mm"', '"servo_07_mm"')
    path = tmp_path / "map.toml"
    path.write_text(text)
    done = CliRunner().invoke(main, ["calibrate", str(FTDCR), str(SHARED / "val.csv"),
                                     "--recording", str(path)])  # fmt: skip
    assert done.exit_code == 2
    assert "column servo_07_mm = None: missing" in done.stderr, done.stderr


def test_configuration_columns_of_another_model_do_not_block_a_replay(tmp_path):
    """`excite` on the nominal robot writes beta/gamma for its cable radius; on a robot
    whose radius calibration changed, the commands are what counts: the configurations
    are worked out from them (with a warning) and the replay runs."""
    pytest.importorskip("mujoco")
    commands = tmp_path / "excite.csv"
    done = CliRunner().invoke(main, ["excite", "paper-double", "--duration", "10", "--rate",
                                     "50", "--out", str(commands)])  # fmt: skip
    assert done.exit_code == 0, done.output
    nominal = load_scenario("paper-double")
    robot = dataclasses.replace(nominal.robot, cable_radius=19.2)
    changed = dataclasses.replace(nominal, robot=robot)
    read = read_recording(commands, changed.robot, tips=False)
    assert not read.angles_given and "made for another model" in read.notes[0]
    as_is = read_recording(commands, nominal.robot, tips=False)
    assert as_is.angles_given and as_is.notes == ()
    # the configurations whose cables come closest to the commands on the changed robot:
    # bent about 20 / 19.2 times more (a smaller radius needs a larger bend for one pull)
    gap = cable_length_changes(changed.robot, read.angles) - read.changes
    assert np.abs(gap).max() < 0.05 < np.abs(read.changes).max()
    bent = as_is.angles[:, 0] > 0.2
    ratio = read.angles[bent, 0] / as_is.angles[bent, 0]
    np.testing.assert_allclose(ratio, 20.0 / 19.2, rtol=0.02)
    from contiplan.io.scenario_files import save_scenario

    path = tmp_path / "calibrated.toml"
    save_scenario(changed, path)
    done = CliRunner().invoke(main, ["simulate", "--commands", str(commands), str(path),
                                     "--no-gravity", "--json"])  # fmt: skip
    assert done.exit_code == 0, done.output
    assert "worked out from the commands" in done.stderr
    record = json.loads(done.stdout)
    executed = np.array(record["executed"]["tip"])
    assert np.linalg.norm(executed - tip(changed.robot, read.angles), axis=1).max() < 2.0
    np.testing.assert_allclose(record["executed"]["tip_tracker"], executed)


def test_the_replay_of_a_mapped_recording_gives_the_tip_in_the_tracker_s_frame(excited, tmp_path):
    """A lab's recording at uneven times: the commands run at the control rate between
    them; the tip at its times, in the base frame and through the [calibration] pose, and
    the model at rest for each command."""
    pytest.importorskip("mujoco")
    scenario, _, text = excited
    lines = _as_a_lab_writes_it(text).splitlines()
    keep = [0, *range(1, 300, 7), *range(301, 400, 11)]  # uneven steps, 3.9 s
    lab = tmp_path / "lab.csv"
    lab.write_text("\n".join(lines[k] for k in keep) + "\n")
    cables = [n for n in text.splitlines()[1].split(",") if n.startswith("dl_")]
    path = tmp_path / "map.toml"
    path.write_text(map_toml(map_from_dict(_lab_map(cables))))
    from contiplan.io.scenario_files import save_scenario

    half = 0.5**0.5  # a quarter turn about z: (x, y) -> (-y, x)
    frame = Calibration(base_position=(5.0, -3.0, 40.0), base_rotation=(half, 0.0, 0.0, half))
    placed = tmp_path / "placed.toml"
    save_scenario(dataclasses.replace(scenario, calibration=frame), placed)
    records = []
    for where in ("paper-double", str(placed)):
        done = CliRunner().invoke(main, ["simulate", "--commands", str(lab), "--recording",
                                         str(path), where, "--no-gravity", "--json"])  # fmt: skip
        assert done.exit_code == 0, done.output
        records.append(json.loads(done.stdout)["executed"])
    bare, turned = records
    stamps = [float(lines[k].split(",")[1]) for k in keep[1:]]
    np.testing.assert_allclose(bare["t"], np.array(stamps) - stamps[0], atol=1e-6)
    np.testing.assert_allclose(bare["tip_tracker"], bare["tip"])
    tips = np.array(turned["tip"])

    def placed_at(points: np.ndarray) -> np.ndarray:
        return points[:, [1, 0, 2]] * [-1.0, 1.0, 1.0] + [5.0, -3.0, 40.0]

    np.testing.assert_allclose(turned["tip_tracker"], placed_at(tips), atol=1e-9)
    rest = np.array(bare["quasi_static_tip_tracker"])
    assert rest.shape == tips.shape
    np.testing.assert_allclose(turned["quasi_static_tip_tracker"], placed_at(rest), atol=1e-6)
    assert np.linalg.norm(rest - np.array(bare["tip"]), axis=1).max() < 5.0


def test_held_out_files_are_the_validation_and_all_of_the_rest_is_fitted(excited, tmp_path):
    scenario, _, text = excited
    path = tmp_path / "a.csv"
    path.write_text(text)
    fitted = read_recording(path, scenario.robot)
    held = dataclasses.replace(fitted, tip=fitted.tip[::-1].copy())
    fitting, fit_tips, checking, check_tips = split([fitted], [held])
    assert len(fitting) == fitted.measured.sum() and len(checking) == held.measured.sum()
    np.testing.assert_array_equal(check_tips, held.tip[held.measured])
    _, _, alone, _ = split([fitted])
    assert 0 < len(alone) < len(fitting) / 5


def test_calibrate_validate_reports_the_errors_with_the_mean_offset_removed(excited, tmp_path,
                                                                          monkeypatch):  # fmt: skip
    """A held-out file shifted by 7 mm: its error as measured includes the shift, with the
    mean offset removed it does not. (The fit is cut short: few samples and steps; its
    quality does not matter here.)"""
    from contiplan.sim.calibration import fit

    for name, value in (
        ("DYNAMIC_ROUNDS", 0),
        ("FIT_SAMPLES", 40),
        ("EXPLORE_SAMPLES", 20),
        ("MAX_EVALUATIONS", 2),
        ("MAX_STARTS", 1),
        ("JACKKNIFE_BLOCKS", 2),
    ):
        monkeypatch.setattr(fit, name, value)
    _, _, text = excited
    path = tmp_path / "a.csv"
    path.write_text(text)
    names = text.splitlines()[1].split(",")
    at = names.index("tip_x_mm")
    shifted = [text.splitlines()[0], text.splitlines()[1]]
    for row in text.splitlines()[2:]:
        cells = row.split(",")
        cells[at] = repr(float(cells[at]) + 7.0)
        shifted.append(",".join(cells))
    other = tmp_path / "b.csv"
    other.write_text("\n".join(shifted) + "\n")
    done = CliRunner().invoke(main, ["calibrate", "paper-double", str(path), "--validate",
                                     str(other), "--fit", "physics", "--json"])  # fmt: skip
    assert done.exit_code == 0, done.output
    record = json.loads(done.stdout)
    rows = len(shifted) - 2
    assert record["validation"]["samples"] == rows and record["validation_files"] == [str(other)]
    assert record["fitted_samples"] == 40
    for key in ("rms_before_mm", "rms_after_mm", "validation_rms_before_mm",
                "validation_rms_after_mm", "parameters"):  # fmt: skip
        assert key in record
    # the held-out file is the fitted one 7 mm off: with the mean offset removed, their
    # errors are the same (the fitted part's is of at most 1000 of its rows, evenly spread)
    assert record["fit"]["samples"] >= 0.95 * rows
    assert record["validation_rms_aligned_mm"] == pytest.approx(record["rms_aligned_mm"],
                                                                rel=0.05)  # fmt: skip
    assert record["validation_rms_after_mm"] > record["validation_rms_aligned_mm"] + 2.0
    assert record["rms_aligned_mm"] <= record["rms_after_mm"] + 1e-12
    assert record["fit"]["rms_aligned_after_mm"] == record["rms_aligned_mm"]
