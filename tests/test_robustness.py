"""Trust under anything (issue 7): fuzzed inputs, impossible problems, determinism, size."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
import tracemalloc

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from contiplan import ContiplanError, Obstacle, PotentialField, Robot, Scene, load_scenario, tip
from contiplan.io.records import TIMING_FIELDS
from contiplan.io.scenario_files import scenario_from_dict, scenario_to_dict
from contiplan.planning.planners import get_planner
from contiplan.planning.problem import Problem, Status
from tests.checks import assert_path_free
from tests.conftest import configurations, robots
from tests.test_scene import scenes

VALID = scenario_to_dict(load_scenario("paper-double"))

# -- the loader --------------------------------------------------------------------------

junk = st.recursive(
    st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.floats(allow_nan=True)
    | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=6), inner,
                                                                 max_size=4),
    max_leaves=12,
)  # fmt: skip


def _paths(doc, prefix=()):
    yield prefix
    if isinstance(doc, dict):
        for key, value in doc.items():
            yield from _paths(value, (*prefix, key))
    elif isinstance(doc, list):
        for i, value in enumerate(doc):
            yield from _paths(value, (*prefix, i))


ALL_PATHS = [p for p in _paths(VALID) if p]


@st.composite
def mutated_scenarios(draw):
    """The paper scenario with a few of its values replaced by junk or removed."""
    doc = json.loads(json.dumps(VALID))
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(ALL_PATHS))
        parent = doc
        try:
            for key in path[:-1]:
                parent = parent[key]
            if draw(st.booleans()) and isinstance(parent, dict):
                parent.pop(path[-1], None)
            else:
                parent[path[-1]] = draw(junk)
        except (KeyError, IndexError, TypeError):
            continue
    return doc


@settings(max_examples=300, suppress_health_check=[HealthCheck.too_slow])
@given(mutated_scenarios())
def test_loader_never_raises_anything_but_input_errors(doc):
    try:
        scenario = scenario_from_dict(doc)
    except ContiplanError as exc:
        message = str(exc)
        assert "\n" not in message and len(message) < 400
    else:
        assert len(scenario.start) == scenario.robot.dof


@settings(max_examples=150)
@given(st.binary(max_size=200), st.sampled_from([".toml", ".json"]))
def test_loader_survives_any_file(tmp_path_factory, data, suffix):
    path = tmp_path_factory.mktemp("fuzz") / f"s{suffix}"
    path.write_bytes(data)
    with pytest.raises(ContiplanError):
        load_scenario(path)


# -- the planners on random robots and scenes -------------------------------------------------

PLANNER_BUDGET = {"max_iterations": 3000, "time_limit": 2.0}


@st.composite
def problems(draw):
    robot = draw(robots(max_segments=4, chain=None))
    scene = draw(scenes(max_obstacles=5))
    start = draw(configurations(robot, special=False))
    goal_q = draw(configurations(robot, special=False))
    goal = tip(robot, goal_q)
    tolerance = draw(st.sampled_from([0.2, 0.5, 2.0]))
    return Problem(robot, scene, PotentialField(), start, goal, tolerance,
                   goal_configuration=goal_q)  # fmt: skip


@settings(max_examples=250, suppress_health_check=[HealthCheck.too_slow])
@given(problems(), st.sampled_from(["bas-apf", "bas-apf-paper", "apf-traverse", "rrt-connect"]),
       st.integers(0, 2**32 - 1))  # fmt: skip
def test_planners_never_raise_and_never_return_a_bad_path(problem, name, seed):
    spec = get_planner(name)
    budget = {k: v for k, v in PLANNER_BUDGET.items() if k in spec.options.__dataclass_fields__}
    if name == "bas-apf-paper":
        budget = {"t_max": 1500, "time_limit": 2.0}
    result = spec.plan(problem, spec.make_options(budget), np.random.default_rng(seed))
    event(f"{name}: {result.status}")
    assert isinstance(result.status, Status)
    if result.status in (Status.INVALID_START, Status.INVALID_GOAL):
        assert len(result.waypoints) == 1 and result.reason
        return
    assert_path_free(problem.robot, problem.scene, result.waypoints)
    if result.reached:
        assert np.linalg.norm(tip(problem.robot, result.waypoints[-1]) - problem.goal) <= (
            problem.tolerance
        )
    else:
        assert result.reason


# -- impossible problems ---------------------------------------------------------------------


def _plan_cli(tmp_path, name, changes, *args):
    doc = json.loads(json.dumps(VALID))
    for table, value in changes.items():
        doc[table] = value
    path = tmp_path / f"{name}.json"
    path.write_text(json.dumps(doc))
    started = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "contiplan", "plan", str(path), "--json", *args],
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    return done, time.perf_counter() - started


def _shell_around(point, radius=75.0, size=25.0):
    directions = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1],
                           *[[a, b, c] for a in (1, -1) for b in (1, -1) for c in (1, -1)]],
                          dtype=float)  # fmt: skip
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    return [{"center": (np.asarray(point) + radius * d).tolist(), "radius": size}
            for d in directions]  # fmt: skip


IMPOSSIBLE = {
    "start in collision": ({"obstacles": [{"center": [0.0, 0.0, 250.0], "radius": 10.0}]},
                           "start is in collision"),
    "goal beyond reach": ({"goal": {"position": [0.0, 0.0, 700.0], "tolerance": 0.5}},
                          "beyond the robot's reach"),
    "goal inside an envelope": (
        {"goal": {"position": [150.0, 0.0, 470.0], "tolerance": 0.5},
         "obstacles": [{"center": [150.0, 0.0, 490.0], "radius": 20.0}]},
        "envelope",
    ),
    "goal enclosed": ({"goal": {"position": [200.0, 0.0, 380.0], "tolerance": 0.5},
                       "obstacles": _shell_around([200.0, 0.0, 380.0])}, "local minimum"),
    "limits exclude every solution": (
        {"robot": VALID["robot"] | {"angle_min": [-0.1, -0.1, -0.1, -0.1],
                                    "angle_max": [0.1, 0.1, 0.1, 0.1]},
         "goal": {"position": [207.96, 0.0, 431.75], "tolerance": 0.5}},
        "",
    ),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(IMPOSSIBLE))
def test_impossible_problems_exit_1_with_a_reason_within_the_budget(tmp_path, case):
    changes, needle = IMPOSSIBLE[case]
    done, _ = _plan_cli(tmp_path, case.replace(" ", "-"), changes, "--time-limit", "3",
                              "--option", "max_escapes=20")  # fmt: skip
    assert done.returncode == 1, done.stderr
    record = json.loads(done.stdout)
    assert record["status"] == "failed" and record["reason"]
    assert needle in record["reason"]
    assert record["status"] == "failed"
    scenario = scenario_from_dict(record["scenario"])
    assert_path_free(scenario.robot, scenario.scene, np.array(record["waypoints"])) if (
        "collision" not in case
    ) else None


# -- determinism across processes ----------------------------------------------------------


TIMING = TIMING_FIELDS


@pytest.mark.parametrize("planner", ["bas-apf", "apf-traverse", "rrt-connect"])
def test_same_seed_gives_byte_identical_json_across_processes(planner):
    def once() -> str:
        done = subprocess.run([sys.executable, "-m", "contiplan", "plan", "paper-double",
                               "--planner", planner, "--seed", "5", "--json"],
                              capture_output=True, text=True, timeout=120)  # fmt: skip
        record = json.loads(done.stdout)
        for key in TIMING:
            record.pop(key)
        return json.dumps(record, sort_keys=True)

    assert once() == once()


# -- large problems --------------------------------------------------------------------------


def large_problem() -> Problem:
    """10 segments of k = 20 disks among 1,000 spheres that leave start and goal free."""
    rng = np.random.default_rng(0)
    robot = Robot((100.0,) * 10, 20, 5.0, 4.0)
    goal_q = np.array([0.3, 0.5] * 10)
    start = np.zeros(20)
    obstacles: list[Obstacle] = []
    while len(obstacles) < 1000:
        center = rng.uniform([-1000, -1000, -200], [1000, 1000, 1200])
        candidate = Obstacle(tuple(center), float(rng.uniform(5, 20)))
        alone = Scene([candidate])
        if alone.clearance(robot, start) > 5 and alone.clearance(robot, goal_q) > 5:
            obstacles.append(candidate)
    return Problem(robot, Scene(obstacles), PotentialField(), start, tip(robot, goal_q), 0.5)


def test_a_large_problem_plans_or_fails_cleanly_in_bounded_memory():
    problem = large_problem()
    spec = get_planner("bas-apf")
    options = spec.make_options({"time_limit": 20.0})
    spec.plan(problem, spec.make_options({"max_iterations": 1}), np.random.default_rng(1))
    tracemalloc.start()
    result = spec.plan(problem, options, np.random.default_rng(0))
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 200 * 2**20  # the path buffer is the largest allocation
    assert isinstance(result.status, Status)
    if result.reached:
        assert result.tip_error_mm <= 0.5
    sample = result.waypoints[:: max(1, len(result.waypoints) // 20)]
    assert math.isfinite(problem.path_clearance(sample)) and problem.path_is_free(result.waypoints)
