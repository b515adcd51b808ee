"""Fitting the parameters to measured tips: robust least squares, identifiability, errors.

:func:`calibrate` works in four steps, in each parameter's scale (:mod:`.parameters`):

1. **Exploration.** A robust least-squares fit (scipy's ``least_squares``, trust-region
   reflective within the bounds, soft-L1 loss) of the predicted tips to the measured ones
   on EXPLORE_SAMPLES samples, every parameter but the tensions' scale (EXPLORE_HELD) free
   and each held towards the file's value by a weak prior (a deviation of one scale costs
   as much as one coordinate off by PRIOR_MM): it gets near the answer while the data
   cannot push what they do not see. It starts from the file and from the cables of
   each segment loosened (LOOSE, every combination over the segments), and keeps the
   REFINED ends that fit the FIT_SAMPLES best (the file's on a tie).
2. **Every parameter, held by its scale.** The fit again from each of those, on FIT_SAMPLES
   samples, with a Huber loss at ROBUST_SIGMAS times the residuals' spread s (a tracker's
   glitch does not pull), each parameter held towards the file's value by a prior of one
   scale (a deviation of one scale costs as much as one coordinate off by s): what the
   data determine, they determine; what they do not see stays as the file has it. Each
   is fitted with the cables' slack edges smoothed (SOFTNESS_MM), then sharp; the end of
   least cost is the fit.
3. **The robot's motion.** DYNAMIC_ROUNDS times, the physics model is run in time on the
   commands with the fitted robot, what that adds to the prediction at rest is taken off
   the measured tips (:func:`_in_motion`), and step 2's fit is made again.
4. **Identifiability.** The parameters' covariance at the end
   (:func:`.uncertainty.covariance`: the posterior of the fit, with the residuals'
   correlation in time); a parameter whose
   standard error stays above IDENTIFIABLE of its scale is not identifiable: the data
   cannot tell it from the others, or do not see it. Those are held at the file's values
   and the rest fitted once more, their covariance with what the held ones leave open
   (:func:`.uncertainty.considering`). Each standard error is then the larger of that and a
   delete-a-block jackknife's (:func:`_jackknife`), which sees what the model does not
   describe; the correlations come from the covariances.

The measurements are split first: a tenth of the samples, in VALIDATION_BLOCKS blocks
spread over each file, are kept out of the fit and only predicted (or, given held-out
files, every sample of the fitted files is fitted and the held-out files are predicted);
of the fitted ones, at most FIT_SAMPLES evenly spread ones are fitted (the prediction of
every sample is reported).
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from contiplan.errors import InputError
from contiplan.io.scenario import Scenario
from contiplan.robot.cables import cable_angles
from contiplan.sim import mujoco_available
from contiplan.sim.calibration.measurements import MIN_MEASURED, SETTLE_S, Recording
from contiplan.sim.calibration.parameters import (
    GROUPS,
    Candidate,
    Parameter,
    candidate,
    parameters,
)
from contiplan.sim.calibration.prediction import Predictor, Samples
from contiplan.sim.calibration.uncertainty import (
    considering,
    covariance,
    unidentifiable_reason,
    widened,
    worst_correlation,
)

#: Samples fitted at most (evenly spread over the fitting part); the exploration of step 1
#: uses fewer, and the fitting part's reported errors are of at most REPORT_SAMPLES.
FIT_SAMPLES = 300
EXPLORE_SAMPLES = 100
REPORT_SAMPLES = 1000
#: Where step 1's starts put a segment's cables' slack [scales]: as the file, half loose,
#: loose; every combination over the segments (up to MAX_STARTS, the uniform ones first).
#: Which cables go slack where is what makes the fit's landscape rugged: a fit from taut
#: cables cannot find out that some are slack (a slack cable's slack does not show), and a
#: segment's cables are slack in a good part of the motion on a real robot.
LOOSE = (0.0, 0.5, 1.0)
MAX_STARTS = 9
#: Rounds of step 2b: each runs the physics model in time on the commands with the fitted
#: parameters and fits again to the tips less what the motion adds to the prediction at
#: rest (a slow excitation's dynamics: about 0.1 mm, but along the motion, so that the
#: parameters would otherwise take it up).
DYNAMIC_ROUNDS = 2
#: Step 1's best ends that step 2 refines.
REFINED = 2
#: Step 2's fits in turn, each from the last's end: with the cables' slack edges smoothed
#: over these widths [mm] (:class:`.chain.Chain`), the last sharp as the physics model's.
#: Where a cable of some samples is just taking up its slack, the tip's derivatives jump;
#: a fit of the sharp model stops at such an edge as if at a minimum, a smoothed one goes
#: on across it.
SOFTNESS_MM = (0.1, 0.03, 0.0)
#: What the exploration keeps at the file's values: the scale of the tensions. With the
#: cables' slack free it can trade with them, and a fit of both from far away wanders.
EXPLORE_HELD = ("physics.cable_stiffness",)
#: The exploration's tolerance (its result is only a start).
EXPLORE_TOLERANCE = 1e-4
#: The validation part: one sample in VALIDATION_EVERY, in blocks: the samples of each file
#: are cut into VALIDATION_BLOCKS * VALIDATION_EVERY pieces and one in VALIDATION_EVERY is
#: kept out.
VALIDATION_EVERY = 10
VALIDATION_BLOCKS = 5
#: The prior of step 1 [mm per scale].
PRIOR_MM = 0.2
#: The loss of step 1: soft-L1 at this residual [mm].
FIRST_SCALE_MM = 2.0
#: Stretches of the fitted samples the jackknife leaves out in turn (:func:`_jackknife`).
JACKKNIFE_BLOCKS = 5
#: A parameter whose standard error exceeds this fraction of its scale is not identifiable.
IDENTIFIABLE = 0.5
#: The loss of step 3: Huber at this many times the residuals' spread.
ROBUST_SIGMAS = 3.0
#: Evaluations of each least-squares fit at most, and its tolerances (in scales).
MAX_EVALUATIONS = 30
TOLERANCE = 1e-5


#: Why a cable of an opposite pair is not identifiable when the pair is taut everywhere.
PAIR_REASON = ("its cable and {mate} are taut everywhere: only the difference of their slacks "
               "shows, the slack they share is the file's")  # fmt: skip
#: How far back to the file's a pair's shared slack is tried (fractions of the way).
PLATEAU_STEPS = (1.0, 0.5, 0.25)


@dataclass(frozen=True)
class Estimate:
    """One parameter's result.

    Attributes:
        parameter: the parameter (its name, unit, file value, scale, bounds).
        value: the calibrated value (the file's when not identifiable).
        std: its standard error [its unit]: of the fit when identifiable, else the one that
            made it unidentifiable.
        identifiable: whether the data determine it (it was fitted).
        correlated_with: the parameter it is most correlated with ("" if none), and
        correlation: that correlation (-1..1).
        reason: why it is not identifiable, "" when it is.
    """

    parameter: Parameter
    value: float
    std: float
    identifiable: bool
    correlated_with: str
    correlation: float
    reason: str = ""


@dataclass(frozen=True)
class Errors:
    """Prediction errors [mm] of one part of the samples (|predicted - measured| tips);
    ``rms_aligned_*``: the RMS with the mean offset between prediction and measurement
    removed first (what a model predicts of the motion, wherever its frame is)."""

    rms_before: float
    rms_after: float
    max_before: float
    max_after: float
    samples: int
    rms_aligned_before: float = 0.0
    rms_aligned_after: float = 0.0


@dataclass(frozen=True)
class CalibrationResult:
    """What :func:`calibrate` found.

    Attributes:
        estimates: every parameter considered, in order.
        candidate: the calibrated robot, physics and tracker frame.
        fit, validation: prediction errors on the fitted part and on the held-out part.
        noise_mm: the residuals' spread per coordinate after the fit [mm] (1.4826 MAD).
        fitted_samples: samples the least squares used.
        warnings: one line for every parameter the data could not identify, and others.
        evaluations: model evaluations of the fits; seconds: wall time.
    """

    estimates: tuple[Estimate, ...]
    candidate: Candidate
    fit: Errors
    validation: Errors
    noise_mm: float
    fitted_samples: int
    warnings: tuple[str, ...]
    evaluations: int
    seconds: float


def split(
    recordings: Sequence[Recording], held_out: Sequence[Recording] = ()
) -> tuple[Samples, NDArray, Samples, NDArray]:
    """The measured samples of all files as (fitting samples, their tips (n, 3), validation
    samples, their tips), validation as the module docstring says: every measured sample
    of ``held_out`` when given, else a tenth of each of ``recordings``."""
    fit_rows: list[tuple[Recording, NDArray]] = []
    check_rows: list[tuple[Recording, NDArray]] = []
    if held_out:
        fit_rows = [(r, np.flatnonzero(r.measured)) for r in recordings]
        check_rows = [(r, np.flatnonzero(r.measured)) for r in held_out]
    for recording in [] if held_out else recordings:
        rows = np.flatnonzero(recording.measured)
        pieces = VALIDATION_BLOCKS * VALIDATION_EVERY
        piece = (np.arange(len(rows)) * pieces) // max(len(rows), 1)
        held = piece % VALIDATION_EVERY == VALIDATION_EVERY // 2
        fit_rows.append((recording, rows[~held]))
        check_rows.append((recording, rows[held]))

    def gather(parts: list[tuple[Recording, NDArray]]) -> tuple[Samples, NDArray]:
        changes = np.concatenate([r.changes[i] for r, i in parts])
        angles = np.concatenate([r.angles[i] for r, i in parts])
        tips = np.concatenate([r.tip[i] for r, i in parts])
        return Samples(changes, angles), tips

    fitting, fit_tips = gather(fit_rows)
    checking, check_tips = gather(check_rows)
    return fitting, fit_tips, checking, check_tips


def calibration_steps(scenario: Scenario, groups: Sequence[str] = GROUPS) -> int:
    """How many times :func:`calibrate` calls its progress callback at most (a bar's total)."""
    moving = [p for p in parameters(scenario, groups)
              if not p.fixed and p.name not in EXPLORE_HELD]  # fmt: skip
    starts = len(_loosened(scenario, moving))
    rounds = DYNAMIC_ROUNDS if mujoco_available() else 0
    return starts + min(REFINED, starts) + rounds + 1 + JACKKNIFE_BLOCKS + 1


def _quiet(_: str) -> None:
    pass


def calibrate(
    scenario: Scenario,
    recordings: Sequence[Recording],
    groups: Sequence[str] = GROUPS,
    progress: Callable[[str], None] = _quiet,
    held_out: Sequence[Recording] = (),
) -> CalibrationResult:
    """Fit the scenario's robot to measurement files (see the module docstring).

    ``progress`` is called with a description as each step starts (at most
    :func:`calibration_steps` times). ``held_out``: files only predicted (the validation
    part); without them a tenth of ``recordings`` is.

    Raises:
        InputError: too few measured tips, or measurements that identify nothing.
    """
    started = time.perf_counter()
    measured = sum(int(r.measured.sum()) for r in recordings)
    if measured < MIN_MEASURED:
        files = ", ".join(r.path for r in recordings)
        raise InputError(f"{files}: tip_x_mm, tip_y_mm, tip_z_mm", f"{measured} measured",
                         f"too few samples to identify anything (at least {MIN_MEASURED} "
                         "measured tips)")  # fmt: skip
    considered = parameters(scenario, groups)
    everything = [p for p in considered if not p.fixed]
    measured_tips = [r.tip for r in recordings]
    held_tips = [r.tip for r in held_out]
    fitting, fit_tips, checking, check_tips = split(recordings, held_out)
    samples, tips = _spread_out(fitting, fit_tips, FIT_SAMPLES)
    nominal = np.array([p.nominal for p in everything])
    scale = np.array([p.scale for p in everything])
    count = [0]

    # 1. the parameters but the tensions' scale, weakly held towards the file, from the file
    # and from cables loosened segment by segment; the ends that fit the fitting samples
    # best go on to step 2
    few, few_tips = _spread_out(samples, tips, EXPLORE_SAMPLES)
    moving = [k for k, p in enumerate(everything) if p.name not in EXPLORE_HELD]
    explore = Predictor(scenario, [everything[k] for k in moving], few)
    final = Predictor(scenario, everything, samples)
    found: list[tuple[float, int, NDArray[np.float64]]] = []
    starts = _loosened(scenario, [everything[k] for k in moving])
    for number, begin in enumerate(starts, 1):
        progress(f"exploring from start {number} of {len(starts)}")
        explore.forget()
        zs = _fit(explore, few_tips, nominal[moving], scale[moving], begin, PRIOR_MM, "soft_l1",
                  FIRST_SCALE_MM, count, EXPLORE_TOLERANCE)  # fmt: skip
        z = np.zeros(len(everything))
        z[moving] = zs
        final.forget()
        found.append((_cost(final, tips, nominal + scale * z, z), len(found), z))
    # the file's start wins a tie: what the data do not see stays as the file has it
    found.sort(key=lambda item: (item[0] * (1.0 + 1e-3 * item[1]), item[1]))

    # 2. every parameter again, on more samples, each held towards the file by its scale,
    # from the best ends of step 1; the end of least cost is the fit
    ends: list[tuple[float, int, NDArray[np.float64], float]] = []
    for number, (_, order, z) in enumerate(found[:REFINED], 1):
        progress(f"fitting every parameter from end {number} of {min(REFINED, len(found))}")
        for softness in SOFTNESS_MM:
            model = Predictor(scenario, everything, samples, softness) if softness else final
            model.forget()
            spread = _spread(model.tips(nominal + scale * z) - tips)
            z = _fit(model, tips, nominal, scale, z, spread, "huber", ROBUST_SIGMAS * spread,
                     count)  # fmt: skip
        residual = final.tips(nominal + scale * z) - tips
        ends.append((_huber_cost(residual, z), order, z, spread))
    _, _, z, _ = min(ends, key=lambda item: (item[0] * (1.0 + 1e-3 * item[1]), item[1]))

    # 2b. the robot's own motion: the physics model run in time on the commands, at the fit
    for number in range(1, (DYNAMIC_ROUNDS if mujoco_available() else 0) + 1):
        progress(f"correcting for the robot's motion, round {number} of {DYNAMIC_ROUNDS}")
        made = candidate(scenario, everything, nominal + scale * z)
        recordings = [_in_motion(scenario, made, everything, nominal + scale * z, r, original)
                      for r, original in zip(recordings, measured_tips, strict=True)]  # fmt: skip
        held_out = [_in_motion(scenario, made, everything, nominal + scale * z, r, original)
                    for r, original in zip(held_out, held_tips, strict=True)]  # fmt: skip
        fitting, fit_tips, checking, check_tips = split(recordings, held_out)
        _, tips = _spread_out(fitting, fit_tips, FIT_SAMPLES)  # the same samples
        spread = _spread(final.tips(nominal + scale * z) - tips)
        z = _fit(final, tips, nominal, scale, z, spread, "huber", ROBUST_SIGMAS * spread, count)
    xf = nominal + scale * z
    residual = final.tips(xf) - tips
    spread = _spread(residual)
    inside = np.all(np.abs(residual) <= ROBUST_SIGMAS * spread, axis=1)
    jac = final.jacobian(xf) * scale
    cov, std = covariance(jac[inside], residual[inside], spread**2)
    # 3. what the data identify; what they cannot is held at the file's, the rest fitted again
    progress("identifiability")
    unseen = std > IDENTIFIABLE
    keep = np.flatnonzero(~unseen)
    cov_kept, std_kept, x_kept = cov, std, xf
    if unseen.any() and len(keep):
        z[unseen] = 0.0
        final = Predictor(scenario, [everything[k] for k in keep], samples)
        z[keep] = _fit(final, tips, nominal[keep], scale[keep], z[keep], spread, "huber",
                       ROBUST_SIGMAS * spread, count)  # fmt: skip
        x_kept = (nominal + scale * z)[keep]
        residual = final.tips(x_kept) - tips
        spread = _spread(residual)
        inside = np.all(np.abs(residual) <= ROBUST_SIGMAS * spread, axis=1)
        held = jac[:, :, unseen]
        jac = final.jacobian(x_kept) * scale[keep]
        cov_kept, std_kept = covariance(jac[inside], residual[inside], spread**2)
        # a held parameter is off by about its scale (the file is a drawing), or by more
        off = np.maximum(std[unseen], 1.0)
        cov_kept, std_kept = considering(cov_kept, jac[inside], held[inside], off, spread**2)
    if len(keep):
        jackknife = _jackknife(final, tips, nominal[keep], scale[keep], z[keep], spread, count,
                               progress)  # fmt: skip
        cov_kept, std_kept = widened(cov_kept, std_kept, jackknife)
    level = np.sum(residual[inside] ** 2) / spread**2
    moved, pairs_kept = _plateaus(final, tips, x_kept, level) if len(keep) else (x_kept, {})
    values = nominal.copy()
    values[keep] = moved
    pairs = {int(keep[a]): int(keep[b]) for a, b in pairs_kept.items()}
    chosen = everything
    estimates = []
    for parameter in considered:
        if parameter.fixed:
            estimates.append(Estimate(parameter, parameter.nominal, parameter.scale, False, "",
                                      0.0, parameter.fixed))  # fmt: skip
            continue
        j = everything.index(parameter)
        if unseen[j]:  # its error and correlation as the fit of everything found them
            other, corr = worst_correlation(cov, j)
            partner = everything[other].name if other >= 0 else ""
            why = unidentifiable_reason(std[j], corr, partner)
            estimates.append(Estimate(parameter, float(values[j]), float(std[j] * scale[j]),
                                      False, partner, corr, why))  # fmt: skip
            continue
        at = int(np.searchsorted(keep, j))
        other, corr = worst_correlation(cov_kept, at)
        partner = everything[keep[other]].name if other >= 0 else ""
        error = float(std_kept[at] * scale[j])
        if j in pairs:
            mate = everything[pairs[j]].name
            estimates.append(Estimate(parameter, float(values[j]), error, False, mate, corr,
                                      PAIR_REASON.format(mate=mate)))  # fmt: skip
        else:
            estimates.append(Estimate(parameter, float(values[j]), error, True, partner, corr))
    made = candidate(scenario, chosen, values)
    warnings = tuple(
        f"{e.parameter.name} is not identifiable from these measurements ({e.reason}): "
        + (f"kept at {e.value:g} {e.parameter.unit}" if e.value == e.parameter.nominal else
           f"{e.value:g} {e.parameter.unit}, the file's {e.parameter.nominal:g} moved only as "
           "far as the measurements ask")
        for e in estimates if not e.identifiable
    )  # fmt: skip
    progress("prediction errors")
    fit_errors = _errors(scenario, chosen, values,
                         *_spread_out(fitting, fit_tips, REPORT_SAMPLES))  # fmt: skip
    check_errors = _errors(scenario, chosen, values, checking, check_tips)
    return CalibrationResult(tuple(estimates), made, fit_errors, check_errors, float(spread),
                             len(samples), warnings, count[0],
                             time.perf_counter() - started)  # fmt: skip


def _plateaus(
    final: Predictor, tips: NDArray, values: NDArray, level: float
) -> tuple[NDArray[np.float64], dict[int, int]]:
    """Opposite cables of a segment (holes 180 degrees apart) that the fit found taut
    everywhere show only the difference of their slacks: the slack they share can go down
    to the file's without changing the fit. Moves every such pair's shared slack back
    towards the file's as far as the fit's cost stays within one unit of its chi-square
    ``level`` (PLATEAU_STEPS of the way), and returns the values and, for each cable of a
    pair moved, its mate's index among the fitted parameters."""
    fitted = final.fitted
    names = [p.name for p in fitted]
    robot = final.scenario.robot
    psi = cable_angles(robot)
    per = robot.cables_per_segment
    values = values.copy()
    pairs: dict[int, int] = {}
    scale_sq = level / max(len(tips) * 3, 1)  # the residuals' variance [mm^2]

    def cost(v: NDArray) -> float:
        return float(np.sum((final.tips(v) - tips) ** 2) / scale_sq)

    base = cost(values)
    for a in range(robot.n_cables):
        for b in range(a + 1, (a // per + 1) * per):
            turn = np.angle(np.exp(1j * (psi[b] - psi[a] - np.pi)))
            ia, ib = f"physics.cable_slack[{a}]", f"physics.cable_slack[{b}]"
            if abs(turn) > 1e-6 or ia not in names or ib not in names:
                continue
            ja, jb = names.index(ia), names.index(ib)
            shared = 0.5 * (values[ja] - fitted[ja].nominal + values[jb] - fitted[jb].nominal)
            for fraction in PLATEAU_STEPS:
                trial = values.copy()
                trial[[ja, jb]] -= fraction * shared
                if cost(trial) <= base + 1.0:
                    values = trial
                    pairs[ja], pairs[jb] = jb, ja
                    break
    return values, pairs


def _in_motion(
    scenario: Scenario, made: Candidate, fitted: Sequence[Parameter], values: NDArray,
    recording: Recording, measured: NDArray,
) -> Recording:  # fmt: skip
    """The recording with its measured tips corrected by what the robot's motion adds to
    the quasi-static prediction: the candidate robot's physics model run in time on the
    recording's commands (at the control rate, interpolated between the recording's own
    times; at rest on the first for SETTLE_S first, as the robot was), less
    its prediction at rest for the same commands. ``measured``: the file's tips."""
    from contiplan.sim.calibration.replay import even_commands
    from contiplan.sim.run import simulate

    goal = dataclasses.replace(scenario.goal, angles=None)
    robot = dataclasses.replace(scenario, robot=made.robot, calibration=made.frame, goal=goal)
    # at the control rate, at the recording's own times: a lab's log has gaps
    commands, rate = even_commands(robot, recording)
    options = dataclasses.replace(made.options, control_rate=rate, settle_time=SETTLE_S)
    run = simulate(robot, commands, options)
    moved = np.flatnonzero(run.moving)
    t = recording.t - recording.t[0]
    t = t[t <= run.t[moved][-1] + 1e-9]
    tip = np.column_stack([np.interp(t, run.t[moved], run.tip[moved, k]) for k in range(3)])
    moving = made.frame.to_measuring(tip)
    at_rest = Predictor(scenario, fitted, Samples(recording.changes, recording.angles))
    n = len(t)
    tip = np.full_like(measured, np.nan)
    tip[:n] = measured[:n] - (moving - at_rest.tips(values)[:n])
    return dataclasses.replace(recording, tip=tip)


def _loosened(scenario: Scenario, fitted: Sequence[Parameter]) -> list[NDArray[np.float64]]:
    """Step 1's starts (scaled parameters): the file's, then the cables of each segment set
    to the LOOSE levels, every combination over the segments, the uniform ones first."""
    per = scenario.robot.cables_per_segment
    segment = np.full(len(fitted), -1)
    for k, p in enumerate(fitted):
        if p.name.startswith("physics.cable_slack["):
            segment[k] = int(p.name.rpartition("[")[2][:-1]) // per
    if not np.any(segment >= 0):
        return [np.zeros(len(fitted))]
    n = scenario.robot.n_segments
    levels = sorted(itertools.product(LOOSE, repeat=n), key=lambda c: (len(set(c)) > 1, c))
    starts = []
    for combination in levels[:MAX_STARTS]:
        begin = np.zeros(len(fitted))
        for at in np.flatnonzero(segment >= 0):
            begin[at] = combination[segment[at]]
        starts.append(begin)
    return starts


def _huber_cost(residual: NDArray, z: NDArray) -> float:
    """Step 2's objective on an absolute footing: the squared tip errors [mm^2] with the
    prior of one scale at the tracker's noise, so that ends of different spreads compare."""
    spread = _spread(residual)
    return float(np.sum(residual**2) + spread**2 * np.sum(z**2))


def _spread_out(samples: Samples, tips: NDArray, most: int) -> tuple[Samples, NDArray]:
    """At most ``most`` of the samples, evenly spread (all when there are fewer)."""
    rows = np.unique(np.linspace(0, len(samples) - 1, min(most, len(samples))).astype(int))
    return samples.take(rows), tips[rows]


def _cost(predictor: Predictor, tips: NDArray, values: NDArray, z: NDArray) -> float:
    """The exploration's objective: squared tip errors [mm^2] and the prior's."""
    return float(np.sum((predictor.tips(values) - tips) ** 2) + np.sum((PRIOR_MM * z) ** 2))


def _fit(
    predictor: Predictor,
    tips: NDArray,
    nominal: NDArray,
    scale: NDArray,
    start: NDArray,
    prior: float,
    loss: str,
    f_scale: float,
    count: list[int],
    tolerance: float = TOLERANCE,
) -> NDArray[np.float64]:
    """The scaled parameters z (x = nominal + scale z) that fit the tips, by robust least
    squares within the parameters' bounds, with a prior of ``prior`` [mm per scale]."""
    fitted = predictor.fitted
    lower = np.array([(p.lower - p.nominal) / p.scale for p in fitted])
    upper = np.array([(p.upper - p.nominal) / p.scale for p in fitted])

    def residuals(z: NDArray) -> NDArray:
        count[0] += 1
        data = (predictor.tips(nominal + scale * z) - tips).reshape(-1)
        return np.concatenate([data, prior * z]) if prior else data

    def jacobian(z: NDArray) -> NDArray:
        data = (predictor.jacobian(nominal + scale * z) * scale).reshape(-1, len(z))
        return np.vstack([data, prior * np.eye(len(z))]) if prior else data

    done = least_squares(residuals, np.clip(start, lower, upper), jac=jacobian,
                         bounds=(lower, upper), loss=loss, f_scale=max(f_scale, 1e-6),
                         x_scale=1.0, xtol=tolerance, ftol=tolerance, gtol=tolerance,
                         max_nfev=MAX_EVALUATIONS)  # fmt: skip
    return np.asarray(done.x, dtype=float)


def _spread(residual: NDArray) -> float:
    """A robust spread of residuals [mm]: 1.4826 times their median absolute deviation."""
    return float(1.4826 * np.median(np.abs(residual - np.median(residual)))) or 1e-6


def _rms(values: NDArray) -> float:
    """Root mean square of the rows' norms of ``values`` (n, 3), or of numbers (n,)."""
    if not len(values):
        return 0.0
    squares = np.square(values) if values.ndim == 1 else np.sum(np.square(values), axis=1)
    return float(np.sqrt(np.mean(squares)))


def _jackknife(
    final: Predictor,
    tips: NDArray,
    nominal: NDArray,
    scale: NDArray,
    z: NDArray,
    spread: float,
    count: list[int],
    progress: Callable[[str], None] = _quiet,
) -> NDArray[np.float64]:
    """Delete-a-block jackknife standard errors (scaled) of the fitted parameters: the fit
    made again JACKKNIFE_BLOCKS times from its end, each time without one of as many
    consecutive stretches of the samples (``tips`` (S, 3) in time order).

    The linearised errors see the tracker's noise and what the residuals' correlation in
    time adds; what the model leaves undescribed over longer stretches of the motion moves
    a parameter more than they say, and so does a cable whose slack edge the fit sits on.
    The spread of the fits without one stretch each shows both."""
    rows = np.arange(len(tips))
    ends = []
    for number, block in enumerate(np.array_split(rows, JACKKNIFE_BLOCKS), 1):
        progress(f"standard errors: the fit without part {number} of {JACKKNIFE_BLOCKS}")
        rest = np.setdiff1d(rows, block)
        part = Predictor(final.scenario, final.fitted, final.samples.take(rest))
        ends.append(_fit(part, tips[rest], nominal, scale, z, spread, "huber",
                         ROBUST_SIGMAS * spread, count))  # fmt: skip
    found = np.array(ends)
    k = len(found)
    return np.sqrt((k - 1) / k * np.sum((found - found.mean(axis=0)) ** 2, axis=0))


def _errors(
    scenario: Scenario, fitted: Sequence[Parameter], values: NDArray, samples: Samples,
    tips: NDArray,
) -> Errors:  # fmt: skip
    """Prediction errors of the file's robot and of the calibrated one on samples."""
    if not len(samples):
        return Errors(0.0, 0.0, 0.0, 0.0, 0)
    predictor = Predictor(scenario, fitted, samples)
    nominal = np.array([p.nominal for p in fitted])
    was = predictor.tips(nominal) - tips
    now = predictor.tips(values) - tips
    before = np.linalg.norm(was, axis=1)
    after = np.linalg.norm(now, axis=1)
    return Errors(_rms(before), _rms(after), float(before.max()), float(after.max()),
                  len(samples), _rms(was - was.mean(axis=0)),
                  _rms(now - now.mean(axis=0)))  # fmt: skip
