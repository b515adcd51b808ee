"""Plan and plot a custom robot: three segments, three obstacles, BAS-APF, then figures.

    python3 examples/plan_custom_robot.py [OUT_DIR]

Builds the scenario in Python (no file), plans with BAS-APF through the pipeline a user gets
(plan, smooth, verify), prints the result and writes the report folder (figures, animation,
index.html) to OUT_DIR (default: custom-robot-report).
"""

from __future__ import annotations

import sys

import numpy as np

from contiplan import Robot, tip
from contiplan.io.records import plan_record
from contiplan.io.scenario_files import scenario_from_dict
from contiplan.pipeline import plan_scenario
from contiplan.viz.report import write_plan_report

LENGTHS = [180.0, 160.0, 140.0]  # [mm]
GOAL_ANGLES = [0.5, 0.3, 0.6, 1.2, 0.4, -0.8]  # [rad]: the goal is this configuration's tip


def main(out: str) -> None:
    robot = Robot(tuple(LENGTHS), 6, 12.0, 9.0)
    scenario = scenario_from_dict({
        "name": "three-segment-demo",
        "robot": {"segment_lengths": LENGTHS, "disks_per_segment": 6, "body_radius": 12.0,
                  "cable_radius": 9.0},
        "start": {"angles": [0.0] * robot.dof},
        "goal": {"position": tip(robot, np.array(GOAL_ANGLES)).tolist(), "tolerance": 0.5},
        "obstacles": [{"center": [120.0, 60.0, 360.0], "radius": 18.0},
                      {"center": [40.0, -90.0, 300.0], "radius": 22.0},
                      {"center": [60.0, 80.0, 200.0], "radius": 15.0}],
        "safety": {"margin": 2.0},
    })  # fmt: skip
    record = plan_record(plan_scenario(scenario, "bas-apf", seed=0))
    print(f"{scenario.name}: {record['status']} in {record['iterations']} iterations, "
          f"{record['total_time_s'] * 1e3:.1f} ms (plan + smooth + verify); tip error "
          f"{record['tip_error_mm']:.3f} mm, clearance {record['min_clearance_mm']:.2f} mm "
          f"(margin {record['margin_mm']:g} mm)")  # fmt: skip
    folder = write_plan_report(out, scenario, record, frames=12)
    print(f"report: {folder / 'index.html'}")
    if record["status"] != "reached":
        raise SystemExit(1)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "custom-robot-report")
