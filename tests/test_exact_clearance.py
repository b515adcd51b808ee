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
