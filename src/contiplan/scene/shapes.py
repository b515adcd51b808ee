"""Obstacle shapes beyond the sphere (SPEC §13): capsule, oriented box, closed triangle mesh,
point cloud.

Each shape is one class that knows its exact signed distance [mm] (negative inside) for points, its
bounds, how to write itself to a scenario, and how to pack itself for the compiled kernels
(:meth:`Shape.pack`): primitives as a few parameters evaluated in closed form, meshes and point
clouds as a signed-distance *grid* sampled once, looked up with trilinear interpolation, whose
proven error bound the kernels subtract (see :class:`SdfGrid`). Spheres stay
:class:`contiplan.scene.obstacles.Obstacle`, with their own closed form.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.errors import InputError
from contiplan.robot.backbone import segment_distances
from contiplan.validate import positive, vector

#: Kind codes of the compiled kernels.
CAPSULE, BOX, GRID, TUBE = 1, 2, 3, 4
#: Floats per shape in the packed parameter table.
PARAMS = 16
#: Grid spacing [mm] used when a scene does not say, and the most grid points per shape.
DEFAULT_SPACING = 2.0
MAX_GRID_POINTS = 8_000_000
#: A shape's grids hold its signed distance clamped to [-band, band] [mm] (still 1-Lipschitz,
#: equal to it near the surface, a lower bound beyond, and far cheaper to sample): a fine grid
#: (the shape's resolution, band FINE_BANDS steps) and a coarse one (COARSE times wider steps,
#: band COARSE_BAND); a lookup takes the better of their lower bounds.
FINE_BANDS = 4
COARSE = 4
COARSE_BAND = 60.0


def quaternion_matrix(q: ArrayLike, name: str = "rotation") -> NDArray[np.float64]:
    """Rotation matrix (3, 3) of a unit quaternion [w, x, y, z] (normalised within 1e-6)."""
    v = vector(name, q, 4)
    norm = math.sqrt(sum(c * c for c in v))
    if abs(norm - 1.0) > 1e-6:
        raise InputError(name, list(v), f"must be a unit quaternion [w, x, y, z] (norm {norm:g})")
    w, x, y, z = (c / norm for c in v)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip


class Shape:
    """An obstacle's geometry: exact signed distance, bounds, file form, packed form."""

    shape: ClassVar[str]

    def _once(self, name: str, build: Callable[[], Any]) -> Any:
        """``build()`` the first time, then the same object (for what is dear to make: trees,
        grids); shapes with a ``_cache`` dict field keep them there."""
        cache = self._cache  # type: ignore[attr-defined]
        if name not in cache:
            cache[name] = build()
        return cache[name]

    def signed_distance(self, points: ArrayLike) -> NDArray[np.float64]:
        """Signed distance [mm] from points (n, 3) to the shape, shape (n,); < 0 inside."""
        raise NotImplementedError

    def lower_distance(self, points: ArrayLike) -> NDArray[np.float64]:
        """A lower bound [mm] on the signed distance at points (n, 3), exact near the
        surface (what independent re-checks use); the exact distance by default."""
        return self.signed_distance(points)

    def bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Lower and upper corners [mm] of an axis-aligned box holding the shape."""
        raise NotImplementedError

    def pack(self) -> tuple[int, NDArray[np.float64], tuple[SdfGrid, ...] | None]:
        """(kind code, parameters (PARAMS,), grids or None) for :mod:`contiplan.kernels.model`."""
        raise NotImplementedError

    def to_dict(self) -> dict[str, Any]:
        """The ``[[obstacles]]`` table."""
        raise NotImplementedError


@dataclass(frozen=True)
class Capsule(Shape):
    """The segment a-b [mm] swept by a ball of ``radius`` [mm]."""

    shape: ClassVar[str] = "capsule"
    a: tuple[float, float, float]
    b: tuple[float, float, float]
    radius: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "a", vector("a", self.a, 3))
        object.__setattr__(self, "b", vector("b", self.b, 3))
        object.__setattr__(self, "radius", positive("radius", self.radius))

    def signed_distance(self, points: ArrayLike) -> NDArray[np.float64]:
        p = _points(points)
        a, b = np.asarray(self.a), np.asarray(self.b)
        ab = b - a
        length2 = float(ab @ ab)
        s = np.zeros(len(p)) if length2 == 0 else np.clip((p - a) @ ab / length2, 0.0, 1.0)
        return np.linalg.norm(p - (a + s[:, None] * ab), axis=1) - self.radius

    def bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        ends = np.array([self.a, self.b])
        return ends.min(axis=0) - self.radius, ends.max(axis=0) + self.radius

    def pack(self) -> tuple[int, NDArray[np.float64], tuple[SdfGrid, ...] | None]:
        params = np.zeros(PARAMS)
        params[0:3], params[3:6], params[6] = self.a, self.b, self.radius
        return CAPSULE, params, None

    def to_dict(self) -> dict[str, Any]:
        return {"shape": "capsule", "a": list(self.a), "b": list(self.b), "radius": self.radius}


@dataclass(frozen=True)
class Box(Shape):
    """An oriented box: ``center`` [mm], ``half_extents`` [mm] (all > 0) along its axes, and
    ``rotation`` (unit quaternion [w, x, y, z]) from its axes to the world's."""

    shape: ClassVar[str] = "box"
    center: tuple[float, float, float]
    half_extents: tuple[float, float, float]
    rotation: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", vector("center", self.center, 3))
        half = vector("half_extents", self.half_extents, 3)
        for i, h in enumerate(half):
            if h <= 0:
                raise InputError(f"half_extents[{i}]", h, "must be > 0 (a box has volume)")
        object.__setattr__(self, "half_extents", half)
        quaternion_matrix(self.rotation)
        object.__setattr__(self, "rotation", vector("rotation", self.rotation, 4))

    @property
    def matrix(self) -> NDArray[np.float64]:
        """Rotation (3, 3) from the box's axes to the world's."""
        return quaternion_matrix(self.rotation)

    def signed_distance(self, points: ArrayLike) -> NDArray[np.float64]:
        local = (_points(points) - np.asarray(self.center)) @ self.matrix  # R^T (p - c)
        q = np.abs(local) - np.asarray(self.half_extents)
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
        return outside + np.minimum(q.max(axis=1), 0.0)

    def bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        reach = np.abs(self.matrix) @ np.asarray(self.half_extents)
        c = np.asarray(self.center)
        return c - reach, c + reach

    def pack(self) -> tuple[int, NDArray[np.float64], tuple[SdfGrid, ...] | None]:
        params = np.zeros(PARAMS)
        params[0:3], params[3:6], params[6:15] = self.center, self.half_extents, self.matrix.ravel()
        return BOX, params, None

    def to_dict(self) -> dict[str, Any]:
        return {"shape": "box", "center": list(self.center),
                "half_extents": list(self.half_extents),
                "rotation": list(self.rotation)}  # fmt: skip


