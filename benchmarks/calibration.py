"""Calibration against hidden robots: the figures of docs/calibration.md.

    python3 benchmarks/calibration.py [--robots 3] [--seed 0] [--scenario paper-double]
                                      [--duration 60] [--noise 0.2]

For each of ROBOTS hidden robots (drawn with seeds SEED, SEED + 1, ... around the scenario,
the tracker level; contiplan.sim.calibration.synthetic.SPREAD gives the ranges):

1. record `contiplan excite`'s motion of DURATION s on the hidden robot (its physics model
   run dynamically) with NOISE mm of Gaussian noise per coordinate;
2. calibrate the scenario's robot from that file (`contiplan calibrate`'s library call);
3. report the prediction errors before and after (fitted part, held-out part), how many
   identifiable parameters are within 3 of their standard errors of the truth (the forces
   in the file's unit, the disk mass; the slacks relative to the file's pretension), and
   what the measurements could not identify;
4. plan the scenario anew (BAS-APF, seed 0) with the file's model and with the calibrated
   one, compensate each plan for gravity with that model and execute it on the hidden
   robot: the largest tip error where the tracker sees it and in the base frame, contacts.

Prints one JSON object on stdout; progress on stderr.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from contiplan import load_scenario
from contiplan.io.scenario_files import scenario_from_dict, scenario_to_dict
from contiplan.sim.calibration.excitation import excitation
from contiplan.sim.calibration.fit import calibrate
from contiplan.sim.calibration.measurements import read_recording
from contiplan.sim.calibration.results import calibrated_scenario
from contiplan.sim.calibration.synthetic import (
    execute_plan,
    hidden_robot,
    measure,
    measurement_csv,
)
from contiplan.sim.run import physics_options

#: Parameters in the unit of force of the file (relative to its disk mass).
FORCES = ("physics.bending_stiffness", "physics.cable_stiffness", "physics.pretension")


def one_robot(scenario, seed: int, duration: float, noise: float, folder: Path) -> dict:
    rng = np.random.default_rng(seed)
    hidden = hidden_robot(scenario, rng)
    made = excitation(scenario, duration)
    path = folder / f"measured-{seed}.csv"
    path.write_text(measurement_csv(made.commands, measure(hidden.scenario, made.commands,
                                                            rng, noise)))  # fmt: skip
    started = time.perf_counter()
    result = calibrate(scenario, [read_recording(path, scenario.robot)])
    seconds = time.perf_counter() - started
    truth = dict(hidden.truth)
    physics = physics_options(scenario)
    unit = physics.disk_mass / truth["physics.disk_mass"]
    for name in FORCES:
        truth[name] *= unit
    # the slacks relative to the file's pretension (only pretension - stiffness * slack shows)
    shift = (physics.pretension - truth["physics.pretension"]) / truth["physics.cable_stiffness"]
    for name in [n for n in truth if n.startswith("physics.cable_slack")]:
        truth[name] += shift
    z = {e.parameter.name: (e.value - truth[e.parameter.name]) / e.std
         for e in result.estimates if e.identifiable}  # fmt: skip
    calibrated, _ = calibrated_scenario(scenario, result)
    before = execute_plan(scenario, hidden.scenario)
    after = execute_plan(calibrated, hidden.scenario)
    return {
        "seed": seed,
        "calibration_time_s": seconds,
        "rms_before_mm": result.fit.rms_before,
        "rms_after_mm": result.fit.rms_after,
        "validation_rms_before_mm": result.validation.rms_before,
        "validation_rms_after_mm": result.validation.rms_after,
        "validation_max_after_mm": result.validation.max_after,
        "noise_mm": result.noise_mm,
        "identifiable": len(z),
        "within_3_std": sum(abs(v) <= 3.0 for v in z.values()),
        "worst_z": max(z.items(), key=lambda item: abs(item[1])),
        "not_identifiable": [e.parameter.name for e in result.estimates if not e.identifiable],
        "plan_before": vars(before),
        "plan_after": vars(after),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--scenario", default="paper-double")
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--noise", type=float, default=0.2)
    args = parser.parse_args()
    data = scenario_to_dict(load_scenario(args.scenario))
    data["calibration"] = {"level": True}
    scenario = scenario_from_dict(data, source=args.scenario)
    runs = []
    with tempfile.TemporaryDirectory() as folder:
        for seed in range(args.seed, args.seed + args.robots):
            runs.append(one_robot(scenario, seed, args.duration, args.noise, Path(folder)))
            r = runs[-1]
            print(f"robot {seed}: held-out RMS {r['validation_rms_before_mm']:.2f} -> "
                  f"{r['validation_rms_after_mm']:.3f} mm; within 3 std "
                  f"{r['within_3_std']}/{r['identifiable']} (worst {r['worst_z'][0]} "
                  f"{r['worst_z'][1]:+.1f}); plan {r['plan_before']['max_error_mm']:.2f} -> "
                  f"{r['plan_after']['max_error_mm']:.2f} mm, contacts "
                  f"{r['plan_before']['contacts']} -> {r['plan_after']['contacts']}; "
                  f"{r['calibration_time_s']:.0f} s", file=sys.stderr)  # fmt: skip

    def spread(key: str, part: str | None = None) -> dict:
        values = [r[part][key] if part else r[key] for r in runs]
        return {"median": statistics.median(values), "max": max(values), "min": min(values)}

    summary = {
        "scenario": args.scenario,
        "robots": args.robots,
        "duration_s": args.duration,
        "noise_mm": args.noise,
        "validation_rms_before_mm": spread("validation_rms_before_mm"),
        "validation_rms_after_mm": spread("validation_rms_after_mm"),
        "rms_after_mm": spread("rms_after_mm"),
        "within_3_std": f"{sum(r['within_3_std'] for r in runs)}/"
                        f"{sum(r['identifiable'] for r in runs)}",
        "plan_max_error_before_mm": spread("max_error_mm", "plan_before"),
        "plan_max_error_after_mm": spread("max_error_mm", "plan_after"),
        "plan_base_max_error_after_mm": spread("base_max_error_mm", "plan_after"),
        "plan_contacts_before": sum(r["plan_before"]["contacts"] for r in runs),
        "plan_contacts_after": sum(r["plan_after"]["contacts"] for r in runs),
        "calibration_time_s": spread("calibration_time_s"),
        "runs": runs,
    }  # fmt: skip
    print(json.dumps(summary, default=float))


if __name__ == "__main__":
    main()
