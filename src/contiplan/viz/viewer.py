"""The interactive report page: one self-contained HTML file (plotly.js inlined, no CDN).

:func:`scene_view` builds a plotly 3-D figure of a scenario: spherical obstacles and their
``D + d`` envelopes, the other shapes (:func:`contiplan.viz.shapes.plotly_traces`), the
goal, each planner's tip path, and the robot moving along the motion of
:func:`contiplan.viz.motion_samples`, one plotly frame per motion sample, with play/pause
buttons and a time slider. :func:`page` lays out a report page: a results table, then per
scenario the 3-D view, the figures (PNG embedded as base64, so the page needs no other file
to show them; SVG linked), the animation and the data files.
"""

from __future__ import annotations

import base64
import html
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import plotly.graph_objects as go
import plotly.io as pio
from numpy.typing import NDArray
from plotly.offline import get_plotlyjs

from contiplan.io.scenario import Scenario
from contiplan.viz import (
    Motion,
    backbone,
    disk_rings,
    edge_tip_path,
    planner_label,
    shaft_outline,
    sphere,
)
from contiplan.viz.shapes import plotly_traces

#: Trace colours (CSS), matching the matplotlib figures.
PLANNER_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd")
OBSTACLE_COLOR = "#b22222"
ROBOT_COLOR = "#000080"
TRACE_COLOR = "#2ca02c"
#: Time between frames when playing [ms].
FRAME_MS = 80


def _gapped(polylines: NDArray[np.float64]) -> tuple[list, list, list]:
    """Polylines (L, P, 3) as one x, y, z list each, separated by None (plotly's line gaps)."""
    xs: list = []
    ys: list = []
    zs: list = []
    for line in polylines:
        xs += line[:, 0].tolist() + [None]
        ys += line[:, 1].tolist() + [None]
        zs += line[:, 2].tolist() + [None]
    return xs, ys, zs


def _surface(x: NDArray, y: NDArray, z: NDArray, opacity: float, name: str, show: bool) -> Any:
    return go.Surface(
        x=x, y=y, z=z, surfacecolor=np.zeros_like(z), opacity=opacity, name=name,
        colorscale=[[0.0, OBSTACLE_COLOR], [1.0, OBSTACLE_COLOR]], showscale=False,
        showlegend=show, legendgroup=name, hoverinfo="skip",
    )  # fmt: skip


def _robot_traces(robot: Any, q: NDArray, trace_tips: NDArray) -> list[Any]:
    """The moving traces at configuration q: backbone, disk rings, tip trace, and on an
    insertion stage the shaft's wire tube (:func:`contiplan.viz.shaft_outline`)."""
    line = backbone(robot, q)
    rings = disk_rings(robot, q)
    rx, ry, rz = _gapped(rings)
    shaft = []
    if robot.stage:
        sx, sy, sz = _gapped(shaft_outline(robot, q))
        shaft = [go.Scatter3d(x=sx, y=sy, z=sz, mode="lines", name="insertion shaft",
                              line={"color": ROBOT_COLOR, "width": 3}, opacity=0.6,
                              connectgaps=False)]  # fmt: skip
    return [
        go.Scatter3d(x=line[:, 0], y=line[:, 1], z=line[:, 2], mode="lines",
                     line={"color": ROBOT_COLOR, "width": 7}, name="robot"),
        go.Scatter3d(x=rx, y=ry, z=rz, mode="lines", line={"color": ROBOT_COLOR, "width": 3},
                     name="spacer disks", connectgaps=False),
        go.Scatter3d(x=trace_tips[:, 0], y=trace_tips[:, 1], z=trace_tips[:, 2],
                     mode="lines", line={"color": TRACE_COLOR, "width": 5}, name="tip trace"),
        *shaft,
    ]  # fmt: skip


def frame_name(index: int) -> str:
    """The name of the plotly frame showing motion sample ``index``."""
    return f"frame-{index}"


