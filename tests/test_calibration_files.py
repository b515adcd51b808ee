"""Measurement files and the commands around them: `contiplan excite`, bad files for
`contiplan calibrate` (exit 2 naming the column), `contiplan simulate --commands`."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from contiplan import load_scenario
from contiplan.cli import main
from contiplan.control.command_files import read_csv
from contiplan.planning.problem import Problem
from contiplan.planning.smoothing import first_collision
from contiplan.robot.cables import cable_length_changes
from contiplan.robot.kinematics import tip
from contiplan.sim.calibration.excitation import MARGIN_MM, excitation
from contiplan.sim.calibration.measurements import command_configurations, read_recording
from contiplan.sim.calibration.synthetic import measurement_csv


@pytest.fixture(scope="module")
def excited():
    """A short excitation of paper-double and a measurement file of it (tips: the planned
    ones with noise; enough for checking files, not for calibrating)."""
    scenario = load_scenario("paper-double")
    made = excitation(scenario, 20.0)
    tips = tip(scenario.robot, made.commands.angles)
    tips += np.random.default_rng(0).normal(0.0, 0.2, tips.shape)
    return scenario, made, measurement_csv(made.commands, tips)


def test_the_excitation_is_certified_and_covers_the_workspace(excited):
    scenario, made, _ = excited
    problem = Problem.from_scenario(scenario, margin=MARGIN_MM)
    assert problem.path_is_free(made.waypoints)
    assert first_collision(problem, made.trajectory) is None
    c = made.commands
    assert c.duration >= 20.0 - 1e-9
    np.testing.assert_allclose(c.angles[0], scenario.start)
    np.testing.assert_allclose(c.angles[-1], scenario.start, atol=1e-12)
    bends = c.angles[:, 0::2]
    directions = c.angles[:, 1::2][bends > 0.2]
    assert bends.max() > 0.5  # large bends, of both segments, in every direction
    assert np.all(bends.max(axis=0) > 0.4)
    assert np.ptp(directions) > 5.0


def test_excite_writes_the_export_convention(tmp_path):
    out = tmp_path / "excite.csv"
    done = CliRunner().invoke(
        main, ["excite", "paper-single", "--duration", "15", "--out", str(out), "--json"]
    )
    assert done.exit_code == 0, done.output
    summary = json.loads(done.output)
    assert summary["duration_s"] == pytest.approx(15.0) and summary["min_clearance_mm"] > 10
    comment, names, table = read_csv(out)
    assert comment.startswith("# contiplan") and names[0] == "t_s" and "dl_2_4_mm" in names
    assert len(table) == summary["commands"]
    again = CliRunner().invoke(
        main, ["excite", "paper-single", "--duration", "5", "--out", str(out)]
    )
    assert again.exit_code == 2 and "--duration" in again.output


def test_configurations_are_recovered_from_the_commands():
    scenario = load_scenario("paper-double")
    rng = np.random.default_rng(2)
    q = np.column_stack(
        [
            rng.uniform(0.0, 1.2, 40),
            rng.uniform(-3.0, 3.0, 40),
            rng.uniform(0.0, 1.2, 40),
            rng.uniform(-3.0, 3.0, 40),
        ]
    )
    changes = cable_length_changes(scenario.robot, q)
    found = command_configurations(scenario.robot, changes)
    np.testing.assert_allclose(cable_length_changes(scenario.robot, found), changes, atol=1e-8)
    np.testing.assert_allclose(tip(scenario.robot, found), tip(scenario.robot, q), atol=1e-6)


def test_a_file_without_the_configuration_columns_reads_the_same(excited, tmp_path):
    scenario, _, text = excited
    lines = text.splitlines()
    names = lines[1].split(",")
    keep = [i for i, n in enumerate(names) if not n.startswith(("beta_", "gamma_"))]
    path = tmp_path / "bare.csv"
    path.write_text(
        "\n".join([lines[0]] + [",".join(r.split(",")[i] for i in keep) for r in lines[1:]]) + "\n"
    )
    bare = read_recording(path, scenario.robot)
    full_path = tmp_path / "full.csv"
    full_path.write_text(text)
    full = read_recording(full_path, scenario.robot)
    assert full.angles_given and not bare.angles_given
    np.testing.assert_allclose(
        tip(scenario.robot, bare.angles), tip(scenario.robot, full.angles), atol=1e-6
    )


def _edited(text: str, edit) -> str:
    lines = text.splitlines()
    return "\n".join(edit(lines)) + "\n"


def _drop(name: str):
    def edit(lines: list[str]) -> list[str]:
        i = lines[1].split(",").index(name)
        return [lines[0]] + [
            ",".join(v for j, v in enumerate(r.split(",")) if j != i) for r in lines[1:]
        ]

    return edit


def _rename(old: str, new: str):
    def edit(lines: list[str]) -> list[str]:
        return [lines[0], lines[1].replace(old, new), *lines[2:]]

    return edit


def _cell(row: int, name: str, value: str):
    def edit(lines: list[str]) -> list[str]:
        i = lines[1].split(",").index(name)
        cells = lines[row].split(",")
        cells[i] = value
        return [*lines[:row], ",".join(cells), *lines[row + 1 :]]

    return edit


def _metres(lines: list[str]) -> list[str]:
    names = lines[1].split(",")
    tips = [names.index(n) for n in ("tip_x_mm", "tip_y_mm", "tip_z_mm")]
    out = lines[:2]
    for r in lines[2:]:
        cells = r.split(",")
        for i in tips:
            cells[i] = repr(float(cells[i]) / 1000.0)
        out.append(",".join(cells))
    return out


def _few(lines: list[str]) -> list[str]:
    names = lines[1].split(",")
    tips = [names.index(n) for n in ("tip_x_mm", "tip_y_mm", "tip_z_mm")]
    out = lines[:2]
    for k, r in enumerate(lines[2:]):
        cells = r.split(",")
        if k % 400:
            for i in tips:
                cells[i] = ""
        out.append(",".join(cells))
    return out


def _another_robot(lines: list[str]) -> list[str]:
    names = lines[1].split(",")
    i = names.index("dl_2_4_mm")
    names.insert(i + 1, "dl_3_1_mm")
    return [
        lines[0],
        ",".join(names),
        *(",".join([*r.split(",")[: i + 1], "0.0", *r.split(",")[i + 1 :]]) for r in lines[2:]),
    ]


@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        (_drop("dl_2_3_mm"), "column dl_2_3_mm = None: missing"),
        (_drop("tip_y_mm"), "column tip_y_mm = None: missing"),
        (_rename("tip_x_mm", "tip_x_m"), "column tip_x_m = 'tip_x_m': the tip is in mm"),
        (_rename("dl_1_1_mm", "dl_1_1_m"), "column dl_1_1_m = 'dl_1_1_m': cable changes are in mm"),
        (_metres, "are the tips in mm?"),
        (_cell(40, "dl_1_2_mm", "nan"), "line 41: dl_1_2_mm = 'nan': a command must be a finite"),
        (_cell(41, "dl_2_1_mm", ""), "line 42: dl_2_1_mm = '(empty)': a command must be"),
        (_cell(10, "t_s", "0.0"), "line 11: t_s = 0.0: must increase"),
        (_another_robot, "column dl_3_1_mm = 'dl_3_1_mm': the scenario's robot has 2 segments"),
        (_few, "too few samples to identify anything"),
    ],
)
def test_bad_measurement_files_exit_2_naming_the_column(excited, tmp_path, edit, expected):
    _, _, text = excited
    path = tmp_path / "measured.csv"
    path.write_text(_edited(text, edit))
    out = tmp_path / "calibrated.toml"
    done = CliRunner().invoke(
        main, ["calibrate", "paper-double", str(path), "--out", str(out), "--json"]
    )
    assert done.exit_code == 2, done.output
    assert done.stdout == ""
    assert done.stderr.startswith("contiplan: error: ") and expected in done.stderr
    assert str(path) in done.stderr or "dl_" not in expected
    assert not out.exists()


def test_calibrate_refuses_bad_options(excited, tmp_path):
    _, _, text = excited
    path = tmp_path / "measured.csv"
    path.write_text(text)
    for args, word in (
        (["--fit", "geometry,optics"], "--fit"),
        (["--out", str(tmp_path / "x.yaml")], "--out"),
    ):
        done = CliRunner().invoke(main, ["calibrate", "paper-double", str(path), *args])
        assert done.exit_code == 2 and word in done.stderr
    mine = tmp_path / "mine.toml"
    mine.write_text("a file of someone else's\n")
    done = CliRunner().invoke(main, ["calibrate", "paper-double", str(path), "--out", str(mine)])
    assert done.exit_code == 2 and "--force" in done.stderr
    assert mine.read_text() == "a file of someone else's\n"


def test_simulate_replays_a_command_file(excited, tmp_path):
    """Without gravity the simulated drive follows the commands' configuration (to within
    the lag of this fast, 20 s excitation); the replay reports the tip at the file's times
    and against the file's measured tip."""
    pytest.importorskip("mujoco")
    scenario, made, text = excited
    lines = text.splitlines()
    short = tmp_path / "short.csv"
    short.write_text("\n".join(lines[:2] + lines[2:600:2]) + "\n")  # 50 Hz, 6 s
    done = CliRunner().invoke(
        main, ["simulate", "--commands", str(short), "paper-double", "--no-gravity", "--json"]
    )
    assert done.exit_code == 0, done.output
    record = json.loads(done.stdout)
    times = [float(r.split(",")[0]) for r in lines[2:600:2]]
    np.testing.assert_allclose(record["executed"]["t"], times)
    executed = np.array(record["executed"]["tip"])
    planned = tip(scenario.robot, made.commands.angles[:598:2])
    assert np.linalg.norm(executed - planned, axis=1).max() < 1.0
    assert record["measured"]["samples"] == len(times)
    assert 0.2 < record["measured"]["rms_error_mm"] < 0.6  # the file's noise, 0.35 mm RMS
    assert record["contacts"] == 0 and record["command_rate_hz"] == pytest.approx(50.0)
    uneven = tmp_path / "uneven.csv"
    uneven.write_text("\n".join(lines[:2] + lines[2:50] + lines[51:80]) + "\n")
    bad = CliRunner().invoke(main, ["simulate", "--commands", str(uneven), "paper-double"])
    assert bad.exit_code == 2 and "t_s" in bad.stderr and "evenly" in bad.stderr


