"""The command line: SPEC §10's `fk` contract end to end, error handling, `show`, `scenarios`,
and the README's examples."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import click
import numpy as np
import pytest
from click.testing import CliRunner

from contiplan.cli import main
from contiplan.cli.common import echo_json
from contiplan.io.records import jsonable
from contiplan.io.scenario_files import load_scenario, scenario_to_dict
from contiplan.io.toml_writer import to_toml
from contiplan.robot.backbone import backbone_samples
from contiplan.robot.cables import cable_length_changes
from contiplan.robot.kinematics import disk_centers

README = Path(__file__).resolve().parents[1] / "README.md"

# SPEC §9
TIP = [207.98633, 0.0, 431.74173]
CABLES = [8.0645, 0.0667, -7.9312, 0.0667, 14.3522, -13.9189, -13.9189, 14.3522]
CLEARANCE = 32.198  # the disk centres' (paper eq. 8)


def run(*args: str) -> subprocess.CompletedProcess[str]:
    """``python -m contiplan ARGS`` in a fresh interpreter."""
    return subprocess.run(
        [sys.executable, "-m", "contiplan", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )


def invoke(*args: str):
    return CliRunner().invoke(main, list(args))


def write_scenario(path: Path, **changes) -> Path:
    doc = scenario_to_dict(load_scenario("paper-single"))
    for key, value in changes.items():
        table, _, field = key.partition("__")
        if field:
            doc[table][field] = value
        else:
            doc[table] = value
    path.write_text(to_toml(doc))
    return path


# --------------------------------------------------------------------------------------------
# End to end, in a subprocess
# --------------------------------------------------------------------------------------------


def test_fk_json_gives_the_reference_values():
    result = run("fk", "paper-single", "--angles", "0.4,0,0.6,0", "--json")
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""
    out = json.loads(result.stdout)
    assert np.allclose(out["tip"], TIP, atol=1e-4, rtol=0)
    assert np.allclose(out["cable_length_changes"], CABLES, atol=1e-4, rtol=0)
    assert out["clearance_disks_mm"] == pytest.approx(CLEARANCE, abs=1e-3)
    # the whole body (SPEC §11) comes closer, between the disks: densely sampled backbone
    robot = load_scenario("paper-single").robot
    axis = backbone_samples(robot, [0.4, 0, 0.6, 0], per_piece=2000)
    body = np.linalg.norm(axis - [150.0, 0.0, 490.0], axis=1).min() - 50.0
    assert out["collision"] == "body"
    assert body - 1e-4 <= out["clearance_mm"] <= body
    assert out["clearance_mm"] < CLEARANCE - 1.5
    assert len(out["disk_centers"]) == 10 and all(len(p) == 3 for p in out["disk_centers"])
    assert out["disk_centers"][-1] == out["tip"]
    assert out["angles"] == [0.4, 0.0, 0.6, 0.0]
    assert out["free"] is True and out["within_limits"] is True


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["fk", "paper-single", "--angles", "0.4,0", "--json"], "--angles = [0.4, 0.0]: needs 4"),
        (["fk", "paper-single", "--angles", "0.4,x,0,0"], "--angles = '0.4,x,0,0': must be"),
        (["fk", "paper-single", "--angles", "nan,0,0,0", "--json"], "--angles = 'nan,0,0,0'"),
        (["fk", "paper-singel", "--angles", "0,0,0,0"], "scenario 'paper-singel'"),
        (["show", "no/such/file.toml"], "scenario 'no/such/file.toml': no such file"),
    ],
)
def test_bad_input_exits_2_with_one_line(args, expected):
    result = run(*args)
    assert result.returncode == 2
    assert result.stdout == ""
    assert "Traceback" not in result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("contiplan: error: " + expected), lines[0]


def test_bad_scenario_file_exits_2_naming_the_field(tmp_path):
    path = tmp_path / "bad.toml"
    text = to_toml(scenario_to_dict(load_scenario("paper-single")))
    path.write_text(
        text.replace("segment_lengths = [250.0, 250.0]", "segment_lengths = [250.0, -5.0]")
    )
    result = run("fk", str(path), "--angles", "0,0,0,0", "--json")
    assert result.returncode == 2 and result.stdout == ""
    assert result.stderr == (
        "contiplan: error: robot.segment_lengths[1] = -5.0: must be a finite number > 0 [mm]\n"
    )


def test_usage_error_exits_2():
    result = run("fk", "paper-single")  # --angles is required
    assert result.returncode == 2 and result.stdout == ""
    assert "--angles" in result.stderr and "Traceback" not in result.stderr


# --------------------------------------------------------------------------------------------
# In process
# --------------------------------------------------------------------------------------------


def test_fk_json_matches_the_library():
    q = [0.3, -1.2, -0.7, 2.5]
    result = invoke("fk", "paper-double", "--angles", ",".join(map(str, q)), "--json")
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    s = load_scenario("paper-double")
    assert np.allclose(out["disk_centers"], disk_centers(s.robot, q), atol=1e-12)
    assert np.allclose(out["cable_length_changes"], cable_length_changes(s.robot, q), atol=1e-12)
    assert out["clearance_mm"] == pytest.approx(s.scene.clearance(s.robot, q), abs=1e-12)


def test_fk_accepts_negative_angles_brackets_and_spaces():
    for spelling in ("-0.4,0,-0.6,0", "[-0.4, 0, -0.6, 0]", "-0.4 0 -0.6 0"):
        out = json.loads(invoke("fk", "paper-single", "--angles", spelling, "--json").stdout)
        assert out["tip"][0] == pytest.approx(-TIP[0], abs=1e-4)


def test_fk_without_obstacles_gives_null_clearance(tmp_path):
    path = write_scenario(tmp_path / "empty.toml", obstacles=[])
    result = invoke("fk", str(path), "--angles", "0,0,0,0", "--json")
    out = json.loads(result.stdout)
    assert out["clearance_mm"] is None and out["free"] is None
    assert out["tip"] == [0.0, 0.0, 500.0]


def test_fk_reports_angles_outside_the_limits():
    out = json.loads(invoke("fk", "paper-single", "--angles", "3.5,0,0,0", "--json").stdout)
    assert out["within_limits"] is False


def test_fk_table():
    result = invoke("fk", "paper-single", "--angles", "0.4,0,0.6,0")
    assert result.exit_code == 0
    text = result.stdout
    assert "tip [mm]: [207.98633, 0.00000, 431.74173]" in text
    assert "clearance [mm]: 30.6544 (free; body), disk centres 32.1976" in text
    for value in ("8.06453", "-13.91890", "14.35217"):
        assert value in text
    assert "disk centres [mm]" in text and "cable length changes [mm]" in text


def test_scenarios_lists_builtins_with_descriptions():
    result = invoke("scenarios")
    assert result.exit_code == 0
    lines = result.stdout.splitlines()
    names = [line.split()[0] for line in lines]
    assert names == ["paper-double", "paper-single", "shelf", "vessel", "vessel-cloud"]
    assert all("Ding et al." in line for line in lines[:2])
    shapes = ["boxes", "mesh", "point cloud"]
    assert all(w in line for w, line in zip(shapes, lines[2:], strict=True))
    assert all("SPEC" not in line for line in lines)  # users have no such document


def test_show_paper_single():
    result = invoke("show", "paper-single")
    assert result.exit_code == 0, result.output
    text = result.stdout
    for expected in (
        "N = 2 segments, k = 5 disks each, L = [250, 250] mm",
        "d = 30 mm, cable radius r = 20 mm, model fixed-arc",
        "beta in [-3.1416, 3.1416], gamma in [-3.1416, 3.1416] rad",
        "1: centre [150, 0, 490] mm, radius 20 mm",
        "[207.96, 0, 431.75] mm, tolerance 0.5 mm",
        "verdict    no obstacle to planning found",
        "collision  the whole body (tube of radius d around the backbone)",
        # the straight backbone passes 150 mm from the obstacle's centre: 150 - (20 + 30)
        "start      [0, 0, 0, 0] rad: free, clearance 100.000 mm",
        "straight   tip [0, 0, 500] mm, clearance 100.000 mm",
    ):
        assert expected in text, expected


def test_show_flags_a_goal_beyond_reach_and_a_start_in_collision(tmp_path):
    path = write_scenario(
        tmp_path / "far.toml",
        goal={"position": [0.0, 0.0, 600.0]},
        obstacles=[{"center": [0.0, 0.0, 250.0], "radius": 10.0}],
    )
    text = invoke("show", str(path)).stdout
    assert "600 mm from the base" in text and "beyond the robot's reach" in text
    assert "IN COLLISION, clearance -40.000 mm" in text


def test_show_flags_a_goal_inside_an_obstacle(tmp_path):
    path = write_scenario(
        tmp_path / "inside.toml", obstacles=[{"center": [207.0, 0.0, 431.0], "radius": 5.0}]
    )
    text = invoke("show", str(path)).stdout
    assert "cannot be solved: invalid goal: goal is inside the envelope" in text
    assert "of obstacles[0]" in text


def test_errors_in_process_leave_stdout_empty(tmp_path):
    path = tmp_path / "empty.json"
    path.write_text("")
    result = invoke("show", str(path))
    assert result.exit_code == 2 and result.stdout == ""
    assert result.stderr == f"contiplan: error: {path}: empty file\n"


def test_jsonable_writes_non_finite_as_null(capsys):
    value = {
        "a": np.array([1.0, np.inf, -np.inf, np.nan]),
        "b": np.float32(2.5),
        "c": (np.int64(3),),
    }
    assert jsonable(value) == {"a": [1.0, None, None, None], "b": 2.5, "c": [3]}
    echo_json({"x": math.nan, "ok": np.bool_(True)})
    assert capsys.readouterr().out == '{"x": null, "ok": true}\n'


# --------------------------------------------------------------------------------------------
# The README
# --------------------------------------------------------------------------------------------


def _code_blocks(text: str) -> list[tuple[str, str]]:
    return re.findall(r"```(\w*)\n(.*?)```", text, flags=re.S)


def test_readme_starts_with_the_two_setup_commands():
    text = README.read_text()
    first = _code_blocks(text)[0]
    assert text.lstrip().startswith("```")
    assert first[1].splitlines() == [
        "python3 -m pip install . && contiplan demo",
        "python3 -m pip install '.[test]' && python3 -m pytest",
    ]


def test_readme_python_example_runs(capsys):
    blocks = [code for lang, code in _code_blocks(README.read_text()) if lang == "python"]
    assert blocks, "README has no python example"
    exec(compile(blocks[0], "README.md", "exec"), {})
    printed = capsys.readouterr().out
    assert "207.98" in printed and "30.654" in printed


def test_readme_commands_exist():
    commands = set(main.list_commands(click.Context(main)))
    for line in README.read_text().splitlines():
        found = re.match(r"\s*contiplan ([\w-]+)", line)
        if found:
            assert found.group(1) in commands, line