def scene_view(scenario: Scenario, plans: Sequence[dict[str, Any]], motion: Motion) -> Any:
    """A plotly figure of the scene with the robot animated along ``motion``.

    Args:
        scenario: the scenario (robot, obstacles, goal).
        plans: plan records; each planner's tip path along its waypoints is drawn.
        motion: the animated samples; frame k (named :func:`frame_name` ``(k)``) shows
            sample k, and the slider is labelled with its time [s].

    Everything that stands still (obstacles, shapes, goal, tip paths) is in the figure's
    data once; the frames carry only the moving robot traces (three, four with an insertion
    stage's shaft).
    """
    robot, scene = scenario.robot, scenario.scene
    data: list[Any] = []
    for m, obstacle in enumerate(scene.obstacles):
        data.append(_surface(*sphere(obstacle.center, obstacle.radius, 30), 1.0,
                             "obstacle (radius D)", m == 0))  # fmt: skip
        data.append(_surface(*sphere(obstacle.center, obstacle.radius + robot.body_radius, 30),
                             0.15, "envelope D + d", m == 0))  # fmt: skip
    data += plotly_traces(scene.shapes, OBSTACLE_COLOR)
    goal = np.asarray(scenario.goal.position, dtype=float)
    data.append(go.Scatter3d(x=[goal[0]], y=[goal[1]], z=[goal[2]], mode="markers",
                             marker={"symbol": "diamond", "size": 7, "color": "gold",
                                     "line": {"color": "black", "width": 1}},
                             name="goal P_ta"))  # fmt: skip
    start = backbone(robot, np.asarray(scenario.start, dtype=float))
    data.append(go.Scatter3d(x=start[:, 0], y=start[:, 1], z=start[:, 2], mode="lines",
                             line={"color": "gray", "width": 4}, opacity=0.5,
                             name="robot at start"))  # fmt: skip
    for j, record in enumerate(plans):
        path = edge_tip_path(robot, record["waypoints"])
        data.append(go.Scatter3d(
            x=path[:, 0], y=path[:, 1], z=path[:, 2], mode="lines",
            line={"color": PLANNER_COLORS[j % len(PLANNER_COLORS)], "width": 4,
                  "dash": "solid" if j == 0 else "dash"},
            name=f"tip path, {planner_label(record['planner'])} ({record['status']})",
        ))  # fmt: skip
    tips = backbone(robot, motion.angles)[:, -1, :]
    first = _robot_traces(robot, motion.angles[0], tips[:1])
    moving = list(range(len(data), len(data) + len(first)))
    data += first

    frames = [
        go.Frame(name=frame_name(k), traces=moving,
                 data=_robot_traces(robot, motion.angles[k], tips[: k + 1]))
        for k in range(len(motion))
    ]  # fmt: skip
    steps = [
        {"method": "animate", "label": f"{motion.t[k]:.1f}",
         "args": [[frame_name(k)], {"mode": "immediate", "frame": {"duration": 0, "redraw": True},
                                    "transition": {"duration": 0}}]}
        for k in range(len(motion))
    ]  # fmt: skip
    play = {"frame": {"duration": FRAME_MS, "redraw": True}, "fromcurrent": True,
            "transition": {"duration": 0}, "mode": "immediate"}  # fmt: skip
    pause = {"frame": {"duration": 0, "redraw": False}, "mode": "immediate",
             "transition": {"duration": 0}}  # fmt: skip
    axis = {"backgroundcolor": "#f4f4f4", "gridcolor": "#d0d0d0", "showbackground": True}
    layout = go.Layout(
        template="plotly_white",
        height=800,
        margin={"l": 0, "r": 0, "t": 40, "b": 110},  # the buttons and slider go below
        title={"text": f"{scenario.name}: drag to rotate, scroll to zoom, play or scrub",
               "x": 0.02},  # fmt: skip
        scene={
            "aspectmode": "data",  # equal scales on x, y, z
            "xaxis": {"title": {"text": "x [mm]"}, **axis},
            "yaxis": {"title": {"text": "y [mm]"}, **axis},
            "zaxis": {"title": {"text": "z [mm]"}, **axis},
            "camera": {"eye": {"x": 1.5, "y": -2.3, "z": 0.45}},
        },
        legend={"x": 0.0, "y": 1.0, "bgcolor": "rgba(255,255,255,0.8)"},
        updatemenus=[{
            "type": "buttons", "direction": "left", "x": 0.0, "y": 0.0, "xanchor": "left",
            "yanchor": "top", "pad": {"t": 10, "r": 10}, "showactive": False,
            "buttons": [{"label": "▶ play", "method": "animate", "args": [None, play]},
                        {"label": "❚❚ pause", "method": "animate", "args": [[None], pause]}],
        }],
        sliders=[{
            "active": 0, "x": 0.18, "len": 0.8, "y": 0.0, "yanchor": "top",
            "pad": {"t": 10}, "steps": steps,
            "currentvalue": {"prefix": "t [s] = ", "visible": True},
        }],
    )  # fmt: skip
    return go.Figure(data=data, layout=layout, frames=frames)