@dataclass(frozen=True, eq=False)
class Tube(Shape):
    """A free corridor (SPEC §14): the lumen of ``radius`` [mm] around the polyline
    ``centerline`` (n, 3) [mm]; the robot's body must stay inside it. Everything outside the
    lumen is obstacle: the "signed distance" is ``radius`` minus the distance to the
    centerline (positive inside, where the robot may be)."""

    shape: ClassVar[str] = "tube"
    centerline: NDArray[np.float64]
    radius: float
    _cache: dict = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        c = np.asarray(self.centerline, dtype=float)
        if c.ndim != 2 or c.shape[1] != 3 or len(c) < 2:
            raise InputError("centerline", np.asarray(self.centerline).tolist(),
                             "must be a list of at least two [x, y, z] points")  # fmt: skip
        bad = np.argwhere(~np.isfinite(c))
        if len(bad):
            i, j = bad[0]
            raise InputError(f"centerline[{i}][{j}]", float(c[i, j]), "must be finite")
        steps = np.linalg.norm(np.diff(c, axis=0), axis=1)
        if np.any(steps == 0):
            i = int(np.flatnonzero(steps == 0)[0]) + 1
            raise InputError(f"centerline[{i}]", c[i].tolist(), "repeats the point before it")
        object.__setattr__(self, "centerline", c)
        object.__setattr__(self, "radius", positive("radius", self.radius))

    def signed_distance(self, points: ArrayLike) -> NDArray[np.float64]:
        p = _points(points)
        a, b = self.centerline[:-1], self.centerline[1:]
        ab = b - a
        t = np.clip(np.einsum("nmk,mk->nm", p[:, None, :] - a, ab) / np.sum(ab * ab, axis=1),
                    0.0, 1.0)  # fmt: skip
        nearest = a + t[..., None] * ab
        return self.radius - np.linalg.norm(p[:, None, :] - nearest, axis=2).min(axis=1)

    def lower_distance(self, points: ArrayLike) -> NDArray[np.float64]:
        """Radius minus the distance to the centerline's vertex nearest each point (a k-d
        tree) or to a piece beside it: each is the distance to some point of the centerline,
        at least the true one, so this is a lower bound of the signed distance, and exact
        where the nearest point lies on a piece beside the nearest vertex (always, for the
        points of a body a few mm inside a smooth lumen)."""
        from scipy.spatial import cKDTree

        p = _points(points)
        line = self.centerline
        tree = self._once("tree", lambda: cKDTree(line))
        _, j = tree.query(p)
        best = np.linalg.norm(line[j] - p, axis=1)
        for a in (np.maximum(j - 1, 0), np.minimum(j, len(line) - 2)):
            best = np.minimum(best, segment_distances(p, line[a], line[a + 1]))
        return self.radius - best

    def bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return self.centerline.min(axis=0) - self.radius, self.centerline.max(axis=0) + self.radius

    def pack(self) -> tuple[int, NDArray[np.float64], tuple[SdfGrid, ...] | None]:
        params = np.zeros(PARAMS)
        params[2] = self.radius  # [0], [1]: where its points start in the packed polylines
        return TUBE, params, None

    def to_dict(self) -> dict[str, Any]:
        return {"shape": "tube", "centerline": self.centerline.tolist(), "radius": self.radius}


