"""The scene's obstacles as MuJoCo geoms (SI units), one function per kind of obstacle.

:func:`obstacle_geoms` asks each obstacle for its geoms; :mod:`contiplan.sim.mjcf` writes
them into the MJCF whatever they are. Every geom stands for the obstacle's true surface, so a
contact means the body tube touches the obstacle, as with the spheres:

* a sphere (:class:`~contiplan.scene.obstacles.Obstacle`): a sphere geom of its radius D;
* a :class:`~contiplan.scene.shapes.Capsule`: a capsule geom ``fromto`` a to b (a sphere when
  ``a == b``);
* a :class:`~contiplan.scene.shapes.Box`: a box geom of its half extents, turned by its quaternion;
* a :class:`~contiplan.scene.shapes.Mesh`: MuJoCo collides a mesh as its convex hull, which is the
  mesh only when the mesh is convex. A convex closed mesh is one mesh geom (exact). Any other
  mesh is one flat pyramid per face (a convex mesh geom each, the way MuJoCo splits a height
  field into prisms): the face, and an apex under its centroid, inside a signed mesh, at the
  smaller of :data:`SHELL_MM` and half the face's inradius. The pyramids' outer faces are the
  mesh's surface and the pyramids lie inside the solid wherever its walls are thicker than
  the apex depth and its edges no sharper than 37 degrees (the centroid is at least 2/3 of
  the inradius from every edge, so a side of the pyramid dips at most atan(3/4); a prism's
  extruded corners, in contrast, would stick out of every edge sharper than a right angle).
  An unsigned surface's face gets an apex on either side, ``UNSIGNED_SHELL_MM / 2`` away, so
  contacts come at most that much early. Either way the mesh is hollow: a tube wholly inside
  a signed mesh, touching no face, makes no contact.
* a :class:`~contiplan.scene.shapes.PointCloud`: a sphere geom per point, of the cloud's radius, up
  to :data:`MAX_CLOUD_SPHERES`. A larger cloud is covered by that many larger spheres (the
  points grouped by the cells of a grid, each group's sphere centred in the box of its points
  and reaching all their balls), with an :class:`ApproximationWarning` that says how much
  larger: conservative (every ball is inside the covering), so contacts may come early,
  never late.
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from contiplan.scene.meshes import Mesh
from contiplan.scene.obstacles import Obstacle
from contiplan.scene.point_clouds import PointCloud
from contiplan.scene.shapes import Box, Capsule, Tube

#: Metres per millimetre (MuJoCo works in SI units here).
M = 1e-3
#: Greatest depth [mm] of the pyramid each face of a non-convex signed mesh becomes (inwards).
SHELL_MM = 1.0
#: Thickness [mm] of the double pyramid each face of an unsigned surface becomes.
UNSIGNED_SHELL_MM = 0.2
#: The most sphere geoms a point cloud becomes (beyond, larger covering spheres).
MAX_CLOUD_SPHERES = 5000
#: Relative tolerance of "the mesh is its convex hull" (volumes).
CONVEX_TOLERANCE = 1e-7


class ApproximationWarning(UserWarning):
    """The physics model represents an obstacle less exactly than the planner sees it."""


@dataclass(frozen=True, eq=False)
class Geom:
    """One MuJoCo geom of an obstacle, in metres, in the world frame.

    Attributes:
        type: the MuJoCo geom type: ``"sphere"``, ``"capsule"``, ``"box"`` or ``"mesh"``.
        size: MuJoCo's size parameters [m]: (radius,) for a sphere or a capsule given
            ``fromto``, the half extents for a box; empty for a mesh.
        pos: centre [m], shape (3,) (spheres and boxes).
        quat: orientation [w, x, y, z] of a box, or None.
        fromto: a capsule's end points [m], shape (6,), or None.
        vertices: a mesh geom's vertices [m], shape (V, 3), or None.
        faces: a mesh geom's faces (F, 3), or None to let MuJoCo take the convex hull of
            the vertices.
    """

    type: str
    size: tuple[float, ...] = ()
    pos: tuple[float, float, float] | None = None
    quat: tuple[float, float, float, float] | None = None
    fromto: tuple[float, ...] | None = None
    vertices: NDArray[np.float64] | None = None
    faces: NDArray[np.int64] | None = None


@functools.singledispatch
def obstacle_geoms(obstacle: Any) -> list[Geom]:
    """The geoms [m] that stand for an obstacle (a sphere or a shape) in the physics model."""
    raise TypeError(f"the physics model has no geoms for a {type(obstacle).__name__}")


@obstacle_geoms.register
def _tube(tube: Tube) -> list[Geom]:
    """None: a corridor's walls are everything outside it, which no finite set of geoms
    is; the physics model runs without them (warned)."""
    warnings.warn("a tube obstacle is not modelled in physics: its walls are not geoms",
                  stacklevel=2)  # fmt: skip
    return []


@obstacle_geoms.register
def _sphere(obstacle: Obstacle) -> list[Geom]:
    return [Geom("sphere", (obstacle.radius * M,), _m(obstacle.center))]


@obstacle_geoms.register
def _capsule(capsule: Capsule) -> list[Geom]:
    a, b = np.asarray(capsule.a), np.asarray(capsule.b)
    if np.array_equal(a, b):  # MuJoCo's fromto needs a length
        return [Geom("sphere", (capsule.radius * M,), _m(a))]
    ends = tuple(float(v) for v in np.concatenate([a, b]) * M)
    return [Geom("capsule", (capsule.radius * M,), fromto=ends)]


@obstacle_geoms.register
def _box(box: Box) -> list[Geom]:
    w, x, y, z = box.rotation
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    quat = (w / norm, x / norm, y / norm, z / norm)
    return [Geom("box", tuple(h * M for h in box.half_extents), _m(box.center), quat)]


@obstacle_geoms.register
def _mesh(mesh: Mesh) -> list[Geom]:
    if mesh.sign == "signed" and is_convex(mesh):
        return [Geom("mesh", vertices=mesh.vertices * M, faces=mesh.faces)]
    return [Geom("mesh", vertices=pyramid * M) for pyramid in face_pyramids(mesh)]


@obstacle_geoms.register
def _points(cloud: PointCloud) -> list[Geom]:
    centres, radii = covering_spheres(cloud.points, cloud.radius, MAX_CLOUD_SPHERES)
    if len(centres) < len(cloud.points):
        extra = float((radii - cloud.radius).max())
        warnings.warn(
            f"point cloud {cloud.source or '<points>'}: its {len(cloud.points)} points are "
            f"covered by {len(centres)} spheres in the physics model (at most "
            f"{MAX_CLOUD_SPHERES}), up to {extra:.3g} mm larger than its {cloud.radius:g} mm "
            "balls: contacts may come that much early",
            ApproximationWarning,
            stacklevel=2,
        )
    return [Geom("sphere", (r * M,), _m(c)) for c, r in zip(centres, radii, strict=True)]


def is_convex(mesh: Mesh) -> bool:
    """True when a closed mesh is its own convex hull (equal volumes, within
    :data:`CONVEX_TOLERANCE`); MuJoCo then collides it exactly."""
    from scipy.spatial import ConvexHull, QhullError

    tri = mesh.triangles
    volume = abs(float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum()))
    volume /= 6.0
    try:
        hull = float(ConvexHull(mesh.vertices).volume)
    except QhullError:  # flat: no volume, not a solid
        return False
    return volume > 0 and abs(hull - volume) <= CONVEX_TOLERANCE * hull


def face_pyramids(mesh: Mesh) -> NDArray[np.float64]:
    """The flat pyramid [mm] of every face of non-zero area: its three corners and the apex
    below its centroid (see the module docstring), shape (F', 4, 3) for a signed mesh; for an
    unsigned one, shape (F', 5, 3), an apex ``UNSIGNED_SHELL_MM / 2`` to either side."""
    tri = mesh.triangles
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area2 = np.linalg.norm(normal, axis=1)
    keep = area2 > 1e-9 * max(1.0, float(np.ptp(tri))) ** 2  # a sliver adds no surface
    tri, normal, area2 = tri[keep], normal[keep] / area2[keep, None], area2[keep]
    centroid = tri.mean(axis=1)
    if mesh.sign == "unsigned":
        half = 0.5 * UNSIGNED_SHELL_MM * normal
        return np.concatenate([tri, (centroid - half)[:, None], (centroid + half)[:, None]], 1)
    perimeter = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).sum(axis=1)
    depth = np.minimum(SHELL_MM, 0.5 * area2 / perimeter)  # inradius = 2 area / perimeter
    inward = -_outward(mesh, tri, normal)[:, None] * normal
    return np.concatenate([tri, (centroid + depth[:, None] * inward)[:, None]], axis=1)


def _outward(mesh: Mesh, tri: NDArray[np.float64], normal: NDArray[np.float64]) -> NDArray:
    """+1 where a face's normal (right-hand rule) points out of the closed mesh, else -1:
    one sign for all faces when they are consistently wound (every directed edge once),
    by the sign of the enclosed volume; else face by face, probing just off each face."""
    f = mesh.faces
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    if len(np.unique(directed, axis=0)) == len(directed):
        t = mesh.triangles
        volume = float(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum())
        return np.full(len(tri), 1.0 if volume > 0 else -1.0)
    edges = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).min(axis=1)
    probe = tri.mean(axis=1) + 1e-3 * edges[:, None] * normal
    return np.where(mesh.contains(probe), -1.0, 1.0)


