"""Shared fixtures and hypothesis strategies."""

from __future__ import annotations

import itertools
import json
import os
import tempfile

import numpy as np
import pytest
from hypothesis import settings
from hypothesis import strategies as st

from contiplan import Obstacle, PotentialField, Robot, Scene, disk_centers, tip
from contiplan.planning.problem import Problem

# Signed-distance grids of shapes are cached on disk (contiplan.scene.shapes.cached_grids): a
# session starts with an empty cache of its own, so that every test builds what it checks.
os.environ["CONTIPLAN_CACHE"] = tempfile.mkdtemp(prefix="contiplan-cache-")

settings.register_profile("ci", deadline=None, max_examples=60)

settings.load_profile("ci")

PAPER_ROBOT = Robot((250.0, 250.0), 5, 30.0, 20.0)
#: The same robot with the paper's collision model (eq. 8: the disk centres only).
PAPER_DISKS = Robot((250.0, 250.0), 5, 30.0, 20.0, collision="disks")
PAPER_GOAL = np.array([207.96, 0.0, 431.75])
SINGLE = Scene([Obstacle((150.0, 0.0, 490.0), 20.0)])
DOUBLE = Scene([Obstacle((150.0, 0.0, 490.0), 20.0), Obstacle((100.0, -100.0, 450.0), 20.0)])


@pytest.fixture
def paper_robot() -> Robot:
    return PAPER_ROBOT


@pytest.fixture(scope="session")
def plan_path(tmp_path_factory):
    """A reached paper-single plan, saved as `contiplan plan --json` saves it."""
    from contiplan import load_scenario
    from contiplan.io.records import plan_record
    from contiplan.pipeline import plan_scenario

    record = plan_record(plan_scenario(load_scenario("paper-single"), seed=0))
    assert record["status"] == "reached"
    path = tmp_path_factory.mktemp("plan") / "plan.json"
    path.write_text(json.dumps(record, default=float))
    return path


@st.composite
def robots(
    draw, max_segments: int = 4, chain: bool | None = None, collision: str | None = None
) -> Robot:
    """Random robots: N in 1..max_segments, k in 1..8, lengths 20..400 mm, either collision
    model (SPEC §11) unless one is given."""
    n = draw(st.integers(1, max_segments))
    k = draw(st.integers(1, 8))
    use_chain = draw(st.booleans()) if chain is None else chain
    r = draw(st.floats(0.0, 30.0))
    d = draw(st.floats(0.0, 40.0))
    model = collision or draw(st.sampled_from(["body", "disks"]))
    if use_chain:
        half = draw(st.floats(2.0, 40.0))
        return Robot((2 * k * half,) * n, k, d, r, model="disk-chain", disk_half_spacing=half,
                     collision=model)  # fmt: skip
    lengths = tuple(draw(st.floats(20.0, 400.0)) for _ in range(n))
    return Robot(lengths, k, d, r, collision=model)


@st.composite
def configurations(draw, robot: Robot, special: bool = True) -> np.ndarray:
    """Random configurations within the robot's limits, often with exact 0, 1e-12, ~+-pi bends."""
    values = []
    for j in range(robot.dof):
        lo, hi = robot.angle_min[j], robot.angle_max[j]
        pool = [st.floats(lo, hi)]
        if special and j % 2 == 0:
            pool.append(st.sampled_from([v for v in (0.0, 1e-12, -1e-12, 1e-9) if lo <= v <= hi]))
        values.append(draw(st.one_of(pool)))
    return np.array(values)


def caged_start_problem() -> Problem:
    """A one-segment robot whose straight tip sits under a closed cap of spheres: it cannot
    bend more than about 0.18 rad in any direction, so no collision-free motion leads to the
    free goal configuration [1.2, 0.5] outside the cap (the start and goal are in different
    components of the free space)."""
    robot = Robot((250.0,), 5, 30.0, 20.0)
    top = disk_centers(robot, np.zeros(2))[-1]
    directions = np.array([d for d in itertools.product([-1, 0, 1], repeat=3) if any(d)], float)
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    cap = [Obstacle(tuple(top + 75.0 * d), 25.0) for d in directions if d[2] >= 0]
    goal_q = np.array([1.2, 0.5])
    return Problem(robot, Scene(cap), PotentialField(), np.zeros(2), tip(robot, goal_q), 0.5,
                   goal_configuration=goal_q)  # fmt: skip


def pytest_configure(config):
    # The property tests draw robots whose body may be thicker than a short segment: valid,
    # if odd, and the warning that a user gets for it says nothing to a random robot.
    config.addinivalue_line(
        "filterwarnings",
        "ignore:robot.body_radius.*larger than the shortest segment:contiplan.errors.UnitWarning",
    )
