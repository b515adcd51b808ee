"""Triangle meshes as obstacles, and the triangle geometry they need: exact
point-to-triangle distances, inside tests by ray parity, surface samples, tube walls.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.errors import InputError
from contiplan.robot.backbone import segment_pair_distances
from contiplan.scene.sdf_grids import (
    DEFAULT_SPACING,
    SdfGrid,
    cached_grids,
    distance_grids,
    lower_bound,
)
from contiplan.scene.shape_files import read_mesh, resolve, stamp
from contiplan.scene.shapes import Shape, as_points, quaternion_matrix
from contiplan.validate import positive


def tube_surface(
    line: NDArray[np.float64], radius: float, around: int, normal: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """The wall of a tube of ``radius`` [mm] around the polyline ``line`` (n, 3): a ring of
    ``around`` points square to the line at each of its points, carried along by parallel
    transport from ``normal`` (so the rings do not twist), and two triangles per quad,
    ``(vertices (n * around, 3), faces (2 * (n - 1) * around, 3))``; no caps."""
    tangent = np.gradient(line, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    angle = np.linspace(0.0, 2.0 * np.pi, around, endpoint=False)
    rings = []
    for t in tangent:
        normal = normal - t * (normal @ t)
        normal = normal / np.linalg.norm(normal)
        binormal = np.cross(t, normal)
        rings.append(np.cos(angle)[:, None] * normal + np.sin(angle)[:, None] * binormal)
    vertices = (line[:, None, :] + radius * np.asarray(rings)).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(len(line) - 1), np.arange(around), indexing="ij")
    a, b = (i * around + j).ravel(), (i * around + (j + 1) % around).ravel()
    quads = np.stack([np.stack([a, b, b + around], 1), np.stack([a, b + around, a + around], 1)],
                     axis=1)  # fmt: skip
    return vertices, quads.reshape(-1, 3)


def triangle_distances(points: ArrayLike, triangles: NDArray[np.float64]) -> NDArray[np.float64]:
    """Exact distance [mm] from each point (n, 3) to the nearest of the triangles (m, 3, 3),
    shape (n,): brute force over every triangle (Ericson's closest point by region)."""
    p = as_points(points)
    best = np.full(len(p), np.inf)
    for start in range(0, len(triangles), 2048):
        tri = triangles[start : start + 2048]
        a, b, c = (tri[None, :, i, :] for i in range(3))
        x = p[:, None, :]
        best = np.minimum(best, np.linalg.norm(x - _closest_on_triangles(x, a, b, c), axis=-1)
                          .min(axis=1))  # fmt: skip
    return best


#: Distance [mm] to a mesh's surface within which its signed distance is exact (beyond it,
#: the grids' lower bound), and the most triangles searched whole.
EXACT_WITHIN = 10.0
FEW_TRIANGLES = 2048
#: Cover [mm] of the surface samples that bound a mesh's distance far from it.
FAR_COVER = 1.0
#: Half the longest segment whose lowest distance to a mesh or a cloud is searched exactly
#: [mm] (longer ones get the grids' bound; the exact clearance splits them first).
CHORD_HALF = 4.0


def _nearest_of(
    p: NDArray[np.float64], lists: Any, triangles: NDArray[np.float64], fallback: NDArray
) -> NDArray[np.float64]:
    """Per point (n, 3), the distance to the nearest of its candidate triangles (``lists``,
    one list of indices a point), or ``fallback`` (n,) when it has none nearer."""
    counts = np.array([len(c) for c in lists])
    out = np.asarray(fallback, dtype=float).copy()
    if counts.sum() == 0:
        return out
    owner = np.repeat(np.arange(len(p)), counts)
    index = np.concatenate([np.asarray(c, dtype=np.int64) for c in lists if len(c)])
    tri = triangles[index]
    x = p[owner]
    gap = np.linalg.norm(x - _closest_on_triangles(x, tri[:, 0], tri[:, 1], tri[:, 2]), axis=1)
    np.minimum.at(out, owner, gap)
    return out


def _segment_nearest_of(
    a: NDArray[np.float64],
    b: NDArray[np.float64],
    lists: Any,
    triangles: NDArray[np.float64],
    fallback: NDArray,
) -> NDArray[np.float64]:
    """Per segment a-b (m, 3), the distance to the nearest of its candidate triangles (0 for
    one it crosses), or ``fallback`` (m,) when none is nearer."""
    counts = np.array([len(c) for c in lists])
    out = np.asarray(fallback, dtype=float).copy()
    if counts.sum() == 0:
        return out
    owner = np.repeat(np.arange(len(a)), counts)
    index = np.concatenate([np.asarray(c, dtype=np.int64) for c in lists if len(c)])
    tri = triangles[index]
    v0, v1, v2 = tri[:, 0], tri[:, 1], tri[:, 2]
    pa, pb = a[owner], b[owner]
    gap = np.minimum(
        np.linalg.norm(pa - _closest_on_triangles(pa, v0, v1, v2), axis=1),
        np.linalg.norm(pb - _closest_on_triangles(pb, v0, v1, v2), axis=1),
    )
    for e0, e1 in ((v0, v1), (v1, v2), (v2, v0)):
        gap = np.minimum(gap, segment_pair_distances(pa, pb, e0, e1))
    gap = np.where(_crosses(pa, pb, v0, v1, v2), 0.0, gap)
    np.minimum.at(out, owner, gap)
    return out


def _crosses(a, b, v0, v1, v2) -> NDArray[np.bool_]:
    """True where segment a-b passes through the triangle v0 v1 v2 (all (n, 3))."""
    e1, e2, d = v1 - v0, v2 - v0, b - a
    h = np.cross(d, e2)
    det = np.sum(e1 * h, axis=1)
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = a - v0
    u = inv * np.sum(s * h, axis=1)
    qv = np.cross(s, e1)
    v = inv * np.sum(d * qv, axis=1)
    t = inv * np.sum(e2 * qv, axis=1)
    return ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0) & (t <= 1)


