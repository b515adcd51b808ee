"""Drawing a robot on an insertion stage (SPEC §14): the shaft, a tube from (0, 0, min) to
the segments' base (0, 0, s), in the figures, the animation and the viewer; the insertion s
[mm] in a panel of its own in the per-joint figures.

The stage's foot is below the base plane here (min = -40 mm), so that a drawing which still
started the robot at the origin would not reach it.
"""

from __future__ import annotations

import json

import matplotlib
import numpy as np
import pytest
from click.testing import CliRunner

matplotlib.use("Agg")

from contiplan.cli import main  # noqa: E402
from contiplan.io.records import read_plan  # noqa: E402
from contiplan.robot.kinematics import Robot  # noqa: E402
from contiplan.viz import (  # noqa: E402
    RING_POINTS,
    SHAFT_LINES,
    backbone,
    motion_samples,
    shaft_outline,
)
from tests.checks import insertion_demo  # noqa: E402

LOW = -40.0


@pytest.fixture(scope="module")
def stage_plan(tmp_path_factory):
    folder = tmp_path_factory.mktemp("stage-viz")
    path = folder / "demo.toml"
    path.write_text(insertion_demo(LOW))
    result = CliRunner().invoke(main, ["plan", str(path), "--json"])
    assert result.exit_code == 0, result.output
    plan = folder / "plan.json"
    plan.write_text(result.stdout)
    scenario, record, trajectory = read_plan(plan)
    assert record["status"] == "reached"
    return plan, scenario, record, trajectory


def lines_3d(fig):
    """Every 3-D line drawn in a figure, as (n, 3) arrays."""
    out = []
    for ax in fig.axes:
        for line in ax.lines:
            if hasattr(line, "get_data_3d"):
                out.append(np.column_stack(line.get_data_3d()))
    return out


def shaft_lines(lines, s, tol=1e-9):
    """The drawn lines on the z axis from the stage's foot up to s."""
    return [
        p for p in lines
        if np.abs(p[:, :2]).max() < tol and p[:, 2].min() == pytest.approx(LOW)
        and p[:, 2].max() >= s - tol
    ]  # fmt: skip


def test_backbone_and_shaft_geometry():
    robot = Robot((100.0, 100.0), 5, 5.0, 4.0, insertion=(LOW, 150.0))
    q = np.array([[30.0, 0.4, 0.2, -0.3, 1.0], [LOW, 0.0, 0.0, 0.0, 0.0]])
    line = backbone(robot, q)
    np.testing.assert_allclose(line[0, :2], [[0, 0, LOW], [0, 0, 30.0]])
    np.testing.assert_allclose(line[1, :2], [[0, 0, LOW], [0, 0, LOW]])
    assert line[1, -1, 2] == pytest.approx(LOW + 200.0)  # straight, on top of the shaft
    walls = shaft_outline(robot, q)
    assert walls.shape == (2, 2 + SHAFT_LINES, RING_POINTS, 3)
    np.testing.assert_allclose(walls[0, 0, :, 2], LOW)
    np.testing.assert_allclose(walls[0, 1, :, 2], 30.0)
    np.testing.assert_allclose(np.hypot(walls[..., 0], walls[..., 1]), 5.0)
    lines = walls[0, 2:]
    np.testing.assert_allclose(lines[:, [0, -1], 2], [[LOW, 30.0]] * SHAFT_LINES)
    plain = Robot((100.0, 100.0), 5, 5.0, 4.0)
    assert shaft_outline(plain, np.zeros((3, 4))).shape == (3, 0, RING_POINTS, 3)
    np.testing.assert_array_equal(backbone(plain, np.zeros(4))[0], [0.0, 0.0, 0.0])


def test_scene_figure_draws_the_shaft(stage_plan):
    from contiplan.viz import figures

    _, scenario, record, trajectory = stage_plan
    fig = figures.scene_figure(scenario, [record])
    final_s = float(trajectory.angles(trajectory.duration)[0])
    drawn = lines_3d(fig)
    assert shaft_lines(drawn, final_s), "no line runs along the shaft from z = min to s"
    # the wire tube: rings of radius d at the foot and at the final base
    rings = [p for p in drawn if len(p) == RING_POINTS and np.ptp(p[:, 2]) < 1e-9
             and np.allclose(np.hypot(p[:, 0], p[:, 1]), 5.0)]  # fmt: skip
    heights = sorted({round(float(p[0, 2]), 6) for p in rings})
    assert heights[0] == pytest.approx(LOW)
    assert min(abs(h - final_s) for h in heights) < 1e-5
    z_low = fig.axes[0].get_zlim()[0]
    assert z_low <= LOW - 5.0  # the axes hold the shaft with its radius


