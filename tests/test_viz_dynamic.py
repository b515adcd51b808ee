"""contiplan.viz.dynamic: the figures of a closed-loop run among moving obstacles.

Checked against the run and independent computations: the frames are executed samples at
about ``fps`` per simulated second; the viewer has one plotly frame per frame with each
moving sphere centred where ``Obstacle.center_at`` puts it at that frame's time and the
robot where the run had it; the clearance series matches a direct numpy computation and the
run's audited minimum; the files are valid (GIF frame count and size, PNG size).
"""

from __future__ import annotations

import base64
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from contiplan.bench.dynamic_suites import DynamicSuiteSpec, generate_dynamic
from contiplan.dynamic.closed_loop import run_dynamic
from contiplan.errors import InputError
from contiplan.robot.backbone import backbone_samples
from contiplan.viz import backbone
from contiplan.viz import dynamic as dyn
from contiplan.viz.animation import FRAME_DPI, FRAME_SIZE
from contiplan.viz.figures import DPI, SIZE_WIDE
from contiplan.viz.viewer import frame_name, frames_in

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")

#: Frames drawn by the tests (a full run draws about 10 per simulated second).
FRAMES = 8


@pytest.fixture(scope="module")
def run():
    """A generated dynamic scenario (standing and moving spheres) and its closed-loop run."""
    scenario = generate_dynamic(DynamicSuiteSpec(), 1, 31)[0]
    result = run_dynamic(scenario)
    assert scenario.scene.moving and not all(o.moving for o in scenario.scene.obstacles)
    assert len(result.times) > 100
    return scenario, result


@pytest.fixture(scope="module")
def written(run, tmp_path_factory):
    """The three files written for the run with FRAMES frames: (folder, names)."""
    scenario, result = run
    folder = tmp_path_factory.mktemp("dynamic")
    return folder, dyn.write_dynamic_figures(folder, scenario, result, frames=FRAMES)


def decoded(values) -> np.ndarray:
    """Coordinates as plotly's JSON holds them: a list, or a base64 typed array."""
    if isinstance(values, dict):
        raw = np.frombuffer(base64.b64decode(values["bdata"]), dtype=values["dtype"])
        shape = values.get("shape")
        if isinstance(shape, str):
            shape = [int(s) for s in shape.split(",")]
        return raw.reshape(shape) if shape else raw
    return np.array([np.nan if v is None else v for v in values], dtype=float)


def points_of(trace: dict) -> np.ndarray:
    """A trace's points [mm], shape (P, 3), gaps dropped."""
    xyz = np.stack([decoded(trace[a]).reshape(-1) for a in "xyz"], axis=-1).astype(float)
    return xyz[~np.isnan(xyz).any(axis=1)]


# --------------------------------------------------------------------------------------------
# Imports and frames
# --------------------------------------------------------------------------------------------


