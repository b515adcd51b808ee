"""How each obstacle shape is drawn: its drawable geometry, and two renderers.

:func:`drawing` maps a shape of :mod:`contiplan.scene.shapes` to a :class:`Drawing` (a surface of
polygons, points, or both), with one function per shape class registered by type: this is
the one place that knows the shape classes. :func:`draw_matplotlib` (figures, animations)
and :func:`plotly_traces` (viewer pages) render any :class:`Drawing`, so neither asks which
shape it draws. Spheres stay :class:`contiplan.scene.obstacles.Obstacle`, drawn with their ``D + d``
envelope by the figures themselves.

Importing this module imports neither matplotlib nor plotly: each renderer imports its
library when called.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from functools import singledispatch
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from contiplan.scene.meshes import Mesh, tube_surface
from contiplan.scene.point_clouds import PointCloud
from contiplan.scene.shapes import Box, Capsule, Shape, Tube

#: Most points of a point cloud drawn; larger clouds are subsampled (evenly through their
#: stored order) and their label says so.
MAX_CLOUD_POINTS = 20_000
#: Vertices around a capsule, and rings of vertices per hemispherical cap.
CAPSULE_AROUND = 24
CAPSULE_RINGS = 8
#: matplotlib collections with more elements than this are rasterized in vector files (an
#: SVG of a 22k-triangle mesh would be megabytes of paths); the PNG is the same either way.
RASTERIZE_ABOVE = 2_000
#: Edge colour of faceted surfaces (boxes) in matplotlib.
EDGE_COLOR = "black"

#: The eight corners of a box as signs along its axes; corner index = 4 sx + 2 sy + sz, with
#: s = 1 for +.
BOX_SIGNS = np.array(list(itertools.product((-1.0, 1.0), repeat=3)))
#: The six faces of a box, corner indices counter-clockwise seen from outside (-x, +x, -y,
#: +y, -z, +z).
BOX_FACES = np.array([[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4],
                      [1, 5, 7, 3]])  # fmt: skip


def _empty_points() -> NDArray[np.float64]:
    return np.zeros((0, 3))


def _empty_faces() -> NDArray[np.int64]:
    return np.zeros((0, 3), dtype=np.int64)


@dataclass(frozen=True, eq=False)
class Drawing:
    """What to draw of one shape, library-neutral.

    Attributes:
        label: the legend text (shapes with equal labels share one legend entry).
        vertices: surface vertices [mm], shape (V, 3).
        faces: convex polygons as vertex indices, shape (F, k), k >= 3, counter-clockwise
            seen from outside; (0, 3) when the shape has no surface to draw.
        points: points [mm] drawn as markers, shape (n, 3); (0, 3) when none.
        faceted: flat faces with visible edges (a box), rather than a smooth surface.
    """

    label: str
    vertices: NDArray[np.float64] = field(default_factory=_empty_points)
    faces: NDArray[np.int64] = field(default_factory=_empty_faces)
    points: NDArray[np.float64] = field(default_factory=_empty_points)
    faceted: bool = False

    @property
    def polygons(self) -> NDArray[np.float64]:
        """The faces' corners [mm], shape (F, k, 3)."""
        return self.vertices[self.faces]

    def triangles(self) -> NDArray[np.int64]:
        """The faces cut into triangles (fans from each face's first corner), shape
        (F (k - 2), 3), same orientation."""
        k = self.faces.shape[1]
        return np.concatenate([self.faces[:, [0, j, j + 1]] for j in range(1, k - 1)])


@singledispatch
def drawing(shape: Shape) -> Drawing:
    """The :class:`Drawing` of a shape; a shape class without a registered drawing is drawn
    as its bounding box, and labelled so."""
    lo, hi = (np.asarray(v, dtype=float) for v in shape.bounds())
    center, half = (lo + hi) / 2.0, np.maximum((hi - lo) / 2.0, 1e-9)
    name = getattr(shape, "shape", type(shape).__name__)
    return Drawing(f"{name} (drawn as its bounding box)", center + BOX_SIGNS * half, BOX_FACES,
                   faceted=True)  # fmt: skip