def test_per_joint_figures_plot_s_on_its_own_axis(stage_plan):
    from contiplan.viz import figures

    _, scenario, record, trajectory = stage_plan
    waypoints = np.asarray(record["waypoints"])
    for fig, x_of in (
        (figures.attitude_figure(scenario, [record, record]), "iteration"),
        (figures.smoothed_figure(scenario, record, trajectory), "time"),
    ):
        stage_axes = [ax for ax in fig.axes if ax.get_ylabel() == "insertion s [mm]"]
        angle_axes = [ax for ax in fig.axes if ax.get_ylabel() == "attitude angle [rad]"]
        assert stage_axes and angle_axes, x_of
        for ax in angle_axes:  # no millimetres among the radians
            for line in ax.lines:
                assert (
                    np.abs(np.asarray(line.get_ydata(), dtype=float)).max(initial=0) <= np.pi + 1e-9
                )
        for ax in stage_axes:
            s = np.asarray(ax.lines[0].get_ydata(), dtype=float)
            assert s.max() == pytest.approx(waypoints[:, 0].max(), rel=0.05)
    attitude = figures.attitude_figure(scenario, [record])
    s = np.asarray(
        next(ax for ax in attitude.axes if ax.get_ylabel() == "insertion s [mm]")
        .lines[0].get_ydata(), dtype=float,
    )  # fmt: skip
    np.testing.assert_allclose(s[:-1], waypoints[:, 0])
    for fig in (figures.cable_figure(scenario, [record]),
                figures.clearance_figure(scenario, [record])):  # fmt: skip
        assert fig.axes


def test_viewer_and_animation_draw_the_shaft(stage_plan, tmp_path):
    from contiplan.viz.animation import write_animation
    from contiplan.viz.viewer import scene_view

    _, scenario, record, trajectory = stage_plan
    motion = motion_samples(trajectory, None, 6)
    fig = scene_view(scenario, [record], motion)
    last = fig.frames[-1]
    names = [trace.name for trace in last.data]
    assert names == ["robot", "spacer disks", "tip trace", "insertion shaft"]
    assert len(last.traces) == 4
    robot_z = np.asarray(last.data[0].z, dtype=float)
    assert robot_z[0] == pytest.approx(LOW)
    assert robot_z[1] == pytest.approx(float(motion.angles[-1, 0]))
    shaft_z = np.array([z for z in last.data[3].z if z is not None], dtype=float)
    assert shaft_z.min() == pytest.approx(LOW)
    assert shaft_z.max() == pytest.approx(float(motion.angles[-1, 0]))
    written = write_animation(scenario, motion, tmp_path / "anim", record["waypoints"], mp4=False)
    assert written[0].read_bytes()[:6] in (b"GIF89a", b"GIF87a")


def test_plot_command_redraws_a_stage_plan(stage_plan, tmp_path):
    plan, *_ = stage_plan
    result = CliRunner().invoke(main, ["plot", str(plan), "--out", str(tmp_path / "figs")])
    assert result.exit_code == 0, result.output
    names = {p.name for p in (tmp_path / "figs").glob("*.png")}
    assert {"scene.png", "attitude-angles.png", "smoothed-trajectory.png"} <= names


def test_a_robot_without_a_stage_draws_as_before():
    from contiplan.io.scenario_files import load_scenario
    from contiplan.viz.viewer import scene_view

    scenario = load_scenario("paper-single")
    q = np.asarray(scenario.start, dtype=float)
    assert len(backbone(scenario.robot, q)) == 2 * 24 + 1
    record = {"planner": "bas-apf", "status": "reached", "waypoints": [q.tolist()]}
    from contiplan.planning.trajectory import rebuild

    motion = motion_samples(rebuild([0.0, 1.0], np.array([q, q]), "quintic-blend"), None, 3)
    fig = scene_view(scenario, [record], motion)
    assert [t.name for t in fig.frames[0].data] == ["robot", "spacer disks", "tip trace"]
    json.dumps(fig.to_plotly_json(), default=str)  # serialisable as before
