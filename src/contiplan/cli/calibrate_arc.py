"""``contiplan calibrate --model arc``: the real-robot model fitted to recordings.

The disk-chain calibration (``--model chain``, the default) fits contiplan's physics model;
``--model arc`` fits constant-curvature segments bent by their cables' tensions, with
friction (:mod:`contiplan.sim.calibration.arc_scenario`): seconds to a minute where the
chain takes hours on a real robot's recording. See docs/calibration.md.

Exit statuses: 0 the fit converged; 1 it did not (stopped at its time limit or evaluation
limit, or a rest pose did not settle): the JSON or the summary is printed, says why, and
nothing is written; 2 bad input.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import click

from contiplan.cli.common import echo_json, step_bar
from contiplan.errors import InputError
from contiplan.io import outputs as files
from contiplan.io.scenario import Scenario
from contiplan.sim.calibration.measurements import Recording

#: Exit status of a fit that did not converge.
EXIT_NOT_CONVERGED = 1


def skip_rows(path: Path, rule: str | None) -> list[bool]:
    """Which rows of a CSV the ``--skip-tips COLUMN=REGEX`` rule leaves unfitted (their
    commands still run): the rows whose COLUMN matches REGEX anywhere. InputError naming the
    option for a malformed rule or a column the file lacks."""
    from contiplan.sim.calibration.measurements import read_table

    label, header, rows, _ = read_table(path)
    if rule is None:
        return [False] * len(rows)
    name, sep, pattern = rule.partition("=")
    if not sep or not name.strip() or not pattern:
        raise InputError("--skip-tips", rule, "must be COLUMN=REGEX")
    try:
        compiled = re.compile(pattern)
    except re.error as exc:
        raise InputError("--skip-tips", pattern, f"not a regular expression: {exc}") from None
    if name.strip() not in header:
        raise InputError("--skip-tips", name, f"{label} has no such column")
    at = header.index(name.strip())
    return [bool(compiled.search(row[at])) if at < len(row) else False for row in rows]


def without_tips(recording: Recording, skipped: Sequence[bool]) -> Recording:
    """The recording with the skipped rows' tips unmeasured (NaN)."""
    import dataclasses

    import numpy as np

    tip = recording.tip.copy()
    tip[np.asarray(skipped[: len(tip)], dtype=bool)] = np.nan
    return dataclasses.replace(recording, tip=tip)


def run_arc(
    scenario: Scenario,
    recordings: Sequence[Recording],
    checks: Sequence[Recording],
    time_limit: float,
    tracker_noise: float | None,
) -> tuple[Scenario, dict[str, Any]]:
    """Fit, with a progress bar on stderr when it is a terminal; the calibrated scenario
    and the JSON record."""
    import dataclasses

    from rich.console import Console

    from contiplan.sim.calibration.arc_scenario import (
        OPTIONS,
        arc_record,
        arc_scenario,
        calibrate_arc,
        groups_of,
    )

    options = dataclasses.replace(OPTIONS, time_limit_s=time_limit)

    def fit(progress: Callable[[str], None] | None) -> Any:
        return calibrate_arc(scenario, recordings, checks, options, progress, tracker_noise)

    if Console(stderr=True).is_terminal:
        with step_bar(options.max_evaluations, 44, transient=True) as step:
            result = fit(step)
    else:
        result = fit(None)
    return arc_scenario(scenario, result), arc_record(result, groups_of(scenario, options))


def finish(record: dict[str, Any], text: str | None, out: str | None, force: bool,
           as_json: bool) -> None:  # fmt: skip
    """Write the calibrated scenario (only for a converged fit), print the record or its
    summary, and exit 1 when the fit did not converge."""
    target = None
    if record["converged"] and out is not None and text is not None:
        target = files.write_text(out, text, "--out", force)
    record["out"] = None if target is None else str(target)
    if as_json:
        echo_json(record)
    else:
        click.echo(summary(record))
    if not record["converged"]:
        click.echo(f"contiplan: error: the fit did not converge ({record['message']}); "
                   "nothing written (--time-limit gives it longer)", err=True)  # fmt: skip
        raise SystemExit(EXIT_NOT_CONVERGED)


def summary(record: dict[str, Any]) -> str:
    """The human-readable summary of an arc calibration."""
    fit, held = record["fit"], record["validation"]
    lines = [f"{record['scenario']}: arc model calibrated from {', '.join(record['files'])} "
             f"in {record['time_s']:.1f} s ({record['message']})"]  # fmt: skip
    for label, part in (("fitted", fit), ("held out", held)):
        if not part:
            continue
        a = part["after"]
        lines.append(f"  tip error, {label:9s} RMS {part['before']['rms_mm']:.2f} -> "
                     f"{a['rms_mm']:.2f} mm (mean offset removed {a['rms_aligned_mm']:.2f}), "
                     f"mean {a['mean_mm']:.2f}, p95 {a['p95_mm']:.2f}, p99 {a['p99_mm']:.2f} mm "
                     f"({a['samples']} samples)")  # fmt: skip
    if record["held_out_p99_mm"] is not None:
        lines.append(f"  margin basis             held-out p99 {record['held_out_p99_mm']:.2f} mm"
                     f" + tracker noise {record['tracker_noise_mm']:.2f} mm")  # fmt: skip
    lines.append("  parameter                          value   std error")
    for name, p in record["parameters"].items():
        mark = "" if p["identifiable"] else "  (not identifiable)"
        lines.append(f"  {name:28s} {p['value']:12.5g} {p['std']:11.3g} {p['unit']}{mark}")
    if record.get("out"):
        lines.append(f"  saved                    {record['out']}")
    return "\n".join(lines)
