"""Obstacle shapes in the physics model (contiplan.sim.obstacles, SPEC §13).

The compiled MuJoCo model is read back (geom types, sizes, poses, mesh vertices) and
compared with the shapes; a body pushed through a box touches it in simulation, one clear
of every shape touches nothing; a point cloud's covering holds every ball.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from contiplan import Obstacle, Robot, cable_length_changes
from contiplan.io.scenario_files import scenario_from_dict
from contiplan.planning.problem import Problem
from contiplan.scene.examples import vessel_mesh
from contiplan.scene.meshes import Mesh
from contiplan.scene.obstacles import Scene
from contiplan.scene.point_clouds import PointCloud
from contiplan.scene.shapes import Box, Capsule
from contiplan.sim import obstacles as sim_obstacles
from contiplan.sim.obstacles import SHELL_MM, ApproximationWarning, covering_spheres

mujoco = pytest.importorskip("mujoco")

from contiplan.sim.mjcf import obstacles  # noqa: E402
from contiplan.sim.model import build_model  # noqa: E402
from contiplan.sim.options import PhysicsOptions  # noqa: E402
from contiplan.sim.run import CableCommands, simulate  # noqa: E402

M = 1e-3
#: MuJoCo keeps mesh vertices in float32: a few nanometres at the scene's distances [mm].
FLOAT32_MM = 2e-5
ROBOT = Robot((120.0,), 3, 12.0, 12.0, model="disk-chain", disk_half_spacing=20.0)
SPHERE = Obstacle((0.0, 60.0, 60.0), 8.0)
# a box tilted 30 degrees about y beside the robot, which [0.6, 0] bends into
BOX = Box((40.0, 0.0, 95.0), (8.0, 20.0, 15.0), (0.9659258, 0.0, 0.258819, 0.0))
CAPSULE = Capsule((-60.0, -40.0, 60.0), (-60.0, 40.0, 60.0), 5.0)
OCTAHEDRON = Mesh(
    np.array([[10, 0, 0], [-10, 0, 0], [0, 10, 0], [0, -10, 0], [0, 0, 10], [0, 0, -10]],
             dtype=float) + [0.0, -50.0, 100.0],
    np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4],
              [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]]),
)  # fmt: skip
VESSEL = vessel_mesh(around=8, along=4)  # non-convex, far above the robot
HIT, CLEAR = np.array([0.6, 0.0]), np.array([0.6, np.pi])


def scenario_with(shapes, spheres=(SPHERE,), robot=ROBOT):
    doc = {
        "name": "sim-shapes",
        "robot": {"segment_lengths": list(robot.segment_lengths),
                  "disks_per_segment": robot.disks_per_segment,
                  "body_radius": robot.body_radius, "cable_radius": robot.cable_radius,
                  "model": robot.model, "disk_half_spacing": robot.disk_half_spacing,
                  "self_collision": robot.self_collision},
        "start": {"angles": [0.0] * robot.dof},
        "goal": {"position": [0.0, 0.0, robot.total_length]},
        "obstacles": [{"center": list(o.center), "radius": o.radius} for o in spheres],
    }  # fmt: skip
    scenario = scenario_from_dict(doc)
    return dataclasses.replace(scenario, scene=Scene(spheres, shapes))


@pytest.fixture(scope="module")
def model():
    return build_model(scenario_with((BOX, CAPSULE, OCTAHEDRON, VESSEL)), check_step=False)


def geoms_of(model, index):
    return np.flatnonzero(model.geom_obstacle == index)


def world_vertices(m, g):
    """The vertices [mm] of mesh geom g, placed in the world as MuJoCo places them."""
    mesh = m.geom_dataid[g]
    start, count = m.mesh_vertadr[mesh], m.mesh_vertnum[mesh]
    local = np.asarray(m.mesh_vert[start : start + count], dtype=float)
    rotation = np.empty(9)
    mujoco.mju_quat2Mat(rotation, m.geom_quat[g])
    return (local @ rotation.reshape(3, 3).T + m.geom_pos[g]) / M


def rotation_of(quat):
    out = np.empty(9)
    mujoco.mju_quat2Mat(out, np.asarray(quat, dtype=float))
    return out.reshape(3, 3)


def test_the_model_holds_every_shape_as_geoms_of_its_size_and_pose(model):
    m, t = model.model, mujoco.mjtGeom
    order = obstacles(model.scene)
    assert order == (SPHERE, BOX, CAPSULE, OCTAHEDRON, VESSEL)
    counts = [len(geoms_of(model, i)) for i in range(len(order))]
    faces = len(VESSEL.faces)
    assert counts == [1, 1, 1, 1, faces]
    assert len(model.obstacle_geoms) == sum(counts)

    (sphere,) = geoms_of(model, 0)
    assert m.geom_type[sphere] == t.mjGEOM_SPHERE
    np.testing.assert_allclose(m.geom_pos[sphere], np.multiply(SPHERE.center, M))

    (box,) = geoms_of(model, 1)
    assert m.geom_type[box] == t.mjGEOM_BOX
    np.testing.assert_allclose(m.geom_size[box], np.multiply(BOX.half_extents, M), rtol=1e-12)
    np.testing.assert_allclose(m.geom_pos[box], np.multiply(BOX.center, M), atol=1e-15)
    np.testing.assert_allclose(rotation_of(m.geom_quat[box]), BOX.matrix, atol=1e-6)

    (capsule,) = geoms_of(model, 2)
    assert m.geom_type[capsule] == t.mjGEOM_CAPSULE
    a, b = np.array(CAPSULE.a), np.array(CAPSULE.b)
    half = np.linalg.norm(b - a) / 2
    np.testing.assert_allclose(m.geom_size[capsule][:2], [CAPSULE.radius * M, half * M])
    np.testing.assert_allclose(m.geom_pos[capsule], (a + b) / 2 * M, atol=1e-15)
    axis = rotation_of(m.geom_quat[capsule])[:, 2]  # a capsule lies along its z axis
    assert abs(axis @ (b - a) / np.linalg.norm(b - a)) == pytest.approx(1.0, abs=1e-12)

    # a convex mesh is one mesh geom, with its own vertices and faces
    (octahedron,) = geoms_of(model, 3)
    assert m.geom_type[octahedron] == t.mjGEOM_MESH
    mesh = m.geom_dataid[octahedron]
    assert (m.mesh_vertnum[mesh], m.mesh_facenum[mesh]) == (6, 8)
    placed = world_vertices(m, octahedron)
    nearest = np.linalg.norm(placed[:, None] - OCTAHEDRON.vertices[None], axis=2).min(axis=1)
    assert nearest.max() < FLOAT32_MM

    # a non-convex one is a flat pyramid per face: the face, and an apex inside the solid
    pyramids = geoms_of(model, 4)
    assert np.all(m.geom_type[pyramids] == t.mjGEOM_MESH)
    assert np.all(m.mesh_vertnum[m.geom_dataid[pyramids]] == 4)
    solid = Mesh(VESSEL.vertices, VESSEL.faces, resolution=16.0)  # coarse index: fast
    for g, face in zip(pyramids, VESSEL.triangles, strict=True):
        corners = world_vertices(m, g)
        match = np.linalg.norm(corners[:, None] - face[None], axis=2)
        assert match.min(axis=0).max() < FLOAT32_MM  # the face's corners are the pyramid's
        (apex,) = corners[match.min(axis=1) > FLOAT32_MM]
        normal = np.cross(face[1] - face[0], face[2] - face[0])
        normal /= np.linalg.norm(normal)
        offset = apex - face.mean(axis=0)
        np.testing.assert_allclose(np.cross(offset, normal), 0.0, atol=FLOAT32_MM)
        assert 0.1 < np.linalg.norm(offset) <= SHELL_MM + FLOAT32_MM
        # inwards: the apex, and points of the pyramid, lie inside the solid
        inner = apex + np.array([[0.0], [0.5], [0.9]]) * (face - apex)
        assert solid.contains(np.vstack([apex, inner])).all()


def test_a_body_through_a_box_touches_it_and_one_clear_of_every_shape_touches_nothing(model):
    scenario = scenario_with((BOX, CAPSULE, OCTAHEDRON, VESSEL))
    problem = Problem.from_scenario(scenario)
    assert problem.clearance(HIT) < -5.0  # the planners' view: the tube crosses the box
    assert problem.clearance(CLEAR) > 20.0
    options = PhysicsOptions(gravity=(0.0, 0.0, 0.0), settle_time=0.05, hold_time=0.15)
    model = build_model(scenario, options)
    runs = {}
    for name, q in (("hit", HIT), ("clear", CLEAR)):
        commands = CableCommands(np.zeros(1), cable_length_changes(ROBOT, q)[None], q[None])
        runs[name] = simulate(scenario, commands, options, model)
    hit, clear = runs["hit"], runs["clear"]
    assert hit.contacts >= 1 and hit.in_contact.any()
    assert {e.obstacle for e in hit.events} == {1}  # the box, and nothing else
    assert all(e.max_penetration_mm > 0 and e.max_force_n > 0 for e in hit.events)
    assert max(e.disk for e in hit.events) >= 2  # the upper part of the bent body
    assert clear.contacts == 0 and not clear.in_contact.any()
    assert clear.status == "completed"


def test_self_collision_lets_only_non_adjacent_segments_collide():
    robot = Robot((60.0,) * 3, 2, 5.0, 4.0, self_collision=True)
    model = build_model(scenario_with((), spheres=(), robot=robot), check_step=False)
    m = model.model
    tubes = np.flatnonzero(model.geom_disk > 0)
    segment = (model.geom_disk[tubes] - 1) // 2
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in tubes]
    segment = np.where([n.endswith("_hi") for n in names], model.geom_disk[tubes] // 2, segment)
    for i, g in enumerate(tubes):
        for j, h in enumerate(tubes):
            meets = bool(m.geom_contype[g] & m.geom_conaffinity[h]) or bool(
                m.geom_contype[h] & m.geom_conaffinity[g]
            )
            assert meets == (abs(segment[i] - segment[j]) >= 2), (names[i], names[j])
    plain = build_model(scenario_with((), spheres=(), robot=dataclasses.replace(
        robot, self_collision=False)), check_step=False).model  # fmt: skip
    assert not np.any(plain.geom_conaffinity[tubes])


def test_a_large_cloud_is_covered_conservatively_and_says_so(monkeypatch):
    rng = np.random.default_rng(3)
    points = rng.normal(scale=20.0, size=(3000, 3))
    centres, radii = covering_spheres(points, 1.5, 200)
    assert len(centres) <= 200
    # every ball of the cloud lies inside some covering sphere
    reach = np.linalg.norm(points[:, None] - centres[None], axis=2) + 1.5 - radii[None]
    assert reach.min(axis=1).max() <= 1e-9
    same, radius = covering_spheres(points[:150], 1.5, 200)
    np.testing.assert_array_equal(same, points[:150])
    assert np.all(radius == 1.5)

    monkeypatch.setattr(sim_obstacles, "MAX_CLOUD_SPHERES", 200)
    cloud = PointCloud(points + [0.0, 0.0, 300.0], 1.5, source="scan.npy")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = build_model(scenario_with((cloud,), spheres=()), check_step=False)
    (warning,) = [w for w in caught if issubclass(w.category, ApproximationWarning)]
    assert "scan.npy" in str(warning.message) and "3000 points" in str(warning.message)
    spheres = model.model.geom_size[model.obstacle_geoms, 0] / M
    assert len(spheres) <= 200 and spheres.min() >= 1.5 - 1e-9
