"""The robot moving along its trajectory among the obstacles: GIF (and MP4 with ffmpeg).

Frames come from :func:`contiplan.viz.motion_samples`: the smoothed approach rebuilt from the
plan record, then, when a track record is given, the motion along the tracking line. The
scene (obstacles, envelopes, the other shapes, goal, the planned tip path) is drawn once;
each frame moves the robot's backbone and disks and extends the tip trace. The GIF is
written with matplotlib's PillowWriter; the MP4 with its FFMpegWriter, only when ``ffmpeg``
is on PATH.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import matplotlib as mpl
import numpy as np
from matplotlib.animation import FFMpegWriter, PillowWriter
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from contiplan.io.scenario import Scenario
from contiplan.viz import (
    Motion,
    backbone,
    disk_rings,
    edge_tip_path,
    scene_bounds,
    shaft_outline,
    sphere,
)
from contiplan.viz.figures import (
    GOAL_COLOR,
    OBSTACLE_COLOR,
    ROBOT_COLOR,
    STYLE,
    equal_axes,
)
from contiplan.viz.shapes import draw_matplotlib

#: Size [in] and resolution [dpi] of the frames: 720 x 720 pixels.
FRAME_SIZE = (7.5, 7.5)
FRAME_DPI = 96
#: Frames per second of the files.
FPS = 12


def has_ffmpeg() -> bool:
    """True when an ``ffmpeg`` executable is on PATH (MP4 output needs it)."""
    return shutil.which(str(mpl.rcParams["animation.ffmpeg_path"])) is not None


def _frame_figure(
    scenario: Scenario, motion: Motion, planned: Any | None
) -> tuple[Figure, Any, list[Any]]:
    """The frame figure, its 3-D axes with what stands still, and the shapes' legend
    handles."""
    robot, scene = scenario.robot, scenario.scene
    fig = Figure(figsize=FRAME_SIZE, dpi=FRAME_DPI, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(projection="3d")
    for obstacle in scene.obstacles:
        ax.plot_surface(*sphere(obstacle.center, obstacle.radius, 18), color=OBSTACLE_COLOR,
                        alpha=0.85, linewidth=0, shade=True)  # fmt: skip
        ax.plot_wireframe(*sphere(obstacle.center, obstacle.radius + robot.body_radius, 14),
                          color=OBSTACLE_COLOR, alpha=0.12, linewidth=0.6)  # fmt: skip
    # the artists are made once; every grabbed frame renders them again (matplotlib has no
    # static layer under a 3-D axes), which a 22k-triangle mesh does in a fraction of a second
    handles = draw_matplotlib(ax, scene.shapes, OBSTACLE_COLOR)
    goal = np.asarray(scenario.goal.position, dtype=float)
    ax.scatter(*goal, marker="*", s=200, color=GOAL_COLOR, edgecolor="black", depthshade=False)
    clouds = [backbone(robot, motion.angles).reshape(-1, 3), goal[None]]
    if planned is not None:
        ax.plot(planned[:, 0], planned[:, 1], planned[:, 2], color="tab:blue", lw=1, alpha=0.4)
        clouds.append(planned)
    low, high = scene_bounds(robot, scene, *clouds)
    equal_axes(ax, low, high, zoom=0.85)
    ax.view_init(elev=18.0, azim=-62.0)
    return fig, ax, handles


def write_animation(
    scenario: Scenario,
    motion: Motion,
    stem: str | Path,
    planned_waypoints: Any | None = None,
    mp4: bool | None = None,
    fps: int = FPS,
) -> list[Path]:
    """Render the motion and write ``stem.gif`` (and ``stem.mp4``); the paths written.

    Args:
        scenario: the scenario (robot, obstacles, goal).
        motion: the frames (:func:`contiplan.viz.motion_samples`).
        stem: output path without suffix.
        planned_waypoints: the planner's waypoints (n, dof); their tip path is drawn
            faintly for reference.
        mp4: write an MP4 too; default: when ffmpeg is on PATH.
        fps: frames per second.
    """
    stem = Path(stem)
    robot = scenario.robot
    mp4 = has_ffmpeg() if mp4 is None else mp4
    planned = None if planned_waypoints is None else edge_tip_path(robot, planned_waypoints)
    lines = backbone(robot, motion.angles)  # (F, P, 3)
    rings = disk_rings(robot, motion.angles)  # (F, N*k, R, 3)
    walls = shaft_outline(robot, motion.angles)  # (F, L, R, 3); L = 0 without a stage
    tips = lines[:, -1, :]
    with mpl.rc_context(STYLE):
        fig, ax, shape_handles = _frame_figure(scenario, motion, planned)
        body = ax.plot([], [], [], color=ROBOT_COLOR, lw=3)[0]
        disks = [ax.plot([], [], [], color=ROBOT_COLOR, lw=1.2, alpha=0.8)[0]
                 for _ in range(rings.shape[1])]  # fmt: skip
        shaft = [ax.plot([], [], [], color=ROBOT_COLOR, lw=1.0, alpha=0.6)[0]
                 for _ in range(walls.shape[1])]  # fmt: skip
        trace = ax.plot([], [], [], color="tab:green", lw=2)[0]
        title = ax.set_title(" ")
        handles = [
            Line2D([], [], color=ROBOT_COLOR, lw=3, label="robot"),
            Line2D([], [], color="tab:green", lw=2, label="tip trace"),
            Line2D([], [], color="tab:blue", lw=1, alpha=0.5, label="planned tip path"),
        ]
        if scenario.scene.obstacles or not shape_handles:
            handles.append(Line2D([], [], color=OBSTACLE_COLOR, lw=6, label="obstacle"))
        handles += shape_handles
        fig.legend(handles=handles, loc="outside lower center",
                   ncols=4 if len(handles) <= 4 else 2, fontsize=10)  # fmt: skip
        writers: list[tuple[Any, Path]] = [(PillowWriter(fps=fps), stem.with_suffix(".gif"))]
        if mp4:
            # yuv420p and even pixel sizes: the MP4 plays in browsers and common players
            writers.append((FFMpegWriter(fps=fps, codec="libx264",
                                         extra_args=["-pix_fmt", "yuv420p"]),
                            stem.with_suffix(".mp4")))  # fmt: skip
        for writer, path in writers:
            with writer.saving(fig, str(path), FRAME_DPI):
                for f in range(len(motion)):
                    body.set_data_3d(lines[f, :, 0], lines[f, :, 1], lines[f, :, 2])
                    for line, ring in zip(disks, rings[f], strict=True):
                        line.set_data_3d(ring[:, 0], ring[:, 1], ring[:, 2])
                    for line, wall in zip(shaft, walls[f], strict=True):
                        line.set_data_3d(wall[:, 0], wall[:, 1], wall[:, 2])
                    trace.set_data_3d(tips[: f + 1, 0], tips[: f + 1, 1], tips[: f + 1, 2])
                    title.set_text(f"{scenario.name}: {motion.phase[f]}, t = {motion.t[f]:6.2f} s")
                    writer.grab_frame()
                    if f == 0:  # the layout is the first frame's: laying it out again
                        fig.set_layout_engine("none")  # every frame took a third of it
    return [path for _, path in writers]
