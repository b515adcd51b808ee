"""Executing cable commands on the physics model, and what came of it.

``plan_commands`` turns a plan's trajectory into cable-length commands at the control rate
with :func:`contiplan.control.commands.command_trajectory`: the commands ``contiplan
export`` and ``contiplan stream`` send to a real controller (resampled, and slowed down
uniformly when cable speed or acceleration limits are given). ``simulate`` drives the model
of :mod:`contiplan.sim.model` with them (each the setpoint for its own time, ramped to over
the period before it, like a motor controller's streamed setpoints; the drive allows for the
cables' stretch, :mod:`contiplan.sim.statics`), records the robot at every command update and every
robot-obstacle contact at every physics step, and compares the executed tip with the
planned one (the paper's Figs. 16-17).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from contiplan.errors import InputError
from contiplan.io.scenario import Scenario
from contiplan.planning.trajectory import Trajectory
from contiplan.robot.kinematics import disk_frames, tip
from contiplan.sim.geometry import body_clearance, body_polyline
from contiplan.sim.model import M, RobotModel, build_model
from contiplan.sim.mujoco_import import require_mujoco
from contiplan.sim.options import PhysicsOptions
from contiplan.sim.statics import drive_targets

if TYPE_CHECKING:
    from contiplan.control.commands import CableLimits

#: Touches of the same tube and obstacle closer in time than this [s] are one contact: a
#: tube pressed against an obstacle bounces on and off it at every few steps.
CONTACT_MERGE_S = 0.1


@dataclass(frozen=True)
class CableCommands:
    """Cable-length commands at the control rate, with the plan they come from.

    Attributes:
        t: command times [s], shape (n,), from 0, evenly spaced at the control rate.
        changes: cable-length changes [mm], shape (n, nN) (segment-major order; + = shortened).
        angles: the planned configuration at each command time, shape (n, dof): what
            the executed robot is compared with; on a robot with an insertion stage its
            first column, the insertion s [mm], is also the stage's command.
        source: where the commands come from (``"export"``: :mod:`contiplan.control.commands`).
        time_scale: the slow-down of the plan, s >= 1: command time t is plan time t / s.
    """

    t: NDArray[np.float64]
    changes: NDArray[np.float64]
    angles: NDArray[np.float64]
    source: str = "given"
    time_scale: float = 1.0

    def __post_init__(self) -> None:
        n = len(self.t)
        if n < 1 or self.changes.shape[0] != n or self.angles.shape[0] != n:
            raise InputError("commands", n, "times, changes and angles must have one row each")

    @property
    def rate(self) -> float:
        """Command rate [Hz] (inferred from the times; inf for a single command)."""
        return 1.0 / float(self.t[1] - self.t[0]) if len(self.t) > 1 else math.inf

    @property
    def duration(self) -> float:
        """Time [s] of the last command."""
        return float(self.t[-1])


def plan_commands(
    scenario: Scenario,
    trajectory: Trajectory,
    rate: float,
    limits: CableLimits | None = None,
) -> CableCommands:
    """A plan's cable-length commands at ``rate`` [Hz], as :mod:`contiplan.control.commands`
    makes them.

    Args:
        scenario: the plan's scenario.
        trajectory: the plan's smoothed trajectory.
        rate: control rate [Hz].
        limits: cable speed and acceleration limits; the plan is slowed down uniformly to
            respect them (default none: the plan's own timing, rounded up to whole periods).
    """
    from contiplan.control.commands import command_trajectory

    made = command_trajectory(scenario.robot, trajectory, rate, limits, scenario.name)
    return CableCommands(made.t, made.changes, made.angles, "export", made.time_scale)


@dataclass(frozen=True)
class ContactEvent:
    """A spell of contact between one disk's tube and one obstacle.

    Attributes:
        disk: the disk (1..N*k) whose tube (below or above it) touched; 0 for the
            insertion stage's shaft.
        obstacle: the obstacle's index (0-based): the scene's spheres in scenario order, then
            its other shapes (:func:`contiplan.sim.mjcf.obstacles`); a contact with any geom
            of a shape is a contact with that shape.
        start_s, end_s: when it began and ended [s] (execution time; < 0 while settling).
        max_penetration_mm: deepest overlap of tube and sphere [mm].
        max_force_n: largest normal force [N].
    """

    disk: int
    obstacle: int
    start_s: float
    end_s: float
    max_penetration_mm: float
    max_force_n: float


@dataclass(frozen=True)
class SimulationResult:
    """What the simulated robot did, sampled at every command update.

    Samples with ``t < 0`` are the settling phase before the motion; from ``t = 0`` the
    commands run, then the last one is held for ``options.hold_time``.

    Attributes:
        status: ``"completed"``, or ``"diverged"`` when the integration blew up.
        reason: why it diverged, else ``""``.
        t: sample times [s], shape (n,).
        planned_tip, tip: planned and executed tip [mm], shape (n, 3).
        planned_disk_centers, disk_centers: disk centres [mm], shape (n, N*k, 3).
        planned_body, body: the body's axis through joints and disks [mm], shape
            (n, (G + 1) N*k + 1, 3) (:func:`contiplan.sim.geometry.body_polyline`).
        commanded_changes: commanded cable-length changes [mm], shape (n, nN).
        cable_changes: executed cable-length changes [mm], shape (n, nN) (+ = shortened).
        tensions: cable tensions [N], shape (n, nN).
        in_contact: whether any robot-obstacle contact happened in the step before each
            sample, shape (n,).
        events: the contact spells, in order of their start.
        robot_length: length of the straight robot [mm].
        obstacle_centers, obstacle_radii: the spherical obstacles [mm], (M, 3) and (M,):
            the summary's clearances are to these alone, while its contacts are with every
            obstacle of the model, other shapes included (:mod:`contiplan.sim.obstacles`).
        body_radius: d [mm].
        steps: physics steps taken; sim_time_s: simulated time [s]; wall_time_s: the wall
            time they took [s].
        options: the physics parameters; command_source: where the commands came from;
            time_scale: the commands' slow-down of the plan (s >= 1).
        compensation_errors: for gravity-compensated commands
            (:mod:`contiplan.sim.compensation`), the max tip error [mm] of each round of
            the compensation; empty otherwise.
        cables_per_segment: n, the cables of each segment (the robot's ``cable_angles``).
        planned_insertion, insertion: robots on an insertion stage: the
            commanded and the executed insertion s [mm] (the stage's slide), shape (n,);
            empty (shape (0,)) without a stage.
    """

    status: str
    reason: str
    t: NDArray[np.float64]
    planned_tip: NDArray[np.float64]
    tip: NDArray[np.float64]
    planned_disk_centers: NDArray[np.float64]
    disk_centers: NDArray[np.float64]
    planned_body: NDArray[np.float64]
    body: NDArray[np.float64]
    commanded_changes: NDArray[np.float64]
    cable_changes: NDArray[np.float64]
    tensions: NDArray[np.float64]
    in_contact: NDArray[np.bool_]
    events: tuple[ContactEvent, ...]
    robot_length: float
    obstacle_centers: NDArray[np.float64]
    obstacle_radii: NDArray[np.float64]
    body_radius: float
    steps: int
    sim_time_s: float
    wall_time_s: float
    options: PhysicsOptions
    command_source: str
    time_scale: float
    compensation_errors: tuple[float, ...] = ()
    cables_per_segment: int = 4
    planned_insertion: NDArray[np.float64] = dataclasses.field(default_factory=lambda: np.empty(0))
    insertion: NDArray[np.float64] = dataclasses.field(default_factory=lambda: np.empty(0))

    @property
    def staged(self) -> bool:
        """True for a robot on an insertion stage (the insertion series are recorded)."""
        return len(self.insertion) > 0

    @property
    def stage_error(self) -> NDArray[np.float64]:
        """Executed minus commanded insertion [mm], shape (n,) (empty without a stage)."""
        return self.insertion - self.planned_insertion

    @property
    def compensated(self) -> bool:
        """True when the commands were corrected for gravity by the physics model."""
        return self.command_source == "compensated"

    @property
    def moving(self) -> NDArray[np.bool_]:
        """The samples of the motion and the hold after it (``t >= 0``), shape (n,)."""
        return self.t >= -1e-12

    @property
    def error(self) -> NDArray[np.float64]:
        """Executed minus planned tip [mm], shape (n, 3)."""
        return self.tip - self.planned_tip

    @property
    def contacts(self) -> int:
        """Number of robot-obstacle contacts (spells of one disk's tube on one obstacle)."""
        return len(self.events)

    @property
    def real_time_factor(self) -> float:
        """Simulated time per wall time (> 1: faster than real time)."""
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else math.inf

    def summary(self) -> dict[str, Any]:
        """The JSON object of ``contiplan simulate --json``, without the series."""
        moving = self.moving
        err = self.error[moving]
        norm = np.linalg.norm(err, axis=1)
        worst = int(np.argmax(norm))
        centers, radii, d = self.obstacle_centers, self.obstacle_radii, self.body_radius

        def disk_clearance(points: NDArray) -> float:
            if len(radii) == 0:
                return math.inf
            gap = np.linalg.norm(points[..., :, None, :] - centers, axis=-1) - (radii + d)
            return float(gap.min())

        o = self.options
        stage: dict[str, Any] = {}
        if self.staged:  # extras of robots on an insertion stage
            stage_error = self.stage_error[moving]
            stage = {
                "stage_max_error_mm": float(np.abs(stage_error).max()),
                "stage_final_error_mm": float(stage_error[-1]),
                "final_insertion_mm": float(self.insertion[-1]),
                "planned_final_insertion_mm": float(self.planned_insertion[-1]),
                "insertion_range_mm": [
                    float(self.insertion[moving].min()),
                    float(self.insertion[moving].max()),
                ],  # fmt: skip
            }
        return {
            "status": self.status,
            "reason": self.reason,
            "max_error_mm": float(norm.max()),
            "max_axis_error_mm": np.abs(err).max(axis=0).tolist(),
            "relative_error": float(norm.max() / self.robot_length),
            "contacts": self.contacts,
            "real_time_factor": self.real_time_factor,
            "compensated": self.compensated,
            # extras
            "compensation_round_errors_mm": list(self.compensation_errors),
            "max_error_time_s": float(self.t[moving][worst]),
            "axis_error_range_mm": [err.min(axis=0).tolist(), err.max(axis=0).tolist()],
            "rms_error_mm": float(np.sqrt(np.mean(norm**2))),
            "start_error_mm": float(norm[0]),
            "final_error_mm": float(norm[-1]),
            "robot_length_mm": self.robot_length,
            "contact_events": [vars(e) for e in self.events],
            "contact_time_s": float(np.sum(self.in_contact[moving]) / o.control_rate),
            "planned_min_clearance_mm": disk_clearance(self.planned_disk_centers[moving]),
            "executed_min_clearance_mm": disk_clearance(self.disk_centers[moving]),
            "planned_min_body_clearance_mm": float(
                body_clearance(self.planned_body[moving], centers, radii, d).min()
            ),
            "executed_min_body_clearance_mm": float(
                body_clearance(self.body[moving], centers, radii, d).min()
            ),
            "max_tension_n": float(self.tensions[moving].max()),
            "min_tension_n": float(self.tensions[moving].min()),
            "duration_s": float(self.t[-1]),
            "sim_time_s": self.sim_time_s,
            "wall_time_s": self.wall_time_s,
            "steps": self.steps,
            "command_source": self.command_source,
            "time_scale": self.time_scale,
            "command_rate_hz": o.control_rate,
            "gravity_mm_s2": list(o.gravity),
            "physics": dataclasses.asdict(o),
            **stage,
        }

    def series(self) -> dict[str, Any]:
        """The recorded samples as lists: ``t``, ``planned_tip``, ``tip``, ``error``,
        ``disk_centers``, ``commanded_changes``, ``cable_changes``, ``tensions``,
        ``in_contact``; on an insertion stage also ``planned_insertion`` and ``insertion``
        [mm]."""
        stage = {}
        if self.staged:
            stage = {"planned_insertion": self.planned_insertion.tolist(),
                     "insertion": self.insertion.tolist()}  # fmt: skip
        return {
            "t": self.t.tolist(),
            "planned_tip": self.planned_tip.tolist(),
            "tip": self.tip.tolist(),
            "error": self.error.tolist(),
            "disk_centers": self.disk_centers.tolist(),
            "commanded_changes": self.commanded_changes.tolist(),
            "cable_changes": self.cable_changes.tolist(),
            "tensions": self.tensions.tolist(),
            "in_contact": self.in_contact.tolist(),
            **stage,
        }


def simulate(
    scenario: Scenario,
    commands: CableCommands,
    options: PhysicsOptions | None = None,
    model: RobotModel | None = None,
) -> SimulationResult:
    """Execute cable commands on the scenario's simulated robot.

    The robot starts at rest in the first command's planned configuration, holds the first
    command for ``settle_time``, runs the commands (evenly spaced at
    ``options.control_rate``; each is the setpoint for its own time, which the drive ramps
    to linearly over the period before, as a controller does that receives its commands a
    period ahead), then holds the last for ``hold_time``. A robot on an insertion stage has
    its stage driven the same way to the commands' s (their first column), with the ramp's
    speed fed forward (:meth:`~contiplan.sim.model.RobotModel.stage_control`), and its
    shaft resized to the stage's position at every step.

    Args:
        scenario: the scenario (robot, obstacles, ``[physics]`` table).
        commands: the commands, e.g. from :func:`plan_commands`.
        options: physics parameters; default the scenario's ``[physics]`` table.
        model: a model built by :func:`contiplan.sim.model.build_model` to reuse.

    Raises:
        MujocoMissing: the ``mujoco`` package is not installed.
        InputError: the commands' rate differs from ``options.control_rate``.
    """
    mujoco = require_mujoco()
    if model is None:
        model = build_model(scenario, options)
    o = model.options
    assert o.timestep is not None  # build_model chose it
    robot = scenario.robot
    if len(commands.t) > 1 and not math.isclose(commands.rate, o.control_rate, rel_tol=1e-6):
        raise InputError("commands", f"{commands.rate:g} Hz",
                         f"must come at physics.control_rate = {o.control_rate:g} Hz")  # fmt: skip
    m = model.model
    data = model.data_at(commands.angles[0])
    period = 1.0 / o.control_rate
    sub = o.steps_per_command
    settle = math.ceil(o.settle_time / period - 1e-9)
    hold = math.ceil(o.hold_time / period - 1e-9)
    n_cmd = len(commands.t)
    total = settle + n_cmd + hold
    index = np.clip(np.arange(total) - settle, 0, n_cmd - 1)  # command held at each tick
    t = (np.arange(total, dtype=np.float64) - settle) * period
    targets = drive_targets(model, commands.changes, commands.angles) * M  # mm -> m
    data.ctrl[model.actuators] = targets[0]
    staged = model.stage_joint >= 0
    stage_s = robot.insertion_of(commands.angles)  # [mm], the stage's commands
    slide = model.stage_qpos
    mujoco.mj_forward(m, data)  # the first sample's tensions are the first command's

    n_disks = robot.n_disks
    frames = np.empty((total, n_disks, 4, 4))
    body = np.empty((total, (model.pivots.shape[1] + 1) * n_disks + 1 + robot.stage, 3))
    lengths = np.empty((total, robot.n_cables))
    tensions = np.empty((total, robot.n_cables))
    in_contact = np.zeros(total, dtype=bool)
    insertion = np.empty(total if staged else 0)
    geom_obstacle = model.geom_obstacle  # every geom of a shape counts as that obstacle
    geom_disk = model.geom_disk
    shaft = model.shaft_geom  # -1 without a stage
    active: dict[tuple[int, int], list[float]] = {}  # pair -> [start, end, depth, force]
    done: dict[tuple[int, int], list[list[float]]] = {}
    force = np.zeros(6)
    status, reason = "completed", ""
    steps, recorded = 0, total
    clock = time.perf_counter()
    for tick in range(total):
        frames[tick] = model.disk_frames(data)
        body[tick] = model.body_polyline(data)
        lengths[tick] = model.cable_lengths(data)
        tensions[tick] = model.tensions(data)
        # the drive ramps to the next command over the period, so that each command's
        # setpoint is reached at its own time (it is sent one period ahead)
        here, ahead = targets[index[tick]], targets[index[min(tick + 1, total - 1)]]
        if staged:
            insertion[tick] = data.qpos[slide] / M
            s_here, s_ahead = stage_s[index[tick]], stage_s[index[min(tick + 1, total - 1)]]
            speed = (s_ahead - s_here) * o.control_rate
        touching = False
        for step in range(1, sub + 1):
            data.ctrl[model.actuators] = here + (ahead - here) * (step / sub)
            if staged:
                s = s_here + (s_ahead - s_here) * (step / sub)
                data.ctrl[model.stage_actuator] = model.stage_control(s, speed)
                model.fit_shaft(data)
            mujoco.mj_step(m, data)
            steps += 1
            if not data.ncon:
                if active:
                    _close(active, done, set())
                continue
            now = t[tick] + step * o.timestep
            seen: set[tuple[int, int]] = set()
            for c in range(data.ncon):
                contact = data.contact[c]
                g1, g2 = int(contact.geom1), int(contact.geom2)
                obstacle = int(max(geom_obstacle[g1], geom_obstacle[g2]))
                disk = int(max(geom_disk[g1], geom_disk[g2]))
                on_shaft = shaft in (g1, g2)  # the shaft is "disk" 0
                if obstacle < 0 or (disk == 0 and not on_shaft):  # a tube on a tube
                    continue
                touching = True
                mujoco.mj_contactForce(m, data, c, force)
                key = (disk, obstacle)
                seen.add(key)
                spell = active.get(key)
                if spell is None:
                    history = done.get(key)
                    if history and now - history[-1][1] < CONTACT_MERGE_S:
                        spell = history.pop()  # the same contact, bouncing
                    else:
                        spell = [now, now, 0.0, 0.0]
                    active[key] = spell
                spell[1] = now
                spell[2] = max(spell[2], -float(contact.dist) / M)
                spell[3] = max(spell[3], float(force[0]))
            _close(active, done, seen)
        in_contact[tick] = touching
        if data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number or not np.all(
            np.isfinite(data.qpos)
        ):
            status, reason = "diverged", f"the integration became unstable at t = {t[tick]:.3f} s"
            recorded = tick + 1
            break
    wall = time.perf_counter() - clock
    _close(active, done, set())
    events = sorted(
        (ContactEvent(key[0], key[1], *spell) for key, spells in done.items() for spell in spells),
        key=lambda e: (e.start_s, e.disk, e.obstacle),
    )

    keep = slice(0, recorded)
    planned_q = commands.angles[index[keep]]
    planned_frames = disk_frames(robot, planned_q)
    planned_s = robot.insertion_of(planned_q)
    scene = scenario.scene
    return SimulationResult(
        status=status,
        reason=reason,
        t=t[keep],
        planned_tip=tip(robot, planned_q),
        tip=frames[keep, -1, :3, 3],
        planned_disk_centers=planned_frames[..., :3, 3],
        disk_centers=frames[keep, :, :3, 3],
        planned_body=body_polyline(robot, planned_frames, o.reference_angles, planned_s),
        body=body[keep],
        commanded_changes=commands.changes[index[keep]],
        cable_changes=model.straight_lengths - lengths[keep],
        tensions=tensions[keep],
        in_contact=in_contact[keep],
        events=tuple(events),
        robot_length=robot.total_length,
        obstacle_centers=scene.centers,
        obstacle_radii=scene.radii,
        body_radius=robot.body_radius,
        steps=steps,
        sim_time_s=steps * o.timestep,
        wall_time_s=wall,
        options=o,
        command_source=commands.source,
        time_scale=commands.time_scale,
        cables_per_segment=robot.cables_per_segment,
        planned_insertion=planned_s if staged else np.empty(0),
        insertion=insertion[keep],
    )


def _close(
    active: dict[tuple[int, int], list[float]],
    done: dict[tuple[int, int], list[list[float]]],
    seen: set[tuple[int, int]],
) -> None:
    """Move the spells of pairs no longer touching from ``active`` to ``done``."""
    for key in [k for k in active if k not in seen]:
        done.setdefault(key, []).append(active.pop(key))


def physics_options(
    scenario: Scenario, gravity: bool | None = None, rate: float | None = None
) -> PhysicsOptions:
    """The scenario's physics options with the command line's choices on top.

    Args:
        scenario: the scenario (its ``[physics]`` table).
        gravity: None keeps the table's gravity; False turns it off; True turns it on (the
            table's vector, or the default -z if the table's is zero).
        rate: the control rate [Hz], or None for the table's.
    """
    options = PhysicsOptions.from_table(scenario.physics, control_rate=rate)
    if gravity is False:
        return PhysicsOptions.from_table(scenario.physics, control_rate=rate, gravity=(0, 0, 0))
    if gravity is True and not any(options.gravity):
        default = PhysicsOptions().gravity
        return PhysicsOptions.from_table(scenario.physics, control_rate=rate, gravity=default)
    return options
