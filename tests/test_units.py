"""Units and conventions checked (issue 22, item 3).

Each unit mistake a newcomer makes is refused (exit 2, one line on stderr naming the field,
the value and the likely mistake, nothing on stdout, nothing written) or, when the value is
valid but suspicious, warned about on stderr. Angles are radians (beyond +-2 pi: degrees?),
robot lengths millimetres (below 1 mm: metres?), rotations unit quaternions [w, x, y, z];
``fk`` outside the joint limits exits 1; ``show`` tells whether the joint limits let the tip
reach the goal, before any planning; every missing required field is named at once.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pickle
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from contiplan.errors import InputError, MissingField, MissingFields, UnitWarning
from contiplan.io.scenario_files import load_scenario, scenario_from_dict, scenario_to_dict
from contiplan.io.toml_writer import to_toml
from contiplan.robot.kinematics import Robot, tip
from contiplan.robot.workspace import closest_reach
from contiplan.validate import angle, length, quaternion_order_hint

GOOD = scenario_to_dict(load_scenario("paper-single"))
DEGREES = "radians: did you give degrees?"
METRES = "millimetres: did you give metres?"


def document(mutate=None) -> dict:
    doc = json.loads(json.dumps(GOOD))
    if mutate is not None:
        mutate(doc)
    return doc


def scenario_file(folder: Path, mutate=None, name: str = "s") -> str:
    path = folder / f"{name}.toml"
    path.write_text(to_toml(document(mutate)))
    return str(path)


def run(folder: Path, *args: str) -> subprocess.CompletedProcess[str]:
    """``python -m contiplan ARGS`` in ``folder`` (PYTHONPATH made absolute, so that the
    child imports the contiplan this test imports)."""
    env = dict(os.environ)
    paths = [os.path.abspath(p) for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    if paths:
        env["PYTHONPATH"] = os.pathsep.join(paths)
    return subprocess.run([sys.executable, "-m", "contiplan", *args], capture_output=True,
                          text=True, timeout=300, cwd=folder, env=env)  # fmt: skip


def assert_refused(done: subprocess.CompletedProcess[str], *needles: str) -> str:
    """Exit 2, one line on stderr holding every needle, no traceback, nothing on stdout."""
    assert done.returncode == 2, (done.returncode, done.stderr)
    assert done.stdout == "" and "Traceback" not in done.stderr
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, done.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


def _set(table: str, **values):
    def mutate(doc):
        doc[table].update(values)

    return mutate


def _without_goal_hint(mutate):
    def both(doc):
        doc["goal"].pop("angles", None)
        mutate(doc)

    return both


# ---------------------------------------------------------------------------------------------
# Refused: exit 2 naming the field
# ---------------------------------------------------------------------------------------------

REFUSED = [
    ("angle limits in degrees", _set("robot", angle_min=[-90, -180, -90, -180]),
     "robot.angle_min[0] = -90", DEGREES),
    ("upper limits in degrees", _set("robot", angle_max=[1.5, 3.1, 90, 3.1]),
     "robot.angle_max[2] = 90", DEGREES),
    ("bend directions in degrees", _set("robot", angle_max=[1.5, 180, 1.5, 180]),
     "robot.angle_max[1] = 180", DEGREES),
    ("start in degrees", _set("start", angles=[0, 0, 30, 0]), "start.angles[2] = 30", DEGREES),
    ("goal hint in degrees", _set("goal", angles=[23, 0, 34, 0]), "goal.angles[0] = 23",
     DEGREES),
    ("lengths in metres", _without_goal_hint(_set("robot", segment_lengths=[0.25, 0.25])),
     "robot.segment_lengths[0] = 0.25", METRES),
    ("chain spacing in metres",
     _without_goal_hint(_set("robot", model="disk-chain", disk_half_spacing=0.025,
                             segment_lengths=[0.25, 0.25])),
     "robot.disk_half_spacing = 0.025", METRES),
]  # fmt: skip


@pytest.mark.parametrize(("case", "mutate", "field", "hint"), REFUSED,
                         ids=[c[0] for c in REFUSED])  # fmt: skip
@pytest.mark.parametrize("command", ["show", "plan"])
def test_a_unit_mistake_in_a_scenario_is_refused(tmp_path, case, mutate, field, hint, command):
    path = scenario_file(tmp_path, mutate)
    before = set(tmp_path.iterdir())
    assert_refused(run(tmp_path, command, path), field, hint)
    assert set(tmp_path.iterdir()) == before


def test_fk_refuses_angles_in_degrees(tmp_path):
    done = run(tmp_path, "fk", "paper-single", "--angles", "30,0,40,0", "--json")
    assert_refused(done, "--angles[0] = 30", DEGREES)


def test_the_insertion_coordinate_is_millimetres_not_an_angle():
    def stage(doc):
        doc["robot"]["insertion"] = [0.0, 200.0]
        doc["start"]["angles"] = [150.0, 0.0, 0.0, 0.0, 0.0]
        doc["goal"].pop("angles")
        doc["robot"]["angle_min"] = [-1.5, -3.1] * 2
        doc["robot"]["angle_max"] = [1.5, 3.1] * 2

    scenario = scenario_from_dict(document(stage))
    assert scenario.start[0] == 150.0
    with pytest.raises(InputError, match=r"start\.angles\[1\] = 30.*did you give degrees"):
        scenario_from_dict(document(lambda d: (stage(d), d["start"].update(
            angles=[150.0, 30.0, 0.0, 0.0, 0.0]))))  # fmt: skip


def test_every_missing_required_field_is_named_in_one_message(tmp_path):
    def drop(doc):
        del doc["robot"]["body_radius"]
        del doc["robot"]["segment_lengths"]
        del doc["goal"]["position"]
        del doc["obstacles"][0]["radius"]

    line = assert_refused(run(tmp_path, "show", scenario_file(tmp_path, drop)),
                          "missing required fields")  # fmt: skip
    named = [p.strip() for p in line.split("missing required fields:", 1)[1].split(",")]
    assert set(named) == {"robot.segment_lengths", "robot.body_radius", "goal.position",
                          "obstacles[0].radius"}  # fmt: skip
    tables = [p.split(".")[0].split("[")[0] for p in named]
    assert tables == sorted(tables, key=["robot", "goal", "obstacles"].index)  # document order


def test_missing_tables_and_fields_together():
    def drop(doc):
        del doc["start"]
        del doc["robot"]["cable_radius"]

    with pytest.raises(MissingFields) as caught:
        scenario_from_dict(document(drop))
    assert set(caught.value.paths) == {"start", "robot.cable_radius"}
    # an error crossing a process pool comes back the same
    assert str(pickle.loads(pickle.dumps(caught.value))) == str(caught.value)


def test_one_missing_field_keeps_its_message():
    with pytest.raises(MissingField) as caught:
        scenario_from_dict(document(lambda d: d["robot"].pop("body_radius")))
    assert not isinstance(caught.value, MissingFields)
    assert str(caught.value) == "robot: missing field 'body_radius'"


# ---------------------------------------------------------------------------------------------
# Warned: valid, but probably a mistake
# ---------------------------------------------------------------------------------------------

WARNED = [
    ("body radius beyond the shortest segment",
     _without_goal_hint(_set("robot", segment_lengths=[25.0, 250.0], body_radius=30.0)),
     "robot.body_radius = 30 mm", METRES),
    ("rotation in x, y, z, w order",
     lambda d: d["obstacles"].append({"shape": "box", "center": [0.0, 200.0, 250.0],
                                      "half_extents": [10.0, 10.0, 10.0],
                                      "rotation": [0.0, 0.0, 0.0, 1.0]}),
     "obstacles[1].rotation = [0.0, 0.0, 0.0, 1.0]", "did you give [x, y, z, w]?"),
    ("cable angles in radians", _set("robot", cable_angles=[0.0, 1.5708, 3.1416, 4.7124]),
     "robot.cable_angles", "degrees: did you give radians?"),
]  # fmt: skip


@pytest.mark.parametrize(("case", "mutate", "field", "hint"), WARNED,
                         ids=[c[0] for c in WARNED])  # fmt: skip
def test_a_suspicious_value_is_warned_about_on_stderr(tmp_path, case, mutate, field, hint):
    done = run(tmp_path, "show", scenario_file(tmp_path, mutate))
    assert done.returncode == 0, done.stderr
    assert done.stdout and "Traceback" not in done.stderr
    warned = [line for line in done.stderr.splitlines() if line.startswith("contiplan: warning:")]
    assert len(warned) == 1 and field in warned[0] and hint in warned[0], done.stderr


def test_no_warning_for_the_conventions_kept(tmp_path):
    def box(doc):
        doc["obstacles"].append({"shape": "box", "center": [0.0, 200.0, 250.0],
                                 "half_extents": [10.0, 10.0, 10.0],
                                 "rotation": [1.0, 0.0, 0.0, 0.0]})  # fmt: skip

    with warnings.catch_warnings():
        warnings.simplefilter("error", UnitWarning)
        scenario_from_dict(document(box))
        load_scenario("paper-double")
        Robot((250.0, 250.0), 5, 30.0, 20.0, cable_angles=(0.0, 120.0, 240.0))


# ---------------------------------------------------------------------------------------------
# fk outside the joint limits; show's workspace
# ---------------------------------------------------------------------------------------------


def test_fk_outside_the_joint_limits_prints_the_result_and_exits_1(tmp_path):
    # paper-single's bends are limited to [-3.1416, 3.1416]: 3.5 rad is within one turn
    done = run(tmp_path, "fk", "paper-single", "--angles", "0.4,0,3.5,0", "--json")
    assert done.returncode == 1, done.stderr
    result = json.loads(done.stdout)
    assert result["within_limits"] is False and len(result["tip"]) == 3
    assert "--angles[2] = 3.5" in done.stderr and "outside the limits" in done.stderr
    inside = run(tmp_path, "fk", "paper-single", "--angles", "0.4,0,0.6,0", "--json")
    assert inside.returncode == 0 and json.loads(inside.stdout)["within_limits"] is True


def narrow(doc):
    """Bends of at most 0.1 rad: the paper's goal is far outside what the limits allow,
    though well within the robot's length."""
    doc["robot"]["angle_min"] = [-0.1] * 4
    doc["robot"]["angle_max"] = [0.1] * 4
    doc["goal"].pop("angles")


