"""The MuJoCo model of a scenario's robot and obstacles (MJCF built from the scenario).

One body per spacer disk, chained from the base; each carries the universal joint below it
(see :mod:`contiplan.sim.geometry`; a fixed-arc robot's gaps have two joints, with a light
link body between them), the spring and damper that stand for the elastic backbone, the
disk's mass and inertia, capsules of radius d along the chain's axis (the body tube) and the
holes of the cables that pass it. The nN cables (n per segment, the robot's ``cable_angles``,
SPEC §14) are spatial tendons through their holes on the base and on every disk up to the last
disk of their segment (SPEC §3), each pulled by a position servo on its length that can only
pull. Obstacles are geoms of their true surface
(spheres of radius D, capsules, boxes, meshes and point clouds as
:mod:`contiplan.sim.obstacles` makes them), so a contact means the body tube touches an
obstacle. With ``robot.self_collision`` the tubes of non-adjacent segments collide with one
another too (physically; such contacts are not robot-obstacle contacts).

A robot on an insertion stage (SPEC §14) stands on a carriage body, ``stage``, that slides
along the base's z axis (a slide joint, its qpos the insertion s) and carries the whole chain
with the cables' base holes; a position servo drives it to the commanded s (see
:func:`stage_gains`). The shaft, a capsule of radius d from ``(0, 0, min)`` to the carriage
at ``(0, 0, s)``, collides with the obstacles like the tubes; it grows and shrinks with s
(:meth:`RobotModel.fit_shaft`), so that it is always the body the planner sees.

MuJoCo works in SI units here (m, kg, s): the model is built from millimetres and every
length read back is converted to millimetres.
"""

from __future__ import annotations

import importlib
import math
from dataclasses import dataclass, replace
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import null_space

from contiplan.errors import ContiplanError, InputError
from contiplan.io.scenario import Scenario
from contiplan.robot.cables import (
    cable_angles,
    cable_length_changes,
    cable_radii,
    straight_cable_lengths,
)
from contiplan.robot.kinematics import Robot
from contiplan.scene.obstacles import Scene
from contiplan.sim.geometry import (
    HINGE_AXES,
    gap_links,
    gap_segments,
    hinge_angles,
    joints_per_gap,
)
from contiplan.sim.obstacles import Geom, M, obstacle_geoms
from contiplan.sim.options import PhysicsOptions

#: Rotor inertia of the joints that need one, as a fraction of the disk's (see mjcf).
ARMATURE = 0.01
#: The insertion stage's carriage [kg] (what slides besides the robot's disks).
STAGE_MASS = 0.1
#: Natural frequency [Hz] and damping ratio of the stage's position servo with the whole
#: sliding mass on it (see :func:`stage_gains`).
STAGE_FREQUENCY_HZ = 30.0
STAGE_DAMPING_RATIO = 1.0
#: The longest physics step [s] the automatic choice tries, and how often it halves it.
MAX_AUTO_STEP = 1e-3
AUTO_HALVINGS = 8

MISSING_MUJOCO = "simulate needs the optional 'mujoco' package: pip install 'contiplan[sim]'"


class MujocoMissing(ContiplanError):
    """The optional ``mujoco`` package is not installed."""

    def __init__(self) -> None:
        super().__init__(MISSING_MUJOCO)


def require_mujoco() -> ModuleType:
    """The ``mujoco`` module; raises :class:`MujocoMissing` when it cannot be imported."""
    try:
        return importlib.import_module("mujoco")
    except ImportError:
        raise MujocoMissing() from None