def _closest_on_triangles(p: NDArray, a: NDArray, b: NDArray, c: NDArray) -> NDArray:
    """Closest points of triangles abc to points p (broadcast, (..., 3))."""
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = np.sum(ab * ap, -1), np.sum(ac * ap, -1)
    bp = p - b
    d3, d4 = np.sum(ab * bp, -1), np.sum(ac * bp, -1)
    cp = p - c
    d5, d6 = np.sum(ab * cp, -1), np.sum(ac * cp, -1)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = 1.0 / (va + vb + vc)
        v, w = vb * denom, vc * denom
        out = a + ab * v[..., None] + ac * w[..., None]  # inside the face
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    regions = [
        ((d1 <= 0) & (d2 <= 0), a),
        ((d3 >= 0) & (d4 <= d3), b),
        ((d6 >= 0) & (d5 <= d6), c),
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), a + ab * t_ab[..., None]),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), a + ac * t_ac[..., None]),
        ((va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0), b + (c - b) * t_bc[..., None]),
    ]
    for mask, point in reversed(regions):  # the first region that holds wins
        out = np.where(mask[..., None], np.broadcast_to(point, out.shape), out)
    return out


@dataclass(frozen=True, eq=False)
class Mesh(Shape):
    """A triangle mesh: ``vertices`` (V, 3) [mm], ``faces`` (F, 3) vertex indices.

    ``sign = "signed"`` needs a closed mesh (every edge shared by exactly two faces): the
    inside is then negative. ``"unsigned"`` takes any surface and its distance (no inside).
    ``source`` is its file, ``transform`` what the scenario applied (for writing it back).
    """

    shape: ClassVar[str] = "mesh"
    far_accuracy: ClassVar[float] = FAR_COVER
    required: ClassVar[tuple[str, ...]] = ("file",)
    optional: ClassVar[tuple[str, ...]] = ("scale", "position", "rotation", "sign", "resolution")
    vertices: NDArray[np.float64]
    faces: NDArray[np.int64]
    sign: str = "signed"
    source: str = ""
    transform: dict = field(default_factory=dict)
    resolution: float = DEFAULT_SPACING
    _cache: dict = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        v = np.asarray(self.vertices, dtype=float)
        f = np.asarray(self.faces)
        if v.ndim != 2 or v.shape[1] != 3 or len(v) < 3:
            raise InputError("vertices", list(v.shape), "must be a (V, 3) array, V >= 3")
        if not np.all(np.isfinite(v)):
            raise InputError("vertices", "non-finite", "must be finite numbers [mm]")
        if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0 or f.min() < 0 or f.max() >= len(v):
            raise InputError("faces", list(f.shape), "must be (F, 3) indices of vertices")
        if self.sign not in ("signed", "unsigned"):
            raise InputError("sign", self.sign, 'must be "signed" or "unsigned"')
        if self.sign == "signed" and not is_closed(f):
            raise InputError("file", self.source or "<mesh>", 'is not a closed mesh (some '
                             'edge is not shared by exactly two faces), so it has no inside: '
                             'repair it, or set sign = "unsigned"')  # fmt: skip
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "faces", f.astype(np.int64))
        object.__setattr__(self, "resolution", positive("resolution", self.resolution))

    @classmethod
    def from_table(cls, table: Mapping[str, Any], base: Path | None) -> Mesh:
        """The mesh of a table: its ``file`` read once (:mod:`contiplan.scene.shape_files`),
        the table's transform applied."""
        path = resolve(table["file"], base)
        return _mesh_file(str(path), stamp(path), table.get("scale", 1.0),
                          tuple(table.get("position", (0.0, 0.0, 0.0))),
                          tuple(table.get("rotation", (1.0, 0.0, 0.0, 0.0))),
                          table.get("sign", "signed"), table.get("resolution", 2.0))  # fmt: skip

    @property
    def triangles(self) -> NDArray[np.float64]:
        """The faces' corners [mm], shape (F, 3, 3)."""
        return self.vertices[self.faces]

    def signed_distance(self, points: ArrayLike) -> NDArray[np.float64]:
        """Signed distance [mm], the sign by ray parity: exact for points within
        ``EXACT_WITHIN`` of the surface (the nearest of the triangles whose centroid is near
        enough), beyond it the distance to the nearest surface sample less their cover
        (``FAR_COVER``: a lower bound at most that below the truth). A mesh of few
        triangles is searched whole."""
        p = as_points(points)
        tri = self.triangles
        if len(tri) <= FEW_TRIANGLES:
            gap = triangle_distances(p, tri)
            return gap if self.sign == "unsigned" else np.where(self.contains(p), -gap, gap)
        samples, cover = self._samples()
        upper = np.asarray(samples.query(p)[0], dtype=float)  # at most cover above the truth
        gap = upper - cover
        near = np.flatnonzero(gap <= EXACT_WITHIN)
        if len(near):
            centroids, reach = self._faces()
            lists = centroids.query_ball_point(p[near], upper[near] + reach)
            gap[near] = _nearest_of(p[near], lists, tri, upper[near])
        if self.sign == "unsigned":
            return gap
        return np.where(self._inside(p), -gap, gap)

    def _inside(self, p: NDArray[np.float64]) -> NDArray[np.bool_]:
        """:meth:`contains`, skipping the points the grids already show outside."""
        inside = np.zeros(len(p), dtype=bool)
        unsure = np.flatnonzero(lower_bound(self.grids(), p) <= 0.0)
        if len(unsure):
            inside[unsure] = self.contains(p[unsure])
        return inside

    def segment_lower(
        self, a: NDArray[np.float64], b: NDArray[np.float64], bound: float
    ) -> NDArray[np.float64]:
        """A lower bound of the signed distance over each segment a-b (m, 3): the midpoint's
        distance to the surface samples less their cover and half its length (negated for
        a midpoint inside); and, for a segment of at most
        ``2 CHORD_HALF`` whose bound is below ``bound``, the exact lowest value: the distance
        from the segment to the triangles near it when both ends are outside and it crosses
        none, ``-(the deeper end's depth + half the length)`` when an end is inside,
        ``-(half its length)`` when it crosses the surface (the signed distance is
        1-Lipschitz)."""
        mid, half = 0.5 * (a + b), 0.5 * np.linalg.norm(b - a, axis=1)
        if len(self.faces) <= FEW_TRIANGLES:
            out = np.full(len(a), -np.inf)
        else:
            samples, cover = self._samples()
            out = np.asarray(samples.query(mid)[0], dtype=float) - cover - half
            if self.sign == "signed":
                out = np.where(self._inside(mid), -(out + 2.0 * cover + 2.0 * half), out)
        todo = np.flatnonzero((out < bound) & (half <= CHORD_HALF))
        if len(todo):
            out[todo] = self._segment_exact(a[todo], b[todo], half[todo], bound)
        return out

    def _segment_exact(self, a, b, half, bound) -> NDArray[np.float64]:
        """The exact lowest signed distance over short segments (see segment_lower)."""
        tri = self.triangles
        if len(tri) <= FEW_TRIANGLES:
            lists = [np.arange(len(tri))] * len(a)
            lower = _segment_nearest_of(a, b, lists, tri, np.full(len(a), np.inf))
        else:
            centroids, reach = self._faces()
            radius = half + min(max(bound, 0.0), EXACT_WITHIN) + reach + 1e-6
            lists = centroids.query_ball_point(0.5 * (a + b), radius)
            lower = _segment_nearest_of(a, b, lists, tri, radius - half - reach)
        if self.sign == "unsigned":
            return lower
        ends = np.concatenate([a, b])
        inside = self.contains(ends)
        depth = np.abs(self.signed_distance(ends))
        m = len(a)
        deep = -(np.maximum(depth[:m], depth[m:]) + half)
        crossing = np.where(lower <= 0.0, -half, lower)
        return np.where(inside[:m] | inside[m:], deep, crossing)

    def _samples(self) -> tuple:
        """(KD-tree of surface samples, their cover ``FAR_COVER`` [mm]): every surface
        point is within the cover of a sample."""
        from scipy.spatial import cKDTree

        def build() -> tuple:
            samples = surface_samples(self.triangles, FAR_COVER)
            return cKDTree(samples, balanced_tree=False, compact_nodes=False), FAR_COVER

        return self._once("samples", build)

    def _faces(self) -> tuple:
        """(KD-tree of the triangles' centroids, the largest centroid-to-corner distance
        [mm]): a triangle is within that of its centroid."""
        from scipy.spatial import cKDTree

        def build() -> tuple:
            tri = self.triangles
            centroid = tri.mean(axis=1)
            reach = float(np.linalg.norm(tri - centroid[:, None, :], axis=2).max())
            return cKDTree(centroid), reach

        return self._once("faces", build)

    def lower_distance(self, points: ArrayLike) -> NDArray[np.float64]:
        """A lower bound [mm] on the signed distance, within ``resolution / 8`` of it: the
        distance to the surface sampled so that every surface point is within that of a
        sample (a KD-tree), minus that; the sign by ray parity."""
        p = as_points(points)
        tree, cover = self._index()[:2]
        gap = np.maximum(tree.query(p)[0] - cover, 0.0)
        if self.sign == "unsigned":
            return gap
        inside = self.contains(p)
        return np.where(inside, -(gap + 2.0 * cover), gap)

    def _index(self) -> tuple:
        """(KD-tree of the surface samples, their cover [mm]): for :meth:`lower_distance`."""
        from scipy.spatial import cKDTree

        def build() -> tuple:
            cover = self.resolution / 8.0
            samples = surface_samples(self.triangles, cover)
            return cKDTree(samples, balanced_tree=False, compact_nodes=False), cover

        return self._once("index", build)

    def contains(self, points: ArrayLike) -> NDArray[np.bool_]:
        """True for points (n, 3) inside the closed mesh: the parity of the triangles that
        a +z ray from the point crosses (the ray nudged so that it meets no edge exactly;
        candidates from the triangles over the point's xy bucket)."""
        p = as_points(points)
        origin, size, table = self._once("buckets", lambda: _xy_buckets(self.triangles))
        tri = self.triangles
        nudge = np.array([1.3e-7, 2.9e-7]) * max(1.0, float(np.ptp(tri)))
        xy = p[:, :2] + nudge
        cell = np.floor((xy - origin) / size).astype(int)
        valid = np.all((cell >= 0) & (cell < np.array(table.shape[:2])), axis=1)
        inside = np.zeros(len(p), dtype=bool)
        rows = np.flatnonzero(valid)
        for start in range(0, len(rows), 4096):
            chunk = rows[start : start + 4096]
            cand = table[cell[chunk, 0], cell[chunk, 1]]  # (n, M), -1 padded
            t = tri[np.maximum(cand, 0)]
            a, b, c = t[..., 0, :], t[..., 1, :], t[..., 2, :]
            x, y = xy[chunk, None, 0], xy[chunk, None, 1]
            d = (b[..., 1] - c[..., 1]) * (a[..., 0] - c[..., 0]) + \
                (c[..., 0] - b[..., 0]) * (a[..., 1] - c[..., 1])  # fmt: skip
            with np.errstate(divide="ignore", invalid="ignore"):
                l1 = ((b[..., 1] - c[..., 1]) * (x - c[..., 0]) +
                      (c[..., 0] - b[..., 0]) * (y - c[..., 1])) / d  # fmt: skip
                l2 = ((c[..., 1] - a[..., 1]) * (x - c[..., 0]) +
                      (a[..., 0] - c[..., 0]) * (y - c[..., 1])) / d  # fmt: skip
            l3 = 1.0 - l1 - l2
            hit = (cand >= 0) & (d != 0) & (l1 >= 0) & (l2 >= 0) & (l3 >= 0)
            z = l1 * a[..., 2] + l2 * b[..., 2] + l3 * c[..., 2]
            inside[chunk] = (np.sum(hit & (z > p[chunk, None, 2]), axis=1) % 2).astype(bool)
        return inside

    def bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return self.vertices.min(axis=0), self.vertices.max(axis=0)

    def grids(self) -> tuple[SdfGrid, SdfGrid]:
        """The packed grids, built once: distances from a KD-tree over the surface sampled
        so densely that every surface point is within ``resolution / 4`` of a sample (the
        values' error bound), signs by ray parity per grid column."""
        key = (self.vertices, self.faces, self.sign, self.resolution)
        return self._once("grids", lambda: cached_grids("mesh", key, lambda: _mesh_grids(self)))

    def to_dict(self) -> dict[str, Any]:
        return {"shape": "mesh", "file": self.source, "sign": self.sign,
                "resolution": self.resolution, **self.transform}  # fmt: skip


