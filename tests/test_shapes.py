"""Obstacle shapes and self-collision (SPEC §13): distances against independent computations,
the compiled kernels against numpy, the certified check against thin shapes, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from contiplan.errors import InputError
from contiplan.io.scenario_files import load_scenario, scenario_from_dict, scenario_to_dict
from contiplan.planning.dense_check import sampled_clearance
from contiplan.planning.potential import PotentialField
from contiplan.planning.problem import Problem
from contiplan.robot.kinematics import Robot
from contiplan.scene.meshes import Mesh, triangle_distances
from contiplan.scene.obstacles import Scene
from contiplan.scene.point_clouds import PointCloud
from contiplan.scene.sdf_grids import lower_bound
from contiplan.scene.shapes import Box, Capsule, Tube, quaternion_matrix
from tests.conftest import PAPER_ROBOT

GOAL = np.array([207.96, 0.0, 431.75])
coords = st.floats(-200.0, 200.0)
points3 = st.tuples(coords, coords, coords)


def _capsule_by_least_squares(capsule: Capsule, p: np.ndarray) -> float:
    """The nearest point of the segment from a least-squares fit of its parameter, then the
    better of it and the two ends (independent of the kernel's clamped projection)."""
    a, b = np.asarray(capsule.a), np.asarray(capsule.b)
    candidates = [a, b]
    if np.linalg.norm(b - a) > 0:
        t = np.linalg.lstsq((b - a)[:, None], p - a, rcond=None)[0][0]
        if 0.0 <= t <= 1.0:
            candidates.append(a + t * (b - a))
    return min(float(np.linalg.norm(c - p)) for c in candidates) - capsule.radius


def _box_by_faces(box: Box, p: np.ndarray) -> float:
    """Outside: distance to the clamped point; inside: minus the distance to the nearest
    face (written from the definition, not the kernel's formula)."""
    local = quaternion_matrix(box.rotation).T @ (p - np.asarray(box.center))
    half = np.asarray(box.half_extents)
    clamped = np.clip(local, -half, half)
    if np.any(np.abs(local) > half):
        return float(np.linalg.norm(local - clamped))
    return -float(np.min(half - np.abs(local)))


@given(points3, points3, st.floats(1.0, 40.0), points3)
def test_capsule_distance_matches_a_least_squares_fit(a, b, radius, p):
    capsule = Capsule(a, b, radius)
    p = np.asarray(p)
    assert capsule.signed_distance(p)[0] == pytest.approx(_capsule_by_least_squares(capsule, p),
                                                          abs=1e-6)  # fmt: skip


@given(points3, st.tuples(*[st.floats(0.5, 80.0)] * 3),
       st.tuples(*[st.floats(-1.0, 1.0)] * 4).filter(lambda q: sum(v * v for v in q) > 0.01),
       points3)  # fmt: skip
def test_box_distance_matches_the_faces(center, half, quaternion, p):
    q = np.asarray(quaternion) / np.linalg.norm(quaternion)
    box = Box(center, half, tuple(q))
    p = np.asarray(p)
    assert box.signed_distance(p)[0] == pytest.approx(_box_by_faces(box, p), abs=1e-6)


def _primitive_scene() -> Scene:
    return Scene(shapes=[Capsule((100.0, -50.0, 300.0), (100.0, 50.0, 300.0), 10.0),
                         Box((0.0, 120.0, 250.0), (40.0, 10.0, 80.0),
                             (0.9238795, 0.0, 0.3826834, 0.0))])  # fmt: skip


@given(st.lists(st.floats(-1.4, 1.4), min_size=4, max_size=4))
def test_the_compiled_clearance_is_a_lower_bound_within_the_sampling(q):
    """The kernel samples the body every SHAPE_STEP mm and subtracts half of it: its
    clearance is below the dense numpy one and no more than that step (plus the dense
    sampling's own spacing) below it."""
    from contiplan.scene.shapes import SHAPE_STEP

    scene = _primitive_scene()
    problem = Problem(PAPER_ROBOT, scene, PotentialField(), np.zeros(4), GOAL)
    q = np.asarray(q)
    compiled = problem.clearance(q)
    dense = float(sampled_clearance(PAPER_ROBOT, scene, q)[0])
    assert compiled <= dense + 1e-9
    assert compiled >= dense - SHAPE_STEP - 50.0 / 8  # 8 dense samples per 50 mm piece


def test_the_certified_check_catches_a_thin_box_and_a_single_point():
    """A 0.2 mm thick plate and a single 0.1 mm point lie across the tip's sweep: the two
    ends of the motion are far from them, the certified check is not fooled."""
    for obstacle in (Box((150.0, 0.0, 450.0), (0.1, 60.0, 60.0)),
                     PointCloud(np.array([[150.0, 0.0, 450.0]]), 0.1, resolution=0.5)):  # fmt: skip
        scene = Scene(shapes=[obstacle])
        problem = Problem(PAPER_ROBOT, scene, PotentialField(), np.zeros(4), GOAL)
        qa, qb = np.array([0.1, 0.0, 0.1, 0.0]), np.array([1.2, 0.0, 0.6, 0.0])
        assert problem.is_free(qa) and problem.is_free(qb)
        ends = sampled_clearance(PAPER_ROBOT, scene, np.stack([qa, qb]))
        assert ends.min() > 20.0
        path = qa + np.linspace(0, 1, 2001)[:, None] * (qb - qa)
        assert sampled_clearance(PAPER_ROBOT, scene, path).min() < 0  # it is in the way
        assert not problem.motion_is_free(qa, qb)


def _tube_mesh() -> Mesh:
    from contiplan.scene.examples import vessel_mesh

    return vessel_mesh(around=24, along=40)


def test_mesh_grids_bound_the_exact_signed_distance():
    mesh = _tube_mesh()
    rng = np.random.default_rng(0)
    lo, hi = mesh.bounds()
    p = rng.uniform(lo - 10, hi + 10, (400, 3))
    exact = triangle_distances(p, mesh.triangles)
    exact = np.where(mesh.contains(p), -exact, exact)
    grids = mesh.grids()
    bound = lower_bound(grids, p)
    outside = exact > 0
    assert np.all(bound[outside] <= exact[outside] + 1e-9)
    assert np.all(bound[~outside] < 0)  # inside: a collision
    near = np.abs(exact) < 4.0
    assert np.all(exact[near] - bound[near] <= 2 * grids[0].error + 1e-9)
    # the compiled lookup is the numpy one (float32 values, same interpolation)
    from contiplan.kernels.kernel import pack_shapes
    from contiplan.kernels.shapes import shape_gap

    packed = pack_shapes(Scene(shapes=[mesh]), Robot((250.0,), 5, 0.0, 10.0))
    compiled = np.array([shape_gap(packed, *x) for x in p])
    assert np.allclose(compiled, bound, atol=1e-4)


def test_point_cloud_grids_bound_the_exact_distance():
    rng = np.random.default_rng(1)
    cloud = PointCloud(rng.uniform(-50, 50, (3000, 3)), 1.0, resolution=1.0)
    p = rng.uniform(-70, 70, (500, 3))
    exact = np.linalg.norm(p[:, None, :] - cloud.points[None], axis=2).min(axis=1) - 1.0
    bound = lower_bound(cloud.grids(), p)
    assert np.all(bound[exact > 0] <= exact[exact > 0] + 1e-9)
    assert np.all(bound[exact <= 0] <= 1e-9)
    assert np.allclose(cloud.signed_distance(p), exact)


def test_a_folding_robot_detects_and_avoids_its_own_body():
    """Four segments curled into a loop, the last bent out of the loop's plane: the straight
    joint-space motion to its mirror image swings the tip segment through the first one.
    With self_collision the motion is refused and the planner finds another way."""
    from contiplan.pipeline import plan_scenario
    from contiplan.planning.dense_check import trajectory_clearance
    from contiplan.robot.kinematics import tip

    robot = Robot((150.0,) * 4, 5, 10.0, 8.0, self_collision=True)
    blind = Robot((150.0,) * 4, 5, 10.0, 8.0)
    start = np.array([1.57, 0.0, 1.57, 0.0, 1.57, 0.0, 1.57, -0.9])
    goal_q = start * [1, 1, 1, 1, 1, 1, 1, -1]
    path = start + np.linspace(0, 1, 201)[:, None] * (goal_q - start)
    assert sampled_clearance(robot, Scene(), np.stack([start, goal_q])).min() > 50
    assert sampled_clearance(robot, Scene(), path).min() < -15  # the loop closes halfway
    goal = tip(robot, goal_q)
    problem = Problem(robot, Scene(), PotentialField(), start, goal)
    assert not problem.motion_is_free(start, goal_q)
    assert not problem.is_free(path[100])
    assert Problem(blind, Scene(), PotentialField(), start, goal).motion_is_free(start, goal_q)

    data = scenario_to_dict(load_scenario("paper-single"))
    data.pop("tracking", None)
    data["robot"] = {"segment_lengths": [150.0] * 4, "disks_per_segment": 5,
                     "body_radius": 10.0, "cable_radius": 8.0, "self_collision": True}  # fmt: skip
    data["start"] = {"angles": start.tolist()}
    data["goal"] = {"position": goal.tolist(), "tolerance": 0.5}
    data["obstacles"] = []
    outcome = plan_scenario(scenario_from_dict(data))
    assert outcome.reached, outcome.result.reason
    assert trajectory_clearance(robot, Scene(), outcome.trajectory) > 0


@pytest.mark.parametrize(
    ("table", "field", "problem"),
    [
        (
            {"shape": "box", "center": [0, 0, 0], "half_extents": [0, 1, 1]},
            "obstacles[0].half_extents[0]",
            "volume",
        ),  # fmt: skip
        (
            {
                "shape": "box",
                "center": [0, 0, 0],
                "half_extents": [1, 1, 1],
                "rotation": [1, 1, 0, 0],
            },
            "obstacles[0].rotation",
            "unit quaternion",
        ),  # fmt: skip
        ({"shape": "capsule", "a": [0, 0, 0], "radius": 1.0}, "obstacles[0].b", "missing"),
        (
            {"shape": "capsule", "a": [0, 0, float("nan")], "b": [0, 0, 1], "radius": 1.0},
            "obstacles[0].a",
            "finite",
        ),  # fmt: skip
        ({"shape": "blob"}, "obstacles[0].shape", "must be one of"),
        ({"shape": "mesh", "file": "no-such.stl"}, "obstacles[0].file", "no such file"),
        (
            {"shape": "points", "file": "no-such.npy", "radius": 1.0},
            "obstacles[0].file",
            "no such file",
        ),  # fmt: skip
        (
            {"shape": "box", "center": [0, 0, 0], "half_extents": [1, 1, 1], "radius": 2.0},
            "obstacles[0].radius",
            "not a field",
        ),  # fmt: skip
    ],
)
def test_bad_shapes_name_the_field(table, field, problem):
    data = scenario_to_dict(load_scenario("paper-single"))
    data["obstacles"] = [table]
    with pytest.raises(InputError) as caught:
        scenario_from_dict(data)
    assert caught.value.field.startswith(field)
    assert problem in str(caught.value)


def test_an_open_mesh_needs_unsigned_and_nan_points_are_refused(tmp_path):
    mesh = _tube_mesh()
    open_faces = mesh.faces[:-24]  # drop a cap: a hole
    with pytest.raises(InputError, match="not a closed mesh"):
        Mesh(mesh.vertices, open_faces, source="open.stl")
    unsigned = Mesh(mesh.vertices, open_faces, sign="unsigned")
    assert unsigned.signed_distance(np.array([[0.0, 0.0, 0.0]]))[0] > 0
    points = np.array([[0.0, 0.0, 0.0], [1.0, np.nan, 0.0]])
    np.save(tmp_path / "scan.npy", points)
    data = scenario_to_dict(load_scenario("paper-single"))
    data["obstacles"] = [{"shape": "points", "file": "scan.npy", "radius": 1.0}]
    path = tmp_path / "s.json"
    import json

    path.write_text(json.dumps(data))
    from contiplan.io.scenario_files import load_scenario as load

    with pytest.raises(InputError, match=r"points\[1\]\[1\]"):
        load(str(path))


def test_shapes_round_trip_through_a_scenario_file(tmp_path):
    from contiplan.scene.shape_files import save_mesh

    save_mesh(_tube_mesh(), tmp_path / "tube.stl")
    np.save(tmp_path / "cloud.npy", np.random.default_rng(0).uniform(-5, 5, (50, 3)))
    data = scenario_to_dict(load_scenario("paper-single"))
    data["obstacles"] = [
        {"center": [150.0, 0.0, 490.0], "radius": 20.0},
        {"shape": "capsule", "a": [1.0, 2.0, 3.0], "b": [4.0, 5.0, 6.0], "radius": 2.0},
        {
            "shape": "box",
            "center": [0.0, 120.0, 250.0],
            "half_extents": [40.0, 10.0, 80.0],
            "rotation": [1.0, 0.0, 0.0, 0.0],
        },  # fmt: skip
        {"shape": "mesh", "file": "tube.stl", "sign": "signed", "resolution": 2.0},
        {"shape": "points", "file": "cloud.npy", "radius": 1.0, "resolution": 2.0},
    ]
    import json

    path = tmp_path / "s.json"
    path.write_text(json.dumps(data))
    scenario = load_scenario(str(path))
    assert len(scenario.scene.obstacles) == 1 and len(scenario.scene.shapes) == 4
    written = scenario_to_dict(scenario)["obstacles"]
    for table in data["obstacles"]:  # files are written back as absolute paths
        if "file" in table:
            table["file"] = str((tmp_path / table["file"]).resolve())
    assert written == data["obstacles"]
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "s.json").write_text(json.dumps(scenario_to_dict(scenario)))
    assert len(load_scenario(str(elsewhere / "s.json")).scene.shapes) == 4
    mesh = scenario.scene.shapes[2]
    assert isinstance(mesh, Mesh) and len(mesh.faces) == len(_tube_mesh().faces)