@dataclass(frozen=True)
class RobotModel:
    """A compiled MuJoCo model of a scenario and how its parts map to contiplan's.

    Attributes:
        robot: the robot; scene: its obstacles; options: the physics parameters.
        model: the ``mujoco.MjModel``; xml: the MJCF it was compiled from.
        disk_bodies: MuJoCo body ids of disks 1..N*k, shape (N*k,).
        pivots: ids of the first hinge of every joint, whose anchor is the joint's centre,
            shape (N*k, G), gap by gap (G joints a gap).
        tendons: tendon ids of the nN cables, segment-major (SPEC §9 order), shape (nN,).
        actuators: actuator ids pulling them, same order, shape (nN,).
        obstacle_geoms: geom ids of the obstacles, shape (G,): the spheres' and every geom
            of the other shapes (:mod:`contiplan.sim.obstacles`).
        geom_obstacle: for every geom id, the obstacle it belongs to, -1 for others: its
            index in :func:`obstacles` (the spheres, then the other shapes).
        geom_disk: for every geom id, the disk (1..N*k) it belongs to, 0 for others.
        straight_lengths: cable lengths [mm] of the straight robot, shape (nN,).
        stage_joint, stage_actuator, shaft_geom: ids of the insertion stage's slide joint,
            its servo and the shaft's geom (SPEC §14), -1 without a stage.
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
        :func:`contiplan.robot.kinematics.disk_frames` (SPEC §2) up to the chain's fit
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
        stage's current s (SPEC §14: the shaft above the stage's foot is the body; below it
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
        the configured slack (SPEC §3: a positive change shortens the cable).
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
            the control period, whose linearised step is stable (:func:`step_growth`).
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
    cables = _cable_names(robot)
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


def sliding_mass(robot: Robot, options: PhysicsOptions) -> float:
    """What the insertion stage moves [kg]: its carriage, the disks and the light links
    between a fixed-arc gap's joints (the tubes and sites weigh nothing)."""
    links = robot.n_disks if joints_per_gap(robot) == 2 else 0
    return STAGE_MASS + options.disk_mass * (robot.n_disks + ARMATURE * links)


def stage_gains(robot: Robot, options: PhysicsOptions) -> tuple[float, float]:
    """(kp [N/m], kv [N s/m]) of the stage's position servo: the sliding mass m on it rings
    at STAGE_FREQUENCY_HZ with STAGE_DAMPING_RATIO, ``kp = m w^2``, ``kv = 2 zeta m w``.

    At 30 Hz the servo is far stiffer along z than the backbone is in bending (its
    slowest bending modes are a few Hz), and ``w h`` stays below 0.2 at the automatic step
    of at most 1 ms: it adds nothing to :func:`step_growth`'s worries. With the velocity
    feed-forward of :meth:`RobotModel.stage_control` and the weight's feed-forward in the
    servo's bias, what is left of the stage's error is the acceleration term ``a / w^2``
    (0.03 mm at 1 m/s^2) and the chain's reaction while it bends.
    """
    mass = sliding_mass(robot, options)
    omega = 2 * math.pi * STAGE_FREQUENCY_HZ
    return mass * omega**2, 2 * STAGE_DAMPING_RATIO * mass * omega


def step_growth(model: RobotModel, timestep: float, q: ArrayLike | None = None) -> float:
    """How much one physics step amplifies the fastest vibration: the spectral radius of
    MuJoCo's ``implicitfast`` step linearised at configuration q (default straight).

    The step is ``v' = v + h (M + h D)^-1 (-K x - D v)``, ``x' = x + h v'``, with M the
    inertia matrix, K the joints' springs plus every cable's servo gain (``J^T kp J``, all
    cables taut), D the joints' dampers plus the servos' velocity gains, h the step; the
    cv joints' ties are taken as exact. Above 1 the simulation blows up (or rings at the
    force limits, which is worse: it looks plausible); the damping is implicit in
    ``implicitfast``, so heavily damped fast modes do not count against the step.
    """
    mujoco = require_mujoco()
    m = model.model
    if q is None:  # straight, and on a stage at the s of its range nearest 0
        q = np.zeros(model.robot.dof)
        if model.robot.insertion is not None:
            q[0] = np.clip(0.0, *model.robot.insertion)
    data = model.data_at(q)
    nv = m.nv
    eye = np.eye(nv)
    inertia = np.empty((nv, nv))
    column = np.empty(nv)
    for i in range(nv):
        mujoco.mj_mulM(m, data, column, eye[i])
        inertia[:, i] = column
    o = model.options
    jac = tendon_jacobian(model, data)
    dof_joint = m.dof_jntid
    stiffness = np.diag(m.jnt_stiffness[dof_joint]) + (o.cable_stiffness / M) * jac.T @ jac
    damping = np.diag(m.dof_damping) + (o.cable_damping / M) * jac.T @ jac
    if model.stage_joint >= 0:  # the stage's servo, a spring and damper on its slide
        slide = int(m.jnt_dofadr[model.stage_joint])
        stiffness[slide, slide] += model.stage_gains[0]
        damping[slide, slide] += model.stage_gains[1]
    basis = free_basis(model)
    mass, k, d = (basis.T @ a @ basis for a in (inertia, stiffness, damping))
    n, h = len(mass), timestep
    accel = np.linalg.solve(mass + h * d, np.hstack([-k, -d]))  # (n, 2n): on [x, v]
    step = np.zeros((2 * n, 2 * n))
    step[n:] = np.eye(2 * n)[n:] + h * accel
    step[:n] = np.eye(2 * n)[:n] + h * step[n:]
    return float(np.abs(np.linalg.eigvals(step)).max())