def test_importing_the_module_imports_no_plotting_library():
    code = (
        "import sys, contiplan.viz.dynamic;"
        "print(sorted(m for m in ('matplotlib', 'plotly') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_frames_are_about_fps_per_simulated_second_first_and_last_included():
    times = np.arange(0.0, 10.0 + 1e-9, 0.01)
    index = dyn.frame_indices(times, fps=10)
    assert len(index) == 101 and index[0] == 0 and index[-1] == len(times) - 1
    np.testing.assert_allclose(np.diff(times[index]), 0.1, atol=0.011)
    assert len(dyn.frame_indices(times, fps=4)) == 41
    assert len(dyn.frame_indices(times, frames=7)) == 7
    assert np.all(np.diff(dyn.frame_indices(times, frames=7)) > 0)


def test_long_runs_are_capped_and_short_ones_keep_every_sample():
    long = np.arange(0.0, 60.0, 0.01)
    assert len(dyn.frame_indices(long, fps=10)) == dyn.MAX_FRAMES
    short = np.array([0.0, 0.01, 0.02])
    np.testing.assert_array_equal(dyn.frame_indices(short, frames=50), [0, 1, 2])
    np.testing.assert_array_equal(dyn.frame_indices(short[:1]), [0])


@pytest.mark.parametrize(("fps", "frames", "field"), [(0, None, "fps"), (10, 0, "frames")])
def test_bad_frame_counts_name_the_argument(fps, frames, field):
    with pytest.raises(InputError) as error:
        dyn.frame_indices(np.arange(10.0), fps, frames)
    assert error.value.field == field


def test_frame_obstacles_are_where_center_at_puts_them(run):
    scenario, result = run
    clearance = np.zeros(len(result.times))
    shown = dyn.dynamic_frames(scenario, result, clearance, frames=FRAMES)
    assert len(shown) == FRAMES
    np.testing.assert_array_equal(shown.t, result.times[shown.index])
    for k, t in enumerate(shown.t):
        for m, obstacle in enumerate(scenario.scene.obstacles):
            np.testing.assert_allclose(shown.centers[k, m], obstacle.center_at(t), atol=1e-12)
    travel = np.linalg.norm(shown.centers[-1] - shown.centers[0], axis=-1)
    moving = np.array([o.moving for o in scenario.scene.obstacles])
    assert np.all(travel[moving] > 10.0) and np.all(travel[~moving] == 0.0)


# --------------------------------------------------------------------------------------------
# Clearance
# --------------------------------------------------------------------------------------------


def test_clearance_series_is_the_distance_to_the_obstacles_where_they_were(run):
    scenario, result = run
    robot, scene = scenario.robot, scenario.scene
    series = dyn.clearance_series(robot, scene, result.times, result.angles)
    assert series.shape == result.times.shape
    for i in np.linspace(0, len(result.times) - 1, 9).round().astype(int):
        points = backbone_samples(robot, result.angles[i], 8)  # (P, 3)
        centers = np.array([o.center_at(result.times[i]) for o in scene.obstacles])
        gaps = np.linalg.norm(points[:, None, :] - centers, axis=-1) - scene.radii
        assert series[i] == pytest.approx(gaps.min() - robot.body_radius, abs=1e-9)


def test_clearance_minimum_agrees_with_the_runs_audited_minimum(run):
    scenario, result = run
    standing, moving = dyn.clearance_parts(scenario, result)
    total = np.minimum(standing, moving)
    full = dyn.clearance_series(scenario.robot, scenario.scene, result.times, result.angles)
    np.testing.assert_allclose(total, full, atol=1e-12)
    # the audit samples the same motion more densely: its minimum is at most ours, and
    # between 10 ms samples the clearance cannot dip much below them
    assert result.min_clearance_mm - 1e-9 <= total.min() <= result.min_clearance_mm + 0.5


def test_clearance_figure_draws_the_series_zero_and_the_goal_time(run):
    scenario, result = run
    parts = dyn.clearance_parts(scenario, result)
    fig = dyn.clearance_figure(scenario, result, parts)
    (ax,) = fig.axes
    lines = {line.get_label(): line for line in ax.get_lines()}
    main = next(line for label, line in lines.items() if label.startswith("clearance"))
    np.testing.assert_allclose(main.get_xdata(), result.times)
    np.testing.assert_allclose(main.get_ydata(), np.minimum(*parts))
    assert list(lines["contact (clearance 0)"].get_ydata()) == [0.0, 0.0]
    goal = next(line for label, line in lines.items() if label.startswith("goal reached"))
    assert result.time_to_goal_s is not None
    assert goal.get_xdata()[0] == pytest.approx(result.times[0] + result.time_to_goal_s)
    assert ax.get_xlim()[1] > goal.get_xdata()[0]  # the goal line is inside the plot
    assert "[mm]" in ax.get_ylabel() and "[s]" in ax.get_xlabel()


# --------------------------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------------------------


def test_the_three_files_are_written_and_valid(written):
    folder, names = written
    assert names == ["animation.gif", "clearance.png", "viewer.html"]
    assert sorted(p.name for p in folder.iterdir()) == sorted(names)  # no temporary left
    with Image.open(folder / "animation.gif") as gif:
        assert gif.format == "GIF" and gif.n_frames == FRAMES
        assert gif.size == tuple(round(s * FRAME_DPI) for s in FRAME_SIZE)
        gif.seek(0)
        first = np.asarray(gif.convert("RGB")).astype(int)
        gif.seek(FRAMES - 1)
        last = np.asarray(gif.convert("RGB")).astype(int)
    assert np.abs(first - last).sum(axis=-1).astype(bool).mean() > 0.005  # it moves
    with Image.open(folder / "clearance.png") as png:
        assert png.format == "PNG" and png.size == tuple(round(s * DPI) for s in SIZE_WIDE)


def test_viewer_has_one_frame_per_frame_with_obstacles_at_their_positions(run, written):
    scenario, result = run
    folder, _ = written
    document = (folder / "viewer.html").read_text(encoding="utf-8")
    assert "<script src=" not in document and "Plotly.newPlot" in document  # inlined
    frames = frames_in(document)
    index = dyn.frame_indices(result.times, frames=FRAMES)
    assert [f["name"] for f in frames] == [frame_name(k) for k in range(FRAMES)]
    moving = [m for m, o in enumerate(scenario.scene.obstacles) if o.moving]
    for k, frame in enumerate(frames):
        i = index[k]
        traces = {trace["name"]: trace for trace in frame["data"]}
        for m in moving:
            obstacle = scenario.scene.obstacles[m]
            surface = points_of(traces[dyn.moving_trace_name(m)])
            distance = np.linalg.norm(surface - obstacle.center_at(result.times[i]), axis=1)
            np.testing.assert_allclose(distance, obstacle.radius, atol=1e-3)
        body = points_of(traces["robot"])
        np.testing.assert_allclose(body, backbone(scenario.robot, result.angles[i]), atol=1e-3)
        trail = points_of(traces["tip trace"])
        np.testing.assert_allclose(trail, result.tips[index[: k + 1]], atol=1e-3)
        assert f"t = {result.times[i]:6.2f} s" in frame["layout"]["title"]["text"]


def test_viewer_header_summarises_the_run(run, written):
    _, result = run
    folder, _ = written
    document = (folder / "viewer.html").read_text(encoding="utf-8")
    cycle = result.to_json()["cycle_time_s"]
    assert f"<td>{result.status}</td>" in document
    assert f"{result.time_to_goal_s:.2f} s" in document
    assert f"{result.min_clearance_mm:.3f} mm" in document
    assert f"{1e3 * cycle['p50']:.2f} / {1e3 * cycle['p99']:.2f} ms" in document


def test_foreign_files_are_not_replaced_and_nothing_is_written(run, tmp_path):
    scenario, result = run
    (tmp_path / "viewer.html").write_text("mine")
    with pytest.raises(InputError, match="not written by contiplan"):
        dyn.write_dynamic_figures(tmp_path, scenario, result, frames=2)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["viewer.html"]
    assert (tmp_path / "viewer.html").read_text() == "mine"
    with pytest.raises(InputError, match="existing folder"):
        dyn.write_dynamic_figures(tmp_path / "missing", scenario, result)
