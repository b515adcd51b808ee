"""Benchmark two planners on a small suite of random cluttered scenes, through the pipeline.

    python3 examples/benchmark_two_planners.py [COUNT]

Draws COUNT (default 8) solvable scenarios, runs BAS-APF and RRT-Connect on each (plan, smooth,
verify; every reached run re-checked densely by contiplan.planning.dense_check), and prints the
summary a `contiplan bench` table shows.
"""

from __future__ import annotations

import sys

from contiplan.bench.runs import bench_record, run_tasks, tasks
from contiplan.bench.suites import SuiteSpec, generate

PLANNERS = ["bas-apf", "rrt-connect"]


def main(count: int) -> None:
    suite = generate(SuiteSpec(segments=(2, 3), obstacles=(3, 6)), count, seed=5)
    runs = run_tasks(tasks(suite, PLANNERS, seeds=1, dense_check=True), workers=1)
    record = bench_record(runs, PLANNERS, "example", 1)
    for name in PLANNERS:
        s = record["planners"][name]
        total, planning = s["median_time_s"] * 1e3, s["median_planning_time_s"] * 1e3
        print(f"{name:12} reached {s['reached']}/{s['runs']}, median total {total:.2f} ms "
              f"(planning {planning:.2f} ms), median tip path {s['median_tip_path_mm']:.0f} mm, "
              f"wrong answers {s['wrong_answers']}, densely checked clearance "
              f"{s['dense_min_clearance_mm']:.2f} mm")  # fmt: skip
    if any(record["planners"][n]["wrong_answers"] for n in PLANNERS):
        raise SystemExit(1)


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 8)