def tendon_jacobian(model: RobotModel, data: Any) -> NDArray[np.float64]:
    """d(cable length)/d(joint velocity) at data's pose, shape (nN, nv) [m/rad], SPEC §9
    order: MuJoCo's sparse tendon Jacobian (recomputed for the pose), made dense."""
    mujoco = require_mujoco()
    m = model.model
    mujoco.mj_fwdPosition(m, data)
    dense = np.zeros((m.ntendon, m.nv))
    mujoco.mju_sparse2dense(dense, data.ten_J, m.ten_J_rownnz, m.ten_J_rowadr, m.ten_J_colind)
    return dense[model.tendons]


def free_basis(model: RobotModel, stage: bool = True) -> NDArray[np.float64]:
    """Orthonormal basis of the joint motions the cv joints' ties allow, shape (nv, nv -
    neq): the tied hinge pairs turn together (see :func:`mjcf`).

    Args:
        model: the model.
        stage: False leaves out the insertion stage's slide (a robot on a stage): the
            motions of the chain alone, the stage held by its servo, as the statics
            (:mod:`contiplan.sim.statics`) take them. Its columns are then zero on the
            slide's dof (shape (nv, nv - neq - 1)).
    """
    m = model.model
    held = [] if stage or model.stage_joint < 0 else [int(m.jnt_dofadr[model.stage_joint])]
    ties = np.zeros((m.neq + len(held), m.nv))
    for e in range(m.neq):
        ties[e, m.jnt_dofadr[m.eq_obj1id[e]]] = 1.0
        ties[e, m.jnt_dofadr[m.eq_obj2id[e]]] = -1.0
    for e, dof in enumerate(held):
        ties[m.neq + e, dof] = 1.0
    return null_space(ties) if len(ties) else np.eye(m.nv)


