"""The scenario schema (SPEC §10): load, validate and save scenarios; the built-in scenarios.

A scenario is a TOML or JSON document with one structure::

    name = "paper-single"
    [robot]      segment_lengths, disks_per_segment, body_radius, cable_radius, model, ...
    [start]      angles                       # [rad], 2N values
    [goal]       position, tolerance, angles  # [mm], [mm], optional hint [rad]
    [[obstacles]] center, radius, motion      # [mm]; motion: SPEC §12 (optional)
    [safety]     margin                       # [mm] (optional)
    [potential]  k_a, k_r, d_att, d_0, attraction       (optional)
    [planner]    name, seed, planner options             (optional, kept as given)
    [tracking]   direction, step, steps, step_time       (optional)
    [physics]    anything                                (optional, kept as given)

Validation has two layers. pydantic checks structure and types (missing keys, wrong types,
unknown keys inside the tables, NaN and infinities); the dataclasses (:class:`Robot`,
:class:`Obstacle`, :class:`PotentialField`, :class:`Goal`, :class:`Tracking`,
:class:`Scenario`) check meaning in their ``__post_init__``, so a scenario built in Python is
held to the same rules as one read from a file. Either way the error is an
:class:`~contiplan.errors.InputError` whose one-line message names the full field path and the
value, e.g. ``robot.segment_lengths[1] = -5.0: must be > 0``. Unknown *top-level* keys are
ignored, so files can carry notes for other tools.
"""

from __future__ import annotations

import copy
import difflib
import functools
import json
import math
import os
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from pydantic import AllowInfNan, BaseModel, ConfigDict, Strict, ValidationError

from contiplan.errors import (
    FileFormatError,
    InputError,
    MissingField,
    ScenarioNotFound,
    join_path,
    within,
)
from contiplan.planning.potential import PotentialField
from contiplan.robot.kinematics import COLLISIONS, MODELS, Robot, tip
from contiplan.scene.obstacle_motion import motion_from_dict
from contiplan.scene.obstacles import Obstacle, Scene
from contiplan.scene.shapes import Shape
from contiplan.validate import vector

#: File suffixes a scenario can have, and so the formats :func:`save_scenario` writes.
SUFFIXES: tuple[str, ...] = (".toml", ".json")


# --------------------------------------------------------------------------------------------
# The scenario's parts
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Goal:
    """Where the tip has to go.

    Attributes:
        position: target point ``P_ta`` [mm], 3 finite numbers.
        tolerance: ``r_th`` [mm], > 0: the goal is reached when the tip is this close.
        angles: optional hint [rad], 2N values: a free configuration whose tip is at the goal
            (suite files write it; a planner that needs a goal configuration can use it).
    """

    position: tuple[float, float, float]
    tolerance: float = 0.5
    angles: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        position = vector("position", self.position)
        if len(position) != 3:
            raise InputError("position", list(position), "needs 3 values [mm]")
        object.__setattr__(self, "position", position)
        object.__setattr__(self, "tolerance", _positive("tolerance", self.tolerance))
        if self.angles is not None:
            object.__setattr__(self, "angles", vector("angles", self.angles))


@dataclass(frozen=True)
class Tracking:
    """A straight reference line for the tip to follow after reaching the goal (SPEC §7).

    The reference is ``x_r(t) = P_ta + direction * step * t / step_time`` for
    ``t = 0 .. steps * step_time`` (paper eq. 21: direction -z, 2.85 mm a step, 70 steps).

    Attributes:
        direction: unit vector, 3 values; normalised here, the zero vector is an error.
        step: distance [mm] per reference step, > 0.
        steps: number of reference steps, >= 1.
        step_time: duration [s] of one reference step, > 0.
    """

    direction: tuple[float, float, float]
    step: float = 2.85
    steps: int = 70
    step_time: float = 1.0

    def __post_init__(self) -> None:
        direction = vector("direction", self.direction)
        if len(direction) != 3:
            raise InputError("direction", list(direction), "needs 3 values")
        norm = math.hypot(*direction)
        if norm == 0.0:
            raise InputError("direction", list(direction), "must not be the zero vector")
        # Renormalising an already unit vector can flip its last bit; leave those alone so
        # that saving and loading a scenario gives back exactly the same numbers.
        if abs(norm - 1.0) > 1e-12:
            direction = tuple(v / norm for v in direction)
        object.__setattr__(self, "direction", direction)
        object.__setattr__(self, "step", _positive("step", self.step))
        steps = self.steps
        if isinstance(steps, bool) or not isinstance(steps, int | np.integer) or steps < 1:
            raise InputError("steps", steps, "must be an integer >= 1")
        object.__setattr__(self, "steps", int(steps))
        object.__setattr__(self, "step_time", _positive("step_time", self.step_time))