@dataclass(frozen=True, eq=False)
class SdfGrid:
    """A signed distance sampled on a regular grid, looked up by trilinear interpolation.

    Attributes:
        origin: the first grid point [mm], shape (3,).
        spacing: grid step g [mm].
        values: signed distances [mm] at the grid points, shape (nx, ny, nz), float32.
        error: a bound [mm] on |lookup - exact signed distance| inside the grid, proven for
            any 1-Lipschitz field: the lookup is a convex combination of the 8 corner values,
            each within its distance to the point of the exact value there, and the
            trilinear weights' mean distance to the corners is at most ``g sqrt(3) / 2``
            (Jensen); plus the values' own error (sampling of the surface, float32).
        outside: a lower bound [mm] on the signed distance anywhere outside the grid's box
            (the shape lies this far inside it), to which the distance to the box is added.

    The values are the signed distance clamped to ``[-band, band]``, itself 1-Lipschitz,
    so a lookup minus :attr:`error` is a lower bound on the signed distance wherever that
    is below ``band``, and shows a collision wherever it is negative.
    """

    origin: NDArray[np.float64]
    spacing: float
    values: NDArray[np.float32]
    error: float
    outside: float

    def lookup(self, points: ArrayLike) -> NDArray[np.float64]:
        """A lower bound [mm] on the signed distance at points (n, 3): the interpolated
        value minus :attr:`error` inside the grid; the bound for outside it."""
        p = _points(points)
        shape = np.array(self.values.shape)
        x = (p - self.origin) / self.spacing
        cell = np.clip(np.floor(x).astype(int), 0, shape - 2)
        f = x - cell
        inside = np.all((x >= 0) & (x <= shape - 1), axis=1)
        f = np.clip(f, 0.0, 1.0)
        out = np.zeros(len(p))
        for corner in range(8):
            offset = np.array([(corner >> 2) & 1, (corner >> 1) & 1, corner & 1])
            weight = np.prod(np.where(offset, f, 1.0 - f), axis=1)
            index = cell + offset
            out += weight * self.values[index[:, 0], index[:, 1], index[:, 2]]
        lower = out - self.error
        gap = np.linalg.norm(np.maximum(np.maximum(-x, x - (shape - 1)), 0.0), axis=1)
        return np.where(inside, lower, self.outside + gap * self.spacing)

    @property
    def nbytes(self) -> int:
        """Memory of the values [bytes]."""
        return int(self.values.nbytes)


def distance_grids(
    bounds: tuple[NDArray[np.float64], NDArray[np.float64]],
    spacing: float,
    distance: Callable[[NDArray[np.float64], float], NDArray[np.float64]],
    inside: Callable[[list[NDArray[np.float64]]], NDArray[np.bool_]] | None,
    value_error: float,
) -> tuple[SdfGrid, SdfGrid]:
    """The fine and the coarse grid (see :data:`COARSE`) of a shape within ``bounds``.

    ``distance(points (n, 3), bound)`` is the unsigned distance [mm] to the surface, exact
    within ``value_error`` [mm] up to ``bound`` (inf or anything >= bound beyond it);
    ``inside(axes)`` flags the grid points inside (None: unsigned, no inside).
    """
    fine = _grid(bounds, spacing, FINE_BANDS * spacing, distance, inside, value_error)
    coarse = _grid(bounds, COARSE * spacing, COARSE_BAND, distance, inside, value_error)
    return fine, coarse


