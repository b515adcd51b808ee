"""Figures of a closed-loop run among moving obstacles, drawn after the run.

:func:`write_dynamic_figures` writes three files into a folder:

* ``animation.gif`` — the executed motion in 3-D: the robot at each frame, every obstacle
  where it was at that frame's time (moving ones in :data:`MOVING_COLOR`, standing ones in
  the figures' obstacle colour), the goal and the tip's trail so far;
* ``clearance.png`` — clearance [mm] of the executed motion against the obstacles where they
  were at each executed time, with contact (zero) and the time the goal was reached marked;
* ``viewer.html`` — a self-contained plotly page (plotly.js inlined, as
  :mod:`contiplan.viz.viewer` does) with the same frames behind a slider and a play button,
  under a summary of the run.

Frames are executed samples of the run (:func:`frame_indices`), never interpolated. Nothing
here plans or re-runs anything; matplotlib and plotly are imported inside the functions that
draw, so importing this module imports neither.
"""

from __future__ import annotations

import dataclasses
import html
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.dynamic.closed_loop import DynamicResult
from contiplan.errors import InputError
from contiplan.io import outputs as files
from contiplan.io.scenario import Scenario
from contiplan.planning.dense_check import sampled_clearance
from contiplan.robot.kinematics import Robot
from contiplan.scene.obstacles import Obstacle, Scene
from contiplan.viz import Motion, backbone, disk_rings, scene_bounds, shaft_outline, sphere

#: Frames per simulated second of the animation and the viewer (the GIF plays in real time).
FPS = 10
#: Most frames drawn when the caller does not ask for a number.
MAX_FRAMES = 150
#: Colour of the moving obstacles (matplotlib name, CSS); standing ones keep the figures' red.
MOVING_COLOR = "darkorange"
MOVING_CSS = "#ff8c00"
#: Colour of the goal-reached line (the figures' gold goal marker is too pale for a line).
GOAL_EDGE = "darkgoldenrod"
#: Grid points per side of a moving sphere (each frame carries one per moving obstacle).
MOVING_SPHERE_POINTS = 16
#: The files written, in order.
FILE_NAMES = ("animation.gif", "clearance.png", "viewer.html")


def frame_indices(times: ArrayLike, fps: int = FPS, frames: int | None = None) -> NDArray[np.intp]:
    """Indices (F,) of the executed samples shown as frames, increasing, first and last in.

    Targets evenly spaced in time — about ``fps`` per simulated second, at most
    :data:`MAX_FRAMES`, or exactly ``frames`` when given — each taken as the first executed
    sample at or after it; targets that land on the same sample count once.

    Args:
        times: executed times [s], shape (n,), non-decreasing.
        fps: frames per simulated second (> 0).
        frames: number of frames (>= 1) instead of ``fps``.
    """
    t = np.asarray(times, dtype=float).reshape(-1)
    if fps <= 0:
        raise InputError("fps", fps, "must be > 0")
    if frames is not None and frames < 1:
        raise InputError("frames", frames, "must be >= 1")
    if frames is None:
        frames = min(MAX_FRAMES, int(np.ceil((t[-1] - t[0]) * fps)) + 1)
    targets = np.linspace(t[0], t[-1], min(frames, len(t)))
    index = np.clip(np.searchsorted(t, targets, side="left"), 0, len(t) - 1)
    return np.unique(index)


def standing_and_moving(scene: Scene) -> tuple[Scene, Scene]:
    """The scene split in two: what never moves (the spheres without motion and every other
    shape), and the spheres that do."""
    return (Scene((o for o in scene.obstacles if not o.moving), scene.shapes),
            Scene(o for o in scene.obstacles if o.moving))  # fmt: skip


