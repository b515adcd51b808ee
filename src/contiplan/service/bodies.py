"""Request bodies: their size, their JSON, their shape.

A body is read whole (at most ``max_body`` bytes: 413 past it, :class:`BodyLimit`), parsed as
standard JSON (UTF-8; no ``NaN`` or ``Infinity`` tokens, no duplicate keys, at most
``max_depth`` levels deep) and validated by the pydantic models of this module, which hold
every field to a type strictly (a quoted number is not a number) and refuse unknown fields.
A scenario inside a body is then read by the same code as a scenario file
(:func:`contiplan.io.scenario_files.scenario_from_dict`), so its messages are those of the
command line. Every problem is an :class:`~contiplan.errors.InputError` (422): its message
names the field and the value.
"""

from __future__ import annotations

import difflib
import json
from typing import Annotated, Any, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError, WithJsonSchema

from contiplan.errors import InputError, MissingField, join_path
from contiplan.io.schema import PROBLEMS, Int, Num, Str
from contiplan.service.http import App, Message, Receive, Scope, Send, header, send_error

#: The OpenAPI schema of a scenario given in a body: a document (the OpenAPI document points
#: it to the scenario's schema), or a built-in's name.
SCENARIO_SCHEMA = {
    "anyOf": [{"type": "object"}, {"type": "string"}],
    "description": "A scenario, as in a scenario file (JSON), or a built-in scenario's name.",
}

ScenarioField = Annotated[Any, WithJsonSchema(SCENARIO_SCHEMA)]
TableField = Annotated[dict[str, Any], WithJsonSchema({"type": "object"})]


class Body(BaseModel):
    """A request body: unknown fields are mistakes."""

    model_config = ConfigDict(extra="forbid", frozen=True)


class Target(Body):
    """What a request is about: a scenario (inline, or a built-in's name) or a stored scene,
    with the start and goal of this request if they differ from its own."""

    scenario: ScenarioField = Field(
        default=None, description="A scenario (object) or built-in name."
    )
    scene: Str | None = Field(default=None, description="A scene's id from POST /v1/scenes.")
    files: dict[Str, Str] | None = Field(
        default=None, description="Mesh and cloud files the scenario names: name -> base64 content."
    )
    start: TableField | None = Field(default=None, description="The scenario's [start] table.")
    goal: TableField | None = Field(default=None, description="The scenario's [goal] table.")


class PlanBody(Target):
    """``POST /v1/plan``."""

    planner: Str | None = Field(default=None, description="Planner name (default bas-apf).")
    seed: Int | None = Field(default=None, description="Seed of the planner's generator.")
    options: TableField | None = Field(default=None, description="Planner options (KEY: VALUE).")
    margin: Num | None = Field(default=None, description="Safety margin [mm].")


class AnglesBody(Target):
    """``POST /v1/fk`` and ``POST /v1/clearance``."""

    angles: list[list[Num]] = Field(description="Configurations [rad], each 2N values.")


class IkBody(Target):
    """``POST /v1/ik``."""

    seed: Int | None = Field(default=None, description="Seed of the random restarts.")
    tolerance: Num | None = Field(default=None, description="Largest tip error [mm].")


class SceneBody(Body):
    """``POST /v1/scenes``."""

    scenario: ScenarioField = Field(description="A scenario (object) or built-in name.")
    files: dict[Str, Str] | None = Field(
        default=None, description="Mesh and cloud files the scenario names: name -> base64 content."
    )


class DynamicStart(Target):
    """The first message of a ``/v1/dynamic`` session."""

    type: Str = Field(description='"start"')
    rate: Num | None = Field(default=None, description="Control rate [Hz] (default 100).")
    seed: Int | None = Field(default=None, description="Seed of the replanner's generator.")
    stale_after: Num | None = Field(default=None, description="Age [s] of a stale observation.")
    options: TableField | None = Field(default=None, description="Replanner options (KEY: VALUE).")


class DynamicTick(Body):
    """One control tick of a ``/v1/dynamic`` session."""

    type: Str = Field(description='"tick"')
    t: Num = Field(description="The controller's time [s] on the run's clock.")
    angles: list[Num] = Field(description="The robot's configuration now [rad].")
    observations: list[dict[str, Any]] = Field(
        default_factory=list, description='Obstacle observations {"t", "id", "center"}.'
    )


M = TypeVar("M", bound=BaseModel)


