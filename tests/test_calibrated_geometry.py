"""What a calibrated scenario holds: hole radius and turn per segment, slack per cable, the
base's pose in the tracker's frame; files without them read, write and run as before."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from contiplan import Robot, cable_length_changes, load_scenario
from contiplan.errors import InputError
from contiplan.io.scenario import Calibration
from contiplan.io.scenario_files import scenario_from_dict, scenario_to_dict
from contiplan.io.toml_writer import to_toml
from contiplan.robot.cables import cable_angles, cable_radii, straight_cable_lengths
from contiplan.robot.kinematics import disk_frames
from contiplan.sim.options import PhysicsOptions


def lengths_between_holes(robot: Robot, radii, turns, q: np.ndarray) -> np.ndarray:
    """Each cable's length from its holes, placed here by hand: radius r_i and angle
    psi + tau_i (the layout's, turned) in every disk frame it passes, base = disk 0."""
    frames = np.concatenate([np.eye(4)[None], disk_frames(robot, q)])
    k, per = robot.disks_per_segment, robot.cables_per_segment
    out = []
    for c in range(robot.n_cables):
        i = c // per
        psi = (
            (c % per) * math.pi / 2 + i * math.pi / (2 * robot.n_segments) + math.radians(turns[i])
        )
        local = np.array([radii[i] * math.cos(psi), radii[i] * math.sin(psi), 0.0, 1.0])
        holes = [(f @ local)[:3] for f in frames[: (i + 1) * k + 1]]
        out.append(sum(np.linalg.norm(b - a) for a, b in zip(holes, holes[1:], strict=False)))
    return np.array(out)


@given(st.data())
def test_changes_with_radii_and_turns_per_segment_equal_hole_to_hole_distances(data):
    n = data.draw(st.integers(1, 3))
    k = data.draw(st.integers(1, 6))
    lengths = tuple(data.draw(st.floats(50.0, 300.0)) for _ in range(n))
    radii = tuple(data.draw(st.floats(1.0, 25.0)) for _ in range(n))
    turns = tuple(data.draw(st.floats(-20.0, 20.0)) for _ in range(n))
    robot = Robot(lengths, k, 10.0, radii, hole_turn=turns)
    q = np.array(
        [
            data.draw(st.floats(-1.2, 1.2)) if j % 2 == 0 else data.draw(st.floats(-3.1, 3.1))
            for j in range(2 * n)
        ]
    )
    assume(np.all(np.abs(q[0::2]) * max(radii) < 0.99 * np.asarray(lengths)))
    measured = straight_cable_lengths(robot) - lengths_between_holes(robot, radii, turns, q)
    np.testing.assert_allclose(cable_length_changes(robot, q), measured, atol=1e-9)


def test_a_radius_for_every_segment_alike_is_the_one_radius():
    one = Robot((250.0, 250.0), 5, 30.0, 20.0)
    each = Robot((250.0, 250.0), 5, 30.0, (20.0, 20.0), hole_turn=(0.0, 0.0))
    q = np.random.default_rng(1).uniform(-1.0, 1.0, (50, 4))
    assert np.array_equal(cable_length_changes(one, q), cable_length_changes(each, q))
    assert np.array_equal(cable_angles(one), cable_angles(each))
    assert np.array_equal(cable_radii(each), np.full(8, 20.0))


def test_the_physics_models_tendons_follow_the_holes():
    pytest.importorskip("mujoco")
    from contiplan.sim.mjcf import mjcf
    from contiplan.sim.options import PhysicsOptions

    scene = load_scenario("paper-single").scene
    options = PhysicsOptions(timestep=1e-3)
    one = Robot((250.0, 250.0), 5, 30.0, 20.0)
    each = Robot((250.0, 250.0), 5, 30.0, (20.0, 20.0))
    assert mjcf(one, scene, options) == mjcf(each, scene, options)
    turned = Robot((250.0, 250.0), 5, 30.0, (20.0, 18.0), hole_turn=(3.0, -2.0))
    xml = mjcf(turned, scene, options)
    psi = math.pi / 2 + math.pi / 4 + math.radians(-2.0)  # segment 2, cable 2: turned -2 deg
    site = xml.split('<site name="cable2_2@0" pos="')[1].split('"')[0]
    np.testing.assert_allclose(
        [float(v) for v in site.split()],
        [0.018 * math.cos(psi), 0.018 * math.sin(psi), 0.0],
        atol=1e-15,
    )


def test_files_without_the_new_fields_write_as_before():
    for name in ("paper-single", "paper-double", "vessel"):
        data = scenario_to_dict(load_scenario(name))
        assert isinstance(data["robot"]["cable_radius"], float)
        assert "hole_turn" not in data["robot"] and "calibration" not in data
        assert "cable_slack" not in data.get("physics", {})


def test_calibrated_fields_read_and_write_back():
    data = scenario_to_dict(load_scenario("paper-single"))
    data["robot"] |= {"cable_radius": [19.5, 20.25], "hole_turn": [1.5, -3.0]}
    data["physics"] = {"cable_slack": [0.1, 0.0, -0.05, 0.2, 0.0, 0.3, 0.0, 0.01]}
    turn = Rotation.from_euler("XY", [0.7, -0.3], degrees=True)
    data["calibration"] = {
        "base_position": [12.0, -3.0, 40.0],
        "base_rotation": np.roll(turn.as_quat(), 1).tolist(),
        "level": True,
    }
    scenario = scenario_from_dict(data)
    again = scenario_from_dict(tomllib.loads(to_toml(scenario_to_dict(scenario))))
    assert scenario_to_dict(again) == scenario_to_dict(scenario)
    assert again.robot.cable_radius == (19.5, 20.25) and again.robot.hole_turn == (1.5, -3.0)
    assert again.calibration is not None and again.calibration.level
    options = PhysicsOptions.from_table(again.physics)
    np.testing.assert_array_equal(options.slack_of(8), data["physics"]["cable_slack"])
    # the base's point p is at R p + t in the tracker's frame
    p = np.array([[10.0, -20.0, 300.0]])
    expected = turn.apply(p) + [12.0, -3.0, 40.0]
    np.testing.assert_allclose(again.calibration.to_measuring(p), expected, atol=1e-12)


@pytest.mark.parametrize(
    ("table", "key", "value", "field"),
    [
        ("robot", "cable_radius", [20.0], "robot.cable_radius"),
        ("robot", "cable_radius", [20.0, -1.0], "robot.cable_radius[1]"),
        ("robot", "hole_turn", [1.0, 2.0, 3.0], "robot.hole_turn"),
        ("robot", "hole_turn", "3", "robot.hole_turn"),
        ("calibration", "base_rotation", [1.0, 0.1, 0.0, 0.0], "calibration.base_rotation"),
        ("calibration", "base_position", [1.0, 2.0], "calibration.base_position"),
        ("calibration", "level", 1, "calibration.level"),
    ],
)
def test_bad_calibrated_fields_name_the_field(table, key, value, field):
    data = scenario_to_dict(load_scenario("paper-single"))
    data.setdefault(table, {})[key] = value
    with pytest.raises(InputError) as caught:
        scenario_from_dict(data)
    assert str(caught.value).startswith(field)


def test_a_slack_list_for_another_robot_is_refused():
    pytest.importorskip("mujoco")
    from contiplan.sim.model import build_model

    data = scenario_to_dict(load_scenario("paper-single"))
    data["physics"] = {"cable_slack": [0.1, 0.2, 0.3]}
    scenario = scenario_from_dict(data)
    with pytest.raises(InputError, match="physics.cable_slack .*needs 8 values"):
        build_model(scenario, check_step=False)
    with pytest.raises(InputError, match=r"physics.cable_slack\[1\]"):
        PhysicsOptions(cable_slack=(0.1, math.nan))


def test_calibration_table_defaults():
    frame = Calibration()
    np.testing.assert_array_equal(frame.rotation, np.eye(3))
    assert frame.to_measuring([[1.0, 2.0, 3.0]]).tolist() == [[1.0, 2.0, 3.0]]
