"""Point clouds as obstacles: every point a ball of one radius."""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.errors import InputError
from contiplan.robot.backbone import segment_distances
from contiplan.scene.meshes import CHORD_HALF, EXACT_WITHIN
from contiplan.scene.sdf_grids import DEFAULT_SPACING, SdfGrid, cached_grids, distance_grids
from contiplan.scene.shape_files import read_points, resolve, stamp
from contiplan.scene.shapes import Shape, as_points
from contiplan.validate import positive


@dataclass(frozen=True, eq=False)
class PointCloud(Shape):
    """Points [mm], shape (n, 3), each a ball of ``radius`` [mm]; ``source`` is its file."""

    shape: ClassVar[str] = "points"
    required: ClassVar[tuple[str, ...]] = ("file", "radius")
    optional: ClassVar[tuple[str, ...]] = ("resolution",)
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

    @classmethod
    def from_table(cls, table: Mapping[str, Any], base: Path | None) -> PointCloud:
        """The points of a table: its ``file`` read once (:mod:`contiplan.scene.shape_files`)."""
        path = resolve(table["file"], base)
        return _cloud_file(str(path), stamp(path), table["radius"], table.get("resolution", 2.0))

    def signed_distance(self, points: ArrayLike) -> NDArray[np.float64]:
        from scipy.spatial import cKDTree

        tree = self._tree()
        gap, _ = tree.query(as_points(points), workers=-1)
        assert isinstance(tree, cKDTree)
        return np.asarray(gap) - self.radius

    def segment_lower(
        self, a: NDArray[np.float64], b: NDArray[np.float64], bound: float
    ) -> NDArray[np.float64]:
        """A lower bound of the signed distance over each segment a-b (m, 3): the nearest
        point's distance to its midpoint less half its length and the radius; and, for a
        segment of at most ``2 CHORD_HALF`` whose bound is below ``bound``, the exact
        distance from the segment to the points near it, less the radius."""
        tree = self._tree()
        mid, half = 0.5 * (a + b), 0.5 * np.linalg.norm(b - a, axis=1)
        out = np.asarray(tree.query(mid)[0], dtype=float) - half - self.radius
        todo = np.flatnonzero((out < bound) & (half <= CHORD_HALF))
        if len(todo):
            reach = min(max(bound, 0.0), EXACT_WITHIN) + self.radius + 1e-6
            radius = half[todo] + reach
            lists = tree.query_ball_point(mid[todo], radius)
            exact = radius - half[todo] - self.radius  # none nearer when none is listed
            counts = np.array([len(c) for c in lists])
            if counts.sum():
                owner = np.repeat(np.arange(len(todo)), counts)
                index = np.concatenate([np.asarray(c, dtype=np.int64) for c in lists if len(c)])
                gap = segment_distances(self.points[index], a[todo][owner], b[todo][owner])
                np.minimum.at(exact, owner, gap - self.radius)
            out[todo] = exact
        return out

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

    def to_dict(self) -> dict[str, Any]:
        return {"shape": "points", "file": self.source, "radius": self.radius,
                "resolution": self.resolution}  # fmt: skip


@functools.lru_cache(maxsize=16)
def _cloud_file(path: str, stamp: float, radius: float, resolution: float) -> PointCloud:
    """The cloud of a file, built once per file version (``stamp``) and parameters, so that
    its grids are built once too."""
    return PointCloud(read_points(path, path), radius, path, resolution)