def parse_json(raw: bytes, max_depth: int) -> Any:
    """A body as JSON; InputError (field ``body``) when it is not standard JSON, or deeper
    than ``max_depth``."""
    if not raw.strip():
        raise InputError("body", "", "is empty: send a JSON object")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError("body", f"<byte {exc.start}>", "is not UTF-8 text") from None
    try:
        value = json.loads(text, parse_constant=_no_constant, object_pairs_hook=_unique)
    except json.JSONDecodeError as exc:
        raise InputError(
            "body",
            _excerpt(text, exc.pos),
            f"is not JSON: {exc.msg} (line {exc.lineno}, column {exc.colno})",
        ) from None
    except RecursionError:
        raise InputError(
            "body", _excerpt(text, 0), f"is nested deeper than {max_depth} levels"
        ) from None
    if depth(value) > max_depth:
        raise InputError("body", _excerpt(text, 0), f"is nested deeper than {max_depth} levels")
    return value


def validate(model: type[M], value: Any) -> M:
    """``value`` as a ``model``; InputError naming the first bad field otherwise."""
    if not isinstance(value, dict):
        raise InputError("body", _json_type(value), "must be a JSON object")
    try:
        return model.model_validate(value)
    except ValidationError as exc:
        raise _first_error(exc, model) from None


def depth(value: Any) -> int:
    """How deep lists and objects nest in ``value`` (a number or a string: 0)."""
    deepest, stack = 0, [(value, 1)]
    while stack:
        item, level = stack.pop()
        if isinstance(item, dict):
            children: Any = item.values()
        elif isinstance(item, list):
            children = item
        else:
            continue
        deepest = max(deepest, level)
        stack.extend((child, level + 1) for child in children if isinstance(child, dict | list))
    return deepest


def _first_error(exc: ValidationError, model: type[BaseModel]) -> InputError:
    err = exc.errors(include_url=False)[0]
    loc = tuple(err["loc"])
    path = ""
    for part in loc:
        path = join_path(path, f"[{part}]" if isinstance(part, int) else str(part))
    kind, value = err["type"], err.get("input")
    if kind == "missing":
        parent = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in loc[:-1])
        return MissingField(parent.lstrip("."), str(loc[-1]))
    if kind == "extra_forbidden":
        known = sorted(model.model_fields) if len(loc) == 1 else []
        close = difflib.get_close_matches(str(loc[-1]), known, n=1)
        hint = f"did you mean {close[0]!r}?" if close else f"known: {', '.join(known)}"
        return InputError(path, value, f"unknown field ({hint})" if known else "unknown field")
    problem = PROBLEMS.get(kind, err["msg"][:1].lower() + err["msg"][1:])
    return InputError(path or "body", _short(value), problem)


def _short(value: Any) -> Any:
    """A value small enough to name in a message (a long list by its length)."""
    if isinstance(value, list | dict) and len(value) > 8:
        return f"<{_json_type(value)} of {len(value)}>"
    return value


def _json_type(value: Any) -> str:
    names = {dict: "object", list: "array", str: "string", bool: "boolean", type(None): "null"}
    return names.get(type(value), "number")


def _no_constant(name: str) -> Any:
    raise json.JSONDecodeError(f"{name} is not a JSON number", name, 0)


def _unique(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise InputError("body", key, "has a duplicate key")
        out[key] = value
    return out


def _excerpt(text: str, at: int, width: int = 40) -> str:
    piece = text[max(0, at - width // 2) : at + width // 2]
    return piece if len(text) <= width else f"...{piece}..."


class BodyTooLarge(Exception):
    """A request body passed the service's limit (answered 413)."""


class BodyLimit:
    """ASGI middleware: a request body over ``limit`` bytes is answered 413, whether its
    ``Content-Length`` says so up front or its chunks pass the limit on the way."""

    def __init__(self, app: App, limit: int) -> None:
        self.app = app
        self.limit = limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        message = f"the request body is over the service's limit of {self.limit:,} bytes"
        length = header(scope, b"content-length")
        if length is not None and (not length.isdigit() or int(length) > self.limit):
            await send_error(send, 413, message, {"Connection": "close"})
            return
        seen = 0
        started = False

        async def limited() -> Message:
            nonlocal seen
            got = await receive()
            if got["type"] == "http.request":
                seen += len(got.get("body", b""))
                if seen > self.limit:
                    raise BodyTooLarge(message)
            return got

        async def tracked(message: Message) -> None:
            nonlocal started
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, limited, tracked)
        except BodyTooLarge:
            if not started:
                await send_error(send, 413, message, {"Connection": "close"})
