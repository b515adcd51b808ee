"""The insertion stage (SPEC §14): s in front of the configuration, in every model."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from contiplan.errors import InputError
from contiplan.io.scenario_files import scenario_from_dict, scenario_to_dict
from contiplan.kernels.kernel import Kernel
from contiplan.planning import dense_check as audit
from contiplan.planning.ik import solve_ik
from contiplan.planning.potential import PotentialField
from contiplan.planning.problem import Problem, Status
from contiplan.planning.stage_limit import shaft_limit
from contiplan.robot.backbone import backbone_samples
from contiplan.robot.kinematics import Robot, disk_centers, motion_bound, tip
from contiplan.robot.shaft import segment_distance
from contiplan.scene.obstacle_motion import ConstantVelocity
from contiplan.scene.obstacles import Obstacle, Scene
from contiplan.scene.shapes import Tube
from tests.checks import insertion_demo

LENGTHS = (100.0, 80.0)


def staged(**kw) -> Robot:
    return Robot(LENGTHS, 5, 5.0, 4.0, insertion=(-50.0, 120.0), **kw)


def plain(**kw) -> Robot:
    return Robot(LENGTHS, 5, 5.0, 4.0, **kw)


angles = st.lists(st.floats(-1.5, 1.5), min_size=4, max_size=4)


@settings(max_examples=40, deadline=None)
@given(s=st.floats(-50.0, 120.0), q=angles)
def test_the_stage_lifts_the_whole_robot_by_s(s, q):
    """The body of (s, angles) is the stage-less body of the angles moved by s along z."""
    for model in ({}, {"model": "disk-chain", "disk_half_spacing": 10.0}):
        lengths = LENGTHS if not model else (100.0, 100.0)
        a = Robot(lengths, 5, 5.0, 4.0, insertion=(-50.0, 120.0), **model)
        b = Robot(lengths, 5, 5.0, 4.0, **model)
        lift = np.array([0.0, 0.0, s])
        full = np.array([s, *q])
        np.testing.assert_allclose(disk_centers(a, full), disk_centers(b, q) + lift, atol=1e-9)
        np.testing.assert_allclose(backbone_samples(a, full, 3),
                                   backbone_samples(b, q, 3) + lift, atol=1e-9)  # fmt: skip


@settings(max_examples=25, deadline=None)
@given(s=st.floats(-50.0, 120.0), q=angles)
def test_compiled_kernels_see_the_lifted_robot(s, q):
    """Clearance and potential with a stage equal those of the stage-less robot among
    obstacles moved down by s (the same relative geometry)."""
    centers = [(40.0, 10.0, 150.0), (-30.0, 0.0, 60.0)]
    down = [(x, y, z - s) for x, y, z in centers]
    goal = np.array([50.0, 0.0, 200.0])
    tube = np.array([[0.0, 0.0, -60.0], [0.0, 0.0, 100.0], [60.0, 0.0, 250.0]])
    for shapes, moved in (((), ()), ((Tube(tube, 40.0),), (Tube(tube - [0, 0, s], 40.0),))):
        a = Kernel.pack(staged(), Scene([Obstacle(c, 10.0) for c in centers], shapes),
                        PotentialField(d_0=60.0), goal, 0.0)  # fmt: skip
        b = Kernel.pack(plain(), Scene([Obstacle(c, 10.0) for c in down], moved),
                        PotentialField(d_0=60.0), goal - [0, 0, s], 0.0)  # fmt: skip
        ua, rho_a, ca = a.evaluate(np.array([s, *q]))
        ub, rho_b, cb = b.evaluate(np.array(q, dtype=float))
        assert ca == pytest.approx(cb, abs=1e-9)
        assert rho_a == pytest.approx(rho_b, abs=1e-9)
        assert ua == pytest.approx(ub, rel=1e-9) or (math.isinf(ua) and math.isinf(ub))


@settings(max_examples=40, deadline=None)
@given(a=angles, b=angles, sa=st.floats(-50.0, 120.0), sb=st.floats(-50.0, 120.0))
def test_motion_bound_holds_with_the_stage(a, b, sa, sb):
    """No body point moves farther than motion_bound along the straight joint motion."""
    robot = staged()
    qa, qb = np.array([sa, *a]), np.array([sb, *b])
    bound = motion_bound(robot, qa, qb)
    t = np.linspace(0.0, 1.0, 200)[:, None]
    points = backbone_samples(robot, qa + t * (qb - qa), 4)
    moved = np.linalg.norm(points - points[0], axis=-1).max()
    assert moved <= bound + 1e-9
    assert bound >= abs(sb - sa)


def test_the_configuration_has_s_first_and_limits_include_the_stage():
    robot = staged()
    assert robot.stage == 1 and robot.dof == 5
    assert robot.lower[0] == -50.0 and robot.upper[0] == 120.0
    assert plain().dof == 4 and plain().stage == 0
    with pytest.raises(InputError, match="insertion s, then 2 per segment"):
        robot.check_configuration([0.0] * 4)


@pytest.mark.parametrize(
    "value, problem",
    [([1.0], "needs 2 values"), ([5.0, 5.0], "min < max"), ("far", "must be [min, max]"),
     ([0.0, math.inf], "must be finite")],
)  # fmt: skip
def test_bad_insertion_names_the_field(value, problem):
    with pytest.raises(InputError) as caught:
        Robot(LENGTHS, 5, 5.0, 4.0, insertion=value)
    assert caught.value.field.startswith("insertion") and problem in str(caught.value)


def test_the_shaft_caps_the_insertion_where_the_axis_meets_an_obstacle():
    """A sphere on the z axis at z = 0 (D 10, d 5): the shaft, from z = -50, is free up to
    z = -15 (less a sampling step). Above that the stage pushes the shaft through it: the
    planner's limits refuse it, and the audit, sampling the shaft, sees the collision that
    the segments (far above the sphere) do not have."""
    robot = staged()
    scene = Scene([Obstacle((0.0, 0.0, 0.0), 10.0)])
    limit = shaft_limit(robot, scene)
    assert -15.5 <= limit <= -15.0
    straight = [0.0, 0.0, 0.0, 0.0]
    problem = Problem(robot, scene, PotentialField(), [-50.0, *straight], [0, 0, 1.0])
    assert problem.upper[0] == limit
    high = [60.0, *straight]  # segments from z = 60 up: 45 mm clear of the sphere
    # the body's clearance counts the shaft, which runs through the sphere's centre (the
    # segments themselves clear it by 45 mm)
    assert problem.clearance(high) == pytest.approx(-15.0, abs=1e-3)
    assert problem.kernel.clearance(np.asarray(high)) == pytest.approx(45.0, abs=1e-3)
    assert not problem.is_free(high)
    assert audit.sampled_clearance(robot, scene, [high])[0] < -10.0
    start = Problem(robot, scene, PotentialField(), high, [0, 0, 200.0])
    status, why = start.check()
    assert status is Status.INVALID_START and "shaft" in why


def test_ik_uses_the_stage_to_reach_beyond_the_segments():
    robot = staged()
    goal = np.array([30.0, 0.0, 250.0])  # 250 mm up: out of reach without the stage
    problem = Problem(robot, Scene(), PotentialField(), np.zeros(5), goal, 0.5)
    found = solve_ik(problem, np.random.default_rng(0))
    assert found.success
    assert np.linalg.norm(tip(robot, found.q) - goal) < 0.05
    assert robot.lower[0] <= found.q[0] <= robot.upper[0]
    far = Problem(robot, Scene(), PotentialField(), np.zeros(5), [0, 0, 400.0], 0.5)
    assert far.check()[0] is Status.INVALID_GOAL
    assert "nearest base (0, 0, 120)" in far.check()[1]


def test_scenarios_read_and_write_the_stage():
    doc = {
        "name": "staged",
        "robot": {"segment_lengths": list(LENGTHS), "disks_per_segment": 5,
                  "body_radius": 5.0, "cable_radius": 4.0, "insertion": [-50.0, 120.0]},
        "start": {"angles": [-50.0, 0.0, 0.0, 0.0, 0.0]},
        "goal": {"position": [0.0, 0.0, 130.0]},
    }  # fmt: skip
    scenario = scenario_from_dict(doc)
    assert scenario.robot.insertion == (-50.0, 120.0)
    again = scenario_from_dict(scenario_to_dict(scenario))
    assert again.robot == scenario.robot
    doc["start"] = {"angles": [200.0, 0.0, 0.0, 0.0, 0.0]}
    with pytest.raises(InputError) as caught:
        scenario_from_dict(doc)
    assert caught.value.field == "start.angles[0]"


@pytest.fixture
def demo(tmp_path):
    path = tmp_path / "insertion-demo.toml"
    path.write_text(insertion_demo())
    return path


@pytest.mark.parametrize("planner", ["bas-apf", "rrt-connect", "ompl-rrtconnect"])
def test_planners_use_the_stage_and_the_audit_agrees(demo, planner):
    """The goal is 300 mm up, beyond the segments' 200 mm: only the stage gets there."""
    from contiplan.pipeline import plan_scenario

    if planner.startswith("ompl-"):
        pytest.importorskip("ompl")
    from contiplan.io.scenario_files import load_scenario

    outcome = plan_scenario(load_scenario(demo), planner)
    assert outcome.reached, outcome.result.reason
    robot, scene = outcome.problem.robot, outcome.problem.scene
    assert outcome.result.waypoints[-1, 0] > 50.0
    assert audit.trajectory_clearance(robot, scene, outcome.trajectory) > 0
    assert audit.path_clearance(robot, scene, outcome.result.waypoints) > 0


