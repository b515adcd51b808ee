"""A shape of a program's own, added from outside the package (docs/extending.md): one class,
plus its drawing and its physics geoms, and every part of contiplan takes it."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest
from numpy.typing import ArrayLike, NDArray

from contiplan.io.scenario_files import load_scenario, scenario_from_dict, scenario_to_dict
from contiplan.pipeline import plan_scenario
from contiplan.planning.dense_check import sampled_clearance, trajectory_clearance
from contiplan.planning.problem import Problem
from contiplan.scene.shapes import SHAPES, Shape
from contiplan.validate import positive, vector

CENTER = (150.0, 30.0, 490.0)


@pytest.fixture
def torus_class():
    """A torus around a vertical axis: the class is made (and so registered) here, and
    unregistered afterwards, so that no other test sees it."""

    @dataclass(frozen=True)
    class Torus(Shape):
        """A ring of tube radius ``minor`` [mm] around a circle of radius ``major`` [mm]
        centred at ``center``, in a horizontal plane."""

        shape: ClassVar[str] = "torus"
        required: ClassVar[tuple[str, ...]] = ("center", "major", "minor")
        center: tuple[float, float, float]
        major: float
        minor: float

        def __post_init__(self) -> None:
            object.__setattr__(self, "center", vector("center", self.center, 3))
            object.__setattr__(self, "major", positive("major", self.major, "mm"))
            object.__setattr__(self, "minor", positive("minor", self.minor, "mm"))

        @classmethod
        def from_table(cls, table: Mapping[str, Any], base: Path | None) -> Torus:
            return cls(tuple(table["center"]), table["major"], table["minor"])

        def signed_distance(self, points: ArrayLike) -> NDArray[np.float64]:
            p = np.asarray(points, dtype=float).reshape(-1, 3) - np.asarray(self.center)
            ring = np.hypot(p[:, 0], p[:, 1]) - self.major
            return np.hypot(ring, p[:, 2]) - self.minor

        def bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
            reach = np.array([self.major + self.minor] * 2 + [self.minor])
            return np.asarray(self.center) - reach, np.asarray(self.center) + reach

        def to_dict(self) -> dict[str, Any]:
            return {"shape": "torus", "center": list(self.center), "major": self.major,
                    "minor": self.minor}  # fmt: skip

    from contiplan.sim.obstacles import Geom, obstacle_geoms
    from contiplan.viz.shapes import Drawing, drawing

    @drawing.register(Torus)
    def _(torus: Torus) -> Drawing:
        around = np.linspace(0.0, 2 * math.pi, 24, endpoint=False)
        ring = np.stack([np.cos(around), np.sin(around), np.zeros_like(around)], axis=1)
        return Drawing("torus", points=np.asarray(torus.center) + torus.major * ring)

    @obstacle_geoms.register(Torus)
    def _(torus: Torus) -> list[Geom]:
        around = np.linspace(0.0, 2 * math.pi, 24, endpoint=False)
        centers = np.asarray(torus.center) + torus.major * np.stack(
            [np.cos(around), np.sin(around), np.zeros_like(around)], axis=1)  # fmt: skip
        return [Geom("sphere", (torus.minor * 1e-3,), tuple(c * 1e-3)) for c in centers]

    yield Torus
    del SHAPES["torus"]


def _scenario() -> dict:
    data = scenario_to_dict(load_scenario("paper-single"))
    data.pop("tracking", None)
    data["obstacles"] = [{"shape": "torus", "center": list(CENTER), "major": 30.0, "minor": 12.0}]
    return data


def test_a_shape_from_outside_the_package_is_read_checked_and_written(torus_class):
    scenario = scenario_from_dict(_scenario())
    (torus,) = scenario.scene.shapes
    assert isinstance(torus, torus_class)
    assert scenario_to_dict(scenario)["obstacles"] == _scenario()["obstacles"]
    bad = _scenario()
    bad["obstacles"][0]["minor"] = -1.0
    with pytest.raises(Exception, match=r"obstacles\[0\]\.minor = -1.0: must be"):
        scenario_from_dict(bad)
    bad["obstacles"][0]["radius"] = 2.0
    with pytest.raises(Exception, match="radius"):
        scenario_from_dict(bad)


def test_the_compiled_kernels_take_it_as_a_grid_of_its_own_distance(torus_class):
    """No compiled code was written for the torus: it is packed as grids of its signed
    distance, whose lower bound the compiled clearance never exceeds."""
    scenario = scenario_from_dict(_scenario())
    problem = Problem.from_scenario(scenario)
    rng = np.random.default_rng(4)
    for q in rng.uniform(problem.lower, problem.upper, size=(60, problem.robot.dof)):
        compiled = problem.kernel.evaluate(q)[2]
        exact = float(sampled_clearance(scenario.robot, scenario.scene, q).min())
        assert compiled <= exact + 1e-9


def test_plans_around_it_are_free_and_it_is_drawn_and_simulated(torus_class, tmp_path):
    scenario = scenario_from_dict(_scenario())
    problem = Problem.from_scenario(scenario)
    # in the way: the straight motion to the paper's goal configuration hits it
    assert not problem.motion_is_free(problem.start, [0.4, 0.0, 0.6, 0.0])
    outcome = plan_scenario(scenario, "bas-apf", 0)
    assert outcome.reached, (outcome.result.status, outcome.result.reason)
    assert trajectory_clearance(scenario.robot, scenario.scene, outcome.trajectory) > 0

    from contiplan.sim.obstacles import obstacle_geoms
    from contiplan.viz.shapes import drawings

    (torus,) = scenario.scene.shapes
    assert drawings([torus])[0].label == "torus"
    assert len(obstacle_geoms(torus)) == 24
