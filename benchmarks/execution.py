"""Execution on the physics model (SPEC §11): the figures of docs/compensation.md.

    python3 benchmarks/execution.py [--seeds 10] [--suite random-200] [--plans 20] [--margin 2]

1. gravity off, plain commands: max tip error for seeds 0..S-1 of both paper scenarios;
2. gravity on, plain and compensated: the paper scenarios' seed-0 plans;
3. gravity on, compensated, planned with a safety margin: the first reached plans of a
   suite; contacts, median and max tip error.
Prints one JSON object; progress on stderr.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys

from contiplan import load_scenario
from contiplan.bench.runs import load_suite
from contiplan.pipeline import plan_scenario
from contiplan.sim import simulate_trajectory


def run(scenario, trajectory, gravity: bool, compensate: bool) -> dict:
    summary = simulate_trajectory(scenario, trajectory, gravity=gravity,
                                  compensate=compensate).summary()  # fmt: skip
    return {key: summary[key] for key in ("max_error_mm", "contacts",
                                          "executed_min_body_clearance_mm")}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--suite", default="random-200")
    parser.add_argument("--plans", type=int, default=20)
    parser.add_argument("--margin", type=float, default=2.0)
    args = parser.parse_args()
    out: dict = {"gravity_off": {}, "paper_gravity": {}, "suite": {}}
    for name in ("paper-single", "paper-double"):
        scenario = load_scenario(name)
        errors = []
        for seed in range(args.seeds):
            outcome = plan_scenario(scenario, seed=seed)
            errors.append(run(scenario, outcome.trajectory, False, False))
            print(f"{name} seed {seed} gravity off: {errors[-1]}", file=sys.stderr)
        out["gravity_off"][name] = {
            "max_error_mm": [e["max_error_mm"] for e in errors],
            "worst_mm": max(e["max_error_mm"] for e in errors),
            "contacts": sum(e["contacts"] for e in errors),
        }
        outcome = plan_scenario(scenario, seed=0)
        out["paper_gravity"][name] = {
            "uncompensated": run(scenario, outcome.trajectory, True, False),
            "compensated": run(scenario, outcome.trajectory, True, True),
        }
        print(f"{name} gravity: {out['paper_gravity'][name]}", file=sys.stderr)
    runs = []
    for scenario in load_suite(args.suite):
        if len(runs) == args.plans:
            break
        outcome = plan_scenario(scenario, seed=0, margin=args.margin)
        if not outcome.reached:
            continue
        runs.append(run(scenario, outcome.trajectory, True, True))
        print(f"{scenario.name} margin {args.margin}: {runs[-1]}", file=sys.stderr)
    errors = [r["max_error_mm"] for r in runs]
    out["suite"] = {
        "suite": args.suite,
        "margin_mm": args.margin,
        "plans": len(runs),
        "contacts": sum(r["contacts"] for r in runs),
        "median_max_error_mm": statistics.median(errors) if errors else None,
        "max_error_mm": max(errors, default=None),
        "min_body_clearance_mm": min(r["executed_min_body_clearance_mm"] for r in runs),
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
