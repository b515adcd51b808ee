"""The protocol's lines (``docs/protocol.md``): command templates, command lines, the
greeting."""

from __future__ import annotations

import string
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from contiplan.errors import InputError

#: Version number in the greeting; a controller refuses versions it does not speak.
PROTOCOL_VERSION = 1
#: The default command line: sequence number, time [s], the nN values [mm].
DEFAULT_TEMPLATE = "CMD {seq} {t:.6f} {values}"
#: Decimals of the values in ``{values}`` and ``{values_csv}`` (1 nm).
VALUE_DECIMALS = 6
#: Values a stream can carry: length changes (SPEC §3) or absolute lengths.
VALUE_KINDS = ("changes", "lengths")


def template_fields(n_values: int) -> list[str]:
    """The fields a command template may use: ``seq`` (int), ``t`` [s] (float), ``values``
    (space-separated, 6 decimals), ``values_csv`` (comma-separated), ``n`` (the count) and
    ``v0`` .. ``v<n-1>`` (floats [mm])."""
    return ["seq", "t", "values", "values_csv", "n", *(f"v{i}" for i in range(n_values))]


def check_template(template: str, n_values: int, name: str = "template") -> None:
    """Raise InputError naming ``name`` unless ``template`` formats a command line.

    Only the fields of :func:`template_fields` are allowed, by name (no positional fields,
    attributes or indexing); the line must be one line of ASCII.
    """
    allowed = set(template_fields(n_values))
    shown = f"seq, t, values, values_csv, n, v0..v{n_values - 1}"
    try:
        parsed = list(string.Formatter().parse(template))
    except ValueError as exc:
        raise InputError(name, template, f"is not a format template ({exc})") from None
    for _, field_name, _, _ in parsed:
        if field_name is not None and field_name not in allowed:
            raise InputError(name, template, f"unknown field {{{field_name}}} (fields: {shown})")
    try:
        line = command_line(template, 0, 0.0, np.zeros(n_values))
    except (KeyError, IndexError, ValueError, TypeError, AttributeError) as exc:
        raise InputError(name, template, f"cannot be formatted ({exc})") from None
    if "\n" in line or "\r" in line or not line.isascii():
        raise InputError(name, template, "must give one line of ASCII text")


def command_line(template: str, seq: int, t: float, values: ArrayLike) -> str:
    """One command line: ``template`` filled with seq, t [s] and the values [mm]."""
    values = np.asarray(values, dtype=float)
    # rounding first, then + 0.0, prints a tiny negative value as 0.000000, not -0.000000
    text = [f"{round(float(v), VALUE_DECIMALS) + 0.0:.{VALUE_DECIMALS}f}" for v in values]
    fields: dict[str, Any] = {f"v{i}": float(v) for i, v in enumerate(values)}
    fields.update(seq=seq, t=float(t), values=" ".join(text), values_csv=",".join(text))
    fields["n"] = len(values)
    return template.format(**fields)


def command_lines(
    times: ArrayLike, values: ArrayLike, template: str = DEFAULT_TEMPLATE
) -> list[str]:
    """The command lines of a command trajectory: times (n,) [s], values (n, nN) [mm]."""
    values = np.atleast_2d(np.asarray(values, dtype=float))
    check_template(template, values.shape[1])
    pairs = enumerate(zip(np.asarray(times, dtype=float).tolist(), values, strict=True))
    return [command_line(template, j, t, v) for j, (t, v) in pairs]


def greeting(
    n_values: int, rate_hz: float, count: int, kind: str = "changes", per_segment: int = 4
) -> str:
    """The host's first line: protocol version, number of cables, rate [Hz], command count,
    which values the commands carry, and (only when it is not 4, so that the paper's
    robots' greeting is unchanged) the cables per segment."""
    line = (
        f"HELLO contiplan {PROTOCOL_VERSION} CABLES {n_values} RATE {rate_hz:.10g} "
        f"COUNT {count} VALUES {kind}"
    )
    return line if per_segment == 4 else f"{line} PER_SEGMENT {per_segment}"


def integer(text: str) -> int | None:
    try:
        return int(text)
    except ValueError:
        return None
