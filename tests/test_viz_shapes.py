"""contiplan.viz.shapes: capsules, boxes, meshes and point clouds in every figure and page.

Checked against independent computations: capsule vertices against the distance to the
segment a-b, box corners against scipy's rotation of the half extents, a mesh's drawn
surface against its own vertices and faces, a cloud's drawn points against the cloud (a
subset, at most the cap, and said so); the figures' axes and the viewers' boxes hold every
shape's bounds; static shapes are drawn once, never per frame.
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import time

import numpy as np
import pytest
from mpl_toolkits.mplot3d.art3d import Path3DCollection, Poly3DCollection
from PIL import Image
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from contiplan import load_scenario
from contiplan.scene.examples import vessel_mesh
from contiplan.scene.obstacle_motion import ConstantVelocity
from contiplan.scene.obstacles import Obstacle, Scene
from contiplan.scene.point_clouds import PointCloud as Cloud
from contiplan.scene.shapes import Box, Capsule, Shape
from contiplan.viz import Motion, animation, backbone, figures, scene_bounds
from contiplan.viz import dynamic as dyn
from contiplan.viz import shapes as vs
from contiplan.viz.viewer import scene_view

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")

CAPSULE = Capsule((100.0, -100.0, 200.0), (150.0, 50.0, 350.0), 15.0)
#: 40 degrees about (1, 2, 3) / |(1, 2, 3)|, as [w, x, y, z]
_AXIS = np.array([1.0, 2.0, 3.0]) / np.linalg.norm([1.0, 2.0, 3.0])
ROTATION = (np.cos(np.radians(20.0)), *(np.sin(np.radians(20.0)) * _AXIS))
#: far beyond the robot's reach (x = 700 mm): only its own bounds keep it in the picture
BOX = Box((700.0, 0.0, 150.0), (20.0, 40.0, 30.0), ROTATION)
#: a closed tube of 8 x 4 quads and two caps: 80 triangles
MESH = vessel_mesh(around=8, along=5, radius=15.0)
#: more points than the drawing cap, and in no particular order
CLOUD = Cloud(np.random.default_rng(7).normal([-150.0, -150.0, 300.0], 20.0, (30_000, 3)), 1.5,
              source="data/cloud.npy")  # fmt: skip
SHAPES = (CAPSULE, BOX, MESH, CLOUD)


def box_corners(box: Box) -> np.ndarray:
    """The 8 corners (8, 3) from scipy's rotation of the signed half extents."""
    rotation = Rotation.from_quat(box.rotation, scalar_first=True)
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    return np.asarray(box.center) + rotation.apply(signs * np.asarray(box.half_extents))


def segment_distance(p: np.ndarray, a, b) -> np.ndarray:
    """Distance [mm] from points (n, 3) to the segment a-b."""
    a, b = np.asarray(a), np.asarray(b)
    s = np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
    return np.linalg.norm(p - (a + s[:, None] * (b - a)), axis=1)


def same_rows(got: np.ndarray, want: np.ndarray, atol: float) -> bool:
    """True when the two point sets (n, 3) are the same up to order."""
    if got.shape != want.shape:
        return False
    key = np.lexsort(np.round(got, 2).T[::-1])
    ref = np.lexsort(np.round(want, 2).T[::-1])
    return bool(np.allclose(got[key], want[ref], atol=atol))


def face_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    corners = vertices[faces]
    return np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])


@pytest.fixture(scope="module")
def scenario():
    base = load_scenario("paper-single")
    return dataclasses.replace(base, scene=Scene(base.scene.obstacles, SHAPES))


@pytest.fixture(scope="module")
def motion(scenario):
    start = np.asarray(scenario.start)
    q = start + np.linspace(0.0, 1.0, 4)[:, None] * np.array([0.4, 0.3, 0.6, -0.2])
    return Motion(np.linspace(0.0, 1.5, 4), q, ("approach",) * 4)


@pytest.fixture(scope="module")
def view(scenario, motion):
    return scene_view(scenario, [], motion)


def traces_named(fig, prefix: str) -> list:
    return [trace for trace in fig.data if str(trace.name).startswith(prefix)]


def xyz(trace) -> np.ndarray:
    return np.stack([np.asarray(trace[a], dtype=float) for a in "xyz"], axis=1)


def ijk(trace) -> np.ndarray:
    return np.stack([np.asarray(trace[a]) for a in "ijk"], axis=1)


# --------------------------------------------------------------------------------------------
# The drawings, against independent geometry
# --------------------------------------------------------------------------------------------