def test_the_report_csv_has_the_stage_column(demo, tmp_path):
    import csv

    from contiplan.io.records import plan_record
    from contiplan.io.scenario_files import load_scenario
    from contiplan.pipeline import plan_scenario
    from contiplan.viz.report import write_trajectory_csv

    scenario = load_scenario(demo)
    record = plan_record(plan_scenario(scenario))
    path = tmp_path / "trajectory.csv"
    write_trajectory_csv(path, scenario, record["trajectory"])
    rows = list(csv.reader(path.open()))
    assert rows[0][:3] == ["t_s", "insertion_mm", "beta_1_rad"]
    assert all(len(row) == len(rows[0]) for row in rows)
    s = [float(row[1]) for row in rows[1:]]
    assert s[0] == 0.0 and s[-1] == pytest.approx(record["waypoints"][-1][0], abs=1e-9)


def test_show_and_fk_name_the_stage(demo):
    from tests.test_cli import invoke

    shown = invoke("show", str(demo))
    assert shown.exit_code == 0 and "insertion s in [0, 150] mm" in shown.stdout
    fk = invoke("fk", str(demo), "--angles", "40,0,0,0,0")
    assert fk.exit_code == 0 and "insertion s = 40.000000 mm" in fk.stdout
    as_json = json.loads(invoke("fk", str(demo), "--angles", "40,0,0,0,0", "--json").stdout)
    assert as_json["tip"] == pytest.approx([0.0, 0.0, 240.0])
    bad = invoke("fk", str(demo), "--angles", "0,0,0,0")
    assert bad.exit_code == 2 and "insertion s, then 2 per segment" in bad.stderr