def _stl_triangles(path) -> np.ndarray:
    """The triangles (m, 3, 3) of a binary STL file, read by its layout: an 80-byte header,
    a count, then per triangle a normal, three corners (float32) and two spare bytes."""
    data = path.read_bytes()
    count = int(np.frombuffer(data, "<u4", 1, 80)[0])
    record = np.dtype([("normal", "<f4", 3), ("corners", "<f4", (3, 3)), ("spare", "<u2")])
    return np.frombuffer(data, record, count, 84)["corners"]


def test_the_shipped_example_files_are_what_the_code_makes(tmp_path):
    """vessel.stl and vessel-cloud.npy beside the built-in scenarios are made by
    contiplan.scene.examples (no download), and the scenarios using them load."""
    from pathlib import Path

    import contiplan
    from contiplan.scene.examples import write_examples

    write_examples(tmp_path)
    shipped = Path(contiplan.__file__).parent / "scenarios"
    # The same geometry within 1 um (float32 storage rounds to 0.06 um here), not the same
    # bytes: numpy's last bits vary by CPU.
    np.testing.assert_allclose(
        _stl_triangles(tmp_path / "vessel.stl"),
        _stl_triangles(shipped / "vessel.stl"),
        rtol=0,
        atol=1e-3,
    )
    made_cloud = np.load(tmp_path / "vessel-cloud.npy")
    kept_cloud = np.load(shipped / "vessel-cloud.npy")
    assert made_cloud.dtype == kept_cloud.dtype and made_cloud.shape == kept_cloud.shape
    np.testing.assert_allclose(made_cloud, kept_cloud, rtol=0, atol=1e-3)
    vessel = load_scenario("vessel").scene.shapes[0]
    assert isinstance(vessel, Mesh) and len(vessel.faces) >= 20_000
    cloud = load_scenario("vessel-cloud").scene.shapes[0]
    assert isinstance(cloud, PointCloud) and len(cloud.points) == 100_000
    assert len(load_scenario("shelf").scene.shapes) == 7


