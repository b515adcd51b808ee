"""What ``plan`` reports is what the user gets (issue 22, item 4): the summary and ``--json``
describe the delivered trajectory (knots, duration and how it is chosen, tip path,
clearance) beside the planner's raw path, and every figure agrees with the trajectory the
record carries, cross-checked independently."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

from contiplan.io.records import plan_record, read_plan
from contiplan.io.scenario_files import load_scenario
from contiplan.pipeline import MAX_JOINT_SPEED, plan_scenario
from contiplan.planning.dense_check import trajectory_clearance
from contiplan.robot.kinematics import tip


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    """(record, saved plan path) of ``contiplan plan paper-double --json``."""
    done = subprocess.run([sys.executable, "-m", "contiplan", "plan", "paper-double", "--json"],
                          capture_output=True, text=True, timeout=600)  # fmt: skip
    assert done.returncode == 0, done.stderr
    path = tmp_path_factory.mktemp("plan") / "plan.json"
    path.write_text(done.stdout)
    return json.loads(done.stdout), path


def test_the_record_describes_the_delivered_trajectory(planned):
    record, path = planned
    _, _, trajectory = read_plan(path)
    assert record["trajectory_knots"] == len(record["spline"]["knots"]) == len(trajectory.knots)
    assert record["trajectory_duration_s"] == pytest.approx(trajectory.duration)
    assert record["trajectory_duration_s"] == pytest.approx(record["trajectory"]["t"][-1])
    assert record["trajectory_method"] == record["spline"]["method"]
    assert record["raw_waypoints"] == len(record["waypoints"])
    assert record["trajectory_verified"] is True
    # the duration is chosen by the joint speed limit: the fastest joint peaks at it
    assert record["trajectory_max_joint_speed_rad_s"] == MAX_JOINT_SPEED
    speeds = np.abs(trajectory.velocity(trajectory.times(4000))).max()
    assert speeds == pytest.approx(MAX_JOINT_SPEED, rel=1e-3)
    assert record["trajectory_peak_joint_speed_rad_s"] == pytest.approx(speeds, rel=1e-3)


def test_the_trajectory_figures_agree_with_an_independent_check(planned):
    record, path = planned
    scenario, _, trajectory = read_plan(path)
    tips = tip(scenario.robot, trajectory.angles(trajectory.times(20001)))
    tip_path = float(np.linalg.norm(np.diff(tips, axis=0), axis=1).sum())
    assert record["trajectory_tip_path_mm"] == pytest.approx(tip_path, rel=1e-3)
    q = trajectory.angles(trajectory.times(20001))
    joint_path = float(np.linalg.norm(np.diff(q, axis=0), axis=1).sum())
    assert record["trajectory_joint_path_rad"] == pytest.approx(joint_path, rel=1e-3)
    # numpy forward kinematics and a densely sampled body, sharing nothing with the kernels
    dense = trajectory_clearance(scenario.robot, scenario.scene, trajectory)
    assert record["trajectory_min_clearance_mm"] > 0
    assert record["trajectory_min_clearance_mm"] == pytest.approx(dense, abs=0.05)


def test_the_summary_names_the_trajectory_and_the_raw_path(planned):
    record, _ = planned
    done = subprocess.run([sys.executable, "-m", "contiplan", "plan", "paper-double"],
                          capture_output=True, text=True, timeout=600)  # fmt: skip
    assert done.returncode == 0, done.stderr
    text = done.stdout
    trajectory = text[text.index("trajectory") : text.index("planner's path")]
    raw = text[text.index("planner's path") :]
    assert f"{record['trajectory_knots']} knots" in trajectory
    assert f"{record['trajectory_duration_s']:.2f} s" in trajectory
    assert f"{record['trajectory_tip_path_mm']:.1f} mm" in trajectory
    assert f"{record['trajectory_min_clearance_mm']:.3f} mm" in trajectory
    assert f"{MAX_JOINT_SPEED:g} rad/s" in trajectory
    assert f"{record['raw_waypoints']} waypoints" in raw
    assert f"{record['tip_path_mm']:.1f} mm" in raw


def test_a_motionless_plan_is_described_too():
    """Start on the goal: one waypoint, a trajectory that does not move."""
    scenario = load_scenario("paper-single")
    at_goal = dataclasses.replace(scenario, start=scenario.goal.angles)
    record = plan_record(plan_scenario(at_goal))
    assert record["status"] == "reached"
    assert record["trajectory_tip_path_mm"] == pytest.approx(0.0, abs=1e-6)
    assert record["trajectory_duration_s"] < 1e-6
    assert record["trajectory_min_clearance_mm"] > 0
