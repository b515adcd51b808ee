"""TOML text of a scenario document.

The standard library reads TOML but does not write it. A scenario is plain tables of
numbers, strings and lists, so forty lines cover it; that is cheaper than a dependency.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from typing import Any

import numpy as np

from contiplan.errors import InputError, join_path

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
