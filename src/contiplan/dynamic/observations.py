"""Observations of the scene's moving obstacles, as messages of a tracking system: what an
:class:`Observation` is, how :func:`parse_observation` reads one message, and why a message is
dropped (the drop kinds, counted by :class:`DropCounts`).

The feeds that receive messages are in :mod:`contiplan.dynamic.feeds`; the tracker that
holds the latest observations is :class:`contiplan.dynamic.tracker.Tracker`.

Message format:
    One JSON object per message (a UDP datagram, or one line of a file or of stdin)::

        {"t": 1.25, "id": 2, "center": [150.0, -80.0, 420.0]}

    ``t`` is the observation time [s] on the run's clock (a number >= 0), ``id`` the
    obstacle's index in the scenario (a whole number in ``[0, n_obstacles)``, 0-based) and
    ``center`` the obstacle's centre [mm] in the robot's base frame (three numbers). Other
    keys (``"radius"``, ``"frame"``, ...) are allowed and ignored. The text is UTF-8 and
    standard JSON: the non-standard tokens ``NaN``, ``Infinity`` and ``-Infinity`` that
    Python's :mod:`json` would accept are rejected, and so are duplicate keys. Blank lines
    between messages are skipped.

Security stance:
    A message longer than ``max_bytes`` (:data:`MAX_MESSAGE` by default) is dropped without
    being parsed. Nothing received is ever evaluated: it is parsed as JSON data and checked
    field by field. A bad message raises :class:`Dropped` with its kind; the feeds count it
    (:class:`DropCounts`, by kind) and drop it.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, fields
from typing import Any

import contiplan.validate as validate
from contiplan.errors import InputError

#: Longest message [bytes] a feed accepts (a datagram, or a line without its newline).
MAX_MESSAGE = 1024

#: Drop kinds: the message is not an observation (not JSON, not an object, a key missing or
#: of the wrong type, a boolean where a number belongs, ``center`` not three numbers, ``t``
#: negative, a duplicate key).
MALFORMED = "malformed"
#: The message is longer than ``max_bytes``; it was not parsed.
OVERSIZED = "oversized"
#: ``id`` is a whole number outside ``[0, n_obstacles)``.
UNKNOWN_ID = "unknown_id"
#: ``t`` or ``center`` is not finite, or the text holds ``NaN`` / ``Infinity`` tokens.
NON_FINITE = "non_finite"
#: An observation no newer than the latest of the same obstacle (counted by a tracker).
OUT_OF_ORDER = "out_of_order"
#: Every drop kind, in the order :meth:`DropCounts.as_dict` lists them.
KINDS = (MALFORMED, OVERSIZED, UNKNOWN_ID, NON_FINITE, OUT_OF_ORDER)


class Dropped(Exception):
    """A message is not a valid observation (internal: feeds count these, never raise them).

    Attributes:
        kind: one of :data:`MALFORMED`, :data:`OVERSIZED`, :data:`UNKNOWN_ID`,
            :data:`NON_FINITE`.
        detail: what was wrong, in words (never more than a short excerpt of the message).
    """

    def __init__(self, kind: str, detail: str) -> None:
        self.kind = kind
        self.detail = detail
        super().__init__(f"{kind}: {detail}")

    def __reduce__(self) -> tuple[object, ...]:
        return (type(self), (self.kind, self.detail))


@dataclass(frozen=True)
class Observation:
    """Where one obstacle was seen, and when.

    Attributes:
        t: observation time [s] on the run's clock, finite and >= 0.
        id: the obstacle's index in the scenario (0-based).
        center: the obstacle's centre [mm], three finite numbers (stored as floats).
    """

    t: float
    id: int
    center: tuple[float, float, float]

    def __post_init__(self) -> None:
        t = validate.non_negative("t", self.t, "s")
        index = validate.count("id", self.id, minimum=0)
        try:
            if isinstance(self.center, str | bytes):
                raise TypeError("text is not a point")
            values = [float(v) for v in self.center]
        except (TypeError, ValueError):
            raise InputError("center", self.center, "must be 3 finite numbers [mm]") from None
        if len(values) != 3 or not all(math.isfinite(v) for v in values):
            raise InputError("center", self.center, "must be 3 finite numbers [mm]")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "id", index)
        object.__setattr__(self, "center", (values[0], values[1], values[2]))


def _no_constants(name: str) -> Any:
    raise Dropped(NON_FINITE, f"non-standard JSON token {name}")


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise Dropped(MALFORMED, f"duplicate key {_excerpt(key)}")
        out[key] = value
    return out


_DECODER = json.JSONDecoder(parse_constant=_no_constants, object_pairs_hook=_unique_keys)


def parse_observation(
    message: bytes | str, n_obstacles: int, max_bytes: int = MAX_MESSAGE
) -> Observation:
    """The observation in one message (see the module docstring for the format).

    The checks run in this order, and the first that fails names the kind: the size
    (:data:`OVERSIZED`, before anything is parsed); UTF-8, JSON syntax, a standard token
    (:data:`NON_FINITE` for ``NaN`` / ``Infinity`` anywhere), an object with ``t``, ``id``,
    ``center`` of the right JSON types (:data:`MALFORMED`: an ``id`` that is a string, a
    boolean or ``2.0`` is malformed, not unknown); ``t`` and ``center`` finite
    (:data:`NON_FINITE`); ``t >= 0`` (:data:`MALFORMED`); ``id`` in range
    (:data:`UNKNOWN_ID`).

    Args:
        message: one JSON object, UTF-8 bytes or text; surrounding whitespace (a trailing
            newline) is allowed.
        n_obstacles: how many obstacles the scenario has; ``id`` must be below it.
        max_bytes: longest message [bytes] accepted, checked before parsing.

    Raises:
        Dropped: the message is not a valid observation; ``kind`` says why.
        InputError: ``n_obstacles`` or ``max_bytes`` is not a whole number >= 1.
    """
    validate.count("n_obstacles", n_obstacles)
    validate.count("max_bytes", max_bytes)
    if isinstance(message, str):
        size = (
            len(message)
            if len(message) > max_bytes
            else len(message.encode("utf-8", "surrogatepass"))
        )
    else:
        size = len(message)
    if size > max_bytes:
        raise Dropped(OVERSIZED, f"{size} bytes > {max_bytes}")
    if isinstance(message, str):
        text = message
    else:
        try:
            text = bytes(message).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise Dropped(MALFORMED, f"not UTF-8 ({exc.reason} at byte {exc.start})") from None
    try:
        value = _DECODER.decode(text)
    except (ValueError, RecursionError) as exc:  # JSONDecodeError is a ValueError
        raise Dropped(MALFORMED, f"not JSON ({_excerpt(str(exc))})") from None
    if not isinstance(value, dict):
        raise Dropped(MALFORMED, f"not a JSON object but {_json_type(value)}")
    for key in ("t", "id", "center"):
        if key not in value:
            raise Dropped(MALFORMED, f"missing key {key!r}")
    raw_t, raw_id, raw_center = value["t"], value["id"], value["center"]
    if not _is_number(raw_t):
        raise Dropped(MALFORMED, f"t is {_json_type(raw_t)}, not a number")
    if isinstance(raw_id, bool) or not isinstance(raw_id, int):
        raise Dropped(MALFORMED, f"id is {_json_type(raw_id)}, not a whole number")
    if not isinstance(raw_center, list) or len(raw_center) != 3:
        raise Dropped(MALFORMED, "center is not a list of 3 numbers")
    if not all(_is_number(v) for v in raw_center):
        raise Dropped(MALFORMED, "center is not a list of 3 numbers")
    t = _finite(raw_t, "t")
    center = (_finite(raw_center[0], "center"), _finite(raw_center[1], "center"),
              _finite(raw_center[2], "center"))  # fmt: skip
    if t < 0.0:
        raise Dropped(MALFORMED, f"t = {t:g} < 0")
    if not 0 <= raw_id < n_obstacles:
        shown = str(raw_id) if abs(raw_id) < 10**12 else "a large number"
        raise Dropped(UNKNOWN_ID, f"id {shown} not in [0, {n_obstacles})")
    return Observation(t, raw_id, center)


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _finite(value: int | float, name: str) -> float:
    try:
        out = float(value)
    except OverflowError:  # an integer beyond the float range
        raise Dropped(NON_FINITE, f"{name} beyond the float range") from None
    if not math.isfinite(out):
        raise Dropped(NON_FINITE, f"{name} is not finite")
    return out


def _json_type(value: object) -> str:
    names = {bool: "a boolean", int: "an integer", float: "a number", str: "a string",
             list: "an array", dict: "an object", type(None): "null"}  # fmt: skip
    return names.get(type(value), type(value).__name__)


def _excerpt(text: str, limit: int = 80) -> str:
    shown = repr(text)
    return shown if len(shown) <= limit else shown[: limit - 3] + "..."


@dataclass
class DropCounts:
    """How many messages a feed (or a tracker) dropped, by kind.

    Attributes:
        malformed: not an observation (:data:`MALFORMED`).
        oversized: longer than the size limit (:data:`OVERSIZED`).
        unknown_id: ``id`` outside the scenario's obstacles (:data:`UNKNOWN_ID`).
        non_finite: NaN or infinity in ``t`` or ``center`` (:data:`NON_FINITE`).
        out_of_order: no newer than the latest of the same obstacle (:data:`OUT_OF_ORDER`).
    """

    malformed: int = 0
    oversized: int = 0
    unknown_id: int = 0
    non_finite: int = 0
    out_of_order: int = 0

    def record(self, kind: str, n: int = 1) -> None:
        """Count ``n`` more drops of ``kind`` (one of :data:`KINDS`)."""
        if kind not in KINDS:
            raise InputError("kind", kind, f"must be one of {', '.join(KINDS)}")
        setattr(self, kind, getattr(self, kind) + validate.count("n", n, minimum=0))

    @property
    def total(self) -> int:
        """Drops of every kind together."""
        return sum(getattr(self, f.name) for f in fields(self))

    def as_dict(self) -> dict[str, int]:
        """``{"malformed": ..., "oversized": ..., "unknown_id": ..., "non_finite": ...,
        "out_of_order": ...}``, ready for JSON."""
        return {kind: int(getattr(self, kind)) for kind in KINDS}

    def __add__(self, other: DropCounts) -> DropCounts:
        if not isinstance(other, DropCounts):
            return NotImplemented
        return DropCounts(**{k: getattr(self, k) + getattr(other, k) for k in KINDS})


__all__ = [
    "KINDS",
    "MALFORMED",
    "MAX_MESSAGE",
    "NON_FINITE",
    "OUT_OF_ORDER",
    "OVERSIZED",
    "UNKNOWN_ID",
    "DropCounts",
    "Dropped",
    "Observation",
    "parse_observation",
]