def test_importing_the_shape_drawings_imports_no_plotting_library():
    code = ("import sys, contiplan.viz.shapes;"
            "print(sorted(m for m in ('matplotlib', 'plotly') if m in sys.modules))")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_capsule_surface_is_at_radius_from_the_segment_and_faces_outward():
    shown = vs.drawing(CAPSULE)
    np.testing.assert_allclose(segment_distance(shown.vertices, CAPSULE.a, CAPSULE.b),
                               CAPSULE.radius, atol=1e-9)  # fmt: skip
    # the caps reach r beyond both ends along the axis, the tube r around it
    a, b = np.asarray(CAPSULE.a), np.asarray(CAPSULE.b)
    axis = (b - a) / np.linalg.norm(b - a)
    along = (shown.vertices - a) @ axis
    assert along.min() == pytest.approx(-CAPSULE.radius)
    assert along.max() == pytest.approx(np.linalg.norm(b - a) + CAPSULE.radius)
    # every triangle real and facing away from the segment
    normals = face_normals(shown.vertices, shown.faces)
    assert np.all(np.linalg.norm(normals, axis=1) > 0)
    centroid = shown.polygons.mean(axis=1)
    s = np.clip((centroid - a) @ axis / np.linalg.norm(b - a), 0.0, 1.0)
    outward = centroid - (a + s[:, None] * (b - a))
    assert np.all(np.sum(normals * outward, axis=1) > 0)


def test_box_is_its_eight_corners_and_six_outward_faces():
    shown = vs.drawing(BOX)
    assert same_rows(shown.vertices, box_corners(BOX), atol=1e-9)
    assert shown.faces.shape == (6, 4) and shown.faceted
    c = np.asarray(BOX.center)
    normals = face_normals(shown.vertices, shown.faces)
    assert np.all(np.sum(normals * (shown.polygons.mean(axis=1) - c), axis=1) > 0)
    # the triangles cover the surface exactly once: total area 8 (ab + bc + ca)
    h = np.asarray(BOX.half_extents)
    tri = shown.vertices[shown.triangles()]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    assert area.sum() == pytest.approx(8.0 * (h[0] * h[1] + h[1] * h[2] + h[2] * h[0]))


def test_cloud_is_subsampled_to_the_cap_and_labelled_so():
    shown = vs.drawing(CLOUD)
    assert len(shown.points) == vs.MAX_CLOUD_POINTS
    rows = {tuple(p) for p in CLOUD.points}
    assert all(tuple(p) in rows for p in shown.points)  # a subset, exact
    assert len({tuple(p) for p in shown.points}) == vs.MAX_CLOUD_POINTS  # no repeats
    assert "subsampled" in shown.label and "20,000 of 30,000" in shown.label
    assert "cloud.npy" in shown.label
    # spread through the cloud, not its first rows; the same every time
    index = np.flatnonzero(np.isin(CLOUD.points[:, 0], shown.points[:, 0]))
    assert index[0] == 0 and index[-1] == len(CLOUD.points) - 1
    np.testing.assert_array_equal(vs.drawing(CLOUD).points, shown.points)
    small = Cloud(CLOUD.points[:500], 1.5)
    assert len(vs.drawing(small).points) == 500 and "subsampled" not in vs.drawing(small).label


def test_a_shape_without_a_drawing_is_drawn_as_its_labelled_bounds():
    class Blob(Shape):
        shape = "blob"

        def bounds(self):
            return np.array([0.0, 1.0, 2.0]), np.array([10.0, 5.0, 3.0])

    shown = vs.drawing(Blob())
    assert "blob" in shown.label and "bounding box" in shown.label
    np.testing.assert_allclose(shown.vertices.min(axis=0), [0.0, 1.0, 2.0])
    np.testing.assert_allclose(shown.vertices.max(axis=0), [10.0, 5.0, 3.0])


# --------------------------------------------------------------------------------------------
# The viewer (plotly)
# --------------------------------------------------------------------------------------------