@dataclass(frozen=True)
class Safety:
    """How far the robot keeps from the obstacles (SPEC §11).

    Attributes:
        margin: safety margin [mm], >= 0: every returned path and trajectory clears every
            obstacle's ``D + d`` by at least this much (0: merely free).
    """

    margin: float = 0.0

    def __post_init__(self) -> None:
        value = self.margin
        if isinstance(value, bool | np.bool_) or not isinstance(value, int | float | np.number):
            raise InputError("margin", value, "must be a number [mm]")
        if not math.isfinite(float(value)) or value < 0:
            raise InputError("margin", float(value), "must be a finite number >= 0 [mm]")
        object.__setattr__(self, "margin", float(value))


@dataclass(frozen=True)
class Scenario:
    """A complete planning scenario: robot, start, goal, obstacles and settings (SPEC §10).

    Attributes:
        name: the scenario's name (used in reports and benchmark tables).
        robot: the robot.
        start: start configuration [rad], 2N values inside the robot's limits. A start in
            collision is allowed here: planners report it as a failure, not as bad input.
        goal: the goal.
        scene: the obstacles.
        field: gains of the potential field (``[potential]``; defaults of
            :class:`PotentialField` when absent).
        planner: the ``[planner]`` table as given (``name``, ``seed``, planner options);
            ``{}`` when absent.
        tracking: the ``[tracking]`` reference line, or None.
        physics: the ``[physics]`` table as given; ``{}`` when absent.
        source: the file path, or the built-in scenario's name, or ``"<dict>"``.
        description: an optional one-line description.
        safety: the ``[safety]`` table (the safety margin).
    """

    name: str
    robot: Robot
    start: tuple[float, ...]
    goal: Goal
    scene: Scene
    field: PotentialField
    planner: dict[str, Any]
    tracking: Tracking | None
    physics: dict[str, Any]
    source: str
    description: str = ""
    safety: Safety = Safety()

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise InputError("name", self.name, "must be a non-empty string")
        for attr, kind in (
            ("robot", Robot),
            ("goal", Goal),
            ("scene", Scene),
            ("field", PotentialField),
            ("safety", Safety),
        ):
            if not isinstance(getattr(self, attr), kind):
                raise InputError(attr, getattr(self, attr), f"must be a {kind.__name__}")
        if self.tracking is not None and not isinstance(self.tracking, Tracking):
            raise InputError("tracking", self.tracking, "must be a Tracking or None")
        start = self._configuration("start.angles", self.start)
        object.__setattr__(self, "start", start)
        if self.goal.angles is not None:
            angles = self._configuration("goal.angles", self.goal.angles)
            reached = np.asarray(tip(self.robot, angles))
            miss = float(np.linalg.norm(reached - np.asarray(self.goal.position)))
            if miss > self.goal.tolerance:
                raise InputError(
                    "goal.angles",
                    list(angles),
                    f"their tip {_fmt_point(reached)} is {miss:.4g} mm from goal.position, "
                    f"more than goal.tolerance = {self.goal.tolerance:g}",
                )
        for attr in ("planner", "physics"):
            table = getattr(self, attr)
            if not isinstance(table, Mapping):
                raise InputError(attr, table, "must be a table")
            # Own copies: the dataclass is frozen, so its tables should not change under it.
            object.__setattr__(self, attr, copy.deepcopy(dict(table)))
        if not isinstance(self.description, str):
            raise InputError("description", self.description, "must be a string")

    def _configuration(self, name: str, values: object) -> tuple[float, ...]:
        """``values`` as a configuration (dof finite values) inside the robot's limits, or
        InputError."""
        q = self.robot.check_configuration(vector(name, values), name)
        for j, (v, lo, hi) in enumerate(zip(q, self.robot.lower, self.robot.upper, strict=True)):
            if not lo <= v <= hi:
                raise InputError(f"{name}[{j}]", float(v), f"outside the limits [{lo}, {hi}]")
        return tuple(float(v) for v in q)