MOVING = """
[[obstacles]]
center = [120.0, -150.0, 280.0]
radius = 15.0
motion = { velocity = [0.0, 40.0, 0.0] }
"""


def test_a_stage_among_moving_obstacles_reaches_and_the_audit_agrees(tmp_path):
    """The closed loop with a stage: the goal needs it, a sphere crosses near the goal; the
    executed motion, shaft included, re-checked against the true motion."""
    from contiplan.dynamic.closed_loop import run_dynamic
    from contiplan.io.scenario_files import load_scenario

    path = tmp_path / "staged-dynamic.toml"
    path.write_text(insertion_demo() + MOVING)
    scenario = load_scenario(path)
    result = run_dynamic(scenario, seed=0)
    assert result.status == "reached", result.reason
    t, q = result.times, result.angles
    assert q[:, 0].max() > 100.0  # the stage did the reaching
    assert audit.timed_clearance(scenario.robot, scenario.scene, t, q) > 0


def test_the_shaft_is_certified_against_moving_obstacles():
    """A sphere predicted to cross the stage's axis at z = 40 (radius 10, d 5): a window
    reaching s = 100 puts the shaft in its way, one that stays below s = 20 does not; the
    audit sees the collision of the first at the crossing."""
    from contiplan.dynamic.replanner import Replanner
    from contiplan.dynamic.timed_path import TimedPath

    robot = staged()
    sphere = Obstacle((-30.0, 0.0, 40.0), 10.0, ConstantVelocity((30.0, 0.0, 0.0)))
    scene = Scene([sphere])
    loop = Replanner(robot, scene, PotentialField(), [0.0, 0.0, 300.0], 0.5)
    centers, seen, velocities = np.array([[-30.0, 0, 40.0]]), np.zeros(1), np.array([[30.0, 0, 0]])
    low, high = [20.0, 1.5, 0.0, 0.0, 0.0], [100.0, 1.5, 0.0, 0.0, 0.0]
    assert loop._shaft_clear(TimedPath.hold(np.array(low), 0.0, 2.0), centers, seen,
                             velocities, 0.0)  # fmt: skip
    assert not loop._shaft_clear(TimedPath.hold(np.array(high), 0.0, 2.0), centers, seen,
                                 velocities, 0.0)  # fmt: skip
    times = np.array([0.0, 2.0])
    assert audit.timed_clearance(robot, scene, times, np.array([high, high])) < -10.0


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-50.0, 50.0), min_size=12, max_size=12))
def test_segment_distance_is_the_closest_approach(values):
    p0, p1, q0, q1 = (np.array(values[i : i + 3]) for i in range(0, 12, 3))
    u = np.linspace(0.0, 1.0, 201)
    a = p0 + u[:, None] * (p1 - p0)
    b = q0 + u[:, None] * (q1 - q0)
    brute = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1).min()
    found = segment_distance(p0, p1, q0, q1)
    step = max(np.linalg.norm(p1 - p0), np.linalg.norm(q1 - q0)) / 200
    assert found <= brute + 1e-9 and found >= brute - step
