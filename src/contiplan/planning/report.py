"""The plan's report: what a plan delivered and what was proved about it, as one typed value.

:func:`contiplan.planning.measures.measure_plan` builds it once, after the verification;
``contiplan plan --json``, ``contiplan bench``, the planning service and its client all write
it under the JSON keys declared here on each field (``plan``: the key in ``plan --json`` and
the service's plan answer; ``run``: the key in a run of ``bench --json``, when it has one).
Names say which motion a figure describes: ``raw`` is the planner's waypoint path, before the
shortcut and the smoothing; ``delivered`` is the timed trajectory the user gets.

Standard library only: the client and the service's answer models read the schema without
numpy or a planner.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field
from typing import Any

#: The verdicts of :attr:`PlanReport.status`.
REACHED, FAILED = "reached", "failed"
#: :attr:`PlanReport.reason` of a path the smoothing could not turn into a verified motion.
UNVERIFIED = "the smoothed trajectory could not be verified collision-free"


def _key(plan: str | None, run: str | None = None, doc: str = "", null: bool = False) -> Any:
    """A field's JSON keys (``plan --json``, a bench run), description, and whether JSON
    writes it as ``null`` when it is +inf (a clearance without obstacles)."""
    return field(metadata={"plan": plan, "run": run, "doc": doc, "null": null})


@dataclass(frozen=True)
class RawPath:
    """The planner's path (waypoints joined by straight joint-space edges)."""

    waypoints: int = _key("raw_waypoints", doc="Number of waypoints the planner returned.")
    tip_path_mm: float = _key(
        "tip_path_mm", "raw_tip_path_mm", "Length of the tip's path along the raw path [mm]."
    )
    joint_path_rad: float = _key(
        "joint_path_rad", "joint_path_rad", "Joint-space length of the raw path [rad]."
    )
    min_clearance_mm: float = _key(
        "min_clearance_mm",
        "min_clearance_mm",
        "Lowest clearance along the raw path, edges included [mm].",
        null=True,
    )
    tip_error_mm: float = _key(
        "tip_error_mm",
        "tip_error_mm",
        "Distance from the tip at the last waypoint to the goal [mm].",
    )


@dataclass(frozen=True)
class Delivered:
    """The timed trajectory the user gets (after the shortcut and the smoothing)."""

    method: str = _key(
        "trajectory_method", doc='The delivered trajectory: "quintic-spline" or "quintic-blend".'
    )
    knots: int = _key(
        "trajectory_knots", doc="Points the delivered trajectory passes through at its knot times."
    )
    duration_s: float = _key(
        "trajectory_duration_s", doc="The delivered trajectory's duration [s]."
    )
    speed_limit_rad_s: float = _key(
        "trajectory_max_joint_speed_rad_s",
        doc="The joint speed limit the delivered trajectory was timed with [rad/s].",
    )
    peak_joint_speed_rad_s: float = _key(
        "trajectory_peak_joint_speed_rad_s",
        doc="The delivered trajectory's fastest joint speed, measured [rad/s].",
    )
    tip_path_mm: float = _key(
        "trajectory_tip_path_mm",
        "tip_path_mm",
        "Length of the tip's path along the delivered trajectory [mm].",
    )
    joint_path_rad: float = _key(
        "trajectory_joint_path_rad", doc="Joint-space length of the delivered trajectory [rad]."
    )
    min_clearance_mm: float = _key(
        "trajectory_min_clearance_mm",
        "trajectory_min_clearance_mm",
        "Lowest clearance along the delivered trajectory, sampled [mm].",
        null=True,
    )


@dataclass(frozen=True)
class Verification:
    """What the pipeline proved: the raw path by the planner's check (every path a planner
    calls reached is within the limits, its edges certified by the motion check and its tip
    within the tolerance, or it is not reached), the delivered trajectory by its own
    certification."""

    path_certified: bool = _key(
        None, doc="The raw path is within the limits, every edge certified."
    )
    tip_error_mm: float = _key(None, doc="The raw path's tip error [mm].")
    tolerance_mm: float = _key(None, doc="The goal's tolerance [mm].")
    trajectory_certified: bool = _key(
        "trajectory_verified",
        doc="The delivered trajectory is certified collision-free and clear of the margin.",
    )
    margin_mm: float = _key("margin_mm", doc="The safety margin used [mm].")

    @property
    def goal_reached(self) -> bool:
        """The raw path ends within the goal's tolerance."""
        return self.tip_error_mm <= self.tolerance_mm

    @property
    def delivered(self) -> bool:
        """The user gets a verified trajectory to the goal."""
        return self.path_certified and self.goal_reached and self.trajectory_certified


@dataclass(frozen=True)
class ShapeDeviation:
    """How far a body on an insertion stage strays from the curve its tip traced [mm]."""

    mean: float
    max: float


@dataclass(frozen=True)
class PlanReport:
    """One plan's report: its verdict, both motions' figures and the verification."""

    status: str = _key("status", "status", '"reached" or "failed".')
    reason: str = _key("reason", "reason", "Why it failed; empty when reached.")
    raw: RawPath = _key(None)
    delivered: Delivered = _key(None)
    verification: Verification = _key(None)
    shape_deviation: ShapeDeviation | None = _key(
        "shape_deviation_mm",
        "shape_deviation_mm",
        "Robots on an insertion stage only: mean and max shape deviation [mm].",
    )


def plan_fields(report: PlanReport) -> dict[str, Any]:
    """The report's keys and values as ``plan --json`` writes them (+inf stays +inf:
    the JSON writer makes it ``null``); no ``shape_deviation_mm`` without a stage."""
    return dict(_walk(report, "plan"))


def run_fields(report: PlanReport) -> dict[str, Any]:
    """The report's keys and values in a run of ``bench --json``."""
    return dict(_walk(report, "run"))


def _walk(value: Any, kind: str) -> typing.Iterator[tuple[str, Any]]:
    """(key, value) of each field of ``value`` that has a ``kind`` key, nested ones too."""
    for f in dataclasses.fields(value):
        inner = getattr(value, f.name)
        key = f.metadata.get(kind)
        if key is None:
            if dataclasses.is_dataclass(inner):
                yield from _walk(inner, kind)
        elif isinstance(inner, ShapeDeviation):
            yield key, dataclasses.asdict(inner)
        elif inner is not None:
            yield key, inner


def plan_schema() -> dict[str, tuple[Any, str]]:
    """Each ``plan --json`` key of the report: (its JSON type as a Python annotation, its
    description); what the service's answer model and the client's record are checked
    against."""
    return dict(_schema(PlanReport))


def _schema(cls: type) -> typing.Iterator[tuple[str, tuple[Any, str]]]:
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        kind, key = hints[f.name], f.metadata.get("plan")
        if key is None:
            if dataclasses.is_dataclass(kind):
                yield from _schema(kind)  # type: ignore[arg-type]
            continue
        if kind == ShapeDeviation | None:
            kind = dict[str, float] | None
        elif f.metadata["null"]:
            kind = kind | None
        yield key, (kind, f.metadata["doc"])
