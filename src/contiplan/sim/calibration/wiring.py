"""Which column drives which cable: the wiring, identified from a recording of single pulls.

In a *pull recording* one cable at a time is pulled and released while the others stay put
(slack, or held), and a tracker records the tip. :func:`identify` finds, from the motion
alone (never from labels), for every command column: the segment and cable it drives, its
sign, and the direction its pull bends the robot to (the hole's angle).

The physics it rests on (:mod:`contiplan.robot.cables`): a cable of segment k runs through
the disks of segments 1..k and ends on segment k's last disk. Pulled alone, its tension
bends segments 1..k towards its hole, at about one curvature (the same moment acts all
along them), and the segments beyond follow straight. So

* the tip deflects in the direction of the hole's angle ``psi`` (the bend direction gamma
  of the shortened cable);
* the deflection per mm of pull depends on the segment: with segments 1..k bent at one
  curvature and the rest a straight lever, ``d tip / d l = (L - S_k / 2) / r`` for small
  bends (S_k the length up to segment k's end, L the robot's): a proximal segment's cable
  moves the tip the most per mm (the model's own numbers come from its kinematics,
  :func:`model_gains`);
* a cable pulls but never pushes: the tip leaves the straight pose while the cable is
  shortened and comes back while it is released; leaving it, the tip comes lower along the
  base's axis, whichever way it bends. The sign of a column is the sign of the change of
  its value that lowers the tip.

Per column: the steps where only it moves (every other column still), of those the taut
ones (the tip deflected from its rest position, the median of where the columns' single
moves start, by ENGAGED of its largest deflection or more, in the base frame: the
scenario's ``[calibration]`` pose undone), its sign from them, the direction the tip moves
in as the cable shortens, and the lateral motion per mm along it. Then the columns are
matched to the cables (scipy's assignment on a cost: each column's direction against the
cable's hole angle, at ANGLE_SIGMA_DEG, and its gain per mm against the model's times a
common factor, at GAIN_SIGMA in log; the factor scanned, the cheapest matching kept). A
column's confidence is ``1 - exp(-delta / 2)``, delta the extra cost of the best matching
that gives it another cable (a likelihood ratio: 0 when another cable fits as well), times
how consistently its moves say its sign. The recording cannot tell (:class:`Unclear`) when
a column never moves alone, moves the tip too little, or its confidence is below
MIN_CONFIDENCE.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

from contiplan.io.scenario import Scenario
from contiplan.robot.cables import cable_angles, cable_length_changes
from contiplan.robot.kinematics import Robot, tip

#: A step moves a column when its value changes by more than this [mm]; the others are
#: still when each changes by less than STILL of that step (and at most STILL_MM).
MOVE_MM = 0.05
STILL = 0.1
STILL_MM = 0.05
#: The fewest single-column steps, and the smallest lateral deflection [mm], that tell.
MIN_STEPS = 3
MIN_DEFLECTION_MM = 2.0
#: Deflections below this fraction of a column's largest are left out of its direction
#: and gain (there the cable is still taking up its slack).
ENGAGED = 0.2
#: The matching's cost scales: a direction off by ANGLE_SIGMA_DEG, or a gain off by a
#: factor exp(GAIN_SIGMA), costs 1.
ANGLE_SIGMA_DEG = 10.0
GAIN_SIGMA = 0.2
#: The common gain factors scanned (the real robot's cables stretch, its drive slips).
GAIN_FACTORS = np.exp(np.linspace(math.log(0.2), math.log(2.0), 61))
#: Below this confidence a column's wiring is not told.
MIN_CONFIDENCE = 0.5
#: The bend [rad] at which the model's gains are taken (small: the linear regime).
PROBE_RAD = 0.02


class Unclear(Exception):
    """The recording cannot tell the wiring; ``column`` names the column at fault."""

    def __init__(self, column: str, why: str, partial: Wiring | None = None) -> None:
        self.column = column
        self.why = why
        self.partial = partial
        super().__init__(f"column {column}: {why}")


@dataclass(frozen=True)
class Pull:
    """What one column's single moves show.

    Attributes:
        column: its name.
        direction_deg: the direction of the tip's deflection in the base frame [deg].
        gain: the lateral deflection's growth per mm of the column's value [mm/mm] (> 0).
        sign: +1 when raising the value takes the tip away from rest (pulls), else -1.
        sign_consistency: how consistently the moves say so (0..1).
        deflection_mm: the largest lateral deflection [mm].
        steps: the single moves seen.
    """

    column: str
    direction_deg: float
    gain: float
    sign: int
    sign_consistency: float
    deflection_mm: float
    steps: int


@dataclass(frozen=True)
class Wiring:
    """The identified wiring.

    Attributes:
        cables: column -> (segment, cable, sign), numbered from 1 as ``dl_<segment>_<cable>``.
        confidence: column -> 0..1.
        hole_angles_deg: per segment, the direction each of its cables bends the robot to
            [deg, base frame], in cable order.
        gain_factor: the measured gains over the model's (the common factor).
        pulls: what each column showed.
    """

    cables: dict[str, tuple[int, int, int]]
    confidence: dict[str, float]
    hole_angles_deg: list[list[float]]
    gain_factor: float
    pulls: dict[str, Pull]


def model_gains(robot: Robot) -> NDArray[np.float64]:
    """The model's lateral tip deflection per mm of pull of each cable alone [mm/mm],
    shape (nN,): segments 1..k bent at one curvature towards the cable's hole (module
    docstring), PROBE_RAD in all."""
    per, n = robot.cables_per_segment, robot.n_segments
    psi = cable_angles(robot)
    lengths = np.asarray(robot.segment_lengths, dtype=float)
    lift = [robot.insertion[0]] if robot.insertion else []
    straight = tip(robot, np.array([*lift, *np.zeros(2 * n)]))
    out = np.empty(robot.n_cables)
    for c in range(robot.n_cables):
        k = c // per + 1
        bends = np.zeros(2 * n)
        bends[0 : 2 * k : 2] = PROBE_RAD * lengths[:k] / lengths[:k].sum()
        bends[1 : 2 * k : 2] = psi[c]
        q = np.array([*lift, *bends])
        pulled = cable_length_changes(robot, q)[c]
        out[c] = float(np.linalg.norm((tip(robot, q) - straight)[:2])) / pulled
    return out


def pulls(scenario: Scenario, columns: dict[str, NDArray], tips: NDArray) -> dict[str, Pull]:
    """Each column's single moves (module docstring).

    Args:
        scenario: the robot's scenario (its ``[calibration]`` pose maps the tracker's tips
            into the base frame).
        columns: column name -> its values [mm], shape (n,) each.
        tips: the measured tip [mm], tracker's frame, shape (n, 3), NaN where not measured.

    Raises:
        Unclear: a column never moves alone, or moves the tip too little.
    """
    names = list(columns)
    values = np.column_stack([columns[c] for c in names])
    rotation = scenario.calibration.rotation if scenario.calibration else np.eye(3)
    base = tips @ rotation  # R^T p: lateral directions in the base frame
    step = np.diff(values, axis=0)
    seen = np.all(np.isfinite(base), axis=1)
    both = seen[1:] & seen[:-1]
    alone = {}
    for j, name in enumerate(names):
        others = np.abs(np.delete(step, j, axis=1)).max(axis=1, initial=0.0)
        moved = np.abs(step[:, j])
        alone[name] = (moved > MOVE_MM) & (others < np.minimum(STILL * moved, STILL_MM)) & both
    starts = [base[np.flatnonzero(a & ~np.concatenate([[False], a[:-1]]))] for a in alone.values()]
    rest = np.median(np.vstack([s for s in starts if len(s)] or [base[seen][:1]]), axis=0)
    return {name: _pull(name, values[:, j], base - rest, step[:, j], alone[name])
            for j, name in enumerate(names)}  # fmt: skip


def _pull(name: str, value: NDArray, offset: NDArray, step: NDArray, alone: NDArray) -> Pull:
    """One column's :class:`Pull` from its single steps (``alone``, shape (n - 1,))."""
    count = int(alone.sum())
    if count < MIN_STEPS:
        raise Unclear(name, f"moves alone in {count} steps (every other column still): a "
                      "pull recording moves one cable at a time, at least "
                      f"{MIN_STEPS} steps each")  # fmt: skip
    lateral = offset[:, :2]
    size = np.linalg.norm(lateral, axis=1)
    steps = np.flatnonzero(alone)
    rows = np.unique(np.concatenate([steps, steps + 1]))
    largest = float(size[rows].max())
    if largest < MIN_DEFLECTION_MM:
        raise Unclear(name, f"its moves deflect the tip by {largest:.3g} mm at most (less "
                      f"than {MIN_DEFLECTION_MM:g} mm): too little motion to tell its "
                      "cable")  # fmt: skip
    # the taut steps: the cable holds the tip off the rest position at both ends (while it
    # takes up its slack the tip says nothing of it)
    taut = steps[(size[steps] >= ENGAGED * largest) & (size[steps + 1] >= ENGAGED * largest)]
    if len(taut) < 2:
        taut = steps
    # the sign: a pull lowers the tip along the base's axis, wherever it bends to (the
    # lateral offset from rest would do too, but a pull may start where the last one left
    # the tip, on the other side)
    lowered = -np.diff(offset[:, 2])[taut] * step[taut]
    total = float(np.abs(lowered).sum())
    sign = 1 if lowered.sum() >= 0 else -1
    consistency = abs(float(lowered.sum())) / total if total > 0 else 0.0
    # the direction: where the tip goes as the cable shortens
    moved = (np.diff(lateral, axis=0)[taut] * (sign * step[taut])[:, None]).sum(axis=0)
    direction = math.degrees(math.atan2(moved[1], moved[0]))
    along = np.diff(lateral, axis=0)[taut] @ (moved / max(float(np.linalg.norm(moved)), 1e-12))
    gain = float(np.abs(along @ step[taut]) / max(float(step[taut] @ step[taut]), 1e-12))
    return Pull(name, direction, max(gain, 1e-9), sign, consistency, largest, count)