def test_cached_grids_are_the_built_ones():
    from contiplan.scene.sdf_grids import cached_grids

    mesh = _tube_mesh()
    built = mesh.grids()
    again = cached_grids("mesh", (mesh.vertices, mesh.faces, mesh.sign, mesh.resolution),
                         lambda: pytest.fail("not cached"))  # fmt: skip
    for a, b in zip(built, again, strict=True):
        assert np.array_equal(a.values, b.values) and np.array_equal(a.origin, b.origin)
        assert (a.spacing, a.error, a.outside) == (b.spacing, b.error, b.outside)


def test_a_bad_shape_file_is_exit_2_naming_the_field(tmp_path):
    import json

    from contiplan.scene.shape_files import save_mesh
    from tests.test_cli import invoke

    mesh = _tube_mesh()
    save_mesh(Mesh(mesh.vertices, mesh.faces[:-24], sign="unsigned"), tmp_path / "open.stl")
    data = scenario_to_dict(load_scenario("paper-single"))
    data["obstacles"] = [{"shape": "mesh", "file": "open.stl"}]
    path = tmp_path / "s.json"
    path.write_text(json.dumps(data))
    result = invoke("plan", str(path), "--json")
    assert result.exit_code == 2
    assert result.stdout == ""
    assert "obstacles[0].file" in result.stderr and "not a closed mesh" in result.stderr
    data["obstacles"][0]["sign"] = "unsigned"
    path.write_text(json.dumps(data))
    assert invoke("plan", str(path), "--json").exit_code in (0, 1)