def _grid(bounds, spacing, band, distance, inside, value_error):
    lo, hi = bounds
    margin = 4.0 * spacing
    origin = lo - margin
    counts = np.ceil((hi + margin - origin) / spacing).astype(int) + 1
    if int(np.prod(counts)) > MAX_GRID_POINTS:
        raise InputError("resolution", spacing, f"makes a grid of {int(np.prod(counts))} points "
                         f"(most {MAX_GRID_POINTS}): use a coarser one")  # fmt: skip
    axes = [origin[i] + spacing * np.arange(counts[i]) for i in range(3)]
    values = np.empty(tuple(counts), dtype=np.float32)
    yy, zz = np.meshgrid(axes[1], axes[2], indexing="ij")
    flags = None if inside is None else inside(axes)
    for i, x in enumerate(axes[0]):  # a slab at a time bounds the memory
        slab = np.stack([np.full(yy.size, x), yy.ravel(), zz.ravel()], axis=1)
        gap = np.minimum(distance(slab, band), band).reshape(yy.shape)
        values[i] = gap if flags is None else np.where(flags[i], -gap, gap)
    float32 = band * 2.0**-23
    error = spacing * math.sqrt(3.0) / 2.0 + value_error + float32
    return SdfGrid(origin, float(spacing), values, error, margin - value_error)


#: Bump when the grids' construction changes: cached grids of older versions are ignored.
GRID_VERSION = 1


def cached_grids(
    kind: str, key: tuple, build: Callable[[], tuple[SdfGrid, ...]]
) -> tuple[SdfGrid, ...]:
    """A shape's grids from the cache folder (``$CONTIPLAN_CACHE``, else
    ``~/.cache/contiplan``), keyed by a hash of everything they are made from; built and
    stored (atomically) when absent. A cache that cannot be written is skipped."""
    import hashlib
    import os
    import tempfile
    from pathlib import Path

    digest = hashlib.sha256(f"{kind}:{GRID_VERSION}".encode())
    for part in key:
        digest.update(np.ascontiguousarray(part).tobytes() if isinstance(part, np.ndarray)
                      else repr(part).encode())  # fmt: skip
    folder = Path(os.environ.get("CONTIPLAN_CACHE", Path.home() / ".cache" / "contiplan"))
    path = folder / "grids" / f"{digest.hexdigest()}.npz"
    if path.exists():
        try:
            with np.load(path) as stored:
                return tuple(
                    SdfGrid(stored[f"origin{i}"], float(stored[f"spacing{i}"]),
                            stored[f"values{i}"], float(stored[f"error{i}"]),
                            float(stored[f"outside{i}"]))
                    for i in range(int(stored["count"]))
                )  # fmt: skip
        except (OSError, KeyError, ValueError):
            pass  # a damaged entry: build again
    grids = build()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays: dict[str, Any] = {"count": len(grids)}
        for i, g in enumerate(grids):
            arrays.update({f"origin{i}": g.origin, f"spacing{i}": g.spacing,
                           f"values{i}": g.values, f"error{i}": g.error,
                           f"outside{i}": g.outside})  # fmt: skip
        handle, temporary = tempfile.mkstemp(suffix=".npz", dir=path.parent)
        with os.fdopen(handle, "wb") as out:
            np.savez(out, **arrays)
        os.replace(temporary, path)
    except OSError:
        pass
    return grids


def lower_bound(grids: tuple[SdfGrid, ...], points: ArrayLike) -> NDArray[np.float64]:
    """The best of the grids' lower bounds [mm] on the signed distance at points (n, 3)."""
    return np.max([g.lookup(points) for g in grids], axis=0)