@dataclass(frozen=True)
class FigureLink:
    """A figure on the page: caption, the PNG (embedded) and other files (linked)."""

    caption: str
    png: Path
    links: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class Section:
    """One scenario on the page.

    Attributes:
        title: heading.
        view: the plotly figure of :func:`scene_view`, or None.
        figures: the figures to show.
        media: relative paths of the animation files (a ``.gif`` is shown, others linked).
        files: link text -> relative path of the data files.
        notes: lines of text (plain) shown under the heading.
    """

    title: str
    view: Any | None
    figures: Sequence[FigureLink]
    media: Sequence[str] = ()
    files: dict[str, str] = field(default_factory=dict)
    notes: Sequence[str] = ()


_CSS = """
body { font-family: system-ui, -apple-system, Segoe UI, Roboto, sans-serif; margin: 0 auto;
       max-width: 1400px; padding: 1em 2em; color: #222; }
h1 { font-size: 1.7em; } h2 { margin-top: 2em; border-bottom: 2px solid #ddd; }
table { border-collapse: collapse; margin: 1em 0; }
th, td { border: 1px solid #ccc; padding: 0.3em 0.7em; text-align: right; }
th { background: #f0f0f0; } td.text { text-align: left; white-space: nowrap; }
.reached { color: #186a1e; font-weight: 600; } .failed { color: #a51c1c; font-weight: 600; }
.figures { display: grid; grid-template-columns: repeat(auto-fill, minmax(560px, 1fr));
           gap: 1.2em; }
figure { margin: 0; } figure img { width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.9em; color: #444; }
.media { display: flex; gap: 1em; flex-wrap: wrap; align-items: flex-start; }
.media img { max-width: 560px; width: 100%; border: 1px solid #ddd; }
.view { border: 1px solid #ddd; }
"""


def _png_data(path: Path) -> str:
    return "data:image/png;base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def _section_html(section: Section, index: int) -> str:
    esc = html.escape
    parts = [f'<section id="s{index}"><h2>{esc(section.title)}</h2>']
    parts += [f"<p>{esc(line)}</p>" for line in section.notes]
    if section.view is not None:
        # the plotly.js bundle is in the page's head once; here only the figure and its frames
        div = pio.to_html(section.view, include_plotlyjs=False, full_html=False,
                          div_id=f"view{index}", auto_play=False,
                          config={"responsive": True, "displaylogo": False})  # fmt: skip
        parts.append(f'<div class="view">{div}</div>')
    if section.media:
        parts.append('<h3>Animation</h3><div class="media">')
        for rel in section.media:
            if rel.endswith(".gif"):
                parts.append(f'<img src="{esc(rel)}" alt="animation of the motion">')
        parts.append("</div><p>" + " ".join(
            f'<a href="{esc(rel)}">{esc(Path(rel).suffix[1:].upper())}</a>'
            for rel in section.media) + "</p>")  # fmt: skip
    if section.figures:
        parts.append('<h3>Figures</h3><div class="figures">')
        for fig in section.figures:
            links = " ".join(f'<a href="{esc(rel)}">{esc(text)}</a>'
                             for text, rel in fig.links.items())  # fmt: skip
            parts.append(
                f'<figure><img src="{_png_data(fig.png)}" alt="{esc(fig.caption)}">'
                f"<figcaption>{esc(fig.caption)} {links}</figcaption></figure>"
            )
        parts.append("</div>")
    if section.files:
        items = "".join(f'<li><a href="{esc(rel)}">{esc(text)}</a></li>'
                        for text, rel in section.files.items())  # fmt: skip
        parts.append(f"<h3>Files</h3><ul>{items}</ul>")
    parts.append("</section>")
    return "\n".join(parts)


