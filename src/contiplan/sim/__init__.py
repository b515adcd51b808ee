"""Plans executed in physics: a MuJoCo model of the cable-driven robot (optional extra ``sim``).

The paper's experiment (Ding et al. 2024, §4.2): a planned path is executed "by sending the
cable length to the controller" and the tip's drift from the plan is measured (its
Figs. 16-17). Here the robot is a MuJoCo chain of spacer disks with the backbone's
stiffness, pulled by 4N position-controlled cables routed through the disks' holes, among
the scenario's obstacles:

* :mod:`contiplan.sim.geometry` — the chain's links, joints and joint angles (numpy);
* :mod:`contiplan.sim.options` — the physics parameters (the ``[physics]`` table);
* :mod:`contiplan.sim.model` — the MJCF model and its mapping to contiplan's quantities;
* :mod:`contiplan.sim.run` — commands, the simulation loop, the results;
* :mod:`contiplan.sim.figures`, :mod:`contiplan.sim.report` — figures and saved folders.

Importing this package does not import ``mujoco`` (nor matplotlib): building a model does,
and raises :class:`~contiplan.sim.model.MujocoMissing` with the install hint when it is
not installed.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Mapping
from dataclasses import replace
from typing import TYPE_CHECKING, Any

from contiplan.scenario import Scenario
from contiplan.sim.model import MISSING_MUJOCO, MujocoMissing, RobotModel, build_model
from contiplan.sim.options import PhysicsOptions
from contiplan.sim.run import (
    CableCommands,
    ContactEvent,
    SimulationResult,
    physics_options,
    plan_commands,
    simulate,
)
from contiplan.trajectory import Trajectory

if TYPE_CHECKING:
    from contiplan.export import CableLimits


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
            :func:`contiplan.export.command_trajectory`); default none.

    Raises:
        MujocoMissing: ``mujoco`` is not installed.
        InputError: a bad parameter.
    """
    table = {**scenario.physics, **dict(physics or {})}
    options = physics_options(replace(scenario, physics=table), gravity, rate)
    commands = plan_commands(scenario, trajectory, options.control_rate, limits)
    return simulate(scenario, commands, options)


__all__ = [
    "MISSING_MUJOCO",
    "CableCommands",
    "ContactEvent",
    "MujocoMissing",
    "PhysicsOptions",
    "RobotModel",
    "SimulationResult",
    "build_model",
    "mujoco_available",
    "physics_options",
    "plan_commands",
    "simulate",
    "simulate_trajectory",
]