@dataclass(frozen=True, eq=False)
class PointCloud(Shape):
    """Points [mm], shape (n, 3), each a ball of ``radius`` [mm]; ``source`` is its file."""

    shape: ClassVar[str] = "points"
    points: NDArray[np.float64]
    radius: float
    source: str = ""
    resolution: float = DEFAULT_SPACING
    _cache: dict = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        p = np.asarray(self.points, dtype=float)
        if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
            raise InputError("points", list(p.shape), "must be an (n, 3) array with n >= 1")
        bad = np.argwhere(~np.isfinite(p))
        if len(bad):
            i, j = bad[0]
            raise InputError(f"points[{i}][{j}]", float(p[i, j]), "must be finite")
        object.__setattr__(self, "points", p)
        object.__setattr__(self, "radius", positive("radius", self.radius))
        object.__setattr__(self, "resolution", positive("resolution", self.resolution))

    def signed_distance(self, points: ArrayLike) -> NDArray[np.float64]:
        from scipy.spatial import cKDTree

        tree = self._tree()
        gap, _ = tree.query(_points(points), workers=-1)
        assert isinstance(tree, cKDTree)
        return np.asarray(gap) - self.radius

    def _tree(self) -> Any:
        from scipy.spatial import cKDTree

        # sliding-midpoint splits: a balanced tree is many times slower on surfaces
        return self._once("tree", lambda: cKDTree(self.points, balanced_tree=False,
                                                  compact_nodes=False))  # fmt: skip

    def bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return self.points.min(axis=0) - self.radius, self.points.max(axis=0) + self.radius

    def grids(self) -> tuple[SdfGrid, SdfGrid]:
        """The packed grids, built once (KD-tree distances: exact, so no value error)."""
        tree = self._tree()

        # inside a ball the grids hold 0, not the depth: max(signed distance, 0) is
        # 1-Lipschitz too, and a lookup minus its error is then <= 0 there (a collision)
        def distance(points: NDArray[np.float64], bound: float) -> NDArray[np.float64]:
            gap = tree.query(points, distance_upper_bound=bound + self.radius)[0]
            return np.maximum(gap - self.radius, 0.0)

        key = (self.points, self.radius, self.resolution)
        return self._once("grids", lambda: cached_grids("points", key, lambda: distance_grids(
            self.bounds(), self.resolution, distance, None, 0.0)))  # fmt: skip

    def pack(self) -> tuple[int, NDArray[np.float64], tuple[SdfGrid, ...] | None]:
        return GRID, np.zeros(PARAMS), self.grids()

    def to_dict(self) -> dict[str, Any]:
        return {"shape": "points", "file": self.source, "radius": self.radius,
                "resolution": self.resolution}  # fmt: skip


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


def _points(points: ArrayLike) -> NDArray[np.float64]:
    return np.asarray(points, dtype=float).reshape(-1, 3)


def triangle_distances(points: ArrayLike, triangles: NDArray[np.float64]) -> NDArray[np.float64]:
    """Exact distance [mm] from each point (n, 3) to the nearest of the triangles (m, 3, 3),
    shape (n,): brute force over every triangle (Ericson's closest point by region)."""
    p = _points(points)
    best = np.full(len(p), np.inf)
    for start in range(0, len(triangles), 2048):
        tri = triangles[start : start + 2048]
        a, b, c = (tri[None, :, i, :] for i in range(3))
        x = p[:, None, :]
        best = np.minimum(best, np.linalg.norm(x - _closest_on_triangles(x, a, b, c), axis=-1)
                          .min(axis=1))  # fmt: skip
    return best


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

    @property
    def triangles(self) -> NDArray[np.float64]:
        """The faces' corners [mm], shape (F, 3, 3)."""
        return self.vertices[self.faces]

    def signed_distance(self, points: ArrayLike) -> NDArray[np.float64]:
        """Exact signed distance [mm] (brute force over the triangles: for checks)."""
        p = _points(points)
        gap = triangle_distances(p, self.triangles)
        if self.sign == "unsigned":
            return gap
        return np.where(self.contains(p), -gap, gap)

    def lower_distance(self, points: ArrayLike) -> NDArray[np.float64]:
        """A lower bound [mm] on the signed distance, within ``resolution / 8`` of it: the
        distance to the surface sampled so that every surface point is within that of a
        sample (a KD-tree), minus that; the sign by ray parity."""
        p = _points(points)
        tree, cover = self._index()[:2]
        gap = np.maximum(tree.query(p)[0] - cover, 0.0)
        if self.sign == "unsigned":
            return gap
        inside = self.contains(p)
        return np.where(inside, -(gap + 2.0 * cover), gap)

    def _index(self) -> tuple:
        """(KD-tree of the surface samples, their cover [mm], xy buckets of the faces)."""
        from scipy.spatial import cKDTree

        def build() -> tuple:
            cover = self.resolution / 8.0
            samples = surface_samples(self.triangles, cover)
            tree = cKDTree(samples, balanced_tree=False, compact_nodes=False)
            return tree, cover, _xy_buckets(self.triangles)

        return self._once("index", build)

    def contains(self, points: ArrayLike) -> NDArray[np.bool_]:
        """True for points (n, 3) inside the closed mesh: the parity of the triangles that
        a +z ray from the point crosses (the ray nudged so that it meets no edge exactly;
        candidates from the triangles over the point's xy bucket)."""
        p = _points(points)
        origin, size, table = self._index()[2]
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

    def pack(self) -> tuple[int, NDArray[np.float64], tuple[SdfGrid, ...] | None]:
        return GRID, np.zeros(PARAMS), self.grids()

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