def _basis(axis: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray]:
    """A right-handed orthonormal frame (u, v, w) with u along ``axis`` (+z if it is 0)."""
    length = float(np.linalg.norm(axis))
    u = axis / length if length > 1e-12 else np.array([0.0, 0.0, 1.0])
    helper = np.eye(3)[int(np.argmin(np.abs(u)))]
    v = np.cross(u, helper)
    v /= np.linalg.norm(v)
    return u, v, np.cross(u, v)


@drawing.register
def capsule_drawing(shape: Capsule) -> Drawing:
    """A capsule: the tube around a-b closed by two hemispheres, as triangles whose vertices
    all lie on the surface (distance ``radius`` from the segment)."""
    a, b, r = np.asarray(shape.a), np.asarray(shape.b), shape.radius
    u, v, w = _basis(b - a)
    # polar angle from u: pi..pi/2 on the cap around a, pi/2..0 on the cap around b; the
    # two equator rings bound the cylinder between them
    theta = np.concatenate([np.linspace(np.pi, np.pi / 2, CAPSULE_RINGS + 1),
                            np.linspace(np.pi / 2, 0.0, CAPSULE_RINGS + 1)])  # fmt: skip
    centers = np.repeat(np.array([a, b]), CAPSULE_RINGS + 1, axis=0)
    phi = np.linspace(0.0, 2.0 * np.pi, CAPSULE_AROUND, endpoint=False)
    radial = np.cos(phi)[:, None] * v + np.sin(phi)[:, None] * w  # (A, 3)
    ring = np.cos(theta)[:, None, None] * u + np.sin(theta)[:, None, None] * radial  # (R, A, 3)
    vertices = (centers[:, None, :] + r * ring).reshape(-1, 3)
    n_around = CAPSULE_AROUND
    i, j = np.meshgrid(np.arange(len(theta) - 1), np.arange(n_around), indexing="ij")
    p00 = (i * n_around + j).ravel()
    p01 = (i * n_around + (j + 1) % n_around).ravel()
    p10, p11 = p00 + n_around, p01 + n_around
    faces = np.concatenate([np.stack([p00, p01, p11], axis=1), np.stack([p00, p11, p10], axis=1)])
    corners = vertices[faces]
    area = np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]),
                          axis=1)  # fmt: skip
    return Drawing("capsule", vertices, faces[area > 1e-9 * r * r])


@drawing.register
def tube_drawing(shape: Tube) -> Drawing:
    """A corridor: the lumen's wall, rings of ``radius`` around the centerline's points (each
    ring square to the centerline there), joined into triangles."""
    first = shape.centerline[1] - shape.centerline[0]
    _, normal, _ = _basis(first)
    vertices, faces = tube_surface(shape.centerline, shape.radius, CAPSULE_AROUND, normal)
    return Drawing("tube (free corridor)", vertices, faces)


@drawing.register
def box_drawing(shape: Box) -> Drawing:
    """A box: its eight corners (``center + R (s * half_extents)``) and six quadrilaterals."""
    local = BOX_SIGNS * np.asarray(shape.half_extents)
    corners = np.asarray(shape.center) + local @ shape.matrix.T
    return Drawing("box", corners, BOX_FACES, faceted=True)


@drawing.register
def mesh_drawing(shape: Mesh) -> Drawing:
    """A mesh: its own vertices and triangles."""
    name = f"mesh {Path(shape.source).name}" if shape.source else "mesh"
    return Drawing(f"{name} ({len(shape.faces):,} triangles)", shape.vertices, shape.faces)


