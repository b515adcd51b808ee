"""The artificial potential field (SPEC §5, paper eq. 9-12).

``U = U_att + U_rep``. The attraction acts on the tip's distance ``rho`` to the target; the
repulsion acts on every spacer disk (``robot.collision = "disks"``, eq. 11) or on the nearest
point of every piece of the body axis between two disks (``"body"``, SPEC §11), and every
obstacle, and is summed over them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.errors import InputError
from contiplan.robot.backbone import piece_distances
from contiplan.robot.kinematics import Robot, disk_centers
from contiplan.scene.obstacles import Scene
from contiplan.validate import positive

Attraction = Literal["continuous", "paper"]


@dataclass(frozen=True)
class PotentialField:
    """Gains and ranges of the potential field.

    Attributes:
        k_a: attractive gain (paper: 10).
        k_r: repulsive gain [mm] (paper: 1).
        d_att: distance [mm] where the attraction turns from quadratic to conic.
        d_0: influence range [mm] of the repulsion, measured from the obstacle centre to a
            disk centre or to the body's axis (paper: 60).
        attraction: ``"continuous"`` (default): ``k_a rho^2`` inside ``d_att`` and
            ``k_a (2 d_att rho - d_att^2)`` outside, continuous with a continuous slope;
            ``"paper"``: eq. 10 as printed, ``k_a rho^2`` inside and ``k_a rho`` outside,
            discontinuous at ``d_att`` unless ``d_att = 1``.
    """

    k_a: float = 10.0
    k_r: float = 1.0
    d_att: float = 10.0
    d_0: float = 60.0
    attraction: Attraction = "continuous"

    def __post_init__(self) -> None:
        for name in ("k_a", "k_r", "d_att", "d_0"):
            positive(name, getattr(self, name))
        if self.attraction not in ("continuous", "paper"):
            raise InputError("attraction", self.attraction, "must be 'continuous' or 'paper'")

    def attractive(self, rho: ArrayLike) -> NDArray[np.float64]:
        """Attractive potential (eq. 10) of tip distances rho [mm], same shape."""
        rho = np.asarray(rho, dtype=float)
        near = self.k_a * rho**2
        if self.attraction == "paper":
            far = self.k_a * rho
        else:
            far = self.k_a * (2 * self.d_att * rho - self.d_att**2)
        return np.where(rho <= self.d_att, near, far)

    def repulsive(self, distance: ArrayLike, limit: ArrayLike) -> NDArray[np.float64]:
        """Repulsive potential (eq. 11) of centre distances [mm] against ``limit = D + d``.

        +inf inside the limit, ``k_r (1/distance - 1/d_0)`` up to ``d_0``, 0 beyond.
        """
        distance = np.asarray(distance, dtype=float)
        with np.errstate(divide="ignore"):
            inside = self.k_r * (1.0 / distance - 1.0 / self.d_0)
        out = np.where(distance > self.d_0, 0.0, inside)
        return np.where(distance <= limit, np.inf, out)

    def potential(
        self, robot: Robot, scene: Scene, target: ArrayLike, q: ArrayLike
    ) -> NDArray[np.float64] | float:
        """Total potential U(q) (eq. 9, 12), shape (...,), for q (..., 2N); target [mm] (3,)."""
        q = robot.check_configuration(q)
        p = disk_centers(robot, q)  # (..., N*k, 3); the last disk is the tip
        rho = np.linalg.norm(p[..., -1, :] - np.asarray(target, dtype=float), axis=-1)
        total = self.attractive(rho)
        if scene.obstacles:
            if robot.collision == "disks":
                gap = np.linalg.norm(p[..., :, None, :] - scene.centers, axis=-1)
            else:
                gap = piece_distances(robot, q, scene.centers)
            rep = self.repulsive(gap, scene.radii + robot.body_radius)
            total = total + rep.sum(axis=(-2, -1))
        return float(total) if np.ndim(total) == 0 else total
