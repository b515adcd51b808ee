"""A plan with the calibrated margin on the calibrated FTDCR v4 among two spheres, executed
on the calibrated real-robot model.

Every step is contiplan's command line, in-process: ``calibrate --model arc`` of
examples/scenarios/ftdcr-v4-spheres.toml from the lab's train.csv (val.csv held out),
``plan --margin calibrated`` on the calibrated file, then the plan's configurations
executed on the calibrated model (:func:`contiplan.sim.calibration.arc_execution.execute`:
compensated cable commands, friction along the motion) and the body it predicts checked
against the spheres. Also the plan's own cable commands (contiplan's cable-length model of
the robot as drawn) sent to the calibrated model, for comparison. ``--out`` writes the
figure: the planned and the executed body, and the clearance along the motion.

    PYTHONPATH=src python3 benchmarks/real_robot_plan.py --out /tmp/real-robot
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np
from click.testing import CliRunner

from contiplan.cli import main as cli
from contiplan.io.scenario import Scenario
from contiplan.io.scenario_files import load_scenario
from contiplan.sim.calibration.arc_execution import backbone, execute, sphere_clearance
from contiplan.sim.calibration.arc_scenario import held_shapes

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "opencr-ftdcr-v4"
SCENARIO = ROOT / "examples" / "scenarios" / "ftdcr-v4-spheres.toml"
MAP = ROOT / "examples" / "scenarios" / "ftdcr-v4-map.toml"
SKIP = "pattern_label=_tendon[0-9]+_"


def run(args: list[str]) -> dict:
    """A contiplan command's JSON (exit 0 required)."""
    done = CliRunner().invoke(cli, args)
    if done.exit_code != 0:
        raise SystemExit(f"contiplan {' '.join(args)}: exit {done.exit_code}\n{done.output}")
    return json.loads(done.stdout)


def calibrate_and_plan(data: Path, folder: Path) -> tuple[Scenario, dict, dict]:
    """The calibrated scenario, calibrate's JSON and the plan's JSON."""
    calibrated = folder / "calibrated-spheres.toml"
    record = run(["calibrate", str(SCENARIO), str(data / "train.csv"), "--recording", str(MAP),
                  "--validate", str(data / "val.csv"), "--model", "arc", "--skip-tips", SKIP,
                  "--out", str(calibrated), "--json"])  # fmt: skip
    plan = run(["plan", str(calibrated), "--margin", "calibrated", "--json"])
    return load_scenario(calibrated), record, plan


def report(scenario: Scenario, plan: dict) -> dict:
    """The plan executed on the calibrated model, compensated and with its own commands."""
    q = np.asarray(plan["trajectory"]["angles"], dtype=float)
    done = execute(scenario, q)
    own = held_shapes(scenario, np.asarray(plan["trajectory"]["cable_length_changes"]))
    own_clearance = sphere_clearance(scenario, backbone(scenario.robot, own))
    own_deviation = np.linalg.norm(backbone(scenario.robot, own) - backbone(scenario.robot, q),
                                   axis=2).max(axis=1)  # fmt: skip
    planned = sphere_clearance(scenario, backbone(scenario.robot, q))
    return {"status": plan["status"], "margin_mm": plan["margin_mm"],
            "margin_basis": plan["margin_basis"], "samples": len(q),
            "planned_min_body_clearance_mm": float(planned.min()),
            "compensated": {"contacts": done.contacts,
                            "min_body_clearance_mm": float(done.clearance_mm.min()),
                            "max_body_deviation_mm": float(done.deviation_mm.max())},
            "plan_commands": {"contacts": int((own_clearance < 0).sum()),
                              "min_body_clearance_mm": float(own_clearance.min()),
                              "max_body_deviation_mm": float(own_deviation.max())}}  # fmt: skip


def figure(scenario: Scenario, plan: dict, out: Path) -> Path:
    """Side and top views of the planned and executed backbone at a few times, the spheres
    grown by the margin and the body's radius (dotted), and the body's clearance along the
    motion; a PNG in ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    q = np.asarray(plan["trajectory"]["angles"], dtype=float)
    t = np.asarray(plan["trajectory"]["t"], dtype=float)
    done = execute(scenario, q)
    planned, held = backbone(scenario.robot, q), backbone(scenario.robot, done.held)
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.2))
    margin = plan["margin_mm"]
    for ax, (a, b) in zip(axes[:2], ((0, 2), (0, 1)), strict=True):
        for k in np.linspace(0, len(q) - 1, 6).astype(int):
            ax.plot(planned[k, :, a], planned[k, :, b], "k-", lw=1.0)
            ax.plot(held[k, :, a], held[k, :, b], "r--", lw=1.0)
        ax.plot(held[:, -1, a], held[:, -1, b], "r:", lw=0.8)
        for o in scenario.scene.obstacles:
            ax.add_patch(plt.Circle((o.center[a], o.center[b]), o.radius, color="0.4"))
            grown = o.radius + margin + scenario.robot.body_radius  # for the backbone
            ax.add_patch(plt.Circle((o.center[a], o.center[b]), grown, fill=False, ls=":",
                                    color="0.4"))  # fmt: skip
        ax.set_aspect("equal")
        ax.set_xlabel(f"{'xyz'[a]} [mm]")
        ax.set_ylabel(f"{'xyz'[b]} [mm]")
    axes[0].plot([], [], "k-", label="planned")
    axes[0].plot([], [], "r--", label="calibrated model")
    axes[0].legend(loc="lower left", fontsize=8)
    axes[2].plot(t, sphere_clearance(scenario, planned), "k-", label="planned")
    axes[2].plot(t, done.clearance_mm, "r--", label="calibrated model, compensated")
    axes[2].axhline(margin, color="0.4", ls=":", label=f"margin {margin:.1f} mm")
    axes[2].axhline(0.0, color="0.6", lw=0.8)
    axes[2].set_xlabel("t [s]")
    axes[2].set_ylabel("body clearance [mm]")
    axes[2].legend(fontsize=8)
    fig.suptitle(f"FTDCR v4 among two spheres: calibrated margin {margin:.1f} mm, "
                 f"{done.contacts} contacts")  # fmt: skip
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / "ftdcr_calibrated_margin_plan.png"
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DATA)
    parser.add_argument("--out", type=Path, default=None, help="folder for the figure")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        scenario, record, plan = calibrate_and_plan(args.data, Path(folder))
    result = {"validation_rms_aligned_mm": record["validation_rms_aligned_mm"],
              **report(scenario, plan)}  # fmt: skip
    if args.out is not None:
        result["figure"] = str(figure(scenario, plan, args.out))
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