# --------------------------------------------------------------------------------------------
# The file schema (structure and types only; meaning is checked by the dataclasses)
# --------------------------------------------------------------------------------------------

# Strict scalars: a quoted "5" or a boolean is not a number. Lists stay lax so that Python
# callers may pass tuples.
Num = Annotated[float, Strict(), AllowInfNan(False)]
Int = Annotated[int, Strict()]
Str = Annotated[str, Strict()]


class _Table(BaseModel):
    """A table whose unknown keys are typos, hence errors."""

    model_config = ConfigDict(extra="forbid", frozen=True)


class _RobotTable(_Table):
    segment_lengths: list[Num] | None = None
    segments: Int | None = None
    disks_per_segment: Int
    body_radius: Num
    cable_radius: Num
    model: Str = "fixed-arc"
    disk_half_spacing: Num | None = None
    angle_min: list[Num] | None = None
    angle_max: list[Num] | None = None
    collision: Str = "body"
    self_collision: Annotated[bool, Strict()] = False
    cable_angles: list[Num] | None = None  # [deg], segment 1's holes (SPEC §14)
    insertion: list[Num] | None = None  # [mm], the stage's [min, max] (SPEC §14)


class _StartTable(_Table):
    angles: list[Num]


class _GoalTable(_Table):
    position: list[Num]
    tolerance: Num = 0.5
    angles: list[Num] | None = None


class _ObstacleTable(_Table):
    shape: Str = "sphere"
    center: list[Num] | None = None
    radius: Num | None = None
    motion: dict[str, Any] | None = None  # checked by contiplan.scene.obstacle_motion
    a: list[Num] | None = None  # capsule
    b: list[Num] | None = None
    half_extents: list[Num] | None = None  # box
    rotation: list[Num] | None = None  # box, mesh
    file: Str | None = None  # mesh, points
    scale: Num | None = None  # mesh
    position: list[Num] | None = None  # mesh
    sign: Str | None = None  # mesh
    resolution: Num | None = None  # mesh, points: grid spacing [mm]
    centerline: list[list[Num]] | None = None  # tube


class _PotentialTable(_Table):
    k_a: Num | None = None
    k_r: Num | None = None
    d_att: Num | None = None
    d_0: Num | None = None
    attraction: Str | None = None


class _PlannerTable(BaseModel):
    """Only ``name`` and ``seed`` are known here; the rest are the planner's own options."""

    model_config = ConfigDict(extra="allow", frozen=True)
    name: Str | None = None
    seed: Int | None = None


class _SafetyTable(_Table):
    margin: Num = 0.0


class _TrackingTable(_Table):
    direction: list[Num]
    step: Num | None = None
    steps: Int | None = None
    step_time: Num | None = None


class _ScenarioDocument(BaseModel):
    # Unknown top-level keys are allowed (notes for other tools), so no extra="forbid".
    model_config = ConfigDict(extra="ignore", frozen=True)
    name: Str
    description: Str = ""
    robot: _RobotTable
    start: _StartTable
    goal: _GoalTable
    goal_angles: list[Num] | None = None
    obstacles: list[_ObstacleTable] = []
    potential: _PotentialTable | None = None
    planner: _PlannerTable | None = None
    tracking: _TrackingTable | None = None
    safety: _SafetyTable | None = None
    physics: dict[str, Any] | None = None


