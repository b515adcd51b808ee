"""Benchmark runs in OMPL's benchmark log format, for Planner Arena and OMPL's own tools.

OMPL's ``ompl_benchmark_statistics`` turns such a log into the SQLite database that Planner
Arena (plannerarena.org) reads, so contiplan's runs can sit next to a user's OMPL runs. The
whole suite is one experiment; each run is one (scenario, seed) of a planner, with the
properties a user gets from ``contiplan plan``:

* ``time REAL``: planning, smoothing and verification [s] (OMPL's own column for the time
  of a run; planning alone is ``planning time REAL``);
* ``solved BOOLEAN``: a verified trajectory reached the goal; ``correct solution
  BOOLEAN``: and it passed the benchmark's re-verification;
* ``status ENUM``: how the planner's run ended (the enum ``status`` in the log's header);
* ``solution length REAL``: the joint-space length of the path [rad], OMPL's metric;
  ``tip path length REAL`` [mm] along the returned trajectory; ``solution clearance REAL``
  [mm]; ``iterations INTEGER``; ``problem INTEGER``: the scenario's index in the suite.

Lengths and clearances are empty (NULL) for runs that were not solved.
"""

from __future__ import annotations

import platform
import socket
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from typing import Any

from contiplan.planning.problem import Status

#: The per-run properties, in column order: (name, type, key of the run record).
PROPERTIES: tuple[tuple[str, str, str], ...] = (
    ("time", "REAL", "total_time_s"),
    ("planning time", "REAL", "planning_time_s"),
    ("smoothing time", "REAL", "smoothing_time_s"),
    ("solved", "BOOLEAN", "status"),
    ("correct solution", "BOOLEAN", "wrong_answer"),
    ("status", "ENUM", "outcome"),
    ("solution length", "REAL", "joint_path_rad"),
    ("tip path length", "REAL", "tip_path_mm"),
    ("solution clearance", "REAL", "min_clearance_mm"),
    ("iterations", "INTEGER", "iterations"),
    ("problem", "INTEGER", "scenario"),
)

#: The ``status`` enum: contiplan's outcomes, with "error" for runs that did not run.
STATUSES: tuple[str, ...] = (*(str(s) for s in Status), "error")


def render(
    record: Mapping[str, Any],
    planners: Sequence[str],
    scenarios: Sequence[str],
    version: str,
    time_limit: float,
    total_time: float,
) -> str:
    """The log text of a ``bench`` record (:func:`contiplan.bench.runs.bench_record`).

    Args:
        record: the benchmark's record (its ``runs``).
        planners: the planners, in order.
        scenarios: the suite's scenario names, in order (``problem`` is an index into it).
        version: contiplan's version.
        time_limit: the planners' time budget per run [s].
        total_time: wall time the benchmark took [s].
    """
    index = {name: i for i, name in enumerate(scenarios)}
    runs = record["runs"]
    per_planner = {p: [r for r in runs if r["planner"] == p] for p in planners}
    counts = {len(v) for v in per_planner.values()}
    lines = [
        f"contiplan version {version}",
        f"Experiment {_token(str(record['suite']))}",
        "2 experiment properties",
        f"suite VARCHAR(256) = {_token(str(record['suite']))}",
        f"seeds INTEGER = {int(record['seeds'])}",
        f"Running on {_token(socket.gethostname())}",
        f"Starting at {datetime.now(UTC).strftime('%Y-%m-%d %H:%M:%S')}",
        "<<<|",
        f"contiplan bench {record['suite']}: {len(scenarios)} scenarios x {record['seeds']} "
        "seeds; a run is plan + smooth + verify",
        "|>>>",
        "<<<|",
        f"{platform.machine()} {platform.processor() or platform.platform()}",
        "|>>>",
        "0 is the random seed",
        f"{time_limit:g} seconds per run",
        "0 MB per run",
    ]
    if len(counts) == 1:
        lines.append(f"{counts.pop()} runs per planner")
    lines += [
        f"{total_time!r} seconds spent to collect the data",
        "1 enum type",
        "status|" + "|".join(STATUSES),
        f"{len(planners)} planners",
    ]
    for planner in planners:
        lines += [
            f"contiplan_{planner}",
            "0 common properties",
            f"{len(PROPERTIES)} properties for each run",
            *(f"{name} {kind}" for name, kind, _ in PROPERTIES),
            f"{len(per_planner[planner])} runs",
            *("".join(f"{value}; " for value in _values(run, index))
              for run in per_planner[planner]),
            ".",
        ]  # fmt: skip
    return "\n".join(lines) + "\n"


def _values(run: Mapping[str, Any], index: Mapping[str, int]) -> list[str]:
    solved = run["status"] == "reached" and not run["wrong_answer"]
    outcome = "error" if run.get("error") else (run.get("outcome") or "error")
    out = []
    for name, _, key in PROPERTIES:
        if name == "solved":
            out.append(str(int(run["status"] == "reached")))
        elif name == "correct solution":
            out.append(str(int(solved)))
        elif name == "status":
            out.append(str(STATUSES.index(outcome) if outcome in STATUSES else len(STATUSES) - 1))
        elif name == "problem":
            out.append(str(index.get(run["scenario"], -1)))
        else:
            value = run.get(key)
            shown = solved or name not in ("solution length", "tip path length",
                                           "solution clearance")  # fmt: skip
            out.append("" if value is None or not shown else repr(value))
    return out


def _token(text: str) -> str:
    """``text`` as one whitespace-free token (the log's header lines are split on spaces)."""
    return "_".join(text.split()) or "-"
