"""Reading obstacle geometry from files: meshes (STL, OBJ, PLY) and point clouds
(PLY, XYZ, .npy); file names relative to a scenario's folder.

trimesh reads the mesh formats (and PLY point clouds); nothing else of it is used. The
shape classes (:mod:`contiplan.scene.meshes`, :mod:`contiplan.scene.point_clouds`) build
themselves from what these functions read, once per file.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from contiplan.errors import InputError

if TYPE_CHECKING:
    from contiplan.scene.meshes import Mesh

MESH_SUFFIXES = (".stl", ".obj", ".ply")
POINT_SUFFIXES = (".ply", ".xyz", ".txt", ".npy")


def resolve(name: str, base: Path | None) -> Path:
    """The absolute path of the file ``name`` (relative to ``base`` when given), kept
    absolute so that a saved plan's scenario finds its files wherever the plan is read."""
    path = Path(name)
    if not path.is_absolute() and base is not None:
        path = base / path
    if not path.is_file():
        raise InputError("file", name, f"no such file ({path})")
    return path.resolve()


def stamp(path: Path) -> float:
    """The file's modification time [s]: part of the key of what is built from it."""
    return os.stat(path).st_mtime


def read_mesh(path: str, name: str) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """(vertices (V, 3), faces (F, 3)) of a mesh file; ``name`` is how errors call it."""
    if Path(path).suffix.lower() not in MESH_SUFFIXES:
        raise InputError("file", name, f"must be a mesh file ({', '.join(MESH_SUFFIXES)})")
    import trimesh

    try:
        loaded = trimesh.load(path, force="mesh", process=True)
    except Exception as exc:  # trimesh raises many kinds for a bad file
        raise InputError("file", name, f"cannot be read as a mesh ({exc})") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise InputError("file", name, "holds no triangles")
    return np.asarray(loaded.vertices, dtype=float), np.asarray(loaded.faces)


def read_points(path: str, name: str) -> NDArray[np.float64]:
    """The points (n, 3) of a point file; ``name`` is how errors call it."""
    suffix = Path(path).suffix.lower()
    if suffix not in POINT_SUFFIXES:
        raise InputError("file", name, f"must be a point file ({', '.join(POINT_SUFFIXES)})")
    try:
        if suffix == ".npy":
            points = np.load(path, allow_pickle=False)
        elif suffix == ".ply":
            import trimesh

            points = np.asarray(trimesh.load(path).vertices)  # type: ignore[attr-defined]
        else:
            points = np.loadtxt(path, ndmin=2)[:, :3]
    except Exception as exc:
        raise InputError("file", name, f"cannot be read as points ({exc})") from None
    return np.asarray(points, dtype=float)


def save_mesh(mesh: Mesh, path: str | os.PathLike) -> None:
    """Write a mesh as binary STL."""
    import trimesh

    trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).export(str(path))