_TABLES: dict[str, type[BaseModel]] = {
    "robot": _RobotTable,
    "start": _StartTable,
    "goal": _GoalTable,
    "obstacles": _ObstacleTable,
    "potential": _PotentialTable,
    "tracking": _TrackingTable,
    "safety": _SafetyTable,
}

_PROBLEMS: dict[str, str] = {
    "float_type": "must be a number",
    "float_parsing": "must be a number",
    "finite_number": "must be finite",
    "int_type": "must be an integer",
    "int_parsing": "must be an integer",
    "int_from_float": "must be an integer",
    "string_type": "must be a string",
    "bool_type": "must be true or false",
    "list_type": "must be a list",
    "tuple_type": "must be a list",
    "dict_type": "must be a table",
    "model_type": "must be a table",
    "model_attributes_type": "must be a table",
}


# --------------------------------------------------------------------------------------------
# Public functions
# --------------------------------------------------------------------------------------------


def builtin_names() -> list[str]:
    """Names of the built-in scenarios, sorted (``paper-double``, ``paper-single``, ...)."""
    return list(_builtin_names())


def load_scenario(name_or_path: str | os.PathLike[str]) -> Scenario:
    """Load a scenario from a ``.toml`` or ``.json`` file, or a built-in one by name.

    Args:
        name_or_path: a built-in scenario's name (see :func:`builtin_names`) or a file path.

    Returns:
        The validated scenario; its ``source`` is the path or the built-in name.

    Raises:
        ScenarioNotFound: neither a file nor a built-in name (the message lists the
            built-ins).
        InputError: the file cannot be read or parsed, has an unknown suffix, or its content
            is not a valid scenario (the message names the field path and the value).
    """
    text = os.fspath(name_or_path)
    if isinstance(name_or_path, str) and text in _builtin_names():
        return _load_builtin(text)
    path = Path(text)
    if not path.exists():
        raise ScenarioNotFound(text, builtin_names())
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise FileFormatError(
            text, f"unknown file type {path.suffix or '(no suffix)'!r}: use .toml or .json"
        )
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise FileFormatError(text, f"cannot read: {exc.strerror or exc}") from None
    return scenario_from_dict(_parse(raw, suffix, text), source=text)


def scenario_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> Scenario:
    """Validate a scenario given as nested mappings (the parsed TOML/JSON document).

    Args:
        data: the document, structured as in SPEC §10.
        source: where it came from, kept as :attr:`Scenario.source`.

    Returns:
        The validated scenario.

    Raises:
        InputError: the first problem found, with its full field path and value.
    """
    if not isinstance(data, Mapping):
        raise InputError("scenario", data, "must be a table (a TOML document or JSON object)")
    try:
        doc = _ScenarioDocument.model_validate(dict(data))
    except ValidationError as exc:
        raise _from_pydantic(exc) from None

    robot = within("robot", lambda: _build_robot(doc.robot))
    goal_angles, goal_angles_key = doc.goal.angles, "goal.angles"
    if doc.goal_angles is not None:
        if goal_angles is not None and list(goal_angles) != list(doc.goal_angles):
            raise InputError("goal_angles", doc.goal_angles, "disagrees with goal.angles")
        goal_angles, goal_angles_key = doc.goal_angles, "goal_angles"
    goal = within(
        "goal",
        lambda: Goal(
            position=tuple(doc.goal.position),  # type: ignore[arg-type]
            tolerance=doc.goal.tolerance,
            angles=None if goal_angles is None else tuple(goal_angles),
        ),
    )
    base = _base_dir(source)
    built = [
        within(f"obstacles[{i}]", lambda o=o: _build_obstacle(o, base))  # type: ignore[misc]
        for i, o in enumerate(doc.obstacles)
    ]
    obstacles = [o for o in built if isinstance(o, Obstacle)]
    shapes = [o for o in built if not isinstance(o, Obstacle)]
    potential = doc.potential.model_dump(exclude_none=True) if doc.potential else {}
    field_ = within("potential", lambda: PotentialField(**potential))
    tracking = None
    if doc.tracking is not None:
        t = doc.tracking
        options = t.model_dump(exclude_none=True, exclude={"direction"})
        tracking = within("tracking", lambda: Tracking(tuple(t.direction), **options))  # type: ignore[arg-type]
    planner: dict[str, Any] = {}
    if doc.planner is not None:
        if doc.planner.seed is not None and doc.planner.seed < 0:
            raise InputError("planner.seed", doc.planner.seed, "must be >= 0")
        planner = copy.deepcopy(dict(data["planner"]))
    physics = copy.deepcopy(dict(doc.physics)) if doc.physics else {}
    safety = Safety()
    if doc.safety is not None:
        safety = within("safety", lambda: Safety(doc.safety.margin))  # type: ignore[union-attr]
    try:
        return Scenario(
            name=doc.name,
            robot=robot,
            start=tuple(doc.start.angles),
            goal=goal,
            scene=Scene(obstacles, shapes),
            field=field_,
            planner=planner,
            tracking=tracking,
            physics=physics,
            source=source,
            description=doc.description,
            safety=safety,
        )
    except InputError as exc:
        if goal_angles_key != "goal.angles" and exc.field.startswith("goal.angles"):
            raise InputError(
                goal_angles_key + exc.field[len("goal.angles") :], exc.value, exc.problem
            ) from None
        raise