def test_viewer_draws_each_shape_as_its_own_geometry(view):
    (capsule,) = traces_named(view, "capsule")
    (box,) = traces_named(view, "box")
    (mesh,) = traces_named(view, "mesh")
    (cloud,) = traces_named(view, "point cloud")
    assert {capsule.type, box.type, mesh.type, cloud.type} == {"mesh3d", "scatter3d"}
    assert cloud.type == "scatter3d" and cloud.mode == "markers"
    # the mesh: its own vertices (float32 on the page) and faces
    np.testing.assert_allclose(xyz(mesh), MESH.vertices, atol=1e-3)
    np.testing.assert_array_equal(ijk(mesh), MESH.faces)
    assert "80 triangles" in mesh.name
    # the box: the 8 corners computed independently, 12 triangles on its 6 faces
    assert same_rows(xyz(box), box_corners(BOX), atol=1e-3)
    assert ijk(box).shape == (12, 3) and box.flatshading
    # the capsule: every vertex at the radius from the segment
    np.testing.assert_allclose(segment_distance(xyz(capsule), CAPSULE.a, CAPSULE.b),
                               CAPSULE.radius, atol=1e-3)  # fmt: skip
    # the cloud: at most the cap, each a point of the cloud, and the legend says so
    points = xyz(cloud)
    assert len(points) == vs.MAX_CLOUD_POINTS
    gap, index = cKDTree(CLOUD.points).query(points)
    assert gap.max() < 1e-3 and len(np.unique(index)) == len(points)
    assert "subsampled, 20,000 of 30,000 points" in cloud.name and cloud.showlegend


def test_viewer_frames_carry_the_robot_only(view, motion):
    shape_index = {i for i, t in enumerate(view.data) if t.type == "mesh3d"}
    shape_index |= {i for i, t in enumerate(view.data) if str(t.name).startswith("point cloud")}
    assert len(shape_index) == 4
    assert len(view.frames) == len(motion)
    for frame in view.frames:
        assert not shape_index & set(frame.traces)
        assert all(t.type == "scatter3d" and t.mode == "lines" for t in frame.data)


def test_boxes_share_one_legend_entry():
    twin = Box((0.0, 0.0, 0.0), (1.0, 1.0, 1.0))
    traces = vs.plotly_traces([BOX, twin, CAPSULE], "#b22222")
    assert [t.showlegend for t in traces] == [True, False, True]
    assert traces[0].legendgroup == traces[1].legendgroup == "box"


# --------------------------------------------------------------------------------------------
# The figures (matplotlib)
# --------------------------------------------------------------------------------------------


def test_scene_bounds_hold_every_shape(scenario):
    low, high = scene_bounds(scenario.robot, scenario.scene)
    for shape in SHAPES:
        lo, hi = shape.bounds()
        assert np.all(low <= lo) and np.all(hi <= high), type(shape).__name__
    assert high[0] >= BOX.bounds()[1][0] > 700.0


def test_scene_figure_draws_the_shapes_inside_its_axes(scenario):
    fig = figures.scene_figure(scenario, [])
    (ax,) = [ax for ax in fig.axes if ax.name == "3d"]
    limits = np.array([ax.get_xlim3d(), ax.get_ylim3d(), ax.get_zlim3d()])
    for shape in SHAPES:
        lo, hi = shape.bounds()
        assert np.all(limits[:, 0] <= lo) and np.all(hi <= limits[:, 1]), type(shape).__name__
    # one surface per solid shape, beside the sphere's grid and its wire envelope
    fig.canvas.draw()
    surfaces = [c for c in ax.collections if type(c) is Poly3DCollection]
    faces = sorted(len(c.get_paths()) for c in surfaces)
    assert len(vs.drawing(BOX).faces) in faces and len(MESH.faces) in faces
    assert len(vs.drawing(CAPSULE).faces) in faces
    (cloud,) = [c for c in ax.collections if isinstance(c, Path3DCollection)
                and len(c._offsets3d[0]) > 1]  # fmt: skip
    assert len(cloud._offsets3d[0]) == vs.MAX_CLOUD_POINTS
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "capsule" in labels and "box" in labels
    assert "mesh vessel.stl (80 triangles)" in labels
    assert any("subsampled, 20,000 of 30,000 points" in label for label in labels)


def test_clearance_figure_says_it_leaves_the_shapes_out(scenario):
    # the clearance figure plots the spheres only, and says the shapes are not in it
    fig = figures.clearance_figure(scenario, [])
    title = fig.axes[0].get_legend().get_title().get_text()
    assert "4 non-sphere shapes not included" in title
    alone = dataclasses.replace(scenario, scene=Scene(shapes=SHAPES))
    texts = [t.get_text() for t in figures.clearance_figure(alone, []).axes[0].texts]
    assert any("not drawn" in t for t in texts)


def test_a_22k_triangle_mesh_draws_in_seconds_and_stays_small_as_svg(scenario, tmp_path):
    vessel = dataclasses.replace(scenario, scene=Scene(shapes=[vessel_mesh()]))
    begin = time.perf_counter()
    fig = figures.scene_figure(vessel, [])
    png, svg = figures.save(fig, tmp_path / "vessel")
    elapsed = time.perf_counter() - begin
    assert elapsed < 15.0, elapsed
    assert svg.stat().st_size < 1_500_000  # the mesh rasterized, not 22k vector paths
    with Image.open(png) as image:
        pixels = np.asarray(image.convert("RGB")).astype(int)
    red = (pixels[..., 0] > 120) & (pixels[..., 1] < 80) & (pixels[..., 2] < 80)
    assert red.mean() > 0.01  # the vessel is on the picture


