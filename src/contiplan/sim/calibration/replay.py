"""Replaying a command file on the physics model: what the model's robot does with the
commands a real one was sent (``contiplan simulate --commands FILE.csv SCENARIO``).

A file in the export convention must come at an even rate (contiplan wrote it so). A
recording read through a recording map comes at whatever times the lab logged its
commands: its commands are run at the physics model's control rate, linearly interpolated
between the recorded ones (a servo moving from one target to the next), and the tip is
reported at the recording's times.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from contiplan.errors import InputError
from contiplan.io.scenario import Scenario
from contiplan.sim.calibration.arc_scenario import predict_tracker
from contiplan.sim.calibration.measurements import Recording, command_configurations
from contiplan.sim.calibration.prediction import Predictor, Samples
from contiplan.sim.calibration.recording_map import RecordingMap, load_recording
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
        at_rest: the model's tip at rest for each of those commands [mm], in the tracker's
            frame (as calibration predicts it: the ``[calibration.arc]`` model when the
            scenario has one, else the physics model's), shape (n, 3).
        notes: what reading the file noticed (:attr:`.Recording.notes`).
    """

    result: SimulationResult
    t: np.ndarray
    tip: np.ndarray
    measured: np.ndarray
    at_rest: np.ndarray
    notes: tuple[str, ...] = ()


def replay(
    scenario: Scenario,
    path: str | os.PathLike[str],
    gravity: bool | None = None,
    physics: Mapping[str, Any] | None = None,
    mapping: RecordingMap | None = None,
) -> Replay:
    """Run the cable commands of a CSV file (the export convention, see
    :mod:`contiplan.sim.calibration.measurements`, or any columns through ``mapping``) on
    the scenario's physics model, at the file's own rate (a mapped recording: at the
    control rate, module docstring).

    Raises:
        InputError: a file that is not a command file of this robot, or (the export
            convention) whose times are not evenly spaced.
    """
    recording = load_recording(path, scenario.robot, False, mapping)
    table = {**scenario.physics, **dict(physics or {})}
    if gravity is False:
        table["gravity"] = [0.0, 0.0, 0.0]
    model = dataclasses.replace(scenario, physics=table)
    if mapping is None:
        commands, rate = _even(recording, os.fspath(path))
    else:
        commands, rate = even_commands(model, recording)
    options = physics_options(model, gravity, rate)
    result = simulate(scenario, commands, options)
    rows = np.flatnonzero(result.moving)
    t = recording.t - recording.t[0]
    if mapping is None:
        rows = rows[: len(t)]
        tip = result.tip[rows]
        t = recording.t[: len(rows)]
    else:
        times = result.t[rows]
        t = t[t <= times[-1] + 1e-9]
        tip = np.column_stack([np.interp(t, times, result.tip[rows, k]) for k in range(3)])
    n = len(t)
    if scenario.calibration is not None and scenario.calibration.arc is not None:
        at_rest = predict_tracker(scenario, recording.changes[:n])  # as calibrate --model arc
    else:
        samples = Samples(recording.changes[:n], recording.angles[:n])
        at_rest = Predictor(model, (), samples).tips(np.empty(0))
    return Replay(result, t, tip, recording.tip[:n], at_rest, recording.notes)


def _even(recording: Recording, label: str) -> tuple[CableCommands, float | None]:
    """The file's commands as they are, at its rate (InputError if it is not even)."""
    t = recording.t
    rate = None
    if len(t) > 1:
        steps = np.diff(t)
        period = float(np.median(steps))
        off = np.abs(steps - period).max()
        if off > SPACING_TOLERANCE * period + 1e-12:
            bad = int(np.argmax(np.abs(steps - period))) + 1
            raise InputError(f"{label}: t_s", float(t[bad]),
                             f"commands must come evenly (one every {period:g} s)")  # fmt: skip
        rate = 1.0 / period
    return CableCommands(t - t[0], recording.changes, recording.angles, "file"), rate


def even_commands(scenario: Scenario, recording: Recording) -> tuple[CableCommands, float]:
    """A recording's commands at the scenario's control rate [Hz] (returned too), linearly
    interpolated between its rows at their own times (from the first row's): a recording
    logged at uneven times runs as it ran, gaps included."""
    rate = physics_options(scenario).control_rate
    t = recording.t - recording.t[0]
    grid = np.arange(0.0, t[-1] + 0.5 / rate, 1.0 / rate)
    changes = np.column_stack([np.interp(grid, t, recording.changes[:, c])
                               for c in range(recording.changes.shape[1])])  # fmt: skip
    lift = recording.angles[:, : scenario.robot.stage]
    insertion = None
    if scenario.robot.stage:
        insertion = np.interp(grid, t, lift[:, 0])
    angles = command_configurations(scenario.robot, changes, insertion)
    return CableCommands(grid, changes, angles, "file"), rate


def replay_record(scenario: Scenario, done: Replay) -> dict[str, Any]:
    """The JSON object of ``simulate --commands``: the simulation's summary, ``executed``
    {``t`` (the file's times, from its first row for a mapped recording), ``tip`` (base
    frame), ``tip_tracker`` (in the tracker's frame: the scenario's ``[calibration]`` base
    pose applied, ``tip`` without one; also as ``tracker_tip`` when there is one),
    ``quasi_static_tip_tracker`` (the model at rest for each command, tracker's frame)},
    and with measured tips in the file ``measured`` {``samples``, ``rms_error_mm``,
    ``max_error_mm``, ``rms_aligned_mm``, and the same of the model at rest}: the model
    against the recording, in the tracker's frame."""
    seen = done.tip
    if scenario.calibration is not None:
        seen = scenario.calibration.to_measuring(done.tip)
    executed: dict[str, Any] = {"t": done.t.tolist(), "tip": done.tip.tolist(),
                                "tip_tracker": seen.tolist(),
                                "quasi_static_tip_tracker": done.at_rest.tolist()}  # fmt: skip
    if scenario.calibration is not None:
        executed["tracker_tip"] = seen.tolist()
    record: dict[str, Any] = {**done.result.summary(), "executed": executed}
    measured = np.all(np.isfinite(done.measured), axis=1)
    if np.any(measured):
        moving = _errors(seen[measured] - done.measured[measured])
        resting = _errors(done.at_rest[measured] - done.measured[measured])
        record["measured"] = {"samples": int(measured.sum()), **moving,
                              **{f"quasi_static_{k}": v for k, v in resting.items()}}  # fmt: skip
    return record


def _errors(gap: np.ndarray) -> dict[str, float]:
    """RMS and max of the rows' norms of ``gap`` (n, 3) [mm], and the RMS with its mean
    removed (the mean offset between prediction and measurement)."""
    error = np.linalg.norm(gap, axis=1)
    aligned = np.linalg.norm(gap - gap.mean(axis=0), axis=1)
    return {"rms_error_mm": float(np.sqrt(np.mean(error**2))),
            "max_error_mm": float(error.max()),
            "rms_aligned_mm": float(np.sqrt(np.mean(aligned**2)))}  # fmt: skip
