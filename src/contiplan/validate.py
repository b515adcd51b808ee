"""Checking numbers with units: one helper for every "finite and > 0" in the project.

Each raises :class:`~contiplan.errors.InputError` naming the field and the value, with the
unit in the message (``--rate = -1.0: must be a finite number > 0 [Hz]``), and returns the
value as a float (or int) when it passes.

Two checks catch the commonest unit mistakes: :func:`angle` refuses an angle beyond one turn
(+-2 pi rad: degrees given for radians) and :func:`length` a robot length below
:data:`SMALLEST_LENGTH_MM` (metres given for millimetres). :func:`configuration_angles`
applies the first to a configuration, a bend direction being allowed a second turn;
:func:`quaternion_order_hint` recognises a rotation written [x, y, z, w] instead of
[w, x, y, z].
"""

from __future__ import annotations

import math

import numpy as np

from contiplan.errors import InputError


def number(
    name: str,
    value: object,
    unit: str = "",
    minimum: float | None = None,
    strict: bool = True,
    allow_none: bool = False,
) -> float | None:
    """``value`` as a finite float, above ``minimum`` (``strict``) or at least it.

    Args:
        name: the field's name in the message (``planner.step0``, ``--rate``).
        value: what was given; booleans and strings are not numbers.
        unit: the unit shown in the message (``"mm"``, ``"s"``, ``"Hz"``), or none.
        minimum: the bound, or None for any finite number.
        strict: ``value > minimum`` when True, ``value >= minimum`` when False.
        allow_none: None passes through (an optional setting left unset).
    """
    if value is None and allow_none:
        return None
    if minimum is None:
        wanted = "a finite number"
    else:
        wanted = f"a finite number {'>' if strict else '>='} {minimum:g}"
    problem = f"must be {wanted}" + (f" [{unit}]" if unit else "")
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | float | np.number):
        raise InputError(name, value, problem)
    v = float(value)
    if not math.isfinite(v) or (minimum is not None and (v <= minimum if strict else v < minimum)):
        raise InputError(name, value, problem)
    return v


def positive(name: str, value: object, unit: str = "") -> float:
    """``value`` as a finite float > 0 [unit]."""
    out = number(name, value, unit, 0.0, strict=True)
    assert out is not None
    return out


def non_negative(name: str, value: object, unit: str = "") -> float:
    """``value`` as a finite float >= 0 [unit]."""
    out = number(name, value, unit, 0.0, strict=False)
    assert out is not None
    return out


#: An angle [rad] beyond one turn either way is taken for degrees given as radians.
FULL_TURN = 2.0 * math.pi
#: A robot length [mm] below this is taken for metres given as millimetres.
SMALLEST_LENGTH_MM = 1.0
#: What a message adds for an angle beyond one turn.
DEGREES_HINT = "angles are in radians: did you give degrees?"
#: What a message adds for a length in metres.
METRES_HINT = "lengths are in millimetres: did you give metres?"


def angle(name: str, value: object, turns: int = 1) -> float:
    """``value`` as a finite angle [rad] within ``turns`` full turns either way,
    ``|value| <= turns 2 pi``; beyond it the message says radians and asks whether degrees
    were given. (A bend direction may turn twice: see :func:`configuration_angles`.)"""
    v = number(name, value, "rad")
    assert v is not None
    if abs(v) > turns * FULL_TURN + 1e-9:
        bound, words = ("2π", "one turn") if turns == 1 else (f"{2 * turns}π", f"{turns} turns")
        raise InputError(name, value, f"is beyond ±{bound} rad ({words}): {DEGREES_HINT}")
    return v


#: Full turns a bend angle beta and a bend direction gamma may make either way: a bend
#: beyond one turn is not a robot's, while a bending plane may turn on through a second turn
#: (follow-the-leader deployments along a 3-D curve let gamma run continuously).
BEND_TURNS, DIRECTION_TURNS = 1, 2


def configuration_angles(name: str, values: object, first: int = 0) -> None:
    """Check the angles of a configuration or of joint limits: ``values[first:]`` are
    ``beta_1, gamma_1, beta_2, ...`` [rad] (``first`` skips an insertion stage's s [mm]);
    each beta within one turn, each gamma within two (:data:`DIRECTION_TURNS`). InputError
    naming ``name[j]`` otherwise."""
    items = list(values)  # type: ignore[call-overload]
    for j in range(first, len(items)):
        turns = BEND_TURNS if (j - first) % 2 == 0 else DIRECTION_TURNS
        angle(f"{name}[{j}]", items[j], turns)


def length(name: str, value: object) -> float:
    """``value`` as a finite robot length [mm] of at least :data:`SMALLEST_LENGTH_MM`; below
    it the message says millimetres and asks whether metres were given."""
    v = positive(name, value, "mm")
    if v < SMALLEST_LENGTH_MM:
        raise InputError(name, value, f"is below {SMALLEST_LENGTH_MM:g} mm: {METRES_HINT}")
    return v


def quaternion_order_hint(values: object) -> str | None:
    """A hint when a rotation given as [w, x, y, z] looks like [x, y, z, w]: w about 0 and
    the last component about +-1 (the identity written x, y, z, w, which read w, x, y, z is
    a half turn about z); None otherwise. The check is a heuristic: such a quaternion is a
    valid half turn, so callers warn rather than refuse."""
    try:
        w, x, y, z = (float(v) for v in values)  # type: ignore[attr-defined]
    except (TypeError, ValueError):
        return None
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if norm == 0.0 or not math.isfinite(norm):
        return None
    if abs(w / norm) < 1e-6 and abs(abs(z / norm) - 1.0) < 1e-6:
        return ("a rotation is a unit quaternion [w, x, y, z]; this one is a half turn about "
                "z: did you give [x, y, z, w]? (the identity is [1, 0, 0, 0])")  # fmt: skip
    return None


def count(name: str, value: object, minimum: int = 1) -> int:
    """``value`` as a whole number >= ``minimum`` (booleans are not counts)."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
        raise InputError(name, value, f"must be a whole number >= {minimum}")
    if value < minimum:
        raise InputError(name, value, f"must be a whole number >= {minimum}")
    return int(value)


def vector(name: str, values: object, size: int | None = None) -> tuple[float, ...]:
    """``values`` as finite floats (``size`` of them, when given); InputError naming ``name``
    (or ``name[i]``)."""
    wanted = "a list of numbers" if size is None else f"a list of {size} numbers"
    if isinstance(values, str | bytes | dict) or not hasattr(values, "__iter__"):
        raise InputError(name, values, f"must be {wanted}")
    items = list(values)
    if size is not None and len(items) != size:
        raise InputError(name, items, f"must be {wanted}, not {len(items)}")
    out = []
    for i, v in enumerate(items):
        if isinstance(v, bool | np.bool_) or not isinstance(v, int | float | np.number):
            raise InputError(f"{name}[{i}]", v, "must be a number")
        if not math.isfinite(float(v)):
            raise InputError(f"{name}[{i}]", float(v), "must be finite")
        out.append(float(v))
    return tuple(out)
