"""Cable layouts other than the paper's four (SPEC §14 `cable_angles`, §3 hole by hole)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import assume, given
from hypothesis import strategies as st

from contiplan import Robot, cable_length_changes, hole_positions, load_scenario
from contiplan.cli import main
from contiplan.errors import InputError
from contiplan.io.scenario_files import scenario_from_dict, scenario_to_dict
from contiplan.robot.cables import cable_angles, straight_cable_lengths
from contiplan.robot.kinematics import disk_frames
from tests.conftest import configurations

LAYOUTS = {3: (0.0, 120.0, 240.0), 4: (0.0, 90.0, 180.0, 270.0), 6: (10, 70, 130, 190, 250, 310)}


def lengths_between_holes(robot: Robot, q: np.ndarray) -> np.ndarray:
    """Each cable's length, independently of contiplan.robot.cables: the straight distances between
    its holes (radius r, angle psi in the disk frames of §2) on consecutive disks, base = 0."""
    frames = disk_frames(robot, q)  # (N*k, 4, 4)
    frames = np.concatenate([np.eye(4)[None], frames])
    n, k = robot.cables_per_segment, robot.disks_per_segment
    first = np.radians(np.asarray(robot.cable_angles or LAYOUTS[4], dtype=float))
    out = []
    for i in range(robot.n_segments):
        for m in range(n):
            psi = first[m] + i * 2 * np.pi / (n * robot.n_segments)
            local = np.array([robot.cable_radius * np.cos(psi), robot.cable_radius * np.sin(psi),
                              0.0, 1.0])  # fmt: skip
            holes = [(f @ local)[:3] for f in frames[: (i + 1) * k + 1]]
            out.append(sum(np.linalg.norm(b - a) for a, b in zip(holes, holes[1:], strict=False)))
    return np.array(out)


@st.composite
def layout_robots(draw) -> Robot:
    n = draw(st.sampled_from(sorted(LAYOUTS)))
    segments = draw(st.integers(1, 3))
    k = draw(st.integers(1, 6))
    lengths = tuple(draw(st.floats(20.0, 400.0)) for _ in range(segments))
    r = draw(st.floats(0.0, 30.0))
    if draw(st.booleans()):
        half = draw(st.floats(2.0, 40.0))
        return Robot((2 * k * half,) * segments, k, 5.0, r, model="disk-chain",
                     disk_half_spacing=half, cable_angles=LAYOUTS[n])  # fmt: skip
    return Robot(lengths, k, 5.0, r, cable_angles=LAYOUTS[n])


@given(st.data())
def test_changes_equal_hole_to_hole_distances(data):
    robot = data.draw(layout_robots())
    q = data.draw(configurations(robot))
    assume(np.all(np.abs(q[0::2]) * robot.cable_radius < 0.99 * robot.arc_lengths(q)))
    measured = lengths_between_holes(robot, q)
    spec = straight_cable_lengths(robot) - cable_length_changes(robot, q)
    assert spec.shape == (robot.cables_per_segment * robot.n_segments,)
    np.testing.assert_allclose(spec, measured, rtol=1e-9, atol=1e-9)
    holes = hole_positions(robot, q)
    assert holes.shape == (robot.n_disks + 1, robot.n_cables, 3)


@pytest.mark.parametrize("n", sorted(LAYOUTS))
@pytest.mark.parametrize("segments", [1, 2, 3])
def test_segment_holes_turn_by_a_share_of_the_circle(n, segments):
    robot = Robot((100.0,) * segments, 4, 5.0, 8.0, cable_angles=LAYOUTS[n])
    psi = np.degrees(cable_angles(robot)).reshape(segments, n)
    for i in range(segments):
        turned = np.asarray(LAYOUTS[n], dtype=float) + i * 360.0 / (n * segments)
        np.testing.assert_allclose(psi[i], turned, atol=1e-9)


def test_default_layout_is_the_papers_four():
    robot = Robot((100.0, 100.0), 4, 5.0, 8.0)
    assert robot.cable_angles is None and robot.n_cables == 8
    np.testing.assert_array_equal(cable_angles(robot), cable_angles(2))
    explicit = Robot((100.0, 100.0), 4, 5.0, 8.0, cable_angles=LAYOUTS[4])
    np.testing.assert_allclose(cable_angles(explicit), cable_angles(2), atol=1e-15)


def test_angles_are_stored_modulo_360_and_round_trip():
    robot = Robot((100.0,), 4, 5.0, 8.0, cable_angles=(-120, 0, 480))
    assert robot.cable_angles == (240.0, 0.0, 120.0)
    doc = scenario_to_dict(load_scenario("paper-single"))
    doc["robot"]["cable_angles"] = [0, 120, 240]
    scenario = scenario_from_dict(doc)
    assert scenario.robot.n_cables == 6
    assert scenario_from_dict(scenario_to_dict(scenario)) == scenario
    assert "cable_angles" not in scenario_to_dict(load_scenario("paper-single"))["robot"]


@pytest.mark.parametrize(
    ("value", "field"),
    [
        ([], "robot.cable_angles"),
        ([0.0, float("nan"), 90.0], "robot.cable_angles[1]"),
        ([0, 120, 360], "robot.cable_angles[2]"),
        ([10, -350], "robot.cable_angles[1]"),
        (90, "robot.cable_angles"),
        ("0,120,240", "robot.cable_angles"),
    ],
)
def test_bad_cable_angles_name_the_field(value, field, tmp_path):
    doc = scenario_to_dict(load_scenario("paper-single"))
    doc["robot"]["cable_angles"] = value
    with pytest.raises(InputError) as info:
        scenario_from_dict(doc)
    assert str(info.value).startswith(field)
    if value == value and isinstance(value, list) and all(v == v for v in value):
        path = tmp_path / "bad.json"
        path.write_text(json.dumps(doc))
        result = CliRunner().invoke(main, ["show", str(path)])
        assert result.exit_code == 2 and field in result.output


def three_cable_document() -> dict:
    doc = scenario_to_dict(load_scenario("paper-single"))
    doc["robot"]["cable_angles"] = [0, 120, 240]
    return doc


def test_fk_json_has_three_cables_per_segment(tmp_path):
    path = tmp_path / "three.json"
    path.write_text(json.dumps(three_cable_document()))
    result = CliRunner().invoke(main, ["fk", str(path), "--angles", "0.4,0,0.6,0", "--json"])
    assert result.exit_code == 0, result.output
    changes = json.loads(result.stdout)["cable_length_changes"]
    robot = scenario_from_dict(three_cable_document()).robot
    np.testing.assert_allclose(changes, cable_length_changes(robot, [0.4, 0, 0.6, 0]))
    assert len(changes) == 6


def test_export_of_a_three_cable_plan(plan_path, tmp_path):
    record = json.loads(plan_path.read_text())
    record["scenario"] = three_cable_document()
    path = tmp_path / "plan3.json"
    path.write_text(json.dumps(record))
    csv = CliRunner().invoke(main, ["export", str(path), "--format", "csv"])
    assert csv.exit_code == 0, csv.output
    names = csv.stdout.splitlines()[1].split(",")
    dl = [c for c in names if c.startswith("dl_")]
    assert dl == [f"dl_{i}_{m}_mm" for i in (1, 2) for m in (1, 2, 3)]
    out = CliRunner().invoke(main, ["export", str(path), "--format", "json"])
    doc = json.loads(out.stdout)
    assert np.shape(doc["cable_length_changes"])[1] == 6
    assert [(c["segment"], c["cable"]) for c in doc["cables"]] == [
        (i, m) for i in (1, 2) for m in (1, 2, 3)
    ]
    np.testing.assert_allclose(
        [c["psi_rad"] for c in doc["cables"]], np.radians([0, 120, 240, 60, 180, 300])
    )


def test_mujoco_model_of_a_three_cable_robot_has_3n_tendons():
    pytest.importorskip("mujoco")
    from contiplan.sim.model import build_model, spec_cable_lengths
    from contiplan.sim.options import PhysicsOptions

    scenario = scenario_from_dict(three_cable_document())
    q = (0.4, 0.3, 0.6, -1.0)
    # a fixed-arc chain is exact at its reference pose (see tests/test_sim.py)
    model = build_model(scenario, PhysicsOptions(reference_angles=q), check_step=False)
    assert model.model.ntendon == 6 and len(model.tendons) == 6
    lengths = model.cable_lengths(model.data_at(np.array(q)))
    np.testing.assert_allclose(lengths, spec_cable_lengths(scenario.robot, q), atol=1e-6)


def test_the_greeting_says_the_cables_per_segment_only_when_not_four():
    from contiplan.control.stream.protocol import greeting

    assert "PER_SEGMENT" not in greeting(8, 100.0, 10)
    assert greeting(6, 100.0, 10, per_segment=3).endswith(" PER_SEGMENT 3")
