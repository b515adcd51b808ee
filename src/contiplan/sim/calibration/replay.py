"""Replaying a command file on the physics model: what the model's robot does with the
commands a real one was sent (``contiplan simulate --commands FILE.csv SCENARIO``)."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from contiplan.errors import InputError
from contiplan.io.scenario import Scenario
from contiplan.sim.calibration.measurements import read_recording
from contiplan.sim.run import CableCommands, SimulationResult, physics_options, simulate

#: Command times may stray this much (relative to the period) from an even spacing.
SPACING_TOLERANCE = 1e-6


@dataclasses.dataclass(frozen=True)
class Replay:
    """A command file run on the physics model.

    Attributes:
        result: the simulation (its samples include the settling before and the hold after).
        t: the file's command times [s], shape (n,).
        tip: the executed tip at those times [mm], base frame, shape (n, 3).
        measured: the file's measured tip [mm] (NaN where none), shape (n, 3).
    """

    result: SimulationResult
    t: np.ndarray
    tip: np.ndarray
    measured: np.ndarray


def replay(
    scenario: Scenario,
    path: str | os.PathLike[str],
    gravity: bool | None = None,
    physics: Mapping[str, Any] | None = None,
) -> Replay:
    """Run the cable commands of a CSV file (the export convention, see
    :mod:`contiplan.sim.calibration.measurements`) on the scenario's physics model, at the
    file's own rate.

    Raises:
        InputError: a file that is not a command file of this robot, or whose times are not
            evenly spaced.
    """
    recording = read_recording(path, scenario.robot, tips=False)
    t = recording.t
    label = os.fspath(path)
    if len(t) > 1:
        steps = np.diff(t)
        period = float(np.median(steps))
        off = np.abs(steps - period).max()
        if off > SPACING_TOLERANCE * period + 1e-12:
            bad = int(np.argmax(np.abs(steps - period))) + 1
            raise InputError(f"{label}: t_s", float(t[bad]),
                             f"commands must come evenly (one every {period:g} s)")  # fmt: skip
        rate = 1.0 / period
    else:
        rate = None
    table = {**scenario.physics, **dict(physics or {})}
    options = physics_options(dataclasses.replace(scenario, physics=table), gravity, rate)
    commands = CableCommands(t - t[0], recording.changes, recording.angles, "file")
    result = simulate(scenario, commands, options)
    rows = np.flatnonzero(result.moving)[: len(t)]
    tip = result.tip[rows]
    return Replay(result, t[: len(rows)], tip, recording.tip[: len(rows)])


def replay_record(scenario: Scenario, done: Replay) -> dict[str, Any]:
    """The JSON object of ``simulate --commands``: the simulation's summary, ``executed``
    {``t`` (the file's times), ``tip`` (base frame); ``tracker_tip`` too when the scenario
    has a ``[calibration]`` table}, and with measured tips in the file ``measured``
    {``samples``, ``rms_error_mm``, ``max_error_mm``}: the model against the recording, in
    the tracker's frame (the base frame without a ``[calibration]`` table)."""
    executed: dict[str, Any] = {"t": done.t.tolist(), "tip": done.tip.tolist()}
    seen = done.tip
    if scenario.calibration is not None:
        seen = scenario.calibration.to_measuring(done.tip)
        executed["tracker_tip"] = seen.tolist()
    record: dict[str, Any] = {**done.result.summary(), "executed": executed}
    measured = np.all(np.isfinite(done.measured), axis=1)
    if np.any(measured):
        error = np.linalg.norm(seen[measured] - done.measured[measured], axis=1)
        record["measured"] = {"samples": int(measured.sum()),
                              "rms_error_mm": float(np.sqrt(np.mean(error**2))),
                              "max_error_mm": float(error.max())}  # fmt: skip
    return record
