"""The exceptions contiplan raises for bad input.

A planning *failure* is never an exception: planners return a result with a status. These
exceptions mean the input itself is wrong, and the command line turns them into exit code 2
with the message alone.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


class ContiplanError(Exception):
    """Base class of every error contiplan raises on purpose."""


class InputError(ContiplanError, ValueError):
    """A value given by the user is wrong.

    The message names the field (or flag) and the value, e.g.
    ``robot.segment_lengths[1] = -5: must be > 0``.
    """

    def __init__(self, field: str, value: object, problem: str) -> None:
        self.field = field
        self.value = value
        self.problem = problem
        super().__init__(self._message())

    def __reduce__(self) -> tuple[object, ...]:
        # Exception pickles as cls(*args), and args holds only the message: rebuild from the
        # parts so the error survives a process pool.
        return (type(self), (self.field, self.value, self.problem))

    def _message(self) -> str:
        return f"{self.field} = {_show(self.value)}: {self.problem}"

    def within(self, prefix: str) -> InputError:
        """The same error with its field path placed under ``prefix``.

        The dataclasses name fields relative to themselves (``radius``); a scenario file
        nests them (``obstacles[2].radius``), so the loader re-raises with the full path.
        """
        return InputError(join_path(prefix, self.field), self.value, self.problem)


class MissingField(InputError):
    """A required field is absent, e.g. ``robot: missing field 'body_radius'``."""

    def __init__(self, table: str, name: str, why: str = "") -> None:
        self.table = table
        self.name = name
        self.why = why
        super().__init__(join_path(table, name), None, "missing field")

    def __reduce__(self) -> tuple[object, ...]:
        return (type(self), (self.table, self.name, self.why))

    def _message(self) -> str:
        why = f" ({self.why})" if self.why else ""
        return f"{self.table or 'scenario'}: missing field {self.name!r}{why}"

    def within(self, prefix: str) -> MissingField:
        """The same error with its table path placed under ``prefix``."""
        return MissingField(join_path(prefix, self.table), self.name, self.why)


class FileFormatError(InputError):
    """A file cannot be read or parsed, e.g. ``a.toml: invalid TOML: ... (at line 3, ...)``."""

    def __init__(self, path: str, problem: str) -> None:
        super().__init__(path, None, problem)

    def __reduce__(self) -> tuple[object, ...]:
        return (type(self), (self.field, self.problem))

    def _message(self) -> str:
        return f"{self.field}: {self.problem}"

    def within(self, prefix: str) -> FileFormatError:
        """A file error has no field path to nest; it is returned unchanged."""
        return self


class MissingFields(MissingField):
    """Several required fields are absent, reported together, e.g. ``missing required
    fields: robot.body_radius, goal.position``."""

    def __init__(self, paths: list[str]) -> None:
        self.paths = list(paths)
        InputError.__init__(self, self.paths[0] if self.paths else "", None, "missing fields")
        self.table, _, self.name = self.field.rpartition(".")
        self.why = ""

    def __reduce__(self) -> tuple[object, ...]:
        return (type(self), (self.paths,))

    def _message(self) -> str:
        return f"missing required fields: {', '.join(self.paths)}"

    def within(self, prefix: str) -> MissingFields:
        """The same error with every path placed under ``prefix``."""
        return MissingFields([join_path(prefix, p) for p in self.paths])


class ContiplanWarning(UserWarning):
    """Base class of the warnings contiplan gives (the command line prints them as
    ``contiplan: warning: <message>`` on stderr)."""


class UnitWarning(ContiplanWarning):
    """A value that is valid but looks like a unit or convention mistake (a body radius
    larger than a segment, a rotation in [x, y, z, w] order)."""


class ScenarioNotFound(ContiplanError, LookupError):
    """A scenario name is neither a readable file nor a built-in scenario."""

    def __init__(self, name: str, builtins: list[str]) -> None:
        self.name = name
        self.builtins = builtins
        super().__init__(
            f"scenario {name!r}: no such file or built-in scenario "
            f"(built-ins: {', '.join(builtins)})"
        )

    def __reduce__(self) -> tuple[object, ...]:
        return (type(self), (self.name, self.builtins))


def _show(value: object) -> str:
    """The value as a message shows it: a long one cut in its middle, so that a file's path
    keeps its name (a deep temporary folder makes paths of well over 80 characters)."""
    text = repr(value) if isinstance(value, str) else str(value)
    limit = 240 if isinstance(value, str) else 80
    if len(text) <= limit:
        return text
    head = limit // 2 - 2
    return text[:head] + "..." + text[len(text) - (limit - head - 3) :]


def join_path(prefix: str, field: str) -> str:
    """``prefix`` and ``field`` as one dotted path: ``robot`` + ``k`` -> ``robot.k``,
    ``start.angles`` + ``[2]`` -> ``start.angles[2]``; an empty part is left out."""
    if not prefix:
        return field
    if not field:
        return prefix
    return prefix + field if field.startswith("[") else f"{prefix}.{field}"


def within(prefix: str, build: Callable[[], T]) -> T:
    """Run ``build`` and re-raise its InputError with field paths under ``prefix`` (a
    table builds its members with their own names; the file nests them)."""
    try:
        return build()
    except InputError as exc:
        raise exc.within(prefix) from None