def _xy_buckets(tri: NDArray[np.float64]) -> tuple[NDArray, float, NDArray]:
    """(origin (2,), cell size, table (bx, by, M) of triangle indices, -1 padded): each
    triangle in every cell its xy bounding box overlaps."""
    lo, hi = tri[:, :, :2].min(axis=1), tri[:, :, :2].max(axis=1)
    size = max(float(np.median(hi - lo)) * 2.0, 1e-6)
    origin = lo.min(axis=0)
    first = np.floor((lo - origin) / size).astype(int)
    last = np.floor((hi - origin) / size).astype(int)
    shape = last.max(axis=0) + 1
    cells: dict[tuple[int, int], list[int]] = {}
    for t in range(len(tri)):
        for i in range(first[t, 0], last[t, 0] + 1):
            for j in range(first[t, 1], last[t, 1] + 1):
                cells.setdefault((i, j), []).append(t)
    width = max(len(v) for v in cells.values())
    table = np.full((shape[0], shape[1], width), -1, dtype=np.int64)
    for (i, j), members in cells.items():
        table[i, j, : len(members)] = members
    return origin, size, table


def is_closed(faces: NDArray) -> bool:
    """True when every edge of the faces (F, 3) belongs to exactly two of them."""
    f = np.asarray(faces)
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    return bool(np.all(counts == 2))


