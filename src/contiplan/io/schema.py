"""The scenario file's schema: the structure and types of every table (pydantic models).

Only structure and types are checked here (missing keys, wrong types, unknown keys inside
the tables, NaN and infinities); meaning is checked by the dataclasses that the tables
become (:mod:`contiplan.io.scenario`, :class:`~contiplan.robot.kinematics.Robot`, ...).
:func:`from_pydantic` turns pydantic's errors into one
:class:`~contiplan.errors.InputError` that names the dotted field path and the value (every
missing required field at once).
"""

from __future__ import annotations

import difflib
from typing import Annotated, Any

from pydantic import AllowInfNan, BaseModel, ConfigDict, Strict, ValidationError

from contiplan.errors import InputError, MissingField, MissingFields, join_path

# Strict scalars: a quoted "5" or a boolean is not a number. Lists stay lax so that Python
# callers may pass tuples.
Num = Annotated[float, Strict(), AllowInfNan(False)]


Int = Annotated[int, Strict()]


Str = Annotated[str, Strict()]


class Table(BaseModel):
    """A table whose unknown keys are typos, hence errors."""

    model_config = ConfigDict(extra="forbid", frozen=True)


class RobotTable(Table):
    segment_lengths: list[Num] | None = None
    segments: Int | None = None
    disks_per_segment: Int
    body_radius: Num
    cable_radius: Num | list[Num]  # [mm], one for all cables or one per segment
    model: Str = "fixed-arc"
    disk_half_spacing: Num | None = None
    angle_min: list[Num] | None = None
    angle_max: list[Num] | None = None
    collision: Str = "body"
    self_collision: Annotated[bool, Strict()] = False
    cable_angles: list[Num] | None = None  # [deg], segment 1's holes
    insertion: list[Num] | None = None  # [mm], the stage's [min, max]
    hole_turn: list[Num] | None = None  # [deg], per segment: its cables' holes turned


class StartTable(Table):
    angles: list[Num]


class GoalTable(Table):
    position: list[Num]
    tolerance: Num = 0.5
    angles: list[Num] | None = None


class ObstacleTable(BaseModel):
    """The fields of the built-in shapes, typed; other fields are kept for a registered
    shape class to read, and checked against its fields when the obstacle is built."""

    model_config = ConfigDict(extra="allow", frozen=True)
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


class PotentialTable(Table):
    k_a: Num | None = None
    k_r: Num | None = None
    d_att: Num | None = None
    d_0: Num | None = None
    attraction: Str | None = None


class PlannerTable(BaseModel):
    """Only ``name`` and ``seed`` are known here; the rest are the planner's own options."""

    model_config = ConfigDict(extra="allow", frozen=True)
    name: Str | None = None
    seed: Int | None = None


class SafetyTable(Table):
    margin: Num | Str = 0.0  # a number [mm], or "calibrated"


class TrackingTable(Table):
    direction: list[Num]
    step: Num | None = None
    steps: Int | None = None
    step_time: Num | None = None


class ArcTable(Table):
    hole_turn: list[Num]
    bending_stiffness: list[Num]
    cable_offset: list[Num]
    friction: list[Num]
    marker: Num = 0.0
    hole_offset: list[Num] = []
    stiffening: list[Num] = []
    cable_stiffness: Num = 1.0


class CalibrationTable(Table):
    base_position: list[Num] = [0.0, 0.0, 0.0]
    base_rotation: list[Num] = [1.0, 0.0, 0.0, 0.0]
    level: Annotated[bool, Strict()] = False
    arc: ArcTable | None = None
    held_out_p99_mm: Num | None = None
    tracker_noise_mm: Num | None = None


class ScenarioDocument(BaseModel):
    # Unknown top-level keys are allowed (notes for other tools), so no extra="forbid".
    model_config = ConfigDict(extra="ignore", frozen=True)
    name: Str
    description: Str = ""
    robot: RobotTable
    start: StartTable
    goal: GoalTable
    goal_angles: list[Num] | None = None
    obstacles: list[ObstacleTable] = []
    potential: PotentialTable | None = None
    planner: PlannerTable | None = None
    tracking: TrackingTable | None = None
    safety: SafetyTable | None = None
    physics: dict[str, Any] | None = None
    calibration: CalibrationTable | None = None


TABLES: dict[str, type[BaseModel]] = {
    "robot": RobotTable,
    "start": StartTable,
    "goal": GoalTable,
    "obstacles": ObstacleTable,
    "potential": PotentialTable,
    "tracking": TrackingTable,
    "safety": SafetyTable,
    "calibration": CalibrationTable,
}


PROBLEMS: dict[str, str] = {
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


#: The sphere's table fields: (required, optional). The other shapes' are their classes'
#: (:data:`contiplan.scene.shapes.SHAPES`).
SPHERE_FIELDS: tuple[tuple[str, ...], tuple[str, ...]] = (("center", "radius"), ("motion",))


def shape_fields() -> dict[str, tuple[tuple[str, ...], tuple[str, ...]]]:
    """Per obstacle shape: (required fields, optional fields) of its table, the sphere's
    and those of every registered shape class."""
    from contiplan.scene import meshes, point_clouds  # noqa: F401  (their classes register)
    from contiplan.scene.shapes import SHAPES

    return {"sphere": SPHERE_FIELDS,
            **{name: (cls.required, cls.optional) for name, cls in SHAPES.items()}}  # fmt: skip


def obstacle_field_names() -> list[str]:
    """Every field an obstacle table may have, whatever its shape, sorted."""
    names = {"shape"}
    for required, optional in shape_fields().values():
        names |= set(required) | set(optional)
    return sorted(names)


def missing_paths(exc: ValidationError) -> list[str]:
    """The dotted paths of every required field pydantic found missing, in its order."""
    return [_loc_path(tuple(err["loc"])) for err in exc.errors(include_url=False)
            if err["type"] == "missing"]  # fmt: skip


def from_pydantic(exc: ValidationError) -> InputError:
    """pydantic's errors as one InputError with a dotted field path: every missing required
    field together (:class:`~contiplan.errors.MissingFields`) when two or more are missing,
    else the first error."""
    missing = missing_paths(exc)
    if len(missing) > 1:
        return MissingFields(missing)
    err = exc.errors(include_url=False)[0]
    loc = tuple(err["loc"])
    kind = err["type"]
    value = err.get("input")
    path = _loc_path(loc)
    if kind == "missing":
        return MissingField(_loc_path(loc[:-1]), str(loc[-1]))
    if kind == "extra_forbidden":
        model = TABLES.get(str(loc[0]))
        known = sorted(model.model_fields) if model else []
        close = difflib.get_close_matches(str(loc[-1]), known, n=1)
        hint = f"did you mean {close[0]!r}?" if close else f"known: {', '.join(known)}"
        return InputError(path, value, f"unknown field ({hint})")
    if kind == "list_type" and loc == ("obstacles",):
        return InputError(path, value, "must be a list of tables ([[obstacles]] in TOML)")
    if kind == "literal_error":
        return InputError(path, value, f"must be {err['ctx']['expected']}")
    problem = PROBLEMS.get(kind, err["msg"][:1].lower() + err["msg"][1:])
    return InputError(path or "scenario", value, problem)


def _loc_path(loc: tuple[int | str, ...]) -> str:
    """``("robot", "segment_lengths", 1)`` -> ``robot.segment_lengths[1]``."""
    path = ""
    for part in loc:
        path = join_path(path, f"[{part}]" if isinstance(part, int) else str(part))
    return path
