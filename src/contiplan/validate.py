"""Checking numbers with units: one helper for every "finite and > 0" in the project.

Each raises :class:`~contiplan.errors.InputError` naming the field and the value, with the
unit in the message (``--rate = -1.0: must be a finite number > 0 [Hz]``), and returns the
value as a float (or int) when it passes.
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