def clearance_series(
    robot: Robot, scene: Scene, times: ArrayLike, angles: ArrayLike
) -> NDArray[np.float64]:
    """Clearance [mm], shape (n,), of each executed sample against the obstacles where they were
    then: ``min |p - c(t)| - (D + d)`` over the sampled backbone points p and the obstacles
    (:func:`contiplan.planning.dense_check.sampled_clearance` on ``scene.at(t)``); +inf without
    obstacles.

    Args:
        robot: the robot.
        scene: the obstacles, with their motions.
        times: executed times [s], shape (n,).
        angles: executed configurations, shape (n, dof).
    """
    t = np.asarray(times, dtype=float).reshape(-1)
    q = np.atleast_2d(np.asarray(angles, dtype=float))
    at = [sampled_clearance(robot, scene.at(float(s)), q_s)[0] for s, q_s in zip(t, q, strict=True)]
    return np.asarray(at, dtype=float)


def clearance_parts(
    scenario: Scenario, result: DynamicResult
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`clearance_series` of the run, shape (n,) each, against the standing obstacles
    and against the moving ones; their elementwise minimum is the clearance against all."""
    standing, moving = standing_and_moving(scenario.scene)
    robot, t, q = scenario.robot, result.times, result.angles
    return clearance_series(robot, standing, t, q), clearance_series(robot, moving, t, q)


def obstacle_centers(scene: Scene, times: ArrayLike) -> NDArray[np.float64]:
    """Obstacle centres [mm], shape (F, M, 3), at times (F,) [s] (``Obstacle.center_at``)."""
    t = np.asarray(times, dtype=float).reshape(-1)
    centers = [[o.center_at(float(s)) for o in scene.obstacles] for s in t]
    return np.asarray(centers, dtype=float).reshape(len(t), len(scene.obstacles), 3)


@dataclass(frozen=True)
class DynamicFrames:
    """What the animation and the viewer show, one entry per frame.

    Attributes:
        index: the executed samples shown, shape (F,) (indices into the result's arrays).
        t: their times [s], shape (F,).
        angles: configurations, shape (F, dof).
        tips: tip positions [mm], shape (F, 3).
        centers: every obstacle's centre [mm] at each frame's time, shape (F, M, 3).
        clearance: clearance [mm] at each frame (:func:`clearance_series`), shape (F,).
        executed_tips: the whole executed tip path [mm], shape (n, 3); frame k's trail is
            ``executed_tips[: index[k] + 1]``.
    """

    index: NDArray[np.intp]
    t: NDArray[np.float64]
    angles: NDArray[np.float64]
    tips: NDArray[np.float64]
    centers: NDArray[np.float64]
    clearance: NDArray[np.float64]
    executed_tips: NDArray[np.float64]

    def __len__(self) -> int:
        return len(self.t)


def dynamic_frames(
    scenario: Scenario,
    result: DynamicResult,
    clearance: NDArray[np.float64],
    fps: int = FPS,
    frames: int | None = None,
) -> DynamicFrames:
    """The frames of a run (:func:`frame_indices`); ``clearance`` (n,) [mm] is the run's
    :func:`clearance_series`, of which the frames take theirs."""
    index = frame_indices(result.times, fps, frames)
    t = result.times[index]
    return DynamicFrames(index, t, result.angles[index], result.tips[index],
                         obstacle_centers(scenario.scene, t), clearance[index],
                         result.tips)  # fmt: skip


def view_bounds(
    scenario: Scenario, shown: DynamicFrames
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(low, high) corners [mm], shape (3,) each, of the drawn box: the robot over the frames,
    the goal, the standing shapes' bounds, and each sphere at the frames where it is within
    the robot's reach (a sphere flying far away would shrink the robot to a speck; the
    drawings clip it at the box)."""
    robot, scene = scenario.robot, scenario.scene
    radii = np.broadcast_to(scene.radii, shown.centers.shape[:2])
    reach = robot.total_length + robot.body_radius
    near = np.linalg.norm(shown.centers, axis=-1) - radii <= reach
    snapshots = Scene((Obstacle(tuple(c), r) for c, r in zip(shown.centers[near], radii[near],
                                                            strict=True)),
                      scene.shapes)  # fmt: skip
    goal = np.asarray(scenario.goal.position, dtype=float)[None]
    return scene_bounds(robot, snapshots, backbone(robot, shown.angles).reshape(-1, 3), goal)


def title_at(scenario: Scenario, t: float, clearance: float) -> str:
    """The title of the frame at time t [s] with its clearance [mm]."""
    return f"{scenario.name}: t = {t:6.2f} s, clearance {clearance:7.2f} mm"


# --------------------------------------------------------------------------------------------
# animation.gif (matplotlib)
# --------------------------------------------------------------------------------------------


def _animation_axes(scenario: Scenario, shown: DynamicFrames) -> tuple[Any, Any]:
    """The frame figure and its 3-D axes with what stands still, drawn once: the standing
    spheres, the shapes, the goal, the box and the legend."""
    from matplotlib.lines import Line2D

    from contiplan.viz.animation import FRAME_SIZE
    from contiplan.viz.figures import (
        GOAL_COLOR,
        OBSTACLE_COLOR,
        ROBOT_COLOR,
        _draw_obstacles,
        _figure,
        equal_axes,
    )
    from contiplan.viz.shapes import draw_matplotlib

    standing, _ = standing_and_moving(scenario.scene)
    fig = _figure(FRAME_SIZE)
    ax = fig.add_subplot(projection="3d")
    _draw_obstacles(ax, dataclasses.replace(scenario, scene=Scene(standing.obstacles)))
    shape_handles = draw_matplotlib(ax, standing.shapes, OBSTACLE_COLOR)
    goal = np.asarray(scenario.goal.position, dtype=float)
    ax.scatter(*goal, marker="*", s=200, color=GOAL_COLOR, edgecolor="black", depthshade=False)
    low, high = view_bounds(scenario, shown)
    equal_axes(ax, low, high, zoom=0.85)
    ax.view_init(elev=18.0, azim=-62.0)
    fig.legend(
        handles=[
            Line2D([], [], color=ROBOT_COLOR, lw=3, label="robot"),
            Line2D([], [], color="tab:green", lw=2, label="tip trail"),
            Line2D([], [], color=OBSTACLE_COLOR, lw=6, label="standing obstacle"),
            Line2D([], [], color=MOVING_COLOR, lw=6, label="moving obstacle"),
            Line2D(
                [],
                [],
                marker="*",
                color="none",
                markerfacecolor=GOAL_COLOR,
                markeredgecolor="black",
                markersize=12,
                label="goal",
            ),
            *shape_handles,
        ],  # fmt: skip
        loc="outside lower center",
        ncols=3,
        fontsize=10,
    )
    return fig, ax


def _draw_moving(ax: Any, scene: Scene, centers: NDArray, d: float) -> list[Any]:
    """The moving obstacles at centres (M, 3) [mm] (all obstacles' centres; standing ones
    are skipped): sphere D and faint envelope D + d, clipped at the box; the artists."""
    artists = []
    for obstacle, center in zip(scene.obstacles, centers, strict=True):
        if not obstacle.moving:
            continue
        artists.append(
            ax.plot_surface(
                *sphere(center, obstacle.radius, 18),
                color=MOVING_COLOR,
                alpha=0.85,
                linewidth=0,
                shade=True,
                axlim_clip=True,
            )
        )
        artists.append(ax.plot_wireframe(*sphere(center, obstacle.radius + d, 14),
                                         color=MOVING_COLOR, alpha=0.12, linewidth=0.6,
                                         axlim_clip=True))  # fmt: skip
    return artists


def write_animation(path: Path, scenario: Scenario, shown: DynamicFrames, fps: int = FPS) -> None:
    """Write the GIF of the frames to ``path`` (any suffix) with matplotlib's PillowWriter,
    at ``fps`` frames per second."""
    import matplotlib as mpl
    from matplotlib.animation import PillowWriter

    from contiplan.viz.animation import FRAME_DPI
    from contiplan.viz.figures import ROBOT_COLOR, STYLE

    robot = scenario.robot
    lines = backbone(robot, shown.angles)  # (F, P, 3)
    rings = disk_rings(robot, shown.angles)  # (F, N*k, R, 3)
    walls = shaft_outline(robot, shown.angles)  # (F, L, R, 3); L = 0 without a stage
    with mpl.rc_context(STYLE), tempfile.TemporaryDirectory() as work:
        fig, ax = _animation_axes(scenario, shown)
        body = ax.plot([], [], [], color=ROBOT_COLOR, lw=3)[0]
        disks = [ax.plot([], [], [], color=ROBOT_COLOR, lw=1.2, alpha=0.8)[0]
                 for _ in range(rings.shape[1])]  # fmt: skip
        shaft = [ax.plot([], [], [], color=ROBOT_COLOR, lw=1.0, alpha=0.6)[0]
                 for _ in range(walls.shape[1])]  # fmt: skip
        trail = ax.plot([], [], [], color="tab:green", lw=2)[0]
        title = ax.set_title(" ")
        # PillowWriter picks the format from the file's suffix: render to a .gif, then copy
        gif = Path(work) / "animation.gif"
        writer = PillowWriter(fps=fps)
        with writer.saving(fig, str(gif), FRAME_DPI):
            for f in range(len(shown)):
                moving = _draw_moving(ax, scenario.scene, shown.centers[f], robot.body_radius)
                body.set_data_3d(lines[f, :, 0], lines[f, :, 1], lines[f, :, 2])
                for line, ring in zip(disks, rings[f], strict=True):
                    line.set_data_3d(ring[:, 0], ring[:, 1], ring[:, 2])
                for line, wall in zip(shaft, walls[f], strict=True):
                    line.set_data_3d(wall[:, 0], wall[:, 1], wall[:, 2])
                trail.set_data_3d(*shown.executed_tips[: shown.index[f] + 1].T)
                title.set_text(title_at(scenario, shown.t[f], shown.clearance[f]))
                writer.grab_frame()
                # the layout is fixed by the first frame (the title keeps its width), and
                # the constrained layout would cost a second drawing of every frame
                fig.set_layout_engine("none")
                for artist in moving:
                    artist.remove()
        shutil.copyfile(gif, path)


# --------------------------------------------------------------------------------------------
# clearance.png (matplotlib)
# --------------------------------------------------------------------------------------------


def clearance_figure(
    scenario: Scenario, result: DynamicResult, parts: tuple[NDArray, NDArray]
) -> Any:
    """Clearance [mm] of the executed motion vs time [s] (a matplotlib Figure).

    The thick line is the clearance against all obstacles; thin ones against the standing
    and the moving obstacles alone (``parts``, :func:`clearance_parts`). Marked: contact
    (0), the lowest sample, the run's audited minimum (denser in time, so at most the lowest
    sample) and the time the goal was reached.
    """
    import matplotlib as mpl

    from contiplan.viz.figures import OBSTACLE_COLOR, SIZE_WIDE, STYLE, _figure

    t = result.times
    total = np.minimum(*parts)
    with mpl.rc_context(STYLE):
        fig = _figure(SIZE_WIDE)
        ax = fig.add_subplot()
        for part, label, color in zip(parts, ("standing", "moving"), (OBSTACLE_COLOR,
                                      MOVING_COLOR), strict=True):  # fmt: skip
            if np.isfinite(part).any():
                ax.plot(t, part, color=color, lw=1.2, alpha=0.8, label=f"to {label} obstacles")
        if np.isfinite(total).any():
            k = int(np.argmin(total))
            ax.plot(t, total, color="navy", label=f"clearance (lowest sample {total[k]:.2f} mm)")
            ax.plot(t[k], total[k], "v", color="navy", ms=9)
            ax.axhline(result.min_clearance_mm, color="gray", ls=":", lw=1.2,
                       label=f"audited minimum {result.min_clearance_mm:.2f} mm")  # fmt: skip
            # scaled to the clearance: where a part is far above it, it is not the limit
            top = float(total[np.isfinite(total)].max())
            ax.set_ylim(min(-2.0, float(total.min()) - 2.0), max(10.0, 1.15 * top))
        ax.axhline(0.0, color="red", lw=1.5, label="contact (clearance 0)")
        if result.time_to_goal_s is not None:
            ax.axvline(t[0] + result.time_to_goal_s, color=GOAL_EDGE, ls="--", lw=2,
                       label=f"goal reached, {result.time_to_goal_s:.2f} s")  # fmt: skip
        span = max(float(t[-1] - t[0]), 1.0)
        ax.set_xlim(t[0], t[-1] + 0.02 * span)  # a goal line at the end stays visible
        ax.set_xlabel("time [s]")
        ax.set_ylabel("clearance [mm]")
        ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5))
        ax.set_title(f"{scenario.name}: clearance of the executed motion ({result.status})")
    return fig


