"""Reading and writing scenarios: files (TOML or JSON), documents (dicts), built-in names.

A scenario is a TOML or JSON document (its tables: :mod:`contiplan.io.scenario`; their
schema: :mod:`contiplan.io.schema`). :func:`load_scenario` reads a file or a built-in
scenario by name, :func:`scenario_from_dict` validates a parsed document and
:func:`scenario_to_dict` / :func:`save_scenario` write one back, defaults spelled out.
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
import warnings
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from contiplan.errors import (
    FileFormatError,
    InputError,
    MissingField,
    MissingFields,
    ScenarioNotFound,
    UnitWarning,
    within,
)
from contiplan.io.scenario import (
    SUFFIXES,
    ArcCalibration,
    Calibration,
    Goal,
    Safety,
    Scenario,
    Tracking,
    calibrated_margin,
)
from contiplan.io.schema import (
    ObstacleTable,
    RobotTable,
    ScenarioDocument,
    from_pydantic,
    missing_paths,
    obstacle_field_names,
    shape_fields,
)
from contiplan.io.toml_writer import to_toml
from contiplan.planning.potential import PotentialField
from contiplan.robot.kinematics import COLLISIONS, MODELS, Robot
from contiplan.scene.obstacle_motion import motion_from_dict
from contiplan.scene.obstacles import Obstacle, Scene
from contiplan.scene.shapes import SHAPES, Shape
from contiplan.validate import METRES_HINT, SMALLEST_LENGTH_MM, quaternion_order_hint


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
        data: the document (its tables: :mod:`contiplan.io.scenario`).
        source: where it came from, kept as :attr:`Scenario.source`.

    Returns:
        The validated scenario.

    Raises:
        InputError: the first problem found, with its full field path and value; when
            several required fields are missing, all of them
            (:class:`~contiplan.errors.MissingFields`).
    """
    if not isinstance(data, Mapping):
        raise InputError("scenario", data, "must be a table (a TOML document or JSON object)")
    beyond = _missing_beyond_schema(data)
    try:
        doc = ScenarioDocument.model_validate(dict(data))
    except ValidationError as exc:
        missing = missing_paths(exc) + beyond
        if len(missing) > 1:
            raise MissingFields(_in_document_order(missing)) from None
        raise from_pydantic(exc) from None
    if len(beyond) > 1:
        raise MissingFields(beyond)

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
    for i, o in enumerate(doc.obstacles):
        hint = None if o.rotation is None else quaternion_order_hint(o.rotation)
        if hint:
            warnings.warn(f"obstacles[{i}].rotation = {list(o.rotation)}: {hint}",  # type: ignore[arg-type]
                          UnitWarning, stacklevel=2)  # fmt: skip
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
    calibration = None
    if doc.calibration is not None:
        c = doc.calibration
        calibration = within("calibration", lambda: _calibration(c))
    safety = Safety()
    if doc.safety is not None:
        safety = _safety(doc.safety.margin, calibration)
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
            calibration=calibration,
        )
    except InputError as exc:
        if goal_angles_key != "goal.angles" and exc.field.startswith("goal.angles"):
            raise InputError(
                goal_angles_key + exc.field[len("goal.angles") :], exc.value, exc.problem
            ) from None
        raise


#: The top-level keys in the order a scenario document lists them (for messages).
DOCUMENT_ORDER = ("name", "robot", "start", "goal", "obstacles", "safety", "potential",
                  "planner", "tracking", "physics")  # fmt: skip


def _in_document_order(paths: list[str]) -> list[str]:
    def key(path: str) -> tuple[int, str]:
        top = re.split(r"[.\[]", path, maxsplit=1)[0]
        return (DOCUMENT_ORDER.index(top) if top in DOCUMENT_ORDER else len(DOCUMENT_ORDER), path)

    return sorted(dict.fromkeys(paths), key=key)


def _missing_beyond_schema(data: Mapping[str, Any]) -> list[str]:
    """Required fields the schema cannot mark required, missing from the document: the
    segment lengths (unless a disk chain derives them), a disk chain's half spacing, and
    each obstacle's required fields for its shape. Checked again, one by one, where the
    tables are built; this list lets one message name them all."""
    out: list[str] = []
    robot = data.get("robot")
    if isinstance(robot, Mapping):
        chain = robot.get("model", "fixed-arc") == "disk-chain"
        if chain and robot.get("disk_half_spacing") is None:
            out.append("robot.disk_half_spacing")
        if robot.get("segment_lengths") is None and not (chain and "segments" in robot):
            out.append("robot.segment_lengths")
    obstacles = data.get("obstacles")
    if isinstance(obstacles, list):
        fields = shape_fields()
        for i, table in enumerate(obstacles):
            if not isinstance(table, Mapping):
                continue
            shape = table.get("shape", "sphere")
            if isinstance(shape, str) and shape in fields:
                out += [f"obstacles[{i}].{name}" for name in fields[shape][0]
                        if table.get(name) is None]  # fmt: skip
    return out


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
        "cable_radius": _radius(r.cable_radius),
        "model": r.model,
        "collision": r.collision,
        **({"self_collision": True} if r.self_collision else {}),
        **({} if r.cable_angles is None else {"cable_angles": list(r.cable_angles)}),
        **({} if r.insertion is None else {"insertion": list(r.insertion)}),
        **({} if r.hole_turn is None else {"hole_turn": list(r.hole_turn)}),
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
    if scenario.safety.source == "calibrated":
        out["safety"] = {"margin": "calibrated"}
    elif scenario.safety.margin:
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
    if scenario.calibration is not None:
        c = scenario.calibration
        out["calibration"] = {"base_position": list(c.base_position),
                              "base_rotation": list(c.base_rotation), "level": c.level}  # fmt: skip
        for key in ("held_out_p99_mm", "tracker_noise_mm"):
            if getattr(c, key) is not None:
                out["calibration"][key] = getattr(c, key)
        if c.arc is not None:
            arc = {k: list(v) if isinstance(v, tuple) else v for k, v in vars(c.arc).items()}
            out["calibration"]["arc"] = {k: v for k, v in arc.items() if v != []}
    return out