def identify(scenario: Scenario, columns: dict[str, NDArray], tips: NDArray) -> Wiring:
    """The wiring of ``columns`` (name -> values [mm], shape (n,)) from a pull recording
    with measured ``tips`` [mm] (tracker's frame, shape (n, 3)) for the scenario's robot.

    Raises:
        Unclear: the recording cannot tell (module docstring); ``partial`` holds the best
            matching when there is one.
    """
    robot = scenario.robot
    if len(columns) != robot.n_cables:
        raise ValueError("one column per cable")
    seen = pulls(scenario, columns, tips)
    names = list(columns)
    psi = np.degrees(cable_angles(robot))
    gains = model_gains(robot)
    direction = np.array([seen[c].direction_deg for c in names])
    measured = np.log([seen[c].gain for c in names])
    turn = (direction[:, None] - psi[None, :] + 180.0) % 360.0 - 180.0
    angle_cost = (turn / ANGLE_SIGMA_DEG) ** 2

    def matching(forbid: tuple[int, int] | None = None) -> tuple[float, NDArray, float]:
        best = (math.inf, np.empty(0, dtype=int), 1.0)
        for factor in GAIN_FACTORS:
            cost = angle_cost + ((measured[:, None] - np.log(factor * gains)[None, :])
                                 / GAIN_SIGMA) ** 2  # fmt: skip
            if forbid is not None:
                cost[forbid] = 1e12
            rows, cols = linear_sum_assignment(cost)
            total = float(cost[rows, cols].sum())
            if total < best[0]:
                best = (total, cols, float(factor))
        return best

    cost, chosen, factor = matching()
    per = robot.cables_per_segment
    cables: dict[str, tuple[int, int, int]] = {}
    confidence: dict[str, float] = {}
    for j, name in enumerate(names):
        c = int(chosen[j])
        cables[name] = (c // per + 1, c % per + 1, seen[name].sign)
        other = matching((j, c))[0]
        likely = 1.0 - math.exp(-max(other - cost, 0.0) / 2.0)
        confidence[name] = likely * seen[name].sign_consistency
    holes = [[0.0] * per for _ in range(robot.n_segments)]
    for j, name in enumerate(names):
        c = int(chosen[j])
        holes[c // per][c % per] = round(seen[name].direction_deg, 2)
    found = Wiring(cables, confidence, holes, factor, seen)
    weakest = min(names, key=lambda n: confidence[n])
    if confidence[weakest] < MIN_CONFIDENCE:
        raise Unclear(weakest, f"its wiring is told with confidence {confidence[weakest]:.2f} "
                      f"only (another cable fits its motion about as well, or its moves "
                      f"disagree on its sign)", found)  # fmt: skip
    return found
