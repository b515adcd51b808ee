"""The compiled MuJoCo model of a scenario's robot and obstacles, and how its parts map to
contiplan's quantities (:class:`RobotModel`, made by :func:`build_model`).

:func:`build_model` compiles the MJCF document of :mod:`contiplan.sim.mjcf` (what the model
holds: disks, joints, tube capsules, cables, the insertion stage, the obstacles) and chooses
the physics step with :func:`contiplan.sim.stability.step_growth`.

MuJoCo works in SI units here (m, kg, s): the model is built from millimetres and every
length read back is converted to millimetres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.errors import InputError
from contiplan.io.scenario import Scenario
from contiplan.robot.cables import cable_length_changes, straight_cable_lengths
from contiplan.robot.kinematics import Robot
from contiplan.scene.obstacles import Scene
from contiplan.sim.geometry import hinge_angles, joints_per_gap
from contiplan.sim.mjcf import cable_names, mjcf, stage_gains
from contiplan.sim.mujoco_import import require_mujoco
from contiplan.sim.obstacles import M
from contiplan.sim.options import PhysicsOptions
from contiplan.sim.stability import step_growth

#: The longest physics step [s] the automatic choice tries, and how often it halves it.
MAX_AUTO_STEP = 1e-3
AUTO_HALVINGS = 8


@dataclass(frozen=True)
class RobotModel:
    """A compiled MuJoCo model of a scenario and how its parts map to contiplan's.

    Attributes:
        robot: the robot; scene: its obstacles; options: the physics parameters.
        model: the ``mujoco.MjModel``; xml: the MJCF it was compiled from.
        disk_bodies: MuJoCo body ids of disks 1..N*k, shape (N*k,).
        pivots: ids of the first hinge of every joint, whose anchor is the joint's centre,
            shape (N*k, G), gap by gap (G joints a gap).
        tendons: tendon ids of the nN cables, segment-major (the ``dl_*`` columns' order),
            shape (nN,).
        actuators: actuator ids pulling them, same order, shape (nN,).
        obstacle_geoms: geom ids of the obstacles, shape (G,): the spheres' and every geom
            of the other shapes (:mod:`contiplan.sim.obstacles`).
        geom_obstacle: for every geom id, the obstacle it belongs to, -1 for others: its
            index in :func:`contiplan.sim.mjcf.obstacles` (the spheres, then the other shapes).
        geom_disk: for every geom id, the disk (1..N*k) it belongs to, 0 for others.
        straight_lengths: cable lengths [mm] of the straight robot, shape (nN,).
        stage_joint, stage_actuator, shaft_geom: ids of the insertion stage's slide joint,
            its servo and the shaft's geom, -1 without a stage.
        stage_gains: the servo's (kp [N/m], kv [N s/m]), (0, 0) without a stage.
    """

    robot: Robot
    scene: Scene
    options: PhysicsOptions
    model: Any
    xml: str
    disk_bodies: NDArray[np.int64]
    pivots: NDArray[np.int64]
    tendons: NDArray[np.int64]
    actuators: NDArray[np.int64]
    obstacle_geoms: NDArray[np.int64]
    geom_obstacle: NDArray[np.int64]
    geom_disk: NDArray[np.int64]
    straight_lengths: NDArray[np.float64]
    stage_joint: int = -1
    stage_actuator: int = -1
    shaft_geom: int = -1
    stage_gains: tuple[float, float] = (0.0, 0.0)

    def qpos(self, q: ArrayLike) -> NDArray[np.float64]:
        """MuJoCo joint positions, shape (..., nq), of configuration q (..., dof): the
        stage's slide at s [m] first (stage robots), then the hinge angles [rad].

        The hinges bend every gap as q does, so the disks are at
        :func:`contiplan.robot.kinematics.disk_frames` up to the chain's fit
        (:mod:`contiplan.sim.geometry`).
        """
        q = self.robot.check_configuration(q)
        angles = hinge_angles(self.robot, q, self.options.joint)
        hinges = angles.reshape(angles.shape[:-3] + (-1,))
        if self.stage_joint < 0:
            return hinges
        s = self.robot.insertion_of(q)[..., None] * M
        return np.concatenate([s, hinges], axis=-1)

    def data_at(self, q: ArrayLike) -> Any:
        """A fresh ``mujoco.MjData`` posed at configuration q (dof,), at rest (the stage's
        servo holding its s), with kinematics, tendons and contacts computed
        (``mj_forward``)."""
        mujoco = require_mujoco()
        data = mujoco.MjData(self.model)
        data.qpos[:] = self.qpos(q)
        if self.stage_joint >= 0:
            data.ctrl[self.stage_actuator] = data.qpos[self.stage_qpos]
            self.fit_shaft(data)
        mujoco.mj_forward(self.model, data)
        return data

    @property
    def stage_qpos(self) -> int:
        """The stage's slide in ``qpos`` (and its dof in ``qvel``), -1 without a stage."""
        return -1 if self.stage_joint < 0 else int(self.model.jnt_qposadr[self.stage_joint])

    def insertion(self, data: Any) -> float:
        """The stage's current insertion s [mm] (0 without a stage)."""
        return 0.0 if self.stage_joint < 0 else float(data.qpos[self.stage_qpos]) / M

    def stage_control(self, s: ArrayLike, speed: ArrayLike = 0.0) -> NDArray[np.float64]:
        """The stage servo's control [m] that holds insertion s [mm] moving at ``speed``
        [mm/s]: ``s + speed kv / kp``, so that the servo's force
        ``kp (ctrl - x) - kv v`` is ``kp (s - x) + kv (speed - v)``, a position loop with
        velocity feed-forward (no lag on a ramp)."""
        kp, kv = self.stage_gains
        return (np.asarray(s, dtype=float) + np.asarray(speed, dtype=float) * kv / kp) * M

    def fit_shaft(self, data: Any) -> None:
        """Size the shaft's capsule to run from ``(0, 0, min)`` to the carriage at the
        stage's current s (the shaft above the stage's foot is the body; below it
        the shaft is inside the stage). Changes the model's geom in place: call it whenever
        the stage has moved (:func:`contiplan.sim.run.simulate` does at every step)."""
        if self.shaft_geom < 0:
            return
        assert self.robot.insertion is not None
        g, d = self.shaft_geom, self.robot.body_radius * M
        half = max(0.5 * (data.qpos[self.stage_qpos] - self.robot.insertion[0] * M), 0.0)
        m = self.model
        m.geom_size[g, 1] = half
        m.geom_pos[g] = (0.0, 0.0, -half)  # in the carriage's frame, at (0, 0, s)
        m.geom_rbound[g] = d + half
        m.geom_aabb[g] = (0.0, 0.0, 0.0, d, d, d + half)

    def cable_lengths(self, data: Any) -> NDArray[np.float64]:
        """Current cable (tendon) lengths [mm], shape (nN,)."""
        return np.asarray(data.ten_length)[self.tendons] / M

    def commanded_lengths(self, changes: ArrayLike) -> NDArray[np.float64]:
        """Servo targets [mm], shape (..., nN), for cable-length changes (..., nN) [mm].

        ``straight length - change``, shortened by the pretension's stretch and lengthened by
        the configured slack (a positive change shortens the cable).
        """
        o = self.options
        pre = o.pretension / o.cable_stiffness
        slack = o.slack_of(len(self.straight_lengths))
        return self.straight_lengths - np.asarray(changes, dtype=float) - pre + slack

    def tensions(self, data: Any) -> NDArray[np.float64]:
        """Cable tensions [N], shape (nN,), >= 0 (the servos' pulling force)."""
        return -np.asarray(data.actuator_force)[self.actuators]

    def disk_frames(self, data: Any) -> NDArray[np.float64]:
        """Disk frames [mm], shape (N*k, 4, 4), as
        :func:`contiplan.robot.kinematics.disk_frames`."""
        out = np.zeros((len(self.disk_bodies), 4, 4))
        out[:, :3, :3] = np.asarray(data.xmat)[self.disk_bodies].reshape(-1, 3, 3)
        out[:, :3, 3] = np.asarray(data.xpos)[self.disk_bodies] / M
        out[:, 3, 3] = 1.0
        return out

    def body_polyline(self, data: Any) -> NDArray[np.float64]:
        """The body's axis [mm], shape ((G + 1) N*k + 1 + stage, 3): the shaft's foot
        (stage robots), the base, the joints of gap 1, disk 1, ... (as
        :func:`contiplan.sim.geometry.body_polyline`)."""
        per_gap = self.pivots.shape[1]
        stacked = np.empty((len(self.disk_bodies), per_gap + 1, 3))
        stacked[:, :per_gap] = np.asarray(data.xanchor)[self.pivots] / M
        stacked[:, per_gap] = np.asarray(data.xpos)[self.disk_bodies] / M
        if self.robot.insertion is None:
            return np.concatenate([np.zeros((1, 3)), stacked.reshape(-1, 3)])
        ends = np.zeros((2, 3))
        ends[0, 2], ends[1, 2] = self.robot.insertion[0], self.insertion(data)
        return np.concatenate([ends, stacked.reshape(-1, 3)])


def build_model(
    scenario: Scenario, options: PhysicsOptions | None = None, check_step: bool = True
) -> RobotModel:
    """Compile the MuJoCo model of a scenario's robot and obstacles.

    Args:
        scenario: the scenario (its robot and obstacles).
        options: physics parameters; default those of the scenario's ``[physics]`` table.
            A ``timestep`` of None is chosen here (the model's ``options`` hold the one
            used): the longest of ``MAX_AUTO_STEP`` and its halvings, in whole fractions of
            the control period, whose linearised step is stable
            (:func:`~contiplan.sim.stability.step_growth`).
        check_step: False skips the stability analysis (a None timestep becomes
            ``MAX_AUTO_STEP``): for kinematics only, or to watch an unstable step fail.

    Raises:
        MujocoMissing: the ``mujoco`` package is not installed.
        InputError: a bad physics parameter, or a given timestep that is unstable.
    """
    if options is None:
        options = PhysicsOptions.from_table(scenario.physics)
    options.slack_of(scenario.robot.n_cables)  # a list for another robot fails here
    period = 1.0 / options.control_rate
    count = max(1, math.ceil(period / MAX_AUTO_STEP - 1e-9))  # steps of the first trial
    if not check_step:
        return _compile(scenario, replace(options, timestep=options.timestep or period / count))
    if options.timestep is not None:
        model = _compile(scenario, options)
        growth = step_growth(model, options.timestep)
        if growth > 1.0 + 1e-9:
            safe = _stable_step(model, period, count)
            hint = (f"use {safe:g} s or leave it out" if safe is not None else
                    "no shorter step is stable either: lower cable_stiffness or "
                    "bending_stiffness")  # fmt: skip
            raise InputError(
                "physics.timestep", options.timestep,
                f"is unstable for these stiffnesses (a step grows the fastest vibration "
                f"by {growth:.3g}x); {hint}",
            )  # fmt: skip
        return model
    trial = _compile(scenario, replace(options, timestep=period / count))
    step = _stable_step(trial, period, count)
    if step is None:
        raise InputError(
            "physics.timestep",
            None,
            f"no stable step down to {period / (count << (AUTO_HALVINGS + 1)):g} s: lower "
            "cable_stiffness or bending_stiffness, or raise the damping",
        )
    if step == trial.options.timestep:
        return trial
    return _compile(scenario, replace(options, timestep=step))


def _stable_step(model: RobotModel, period: float, count: int) -> float | None:
    """The longest of ``period / count`` and its AUTO_HALVINGS halvings [s] that is stable
    for the model, or None. A step's growth does not depend on the step the model was
    compiled with (:func:`step_growth` takes the step apart), so one model tries them all."""
    for _ in range(AUTO_HALVINGS + 1):
        if step_growth(model, period / count) <= 1.0 + 1e-9:
            return period / count
        count *= 2
    return None


def _compile(scenario: Scenario, options: PhysicsOptions) -> RobotModel:
    """The model at ``options.timestep`` (not None)."""
    mujoco = require_mujoco()
    robot, scene = scenario.robot, scenario.scene
    xml = mjcf(robot, scene, options)
    model = mujoco.MjModel.from_xml_string(xml)

    def ids(kind: Any, names: list[str]) -> NDArray[np.int64]:
        return np.array([mujoco.mj_name2id(model, kind, n) for n in names], dtype=np.int64)

    obj = mujoco.mjtObj
    disks = range(1, robot.n_disks + 1)
    cables = cable_names(robot)
    geom_disk = np.zeros(model.ngeom, dtype=np.int64)
    for j in disks:
        for part in ("lo", "link", "hi"):
            g = mujoco.mj_name2id(model, obj.mjOBJ_GEOM, f"tube{j}_{part}")
            if g >= 0:
                geom_disk[g] = j
    geom_obstacle = np.full(model.ngeom, -1, dtype=np.int64)
    for g in range(model.ngeom):
        name = mujoco.mj_id2name(model, obj.mjOBJ_GEOM, g) or ""
        if name.startswith("obstacle"):  # obstacle{i} or obstacle{i}_{j}: see mjcf
            geom_obstacle[g] = int(name[len("obstacle") :].partition("_")[0])
    pivot_bodies = ("link", "disk") if joints_per_gap(robot) == 2 else ("disk",)
    pivots = [[f"{b}{j}_h0" for b in pivot_bodies] for j in disks]
    stage: dict[str, Any] = {}
    if robot.insertion is not None:
        stage = {
            "stage_joint": mujoco.mj_name2id(model, obj.mjOBJ_JOINT, "stage"),
            "stage_actuator": mujoco.mj_name2id(model, obj.mjOBJ_ACTUATOR, "stage_drive"),
            "shaft_geom": mujoco.mj_name2id(model, obj.mjOBJ_GEOM, "shaft"),
            "stage_gains": stage_gains(robot, options),
        }
    return RobotModel(
        robot=robot,
        scene=scene,
        options=options,
        model=model,
        xml=xml,
        disk_bodies=ids(obj.mjOBJ_BODY, [f"disk{j}" for j in disks]),
        pivots=ids(obj.mjOBJ_JOINT, sum(pivots, [])).reshape(len(disks), -1),
        tendons=ids(obj.mjOBJ_TENDON, cables),
        actuators=ids(obj.mjOBJ_ACTUATOR, [f"drive{c[5:]}" for c in cables]),
        obstacle_geoms=np.flatnonzero(geom_obstacle >= 0).astype(np.int64),
        geom_obstacle=geom_obstacle,
        geom_disk=geom_disk,
        straight_lengths=straight_cable_lengths(robot),
        **stage,
    )


def spec_cable_lengths(robot: Robot, q: ArrayLike) -> NDArray[np.float64]:
    """Cable lengths [mm] at configuration q (..., 2N): straight - change, (..., nN)."""
    return straight_cable_lengths(robot) - cable_length_changes(robot, q)