def test_calibrate_shows_its_progress_on_a_terminal(excited, tmp_path, monkeypatch):
    """Every step of the fit is announced (a calibration takes minutes); on a terminal the
    bar is on stderr and stdout keeps only the JSON. The fit is cut short here: few samples
    and evaluations, no correction for the motion."""
    from contiplan.sim.calibration import fit

    for name, value in (("DYNAMIC_ROUNDS", 0), ("FIT_SAMPLES", 60), ("EXPLORE_SAMPLES", 30),
                        ("MAX_EVALUATIONS", 2)):  # fmt: skip
        monkeypatch.setattr(fit, name, value)
    monkeypatch.setattr("rich.console.Console.is_terminal", property(lambda self: True))
    seen: list[str] = []
    real = fit.calibrate

    def recording(scenario, recordings, groups, progress, held_out=()):
        def both(description: str) -> None:
            seen.append(description)
            progress(description)

        return real(scenario, recordings, groups, both, held_out)

    monkeypatch.setattr(fit, "calibrate", recording)
    _, _, text = excited
    path = tmp_path / "measured.csv"
    path.write_text(text)
    done = CliRunner().invoke(main, ["calibrate", "paper-double", str(path), "--json"])
    assert done.exit_code == 0, done.output
    assert json.loads(done.stdout)["parameters"]
    assert seen[0] == "exploring from start 1 of 9" and seen[-1] == "prediction errors"
    assert "identifiability" in seen and len(seen) <= fit.calibration_steps(
        load_scenario("paper-double")
    )
    assert "exploring from start 1 of 9" in done.stderr
