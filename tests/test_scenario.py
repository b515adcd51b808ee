"""The scenario schema (SPEC §10): built-ins, formats, round trips and every bad input."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import pickle
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import contiplan
from contiplan.errors import FileFormatError, InputError, MissingField, ScenarioNotFound
from contiplan.io.scenario import Goal, Scenario, Tracking
from contiplan.io.scenario_files import (
    builtin_names,
    load_scenario,
    save_scenario,
    scenario_from_dict,
    scenario_to_dict,
)
from contiplan.io.toml_writer import to_toml
from contiplan.robot.kinematics import Robot, tip

PAPER_GOAL = (207.96, 0.0, 431.75)


def paper_dict() -> dict[str, Any]:
    """The paper-single scenario as a plain document, to be broken by the tests."""
    return scenario_to_dict(load_scenario("paper-single"))


def without_source(s: Scenario) -> Scenario:
    return dataclasses.replace(s, source="")


# --------------------------------------------------------------------------------------------
# Built-ins
# --------------------------------------------------------------------------------------------


def test_builtin_names():
    assert builtin_names() == ["paper-double", "paper-single", "shelf", "vessel", "vessel-cloud"]


@pytest.mark.parametrize("name", ["paper-single", "paper-double"])
def test_builtin_holds_spec_section_8(name):
    s = load_scenario(name)
    assert s.name == name and s.source == name and s.description
    r = s.robot
    assert r.segment_lengths == (250.0, 250.0)
    assert r.disks_per_segment == 5
    assert r.body_radius == 30.0 and r.cable_radius == 20.0
    assert r.model == "fixed-arc" and r.disk_half_spacing is None
    assert r.angle_min == (-3.1416,) * 4
    assert r.angle_max == (3.1416,) * 4
    assert s.start == (0.0, 0.0, 0.0, 0.0)
    assert s.goal.position == PAPER_GOAL and s.goal.tolerance == 0.5
    assert s.field == contiplan.PotentialField(
        k_a=10.0, k_r=1.0, d_att=10.0, d_0=60.0, attraction="continuous"
    )
    assert s.planner == {"name": "bas-apf", "seed": 0}
    assert s.tracking == Tracking(direction=(0.0, 0.0, -1.0), step=2.85, steps=70, step_time=1.0)
    assert s.physics == {}
    # The goal hint is phi* of SPEC §8: free, and its exact tip is within r_th of P_ta.
    assert s.goal.angles == (0.4, 0.0, 0.6, 0.0)
    miss = np.linalg.norm(tip(r, s.goal.angles) - np.array(PAPER_GOAL))
    assert 0.02 < miss < s.goal.tolerance
    assert s.scene.is_free(r, s.goal.angles)
    assert s.scene.is_free(r, s.start)


def test_builtin_obstacles():
    single = load_scenario("paper-single").scene.obstacles
    double = load_scenario("paper-double").scene.obstacles
    assert [(o.center, o.radius) for o in single] == [((150.0, 0.0, 490.0), 20.0)]
    assert [(o.center, o.radius) for o in double] == [
        ((150.0, 0.0, 490.0), 20.0),
        ((100.0, -100.0, 450.0), 20.0),
    ]


def test_builtin_single_blocks_the_straight_joint_line():
    # SPEC §8: the joint-space line from phi_0 to phi* collides (it says "about -26 mm at its
    # middle"; measured, the deepest point is -28.6 mm at 65 % of the way). The double
    # scenario's second obstacle stays clear of that line.
    for name in ("paper-single", "paper-double"):
        s = load_scenario(name)
        t = np.linspace(0.0, 1.0, 201)[:, None]
        clearance = s.scene.clearance(s.robot, t * np.array(s.goal.angles))
        assert clearance.min() == pytest.approx(-28.57, abs=0.05)
        assert t[clearance.argmin(), 0] == pytest.approx(0.65, abs=0.01)


def test_builtin_toml_comments_say_whose_values():
    folder = Path(contiplan.__file__).parent / "scenarios"
    for name in ("paper-single", "paper-double"):  # the paper's, reconstructed
        text = (folder / f"{name}.toml").read_text()
        assert "(paper)" in text and "(ours)" in text and "docs/scenario-format.md" in text
        assert "SPEC" not in text  # users have no such document: the docs say whose values


def test_public_exports():
    for name in ("Scenario", "Goal", "Tracking", "load_scenario", "scenario_from_dict"):
        assert hasattr(contiplan, name)
    assert contiplan.save_scenario is save_scenario
    assert contiplan.builtin_names is builtin_names


# --------------------------------------------------------------------------------------------
# Formats and round trips
# --------------------------------------------------------------------------------------------


def test_toml_and_json_files_give_the_same_scenario(tmp_path):
    data = paper_dict()
    (tmp_path / "s.toml").write_text(to_toml(data))
    (tmp_path / "s.json").write_text(json.dumps(data))
    from_toml = load_scenario(tmp_path / "s.toml")
    from_json = load_scenario(str(tmp_path / "s.json"))
    assert from_toml.source == str(tmp_path / "s.toml")
    assert without_source(from_toml) == without_source(from_json)
    assert without_source(from_toml) == without_source(load_scenario("paper-single"))


@pytest.mark.parametrize("name", ["paper-single", "paper-double"])
@pytest.mark.parametrize("suffix", [".toml", ".json"])
def test_save_load_round_trip(tmp_path, name, suffix):
    original = load_scenario(name)
    path = tmp_path / f"saved{suffix}"
    save_scenario(original, path)
    again = load_scenario(path)
    assert without_source(again) == without_source(original)
    assert scenario_to_dict(again) == scenario_to_dict(original)


def test_saved_json_is_standard_json(tmp_path):
    save_scenario(load_scenario("paper-double"), tmp_path / "s.json")

    def no_constants(token: str) -> None:
        raise AssertionError(f"non-standard JSON constant {token}")

    data = json.loads((tmp_path / "s.json").read_text(), parse_constant=no_constants)
    assert data == scenario_to_dict(load_scenario("paper-double"))


def test_round_trip_of_a_full_custom_scenario(tmp_path):
    data = {
        "name": "custom",
        "robot": {
            "segment_lengths": [120.5, 80, 60],
            "disks_per_segment": 7,
            "body_radius": 0,  # a thin backbone is allowed
            "cable_radius": 4.25,
        },
        "start": {"angles": [0.1, -0.2, 0.3, 1.0, -0.5, 3.0]},
        "goal": {"position": [10, 20, 200]},
        "potential": {"attraction": "paper", "d_att": 1},
        "planner": {"name": "apf-traverse", "step": 0.01, "nested": {"a": [1, 2.5, "x"]}},
        "tracking": {"direction": [3, 0, 4], "steps": 5},
        "physics": {"gravity": True, "g": [0, 0, -9.81]},
        "notes": "unknown top-level keys are ignored",
    }
    s = scenario_from_dict(data)
    assert s.robot.n_segments == 3 and s.robot.body_radius == 0
    assert s.scene.obstacles == ()
    assert s.goal.tolerance == 0.5 and s.goal.angles is None
    assert s.field.attraction == "paper" and s.field.d_att == 1 and s.field.k_a == 10
    assert s.tracking is not None
    assert s.tracking.direction == pytest.approx((0.6, 0.0, 0.8))
    assert (s.tracking.step, s.tracking.steps, s.tracking.step_time) == (2.85, 5, 1.0)
    assert s.planner == data["planner"]
    assert s.physics == data["physics"]
    assert s.source == "<dict>"
    for suffix in (".toml", ".json"):
        save_scenario(s, tmp_path / f"c{suffix}")
        assert without_source(load_scenario(tmp_path / f"c{suffix}")) == without_source(s)


def test_scenario_keeps_its_own_copies_of_raw_tables():
    data = paper_dict()
    data["planner"]["options"] = {"lam0": [1.0]}
    s = scenario_from_dict(data)
    data["planner"]["options"]["lam0"].append(2.0)
    assert s.planner["options"] == {"lam0": [1.0]}


def test_python_callers_may_pass_tuples():
    data = paper_dict()
    data["start"]["angles"] = (0.0,) * 4
    data["robot"]["segment_lengths"] = (250.0, 250.0)
    assert scenario_from_dict(data).start == (0.0,) * 4


def test_goal_angles_at_top_level():
    data = paper_dict()
    angles = data["goal"].pop("angles")
    data["goal_angles"] = angles
    assert scenario_from_dict(data).goal.angles == tuple(angles)
    data["goal"]["angles"] = angles  # both, agreeing
    assert scenario_from_dict(data).goal.angles == tuple(angles)


def test_disk_chain_derives_segment_lengths():
    data = paper_dict()
    robot = data["robot"]
    del robot["segment_lengths"]
    robot.update(model="disk-chain", disk_half_spacing=25.0, segments=2)
    s = scenario_from_dict(data)
    assert s.robot.segment_lengths == (250.0, 250.0)
    assert s.robot.model == "disk-chain" and s.robot.disk_half_spacing == 25.0
    # Written out again, the lengths are explicit and consistent.
    assert scenario_to_dict(s)["robot"]["segment_lengths"] == [250.0, 250.0]
    assert without_source(scenario_from_dict(scenario_to_dict(s))) == without_source(s)


def test_disk_chain_accepts_consistent_lengths():
    data = paper_dict()
    data["robot"].update(model="disk-chain", disk_half_spacing=25.0)
    assert scenario_from_dict(data).robot.total_length == 500.0


def test_start_in_collision_is_not_a_schema_error():
    data = paper_dict()
    data["obstacles"] = [{"center": [0, 0, 250], "radius": 10}]
    s = scenario_from_dict(data)
    assert not s.scene.is_free(s.robot, s.start)


def test_tracking_direction_is_normalised_and_stable():
    t = Tracking(direction=(0.0, 0.0, -2.0))
    assert t.direction == (0.0, 0.0, -1.0)
    v = Tracking(direction=(1.0, 2.0, 3.0)).direction
    assert math.hypot(*v) == pytest.approx(1.0, abs=1e-15)
    assert Tracking(direction=v).direction == v


def test_goal_dataclass_checks_its_fields():
    with pytest.raises(InputError, match=r"^tolerance = -1.0: must be a finite number > 0 \[mm\]$"):
        Goal(position=(0.0, 0.0, 1.0), tolerance=-1.0)
    with pytest.raises(InputError, match=r"^position\[2\] = inf: must be finite$"):
        Goal(position=(0.0, 0.0, math.inf))


def test_scenario_dataclass_checks_start_against_robot():
    s = load_scenario("paper-single")
    with pytest.raises(InputError, match=r"^start\.angles = \[0\.0\]: needs 4 values"):
        dataclasses.replace(s, start=(0.0,))
    bigger = Robot((250.0, 250.0, 100.0), 5, 30.0, 20.0)
    with pytest.raises(InputError, match="N = 3"):
        dataclasses.replace(s, robot=bigger)


# hypothesis: arbitrary planner options survive both writers
_scalar = (
    st.booleans()
    | st.integers(-(2**62), 2**62)
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=12)
)
_key = st.text(min_size=1, max_size=10)
_values = st.recursive(
    _scalar,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(_key, inner, max_size=3),
    max_leaves=12,
)


@settings(max_examples=60, deadline=None)
@given(options=st.dictionaries(_key, _values, max_size=5))
def test_planner_options_round_trip_through_toml_and_json(tmp_path_factory, options):
    base = load_scenario("paper-single")
    options = {k: v for k, v in options.items() if k not in ("name", "seed")}
    s = dataclasses.replace(base, planner={"name": "bas-apf", **options})
    folder = tmp_path_factory.mktemp("opts")
    for suffix in (".toml", ".json"):
        save_scenario(s, folder / f"s{suffix}")
        assert load_scenario(folder / f"s{suffix}").planner == s.planner


def test_toml_writer_output_is_read_back_equal():
    doc = {
        "title": 'quotes " and \\ and \x7f and \U0001f600',
        "inf": math.inf,
        "weird key": 1,
        "t": {"x": [1, [2.5, -0.0]], "inner": {"y": True}, "empty": {}},
        "arr": [{"a": 1}, {"a": 2}],
    }
    back = tomllib.loads(to_toml(doc))
    assert back == doc


def test_toml_writer_rejects_null():
    with pytest.raises(InputError, match=r"^planner\.x = None: cannot be written to TOML"):
        to_toml({"planner": {"x": None}})


def test_save_rejects_unknown_suffix(tmp_path):
    with pytest.raises(FileFormatError, match=r"unknown file type '\.yaml'"):
        save_scenario(load_scenario("paper-single"), tmp_path / "s.yaml")


def test_errors_pickle_and_nest():
    e = InputError("radius", "x", "must be a number").within("obstacles[2]")
    assert str(e) == "obstacles[2].radius = 'x': must be a number"
    m = MissingField("", "body_radius").within("robot")
    assert str(m) == "robot: missing field 'body_radius'" and m.field == "robot.body_radius"
    for err in (e, m, FileFormatError("a.toml", "empty file"), ScenarioNotFound("x", ["a"])):
        assert str(pickle.loads(pickle.dumps(err))) == str(err)


# --------------------------------------------------------------------------------------------
# Bad scenarios: every one an InputError with a one-line message naming path and value
# --------------------------------------------------------------------------------------------


def _set(path: str, value: Any) -> Callable[[dict], None]:
    """A mutation setting ``a.b[1]`` in the document to ``value``."""

    def mutate(doc: dict) -> None:
        *parents, last = _parts(path)
        target: Any = doc
        for part in parents:
            target = target[part]
        target[last] = value

    return mutate


def _del(path: str) -> Callable[[dict], None]:
    def mutate(doc: dict) -> None:
        *parents, last = _parts(path)
        target: Any = doc
        for part in parents:
            target = target[part]
        del target[last]

    return mutate


def _parts(path: str) -> list[str | int]:
    parts: list[str | int] = []
    for piece in path.replace("[", ".[").split("."):
        parts.append(int(piece[1:-1]) if piece.startswith("[") else piece)
    return parts


def _both(*mutations: Callable[[dict], None]) -> Callable[[dict], None]:
    def mutate(doc: dict) -> None:
        for m in mutations:
            m(doc)

    return mutate


BAD = [
    # missing keys
    ("missing name", _del("name"), "scenario: missing field 'name'"),
    ("missing robot", _del("robot"), "scenario: missing field 'robot'"),
    ("missing start", _del("start"), "scenario: missing field 'start'"),
    ("missing goal", _del("goal"), "scenario: missing field 'goal'"),
    ("missing body", _del("robot.body_radius"), "robot: missing field 'body_radius'"),
    ("missing k", _del("robot.disks_per_segment"), "robot: missing field 'disks_per_segment'"),
    ("missing lengths", _del("robot.segment_lengths"), "robot: missing field 'segment_lengths'"),
    ("missing angles", _del("start.angles"), "start: missing field 'angles'"),
    ("missing position", _del("goal.position"), "goal: missing field 'position'"),
    ("missing radius", _del("obstacles[0].radius"), "obstacles[0]: missing field 'radius'"),
    ("missing direction", _del("tracking.direction"), "tracking: missing field 'direction'"),
    # wrong types
    ("radius str", _set("obstacles[0].radius", "x"), "obstacles[0].radius = 'x': must be a number"),
    (
        "length str",
        _set("robot.segment_lengths[0]", "250"),
        "robot.segment_lengths[0] = '250': must be a number",
    ),
    (
        "length bool",
        _set("robot.segment_lengths[1]", True),
        "robot.segment_lengths[1] = True: must be a number",
    ),
    (
        "k float",
        _set("robot.disks_per_segment", 5.0),
        "robot.disks_per_segment = 5.0: must be an integer",
    ),
    (
        "k str",
        _set("robot.disks_per_segment", "5"),
        "robot.disks_per_segment = '5': must be an integer",
    ),
    ("angles scalar", _set("start.angles", 0.0), "start.angles = 0.0: must be a list"),
    ("robot not table", _set("robot", [1, 2]), "robot = [1, 2]: must be a table"),
    ("name not str", _set("name", 3), "name = 3: must be a string"),
    ("model not str", _set("robot.model", 1), "robot.model = 1: must be a string"),
    (
        "obstacles table",
        _set("obstacles", {"center": [0, 0, 0], "radius": 1.0}),
        "obstacles = {'center': [0, 0, 0], 'radius': 1.0}: must be a list of tables",
    ),
    ("seed str", _set("planner.seed", "0"), "planner.seed = '0': must be an integer"),
    ("planner name", _set("planner.name", 7), "planner.name = 7: must be a string"),
    ("physics list", _set("physics", [1]), "physics = [1]: must be a table"),
    ("steps float", _set("tracking.steps", 70.5), "tracking.steps = 70.5: must be an integer"),
    # wrong lengths
    (
        "start short",
        _set("start.angles", [0.0, 0.0]),
        "start.angles = [0.0, 0.0]: needs 4 values (2 per segment, N = 2)",
    ),
    (
        "start long",
        _set("start.angles", [0.0] * 5),
        "start.angles = [0.0, 0.0, 0.0, 0.0, 0.0]: needs 4 values",
    ),
    (
        "min short",
        _set("robot.angle_min", [-1.0, -1.0]),
        "robot.angle_min = [-1.0, -1.0]: needs 4 values",
    ),
    (
        "max long",
        _set("robot.angle_max", [1.0] * 6),
        "robot.angle_max = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]: needs 4 values",
    ),
    (
        "no segments",
        _set("robot.segment_lengths", []),
        "robot.segment_lengths = []: needs at least one segment",
    ),
    (
        "goal 2d",
        _set("goal.position", [1.0, 2.0]),
        "goal.position = [1.0, 2.0]: needs 3 values [mm]",
    ),
    (
        "center 4d",
        _set("obstacles[0].center", [1.0, 2.0, 3.0, 4.0]),
        "obstacles[0].center = [1.0, 2.0, 3.0, 4.0]: must be 3 numbers",
    ),
    (
        "direction 2d",
        _set("tracking.direction", [0.0, 1.0]),
        "tracking.direction = [0.0, 1.0]: needs 3 values",
    ),
    (
        "goal angles short",
        _set("goal.angles", [0.4, 0.0]),
        "goal.angles = [0.4, 0.0]: needs 4 values",
    ),
    # NaN and infinities
    (
        "nan length",
        _set("robot.segment_lengths[1]", math.nan),
        "robot.segment_lengths[1] = nan: must be finite",
    ),
    (
        "inf radius",
        _set("obstacles[0].radius", math.inf),
        "obstacles[0].radius = inf: must be finite",
    ),
    ("nan start", _set("start.angles[3]", math.nan), "start.angles[3] = nan: must be finite"),
    ("inf goal", _set("goal.position[2]", -math.inf), "goal.position[2] = -inf: must be finite"),
    ("nan tolerance", _set("goal.tolerance", math.nan), "goal.tolerance = nan: must be finite"),
    ("inf limit", _set("robot.angle_max[0]", math.inf), "robot.angle_max[0] = inf: must be finite"),
    ("nan k_a", _set("potential.k_a", math.nan), "potential.k_a = nan: must be finite"),
    # non-positive values
    (
        "negative length",
        _set("robot.segment_lengths[1]", -5.0),
        "robot.segment_lengths[1] = -5.0: must be a finite number > 0 [mm]",
    ),
    (
        "zero length",
        _set("robot.segment_lengths[0]", 0.0),
        "robot.segment_lengths[0] = 0.0: must be a finite number > 0 [mm]",
    ),
    (
        "zero k",
        _set("robot.disks_per_segment", 0),
        "robot.disks_per_segment = 0: must be an integer >= 1",
    ),
    (
        "negative body",
        _set("robot.body_radius", -1.0),
        "robot.body_radius = -1.0: must be a finite number >= 0 [mm]",
    ),
    (
        "negative cable",
        _set("robot.cable_radius", -2.0),
        "robot.cable_radius = -2.0: must be a finite number >= 0 [mm]",
    ),
    (
        "zero obstacle",
        _set("obstacles[0].radius", 0.0),
        "obstacles[0].radius = 0.0: must be a finite number > 0 [mm]",
    ),
    (
        "zero tolerance",
        _set("goal.tolerance", 0.0),
        "goal.tolerance = 0.0: must be a finite number > 0 [mm]",
    ),
    (
        "negative tolerance",
        _set("goal.tolerance", -0.5),
        "goal.tolerance = -0.5: must be a finite number > 0 [mm]",
    ),
    ("zero d_0", _set("potential.d_0", 0.0), "potential.d_0 = 0.0: must be a finite number > 0"),
    (
        "zero step",
        _set("tracking.step", 0.0),
        "tracking.step = 0.0: must be a finite number > 0 [mm]",
    ),
    ("zero steps", _set("tracking.steps", 0), "tracking.steps = 0: must be an integer >= 1"),
    (
        "negative step time",
        _set("tracking.step_time", -1.0),
        "tracking.step_time = -1.0: must be a finite number > 0 [s]",
    ),
    (
        "zero direction",
        _set("tracking.direction", [0.0, 0.0, 0.0]),
        "tracking.direction = [0.0, 0.0, 0.0]: must not be the zero vector",
    ),
    ("negative seed", _set("planner.seed", -1), "planner.seed = -1: must be >= 0"),
    ("empty name", _set("name", " "), "name = ' ': must be a non-empty string"),
    # limits and start
    (
        "min above max",
        _set("robot.angle_min[2]", 3.5),
        "robot.angle_min[2] = 3.5: must be <= angle_max[2] = 3.1416",
    ),
    (
        "start above",
        _set("start.angles[2]", 3.2),
        "start.angles[2] = 3.2: outside the limits [-3.1416, 3.1416]",
    ),
    (
        "start below",
        _set("start.angles[1]", -3.5),
        "start.angles[1] = -3.5: outside the limits [-3.1416, 3.1416]",
    ),
    (
        "goal angles off limits",
        _set("goal.angles[0]", 3.2),
        "goal.angles[0] = 3.2: outside the limits",
    ),
    (
        "goal angles elsewhere",
        _set("goal.angles", [0.1, 0.0, 0.1, 0.0]),
        "goal.angles = [0.1, 0.0, 0.1, 0.0]: their tip",
    ),
    (
        "top goal_angles elsewhere",
        _both(_del("goal.angles"), _set("goal_angles", [0.1, 0.0, 0.1, 0.0])),
        "goal_angles = [0.1, 0.0, 0.1, 0.0]: their tip",
    ),
    (
        "goal_angles disagree",
        _set("goal_angles", [0.4, 0.0, 0.6, 0.1]),
        "goal_angles = [0.4, 0.0, 0.6, 0.1]: disagrees with goal.angles",
    ),
    # models
    (
        "unknown model",
        _set("robot.model", "snake"),
        "robot.model = 'snake': must be one of 'fixed-arc', 'disk-chain'",
    ),
    (
        "chain without l",
        _set("robot.model", "disk-chain"),
        "robot: missing field 'disk_half_spacing' (required by the disk-chain model)",
    ),
    (
        "chain bad l",
        _both(_set("robot.model", "disk-chain"), _set("robot.disk_half_spacing", -25.0)),
        "robot.disk_half_spacing = -25.0: must be > 0",
    ),
    (
        "chain mismatch",
        _both(_set("robot.model", "disk-chain"), _set("robot.disk_half_spacing", 20.0)),
        "robot.segment_lengths[0] = 250.0: disk-chain segments are 2*k*l = 200 mm",
    ),
    (
        "chain no N",
        _both(
            _set("robot.model", "disk-chain"),
            _set("robot.disk_half_spacing", 25.0),
            _del("robot.segment_lengths"),
        ),
        "robot: missing field 'segment_lengths' (or 'segments'",
    ),
    (
        "segments disagree",
        _set("robot.segments", 3),
        "robot.segments = 3: disagrees with segment_lengths (2)",
    ),
    (
        "bad attraction",
        _set("potential.attraction", "linear"),
        "potential.attraction = 'linear': must be 'continuous' or 'paper'",
    ),
    # typos in tables
    (
        "robot typo",
        _set("robot.segmnt_lengths", [1.0]),
        "robot.segmnt_lengths = [1.0]: unknown field (did you mean 'segment_lengths'?)",
    ),
    (
        "start typo",
        _set("start.angels", [0.0]),
        "start.angels = [0.0]: unknown field (did you mean 'angles'?)",
    ),
    (
        "goal typo",
        _set("goal.tolerence", 1.0),
        "goal.tolerence = 1.0: unknown field (did you mean 'tolerance'?)",
    ),
    (
        "obstacle typo",
        _set("obstacles[0].raduis", 1.0),
        "obstacles[0].raduis = 1.0: unknown field (did you mean 'radius'?)",
    ),
    ("potential typo", _set("potential.k_att", 1.0), "potential.k_att = 1.0: unknown field"),
    (
        "tracking typo",
        _set("tracking.stpe", 1.0),
        "tracking.stpe = 1.0: unknown field (did you mean 'step'?)",
    ),
    (
        "unrelated key",
        _set("robot.colour", "red"),
        "robot.colour = 'red': unknown field (known: angle_max,",
    ),
]


@pytest.mark.parametrize(("mutate", "expected"), [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_scenario(mutate, expected):
    doc = paper_dict()
    mutate(doc)
    with pytest.raises(InputError) as info:
        scenario_from_dict(doc)
    message = str(info.value)
    assert message.startswith(expected), message
    assert "\n" not in message


def test_first_error_is_reported():
    doc = paper_dict()
    del doc["robot"]["body_radius"]
    doc["start"]["angles"] = "nonsense"
    with pytest.raises(MissingField, match="^robot: missing field 'body_radius'$"):
        scenario_from_dict(doc)


def test_not_a_mapping():
    with pytest.raises(InputError, match=r"^scenario = \[1, 2\]: must be a table"):
        scenario_from_dict([1, 2])  # type: ignore[arg-type]


def test_unknown_top_level_keys_are_ignored():
    doc = paper_dict()
    doc["comment"] = {"anything": [1, "two"]}
    assert without_source(scenario_from_dict(doc)) == without_source(load_scenario("paper-single"))


# --------------------------------------------------------------------------------------------
# Bad files and names
# --------------------------------------------------------------------------------------------


def test_unknown_builtin_lists_the_builtins():
    with pytest.raises(ScenarioNotFound) as info:
        load_scenario("paper-tripple")
    message = str(info.value)
    assert "'paper-tripple'" in message
    assert "paper-single" in message and "paper-double" in message


def test_missing_file_is_not_found(tmp_path):
    with pytest.raises(ScenarioNotFound, match="no such file"):
        load_scenario(tmp_path / "absent.toml")


def test_unknown_suffix(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text("name: x\n")
    with pytest.raises(InputError, match=r"s\.yaml: unknown file type '\.yaml': use \.toml"):
        load_scenario(path)


def test_unreadable_file(tmp_path):
    folder = tmp_path / "dir.toml"  # a directory cannot be read as a file, even by root
    folder.mkdir()
    with pytest.raises(InputError, match=r"dir\.toml: cannot read"):
        load_scenario(folder)


@pytest.mark.parametrize("suffix", [".toml", ".json"])
@pytest.mark.parametrize("content", ["", "  \n\n"])
def test_empty_file(tmp_path, suffix, content):
    path = tmp_path / f"empty{suffix}"
    path.write_text(content)
    with pytest.raises(InputError, match=rf"empty{suffix}: empty file$"):
        load_scenario(path)


@pytest.mark.parametrize(
    ("text", "line"),
    [
        ('name = "x"\n[robot]\ndisks_per_segment = = 5\n[start]\n', "line 3, column"),
        ('name = "x"\n[robot]\nsegment_lengths = [250.0, \n', "end of document, line 3"),
        ('name = "x"\nname = "y"\n', "line 2"),
    ],
)
def test_invalid_toml_names_file_and_line(tmp_path, text, line):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        load_scenario(path)
    message = str(info.value)
    assert message.startswith(f"{path}: invalid TOML:") and line in message, message
    assert "\n" not in message


def test_invalid_json_names_file_and_line(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text('{\n  "name": "x",\n  "robot": {,}\n}\n')
    with pytest.raises(InputError, match=rf"^{path}: invalid JSON: .*\(at line 3, column"):
        load_scenario(path)


def test_json_must_be_an_object(tmp_path):
    path = tmp_path / "list.json"
    path.write_text("[1, 2]")
    with pytest.raises(InputError, match="must hold one JSON object, not a list"):
        load_scenario(path)


def test_not_utf8(tmp_path):
    path = tmp_path / "latin.toml"
    path.write_bytes(b'name = "caf\xe9"\n')
    with pytest.raises(InputError, match=r"latin\.toml: not UTF-8"):
        load_scenario(path)


@pytest.mark.parametrize(
    ("token", "expected"),
    [("nan", "nan"), ("inf", "inf"), ("-inf", "-inf"), ("+nan", "nan")],
)
def test_toml_nan_and_inf(tmp_path, token, expected):
    text = to_toml(paper_dict()).replace("\nradius = 20.0", f"\nradius = {token}")
    path = tmp_path / "s.toml"
    path.write_text(text)
    with pytest.raises(InputError, match=rf"^obstacles\[0\]\.radius = {expected}: must be finite"):
        load_scenario(path)


@pytest.mark.parametrize(("token", "expected"), [("NaN", "nan"), ("Infinity", "inf")])
def test_json_nan_and_infinity(tmp_path, token, expected):
    doc = paper_dict()
    text = json.dumps(doc).replace('"tolerance": 0.5', f'"tolerance": {token}')
    path = tmp_path / "s.json"
    path.write_text(text)
    with pytest.raises(InputError, match=rf"^goal\.tolerance = {expected}: must be finite"):
        load_scenario(path)


def test_file_errors_name_nested_fields(tmp_path):
    doc = paper_dict()
    doc["obstacles"].append(copy.deepcopy(doc["obstacles"][0]))
    doc["obstacles"][1]["center"][1] = "y"
    path = tmp_path / "two.toml"
    path.write_text(to_toml(doc))
    with pytest.raises(InputError, match=r"^obstacles\[1\]\.center\[1\] = 'y': must be a number$"):
        load_scenario(path)