def test_show_says_when_the_goal_is_outside_what_the_joint_limits_allow(tmp_path):
    done = run(tmp_path, "show", scenario_file(tmp_path, narrow))
    assert done.returncode == 0, done.stderr
    workspace = [line for line in done.stdout.splitlines() if "workspace" in line]
    assert workspace and "OUTSIDE" in workspace[0]
    assert "no obstacle to planning found" not in done.stdout
    assert "cannot be solved" in done.stdout
    reachable = run(tmp_path, "show", "paper-single")
    assert "the goal is inside what the joint limits allow" in reachable.stdout


def test_closest_reach_is_achievable_and_beats_sampling():
    scenario = scenario_from_dict(document(narrow))
    robot, goal = scenario.robot, np.asarray(scenario.goal.position)
    found = closest_reach(robot, goal)
    assert np.all(found.angles >= robot.lower) and np.all(found.angles <= robot.upper)
    assert np.allclose(tip(robot, found.angles), found.tip)
    assert found.distance_mm == pytest.approx(float(np.linalg.norm(found.tip - goal)))
    rng = np.random.default_rng(123)
    q = robot.lower + (robot.upper - robot.lower) * rng.random((20000, robot.dof))
    assert found.distance_mm <= np.linalg.norm(tip(robot, q) - goal, axis=1).min() + 1e-9
    # the straight robot's tip is at the base's axis: the goal is well out of reach
    assert found.distance_mm > 100.0
    wide = dataclasses.replace(robot, angle_min=None, angle_max=None)
    assert closest_reach(wide, goal).distance_mm < scenario.goal.tolerance