def mjcf(robot: Robot, scene: Scene, options: PhysicsOptions) -> str:
    """The MJCF document of the model (SI units); see the module docstring.

    Args:
        robot: the robot; scene: its obstacles; options: physics parameters (their
            timestep chosen).
    """
    o = options
    step = o.timestep
    if step is None:
        raise ValueError("the timestep has not been chosen yet (see build_model)")
    k, n_disks = robot.disks_per_segment, robot.n_disks
    d, radii = robot.body_radius * M, cable_radii(robot) * M
    links = gap_links(robot, o.reference_angles)[gap_segments(robot)] * M  # (N*k, 2): a, w
    per_gap = joints_per_gap(robot)
    psi = cable_angles(robot)
    per = robot.cables_per_segment
    cables = _cable_names(robot)
    holes = [(r * np.cos(p), r * np.sin(p)) for r, p in zip(radii, psi, strict=True)]
    axes = HINGE_AXES[o.joint]
    # Bending stiffness per joint: each of a gap's G joints stands for 1/G of the backbone
    # between two disks, K = EI G / gap [N m/rad]. A cv joint's bend vector is (2u, v) for
    # hinge angles (u, v, u), so its two x hinges take 2K each and its y hinge K:
    # (1/2) K |b|^2 = 2 (1/2) 2K u^2 + (1/2) K v^2 to second order. Damping alike.
    share = (2.0, 1.0, 2.0) if o.joint == "cv" else (1.0, 1.0)
    mass = o.disk_mass
    radius, thick = robot.body_radius * M, o.disk_thickness * M
    inertia = np.array([(3 * radius**2 + thick**2) / 12] * 2 + [radius**2 / 2]) * mass
    light = ARMATURE * mass  # a link between two joints: a short piece of backbone

    def hinges(indent: str, body: str, pivot: float, gap: float) -> list[str]:
        stiffness = o.bending_stiffness * M**2 * per_gap / gap  # EI: N mm^2 -> N m^2
        damping = o.bending_damping * M  # N mm s -> N m s
        # Straight, a cv joint's two x hinges are collinear: the inertia matrix is singular
        # (the equality ties them, but MuJoCo factorises it first). A rotor inertia of 1 %
        # of the disk's about the joint regularises it.
        rotor = ARMATURE * mass * (pivot**2 + radius**2) if o.joint == "cv" else 0.0
        return [
            f'{indent}<joint name="{body}_h{a}" type="hinge" axis="{_v(axis)}" '
            f'pos="0 0 {_f(-pivot)}" stiffness="{_f(weight * stiffness)}" '
            f'damping="{_f(weight * damping)}" armature="{_f(rotor)}"/>'
            for a, (axis, weight) in enumerate(zip(axes, share, strict=True))
        ]

    collide = _collision_bits(robot)

    def tube(indent: str, name: str, z0: float, z1: float, segment: int) -> str:
        contype, conaffinity = collide[segment]
        return (f'{indent}<geom name="{name}" type="capsule" fromto="0 0 {_f(z0)} 0 0 {_f(z1)}" '
                f'size="{_f(d)}" contype="{contype}" conaffinity="{conaffinity}"/>')  # fmt: skip

    assets, obstacle_lines = [], []
    for i, obstacle in enumerate(obstacles(scene)):
        parts = obstacle_geoms(obstacle)
        for j, geom in enumerate(parts):
            name = f"obstacle{i}" if len(parts) == 1 else f"obstacle{i}_{j}"
            if geom.vertices is not None:
                assets.append(_mesh_asset(name, geom))
            obstacle_lines.append(
                f'    <geom name="{name}" {_placement(name, geom)} contype="0" conaffinity="1" '
                f'solref="{_f(o.contact_timeconst)} 1" rgba="0.8 0.3 0.3 0.5"/>'
            )
    many = len(obstacle_lines) > MANY_GEOMS
    arena = [f'  <size memory="{_arena_mb(len(obstacle_lines))}M"/>'] if many else []

    lines = [
        '<mujoco model="contiplan">',
        '  <compiler angle="radian" autolimits="true"/>',
        f'  <option timestep="{_f(step)}" gravity="{_v(np.asarray(o.gravity) * M)}" '
        'integrator="implicitfast"/>',
        "  <default>",
        # Robot tubes collide with obstacles only (contype/conaffinity), never with each
        # other: neighbouring tubes overlap at every joint by construction.
        '    <geom contype="0" conaffinity="0" mass="0" rgba="0.55 0.6 0.7 0.6"/>',
        '    <site size="0.001" rgba="0.9 0.2 0.1 1"/>',
        "  </default>",
        *arena,
        *(["  <asset>", *assets, "  </asset>"] if assets else []),
        "  <worldbody>",
    ]
    depth, closing = "    ", []
    if robot.insertion is not None:
        # the carriage: everything of the robot's rides on it, the obstacles stay put
        low, high = (v * M for v in robot.insertion)
        lines += obstacle_lines
        lines += [
            f'{depth}<body name="stage" pos="0 0 0">',
            f'{depth}  <joint name="stage" type="slide" axis="0 0 1" range="{_f(low)} '
            f'{_f(high)}"/>',
            f'{depth}  <inertial pos="0 0 0" mass="{_f(STAGE_MASS)}" '
            f'diaginertia="{_v(np.full(3, STAGE_MASS * radius**2 / 2))}"/>',
            # sized to run from (0, 0, min) to the carriage by RobotModel.fit_shaft
            f'{depth}  <geom name="shaft" type="capsule" fromto="0 0 {_f(low - high)} 0 0 0" '
            f'size="{_f(d)}" contype="1" conaffinity="0"/>',
        ]
        closing.append(depth)
        depth += "  "
    lines.append(f'{depth}<geom name="base_tube" type="capsule" fromto="0 0 0 0 0 '
                 f'{_f(links[0, 0])}" size="{_f(d)}"/>')  # fmt: skip
    for name, (x, y) in zip(cables, holes, strict=True):
        lines.append(f'{depth}<site name="{name}@0" pos="{_f(x)} {_f(y)} 0"/>')
    if robot.insertion is None:
        lines += obstacle_lines
    for j in range(1, n_disks + 1):
        a, w = links[j - 1]
        gap = 2 * a + w
        segment = (j - 1) // k  # 0-based segment of disk j
        if per_gap == 2:
            inner = depth + "  "
            lines += [
                f'{depth}<body name="link{j}" pos="0 0 {_f(a + w / 2)}">',
                f'{inner}<inertial pos="0 0 0" mass="{_f(light)}" '
                f'diaginertia="{_v(inertia * ARMATURE)}"/>',
                *hinges(inner, f"link{j}", w / 2, gap),
                tube(inner, f"tube{j}_link", -w / 2, w / 2, segment),
            ]
            closing.append(depth)
            depth, offset = inner, w / 2 + a
        else:
            offset = 2 * a
        inner = depth + "  "
        lines += [
            f'{depth}<body name="disk{j}" pos="0 0 {_f(offset)}">',
            f'{inner}<inertial pos="0 0 0" mass="{_f(mass)}" diaginertia="{_v(inertia)}"/>',
            *hinges(inner, f"disk{j}", a, gap),
            tube(inner, f"tube{j}_lo", -a, 0.0, segment),
        ]
        closing.append(depth)
        if j < n_disks:
            lines.append(tube(inner, f"tube{j}_hi", 0.0, links[j, 0], j // k))  # up to gap j+1
        for c, (name, (x, y)) in enumerate(zip(cables, holes, strict=True)):
            if c // per >= segment:  # cables of segment i pass the disks of segments 1..i
                lines.append(f'{inner}<site name="{name}@{j}" pos="{_f(x)} {_f(y)} 0"/>')
        depth = inner
    lines += [f"{indent}</body>" for indent in reversed(closing)]
    lines.append("  </worldbody>")

    if o.joint == "cv":
        # The mirrored Hooke joints of a cv joint turn together; solref at the stiffest
        # MuJoCo allows for the step (they stand for rigid parts).
        bodies = [f"{b}{j}" for j in range(1, n_disks + 1)
                  for b in (("link", "disk") if per_gap == 2 else ("disk",))]  # fmt: skip
        lines.append("  <equality>")
        lines += [
            f'    <joint joint1="{b}_h2" joint2="{b}_h0" polycoef="0 1 0 0 0" '
            f'solref="{_f(2 * step)} 1" solimp="0.9999 0.9999 0.001"/>'
            for b in bodies
        ]
        lines.append("  </equality>")

    lines.append("  <tendon>")
    for c, name in enumerate(cables):
        last = (c // per + 1) * k
        lines.append(f'    <spatial name="{name}" width="0.0005">')
        lines += [f'      <site site="{name}@{j}"/>' for j in range(last + 1)]
        lines.append("    </spatial>")
    lines.append("  </tendon>")

    kp, kv = o.cable_stiffness / M, o.cable_damping / M  # N/mm -> N/m, N s/mm -> N s/m
    lines.append("  <actuator>")
    for name in cables:
        # force = kp (target - length) - kv d(length)/dt, limited to [-max, 0]: a cable pulls
        # (negative force along its length) and goes slack instead of pushing.
        lines.append(
            f'    <general name="drive{name[5:]}" tendon="{name}" gainprm="{_f(kp)}" '
            f'biastype="affine" biasprm="0 {_f(-kp)} {_f(-kv)}" forcelimited="true" '
            f'forcerange="{_f(-o.max_tension)} 0"/>'
        )
    if robot.insertion is not None:
        # force = kp (ctrl - s) - kv ds/dt + the sliding weight's feed-forward (gravity's
        # pull along the slide is the same in every pose: the cables are internal to it)
        kp_stage, kv_stage = stage_gains(robot, o)
        weight = -sliding_mass(robot, o) * o.gravity[2] * M  # N, up when gravity is down
        lines.append(
            f'    <general name="stage_drive" joint="stage" gainprm="{_f(kp_stage)}" '
            f'biastype="affine" biasprm="{_f(weight)} {_f(-kp_stage)} {_f(-kv_stage)}"/>'
        )
    lines += ["  </actuator>", "</mujoco>"]
    return "\n".join(lines) + "\n"


def obstacles(scene: Scene) -> tuple[Any, ...]:
    """The scene's obstacles in the physics model's order (contact events' indices): the
    spheres, then the other shapes."""
    return (*scene.obstacles, *scene.shapes)


#: Above this many obstacle geoms the model sizes MuJoCo's arena itself: a tube pressed into a
#: point cloud or a mesh's pyramids touches many geoms at once, each contact taking memory for
#: its constraints (about 5 kB measured; ARENA_PER_GEOM allows a few contacts per geom). The
#: arena is allocated untouched, so a large one costs address space, not memory.
MANY_GEOMS = 64
ARENA_PER_GEOM = 32 * 1024
ARENA_BASE_MB = 16


def _arena_mb(geoms: int) -> int:
    """MuJoCo's arena [MB] for a model with this many obstacle geoms."""
    return ARENA_BASE_MB + math.ceil(geoms * ARENA_PER_GEOM / 2**20)


#: The most segments whose self-collision the model's contact bitmasks can tell apart.
MAX_SELF_COLLISION_SEGMENTS = 30


def _collision_bits(robot: Robot) -> list[tuple[int, int]]:
    """(contype, conaffinity) of every segment's tubes. Bit 0 meets the obstacles (their
    conaffinity is 1). With self-collision, segment s also carries bit s + 1 in its contype
    and the bits of the segments at least two away in its conaffinity, so that tubes of
    non-adjacent segments collide, and those of one segment or of neighbours never (they
    overlap at every joint by construction)."""
    n = robot.n_segments
    if not robot.self_collision:
        return [(1, 0)] * n
    if n > MAX_SELF_COLLISION_SEGMENTS:
        raise InputError("robot.self_collision", True, f"the physics model tells at most "
                         f"{MAX_SELF_COLLISION_SEGMENTS} segments apart ({n} here)")  # fmt: skip
    return [(1 | 1 << (s + 1), sum(1 << (t + 1) for t in range(n) if abs(t - s) >= 2))
            for s in range(n)]  # fmt: skip


def _placement(name: str, geom: Geom) -> str:
    """The MJCF attributes placing an obstacle geom (type, size, position, orientation)."""
    out = f'type="{geom.type}"'
    if geom.vertices is not None:
        return out + f' mesh="{name}"'
    if geom.size:
        out += f' size="{_v(geom.size)}"'
    if geom.fromto is not None:
        out += f' fromto="{_v(geom.fromto)}"'
    if geom.pos is not None:
        out += f' pos="{_v(geom.pos)}"'
    if geom.quat is not None:
        out += f' quat="{_v(geom.quat)}"'
    return out


def _mesh_asset(name: str, geom: Geom) -> str:
    """A mesh asset [m] (nine significant digits: a nanometre in a metre)."""
    assert geom.vertices is not None
    vertex = " ".join(f"{v:.9g}" for v in np.asarray(geom.vertices, dtype=float).ravel())
    face = ""
    if geom.faces is not None:
        face = ' face="' + " ".join(str(int(i)) for i in np.asarray(geom.faces).ravel()) + '"'
    return f'    <mesh name="{name}" vertex="{vertex}"{face}/>'


def spec_cable_lengths(robot: Robot, q: ArrayLike) -> NDArray[np.float64]:
    """Cable lengths [mm] of SPEC §3 at configuration q (..., 2N): straight - change, (..., nN)."""
    return straight_cable_lengths(robot) - cable_length_changes(robot, q)


def _cable_names(robot: Robot) -> list[str]:
    per = robot.cables_per_segment
    return [f"cable{i + 1}_{m + 1}" for i in range(robot.n_segments) for m in range(per)]


def _f(x: float) -> str:
    return repr(float(x))


def _v(values: ArrayLike) -> str:
    return " ".join(_f(v) for v in np.asarray(values, dtype=float).ravel())
