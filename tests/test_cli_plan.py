"""`contiplan plan` and `contiplan track`: SPEC §10's JSON contracts and exit statuses."""

from __future__ import annotations

import json

import numpy as np
import pytest

from contiplan import cable_length_changes, load_scenario, tip
from tests.checks import assert_path_free
from tests.test_cli import invoke, run, write_scenario

PLAN_KEYS = {"status", "reason", "planner", "seed", "iterations", "planning_time_s",
             "tip_error_mm", "min_clearance_mm", "waypoints", "trajectory"}  # fmt: skip


@pytest.fixture(scope="module")
def plan_json():
    done = run("plan", "paper-single", "--json", "--seed", "3")
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def test_plan_json_has_the_contract_fields(plan_json):
    assert set(plan_json) >= PLAN_KEYS
    assert plan_json["status"] == "reached" and plan_json["reason"] == ""
    assert plan_json["planner"] == "bas-apf" and plan_json["seed"] == 3
    assert isinstance(plan_json["iterations"], int) and plan_json["iterations"] > 0
    assert plan_json["planning_time_s"] > 0  # how fast: benchmarks/, not a test
    assert plan_json["tip_error_mm"] <= 0.5
    assert plan_json["min_clearance_mm"] > 0


def test_plan_json_path_and_trajectory_are_consistent(plan_json):
    scenario = load_scenario("paper-single")
    waypoints = np.array(plan_json["waypoints"])
    assert waypoints.shape[1] == 4
    np.testing.assert_array_equal(waypoints[0], scenario.start)
    assert_path_free(scenario.robot, scenario.scene, waypoints)
    goal = np.asarray(scenario.goal.position)
    error = np.linalg.norm(tip(scenario.robot, waypoints[-1]) - goal)
    assert error == pytest.approx(plan_json["tip_error_mm"], abs=1e-9)
    traj = plan_json["trajectory"]
    t, q = np.array(traj["t"]), np.array(traj["angles"])
    assert t[0] == 0 and np.all(np.diff(t) > 0)
    assert q.shape == (len(t), 4)
    np.testing.assert_allclose(traj["cable_length_changes"],
                               cable_length_changes(scenario.robot, q), atol=1e-9)  # fmt: skip
    np.testing.assert_allclose(traj["tip"], tip(scenario.robot, q), atol=1e-9)
    assert np.linalg.norm(np.array(traj["tip"][-1]) - goal) <= 0.5
    assert np.min(scenario.scene.clearance(scenario.robot, q)) > 0


def test_plan_is_deterministic_across_processes(plan_json):
    again = json.loads(run("plan", "paper-single", "--json", "--seed", "3").stdout)
    for key in ("waypoints", "trajectory", "iterations", "tip_error_mm"):
        assert again[key] == plan_json[key]


def test_a_failed_plan_exits_1_and_still_prints_json():
    done = run("plan", "paper-single", "--planner", "apf-traverse", "--json")
    assert done.returncode == 1
    record = json.loads(done.stdout)
    assert record["status"] == "failed" and "local minimum" in record["reason"]


def test_an_impossible_problem_exits_1_with_the_reason(tmp_path):
    path = write_scenario(tmp_path / "far.toml", goal={"position": [0.0, 0.0, 900.0]})
    result = invoke("plan", str(path), "--json")
    assert result.exit_code == 1
    record = json.loads(result.stdout)
    assert record["status"] == "failed" and "beyond the robot's reach" in record["reason"]


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--planner", "astar"], "planner = 'astar'"),
        (["--option", "step0=-1"], "planner.step0"),
        (["--option", "nosuch=1"], "planner.nosuch"),
        (["--time-limit", "-1"], "--time-limit"),
        (["--option", "noequals"], "--option"),
    ],  # fmt: skip
)
def test_bad_planner_input_exits_2(args, needle):
    result = invoke("plan", "paper-single", *args)
    assert result.exit_code == 2
    assert needle in result.output and "Traceback" not in result.output


def test_options_override_the_scenario_table(tmp_path):
    path = write_scenario(tmp_path / "s.toml", planner={"name": "bas-apf", "seed": 0,
                                                        "max_iterations": 5})  # fmt: skip
    capped = json.loads(invoke("plan", str(path), "--json").stdout)
    assert capped["status"] == "failed" and capped["iterations"] == 5
    freed = invoke("plan", str(path), "--json", "--option", "max_iterations=50000")
    assert json.loads(freed.stdout)["status"] == "reached"


def test_plan_summary_is_readable():
    result = invoke("plan", "paper-double")
    assert result.exit_code == 0
    for needle in ("REACHED", "iterations", "planning time", "tip error", "min clearance",
                   "tip path"):  # fmt: skip
        assert needle in result.output


def test_track_json_follows_the_line():
    done = run("track", "paper-single", "--json")
    assert done.returncode == 0, done.stderr
    record = json.loads(done.stdout)
    assert {"status", "reference", "trajectory", "max_error_mm"} <= set(record)
    ref_t = np.array(record["reference"]["t"])
    points = np.array(record["reference"]["points"])
    assert len(ref_t) == 71 and points.shape == (71, 3)
    np.testing.assert_allclose(points[-1] - points[0], [0, 0, -2.85 * 70], atol=1e-9)
    traj = record["trajectory"]
    t = np.array(traj["t"])
    assert len(t) >= 10 * 70 and t[0] == ref_t[0] and t[-1] == pytest.approx(ref_t[-1])
    scenario = load_scenario("paper-single")
    tips = tip(scenario.robot, np.array(traj["angles"]))
    np.testing.assert_allclose(tips, traj["tip"], atol=1e-9)
    reference = points[0] + np.outer(t, [0, 0, -2.85])
    assert np.linalg.norm(tips - reference, axis=1).max() <= 0.2
    assert record["max_error_mm"] <= 0.2


def test_a_saved_plan_rebuilds_its_trajectory_exactly(tmp_path, plan_json):
    from contiplan.io.records import read_plan

    path = tmp_path / "plan.json"
    path.write_text(json.dumps(plan_json))
    scenario, record, trajectory = read_plan(path)
    assert scenario.name == "paper-single"
    t = np.array(record["trajectory"]["t"])
    np.testing.assert_array_equal(trajectory.angles(t), np.array(record["trajectory"]["angles"]))


@pytest.mark.parametrize("text", ["", "{", "[1, 2]", '{"status": "reached"}'])
def test_reading_a_bad_plan_names_the_file(tmp_path, text):
    from contiplan.errors import InputError
    from contiplan.io.records import read_plan

    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(InputError, match="bad.json"):
        read_plan(path)


def test_table_options_belong_to_the_table_planner(tmp_path):
    """A [planner] table for bas-apf does not leak its options into another planner."""
    path = write_scenario(tmp_path / "s.toml", planner={"name": "bas-apf", "seed": 0,
                                                        "step0": 0.1})  # fmt: skip
    other = invoke("plan", str(path), "--planner", "rrt-connect", "--json")
    assert other.exit_code == 0, other.output
    record = json.loads(other.stdout)
    assert record["planner"] == "rrt-connect" and "step0" not in record["options"]
    own = json.loads(invoke("plan", str(path), "--json").stdout)
    assert own["options"]["step0"] == 0.1