def scenario_to_dict(scenario: Scenario) -> dict[str, Any]:
    """The scenario as a JSON-able document that :func:`scenario_from_dict` reads back.

    Defaults are written out (joint limits, potential gains, goal tolerance), so the document
    describes the scenario completely; absent optional tables stay absent.
    """
    r = scenario.robot
    robot: dict[str, Any] = {
        "segment_lengths": [float(v) for v in r.segment_lengths],
        "disks_per_segment": int(r.disks_per_segment),
        "body_radius": float(r.body_radius),
        "cable_radius": float(r.cable_radius),
        "model": r.model,
        "collision": r.collision,
        **({"self_collision": True} if r.self_collision else {}),
        **({} if r.cable_angles is None else {"cable_angles": list(r.cable_angles)}),
        **({} if r.insertion is None else {"insertion": list(r.insertion)}),
    }
    if r.disk_half_spacing is not None:
        robot["disk_half_spacing"] = float(r.disk_half_spacing)
    robot["angle_min"] = [float(v) for v in r.angle_min]  # type: ignore[union-attr]
    robot["angle_max"] = [float(v) for v in r.angle_max]  # type: ignore[union-attr]
    goal: dict[str, Any] = {
        "position": list(scenario.goal.position),
        "tolerance": scenario.goal.tolerance,
    }
    if scenario.goal.angles is not None:
        goal["angles"] = list(scenario.goal.angles)
    f = scenario.field
    out: dict[str, Any] = {"name": scenario.name}
    if scenario.description:
        out["description"] = scenario.description
    out.update(
        robot=robot,
        start={"angles": list(scenario.start)},
        goal=goal,
        obstacles=[obstacle_to_dict(o) for o in scenario.scene.obstacles]
        + [s.to_dict() for s in scenario.scene.shapes],
        potential={
            "k_a": float(f.k_a),
            "k_r": float(f.k_r),
            "d_att": float(f.d_att),
            "d_0": float(f.d_0),
            "attraction": f.attraction,
        },
    )
    if scenario.safety.margin:
        out["safety"] = {"margin": scenario.safety.margin}
    if scenario.planner:
        out["planner"] = copy.deepcopy(scenario.planner)
    if scenario.tracking is not None:
        t = scenario.tracking
        out["tracking"] = {
            "direction": list(t.direction),
            "step": t.step,
            "steps": t.steps,
            "step_time": t.step_time,
        }
    if scenario.physics:
        out["physics"] = copy.deepcopy(scenario.physics)
    return out


