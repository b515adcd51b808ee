"""The exact clearance of one configuration: the true distance of the body to every shape."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from contiplan.robot.backbone import backbone_samples
from contiplan.robot.kinematics import Robot
from contiplan.scene.body_clearance import TOLERANCE, body_clearance
from contiplan.scene.meshes import Mesh
from contiplan.scene.obstacles import Obstacle, Scene
from contiplan.scene.point_clouds import PointCloud
from contiplan.scene.shapes import Box, Capsule, Tube
from tests.conftest import configurations, robots

#: A straight two-segment robot along z, body radius 10 mm.
STRAIGHT = Robot((120.0, 120.0), 5, 10.0, 5.0)
Q0 = np.zeros(4)
GAPS = (0.2, 0.5, 1.0, 2.0, 3.0, 5.0)


def _box_mesh(center, half) -> Mesh:
    """A closed box mesh (12 triangles) of half extents ``half`` around ``center``."""
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    vertices = np.asarray(center) + signs * np.asarray(half)
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    faces = [f for a, b, c, d in quads for f in ((a, b, c), (a, c, d))]
    return Mesh(vertices, np.array(faces))


def _walls(gap: float) -> dict:
    """Each shape with its surface ``gap`` [mm] from the straight robot's body (its axis is
    the z axis from 0 to 240 mm, its radius 10 mm)."""
    near = 10.0 + gap
    turn = 0.4  # a box turned about z keeps a face parallel to the body
    normal = np.array([math.cos(turn), math.sin(turn), 0.0])
    ys, zs = np.meshgrid(np.arange(-60.0, 60.1, 0.5), np.arange(-40.0, 280.1, 0.5))
    plane = np.stack([np.full(ys.size, near + 1.0), ys.ravel(), zs.ravel()], axis=1)
    return {
        "capsule": (Capsule((near + 4.0, -50.0, 40.0), (near + 4.0, 50.0, 200.0), 4.0), 0.01),
        "box": (Box((near + 5.0, 0.0, 120.0), (5.0, 100.0, 200.0)), 0.01),
        "box rotated": (
            Box(
                tuple(normal * (near + 5.0) + [0.0, 0.0, 120.0]),
                (5.0, 100.0, 200.0),
                (math.cos(turn / 2), 0.0, 0.0, math.sin(turn / 2)),
            ),
            0.01,
        ),  # fmt: skip
        "tube": (Tube(np.array([[0.0, 0.0, -50.0], [0.0, 0.0, 400.0]]), near), 0.01),
        "mesh of a box": (_box_mesh((near + 5.0, 0.0, 120.0), (5.0, 100.0, 200.0)), 0.05),
        "cloud of a plane": (PointCloud(plane, 1.0), 0.05),
    }


@pytest.mark.parametrize("shape", list(_walls(1.0)))
@pytest.mark.parametrize("gap", GAPS)
def test_a_wall_beside_a_straight_body_is_reported_at_its_true_distance(shape, gap):
    wall, tolerance = _walls(gap)[shape]
    clearance = Scene([], [wall]).clearance(STRAIGHT, Q0)
    assert abs(clearance - gap) <= tolerance
    assert clearance > 0


@st.composite
def primitive_scenes(draw) -> Scene:
    """Spheres, capsules and boxes within reach of the random robots."""
    coordinate = st.floats(-250.0, 250.0)
    point = st.tuples(coordinate, coordinate, st.floats(-50.0, 500.0))
    shapes: list = []
    for _ in range(draw(st.integers(1, 3))):
        if draw(st.booleans()):
            shapes.append(Capsule(draw(point), draw(point), draw(st.floats(1.0, 30.0))))
        else:
            half = tuple(draw(st.floats(0.5, 60.0)) for _ in range(3))
            axis = np.array([draw(st.floats(-1.0, 1.0)) for _ in range(3)]) + [0.0, 0.0, 1e-3]
            angle = draw(st.floats(0.0, math.pi))
            unit = axis / np.linalg.norm(axis)
            shapes.append(Box(draw(point), half, (math.cos(angle / 2), *(math.sin(angle / 2)
                                                                          * unit))))  # fmt: skip
    spheres = [Obstacle(draw(point), draw(st.floats(1.0, 30.0)))
               for _ in range(draw(st.integers(0, 2)))]  # fmt: skip
    return Scene(spheres, shapes)


def _dense(robot: Robot, scene: Scene, q: np.ndarray, per_piece: int) -> tuple[float, float]:
    """(the lowest clearance over dense backbone samples, the most the true minimum can be
    below it: half the largest spacing between neighbouring samples)."""
    points = backbone_samples(robot, q, per_piece)
    values = [shape.signed_distance(points) for shape in scene.shapes]
    if scene.obstacles:
        values.append((np.linalg.norm(points[:, None] - scene.centers, axis=2)
                       - scene.radii).min(axis=1))  # fmt: skip
    spacing = np.linalg.norm(np.diff(points, axis=0), axis=1).max()
    return float(np.min(values)) - robot.body_radius, 0.5 * spacing


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_the_exact_clearance_agrees_with_a_dense_independent_computation(data):
    robot = data.draw(robots(max_segments=3, chain=False, collision="body"))
    scene = data.draw(primitive_scenes())
    q = data.draw(configurations(robot))
    reported = body_clearance(robot, scene, q)
    dense, spacing = _dense(robot, scene, q, 400)
    assert dense >= reported - TOLERANCE - 1e-9  # the true minimum is at most the samples'
    assert dense <= reported + spacing + 1e-9  # and the samples come within their spacing of it


@settings(max_examples=40, deadline=None)
@given(st.data())
def test_the_disk_chain_and_the_disks_model_are_exact_too(data):
    robot = data.draw(robots(max_segments=3, chain=True))
    scene = data.draw(primitive_scenes())
    q = data.draw(configurations(robot))
    reported = body_clearance(robot, scene, q)
    if robot.collision == "disks":
        centers = backbone_samples(robot, q, 1)[1:]
        values = [s.signed_distance(centers).min() for s in scene.shapes]
        if scene.obstacles:
            values.append((np.linalg.norm(centers[:, None] - scene.centers, axis=2)
                           - scene.radii).min())  # fmt: skip
        assert reported == pytest.approx(min(values) - robot.body_radius, abs=1e-9)
        return
    dense, spacing = _dense(robot, scene, q, 400)
    assert dense >= reported - TOLERANCE - 1e-9
    assert dense <= reported + spacing + 1e-9


def _problem(robot: Robot, scene: Scene, margin: float = 0.0):
    from contiplan.planning.potential import PotentialField
    from contiplan.planning.problem import Problem

    return Problem(robot, scene, PotentialField(), np.zeros(robot.dof), np.zeros(3),
                   margin=margin)  # fmt: skip


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_the_compiled_clearance_is_the_exact_one_less_its_tolerance(data):
    """The planners' compiled clearance of one configuration, every shape gap refined,
    agrees with the numpy one, which agrees with dense sampling (test above)."""
    robot = data.draw(robots(max_segments=3, collision="body"))
    scene = data.draw(primitive_scenes())
    q = data.draw(configurations(robot))
    compiled = _problem(robot, scene).kernel.clearance(q)
    exact = body_clearance(robot, scene, q)
    assert exact - 3 * TOLERANCE - 1e-9 <= compiled <= exact + 1e-9


def _wall(gap: float) -> Box:
    """A wall parallel to the y-z plane, ``gap`` [mm] beyond x = 10 (the body's radius)."""
    return Box((10.0 + gap + 5.0, 0.0, 100.0), (5.0, 400.0, 400.0))


BENDING = Robot((200.0,), 5, 10.0, 5.0)


@pytest.mark.parametrize("gap", [0.2, 0.5, 2.0])
def test_a_motion_along_a_wall_at_its_true_clearance_is_certified(gap):
    """The segment bends in the y-z plane, its body always ``gap`` from the wall: the cheap
    bound is inconclusive all along, and the refined check proves the motion free."""
    for obstacle in (_wall(gap), Capsule((10.0 + gap + 3.0, -300.0, 50.0),
                                         (10.0 + gap + 3.0, 300.0, 50.0), 3.0)):  # fmt: skip
        problem = _problem(BENDING, Scene([], [obstacle]))
        start, end = np.array([0.0, math.pi / 2]), np.array([1.2, math.pi / 2])
        assert problem.motion_is_free(start, end)
        assert abs(problem.motion_clearance(start, end) - gap) <= 0.01
        assert problem.path_is_free(np.stack([start, end]))


def test_a_motion_that_touches_by_a_twentieth_of_a_millimetre_is_refused():
    problem = _problem(BENDING, Scene([], [_wall(1.0)]))
    # bending towards the wall: the tip's side reaches 1.05 mm further than at the start
    ends = []
    for beta in np.linspace(0.0, 0.3, 3001):
        ends.append(body_clearance(BENDING, Scene([], [_wall(1.0)]), np.array([beta, 0.0])))
    touching = float(np.linspace(0.0, 0.3, 3001)[int(np.argmax(np.array(ends) <= -0.05))])
    assert body_clearance(BENDING, Scene([], [_wall(1.0)]), np.array([touching, 0.0])) <= -0.05
    assert not problem.motion_is_free(np.zeros(2), np.array([touching, 0.0]))
    assert problem.motion_is_free(np.zeros(2), np.array([0.5 * touching, 0.0])) == (
        body_clearance(BENDING, Scene([], [_wall(1.0)]), np.array([0.5 * touching, 0.0])) > 0.05
    )


def test_fk_reports_the_true_clearance_of_a_robot_beside_a_wall(tmp_path):
    import json
    import subprocess
    import sys

    from contiplan.io.scenario_files import load_scenario, scenario_to_dict

    data = scenario_to_dict(load_scenario("paper-single"))
    data.pop("tracking", None)
    data["robot"].update(segment_lengths=[120.0, 120.0], body_radius=10.0, cable_radius=5.0)
    data["goal"] = {"position": [0.0, 0.0, 240.0]}
    for gap, wall in ((0.5, _wall(0.5)), (1.0, _box_mesh((16.0, 0.0, 100.0), (5.0, 300.0, 300.0)))):
        data["obstacles"] = [wall.to_dict()] if isinstance(wall, Box) else []
        path = tmp_path / "wall.json"
        if not isinstance(wall, Box):
            from contiplan.scene.shape_files import save_mesh

            save_mesh(wall, tmp_path / "wall.stl")
            data["obstacles"] = [{"shape": "mesh", "file": str(tmp_path / "wall.stl")}]
        path.write_text(json.dumps(data))
        command = [sys.executable, "-m", "contiplan", "fk", str(path), "--angles", "0,0,0,0"]
        done = subprocess.run([*command, "--json"], capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        out = json.loads(done.stdout)
        assert abs(out["clearance_mm"] - gap) <= (0.01 if isinstance(wall, Box) else 0.05)
        assert out["free"] is True