def _safety(margin: float | str, calibration: Calibration | None) -> Safety:
    """The ``[safety]`` table: a margin [mm], or "calibrated" (the calibration's measured
    error, :func:`~contiplan.io.scenario.calibrated_margin`)."""
    if isinstance(margin, str):
        if margin != "calibrated":
            raise InputError("safety.margin", margin, 'must be a number [mm] or "calibrated"')
        return Safety(calibrated_margin(calibration), "calibrated")
    return within("safety", lambda: Safety(margin))


def _calibration(table: Any) -> Calibration:
    """The ``[calibration]`` table as a :class:`Calibration` (its ``arc`` table included)."""
    arc = None
    if table.arc is not None:
        a = table.arc
        arc = within("arc", lambda: ArcCalibration(
            tuple(a.hole_turn), tuple(a.bending_stiffness), tuple(a.cable_offset),
            tuple(a.friction), a.marker, tuple(a.hole_offset), tuple(a.stiffening),
            a.cable_stiffness))  # fmt: skip
    return Calibration(tuple(table.base_position), tuple(table.base_rotation), table.level,
                       arc, table.held_out_p99_mm, table.tracker_noise_mm)  # fmt: skip


def _radius(value: float | tuple[float, ...]) -> float | list[float]:
    """``cable_radius`` as written: a number, or one per segment."""
    return [float(v) for v in value] if isinstance(value, tuple) else float(value)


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
        header = f"# contiplan scenario, saved from {scenario.source}\n"
        text = header + to_toml(data)
    try:
        target.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise FileFormatError(str(path), f"cannot write: {exc.strerror or exc}") from None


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


def _build_robot(table: RobotTable) -> Robot:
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
        if 2 * k * spacing < SMALLEST_LENGTH_MM:
            raise InputError("disk_half_spacing", spacing,
                             f"makes segments of 2*k*l = {2 * k * spacing:g} mm, below "
                             f"{SMALLEST_LENGTH_MM:g} mm: {METRES_HINT}")  # fmt: skip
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
        cable_radius=tuple(table.cable_radius)
        if isinstance(table.cable_radius, list)
        else table.cable_radius,
        model=table.model,  # type: ignore[arg-type]
        disk_half_spacing=spacing,
        angle_min=None if table.angle_min is None else tuple(table.angle_min),
        angle_max=None if table.angle_max is None else tuple(table.angle_max),
        collision=table.collision,  # type: ignore[arg-type]
        self_collision=table.self_collision,
        cable_angles=None if table.cable_angles is None else tuple(table.cable_angles),
        insertion=None if table.insertion is None else tuple(table.insertion),  # type: ignore[arg-type]
        hole_turn=None if table.hole_turn is None else tuple(table.hole_turn),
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


def _build_obstacle(table: ObstacleTable, base: Path | None) -> Obstacle | Shape:
    """A sphere (:class:`Obstacle`) or another shape from its table."""
    fields = shape_fields()
    values = {k: v for k, v in table.model_dump().items() if v is not None}
    given = set(values) - {"shape"}
    known = obstacle_field_names()
    for name in sorted(given - set(known)):
        close = difflib.get_close_matches(name, known, n=1)
        hint = f"did you mean {close[0]!r}?" if close else f"known: {', '.join(known)}"
        raise InputError(name, values[name], f"unknown field ({hint})")
    if table.shape not in fields:
        raise InputError("shape", table.shape, f"must be one of {', '.join(fields)}")
    required, optional = fields[table.shape]
    for name in required:
        if name not in given:
            raise MissingField("", name)
    extra = sorted(given - set(required) - set(optional))
    if extra:
        raise InputError(extra[0], values[extra[0]],
                         f"is not a field of a {table.shape} obstacle")  # fmt: skip
    if table.shape == "sphere":
        motion = None if table.motion is None else motion_from_dict(table.motion)
        return Obstacle(tuple(table.center), table.radius, motion)  # type: ignore[arg-type]
    return SHAPES[table.shape].from_table(values, base)


def _base_dir(source: str) -> Path | None:
    """The folder that relative file names of a scenario are relative to: its file's (a
    suite line ``file:line`` too), or the built-in scenarios' folder."""
    if source in _builtin_names():
        return Path(str(resources.files("contiplan").joinpath("scenarios")))
    path = Path(re.sub(r":\d+$", "", source))
    return path.parent if path.exists() else None


def obstacle_to_dict(obstacle: Obstacle) -> dict[str, Any]:
    """One sphere's ``[[obstacles]]`` table (its motion included)."""
    out: dict[str, Any] = {"center": list(obstacle.center), "radius": obstacle.radius}
    if obstacle.motion is not None:
        out["motion"] = obstacle.motion.to_dict()
    return out