def save_scenario(scenario: Scenario, path: str | os.PathLike[str]) -> None:
    """Write the scenario to ``path``, as TOML or JSON by its suffix (``.toml``/``.json``).

    Raises:
        InputError: unknown suffix, a value TOML cannot hold (null), or the file cannot be
            written.
    """
    target = Path(path)
    suffix = target.suffix.lower()
    if suffix not in SUFFIXES:
        raise FileFormatError(
            str(path), f"unknown file type {target.suffix or '(no suffix)'!r}: use .toml or .json"
        )
    data = scenario_to_dict(scenario)
    if suffix == ".json":
        text = json.dumps(data, indent=2) + "\n"
    else:
        header = f"# contiplan scenario (SPEC §10), saved from {scenario.source}\n"
        text = header + to_toml(data)
    try:
        target.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise FileFormatError(str(path), f"cannot write: {exc.strerror or exc}") from None


# --------------------------------------------------------------------------------------------
# TOML writer
# --------------------------------------------------------------------------------------------
# The standard library reads TOML but does not write it. A scenario is plain tables of
# numbers, strings and lists, so forty lines cover it; that is cheaper than a dependency.

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


def to_toml(data: Mapping[str, Any]) -> str:
    """A document of nested mappings as TOML text that ``tomllib`` reads back equal.

    Top-level mappings become ``[tables]``, top-level lists of mappings ``[[arrays of
    tables]]``; deeper mappings are written as inline tables. None has no TOML form and
    raises InputError naming the key.
    """
    lines: list[str] = []
    tables: list[tuple[str, Any]] = []
    for key, value in data.items():
        if isinstance(value, Mapping) or _is_table_array(value):
            tables.append((str(key), value))
        else:
            lines.append(f"{_toml_key(key)} = {_toml_value(value, str(key))}")
    for key, value in tables:
        items = [value] if isinstance(value, Mapping) else list(value)
        header = f"[{_toml_key(key)}]" if isinstance(value, Mapping) else f"[[{_toml_key(key)}]]"
        for i, item in enumerate(items):
            where = key if isinstance(value, Mapping) else f"{key}[{i}]"
            lines += ["", header]
            lines += [
                f"{_toml_key(k)} = {_toml_value(v, join_path(where, str(k)))}"
                for k, v in item.items()
            ]
    return "\n".join(lines).lstrip("\n") + "\n"


def _is_table_array(value: object) -> bool:
    return (
        isinstance(value, list | tuple)
        and len(value) > 0
        and all(isinstance(v, Mapping) for v in value)
    )


def _toml_key(key: object) -> str:
    text = str(key)
    return text if _BARE_KEY.fullmatch(text) else _toml_string(text)


def _toml_string(text: str) -> str:
    # JSON's escapes are all valid in TOML basic strings; ensure_ascii=False avoids the
    # surrogate-pair escapes TOML forbids, and TOML also wants DEL escaped.
    return json.dumps(text, ensure_ascii=False).replace("\x7f", "\\u007f")


def _toml_value(value: object, where: str) -> str:
    if isinstance(value, bool | np.bool_):
        return "true" if value else "false"
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        v = float(value)
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)  # shortest repr round-trips exactly and is valid TOML
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, Mapping):
        inner = ", ".join(
            f"{_toml_key(k)} = {_toml_value(v, join_path(where, str(k)))}" for k, v in value.items()
        )
        return "{ " + inner + " }" if inner else "{}"
    if isinstance(value, list | tuple | np.ndarray):
        items = list(value)
        return "[" + ", ".join(_toml_value(v, f"{where}[{i}]") for i, v in enumerate(items)) + "]"
    if value is None:
        raise InputError(where, None, "cannot be written to TOML, which has no null")
    raise InputError(where, value, f"cannot be written to TOML ({type(value).__name__})")


# --------------------------------------------------------------------------------------------
# Internals
# --------------------------------------------------------------------------------------------


@functools.cache
def _builtin_names() -> tuple[str, ...]:
    folder = resources.files("contiplan").joinpath("scenarios")
    return tuple(
        sorted(p.name[: -len(".toml")] for p in folder.iterdir() if p.name.endswith(".toml"))
    )


def _load_builtin(name: str) -> Scenario:
    resource = resources.files("contiplan").joinpath("scenarios", f"{name}.toml")
    data = _parse(resource.read_bytes(), ".toml", f"{name}.toml (built-in)")
    return scenario_from_dict(data, source=name)


