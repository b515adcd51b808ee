"""The MJCF document of a scenario's robot and obstacles, and the parameters it sets.

One body per spacer disk, chained from the base; each carries the universal joint below it
(see :mod:`contiplan.sim.geometry`; a fixed-arc robot's gaps have two joints, with a light
link body between them), the spring and damper that stand for the elastic backbone, the
disk's mass and inertia, capsules of radius d along the chain's axis (the body tube) and the
holes of the cables that pass it. The nN cables (n per segment, the robot's ``cable_angles``)
are spatial tendons through their holes on the base and on every disk up to the last
disk of their segment, each pulled by a position servo on its length that can only
pull. Obstacles are geoms of their true surface
(spheres of radius D, capsules, boxes, meshes and point clouds as
:mod:`contiplan.sim.obstacles` makes them), so a contact means the body tube touches an
obstacle. With ``robot.self_collision`` the tubes of non-adjacent segments collide with one
another too (physically; such contacts are not robot-obstacle contacts).

A robot on an insertion stage stands on a carriage body, ``stage``, that slides
along the base's z axis (a slide joint, its qpos the insertion s) and carries the whole chain
with the cables' base holes; a position servo drives it to the commanded s (see
:func:`stage_gains`). The shaft, a capsule of radius d from ``(0, 0, min)`` to the carriage
at ``(0, 0, s)``, collides with the obstacles like the tubes; it grows and shrinks with s
(:meth:`~contiplan.sim.model.RobotModel.fit_shaft`), so that it is always the body the planner sees.

MuJoCo works in SI units here (m, kg, s): the document is written from millimetres.
:func:`contiplan.sim.model.build_model` compiles it into a
:class:`~contiplan.sim.model.RobotModel`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from contiplan.errors import InputError
from contiplan.robot.cables import cable_angles, cable_radii
from contiplan.robot.kinematics import Robot
from contiplan.scene.obstacles import Scene
from contiplan.sim.geometry import HINGE_AXES, gap_links, gap_segments, joints_per_gap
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
    of at most 1 ms: it adds nothing to
    :func:`~contiplan.sim.stability.step_growth`'s worries. With the velocity feed-forward of
    :meth:`~contiplan.sim.model.RobotModel.stage_control` and the weight's feed-forward in the
    servo's bias, what is left of the stage's error is the acceleration term ``a / w^2``
    (0.03 mm at 1 m/s^2) and the chain's reaction while it bends.
    """
    mass = sliding_mass(robot, options)
    omega = 2 * math.pi * STAGE_FREQUENCY_HZ
    return mass * omega**2, 2 * STAGE_DAMPING_RATIO * mass * omega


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
    cables = cable_names(robot)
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


def cable_names(robot: Robot) -> list[str]:
    """The cables' names in the MJCF (``cable<segment>_<cable>``), segment-major order."""
    per = robot.cables_per_segment
    return [f"cable{i + 1}_{m + 1}" for i in range(robot.n_segments) for m in range(per)]


def _f(x: float) -> str:
    return repr(float(x))


def _v(values: ArrayLike) -> str:
    return " ".join(_f(v) for v in np.asarray(values, dtype=float).ravel())
