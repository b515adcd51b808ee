"""Saving a simulated execution: its JSON and figures in one folder, written atomically."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from contiplan.io import outputs as files
from contiplan.io.records import jsonable
from contiplan.sim.run import SimulationResult

#: The result's file in the folder (the same object as ``simulate --json``, with all series).
RESULT_FILE = "simulate.json"


def result_record(result: SimulationResult, series: str = "tip") -> dict[str, Any]:
    """The JSON object of a simulation: :meth:`SimulationResult.summary` and its series.

    Args:
        result: the simulation.
        series: ``"tip"`` adds ``series`` with ``t``, ``planned_tip``, ``tip``, ``error`` and
            ``in_contact``; ``"all"`` adds disk centres, cable changes and tensions too;
            ``"none"`` adds nothing.
    """
    record = result.summary()
    if series == "none":
        return record
    full = result.series()
    if series == "tip":
        full = {k: full[k] for k in ("t", "planned_tip", "tip", "error", "in_contact")}
    return {**record, "series": full}


def write_simulation_files(
    result: SimulationResult, folder: str | os.PathLike[str], extra: dict[str, Any] | None = None
) -> list[Path]:
    """Write ``simulate.json`` (all series) and the figures (PNG) into an existing folder
    (``stage.png`` too for a robot on an insertion stage).

    Not atomic by itself: :func:`write_simulation_report` wraps it, and a report that is
    being built in a temporary folder (``contiplan demo``) can call it directly.

    Args:
        result: the simulation.
        folder: the folder, which must exist.
        extra: more keys for ``simulate.json`` (e.g. the plan file it came from).

    Returns:
        The files written.
    """
    from contiplan.sim.figures import FIGURES, STAGE_FIGURES, pyplot

    folder = Path(folder)
    plt = pyplot()
    record = {**result_record(result, "all"), **(extra or {})}
    path = folder / RESULT_FILE
    path.write_text(json.dumps(jsonable(record), allow_nan=False) + "\n", encoding="utf-8")
    written = [path]
    figures = {**FIGURES, **(STAGE_FIGURES if result.staged else {})}
    for name, draw in figures.items():
        fig = draw(result)
        try:
            fig.savefig(folder / name, dpi=120)
        finally:
            plt.close(fig)
        written.append(folder / name)
    return written


def write_simulation_report(
    result: SimulationResult,
    out: str | os.PathLike[str],
    extra: dict[str, Any] | None = None,
    force: bool = False,
) -> Path:
    """Write the files of :func:`write_simulation_files` and the manifest to the folder
    ``out``, atomically (:func:`contiplan.io.outputs.atomic_folder`: built beside it and renamed
    into place; an existing folder is replaced only if it is empty or contiplan's, or with
    ``force``).

    Returns:
        The folder's absolute path.
    """
    with files.atomic_folder(out, files.manifest("simulation"), "--out", force) as building:
        write_simulation_files(result, building, extra)
    return Path(out).absolute()