def surface_samples(triangles: NDArray[np.float64], spacing: float) -> NDArray[np.float64]:
    """Points on the triangles (m, 3, 3) such that every point of every triangle lies within
    ``spacing`` [mm] of one: each triangle cut into n^2 similar ones of longest edge <=
    ``spacing``, their corners kept."""
    out = []
    edges = np.linalg.norm(triangles - np.roll(triangles, 1, axis=1), axis=2).max(axis=1)
    cuts = np.maximum(1, np.ceil(edges / spacing)).astype(int)
    for n in np.unique(cuts):
        tri = triangles[cuts == n]
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        keep = (i + j) <= n
        u, v = (i[keep] / n), (j[keep] / n)
        a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
        pts = a[:, None] + u[None, :, None] * (b - a)[:, None] + v[None, :, None] * (c - a)[:, None]
        out.append(pts.reshape(-1, 3))
    return np.unique(np.concatenate(out), axis=0)


def _mesh_grids(mesh: Mesh) -> tuple[SdfGrid, SdfGrid]:
    from scipy.spatial import cKDTree

    cover = mesh.resolution / 4.0
    samples = surface_samples(mesh.triangles, cover)
    tree = cKDTree(samples, balanced_tree=False, compact_nodes=False)

    def distance(points: NDArray[np.float64], bound: float) -> NDArray[np.float64]:
        return tree.query(points, distance_upper_bound=bound + cover)[0]

    def inside(axes: list[NDArray[np.float64]]) -> NDArray[np.bool_]:
        return column_inside(mesh.triangles, axes)

    return distance_grids(mesh.bounds(), mesh.resolution, distance,
                          None if mesh.sign == "unsigned" else inside, cover)  # fmt: skip


