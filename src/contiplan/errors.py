"""The exceptions contiplan raises for bad input.

A planning *failure* is never an exception: planners return a result with a status. These
exceptions mean the input itself is wrong, and the command line turns them into exit code 2
with the message alone.
"""

from __future__ import annotations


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
        super().__init__(f"{field} = {_show(value)}: {problem}")


class ScenarioNotFound(ContiplanError, LookupError):
    """A scenario name is neither a readable file nor a built-in scenario."""

    def __init__(self, name: str, builtins: list[str]) -> None:
        self.name = name
        self.builtins = builtins
        super().__init__(
            f"scenario {name!r}: no such file or built-in scenario "
            f"(built-ins: {', '.join(builtins)})"
        )


def _show(value: object) -> str:
    text = repr(value) if isinstance(value, str) else str(value)
    return text if len(text) <= 80 else text[:77] + "..."