# --------------------------------------------------------------------------------------------
# viewer.html (plotly)
# --------------------------------------------------------------------------------------------


def moving_trace_name(index: int) -> str:
    """The legend name of moving obstacle ``index`` (its index in the scene)."""
    return f"moving obstacle {index}"


def _moving_surfaces(scene: Scene, centers: NDArray) -> list[Any]:
    """One plotly surface per moving obstacle, at centres (M, 3) [mm] (of all obstacles)."""
    import plotly.graph_objects as go

    out = []
    for m, (obstacle, center) in enumerate(zip(scene.obstacles, centers, strict=True)):
        if obstacle.moving:
            # float32 and no surfacecolor (the colour scale is one colour): each frame
            # carries every moving sphere, so their size is the page's
            x, y, z = np.asarray(sphere(center, obstacle.radius, MOVING_SPHERE_POINTS), np.float32)
            out.append(go.Surface(x=x, y=y, z=z, opacity=1.0,
                                  colorscale=[[0.0, MOVING_CSS], [1.0, MOVING_CSS]],
                                  showscale=False, name=moving_trace_name(m), hoverinfo="name",
                                  showlegend=True))  # fmt: skip
    return out


def _compact(trace: Any) -> Any:
    """A scatter trace with its coordinates rounded to 0.01 mm (gaps, None, kept): the
    frames' disk rings are long lists, written as JSON text."""
    for axis in "xyz":
        values = trace[axis]
        if isinstance(values, list | tuple):
            trace[axis] = [None if v is None else round(float(v), 2) for v in values]
        else:
            trace[axis] = np.asarray(values, dtype=np.float32)
    return trace


