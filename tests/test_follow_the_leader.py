"""Follow-the-leader deployment (SPEC §14): the planner, the shape deviation, the suite."""

from __future__ import annotations

import json

import numpy as np
import pytest

from contiplan.bench.deploy_suites import CLASSES, deploy_suite, scenario_class
from contiplan.io.scenario_files import save_scenario, scenario_from_dict, scenario_to_dict
from contiplan.pipeline import plan_scenario
from contiplan.planning import dense_check as audit
from contiplan.planning.planners.leader_curve import Curve
from contiplan.planning.shape_deviation import path_deviation, shape_deviation
from contiplan.robot.backbone import backbone_samples
from contiplan.robot.kinematics import Robot, tip
from contiplan.scene.shapes import Tube
from tests.test_cli import invoke


@pytest.fixture(scope="module")
def suite():
    return deploy_suite("deploy-120")


def test_the_suite_has_forty_problems_of_each_class(suite):
    assert len(suite) == 120
    for kind in CLASSES:
        assert sum(scenario_class(s) == kind for s in suite) == 40
    again = deploy_suite("deploy-120")  # the seed is in the definition
    assert [scenario_to_dict(s) for s in again] == [scenario_to_dict(s) for s in suite]
    for s in suite:
        robot = s.robot
        assert robot.insertion is not None and s.start[0] == robot.insertion[0]
        # the start is straight and inside the lumen, the goal at the centerline's end
        (tube,) = s.scene.shapes
        assert isinstance(tube, Tube)
        body = backbone_samples(robot, np.asarray(s.start), 4)
        assert tube.signed_distance(body).min() > robot.body_radius
        np.testing.assert_allclose(s.goal.position, tube.centerline[-1])


@pytest.mark.parametrize("index", [0, 1, 2, 5, 13, 44])
def test_deployments_follow_the_tube_and_reach_the_goal(suite, index):
    """Reached, the whole returned motion (path and smoothed trajectory, shaft included)
    inside the lumen by the dense audit, and the body on the tip's trace to within 1.5 % of
    the robot's length on average (the target of the suite is 1 %)."""
    scenario = suite[index]
    outcome = plan_scenario(scenario)
    assert outcome.reached, outcome.result.reason
    robot, scene = outcome.problem.robot, outcome.problem.scene
    waypoints = outcome.result.waypoints
    assert audit.path_clearance(robot, scene, waypoints) > 0
    assert audit.trajectory_clearance(robot, scene, outcome.trajectory) > 0
    assert np.linalg.norm(tip(robot, waypoints[-1]) - scenario.goal.position) <= 0.5
    # insertion and bending together: s rises monotonically from the start to the end
    assert np.all(np.diff(waypoints[:, 0]) >= -1e-9) and waypoints[-1, 0] > waypoints[0, 0]
    found = path_deviation(robot, waypoints)
    assert found.mean < 0.015 * robot.total_length
    assert found.max < scene.shapes[0].radius - robot.body_radius  # never out of the lumen


def test_deviation_is_zero_for_a_straight_insertion():
    robot = Robot((60.0, 60.0), 5, 3.0, 2.5, insertion=(-120.0, 50.0))
    motion = np.zeros((30, 5))
    motion[:, 0] = np.linspace(-120.0, 50.0, 30)
    found = shape_deviation(robot, motion)
    assert found.max < 1e-9


def test_deviation_measures_a_body_that_leaves_the_trace():
    """Bending a segment in place, without inserting, takes the body off the straight line
    the tip came along: the deviation is the tip's distance from the z axis, at most."""
    robot = Robot((60.0, 60.0), 5, 3.0, 2.5, insertion=(-120.0, 50.0))
    motion = np.zeros((40, 5))
    motion[:, 3] = np.linspace(0.0, 1.0, 40)  # segment 2 bends to 1 rad
    found = shape_deviation(robot, motion)
    end = tip(robot, motion[-1])
    # the traced curve: the straight start and the tip's own arc; every body point of the
    # last configuration is within its distance from the axis of that curve
    offaxis = float(np.hypot(end[0], end[1]))
    assert 0.5 * offaxis < found.max <= offaxis + 1e-6
    assert found.per_sample[0] == pytest.approx(0.0, abs=1e-9)
    assert np.all(np.diff(found.per_sample) >= -0.3)  # grows as the bend grows


def test_curve_arc_length_and_projection():
    curve = Curve(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 10.0], [10.0, 0.0, 10.0]]))
    assert curve.length == pytest.approx(20.0)
    np.testing.assert_allclose(curve.at([5.0, 15.0, 25.0, -3.0]),
                               [[0, 0, 5], [5, 0, 10], [15, 0, 10], [0, 0, -3]])  # fmt: skip
    assert curve.project([3.0, 1.0, 12.0]) == pytest.approx((13.0, np.hypot(1.0, 2.0)))
    assert curve.project([0.0, 0.0, -4.0]) == pytest.approx((-4.0, 0.0))


def test_among_obstacles_it_follows_a_free_goal_body(tmp_path):
    """Without a tube the leader's path is the body of a free goal configuration: spheres
    beside the straight entry, the goal up and to the side."""
    doc = {
        "name": "ftl-spheres",
        "robot": {"segment_lengths": [60.0, 60.0, 60.0], "disks_per_segment": 5,
                  "body_radius": 3.0, "cable_radius": 2.5, "insertion": [-180.0, 40.0]},
        "start": {"angles": [-180.0] + [0.0] * 6},
        "goal": {"position": [60.0, 20.0, 150.0]},
        "obstacles": [{"center": [30.0, 0.0, -60.0], "radius": 15.0},
                      {"center": [-40.0, 30.0, 60.0], "radius": 20.0}],
        "planner": {"name": "follow-the-leader"},
    }  # fmt: skip
    scenario = scenario_from_dict(doc)
    outcome = plan_scenario(scenario)
    assert outcome.reached, outcome.result.reason
    robot, scene = outcome.problem.robot, outcome.problem.scene
    assert audit.trajectory_clearance(robot, scene, outcome.trajectory) > 0
    assert path_deviation(robot, outcome.result.waypoints).mean < 0.02 * robot.total_length


def test_plan_json_reports_the_shape_deviation(suite, tmp_path):
    path = tmp_path / "sbend.toml"
    save_scenario(suite[2], path)
    result = invoke("plan", str(path), "--planner", "follow-the-leader", "--json")
    assert result.exit_code == 0
    record = json.loads(result.stdout)
    assert record["status"] == "reached"
    deviation = record["shape_deviation_mm"]
    assert 0 < deviation["mean"] <= deviation["max"] < 5.0
    assert len(record["waypoints"][0]) == suite[2].robot.dof


def test_follow_the_leader_needs_a_stage():
    result = invoke("plan", "paper-single", "--planner", "follow-the-leader", "--json")
    assert result.exit_code == 2
    assert "robot.insertion" in result.stderr and "Traceback" not in result.stderr