def _lumen():
    from contiplan.scene.shapes import Tube

    t = np.linspace(0.0, 1.0, 25)
    # up the z axis past the straight robot's tip, then bending towards +x
    line = np.stack([200.0 * np.clip(t - 0.85, 0, None) ** 2 / 0.0225, 0 * t, -30.0 + 700.0 * t],
                    1)  # fmt: skip
    return Tube(line, 55.0)


def test_a_tube_is_a_free_lumen_checked_like_any_shape():
    """SPEC §14's corridor: the distance is exact against a densely sampled centerline, the
    compiled gap equals the numpy one, a motion staying inside is certified, one leaving the
    lumen is refused, and the dense audit agrees."""
    from contiplan.kernels.kernel import pack_shapes
    from contiplan.kernels.shapes import shape_gap

    tube = _lumen()
    rng = np.random.default_rng(4)
    p = rng.uniform([-80, -80, -20], [200, 80, 540], (300, 3))
    fine = tube.centerline[:-1, None, :] + np.linspace(0, 1, 2001)[None, :, None] * np.diff(
        tube.centerline, axis=0)[:, None, :]  # fmt: skip
    dense = tube.radius - np.linalg.norm(p[:, None, :] - fine.reshape(-1, 3)[None], axis=2).min(1)
    assert np.allclose(tube.signed_distance(p), dense, atol=1e-2)  # the sampling's spacing
    robot = Robot((250.0, 250.0), 5, 15.0, 12.0)
    packed = pack_shapes(Scene(shapes=[tube]), robot)
    compiled = np.array([shape_gap(packed, *x) for x in p])
    assert np.allclose(compiled, tube.signed_distance(p) - robot.body_radius, atol=1e-9)
    problem = Problem(robot, Scene(shapes=[tube]), PotentialField(), np.zeros(4), GOAL)
    inside, outside = np.array([0.05, 0.0, 0.08, 0.0]), np.array([0.0, 0.0, 1.4, 1.57])
    assert sampled_clearance(robot, Scene(shapes=[tube]), inside)[0] > 10
    assert problem.is_free(np.zeros(4)) and problem.is_free(inside)
    assert problem.motion_is_free(np.zeros(4), inside)
    assert sampled_clearance(robot, Scene(shapes=[tube]), outside)[0] < 0
    assert not problem.motion_is_free(np.zeros(4), outside)