# ---------------------------------------------------------------------------------------------
# The checks themselves
# ---------------------------------------------------------------------------------------------


def test_a_bend_direction_may_turn_twice():
    """Bends stay within one turn; a bending plane may turn on through a second one (a
    follow-the-leader deployment along a 3-D curve), but not beyond."""
    turn = 4 * np.pi
    Robot((250.0, 250.0), 5, 30.0, 20.0, angle_min=(-1.5, -turn) * 2, angle_max=(1.5, turn) * 2)
    with pytest.raises(InputError, match=r"angle_max\[0\] = 7.0: is beyond ±2π"):
        Robot((250.0, 250.0), 5, 30.0, 20.0, angle_max=(7.0, 3.0, 1.5, 3.0))
    with pytest.raises(InputError, match=r"angle_min\[3\] = -13.0: is beyond ±4π"):
        Robot((250.0, 250.0), 5, 30.0, 20.0, angle_min=(-1.5, -3.0, -1.5, -13.0))


def test_the_number_checks():
    assert angle("a", 2 * np.pi) == pytest.approx(2 * np.pi)
    assert angle("g", 4 * np.pi, turns=2) == pytest.approx(4 * np.pi)
    with pytest.raises(InputError, match=r"a = 7: .*did you give degrees"):
        angle("a", 7)
    assert length("l", 1.0) == 1.0
    with pytest.raises(InputError, match=r"l = 0.5: .*did you give metres"):
        length("l", 0.5)
    assert quaternion_order_hint([0.0, 0.0, 0.0, 1.0]) is not None
    assert quaternion_order_hint([0.0, 0.0, 0.0, -2.0]) is not None  # scaled, either sign
    assert quaternion_order_hint([1.0, 0.0, 0.0, 0.0]) is None
    assert quaternion_order_hint([0.0, 1.0, 0.0, 0.0]) is None  # a half turn about x
    assert quaternion_order_hint([0.7071, 0.0, 0.0, 0.7071]) is None