def viewer_figure(scenario: Scenario, shown: DynamicFrames) -> Any:
    """The plotly figure of the viewer: :func:`contiplan.viz.viewer.scene_view` of the
    standing obstacles and shapes (in its data once, in no frame) with the robot along the
    frames, plus each moving obstacle, drawn in every frame where it is at that frame's
    time. Frame k (named :func:`contiplan.viz.viewer.frame_name` ``(k)``) shows frame k; its
    title gives t and the clearance. The box is :func:`view_bounds`."""
    from contiplan.viz.viewer import scene_view

    standing, _ = standing_and_moving(scenario.scene)
    motion = Motion(shown.t, shown.angles, ("executed",) * len(shown))
    fig = scene_view(dataclasses.replace(scenario, scene=standing), [], motion)
    first = len(fig.data)
    fig.add_traces(_moving_surfaces(scenario.scene, shown.centers[0]))
    extra = list(range(first, len(fig.data)))
    frames = []
    for k, frame in enumerate(fig.frames):
        # backbone, disks, tip trail (and the shaft, on an insertion stage)
        robot = [_compact(trace) for trace in frame.data]
        frame.data = (*robot, *_moving_surfaces(scenario.scene, shown.centers[k]))
        frame.traces = [*frame.traces, *extra]
        frame.layout = {"title": {"text": title_at(scenario, shown.t[k], shown.clearance[k])}}
        frames.append(frame)
    fig.frames = frames
    low, high = view_bounds(scenario, shown)
    side = high - low
    axes = {f"{a}axis": {"range": [low[i], high[i]], "autorange": False}
            for i, a in enumerate("xyz")}  # fmt: skip
    ratio = dict(zip("xyz", side / side.max(), strict=True))
    fig.update_layout(title={"text": title_at(scenario, shown.t[0], shown.clearance[0])},
                      scene={"aspectmode": "manual", "aspectratio": ratio, **axes})  # fmt: skip
    return fig


