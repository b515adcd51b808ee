"""Plans executed in physics: a MuJoCo model of the cable-driven robot (optional extra ``sim``).

The paper's experiment (Ding et al. 2024, §4.2): a planned path is executed "by sending the
cable length to the controller" and the tip's drift from the plan is measured (its
Figs. 16-17). Here the robot is a MuJoCo chain of spacer disks with the backbone's
stiffness, pulled by nN position-controlled cables routed through the disks' holes, among
the scenario's obstacles:

* :mod:`contiplan.sim.geometry` — the chain's links, joints and joint angles (numpy);
* :mod:`contiplan.sim.options` — the physics parameters (the ``[physics]`` table);
* :mod:`contiplan.sim.mjcf` — the MJCF document of the robot and its obstacles;
* :mod:`contiplan.sim.model` — the compiled model and its mapping to contiplan's quantities;
* :mod:`contiplan.sim.stability` — the physics step's stability, the cables' Jacobian;
* :mod:`contiplan.sim.mujoco_import` — the optional ``mujoco`` package, or its install hint;
* :mod:`contiplan.sim.run` — commands, the simulation loop, the results;
* :mod:`contiplan.sim.figures`, :mod:`contiplan.sim.report` — figures and saved folders.

Importing this package does not import ``mujoco`` (nor matplotlib): building a model does,
and raises :class:`~contiplan.sim.mujoco_import.MujocoMissing` with the install hint when it is
not installed.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Mapping
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

from contiplan.errors import InputError
from contiplan.io.scenario import Scenario
from contiplan.planning.trajectory import Trajectory
from contiplan.sim.model import RobotModel, build_model
from contiplan.sim.mujoco_import import MISSING_MUJOCO, MujocoMissing
from contiplan.sim.options import PhysicsOptions
from contiplan.sim.run import (
    CableCommands,
    ContactEvent,
    SimulationResult,
    physics_options,
    plan_commands,
    simulate,
)

if TYPE_CHECKING:
    from contiplan.control.commands import CableLimits, CommandTrajectory


def mujoco_available() -> bool:
    """Whether the optional ``mujoco`` package can be imported (without importing it)."""
    try:
        return importlib.util.find_spec("mujoco") is not None
    except (ImportError, ValueError):
        return False


def simulate_trajectory(
    scenario: Scenario,
    trajectory: Trajectory,
    gravity: bool | None = None,
    rate: float | None = None,
    physics: Mapping[str, Any] | None = None,
    limits: CableLimits | None = None,
    compensate: bool = False,
) -> SimulationResult:
    """Execute a plan's trajectory on the scenario's simulated robot.

    Precedence of the physics parameters: ``gravity`` and ``rate`` > ``physics`` > the
    scenario's ``[physics]`` table > :class:`PhysicsOptions` defaults.

    Args:
        scenario: the plan's scenario.
        trajectory: the plan's smoothed trajectory (e.g. ``PlanOutcome.trajectory``).
        gravity: None keeps the parameters' gravity; False turns it off; True turns it on.
        rate: control rate [Hz] of the cable commands.
        physics: parameters that win over the scenario's table.
        limits: cable speed and acceleration limits of the commands (see
            :func:`contiplan.control.commands.command_trajectory`); default none.
        compensate: correct the commands for gravity first
            (:func:`contiplan.sim.compensation.compensate`); the result is the run of the
            corrected commands.

    Raises:
        MujocoMissing: ``mujoco`` is not installed.
        InputError: a bad parameter.
    """
    options = _options(scenario, gravity, rate, physics)
    commands = plan_commands(scenario, trajectory, options.control_rate, limits)
    if compensate:
        from contiplan.sim.compensation import compensate as correct

        return correct(scenario, commands, options).result
    return simulate(scenario, commands, options)


def compensate_export(
    scenario: Scenario,
    commands: CommandTrajectory,
    gravity: bool | None = None,
    physics: Mapping[str, Any] | None = None,
) -> tuple[CommandTrajectory, SimulationResult]:
    """Export commands corrected for gravity, and the simulated run that backs them.

    The commands are simulated at their own rate; the corrected file keeps the plan's
    times and angles, with the corrected length changes and lengths, and its peaks
    measured again on the grid.
    """
    from contiplan.robot.cables import straight_cable_lengths
    from contiplan.sim.compensation import compensate as correct

    options = _options(scenario, gravity, commands.rate_hz, physics)
    given = CableCommands(commands.t, commands.changes, commands.angles, "export",
                          commands.time_scale)  # fmt: skip
    done = correct(scenario, given, options)
    changes = done.commands.changes
    speed = np.abs(np.diff(changes, axis=0)).max(initial=0.0) * commands.rate_hz
    accel = np.abs(np.diff(changes, 2, axis=0)).max(initial=0.0) * commands.rate_hz**2
    limits = commands.limits
    for name, peak, limit in (("speed", speed, limits.max_speed),
                              ("acceleration", accel, limits.max_accel)):  # fmt: skip
        if limit is not None and peak > limit * (1 + 1e-6):
            raise InputError(
                "--compensate", f"{peak:.4g}",
                f"the corrected commands' cable {name} exceeds the limit {limit:g}: "
                "lower the plan's speed with a tighter limit",
            )  # fmt: skip
    corrected = replace(
        commands,
        changes=changes,
        lengths=straight_cable_lengths(scenario.robot) - changes,
        peak_speed=float(max(commands.peak_speed, speed)),
        peak_accel=float(max(commands.peak_accel, accel)),
        compensated=True,
        predicted_max_error_mm=float(min(done.round_errors)),
    )
    return corrected, done.result


def execution_check(scenario: Scenario, trajectory: Trajectory) -> dict[str, Any]:
    """What executing a plan on the physics model predicts, before hardware: the run of the
    plain commands and of the gravity-compensated ones, with the scenario's ``[physics]``
    parameters (gravity on unless the table turns it off).

    Returns ``{"gravity": bool, "uncompensated": {...}, "compensated": {...}}``, each with
    ``max_error_mm`` (executed vs planned tip), ``relative_error``, ``contacts`` and
    ``executed_min_body_clearance_mm``.
    """
    options = _options(scenario, None, None, None)
    commands = plan_commands(scenario, trajectory, options.control_rate)
    from contiplan.sim.compensation import compensate as correct

    model = build_model(scenario, options)
    runs = {"uncompensated": simulate(scenario, commands, options, model),
            "compensated": correct(scenario, commands, options, model).result}  # fmt: skip
    keys = ("status", "max_error_mm", "relative_error", "contacts",
            "executed_min_body_clearance_mm", "real_time_factor")  # fmt: skip
    out: dict[str, Any] = {"gravity": bool(any(options.gravity))}
    for name, result in runs.items():
        summary = result.summary()
        out[name] = {key: summary[key] for key in keys}
    return out


def _options(
    scenario: Scenario,
    gravity: bool | None,
    rate: float | None,
    physics: Mapping[str, Any] | None,
) -> PhysicsOptions:
    table = {**scenario.physics, **dict(physics or {})}
    return physics_options(replace(scenario, physics=table), gravity, rate)


__all__ = [
    "MISSING_MUJOCO",
    "CableCommands",
    "ContactEvent",
    "MujocoMissing",
    "PhysicsOptions",
    "RobotModel",
    "SimulationResult",
    "build_model",
    "compensate_export",
    "execution_check",
    "mujoco_available",
    "physics_options",
    "plan_commands",
    "simulate",
    "simulate_trajectory",
]
