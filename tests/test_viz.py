"""contiplan.viz: drawable geometry, motion samples, and the figures drawn from saved records.

Figures are checked for what they show (the data of their lines against the records and
independent computations), for their form (units on the axes, equal 3-D scales, nothing
outside the canvas, legends clear of the plots) and for their files (PNG of the stated pixel
size, not blank; SVG with its text).
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.text import Text
from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection
from PIL import Image

from contiplan import Robot, cable_length_changes, disk_frames, load_scenario, tip
from contiplan.io.records import plan_record, track_record, trajectory_of
from contiplan.pipeline import plan_scenario, track_scenario
from contiplan.viz import backbone, disk_rings, edge_tip_path, figures, motion_samples, sphere

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


def colors(pixels: np.ndarray) -> int:
    """Number of distinct colours in an RGB image (h, w, 3)."""
    packed = pixels.astype(np.uint32)
    return len(np.unique((packed[..., 0] << 16) | (packed[..., 1] << 8) | packed[..., 2]))


def saved(record: dict) -> dict:
    """A record as it reads back from its JSON file (what the figures are drawn from)."""
    from contiplan.io.records import record_json

    return json.loads(record_json(record))


@pytest.fixture(scope="module")
def double():
    """paper-double planned with BAS-APF and traversal APF, and tracked from BAS-APF."""
    scenario = load_scenario("paper-double")
    bas = plan_scenario(scenario, "bas-apf", 0)
    traverse = plan_scenario(scenario, "apf-traverse", 0)
    tracking = saved(track_record(bas, track_scenario(bas)))
    return scenario, [saved(plan_record(bas)), saved(plan_record(traverse))], tracking


# --------------------------------------------------------------------------------------------
# Imports
# --------------------------------------------------------------------------------------------


def test_plotting_is_not_imported_by_contiplan_or_viz_package():
    code = (
        "import sys, contiplan, contiplan.viz, contiplan.viz.report;"
        "print(sorted(m for m in ('matplotlib', 'plotly') if m in sys.modules));"
        "import contiplan.viz.figures as f, contiplan.viz.animation, contiplan.viz.viewer;"
        "f.clearance_figure(contiplan.load_scenario('paper-single'), []).canvas.draw();"
        "print('matplotlib.pyplot' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split("\n")[:2] == ["[]", "False"]


# --------------------------------------------------------------------------------------------
# Geometry
# --------------------------------------------------------------------------------------------


def test_backbone_runs_from_base_to_tip_along_the_arcs(paper_robot):
    q = np.array([[0.4, 0.0, 0.6, 0.0], [1.2, -2.0, -0.7, 0.9], [0.0, 0.0, 0.0, 0.0]])
    line = backbone(paper_robot, q)
    np.testing.assert_allclose(line[:, 0], 0.0, atol=1e-12)
    np.testing.assert_allclose(line[:, -1], tip(paper_robot, q), atol=1e-9)
    # chords of arcs: a little shorter than the 500 mm arc length, by under 0.1 %
    length = np.linalg.norm(np.diff(line, axis=1), axis=-1).sum(axis=-1)
    assert np.all(length <= 500.0 + 1e-9) and np.all(length > 499.5)
    np.testing.assert_allclose(length[2], 500.0, atol=1e-9)


def test_disk_chain_backbone_is_the_polyline_through_the_disks():
    chain = Robot((250.0, 250.0), 5, 30.0, 20.0, model="disk-chain", disk_half_spacing=25.0)
    q = np.array([0.9, 0.3, -0.5, 1.0])
    line = backbone(chain, q)
    assert line.shape == (1 + 10, 3)
    np.testing.assert_allclose(line[1:], disk_frames(chain, q)[:, :3, 3], atol=1e-12)


def test_disk_rings_lie_in_the_disk_planes_at_the_body_radius(paper_robot):
    q = np.array([0.8, 1.0, -1.1, -0.4])
    rings = disk_rings(paper_robot, q)
    frames = disk_frames(paper_robot, q)
    assert rings.shape == (10, 25, 3)
    offset = rings - frames[:, None, :3, 3]
    np.testing.assert_allclose(np.linalg.norm(offset, axis=-1), 30.0, atol=1e-9)
    normal = frames[:, :3, 2]  # disk frame z axis: the backbone's tangent
    np.testing.assert_allclose(np.einsum("dpi,di->dp", offset, normal), 0.0, atol=1e-9)
    np.testing.assert_allclose(rings[:, 0], rings[:, -1], atol=1e-9)  # closed


def test_sphere_grid_is_on_the_sphere():
    x, y, z = sphere((10.0, -5.0, 3.0), 7.0, 12)
    r = np.sqrt((x - 10.0) ** 2 + (y + 5.0) ** 2 + (z - 3.0) ** 2)
    np.testing.assert_allclose(r, 7.0, atol=1e-12)


def test_edge_tip_path_follows_the_straight_joint_motions(paper_robot):
    waypoints = np.array([[0.0, 0.0, 0.0, 0.0], [0.4, 0.0, 0.6, 0.0], [0.4, 0.5, 0.6, 0.0]])
    path = edge_tip_path(paper_robot, waypoints, step=0.01)
    np.testing.assert_allclose(path[0], tip(paper_robot, waypoints[0]), atol=1e-12)
    np.testing.assert_allclose(path[-1], tip(paper_robot, waypoints[-1]), atol=1e-12)
    mid = tip(paper_robot, 0.5 * (waypoints[0] + waypoints[1]))
    assert np.min(np.linalg.norm(path - mid, axis=1)) < 1.0


def test_motion_samples_split_the_frames_between_approach_and_tracking(double):
    scenario, plans, tracking = double
    trajectory = trajectory_of(plans[0])
    motion = motion_samples(trajectory, tracking, 30)
    assert len(motion) == 30 and motion.angles.shape == (30, 4)
    assert motion.phase.count("approach") == 20 and motion.phase.count("tracking") == 10
    assert np.all(np.diff(motion.t) > 0)
    np.testing.assert_allclose(motion.angles[:20], trajectory.angles(motion.t[:20]))
    assert motion.t[19] == pytest.approx(trajectory.duration)
    # tracking frames are stored samples, shown as they are, the last one included
    stored = np.asarray(tracking["trajectory"]["angles"])
    np.testing.assert_array_equal(motion.angles[-1], stored[-1])
    for q in motion.angles[20:]:
        assert np.min(np.abs(stored - q).max(axis=1)) == 0.0
    alone = motion_samples(trajectory, None, 7)
    assert len(alone) == 7 and set(alone.phase) == {"approach"}


# --------------------------------------------------------------------------------------------
# Figures: form
# --------------------------------------------------------------------------------------------

DRAW = {
    "scene": lambda s, p, t: figures.scene_figure(s, p),
    "attitude": lambda s, p, t: figures.attitude_figure(s, p),
    "cables": lambda s, p, t: figures.cable_figure(s, p),
    "smoothed": lambda s, p, t: figures.smoothed_figure(s, p[0]),
    "clearance": lambda s, p, t: figures.clearance_figure(s, p),
    "tracking": lambda s, p, t: figures.tracking_figure(s, t),
}


@pytest.fixture(scope="module")
def drawn(double):
    scenario, plans, tracking = double
    return {name: draw(scenario, plans, tracking) for name, draw in DRAW.items()}


@pytest.mark.parametrize("name", list(DRAW))
def test_figures_are_agg_figures_without_pyplot(drawn, name):
    fig = drawn[name]
    assert isinstance(fig, Figure)
    assert type(fig.canvas).__name__ == "FigureCanvasAgg"
    assert fig.canvas.manager is None  # not a pyplot figure: no window, nothing global


def _tick_labels(fig: Figure) -> set[int]:
    ids = set()
    for ax in fig.axes:
        for axis in ax._axis_map.values():
            for tick in axis.get_major_ticks() + axis.get_minor_ticks():
                ids.update((id(tick.label1), id(tick.label2)))
    return ids


@pytest.mark.parametrize("name", list(DRAW))
def test_nothing_is_drawn_outside_the_canvas(drawn, name):
    fig = drawn[name]
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    width, height = fig.get_size_inches()
    # everything drawn (ticks inside the view limits, labels, titles, legends)
    box = fig.get_tightbbox(renderer)
    assert box.x0 >= -0.01 and box.y0 >= -0.01, box
    assert box.x1 <= width + 0.01 and box.y1 <= height + 0.01, box
    # and every title, axis label and legend text on its own
    ticks = _tick_labels(fig)
    texts = [t for t in fig.findobj(Text)
             if t.get_visible() and t.get_text().strip() and id(t) not in ticks]  # fmt: skip
    assert len(texts) >= 5
    w, h = fig.canvas.get_width_height()
    for text in texts:
        extent = text.get_window_extent(renderer)
        assert extent.x0 >= -1 and extent.y0 >= -1, text.get_text()
        assert extent.x1 <= w + 1 and extent.y1 <= h + 1, text.get_text()


@pytest.mark.parametrize("name", ["attitude", "cables", "smoothed", "clearance", "tracking"])
def test_legends_beside_the_plots_do_not_cover_them(drawn, name):
    fig = drawn[name]
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    flat = [ax for ax in fig.axes if ax.name != "3d"]
    # figure legends, or (smoothed, clearance) axes legends anchored outside their axes
    legends = list(fig.legends) or [ax.get_legend() for ax in flat if ax.get_legend()]
    assert legends
    for legend in legends:
        box = legend.get_window_extent(renderer)
        for ax in flat:
            assert not box.overlaps(ax.get_window_extent(renderer)), (name, ax.get_title())


@pytest.mark.parametrize("name", list(DRAW))
def test_every_axis_says_its_unit(drawn, name):
    for ax in drawn[name].axes:
        labels = [ax.get_xlabel(), ax.get_ylabel()]
        if ax.name == "3d":
            labels.append(ax.get_zlabel())
            assert labels == ["x [mm]", "y [mm]", "z [mm]"]
            continue
        assert ax.get_ylabel().endswith(("[rad]", "[mm]"))
        # shared x axes label only the bottom panel
        if ax.get_xlabel():
            assert ax.get_xlabel() in ("iteration", "time [s]")


@pytest.mark.parametrize("name", ["scene", "tracking"])
def test_3d_scales_are_equal(drawn, name):
    (ax,) = [ax for ax in drawn[name].axes if ax.name == "3d"]
    ranges = np.array([np.ptp(ax.get_xlim3d()), np.ptp(ax.get_ylim3d()), np.ptp(ax.get_zlim3d())])
    aspect = np.asarray(ax.get_box_aspect())
    np.testing.assert_allclose(aspect / aspect.max(), ranges / ranges.max(), rtol=1e-9)


@pytest.mark.parametrize("name", list(DRAW))
def test_png_and_svg_files(drawn, name, tmp_path):
    fig = drawn[name]
    png, svg = figures.save(fig, tmp_path / name)
    with Image.open(png) as image:
        assert image.format == "PNG"
        expected = tuple(round(v * figures.DPI) for v in fig.get_size_inches())
        assert image.size == expected
        pixels = np.asarray(image.convert("RGB"))
    assert colors(pixels) > 300  # not blank, not flat
    assert np.mean(np.any(pixels < 200, axis=-1)) > 0.01  # some ink
    text = svg.read_text(encoding="utf-8")
    assert text.lstrip().startswith("<?xml") and "<svg" in text
    label = {"scene": "x [mm]", "tracking": "x [mm]", "attitude": "[rad]", "cables": "[mm]"}
    assert label.get(name, "[s]") in text  # text stays text (svg.fonttype none)
    assert min(png.stat().st_size, svg.stat().st_size) > 10_000


# --------------------------------------------------------------------------------------------
# Figures: content
# --------------------------------------------------------------------------------------------


def test_scene_shows_spheres_envelopes_poses_and_both_tip_paths(double, drawn):
    scenario, plans, _ = double
    (ax,) = drawn["scene"].axes
    surfaces = [c for c in ax.collections if isinstance(c, Poly3DCollection)]
    wires = [c for c in ax.collections if isinstance(c, Line3DCollection)]
    assert len(surfaces) == len(scenario.scene.obstacles) == 2
    assert len(wires) == 2
    labels = [t.get_text() for t in drawn["scene"].legends[0].get_texts()]
    assert any(label.startswith("tip path, BAS-APF (reached") for label in labels)
    assert any(label.startswith("tip path, traversal APF (local minimum") for label in labels)
    assert "envelope D + d" in labels and "obstacle (radius D)" in labels
    # the tip path lines end where the plans' last waypoints put the tip
    ends = {tuple(np.round(tip(scenario.robot, p["waypoints"][-1]), 6)) for p in plans}
    drawn_ends = set()
    for line in ax.get_lines():
        x, y, z = line.get_data_3d()
        if len(x) > 1:
            drawn_ends.add(tuple(np.round([x[-1], y[-1], z[-1]], 6)))
    assert ends <= drawn_ends
    # limits hold both envelopes and the robot
    for obstacle in scenario.scene.obstacles:
        reach = obstacle.radius + scenario.robot.body_radius
        for axis, c in zip((ax.get_xlim3d(), ax.get_ylim3d(), ax.get_zlim3d()), obstacle.center,
                           strict=True):  # fmt: skip
            assert axis[0] <= c - reach and c + reach <= axis[1]


def test_attitude_figure_is_a_step_plot_of_the_waypoints(double, drawn):
    _, plans, _ = double
    fig = drawn["attitude"]
    assert len(fig.axes) == 2
    for ax, record in zip(fig.axes, plans, strict=True):
        lines = ax.get_lines()
        assert [line.get_label() for line in lines] == [
            r"$\beta_1$", r"$\gamma_1$", r"$\beta_2$", r"$\gamma_2$"
        ]  # fmt: skip
        waypoints = np.asarray(record["waypoints"])
        stamps = np.asarray(record["history"]["iteration"])
        for j, line in enumerate(lines):
            assert line.get_drawstyle() == "steps-post"
            np.testing.assert_array_equal(line.get_xdata(), [*stamps, record["iterations"]])
            np.testing.assert_array_equal(line.get_ydata(), [*waypoints[:, j], waypoints[-1, j]])


def test_cable_figure_has_every_cable_labelled(double, drawn):
    scenario, plans, _ = double
    for ax, record in zip(drawn["cables"].axes, plans, strict=True):
        lines = ax.get_lines()
        assert [line.get_label() for line in lines] == [
            f"segment {i}, cable {m}" for i in (1, 2) for m in (1, 2, 3, 4)
        ]
        changes = cable_length_changes(scenario.robot, np.asarray(record["waypoints"]))
        for c, line in enumerate(lines):
            np.testing.assert_allclose(line.get_ydata()[:-1], changes[:, c], atol=1e-12)
    handles = drawn["cables"].legends[0].legend_handles
    styles = {(h.get_color(), h.get_linestyle()) for h in handles}
    assert len(styles) == 8  # every cable tells apart from the others


def test_smoothed_figure_matches_the_record(double, drawn):
    _, plans, _ = double
    top, bottom = drawn["smoothed"].axes
    sampled = plans[0]["trajectory"]
    curves = [line for line in top.get_lines() if line.get_linestyle() != "None"]
    assert len(curves) == 4
    for j, line in enumerate(curves):
        t, y = line.get_xdata(), line.get_ydata()
        np.testing.assert_allclose(np.interp(sampled["t"], t, y),
                                   np.asarray(sampled["angles"])[:, j], atol=2e-3)  # fmt: skip
    changes = np.asarray(sampled["cable_length_changes"])
    for c, line in enumerate(bottom.get_lines()[:8]):
        np.testing.assert_allclose(line.get_ydata()[[0, -1]], changes[[0, -1], c], atol=1e-9)


def test_clearance_figure_matches_the_scene(double, drawn):
    scenario, plans, _ = double
    (ax,) = drawn["clearance"].axes
    by_label = {line.get_label(): line for line in ax.get_lines()}
    bas = next(line for label, line in by_label.items() if label.startswith("BAS-APF (min"))
    # the curve is the scene's clearance of the exact trajectory at the figure's own times
    t = np.asarray(bas.get_xdata())
    q = trajectory_of(plans[0]).angles(t)
    sampled = np.asarray(scenario.scene.clearance(scenario.robot, q))
    np.testing.assert_allclose(bas.get_ydata(), sampled, atol=1e-9)
    assert np.min(bas.get_ydata()) > 0
    assert "BAS-APF, obstacle 1" in by_label and "BAS-APF, obstacle 2" in by_label
    assert by_label["contact (clearance 0)"].get_ydata()[0] == 0


def test_tracking_errors_against_the_paper_line(double, drawn):
    scenario, _, tracking = double
    t, error = figures.tracking_errors(tracking)
    # the line of paper eq. 21, from the scenario, not from the record's reference points
    goal = np.asarray(scenario.goal.position)
    reference = goal + np.outer(t, [0.0, 0.0, -2.85])
    tips = np.asarray(tracking["trajectory"]["tip"])
    np.testing.assert_allclose(error, tips - reference, atol=1e-9)
    assert np.linalg.norm(error, axis=1).max() == pytest.approx(tracking["max_error_mm"], abs=1e-9)
    ax = drawn["tracking"].axes[1]
    lines = {line.get_label(): line for line in ax.get_lines()}
    for a, name in enumerate("xyz"):
        np.testing.assert_allclose(lines[f"{name} error"].get_ydata(), error[:, a])
    assert abs(lines["bound ±0.2 mm"].get_ydata()[0]) == pytest.approx(0.2)


def test_figures_cope_with_a_plan_without_history_or_obstacles():
    scenario = load_scenario("paper-single")
    empty = dataclasses.replace(scenario, scene=type(scenario.scene)())
    record = saved(plan_record(plan_scenario(empty, "bas-apf", 0)))
    record["history"] = {}
    for draw in (figures.attitude_figure, figures.cable_figure, figures.scene_figure,
                 figures.clearance_figure):  # fmt: skip
        assert isinstance(draw(empty, [record]), Figure)
    (ax,) = figures.attitude_figure(empty, [record]).axes
    assert list(ax.get_lines()[0].get_xdata()[:3]) == [0, 1, 2]  # waypoint index instead