def summary_lines(result: DynamicResult) -> list[tuple[str, str]]:
    """(label, value) rows of the run's summary: status, reason, time to goal, clearance,
    cycle time p50/p99, replans and the cycles per action."""
    cycle = result.to_json()["cycle_time_s"]
    to_goal = "—" if result.time_to_goal_s is None else f"{result.time_to_goal_s:.2f} s"
    actions = ", ".join(f"{name} {count}" for name, count in sorted(result.actions.items()))
    return [
        ("status", result.status),
        ("reason", result.reason or "—"),
        ("time to goal", to_goal),
        ("min clearance", f"{result.min_clearance_mm:.3f} mm"),
        ("cycle time p50 / p99", f"{1e3 * cycle['p50']:.2f} / {1e3 * cycle['p99']:.2f} ms"),
        ("replans", str(result.replans)),
        ("cycles per action", actions or "—"),
    ]


_CSS = """
body { font-family: system-ui, -apple-system, Segoe UI, Roboto, sans-serif; margin: 0 auto;
       max-width: 1400px; padding: 1em 2em; color: #222; }
table { border-collapse: collapse; margin: 1em 0; }
th, td { border: 1px solid #ccc; padding: 0.3em 0.7em; text-align: left; }
th { background: #f0f0f0; }
.view { border: 1px solid #ddd; }
"""


