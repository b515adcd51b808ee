"""The protocol's lines (``docs/protocol.md``): command templates, command lines, the
greeting.

A robot on an insertion stage streams its stage position s [mm] too: the
greeting ends in ``STAGE 1`` and every command carries s after the cable values (default
template :data:`DEFAULT_STAGE_TEMPLATE`), so the first nN values mean what they always
mean. For robots without a stage nothing changes.
"""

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
#: The default command line of a robot on an insertion stage: the stage's s [mm] last.
DEFAULT_STAGE_TEMPLATE = "CMD {seq} {t:.6f} {values} {insertion}"
#: Fields that carry the insertion s: ``s`` (float [mm]) and ``insertion`` (6 decimals).
STAGE_FIELDS = ("s", "insertion")
#: Decimals of the values in ``{values}`` and ``{values_csv}`` (1 nm).
VALUE_DECIMALS = 6
#: Values a stream can carry: length changes or absolute lengths.
VALUE_KINDS = ("changes", "lengths")


def default_template(stage: int = 0) -> str:
    """The default command template: :data:`DEFAULT_TEMPLATE`, or with an insertion stage
    :data:`DEFAULT_STAGE_TEMPLATE`."""
    return DEFAULT_STAGE_TEMPLATE if stage else DEFAULT_TEMPLATE


def template_fields(n_values: int, stage: int = 0) -> list[str]:
    """The fields a command template may use: ``seq`` (int), ``t`` [s] (float), ``values``
    (space-separated, 6 decimals), ``values_csv`` (comma-separated), ``n`` (the count) and
    ``v0`` .. ``v<n-1>`` (floats [mm]); with an insertion stage also ``s`` (float [mm])
    and ``insertion`` (s with 6 decimals)."""
    fields = ["seq", "t", "values", "values_csv", "n", *(f"v{i}" for i in range(n_values))]
    return fields + list(STAGE_FIELDS) if stage else fields


def check_template(template: str, n_values: int, name: str = "template", stage: int = 0) -> None:
    """Raise InputError naming ``name`` unless ``template`` formats a command line.

    Only the fields of :func:`template_fields` are allowed, by name (no positional fields,
    attributes or indexing); the line must be one line of ASCII. With an insertion stage
    (``stage`` = 1) the template must carry s (``{s}`` or ``{insertion}``): a controller
    would otherwise not know where the stage should be.
    """
    allowed = set(template_fields(n_values, stage))
    shown = f"seq, t, values, values_csv, n, v0..v{n_values - 1}"
    if stage:
        shown += ", s, insertion"
    try:
        parsed = list(string.Formatter().parse(template))
    except ValueError as exc:
        raise InputError(name, template, f"is not a format template ({exc})") from None
    for _, field_name, _, _ in parsed:
        if field_name is not None and field_name not in allowed:
            raise InputError(name, template, f"unknown field {{{field_name}}} (fields: {shown})")
    used = {field_name for _, field_name, _, _ in parsed}
    if stage and not used.intersection(STAGE_FIELDS):
        raise InputError(
            name, template, "must carry the insertion stage's s ({insertion} or {s} [mm])"
        )
    try:
        line = command_line(template, 0, 0.0, np.zeros(n_values), 0.0 if stage else None)
    except (KeyError, IndexError, ValueError, TypeError, AttributeError) as exc:
        raise InputError(name, template, f"cannot be formatted ({exc})") from None
    if "\n" in line or "\r" in line or not line.isascii():
        raise InputError(name, template, "must give one line of ASCII text")


def _decimals(value: float) -> str:
    # rounding first, then + 0.0, prints a tiny negative value as 0.000000, not -0.000000
    return f"{round(float(value), VALUE_DECIMALS) + 0.0:.{VALUE_DECIMALS}f}"


def command_line(
    template: str, seq: int, t: float, values: ArrayLike, insertion: float | None = None
) -> str:
    """One command line: ``template`` filled with seq, t [s], the values [mm] and, for a
    robot on an insertion stage, its position s [mm] (fields ``s`` and ``insertion``)."""
    values = np.asarray(values, dtype=float)
    text = [_decimals(v) for v in values]
    fields: dict[str, Any] = {f"v{i}": float(v) for i, v in enumerate(values)}
    fields.update(seq=seq, t=float(t), values=" ".join(text), values_csv=",".join(text))
    fields["n"] = len(values)
    if insertion is not None:
        fields.update(s=float(insertion), insertion=_decimals(insertion))
    return template.format(**fields)


def command_lines(
    times: ArrayLike,
    values: ArrayLike,
    template: str | None = None,
    insertion: ArrayLike | None = None,
) -> list[str]:
    """The command lines of a command trajectory: times (n,) [s], values (n, nN) [mm] and,
    for a robot on an insertion stage, its positions s (n,) [mm]. ``template`` None is
    :func:`default_template`."""
    values = np.atleast_2d(np.asarray(values, dtype=float))
    stage = 0 if insertion is None else 1
    template = default_template(stage) if template is None else template
    check_template(template, values.shape[1], stage=stage)
    when: list[float] = np.asarray(times, dtype=float).reshape(-1).tolist()
    if insertion is None:
        pairs = enumerate(zip(when, values, strict=True))
        return [command_line(template, j, t, v) for j, (t, v) in pairs]
    s: list[float] = np.asarray(insertion, dtype=float).reshape(-1).tolist()
    if len(s) != len(values):
        raise InputError("insertion", len(s), f"needs one s a command ({len(values)})")
    triples = enumerate(zip(when, values, s, strict=True))
    return [command_line(template, j, t, v, si) for j, (t, v, si) in triples]


def greeting(
    n_values: int,
    rate_hz: float,
    count: int,
    kind: str = "changes",
    per_segment: int = 4,
    stage: int = 0,
) -> str:
    """The host's first line: protocol version, number of cables, rate [Hz], command count,
    which values the commands carry, and (only when it is not 4, so that the paper's
    robots' greeting is unchanged) the cables per segment; ``STAGE 1`` at the end for a
    robot on an insertion stage (its commands carry s after the cable values)."""
    line = (
        f"HELLO contiplan {PROTOCOL_VERSION} CABLES {n_values} RATE {rate_hz:.10g} "
        f"COUNT {count} VALUES {kind}"
    )
    if per_segment != 4:
        line += f" PER_SEGMENT {per_segment}"
    return f"{line} STAGE {stage}" if stage else line


def integer(text: str) -> int | None:
    try:
        return int(text)
    except ValueError:
        return None
