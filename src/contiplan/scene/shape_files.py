"""Obstacle shapes from scenario tables and files (SPEC §13): meshes (STL, OBJ, PLY) and
point clouds (PLY, XYZ, .npy), read once per file and kept.

trimesh reads the mesh formats (and PLY point clouds); nothing else of it is used.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from contiplan.errors import InputError
from contiplan.scene.meshes import Mesh
from contiplan.scene.point_clouds import PointCloud
from contiplan.scene.shapes import quaternion_matrix

MESH_SUFFIXES = (".stl", ".obj", ".ply")
POINT_SUFFIXES = (".ply", ".xyz", ".txt", ".npy")


def mesh_from_table(table: Mapping[str, Any], base: Path | None) -> Mesh:
    """A mesh table's mesh: its file read once, the table's transform applied."""
    # kept as the absolute path: a saved plan's scenario then finds its files wherever the
    # plan is read
    path = _resolve(table["file"], base).resolve()
    return _mesh(str(path), _stamp(path), table.get("scale", 1.0),
                 tuple(table.get("position", (0.0, 0.0, 0.0))),
                 tuple(table.get("rotation", (1.0, 0.0, 0.0, 0.0))),
                 table.get("sign", "signed"), table.get("resolution", 2.0),
                 str(path))  # fmt: skip


def cloud_from_table(table: Mapping[str, Any], base: Path | None) -> PointCloud:
    """A points table's cloud: its file read once."""
    path = _resolve(table["file"], base).resolve()
    return _points(str(path), _stamp(path), table["radius"], table.get("resolution", 2.0),
                   str(path))  # fmt: skip


def _resolve(name: str, base: Path | None) -> Path:
    path = Path(name)
    if not path.is_absolute() and base is not None:
        path = base / path
    if not path.is_file():
        raise InputError("file", name, f"no such file ({path})")
    return path


def _stamp(path: Path) -> float:
    return os.stat(path).st_mtime


@functools.lru_cache(maxsize=16)
def _mesh(path: str, stamp: float, scale: float, position: tuple, rotation: tuple, sign: str,
          resolution: float, name: str) -> Mesh:  # fmt: skip
    if Path(path).suffix.lower() not in MESH_SUFFIXES:
        raise InputError("file", name, f"must be a mesh file ({', '.join(MESH_SUFFIXES)})")
    import trimesh

    try:
        loaded = trimesh.load(path, force="mesh", process=True)
    except Exception as exc:  # trimesh raises many kinds for a bad file
        raise InputError("file", name, f"cannot be read as a mesh ({exc})") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise InputError("file", name, "holds no triangles")
    rot = quaternion_matrix(rotation)
    vertices = (float(scale) * np.asarray(loaded.vertices)) @ rot.T + np.asarray(position)
    transform: dict[str, Any] = {}
    if scale != 1.0:
        transform["scale"] = scale
    if any(position):
        transform["position"] = list(position)
    if tuple(rotation) != (1.0, 0.0, 0.0, 0.0):
        transform["rotation"] = list(rotation)
    return Mesh(vertices, np.asarray(loaded.faces), sign, name, transform, resolution)


@functools.lru_cache(maxsize=16)
def _points(path: str, stamp: float, radius: float, resolution: float, name: str) -> PointCloud:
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
    return PointCloud(np.asarray(points, dtype=float), radius, name, resolution)


def save_mesh(mesh: Mesh, path: str | os.PathLike) -> None:
    """Write a mesh as binary STL."""
    import trimesh

    trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).export(str(path))