def count_draws(monkeypatch, module) -> list[int]:
    """The shape counts of every call of ``module.draw_matplotlib`` from now on."""
    calls: list[int] = []
    real = module.draw_matplotlib

    def counted(ax, shapes, *args, **kwargs):
        calls.append(len(shapes))
        return real(ax, shapes, *args, **kwargs)

    monkeypatch.setattr(module, "draw_matplotlib", counted)
    return calls


def test_animation_draws_the_shapes_once_for_all_frames(scenario, motion, tmp_path, monkeypatch):
    calls = count_draws(monkeypatch, animation)
    (gif,) = animation.write_animation(scenario, motion, tmp_path / "anim", mp4=False)
    assert calls == [len(SHAPES)]
    with Image.open(gif) as image:
        assert image.n_frames == len(motion)


# --------------------------------------------------------------------------------------------
# A dynamic run's figures
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def dynamic(scenario, motion):
    """The scenario with a second, moving sphere, and frames of the motion."""
    mover = Obstacle((-100.0, 100.0, 300.0), 15.0, ConstantVelocity((20.0, 0.0, 0.0)))
    scene = Scene((*scenario.scene.obstacles, mover), SHAPES)
    moving = dataclasses.replace(scenario, scene=scene)
    tips = backbone(scenario.robot, motion.angles)[:, -1, :]
    shown = dyn.DynamicFrames(np.arange(len(motion)), motion.t, motion.angles, tips,
                              dyn.obstacle_centers(scene, motion.t),
                              np.full(len(motion), 10.0), tips)  # fmt: skip
    return moving, shown


def test_standing_part_of_a_scene_keeps_its_shapes(dynamic):
    moving, _ = dynamic
    standing, movers = dyn.standing_and_moving(moving.scene)
    assert standing.shapes == SHAPES and movers.shapes == ()
    assert [o.moving for o in movers.obstacles] == [True]


def test_dynamic_view_holds_the_shapes_once_and_frames_do_not(dynamic):
    moving, shown = dynamic
    low, high = dyn.view_bounds(moving, shown)
    for shape in SHAPES:
        lo, hi = shape.bounds()
        assert np.all(low <= lo) and np.all(hi <= high), type(shape).__name__
    fig = dyn.viewer_figure(moving, shown)
    static = {i for i, t in enumerate(fig.data) if t.type == "mesh3d"}
    assert len(static) == 3
    (mesh,) = [fig.data[i] for i in static if str(fig.data[i].name).startswith("mesh")]
    np.testing.assert_allclose(xyz(mesh), MESH.vertices, atol=1e-3)
    for frame in fig.frames:
        assert not static & set(frame.traces)
        assert not [t for t in frame.data if t.type == "mesh3d" or "cloud" in str(t.name)]
    ranges = np.array([fig.layout.scene[f"{a}axis"].range for a in "xyz"])
    np.testing.assert_allclose(ranges[:, 0], low)
    np.testing.assert_allclose(ranges[:, 1], high)


def test_dynamic_animation_draws_the_shapes_once(dynamic, tmp_path, monkeypatch):
    moving, shown = dynamic
    calls = count_draws(monkeypatch, vs)
    dyn.write_animation(tmp_path / "dynamic.gif", moving, shown)
    assert calls == [len(SHAPES)]
    with Image.open(tmp_path / "dynamic.gif") as image:
        assert image.n_frames == len(shown)


def test_a_tube_is_drawn_as_its_wall():
    from contiplan.scene.shapes import Tube
    from contiplan.viz.shapes import drawing

    t = np.linspace(0.0, 1.0, 20)
    tube = Tube(np.stack([100.0 * np.sin(2 * t), 40.0 * t, 400.0 * t], axis=1), 25.0)
    shown = drawing(tube)
    distance = tube.radius - tube.signed_distance(shown.vertices)
    assert np.all(distance <= tube.radius + 1e-9)  # on the wall, or inside it at a bend
    assert np.median(distance) == pytest.approx(tube.radius, rel=1e-3)
    assert len(shown.faces) == 2 * (len(tube.centerline) - 1) * len(shown.vertices) // len(
        tube.centerline)  # fmt: skip
