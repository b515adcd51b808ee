"""A robot that differs from its file, measured: the test bench of calibration.

:func:`hidden_robot` draws a "true" robot around a scenario, every calibrated parameter off
its file's value by a realistic amount (:data:`SPREAD`); :func:`measure` runs cable commands
on that robot's physics model (MuJoCo, dynamic: the robot really moves) and records its tip
as a tracker would, in the tracker's frame with Gaussian noise. The demo, the benchmark and
the tests calibrate the file's robot against such recordings and compare the result with
the hidden truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from contiplan.control.command_files import column_names
from contiplan.control.commands import CommandTrajectory
from contiplan.io.scenario import Calibration, Scenario
from contiplan.io.scenario_files import scenario_from_dict, scenario_to_dict
from contiplan.sim.calibration.measurements import SETTLE_S, TIP_COLUMNS
from contiplan.sim.run import CableCommands, physics_options, simulate

#: How far the hidden robot is from its file: relative spreads (+-) of lengths, hole radii,
#: stiffnesses, mass and pretension; hole turns and tilts [deg] (+-); the base's position
#: in the tracker's frame [mm] (+-); each cable's slack [mm] (0 to this).
SPREAD: dict[str, float] = {
    "segment_lengths": 0.02,
    "cable_radius": 0.05,
    "hole_turn": 5.0,
    "base_tilt": 1.0,
    "base_position": 20.0,
    "bending_stiffness": 0.3,
    "cable_stiffness": 0.3,
    "disk_mass": 0.3,
    "pretension": 0.2,
    "cable_slack": 0.5,
}
#: The tracker's noise [mm], per coordinate.
NOISE_MM = 0.2


@dataclass(frozen=True)
class HiddenRobot:
    """A robot that differs from its file.

    Attributes:
        scenario: the true robot as a scenario (its ``[calibration]`` table the tracker's
            view of its base; its gravity tilted with the base: the tracker is level).
        truth: the true value of every calibrated parameter, by the names calibration
            reports (``robot.segment_lengths[0]``, ..., ``calibration.base_tilt[1]`` [deg]).
    """

    scenario: Scenario
    truth: dict[str, float]


def hidden_robot(scenario: Scenario, rng: np.random.Generator,
                 spread: dict[str, float] | None = None) -> HiddenRobot:  # fmt: skip
    """A true robot around the scenario's (uniform draws within ``spread``, default
    :data:`SPREAD`). The tracker is level: a tilt of the base tilts gravity in its frame."""
    spread = {**SPREAD, **(spread or {})}
    data = scenario_to_dict(scenario)
    robot, physics = data["robot"], dict(data.get("physics", {}))
    options = physics_options(scenario)
    n = scenario.robot.n_segments
    truth: dict[str, float] = {}

    def draw(size: int | None = None) -> Any:
        return rng.uniform(-1.0, 1.0, size)

    if scenario.robot.model == "fixed-arc":
        lengths = np.asarray(robot["segment_lengths"]) * (1 + spread["segment_lengths"] * draw(n))
        robot["segment_lengths"] = lengths.tolist()
        truth |= {f"robot.segment_lengths[{i}]": float(v) for i, v in enumerate(lengths)}
    radii = scenario.robot.segment_cable_radii * (1 + spread["cable_radius"] * draw(n))
    robot["cable_radius"] = radii.tolist()
    truth |= {f"robot.cable_radius[{i}]": float(v) for i, v in enumerate(radii)}
    turns = np.asarray(scenario.robot.hole_turn or (0.0,) * n) + spread["hole_turn"] * draw(n)
    robot["hole_turn"] = turns.tolist()
    truth |= {f"robot.hole_turn[{i}]": float(v) for i, v in enumerate(turns)}
    for name, unit_value in (("bending_stiffness", options.bending_stiffness),
                             ("cable_stiffness", options.cable_stiffness),
                             ("disk_mass", options.disk_mass),
                             ("pretension", options.pretension)):  # fmt: skip
        value = float(unit_value * (1 + spread[name] * draw()))
        physics[name] = value
        truth[f"physics.{name}"] = value
    slack = options.slack_of(scenario.robot.n_cables) + spread["cable_slack"] * rng.uniform(
        0.0, 1.0, scenario.robot.n_cables)  # fmt: skip
    physics["cable_slack"] = slack.tolist()
    truth |= {f"physics.cable_slack[{c}]": float(v) for c, v in enumerate(slack)}
    # the base, as the tracker sees it: a position, and a tilt about its x then y axis
    frame = data.get("calibration", {"base_position": [0.0, 0.0, 0.0],
                                     "base_rotation": [1.0, 0.0, 0.0, 0.0]})  # fmt: skip
    position = np.asarray(frame["base_position"]) + spread["base_position"] * draw(3)
    tilt = spread["base_tilt"] * draw(2)
    given = Rotation.from_quat(np.roll(frame["base_rotation"], -1))  # scipy: x, y, z, w
    turn = Rotation.from_euler("XY", tilt, degrees=True)  # intrinsic: x, then the new y
    rotation = given * turn
    physics["gravity"] = turn.inv().apply(np.asarray(options.gravity)).tolist()
    data["calibration"] = {"base_position": position.tolist(),
                           "base_rotation": np.roll(rotation.as_quat(), 1).tolist(),
                           "level": True}  # fmt: skip
    truth |= {f"calibration.base_position[{i}]": float(v) for i, v in enumerate(position)}
    truth |= {f"calibration.base_tilt[{i}]": float(v) for i, v in enumerate(tilt)}
    data["robot"], data["physics"] = robot, physics
    data.get("goal", {}).pop("angles", None)  # the file's hint is for the file's robot
    data["name"] = f"{scenario.name}-hidden"
    return HiddenRobot(scenario_from_dict(data, source=f"{scenario.source} (hidden)"), truth)


def measure(
    hidden: Scenario,
    commands: CommandTrajectory,
    rng: np.random.Generator,
    noise: float = NOISE_MM,
) -> NDArray[np.float64]:
    """The tip [mm] a tracker records while the hidden robot runs the commands, shape
    (n, 3), one row per command: the physics model run dynamically at the commands' rate
    (gravity as the hidden scenario has it), its tip in the tracker's frame
    (``[calibration]``) plus Gaussian noise of ``noise`` [mm] per coordinate."""
    options = replace(physics_options(hidden, rate=commands.rate_hz), settle_time=SETTLE_S)
    given = CableCommands(commands.t, commands.changes, commands.angles, "export",
                          commands.time_scale)  # fmt: skip
    result = simulate(hidden, given, options)
    if result.status != "completed":
        raise RuntimeError(f"the hidden robot's simulation {result.status}: {result.reason}")
    rows = np.flatnonzero(result.moving)[: len(commands.t)]
    tips = result.tip[rows]
    assert hidden.calibration is not None
    seen = hidden.calibration.to_measuring(tips)
    return seen + rng.normal(0.0, noise, seen.shape)


def measurement_csv(commands: CommandTrajectory, tips: NDArray[np.float64],
                    note: str = "") -> str:  # fmt: skip
    """A measurement file: the commands' time, cable changes, the stage's s and the
    configuration, and the measured tip [mm] (empty where NaN)."""
    names = column_names(commands.n_segments, False, commands.cables_per_segment,
                         commands.stage)  # fmt: skip
    lines = [f"# contiplan measurements{': ' + note if note else ''}",
             ",".join([*names, *TIP_COLUMNS])]  # fmt: skip
    table = np.hstack([commands.t[:, None], commands.changes, commands.angles])
    for row, point in zip(table, tips, strict=True):
        cells = [repr(float(v)) for v in row]
        cells += ["" if not math.isfinite(v) else repr(float(v)) for v in point]
        lines.append(",".join(cells))
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class Execution:
    """A plan made and compensated with one model, executed on the hidden robot.

    Attributes:
        planned: whether the model's plan reached its goal (the rest is empty if not).
        max_error_mm: the largest distance [mm] between the tip the model planned and the
            executed tip, both where the tracker sees them (the plan through the model's
            ``[calibration]`` table, the hidden robot's tip through its own), over the
            motion and the hold after it: the error a tracker measures.
        base_max_error_mm: the same in the base frame (the model's base taken for the
            hidden robot's: a base pose the model has slightly off counts too).
        contacts: contacts of the hidden robot's body with the obstacles.
        predicted_max_error_mm: what the model predicted for its compensated commands.
    """

    planned: bool
    max_error_mm: float
    base_max_error_mm: float
    contacts: int
    predicted_max_error_mm: float


def execute_plan(model: Scenario, hidden: Scenario, seed: int = 0) -> Execution:
    """Plan ``model``'s problem with BAS-APF, correct the commands for gravity with
    ``model``'s physics (``simulate --compensate``), run them on the ``hidden`` robot (its
    own geometry, physics and gravity), and compare its tip with the planned one."""
    from contiplan.pipeline import plan_scenario
    from contiplan.robot.kinematics import tip
    from contiplan.sim.compensation import compensate
    from contiplan.sim.run import plan_commands

    outcome = plan_scenario(model, seed=seed)
    if not outcome.reached:
        return Execution(False, math.nan, math.nan, 0, math.nan)
    options = physics_options(model, gravity=True)
    commands = plan_commands(model, outcome.trajectory, options.control_rate)
    done = compensate(model, commands, options)
    truth = simulate(hidden, done.commands, physics_options(hidden, gravity=True))
    index = np.clip(np.rint(truth.t * options.control_rate).astype(int), 0,
                    len(commands.t) - 1)  # fmt: skip
    planned = tip(model.robot, commands.angles[index])[truth.moving]
    executed = truth.tip[truth.moving]
    base = np.linalg.norm(executed - planned, axis=1)
    seen = _frame(hidden).to_measuring(executed) - _frame(model).to_measuring(planned)
    return Execution(True, float(np.linalg.norm(seen, axis=1).max()), float(base.max()),
                     truth.contacts, float(min(done.round_errors)))  # fmt: skip


def _frame(scenario: Scenario) -> Calibration:
    return scenario.calibration or Calibration()