@drawing.register
def cloud_drawing(shape: PointCloud, limit: int = MAX_CLOUD_POINTS) -> Drawing:
    """A point cloud: its points, at most ``limit`` of them (evenly spaced through the
    stored order, so the same every time); the label gives how many were drawn."""
    name = f"point cloud {Path(shape.source).name}" if shape.source else "point cloud"
    count = len(shape.points)
    if count <= limit:
        return Drawing(f"{name} ({count:,} points)", points=shape.points)
    index = np.unique(np.linspace(0, count - 1, limit).round().astype(np.int64))
    label = f"{name} (subsampled, {len(index):,} of {count:,} points)"
    return Drawing(label, points=shape.points[index])


def drawings(shapes: Iterable[Shape]) -> list[Drawing]:
    """The drawing of each shape, in order."""
    return [drawing(shape) for shape in shapes]


def draw_matplotlib(ax: Any, shapes: Sequence[Shape], color: str, alpha: float = 0.85) -> list[Any]:
    """Draw the shapes on a matplotlib 3-D axes; one legend handle per distinct label.

    Surfaces become one shaded ``Poly3DCollection`` each (a 22k-triangle mesh draws in a
    fraction of a second), points one ``scatter``; either is rasterized in vector files
    when it has more than :data:`RASTERIZE_ABOVE` elements.
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    handles: dict[str, Any] = {}
    for shown in drawings(shapes):
        if len(shown.faces):
            # shading needs real colours: no edge colour at all for smooth surfaces
            edges = {"edgecolors": EDGE_COLOR, "linewidths": 0.6} if shown.faceted else {
                "linewidths": 0.0}  # fmt: skip
            surface = Poly3DCollection(shown.polygons, shade=True, facecolors=color,
                                       alpha=alpha, **edges)  # fmt: skip
            surface.set_rasterized(len(shown.faces) > RASTERIZE_ABOVE)
            ax.add_collection3d(surface, autolim=False)
            handles.setdefault(shown.label, Patch(facecolor=color, alpha=alpha, label=shown.label,
                                                  edgecolor=EDGE_COLOR if shown.faceted
                                                  else "none"))  # fmt: skip
        if len(shown.points):
            p = shown.points
            ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=1.5, color=color, alpha=0.6, linewidths=0,
                       depthshade=False, rasterized=len(p) > RASTERIZE_ABOVE)  # fmt: skip
            handles.setdefault(shown.label, Line2D([], [], ls="none", marker=".", color=color,
                                                   markersize=6, label=shown.label))  # fmt: skip
    return list(handles.values())


def plotly_traces(shapes: Sequence[Shape], color: str, opacity: float = 1.0) -> list[Any]:
    """plotly traces of the shapes: a ``Mesh3d`` per surface (polygons cut into triangles,
    float32 vertices), a ``Scatter3d`` of markers per point set; one legend entry per
    distinct label (its traces share a legend group, so a click hides them all)."""
    import plotly.graph_objects as go

    traces: list[Any] = []
    labelled: set[str] = set()
    for shown in drawings(shapes):
        common = {"name": shown.label, "legendgroup": shown.label, "hoverinfo": "name"}
        if len(shown.faces):
            v = shown.vertices.astype(np.float32)
            t = shown.triangles().astype(np.int32)
            traces.append(go.Mesh3d(x=v[:, 0], y=v[:, 1], z=v[:, 2], i=t[:, 0], j=t[:, 1],
                                    k=t[:, 2], color=color, opacity=opacity,
                                    flatshading=shown.faceted,
                                    showlegend=shown.label not in labelled, **common))  # fmt: skip
            labelled.add(shown.label)
        if len(shown.points):
            p = shown.points.astype(np.float32)
            traces.append(go.Scatter3d(x=p[:, 0], y=p[:, 1], z=p[:, 2], mode="markers",
                                       marker={"size": 1.5, "color": color},
                                       showlegend=shown.label not in labelled,
                                       **common))  # fmt: skip
            labelled.add(shown.label)
    return traces
