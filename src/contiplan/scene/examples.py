"""Example obstacle geometry made by code (no download): a tortuous vessel mesh, a shelf of
boxes, and a noisy point cloud sampled from the vessel.

:func:`write_examples` writes them beside the built-in scenarios that use them
(``vessel``, ``shelf``, ``vessel-cloud``); the files are shipped, and a test checks that
this code makes them again.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from contiplan.scene.meshes import Mesh, tube_surface
from contiplan.scene.point_clouds import PointCloud
from contiplan.scene.shapes import Box


def vessel_mesh(around: int = 64, along: int = 171, radius: float = 22.0) -> Mesh:
    """A closed tube of ``radius`` [mm] along a tortuous curve across the robot's workspace
    (x from -220 to 220 mm at heights 380-480 mm), capped at both ends: ``2 * around *
    (along - 1) + 2 * around`` triangles (21,888 by default)."""
    s = np.linspace(0.0, 1.0, along)
    curve = np.stack([
        -220.0 + 440.0 * s,
        120.0 + 60.0 * np.sin(3.0 * np.pi * s),
        430.0 + 50.0 * np.sin(2.0 * np.pi * s + 0.7),
    ], axis=1)  # fmt: skip
    tangent = curve[1] - curve[0]
    normal = np.cross(tangent / np.linalg.norm(tangent), [0.0, 0.0, 1.0])
    vertices, tube = tube_surface(curve, radius, around, normal / np.linalg.norm(normal))
    faces = tube.tolist()
    first, last = len(vertices), len(vertices) + 1
    vertices = np.vstack([vertices, curve[0], curve[-1]])
    for j in range(around):
        faces.append((first, (j + 1) % around, j))
        top = (along - 1) * around
        faces.append((last, top + j, top + (j + 1) % around))
    return Mesh(vertices, np.asarray(faces), source="vessel.stl")


def shelf_boxes() -> list[Box]:
    """A shelf: two side walls, three boards and a back panel [mm], beside the robot."""
    return [
        Box((-160.0, 200.0, 300.0), (10.0, 80.0, 300.0)),
        Box((160.0, 200.0, 300.0), (10.0, 80.0, 300.0)),
        Box((0.0, 200.0, 200.0), (150.0, 80.0, 6.0)),
        Box((0.0, 200.0, 400.0), (150.0, 80.0, 6.0)),
        Box((0.0, 200.0, 600.0), (150.0, 80.0, 6.0)),
        Box((0.0, 285.0, 300.0), (170.0, 5.0, 300.0)),
        Box((0.0, -150.0, 380.0), (60.0, 8.0, 40.0), (0.9238795, 0.0, 0.0, 0.3826834)),
    ]


def vessel_cloud(count: int = 100_000, noise: float = 0.5, seed: int = 0) -> NDArray:
    """``count`` points [mm] uniform on the vessel's surface, with Gaussian noise of ``noise``
    mm: each on a triangle drawn with a probability in proportion to its area, at a uniform
    point of it.

    The draw depends on the mesh's coordinates only through sums and comparisons that a
    last-bit difference (numpy's results vary by CPU) moves by as little: the same seed
    gives the same cloud, to float precision, on any machine.
    """
    rng = np.random.default_rng(seed)
    triangles = vessel_mesh().triangles
    a = triangles[:, 0]
    ab, ac = triangles[:, 1] - a, triangles[:, 2] - a
    area = np.linalg.norm(np.cross(ab, ac), axis=1)
    chosen = rng.choice(len(triangles), count, p=area / area.sum())
    u, v = rng.random((2, count))
    outside = u + v > 1.0  # folded back into the triangle: uniform on it
    u[outside], v[outside] = 1.0 - u[outside], 1.0 - v[outside]
    points = a[chosen] + u[:, None] * ab[chosen] + v[:, None] * ac[chosen]
    return points + rng.normal(scale=noise, size=points.shape)


def cloud_shape(points: NDArray, source: str = "vessel-cloud.npy") -> PointCloud:
    """The cloud as obstacles: each point a 1.5 mm ball."""
    return PointCloud(points, 1.5, source=source)


def write_examples(folder: str | os.PathLike) -> list[str]:
    """Write ``vessel.stl`` and ``vessel-cloud.npy`` into ``folder`` (the built-in scenarios'
    folder holds the shipped copies); the names written."""
    from contiplan.scene.shape_files import save_mesh

    out = Path(folder)
    save_mesh(vessel_mesh(), out / "vessel.stl")
    np.save(out / "vessel-cloud.npy", vessel_cloud().astype(np.float32))
    return ["vessel.stl", "vessel-cloud.npy"]
