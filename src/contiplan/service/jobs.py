"""What a worker computes: a plan, forward or inverse kinematics, a batch of clearances, a
scene's derived data; each answered as the command line's JSON.

A :class:`Job` is checked twice: by :func:`check` in the service's process before it is
queued (so that bad input is answered 422 at once, without a worker), and again when a
worker runs it (:func:`run`), from the same document. A plan's answer is byte for byte what
``contiplan plan --json`` prints for the same scenario, planner, seed, options and margin
(:func:`contiplan.io.records.plan_record`), timings aside.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import threading
import time
import traceback
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from contiplan.bench import precompile
from contiplan.errors import ContiplanError, InputError
from contiplan.io.records import dumps, jsonable, plan_record
from contiplan.io.scenario import Scenario
from contiplan.io.scenario_files import load_scenario, scenario_from_dict
from contiplan.service.config import Limits
from contiplan.service.http import error_body
from contiplan.validate import non_negative

#: What a job may be.
KINDS = ("plan", "fk", "ik", "clearance", "prepare")
#: The built-in scenario a worker plans on before it takes requests.
WARM_SCENARIO = precompile.SCENARIO
#: Where a request's scenario comes from, as errors and records name it.
SOURCE = "<request>"
#: Scenarios each process keeps parsed (:func:`parsed`), and the largest document [bytes of
#: JSON] it keeps.
PARSED_KEPT = 128
PARSED_LARGEST = 64 * 1024


@dataclass(frozen=True)
class Job:
    """One request's work.

    Attributes:
        kind: one of :data:`KINDS`.
        document: the scenario document (files as absolute paths the service chose).
        names: absolute path -> the file name the request gave, to answer in its terms.
        params: the request's other fields (planner, seed, options, margin; angles; ...).
    """

    kind: str
    document: dict[str, Any]
    names: dict[str, str] = field(default_factory=dict)
    params: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Answer:
    """A worker's answer: HTTP status, body (JSON bytes), its compute time [s] and the time
    [s] its request waited for a worker."""

    status: int
    body: bytes
    seconds: float = 0.0
    waited: float = 0.0


def check(job: Job, limits: Limits, time_limit: float) -> Job:
    """Validate a job as its worker will read it; the job with the planner's time limit
    capped at ``time_limit`` [s].

    Raises:
        InputError: the first problem, naming the field and the value.
    """
    scenario = parsed(job.document)
    params = dict(job.params)
    if job.kind == "plan":
        params["options"] = _capped_options(scenario, params, limits, time_limit)
        if params.get("margin") is not None:
            non_negative("margin", params["margin"], "mm")
    elif job.kind in ("fk", "clearance"):
        rows = params["angles"]
        if len(rows) > limits.max_configurations:
            raise InputError(
                "angles",
                f"<{len(rows)} configurations>",
                f"at most {limits.max_configurations} a request",
            )
        for i, row in enumerate(rows):
            scenario.robot.check_configuration(np.asarray(row, dtype=float), f"angles[{i}]")
    elif job.kind == "ik":
        tolerance = params.get("tolerance")
        if tolerance is not None and not (math.isfinite(tolerance) and tolerance > 0):
            raise InputError("tolerance", tolerance, "must be a finite number > 0 [mm]")
    return dataclasses.replace(job, params=params)


def deadline(job: Job, time_limit: float) -> float:
    """How long [s] a worker may take before it is stopped: the planner's limit twice (the
    smoothing and verification come after it) and a minute more (for code a first run has
    to compile)."""
    limit = (job.params.get("options") or {}).get("time_limit", time_limit)
    return 2.0 * float(limit) + 60.0


def run(job: Job) -> Answer:
    """Compute a job (in a worker); bad input is a 422 answer, a failure a 500 one (its
    traceback on the worker's stderr, not in the answer)."""
    started = time.perf_counter()
    try:
        status, body = 200, _compute(job)
    except InputError as exc:
        status, body = 422, error_body(str(exc), exc.field)
    except ContiplanError as exc:
        status, body = 422, error_body(str(exc))
    except MemoryError:
        status, body = 500, error_body("the request needs more memory than the worker has")
    except Exception as exc:  # a bug: answered, reported on stderr, the worker goes on
        traceback.print_exc(file=sys.stderr)
        status, body = (
            500,
            error_body(f"internal error ({type(exc).__name__}); see the service's log"),
        )
    return Answer(status, body, time.perf_counter() - started)


def warm() -> float:
    """Load (or, where the install's cache does not apply, compile) the code requests use,
    so that no request pays for it: every planner without optional packages on
    :data:`WARM_SCENARIO`, BAS-APF's fallback, IK, forward kinematics and clearances
    (:func:`contiplan.bench.precompile.compile_planning`); seconds taken."""
    started = time.perf_counter()
    precompile.compile_planning()
    scenario = load_scenario(WARM_SCENARIO)
    clearances(scenario, [list(scenario.start)])
    return time.perf_counter() - started


def _compute(job: Job) -> bytes:
    import contiplan.pipeline as pipeline

    scenario = parsed(job.document)
    p = job.params
    if job.kind == "plan":
        outcome = pipeline.plan_scenario(
            scenario,
            p.get("planner"),
            p.get("seed"),
            p.get("options") or {},
            margin=p.get("margin"),
        )
        record = plan_record(outcome)
        _rename_files(record["scenario"], job.names)
        return (dumps(record) + "\n").encode()
    if job.kind == "fk":
        rows = p["angles"]
        fields = [f"angles[{i}]" for i in range(len(rows))]
        return _json({"results": pipeline.fk_records(scenario, rows, fields)})
    if job.kind == "clearance":
        return _json(clearances(scenario, p["angles"]))
    if job.kind == "ik":
        return _json(pipeline.ik_record(scenario, p.get("seed"), p.get("tolerance")))
    if job.kind == "prepare":
        from contiplan.planning.problem import Problem

        Problem.from_scenario(scenario)  # packs the model: grids built and kept on disk
        return b"{}"
    raise InputError("kind", job.kind, f"must be one of {', '.join(KINDS)}")


_parsed: OrderedDict[bytes, Scenario] = OrderedDict()
_parsed_lock = threading.Lock()


def parsed(document: dict[str, Any]) -> Scenario:
    """The scenario of a request's document, parsed once per process for documents that
    come again (a lab sends the same scene with new seeds, starts and goals; parsing and
    checking it is a millisecond of every request).

    Documents that name files are parsed every time: a file in ``--data-dir`` may change
    between requests. Scenarios are not changed by what plans on them (the benchmarks plan
    one scenario object many times), so one object serves every request.

    Raises:
        InputError: as :func:`contiplan.io.scenario_files.scenario_from_dict`.
    """
    try:  # json, not orjson: it keeps NaN apart from null, and any integer
        key = json.dumps(document, sort_keys=True, allow_nan=True).encode()
    except (TypeError, ValueError):
        key = b""
    if not key or len(key) > PARSED_LARGEST or b'"file":' in key:
        return scenario_from_dict(document, source=SOURCE)
    with _parsed_lock:
        found = _parsed.get(key)
        if found is not None:
            _parsed.move_to_end(key)
            return found
    scenario = scenario_from_dict(document, source=SOURCE)
    with _parsed_lock:
        _parsed[key] = scenario
        while len(_parsed) > PARSED_KEPT:
            _parsed.popitem(last=False)
    return scenario


def clearances(scenario: Scenario, rows: list[list[float]]) -> dict[str, Any]:
    """Clearance [mm] of each configuration (as ``fk``'s ``clearance_mm``: None without
    obstacles), whether it is free, whether it is within the joint limits."""
    from contiplan.planning.problem import Problem

    robot = scenario.robot
    qs = robot.check_configuration(np.asarray(rows, dtype=float).reshape(-1, robot.dof))
    if len(qs) == 0:
        return {"clearance_mm": [], "free": [], "within_limits": []}
    problem = Problem.from_scenario(scenario)
    values = problem.kernel.evaluate_batch(qs)[:, 2] + problem.margin
    within = np.all((qs >= robot.lower) & (qs <= robot.upper), axis=1)
    finite = np.isfinite(values)
    return {
        "clearance_mm": jsonable(values),
        "free": [bool(v > 0) if f else None for v, f in zip(values, finite, strict=True)],
        "within_limits": within.tolist(),
    }


def _capped_options(
    scenario: Scenario, params: dict[str, Any], limits: Limits, time_limit: float
) -> dict[str, Any]:
    """The request's planner options, checked (whole numbers within the limits), with the
    planner's time limit capped at the service's."""
    from contiplan.pipeline import DEFAULT_PLANNER
    from contiplan.planning.planners import get_planner

    options = dict(params.get("options") or {})
    for key, value in options.items():
        if (
            isinstance(value, int)
            and not isinstance(value, bool)
            and abs(value) > limits.max_count_option
        ):
            raise InputError(
                f"options.{key}", value, f"at most {limits.max_count_option:,} on this service"
            )
    seed = params.get("seed")
    if seed is not None and seed < 0:
        raise InputError("seed", seed, "must be a whole number >= 0")
    table = dict(scenario.planner)
    table_name = table.pop("name", None) or DEFAULT_PLANNER
    table.pop("seed", None)
    name = params.get("planner") or table_name
    spec = get_planner(name)
    made = spec.make_options(table if name == table_name else {}, options)
    asked = getattr(made, "time_limit", None)
    if asked is not None and asked > time_limit:
        options["time_limit"] = time_limit
    return options


def _rename_files(document: dict[str, Any], names: dict[str, str]) -> None:
    """Obstacle files named as the request named them (not where the service keeps them)."""
    for table in document.get("obstacles", []):
        if "file" in table and table["file"] in names:
            table["file"] = names[table["file"]]


def _json(value: Any) -> bytes:
    return dumps(value).encode()