def column_inside(triangles: NDArray[np.float64], axes: list[NDArray[np.float64]]) -> NDArray:
    """Inside flags, shape (nx, ny, nz), of the grid points of ``axes`` for the closed mesh
    of ``triangles`` (m, 3, 3): the parity of the crossings of each grid column's +z ray
    below each point (the column nudged so it meets no edge exactly)."""
    xs, ys, zs = axes
    nudge = np.array([1.3e-7, 2.9e-7]) * max(1.0, float(np.ptp(triangles)))
    cols, heights = [], []
    x0, y0 = xs[0] + nudge[0], ys[0] + nudge[1]
    step_x, step_y = xs[1] - xs[0], ys[1] - ys[0]
    for a, b, c in triangles:
        lo = np.minimum(np.minimum(a, b), c)
        hi = np.maximum(np.maximum(a, b), c)
        i0, i1 = int(np.ceil((lo[0] - x0) / step_x)), int(np.floor((hi[0] - x0) / step_x))
        j0, j1 = int(np.ceil((lo[1] - y0) / step_y)), int(np.floor((hi[1] - y0) / step_y))
        i0, j0, i1, j1 = max(i0, 0), max(j0, 0), min(i1, len(xs) - 1), min(j1, len(ys) - 1)
        if i1 < i0 or j1 < j0:
            continue
        ii, jj = np.meshgrid(np.arange(i0, i1 + 1), np.arange(j0, j1 + 1), indexing="ij")
        x, y = x0 + ii.ravel() * step_x, y0 + jj.ravel() * step_y
        d = (b[1] - c[1]) * (a[0] - c[0]) + (c[0] - b[0]) * (a[1] - c[1])
        if d == 0:
            continue  # seen edge-on from above: no column crosses it
        l1 = ((b[1] - c[1]) * (x - c[0]) + (c[0] - b[0]) * (y - c[1])) / d
        l2 = ((c[1] - a[1]) * (x - c[0]) + (a[0] - c[0]) * (y - c[1])) / d
        l3 = 1.0 - l1 - l2
        hit = (l1 >= 0) & (l2 >= 0) & (l3 >= 0)
        cols.append((ii.ravel() * len(ys) + jj.ravel())[hit])
        heights.append((l1 * a[2] + l2 * b[2] + l3 * c[2])[hit])
    inside = np.zeros((len(xs) * len(ys), len(zs)), dtype=bool)
    if cols:
        col, z = np.concatenate(cols), np.concatenate(heights)
        order = np.lexsort((z, col))
        col, z = col[order], z[order]
        starts = np.searchsorted(col, np.arange(len(xs) * len(ys) + 1))
        for k in np.flatnonzero(np.diff(starts)):
            crossings = z[starts[k] : starts[k + 1]]
            inside[k] = (np.searchsorted(crossings, zs) % 2).astype(bool)
    return inside.reshape(len(xs), len(ys), len(zs))


@functools.lru_cache(maxsize=16)
def _mesh_file(path: str, stamp: float, scale: float, position: tuple, rotation: tuple, sign: str,
               resolution: float) -> Mesh:  # fmt: skip
    """The mesh of a file with a transform, built once per file version (``stamp``) and
    parameters, so that its grids are built once too."""
    vertices, faces = read_mesh(path, path)
    rot = quaternion_matrix(rotation)
    vertices = (float(scale) * vertices) @ rot.T + np.asarray(position)
    transform: dict[str, Any] = {}
    if scale != 1.0:
        transform["scale"] = scale
    if any(position):
        transform["position"] = list(position)
    if tuple(rotation) != (1.0, 0.0, 0.0, 0.0):
        transform["rotation"] = list(rotation)
    return Mesh(vertices, faces, sign, path, transform, resolution)