def _parse(raw: bytes, suffix: str, label: str) -> dict[str, Any]:
    """Parse TOML or JSON bytes; every failure is a one-line FileFormatError naming ``label``."""
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise FileFormatError(label, f"not UTF-8 text (bad byte at offset {exc.start})") from None
    if not text.strip():
        raise FileFormatError(label, "empty file")
    if suffix == ".toml":
        try:
            return tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            # The message ends in "(at line L, column C)", or in "(at end of document)" for
            # an unfinished value: then name the last line too.
            message = str(exc)
            if message.endswith("(at end of document)"):
                last = len(text.rstrip("\n").split("\n"))
                message = message[: -len(")")] + f", line {last})"
            raise FileFormatError(label, f"invalid TOML: {message}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise FileFormatError(
            label, f"invalid JSON: {exc.msg} (at line {exc.lineno}, column {exc.colno})"
        ) from None
    if not isinstance(data, dict):
        raise FileFormatError(label, f"must hold one JSON object, not a {type(data).__name__}")
    return data


def _build_robot(table: _RobotTable) -> Robot:
    """The Robot of a ``[robot]`` table; field names in errors are relative to the table."""
    if table.model not in MODELS:
        raise InputError("model", table.model, f"must be one of {', '.join(map(repr, MODELS))}")
    if table.collision not in COLLISIONS:
        raise InputError(
            "collision", table.collision, f"must be one of {', '.join(map(repr, COLLISIONS))}"
        )
    chain = table.model == "disk-chain"
    k, spacing = table.disks_per_segment, table.disk_half_spacing
    if chain:
        if spacing is None:
            raise MissingField("", "disk_half_spacing", "required by the disk-chain model")
        # Checked before deriving lengths from them, so the error names what was written.
        if not spacing > 0:
            raise InputError("disk_half_spacing", spacing, "must be > 0")
        if k < 1:
            raise InputError("disks_per_segment", k, "must be an integer >= 1")
    lengths = table.segment_lengths
    if table.segments is not None:
        if table.segments < 1:
            raise InputError("segments", table.segments, "must be an integer >= 1")
        if lengths is not None and len(lengths) != table.segments:
            raise InputError(
                "segments", table.segments, f"disagrees with segment_lengths ({len(lengths)})"
            )
    if lengths is None:
        if not chain:
            raise MissingField("", "segment_lengths")
        if table.segments is None:
            raise MissingField("", "segment_lengths", "or 'segments' = N to derive them as 2*k*l")
        assert spacing is not None
        lengths = [2.0 * k * spacing] * table.segments
    robot = Robot(
        segment_lengths=tuple(lengths),
        disks_per_segment=k,
        body_radius=table.body_radius,
        cable_radius=table.cable_radius,
        model=table.model,  # type: ignore[arg-type]
        disk_half_spacing=spacing,
        angle_min=None if table.angle_min is None else tuple(table.angle_min),
        angle_max=None if table.angle_max is None else tuple(table.angle_max),
        collision=table.collision,  # type: ignore[arg-type]
        self_collision=table.self_collision,
        cable_angles=None if table.cable_angles is None else tuple(table.cable_angles),
        insertion=None if table.insertion is None else tuple(table.insertion),  # type: ignore[arg-type]
    )
    if chain:
        # The disk-chain kinematics use 2*k*l as the straight length and would silently
        # ignore a different segment length; a mismatch is a mistake in the file.
        assert spacing is not None
        chain_length = 2.0 * k * spacing
        for i, length in enumerate(robot.segment_lengths):
            if not math.isclose(length, chain_length, rel_tol=1e-9):
                raise InputError(
                    f"segment_lengths[{i}]",
                    length,
                    f"disk-chain segments are 2*k*l = {chain_length:g} mm (k = {k}, "
                    f"l = {spacing:g})",
                )
    return robot


