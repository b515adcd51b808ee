"""The leader's path of a follow-the-leader deployment: a curve parametrised by arc length.

In a follow-the-leader deployment the insertion stage pushes the robot along a
curve while the segments bend so that the body lies on it: the body's point at arc length
u from the segments' base sits at the curve's ``sigma_0 + (s - min) + u``, where sigma_0 is
the curve's point at the bottom of the stage's shaft. :class:`Curve` is that curve, a
polyline; :func:`leader_curve` finds it for a problem:

* through a tube, the tube's centerline, cut at its point nearest the goal and
  continued straight to the goal when the goal is off it;
* among obstacles, the body of a free goal configuration found by inverse kinematics (its
  shaft, then its arcs): every configuration of a deployment that follows it lies on the
  body of a configuration known to be free.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.errors import InputError
from contiplan.planning.ik import IKOptions, solve_ik
from contiplan.planning.problem import Problem
from contiplan.robot.backbone import backbone_samples
from contiplan.scene.shapes import Tube


@dataclass(frozen=True, eq=False)
class Curve:
    """A polyline through ``points`` (n, 3) [mm], parametrised by arc length sigma [mm]."""

    points: NDArray[np.float64]
    #: Arc length [mm] at each point, shape (n,), from 0.
    sigma: NDArray[np.float64] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        p = np.asarray(self.points, dtype=float)
        keep = np.concatenate([[True], np.linalg.norm(np.diff(p, axis=0), axis=1) > 1e-9])
        p = p[keep]
        if len(p) < 2:
            raise InputError("leader path", p.tolist(), "needs two distinct points")
        object.__setattr__(self, "points", p)
        steps = np.linalg.norm(np.diff(p, axis=0), axis=1)
        object.__setattr__(self, "sigma", np.concatenate([[0.0], np.cumsum(steps)]))

    @property
    def length(self) -> float:
        """Total arc length [mm]."""
        return float(self.sigma[-1])

    def at(self, sigma: ArrayLike) -> NDArray[np.float64]:
        """Points [mm] at arc lengths sigma (...,), shape (..., 3); beyond either end the
        curve goes on straight along its end's direction."""
        s = np.asarray(sigma, dtype=float)
        knots = self.sigma
        inside = np.stack([np.interp(s, knots, self.points[:, a]) for a in range(3)], -1)
        first = self.points[1] - self.points[0]
        last = self.points[-1] - self.points[-2]
        first /= np.linalg.norm(first)
        last /= np.linalg.norm(last)
        before = self.points[0] + s[..., None] * first
        after = self.points[-1] + (s - knots[-1])[..., None] * last
        out = np.where((s < 0)[..., None], before, inside)
        return np.where((s > knots[-1])[..., None], after, out)

    def project(self, point: ArrayLike) -> tuple[float, float]:
        """(sigma [mm], distance [mm]) of the point nearest to ``point`` (3,) on the curve
        continued straight beyond its ends (sigma may be < 0 or > length)."""
        p = np.asarray(point, dtype=float)
        a, b = self.points[:-1], self.points[1:]
        ab = b - a
        t = np.sum((p - a) * ab, axis=1) / np.sum(ab * ab, axis=1)
        low = np.zeros_like(t)
        high = np.ones_like(t)
        low[0], high[-1] = -np.inf, np.inf
        t = np.clip(t, low, high)
        gaps = np.linalg.norm(a + t[:, None] * ab - p, axis=1)
        i = int(np.argmin(gaps))
        return float(self.sigma[i] + t[i] * np.linalg.norm(ab[i])), float(gaps[i])

    def cut(self, sigma: float) -> Curve:
        """The curve from its start up to arc length sigma [mm]."""
        knots = self.sigma
        keep = self.points[knots < sigma]
        return Curve(np.vstack([keep, self.at(sigma)]))


def leader_curve(problem: Problem, rng: np.random.Generator, time_limit: float) -> Curve:
    """The curve the body should follow to the goal (see the module docstring).

    Raises InputError when there is no stage or no way to make one (no free goal
    configuration within ``time_limit`` [s]).
    """
    robot = problem.robot
    if robot.insertion is None:
        raise InputError("robot.insertion", None, "follow-the-leader needs an insertion stage")
    tubes = [shape for shape in problem.scene.shapes if isinstance(shape, Tube)]
    if tubes:
        curve = min((Curve(t.centerline) for t in tubes), key=lambda c: c.project(problem.goal)[1])
        sigma, gap = curve.project(problem.goal)
        curve = curve.cut(sigma)
        return Curve(np.vstack([curve.points, problem.goal])) if gap > 1e-6 else curve
    return _goal_body(problem, rng, time_limit)


def _goal_body(problem: Problem, rng: np.random.Generator, time_limit: float) -> Curve:
    """The shaft and body of a free goal configuration, as a curve."""
    robot = problem.robot
    assert robot.insertion is not None
    seed = np.array(problem.start, dtype=float)
    seed[0] = problem.upper[0]  # deployed as far as the shaft allows: the longest straight lead
    found = solve_ik(problem, rng, IKOptions(time_limit=time_limit, clearance_goal=10.0),
                     seeds=np.vstack([seed, problem.start]))  # fmt: skip
    if not found.success:
        raise InputError("goal.position", problem.goal.tolist(),
                         f"has no free goal configuration to lead to ({found.reason})")  # fmt: skip
    body = backbone_samples(robot, found.q, 4)
    bottom = np.array([0.0, 0.0, robot.insertion[0]])
    return Curve(np.vstack([bottom, body]))