@pytest.mark.parametrize(
    ("centerline", "field"),
    [([[0, 0, 0]], "obstacles[0].centerline"),
     ([[0, 0, 0], [0, 0, 0]], "obstacles[0].centerline[1]"),
     ([[0, 0, 0], [0, float("nan"), 1]], "obstacles[0].centerline")],
)  # fmt: skip
def test_a_bad_tube_names_its_field(centerline, field):
    data = scenario_to_dict(load_scenario("paper-single"))
    data["obstacles"] = [{"shape": "tube", "centerline": centerline, "radius": 20.0}]
    with pytest.raises(InputError) as caught:
        scenario_from_dict(data)
    assert caught.value.field.startswith(field)


def test_the_tube_lower_distance_bounds_the_exact_one():
    """The k-d tree lookup the audit uses never exceeds the exact signed distance, and is
    exact for points near a smooth centerline."""
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 3.0, 120)
    line = np.column_stack([40 * np.sin(t), 30 * np.cos(2 * t), 60 * t])
    tube = Tube(line, 8.0)
    near = line[rng.integers(0, len(line), 3000)] + rng.normal(0.0, 5.0, (3000, 3))
    far = rng.uniform(-100.0, 200.0, (3000, 3))
    for points in (near, far):
        exact, lower = tube.signed_distance(points), tube.lower_distance(points)
        assert np.all(lower <= exact + 1e-9)
    np.testing.assert_allclose(tube.lower_distance(near), tube.signed_distance(near), atol=1e-9)
