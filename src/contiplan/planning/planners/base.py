"""What every planner shares: the interface, option validation, the registry's entries."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

import contiplan.validate as validate
from contiplan.errors import InputError
from contiplan.planning.problem import PlanResult, Problem


class PlanFunction(Protocol):
    def __call__(self, problem: Problem, options: Any, rng: np.random.Generator) -> PlanResult: ...


@dataclass(frozen=True)
class PlannerSpec:
    """A planner as the registry knows it.

    Attributes:
        name: the name on the command line (``bas-apf``).
        summary: one line for listings.
        options: the frozen options dataclass.
        plan: ``plan(problem, options, rng) -> PlanResult``.
        defaults: option values that differ from the dataclass defaults for this name
            (``bas-apf-paper`` is BAS-APF with ``mode="paper"``).
        warm: ``warm(problem)`` loads the planner's compiled code before a clock starts;
            None when its first run does that itself.
        shortcut: whether the pipeline may shortcut the planner's path before smoothing;
            False when the path itself is the point (a follow-the-leader deployment, whose
            body must follow the tip's trace between the waypoints too).
    """

    name: str
    summary: str
    options: type
    plan: PlanFunction
    defaults: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    warm: Callable[[Problem], None] | None = None
    shortcut: bool = True

    def make_options(self, *layers: Mapping[str, Any]) -> Any:
        """Options from the defaults overridden by each mapping in turn (file, then CLI).

        Raises InputError naming ``planner.<option>`` for unknown options or bad values.
        """
        fields = {f.name: f for f in dataclasses.fields(self.options)}
        values: dict[str, Any] = dict(self.defaults)
        for layer in layers:
            for key, value in layer.items():
                if key not in fields:
                    raise InputError(
                        f"planner.{key}",
                        value,
                        f"unknown option of {self.name} (options: {', '.join(fields)})",
                    )
                values[key] = _coerce(key, value, fields[key].default)
        return self.options(**values)


def _coerce(key: str, value: Any, default: Any) -> Any:
    """value converted to the type of the option's default; InputError if it cannot be."""
    kind = type(default)
    if kind is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in ("true", "false"):
            return value.lower() == "true"
        raise InputError(f"planner.{key}", value, "must be true or false")
    if kind in (int, float):
        if isinstance(value, bool):
            raise InputError(f"planner.{key}", value, f"must be a number ({kind.__name__})")
        try:
            number = float(value)
        except (TypeError, ValueError):
            raise InputError(f"planner.{key}", value, "must be a number") from None
        if kind is int:
            if not number.is_integer():
                raise InputError(f"planner.{key}", value, "must be a whole number")
            return int(number)
        return number
    return value


def check_options(
    options: Any,
    positive: Iterable[str] = (),
    counts: Iterable[str] = (),
    non_negative: Iterable[str] = (),
    non_negative_numbers: Iterable[str] = (),
    choices: Mapping[str, Iterable[str]] | None = None,
) -> None:
    """Validate an options dataclass; raises InputError naming ``planner.<field>``."""
    for name in positive:
        validate.positive(f"planner.{name}", getattr(options, name))
    for name in counts:
        value = getattr(options, name)
        if not (_is_int(value) and value >= 1):
            raise InputError(f"planner.{name}", value, "must be a whole number >= 1")
    for name in non_negative:
        value = getattr(options, name)
        if not (_is_int(value) and value >= 0):
            raise InputError(f"planner.{name}", value, "must be a whole number >= 0")
    for name in non_negative_numbers:
        validate.non_negative(f"planner.{name}", getattr(options, name))
    for name, allowed in (choices or {}).items():
        value = getattr(options, name)
        allowed = tuple(allowed)
        if value not in allowed:
            raise InputError(f"planner.{name}", value, f"must be one of {', '.join(allowed)}")


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


#: Wall time [s] a compiled chunk of iterations should take: the time limit is checked
#: between chunks, so it is kept to about this much whatever an iteration costs.
CHUNK_SECONDS = 0.02


def run_chunked(step: Callable[[int], bool], time_limit: float) -> float:
    """Call ``step(n)`` — run up to n more iterations, True when the run is over — until the
    run is over or ``time_limit`` [s] has passed; returns the elapsed wall time [s].

    Chunks are sized from the measured cost of an iteration so that the limit is overrun
    by at most about CHUNK_SECONDS (or one iteration, if one takes longer). The size of the
    chunks does not change the result: the compiled loops resume where they stopped.
    """
    started = time.perf_counter()
    chunk = 8
    while True:
        before = time.perf_counter()
        over = step(chunk)
        now = time.perf_counter()
        elapsed = now - started
        if over or elapsed > time_limit:
            return elapsed
        per_iteration = max((now - before) / chunk, 1e-9)
        budget = min(CHUNK_SECONDS, time_limit - elapsed)
        chunk = int(min(max(budget / per_iteration, 1), 4096))