def viewer_page(scenario: Scenario, result: DynamicResult, figure: Any) -> str:
    """The viewer page, one HTML document: the summary, then the figure (plotly.js inlined in
    the head, as in :func:`contiplan.viz.viewer.page`: no CDN, no other file)."""
    import plotly.io as pio
    from plotly.offline import get_plotlyjs

    esc = html.escape
    rows = "".join(f"<tr><th>{esc(k)}</th><td>{esc(v)}</td></tr>" for k, v in summary_lines(result))
    config = {"responsive": True, "displaylogo": False}
    div = pio.to_html(figure, include_plotlyjs=False, full_html=False, div_id="view",
                      auto_play=False, config=config)  # fmt: skip
    title = f"{scenario.name}: closed loop among moving obstacles"
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{esc(title)}</title>"
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<style>{_CSS}</style><script>{get_plotlyjs()}</script></head>\n<body>"
        f"<h1>{esc(title)}</h1><table>{rows}</table>"
        "<p>Units: millimetres, radians, seconds. Standing obstacles red, moving ones orange, "
        "each where it was at the frame's time.</p>"
        f'<div class="view">{div}</div>\n</body></html>\n'
    )


# --------------------------------------------------------------------------------------------
# All three
# --------------------------------------------------------------------------------------------


def write_dynamic_figures(
    folder: Path,
    scenario: Scenario,
    result: DynamicResult,
    fps: int = FPS,
    frames: int | None = None,
    *,
    force: bool = False,
) -> list[str]:
    """Write :data:`FILE_NAMES` into the existing ``folder``, each atomically
    (:func:`contiplan.io.outputs.write_with`); their names.

    Args:
        folder: an existing folder.
        scenario: the scenario that was run (robot, obstacles with their motions, goal).
        result: the run (:func:`contiplan.dynamic.closed_loop.run_dynamic`).
        fps: frames per simulated second of the animation and the viewer.
        frames: number of frames instead (:func:`frame_indices`).
        force: replace files of these names that contiplan did not write.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError("folder", str(folder), "must be an existing folder")
    targets = [files.check_file(folder / name, "folder", force) for name in FILE_NAMES]
    from contiplan.viz.figures import DPI

    parts = clearance_parts(scenario, result)
    shown = dynamic_frames(scenario, result, np.minimum(*parts), fps, frames)
    gif, png, page = targets
    files.write_with(gif, lambda temp: write_animation(temp, scenario, shown, fps), force=True)
    figure = clearance_figure(scenario, result, parts)
    files.write_with(png, lambda temp: figure.savefig(temp, format="png", dpi=DPI), force=True)
    text = viewer_page(scenario, result, viewer_figure(scenario, shown))
    files.write_text(page, text, force=True)
    return list(FILE_NAMES)