def _build_obstacle(table: _ObstacleTable, base: Path | None) -> Obstacle | Shape:
    """A sphere (:class:`Obstacle`) or another shape (SPEC §13) from its table."""
    given = {k for k, v in table.model_dump().items() if v is not None} - {"shape"}
    if table.shape not in SHAPE_FIELDS:
        raise InputError("shape", table.shape, f"must be one of {', '.join(SHAPE_FIELDS)}")
    required, optional = SHAPE_FIELDS[table.shape]
    for name in required:
        if name not in given:
            raise MissingField("", name)
    extra = sorted(given - set(required) - set(optional))
    if extra:
        raise InputError(extra[0], getattr(table, extra[0]),
                         f"is not a field of a {table.shape} obstacle")  # fmt: skip
    if table.shape == "sphere":
        motion = None if table.motion is None else motion_from_dict(table.motion)
        return Obstacle(tuple(table.center), table.radius, motion)  # type: ignore[arg-type]
    from contiplan.scene import shape_files

    return shape_files.build(table.shape, table.model_dump(exclude_none=True), base)


#: Per obstacle shape: (required fields, optional fields) of its table.
SHAPE_FIELDS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "sphere": (("center", "radius"), ("motion",)),
    "capsule": (("a", "b", "radius"), ()),
    "box": (("center", "half_extents"), ("rotation",)),
    "mesh": (("file",), ("scale", "position", "rotation", "sign", "resolution")),
    "points": (("file", "radius"), ("resolution",)),
    "tube": (("centerline", "radius"), ()),
}


def _base_dir(source: str) -> Path | None:
    """The folder that relative file names of a scenario are relative to: its file's (a
    suite line ``file:line`` too), or the built-in scenarios' folder."""
    if source in _builtin_names():
        return Path(str(resources.files("contiplan").joinpath("scenarios")))
    path = Path(re.sub(r":\d+$", "", source))
    return path.parent if path.exists() else None


def obstacle_to_dict(obstacle: Obstacle) -> dict[str, Any]:
    """One ``[[obstacles]]`` table (SPEC §10, §12)."""
    out: dict[str, Any] = {"center": list(obstacle.center), "radius": obstacle.radius}
    if obstacle.motion is not None:
        out["motion"] = obstacle.motion.to_dict()
    return out


def _from_pydantic(exc: ValidationError) -> InputError:
    """The first pydantic error as an InputError with a dotted field path."""
    err = exc.errors(include_url=False)[0]
    loc = tuple(err["loc"])
    kind = err["type"]
    value = err.get("input")
    path = _loc_path(loc)
    if kind == "missing":
        return MissingField(_loc_path(loc[:-1]), str(loc[-1]))
    if kind == "extra_forbidden":
        model = _TABLES.get(str(loc[0]))
        known = sorted(model.model_fields) if model else []
        close = difflib.get_close_matches(str(loc[-1]), known, n=1)
        hint = f"did you mean {close[0]!r}?" if close else f"known: {', '.join(known)}"
        return InputError(path, value, f"unknown field ({hint})")
    if kind == "list_type" and loc == ("obstacles",):
        return InputError(path, value, "must be a list of tables ([[obstacles]] in TOML)")
    if kind == "literal_error":
        return InputError(path, value, f"must be {err['ctx']['expected']}")
    problem = _PROBLEMS.get(kind, err["msg"][:1].lower() + err["msg"][1:])
    return InputError(path or "scenario", value, problem)


def _loc_path(loc: tuple[int | str, ...]) -> str:
    """``("robot", "segment_lengths", 1)`` -> ``robot.segment_lengths[1]``."""
    path = ""
    for part in loc:
        path = join_path(path, f"[{part}]" if isinstance(part, int) else str(part))
    return path


def _positive(name: str, value: object) -> float:
    """``value`` as a finite float > 0, or InputError naming ``name``."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | float | np.number):
        raise InputError(name, value, "must be a number")
    v = float(value)
    if not math.isfinite(v):
        raise InputError(name, v, "must be finite")
    if v <= 0:
        raise InputError(name, v, "must be > 0")
    return v


def _fmt_point(p: np.ndarray) -> str:
    return "[" + ", ".join(f"{float(v):.4f}" for v in p) + "]"
