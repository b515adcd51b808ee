"""Obstacle motions (SPEC §12): validation, positions, scenario files."""

from __future__ import annotations

import numpy as np
import pytest

from contiplan.errors import InputError
from contiplan.io.scenario_files import load_scenario, scenario_from_dict, scenario_to_dict
from contiplan.scene.obstacle_motion import ConstantVelocity, Waypoints, motion_from_dict
from contiplan.scene.obstacles import Obstacle, Scene


def _scenario(motion: object) -> dict:
    data = scenario_to_dict(load_scenario("paper-single"))
    data["obstacles"] = [{"center": [150.0, -120.0, 420.0], "radius": 20.0, "motion": motion}]
    return data


@pytest.mark.parametrize(
    ("motion", "field", "problem"),
    [
        ({"velocity": [1.0, 2.0]}, "obstacles[0].motion.velocity", "3 numbers"),
        ({"velocity": [float("nan"), 0, 0]}, "obstacles[0].motion.velocity[0]", "finite"),
        ({"velocity": [True, 0, 0]}, "obstacles[0].motion.velocity[0]", "number"),
        ({"waypoints": []}, "obstacles[0].motion.waypoints", "at least one"),
        ({"waypoints": [[0, 150, -120]]}, "obstacles[0].motion.waypoints[0]", "4 numbers"),
        (
            {"waypoints": [[0, 150, -120, 420], [0, 1, 2, 3]]},
            "obstacles[0].motion.waypoints[1][0]",
            "times must increase",
        ),  # fmt: skip
        (
            {"waypoints": [[0, 150, -120, 420], [2, 1, 2, 3], [1, 0, 0, 0]]},
            "obstacles[0].motion.waypoints[2][0]",
            "times must increase",
        ),  # fmt: skip
        (
            {"waypoints": [[0, 150, -120, float("inf")]]},
            "obstacles[0].motion.waypoints[0][3]",
            "finite",
        ),  # fmt: skip
        ({"waypoints": [[1.0, 0, 0, 0]]}, "obstacles[0].motion.waypoints", "center"),
        ({"speed": 3}, "obstacles[0].motion.speed", "unknown field"),
        ({"velocity": [1, 2, 3], "waypoints": []}, "obstacles[0].motion", "exactly one"),
        ({}, "obstacles[0].motion", "exactly one"),
    ],
)
def test_a_bad_motion_names_its_field(motion, field, problem):
    with pytest.raises(InputError) as caught:
        scenario_from_dict(_scenario(motion))
    assert caught.value.field == field
    assert problem in caught.value.problem


def test_waypoints_are_linear_in_between_and_held_at_the_ends():
    rows = [[1.0, 0.0, 0.0, 0.0], [3.0, 20.0, -40.0, 0.0], [4.0, 20.0, -40.0, 10.0]]
    track = Waypoints(rows)
    center = (0.0, 0.0, 0.0)
    assert np.allclose(track.position(center, [-5.0, 1.0]), [[0, 0, 0], [0, 0, 0]])
    assert np.allclose(track.position(center, 2.0), [10.0, -20.0, 0.0])
    assert np.allclose(track.position(center, [4.0, 100.0]), [[20, -40, 10], [20, -40, 10]])
    assert track.max_speed == pytest.approx(max(np.hypot(20, 40) / 2, 10.0))


def test_a_constant_velocity_moves_on_a_line_both_ways():
    v = ConstantVelocity((3.0, -4.0, 0.0))
    c = (1.0, 2.0, 3.0)
    t = np.array([-1.0, 0.0, 2.5])
    assert np.allclose(v.position(c, t), np.asarray(c) + t[:, None] * [3.0, -4.0, 0.0])
    assert v.max_speed == pytest.approx(5.0)


def test_a_scene_stands_where_its_obstacles_are_at_a_time():
    moving = Obstacle((0.0, 0.0, 0.0), 5.0, ConstantVelocity((10.0, 0.0, 0.0)))
    still = Obstacle((1.0, 1.0, 1.0), 5.0)
    scene = Scene([moving, still])
    assert scene.moving and scene.max_speed == pytest.approx(10.0)
    assert np.allclose(scene.at(2.0).centers, [[20.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    assert not scene.at(2.0).moving


def test_motions_survive_a_round_trip_through_a_scenario_file(tmp_path):
    data = _scenario({"waypoints": [[0.0, 150, -120, 420], [2.0, 150, 0, 420]]})
    data["obstacles"].append({"center": [0, 0, 900.0], "radius": 5.0,
                              "motion": {"velocity": [0.0, 40.0, 0.0]}})  # fmt: skip
    scenario = scenario_from_dict(data)
    again = scenario_from_dict(scenario_to_dict(scenario))
    assert [o.motion for o in again.scene.obstacles] == [o.motion for o in scenario.scene.obstacles]
    assert scenario_to_dict(again)["obstacles"] == data["obstacles"]


def test_a_motion_table_must_be_a_table():
    with pytest.raises(InputError, match="must be a table"):
        motion_from_dict([1, 2, 3])
