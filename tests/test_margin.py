"""The safety margin (SPEC §11): every returned path and trajectory clears by it, for every
planner, checked densely by code that did not plan; an impossible margin is a clean exit 1."""

from __future__ import annotations

import json

import numpy as np
import pytest

from contiplan import load_scenario
from contiplan.io.records import plan_record
from contiplan.pipeline import plan_scenario
from contiplan.planning.planners.ompl_adapter import available as ompl_available
from contiplan.planning.smoothing import track
from tests.checks import path_min_clearance, sampled_clearance
from tests.test_cli import invoke, write_scenario

MARGIN = 4.0

PLANNERS = ["bas-apf", "bas-apf-paper", "apf-traverse", "rrt-connect"]
if ompl_available():
    PLANNERS += ["ompl-rrtconnect", "ompl-bitstar"]


@pytest.mark.parametrize("planner", PLANNERS)
def test_every_returned_path_and_trajectory_clears_by_the_margin(planner):
    scenario = load_scenario("paper-double")
    outcome = plan_scenario(scenario, planner, 0, margin=MARGIN)
    record = plan_record(outcome)
    robot, scene = scenario.robot, scenario.scene
    assert record["margin_mm"] == MARGIN
    # the waypoint path, whatever the status: its edges sampled densely, the body along its axis
    assert path_min_clearance(robot, scene, outcome.result.waypoints) > MARGIN
    assert record["min_clearance_mm"] > MARGIN
    if record["status"] == "reached":
        trajectory = outcome.trajectory
        q = trajectory.angles(np.linspace(0.0, trajectory.duration, 4001))
        assert sampled_clearance(robot, scene, q).min() > MARGIN


def test_the_margin_changes_the_plan_and_keeps_it_reached():
    scenario = load_scenario("paper-single")
    loose = plan_scenario(scenario, seed=0)
    margin = loose.result.min_clearance_mm + 2.0  # more than the plan without it keeps
    safe = plan_scenario(scenario, seed=0, margin=margin)
    assert safe.result.min_clearance_mm > margin
    assert plan_record(safe)["status"] == "reached"


def test_plan_margin_flag_wins_over_the_scenario_table(tmp_path):
    path = write_scenario(tmp_path / "safe.toml", safety={"margin": 2.0})
    assert load_scenario(path).safety.margin == 2.0
    from_file = invoke("plan", str(path), "--json")
    assert from_file.exit_code == 0, from_file.output
    assert json.loads(from_file.stdout)["margin_mm"] == 2.0
    flag = invoke("plan", str(path), "--json", "--margin", "5")
    record = json.loads(flag.stdout)
    assert record["margin_mm"] == 5.0 and record["min_clearance_mm"] > 5.0


def test_an_impossible_margin_is_exit_1_with_a_reason():
    # the straight start clears the obstacle by 100 mm
    result = invoke("plan", "paper-single", "--json", "--margin", "150")
    assert result.exit_code == 1
    record = json.loads(result.stdout)
    assert record["status"] == "failed" and record["outcome"] == "invalid start"
    assert "not more than the safety margin of 150 mm" in record["reason"]


def test_a_margin_around_the_goal_is_exit_1_with_a_reason(tmp_path):
    path = write_scenario(
        tmp_path / "tight.toml", obstacles=[{"center": [207.96, 0.0, 380.0], "radius": 5.0}]
    )
    result = invoke("plan", str(path), "--json", "--margin", "20")
    assert result.exit_code == 1
    record = json.loads(result.stdout)
    assert record["outcome"] == "invalid goal"
    assert "D + d + margin" in record["reason"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--margin", "-1"], "--margin = -1.0: must be a finite number >= 0 [mm]"),
        (["--margin", "nan"], "--margin = nan: must be a finite number >= 0 [mm]"),
    ],
)
def test_bad_margin_flags_are_exit_2(args, message):
    result = invoke("plan", "paper-single", "--json", *args)
    assert result.exit_code == 2
    assert result.stdout == "" and message in result.stderr


@pytest.mark.parametrize(
    ("value", "message"),
    [(-2.0, "safety.margin = -2.0: must be a finite number >= 0"),
     ("5", "safety.margin = '5': must be a number")],
)  # fmt: skip
def test_bad_safety_tables_are_exit_2(tmp_path, value, message):
    path = write_scenario(tmp_path / "bad.toml", safety={"margin": value})
    result = invoke("plan", str(path), "--json")
    assert result.exit_code == 2
    assert message in result.stderr


def test_track_keeps_the_scenario_margin(tmp_path):
    # with this margin the approach ends on a branch whose tracking rests beta_2 on its limit:
    # the sub-problems must keep the margin, and the spline must not overshoot the limit
    margin = 31.0
    path = write_scenario(tmp_path / "safe.toml", safety={"margin": margin})
    result = invoke("track", str(path), "--json")
    record = json.loads(result.stdout)
    assert result.exit_code == 0, record["reason"]
    scenario = load_scenario(path)
    robot = scenario.robot
    q = np.array(record["trajectory"]["angles"])
    assert np.all(q >= robot.lower) and np.all(q <= robot.upper)
    assert sampled_clearance(robot, scenario.scene, q).min() > margin


def test_tracking_sub_problems_carry_the_margin():
    scenario = load_scenario("paper-single")
    outcome = plan_scenario(scenario, margin=40.0)
    seen = []

    def solve(sub):
        seen.append(sub.margin)
        return outcome.result  # its last waypoint stands in for each reference point

    track(outcome.problem, outcome.result.waypoints[-1], [0.0, 0.0, -1.0], 2.85, 2, 1.0, solve)
    assert seen and set(seen) == {40.0}