def results_table(rows: Sequence[dict[str, Any]]) -> str:
    """An HTML table of result rows (see :func:`contiplan.viz.report.summary_rows`)."""
    columns = [
        ("scenario", "scenario", None), ("planner", "planner", None),
        ("status", "status", None), ("iterations", "iterations", "{:d}"),
        ("planning_time_ms", "planning time [ms]", "{:.2f}"),
        ("tip_error_mm", "tip error [mm]", "{:.3f}"),
        ("min_clearance_mm", "min clearance [mm]", "{:.3f}"),
        ("tip_path_mm", "tip path [mm]", "{:.1f}"),
        ("tracking_max_error_mm", "tracking max error [mm]", "{:.3f}"),
        ("sim_max_error_mm", "physics: tip drift under gravity [mm]", "{:.2f}"),
        ("sim_contacts", "physics: contacts", "{:d}"),
        ("sim_compensated_max_error_mm", "physics, compensated: tip drift [mm]", "{:.2f}"),
        ("sim_compensated_contacts", "physics, compensated: contacts", "{:d}"),
    ]  # fmt: skip
    head = "".join(f"<th>{html.escape(title)}</th>" for _, title, _ in columns)
    body = []
    for row in rows:
        cells = []
        for key, _, fmt in columns:
            value = row.get(key)
            if value is None:
                cells.append("<td>–</td>")
            elif fmt is None:
                css = f' class="text {value}"' if key == "status" else ' class="text"'
                cells.append(f"<td{css}>{html.escape(str(value))}</td>")
            else:
                cells.append(f"<td>{fmt.format(value)}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def page(title: str, rows: Sequence[dict[str, Any]], sections: Sequence[Section]) -> str:
    """The whole report page as one HTML document, plotly.js inlined once in the head."""
    needs_plotly = any(s.view is not None for s in sections)
    script = f"<script>{get_plotlyjs()}</script>" if needs_plotly else ""
    body = "\n".join(_section_html(s, i) for i, s in enumerate(sections))
    contents = ""
    if len(sections) > 1:
        links = " · ".join(f'<a href="#s{i}">{html.escape(s.title)}</a>'
                           for i, s in enumerate(sections))  # fmt: skip
        contents = f"<p>Scenarios: {links}</p>"
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{html.escape(title)}</title>"
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<style>{_CSS}</style>{script}</head>\n<body>"
        f"<h1>{html.escape(title)}</h1>"
        "<p>Units: millimetres, radians, seconds. Made by contiplan from saved results.</p>"
        f"{results_table(rows)}\n{contents}\n{body}\n</body></html>\n"
    )


def frames_in(document: str) -> list[dict[str, Any]]:
    """The plotly frames embedded in a page made by :func:`page` (all views, in order).

    Reads the argument of each ``Plotly.addFrames(...)`` call that plotly's ``to_html``
    writes; used to check that a page animates what it should.
    """
    frames: list[dict[str, Any]] = []
    decoder = json.JSONDecoder()
    marker = "Plotly.addFrames("
    start = document.find(marker)
    while start >= 0:
        begin = document.index("[", start)
        value, end = decoder.raw_decode(document, begin)
        frames += value
        start = document.find(marker, end)
    return frames
