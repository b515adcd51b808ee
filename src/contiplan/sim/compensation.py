"""Gravity compensation: cable commands under which the executed robot follows the plan
(the method and its assumptions in docs/compensation.md).

:func:`compensate` (``simulate --compensate``, ``export --compensate``) works in two steps:

1. Statics, about HOLDING_RATE times a second along the plan: the tensions that hold the
   planned configuration under gravity (:func:`contiplan.sim.statics.holding_tensions`)
   give each command the cables' extra stretch (and a cable's known slack, ``[physics]
   cable_slack``, is taken up: its command is that much shorter); what those tensions
   cannot balance (gravity bends a segment unevenly, its cables bend it evenly) makes the
   chain sag, and the linearised statics (:func:`contiplan.sim.statics.command_response`)
   give the change of the commands that best undoes the sag, the tip weighted most.
2. Learning: the plan is run on the model, the disks' measured error after each command is
   turned into a command correction with the same linearised response, and the run is
   repeated, a few times, keeping the best.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicSpline

from contiplan.io.scenario import Scenario
from contiplan.sim.model import RobotModel, build_model
from contiplan.sim.options import PhysicsOptions
from contiplan.sim.run import CableCommands, SimulationResult, simulate
from contiplan.sim.statics import HOLDING_RATE, command_response, correction, holding_tensions

#: Rounds of learning from simulated runs, and the tip error [mm] that ends them early.
ROUNDS = 1
TARGET_ERROR = 0.25
#: Fraction of a measured error corrected per round: below 1, so that what is dynamic in
#: the error (not undone by a quasi-static correction) is not amplified round after round;
#: halved after a round that made things worse, which then learns again from the best run.
LEARNING_GAIN = 0.7


@dataclass(frozen=True)
class Compensation:
    """Compensated commands and how they came about.

    Attributes:
        commands: the corrected cable-length commands (``source = "compensated"``).
        result: the simulation of those commands.
        round_errors: max tip error [mm] of each simulated round, uncorrected for gravity
            compensated by the statics first, then after each learnt correction.
        round_contacts: contacts of each round.
    """

    commands: CableCommands
    result: SimulationResult
    round_errors: tuple[float, ...]
    round_contacts: tuple[int, ...]


def compensate(
    scenario: Scenario,
    commands: CableCommands,
    options: PhysicsOptions | None = None,
    model: RobotModel | None = None,
    rounds: int = ROUNDS,
) -> Compensation:
    """Commands corrected so that the executed robot follows the plan under gravity.

    Args:
        scenario: the plan's scenario.
        commands: the plan's length commands (e.g. :func:`contiplan.sim.plan_commands`).
        options: physics parameters (their gravity is the one compensated); default the
            scenario's ``[physics]`` table.
        model: a model built for ``options`` to reuse.
        rounds: corrections learnt from simulated runs after the static one.

    Returns:
        The best commands found (lowest max tip error) with their simulation.
    """
    model = model or build_model(scenario, options)
    o = model.options
    q = commands.angles
    picked = _picked(len(q), o.control_rate)
    gains, static = [], []
    # a cable known to be slack by s is commanded s shorter, so that it carries the
    # tension that holds the plan (nothing added for the usual taut cables)
    slack = o.slack_of(len(model.tendons))
    for i in picked:
        loaded = holding_tensions(model, q[i], True)
        unloaded = holding_tensions(model, q[i], False)
        sag, gain = command_response(model, q[i], loaded)
        gains.append(gain)
        # longer targets are shorter changes (+ = shortened)
        static.append((loaded - unloaded) / o.cable_stiffness - correction(sag, gain))
    changes: NDArray[np.float64] = commands.changes + _interpolate(picked, np.array(static),
                                                                   len(q))  # fmt: skip
    if np.any(slack):
        changes = changes + slack
    errors: list[float] = []
    contacts: list[int] = []
    best: tuple[float, CableCommands, SimulationResult] | None = None
    learning = LEARNING_GAIN
    for round_ in range(rounds + 1):
        trial = dataclasses.replace(commands, changes=changes, source="compensated")
        result = simulate(scenario, trial, o, model)
        error = float(np.linalg.norm(result.error[result.moving], axis=1).max())
        errors.append(error)
        contacts.append(result.contacts)
        if best is None or (error < best[0] and result.status == "completed"):
            best = (error, trial, result)
        elif round_ > 0:
            learning *= 0.5  # that correction overshot: learn from the best run, more gently
        if error <= TARGET_ERROR or round_ == rounds:
            break
        seen = _smoothed(_command_errors(best[2], len(q)), picked)
        learnt = np.array([correction(e, g) for e, g in zip(seen, gains, strict=True)])
        # a longer target is a shorter change
        changes = best[1].changes - learning * _interpolate(picked, learnt, len(q))
    assert best is not None
    result = dataclasses.replace(best[2], compensation_errors=tuple(errors))
    return Compensation(best[1], result, tuple(errors), tuple(contacts))


def _picked(count: int, rate: float) -> NDArray[np.int64]:
    """The commands (of ``count`` at ``rate`` [Hz]) where the statics are solved: about
    HOLDING_RATE a second, and the last."""
    every = max(1, int(round(rate / HOLDING_RATE)))
    return np.unique(np.concatenate([np.arange(0, count, every), [count - 1]]))


def _interpolate(picked: NDArray, values: NDArray, count: int) -> NDArray[np.float64]:
    """Values (len(picked), m) at the picked commands, interpolated to all ``count``
    commands by a cubic spline (smooth: the corrections add no kinks to the cables'
    accelerations), shape (count, m)."""
    if len(picked) < 3:
        index = np.arange(count)
        return np.column_stack([np.interp(index, picked, v) for v in values.T])
    return CubicSpline(picked, values, axis=0)(np.arange(count))


def _smoothed(errors: NDArray, picked: NDArray) -> NDArray[np.float64]:
    """Errors (count, N*k, 3) averaged over the commands around each picked one (half-way to
    its neighbours), shape (len(picked), 3 N k): the quasi-static part that a correction can
    undo, without the ringing between commands."""
    flat = errors.reshape(len(errors), -1)
    edges = np.concatenate([[0], (picked[1:] + picked[:-1] + 1) // 2, [len(errors)]])
    return np.array([flat[a:b].mean(axis=0) for a, b in zip(edges[:-1], edges[1:], strict=True)])


def _command_errors(result: SimulationResult, count: int) -> NDArray[np.float64]:
    """Executed minus planned disk centres [mm] for each command, shape (count, N*k, 3): the
    sample one control period after the command was applied (the last command: the end of
    the hold)."""
    settle = int(np.sum(result.t < -1e-12))
    rows = np.minimum(settle + 1 + np.arange(count), len(result.t) - 1)
    rows[-1] = len(result.t) - 1
    return result.disk_centers[rows] - result.planned_disk_centers[rows - 1]


__all__ = ["Compensation", "compensate"]