def covering_spheres(
    points: NDArray[np.float64], radius: float, cap: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Centres [mm] (m, 3) and radii [mm] (m,) of at most ``cap`` spheres that hold every
    ball of ``radius`` [mm] about the points (n, 3): the points themselves when n <= cap;
    else the points grouped by the cells of the finest grid (cell sizes from ``radius`` up
    by 10 %) with at most ``cap`` occupied cells, each group's sphere centred in the box of
    its points and reaching its farthest point's ball."""
    p = np.asarray(points, dtype=float)
    if len(p) <= cap:
        return p, np.full(len(p), float(radius))
    lo = p.min(axis=0)
    size = float(radius)
    while True:
        cell = np.floor((p - lo) / size).astype(np.int64)
        span = cell.max(axis=0) + 1
        key = cell[:, 0] + span[0] * (cell[:, 1] + span[1] * cell[:, 2])
        _, group = np.unique(key, return_inverse=True)
        count = int(group.max()) + 1
        if count <= cap:
            break
        size *= 1.1
    low = np.full((count, 3), np.inf)
    high = np.full((count, 3), -np.inf)
    np.minimum.at(low, group, p)
    np.maximum.at(high, group, p)
    centres = 0.5 * (low + high)
    reach = np.zeros(count)
    np.maximum.at(reach, group, np.linalg.norm(p - centres[group], axis=1))
    return centres, radius + reach


def _m(point: Any) -> tuple[float, float, float]:
    x, y, z = (float(v) * M for v in point)
    return x, y, z
