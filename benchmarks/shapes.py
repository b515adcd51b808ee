"""Planning among real obstacle geometry (issue 14): the vessel mesh and its point cloud.

For each scene, 50 start/goal pairs (a free start, the goal the tip of another free
configuration, both clear by 5 mm), BAS-APF through the whole pipeline (plan, smooth,
verify). Reported: success, median planning and total time, the cost of one clearance
evaluation per disk (the compiled kernel, against the same robot among spheres), the grids'
memory and build time, and the lowest clearance of every returned trajectory re-checked by
``contiplan.planning.dense_check`` (numpy, the shapes' own exact or bounded distances, 200 samples a
trajectory).

    python3 benchmarks/shapes.py [--pairs 50] [--json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import numpy as np

from contiplan.io.scenario_files import load_scenario, scenario_from_dict, scenario_to_dict
from contiplan.pipeline import plan_scenario
from contiplan.planning.dense_check import sampled_clearance
from contiplan.planning.problem import Problem
from contiplan.robot.kinematics import tip
from contiplan.scene.obstacles import Obstacle, Scene


def pairs(scenario, count: int, seed: int = 0):
    problem = Problem.from_scenario(scenario)
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        a, b = rng.uniform(problem.lower, problem.upper, (2, problem.robot.dof))
        a[0::2] *= 0.8
        if problem.clearance(a) > 5 and problem.clearance(b) > 5:
            out.append((a, b))
    return out


def per_disk_cost(problem: Problem, repeats: int = 20000) -> float:
    """Median over 5 rounds of one compiled evaluation [s] divided by the disks."""
    q = np.zeros(problem.robot.dof) + 0.3
    rounds = []
    for _ in range(5):
        started = time.perf_counter()
        for _ in range(repeats):
            problem.kernel.evaluate(q)
        rounds.append((time.perf_counter() - started) / repeats)
    return float(np.median(rounds)) / problem.robot.n_disks


def run(name: str, count: int) -> dict:
    base = load_scenario(name)
    started = time.perf_counter()
    problem = Problem.from_scenario(base)  # builds the grids
    build = time.perf_counter() - started
    grids = [g for s in base.scene.shapes for g in (s.pack()[2] or ())]
    spheres = dataclasses.replace(base, scene=Scene([Obstacle((0.0, 120.0, 430.0), 22.0)]))
    cost = per_disk_cost(problem)
    sphere_cost = per_disk_cost(Problem.from_scenario(spheres))
    rows = []
    for a, b in pairs(base, count):
        data = scenario_to_dict(base)
        data["start"] = {"angles": a.tolist()}
        data["goal"] = {"position": tip(base.robot, b).tolist(), "tolerance": 0.5,
                        "angles": b.tolist()}  # fmt: skip
        scenario = scenario_from_dict(data, source=base.source)
        outcome = plan_scenario(scenario)
        row = {"reached": outcome.reached, "planning_s": outcome.result.planning_time_s,
               "total_s": outcome.total_time_s}  # fmt: skip
        if outcome.reached:
            q = outcome.trajectory.angles(outcome.trajectory.times(200))
            row["audit_mm"] = float(sampled_clearance(scenario.robot, scenario.scene, q).min())
        rows.append(row)
    reached = [r for r in rows if r["reached"]]
    return {
        "scene": name,
        "pairs": len(rows),
        "reached": len(reached),
        "median_planning_ms": 1e3 * float(np.median([r["planning_s"] for r in rows])),
        "median_total_ms": 1e3 * float(np.median([r["total_s"] for r in rows])),
        "per_disk_evaluation_us": 1e6 * cost,
        "per_disk_evaluation_spheres_us": 1e6 * sphere_cost,
        "grid_mbytes": sum(g.nbytes for g in grids) / 1e6,
        "grid_build_s": build,
        "grid_error_mm": [g.error for g in grids],
        "audit_min_clearance_mm": min((r["audit_mm"] for r in reached), default=None),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=50)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    results = [run(name, args.pairs) for name in ("vessel", "vessel-cloud")]
    if args.json:
        print(json.dumps(results, indent=1))
        return
    for r in results:
        print(
            f"{r['scene']}: {r['reached']}/{r['pairs']} reached; planning median "
            f"{r['median_planning_ms']:.2f} ms, total {r['median_total_ms']:.2f} ms; one "
            f"evaluation {r['per_disk_evaluation_us']:.3f} us per disk (spheres "
            f"{r['per_disk_evaluation_spheres_us']:.3f}); grids {r['grid_mbytes']:.1f} MB "
            f"built in {r['grid_build_s']:.1f} s; audited min clearance "
            f"{r['audit_min_clearance_mm']}"
        )


if __name__ == "__main__":
    main()
