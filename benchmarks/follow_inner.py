"""Follow-the-leader's inner search (issue 15): Levenberg–Marquardt against a beetle.

At every insertion step the follow-the-leader planner fits the bends so the body lies on
the leader's curve. This compares its Levenberg–Marquardt fit with a beetle antennae search
(BAS, the paper's optimiser: two antennae at ``x +- d b`` along a random unit b, a step of
``delta`` towards the better, both shrinking by ``eta`` each round) on the same objective,
from the same warm start, at the same stations: the stations of the planner's own
deployments of the first problems of ``deploy-120``. Each fit's quality is the RMS distance
[mm] of the body's samples from their points on the curve (``BodyFit.rms``); the cost is
the number of objective evaluations. BAS gets the evaluations LM used, and 10 times as many,
and at each station the best of three first steps (``DELTAS``): tuned in its favour.

    python3 benchmarks/follow_inner.py [--problems 12] [--json]
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from contiplan.bench.deploy_suites import deploy_suite
from contiplan.pipeline import plan_scenario
from contiplan.planning.planners.follow_the_leader import BodyFit, FollowOptions
from contiplan.planning.planners.leader_curve import leader_curve

#: BAS's first step [rad of bending vector]: each station takes the best of these.
DELTAS = (0.0005, 0.002, 0.01)


def beetle(
    fit: BodyFit,
    s: float,
    start: np.ndarray,
    weight: float,
    budget: int,
    rng: np.random.Generator,
    delta: float,
    eta: float = 0.97,
) -> np.ndarray:
    """BAS from ``start`` with ``budget`` evaluations of the objective; the best point."""
    x = start.copy()
    best, best_cost = x.copy(), float(fit.rms(s, x, weight)[0])
    for _ in range(max(1, budget // 3)):
        b = rng.standard_normal(len(x))
        b /= np.linalg.norm(b)
        left, right = fit.rms(s, np.vstack([x + delta * b, x - delta * b]), weight)
        x = x - delta * b * np.sign(left - right)
        cost = float(fit.rms(s, x, weight)[0])
        if cost < best_cost:
            best, best_cost = x.copy(), cost
        delta *= eta
    return best


def compare(problems: int) -> dict:
    options = FollowOptions()
    rng = np.random.default_rng(0)
    rows = []
    for scenario in deploy_suite("deploy-120")[:problems]:
        outcome = plan_scenario(scenario)
        problem, path = outcome.problem, outcome.result.waypoints
        fit = BodyFit(problem, leader_curve(problem, rng, options.ik_time), options)
        for previous, station in zip(path[1:-1], path[2:], strict=True):
            s = float(station[0])
            warm = fit.bending_vectors(previous)
            before = fit.evaluations
            lm = fit.fit(s, warm, options.tip_weight)
            used = fit.evaluations - before
            row = {"problem": scenario.name, "s": s, "evaluations": used,
                   "lm_rms_mm": float(fit.rms(s, lm, options.tip_weight)[0]),
                   "warm_rms_mm": float(fit.rms(s, warm, options.tip_weight)[0])}  # fmt: skip
            for factor in (1, 10):  # BAS at its best step of three, at every station
                row[f"bas_{factor}x_rms_mm"] = min(
                    float(fit.rms(s, beetle(fit, s, warm, options.tip_weight, factor * used,
                                            rng, delta), options.tip_weight)[0])
                    for delta in DELTAS
                )  # fmt: skip
            rows.append(row)
    keys = ("warm_rms_mm", "lm_rms_mm", "bas_1x_rms_mm", "bas_10x_rms_mm", "evaluations")
    return {
        "problems": problems,
        "stations": len(rows),
        "median": {k: float(np.median([r[k] for r in rows])) for k in keys},
        "p90": {k: float(np.percentile([r[k] for r in rows], 90)) for k in keys},
        "lm_better_than_bas_10x": float(
            np.mean([r["lm_rms_mm"] <= r["bas_10x_rms_mm"] + 1e-9 for r in rows])
        ),  # fmt: skip
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", type=int, default=12)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    result = compare(args.problems)
    if args.json:
        print(json.dumps(result))
        return
    print(f"{result['stations']} stations of {result['problems']} deployments")
    for name in ("median", "p90"):
        row = result[name]
        print(f"  {name:6s} RMS [mm]: warm start {row['warm_rms_mm']:.4f}, "
              f"LM {row['lm_rms_mm']:.4f} ({row['evaluations']:.0f} evaluations), "
              f"BAS same budget {row['bas_1x_rms_mm']:.4f}, "
              f"BAS 10x {row['bas_10x_rms_mm']:.4f}")  # fmt: skip
    print(
        f"  LM at least as good as BAS with 10x the evaluations at "
        f"{100 * result['lm_better_than_bas_10x']:.1f}% of the stations"
    )


if __name__ == "__main__":
    main()
