"""Parameters of the physics model: the scenario's ``[physics]`` table, typed.

Units follow the rest of contiplan (mm, rad) with kilograms, newtons and seconds: lengths
[mm], gravity [mm/s^2], stiffness [N mm^2] and [N/mm], forces [N], masses [kg], times [s].

The defaults are sized like the paper's two-segment prototype (Ding et al. 2024, §4.2,
Fig. 14: two 250 mm segments of 5 spacer disks of radius ~30 mm on universal joints, an
elastic backbone, four cables per segment on a 20 mm radius, driven by motors), which the
paper does not specify further; they are ours:

* a disk with its share of joint hardware weighs 30 g (a 60 mm, 5 mm thick printed or
  aluminium disk is 15-40 g), so the robot weighs 0.3 kg;
* the backbone's bending stiffness EI = 0.2 N m^2 (a 2.5 mm spring-steel rod, or the
  springs between the disks): each joint gets ``EI / (its share of the gap)``, 4 N m/rad
  for a 50 mm gap with one joint. Upright, the robot leans on its base joint with about
  0.74 N m per radian (0.3 kg, centre of mass 250 mm up), and the pretensioned cables
  squeeze the chain, which buckles into a zigzag when EI is below about ``8 T l^2`` (one
  joint a gap, 8 cables of tension T through segment 1: 0.1 N m^2 at 20 N; a 0.05 N m^2
  chain does buckle) or ``8 T s^2 / 18`` (two joints a gap, gap s);
* each cable and its drive act as a 50 N/mm spring (a 0.5 mm steel cable 0.5-1 m long is
  40-80 N/mm; the motor's position loop adds compliance), pretensioned with 20 N so that no
  cable goes slack while the others hold the paper's bends (they need about +-10 N),
  limited to 200 N;
* damping of 0.02 N m s/rad per joint and 50 N s/m per servo: the disks' fast modes settle
  within a few control periods, and the damping is what MuJoCo's implicit step integrates
  exactly;
* gravity along -z (the robot stands on its base, as the paper's Fig. 2 draws it);
* commands at 100 Hz (a typical motor-controller loop); physics at 1 kHz or faster, the
  longest step that is stable for the parameters.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from contiplan.errors import InputError
from contiplan.sim.geometry import JOINTS, Joint

#: Standard gravity [mm/s^2].
G = 9810.0


@dataclass(frozen=True)
class PhysicsOptions:
    """The physics model's parameters (``[physics]`` table; CLI > file > these defaults).

    Attributes:
        gravity: acceleration of gravity [mm/s^2], 3 values, in the base frame.
        timestep: physics step [s]; None (the default) picks the longest step, at most
            1 ms and a whole fraction of the control period, for which the model's
            linearised step is stable (:func:`contiplan.sim.stability.step_growth`). A given
            step that is unstable is refused, with the automatic one suggested.
        control_rate: rate [Hz] at which cable commands are updated (held in between).
        disk_mass: mass of one spacer disk with its joint hardware [kg].
        disk_thickness: thickness of a disk [mm] (for its inertia; its radius is d).
        bending_stiffness: EI of the elastic backbone [N mm^2]; each joint gets EI / gap.
        bending_damping: damping of each joint [N mm s/rad] per unit of bend.
        cable_stiffness: stiffness of a cable with its drive, the servo gain [N/mm].
        cable_damping: velocity gain of the cable servo [N s/mm].
        pretension: tension [N] every cable carries in the straight robot (the commands are
            shortened by ``pretension / cable_stiffness``), so that no cable goes slack.
        max_tension: the drives' force limit [N]; cables never push.
        cable_slack: extra length [mm] added to every command: uncalibrated, slack cables
            (the paper names them as an error source); 0 for calibrated cables. One number
            (>= 0) for every cable, or nN numbers, one per cable segment by segment (the
            order of the commands' columns), as calibration measures them (a negative one
            is a cable shorter than nominal).
        settle_time: time [s] the robot holds the start commands before the motion, so the
            error at t = 0 is the start pose's sag, not a transient.
        hold_time: time [s] the robot holds the last commands after the motion.
        joint: ``"cv"`` (twist-free double-Cardan joints, exact) or ``"hooke"`` (plain
            two-hinge universal joints); see :mod:`contiplan.sim.geometry`.
        reference_angles: fixed-arc robots only: a configuration [rad] at which the chain
            is made exact (:func:`contiplan.sim.geometry.gap_links`); default the
            fourth-order fit, exact straight and within 1e-5 mm at the paper's bends.
        contact_timeconst: stiffness of the obstacles' contacts as MuJoCo's time constant [s]
            (at least two timesteps).
    """

    gravity: tuple[float, float, float] = (0.0, 0.0, -G)
    timestep: float | None = None
    control_rate: float = 100.0
    disk_mass: float = 0.03
    disk_thickness: float = 5.0
    bending_stiffness: float = 2.0e5
    bending_damping: float = 20.0
    cable_stiffness: float = 50.0
    cable_damping: float = 0.05
    pretension: float = 20.0
    max_tension: float = 200.0
    cable_slack: float | tuple[float, ...] = 0.0
    settle_time: float = 1.0
    hold_time: float = 1.0
    joint: Joint = "cv"
    reference_angles: tuple[float, ...] | None = None
    contact_timeconst: float = 0.004

    def __post_init__(self) -> None:
        try:
            gravity = tuple(float(v) for v in self.gravity)
        except (TypeError, ValueError):
            raise InputError("physics.gravity", self.gravity, "must be 3 numbers") from None
        if len(gravity) != 3 or not all(math.isfinite(v) for v in gravity):
            raise InputError("physics.gravity", list(gravity), "must be 3 finite numbers")
        object.__setattr__(self, "gravity", gravity)
        positive = ("control_rate", "disk_mass", "disk_thickness", "bending_stiffness",
                    "cable_stiffness", "max_tension", "contact_timeconst")  # fmt: skip
        for name in positive:
            object.__setattr__(self, name, _number(name, getattr(self, name), strict=True))
        for name in ("bending_damping", "cable_damping", "pretension", "settle_time",
                     "hold_time"):  # fmt: skip
            object.__setattr__(self, name, _number(name, getattr(self, name), strict=False))
        object.__setattr__(self, "cable_slack", _slack(self.cable_slack))
        if self.timestep is not None:
            step = _number("timestep", self.timestep, strict=True)
            object.__setattr__(self, "timestep", step)
            ratio = 1.0 / (self.control_rate * step)
            if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-6 * ratio:
                raise InputError(
                    "physics.timestep", step,
                    f"must divide the control period 1/control_rate = "
                    f"{1 / self.control_rate:g} s into whole steps",
                )  # fmt: skip
        if self.contact_timeconst < 2 * (self.timestep or 0.0):
            raise InputError(
                "physics.contact_timeconst", self.contact_timeconst,
                f"must be at least 2 timesteps ({2 * (self.timestep or 0.0):g} s)",
            )  # fmt: skip
        if self.pretension >= self.max_tension:
            limit = f"must be below physics.max_tension = {self.max_tension:g}"
            raise InputError("physics.pretension", self.pretension, limit)
        if self.reference_angles is not None:
            try:
                ref = tuple(float(v) for v in self.reference_angles)
            except (TypeError, ValueError):
                raise InputError("physics.reference_angles", self.reference_angles,
                                 "must be a list of angles [rad]") from None  # fmt: skip
            object.__setattr__(self, "reference_angles", ref)
        if self.joint not in JOINTS:
            raise InputError("physics.joint", self.joint, f"must be one of {', '.join(JOINTS)}")

    def slack_of(self, n_cables: int) -> NDArray[np.float64]:
        """Every cable's slack [mm], shape (n_cables,); InputError when the list form has
        another length (a table written for a robot with another cable count)."""
        slack = np.asarray(self.cable_slack, dtype=float)
        if slack.ndim and len(slack) != n_cables:
            raise InputError("physics.cable_slack", list(self.cable_slack),  # type: ignore[arg-type]
                             f"needs {n_cables} values, one per cable")  # fmt: skip
        return np.broadcast_to(slack, (n_cables,)).copy()

    @property
    def steps_per_command(self) -> int:
        """Physics steps between two command updates (the timestep must be resolved)."""
        if self.timestep is None:
            raise ValueError("the timestep has not been chosen yet (see build_model)")
        return max(1, round(1.0 / (self.control_rate * self.timestep)))

    @classmethod
    def from_table(cls, table: Mapping[str, Any], **overrides: Any) -> PhysicsOptions:
        """Options from a scenario's ``[physics]`` table; ``overrides`` (not None) win.

        Raises:
            InputError: an unknown key (the message lists the known ones) or a bad value.
        """
        known = {f.name for f in fields(cls)}
        for key in table:
            if key not in known:
                names = ", ".join(sorted(known))
                raise InputError(f"physics.{key}", table[key], f"unknown parameter ({names})")
        options = cls(**dict(table))
        changes = {k: v for k, v in overrides.items() if v is not None}
        return replace(options, **changes) if changes else options


def _slack(value: object) -> float | tuple[float, ...]:
    """``cable_slack``: a number >= 0, or a list of finite numbers (one per cable)."""
    if isinstance(value, str | bytes) or not hasattr(value, "__iter__"):
        return _number("cable_slack", value, strict=False)
    items = tuple(value)
    if not items:
        raise InputError("physics.cable_slack", [], "needs one value per cable [mm]")
    out = []
    for i, v in enumerate(items):
        if isinstance(v, bool) or not isinstance(v, int | float | np.number):
            raise InputError(f"physics.cable_slack[{i}]", v, "must be a number [mm]")
        if not math.isfinite(float(v)):
            raise InputError(f"physics.cable_slack[{i}]", v, "must be finite [mm]")
        out.append(float(v))
    return tuple(out)


def _number(name: str, value: object, strict: bool) -> float:
    if isinstance(value, bool):
        raise InputError(f"physics.{name}", value, "must be a number")
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise InputError(f"physics.{name}", value, "must be a number") from None
    if not math.isfinite(v) or v < 0 or (strict and v == 0):
        raise InputError(f"physics.{name}", value, "must be > 0" if strict else "must be >= 0")
    return v
