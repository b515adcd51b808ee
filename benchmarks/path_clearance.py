"""The cost of a path's lowest clearance (``min_clearance_mm``) on the paths users get.

Plans every scenario of the built-in ``cluttered-200`` suite with bas-apf and ompl-bitstar
(seed 0), then times ``Problem.path_clearance`` on each planner's raw waypoint path (the best
of three calls) and prints the median and p90 per planner.

Usage: ``python3 benchmarks/path_clearance.py`` (the OMPL peer needs the ``ompl`` extra).
"""

from __future__ import annotations

import time

import numpy as np

from contiplan.bench.runs import load_suite
from contiplan.pipeline import plan_scenario

PLANNERS = ("bas-apf", "ompl-bitstar")


def main() -> None:
    scenarios = load_suite("cluttered-200")
    for planner in PLANNERS:
        times = []
        for scenario in scenarios:
            outcome = plan_scenario(scenario, planner, 0)
            problem, path = outcome.problem, outcome.result.waypoints
            calls = []
            for _ in range(3):
                started = time.perf_counter()
                problem.path_clearance(path)
                calls.append(time.perf_counter() - started)
            times.append(min(calls))
        median, p90 = np.median(times) * 1e3, np.percentile(times, 90) * 1e3
        print(f"{planner:14s} path_clearance median {median:.3f} ms, p90 {p90:.3f} ms")


if __name__ == "__main__":
    main()
