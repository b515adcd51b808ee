"""Signed distances sampled on grids: how shapes without a closed form reach compiled code.

A shape's signed distance is sampled once on a regular grid (:class:`SdfGrid`) and looked
up with trilinear interpolation; the lookup minus the grid's proven error is a lower bound
of the signed distance. Grids are dear to build, so they are cached on disk
(:func:`cached_grids`), keyed by a hash of what they are made from.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.errors import InputError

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
        p = np.asarray(points, dtype=float).reshape(-1, 3)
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
