"""The FTDCR v4, a real three-segment robot: calibrate from train.csv, predict val.csv.

Reproduces every figure of the real-robot model (``contiplan.sim.calibration.arc_fit``) from
the lab's published recording (``--data``, default ../shared/data/opencr-ftdcr-v4): the
fit's time, the tip errors on train.csv and on the held-out val.csv, raw and with the mean
offset between prediction and measurement removed (the lab's convention), their mean and
95th percentile, and a figure of predicted against measured tips on val.csv (``--out``).
The recording's wiring is the lab's (tendon k of its order 0..8 is cable k % 3 + 1 of
segment k // 3 + 1, a positive servo value pulls); the holes' angles start from the lab's
nominal description; everything else is fitted, from train.csv alone (its first rows, the
wiring's one-cable pulls, replayed but not fitted: PULL_ROWS).

    PYTHONPATH=src python3 benchmarks/real_robot.py --out /tmp/real-robot
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import re
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from contiplan.robot.kinematics import Robot
from contiplan.sim.calibration.arc_fit import ArcFit, FitOptions, fit_arc_model
from contiplan.sim.calibration.arc_model import predict

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "opencr-ftdcr-v4"
#: The lab's tendon order 0..8 as the recording's columns (its servo ids).
TENDON_COLUMNS = tuple(f"servo_{i}_mm" for i in (4, 3, 9, 5, 2, 8, 6, 1, 7))
TIP_COLUMNS = ("tip_x", "tip_y", "tip_z")
#: The lab's figures on the same files (its calibrated model, mean offset removed) [mm].
LAB_RMSE = {"train": 9.68, "val": 12.1}


def ftdcr_robot(data: Path = DATA) -> Robot:
    """The FTDCR v4 as its lab draws it (robot-nominal.json, lengths in metres there)."""
    spec = json.loads((data / "robot-nominal.json").read_text(encoding="utf-8"))
    n = int(spec["num_segments"])
    lengths = tuple(1000.0 * spec["segment_lengths"][str(i + 1)] for i in range(n))
    links = int(spec["links_per_segment"]["1"])
    tendons = spec["actuation_details"]["segments"]
    per_segment = int(tendons[0]["number_of_tendons"])
    radius = 1000.0 * float(tendons[0]["distance_to_backbone"])
    offsets = np.degrees(np.asarray(spec["seg_offsets"], dtype=float))
    first = [float(offsets[0] + 360.0 * m / per_segment) for m in range(per_segment)]
    # contiplan turns segment i's holes by (i - 1) 360 / (n N) itself: the rest is hole_turn
    layout_turn = 360.0 / (per_segment * n) * np.arange(n)
    turn = tuple(float(t) for t in offsets - offsets[0] - layout_turn)
    return Robot(segment_lengths=lengths, disks_per_segment=links,
                 body_radius=1000.0 * float(spec["radius"]), cable_radius=radius,
                 cable_angles=tuple(first), hole_turn=turn)  # fmt: skip


def load(path: Path) -> tuple[list[str], NDArray[np.float64], NDArray[np.float64]]:
    """A recording's pattern labels, commands (S, 9) [mm] in contiplan's cable order
    (+ = shortened) and tracked tips (S, 3) [mm], in time order."""
    with path.open(newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    rows.sort(key=lambda row: float(row["timestamp"]))
    labels = [row["pattern_label"] for row in rows]
    commands = np.array([[float(row[c]) for c in TENDON_COLUMNS] for row in rows])
    tips = np.array([[float(row[c]) for c in TIP_COLUMNS] for row in rows])
    return labels, commands, tips


def errors(predicted: NDArray, measured: NDArray) -> dict[str, float]:
    """RMSE raw and aligned (mean offset removed), mean and 95th percentile (aligned) [mm]."""
    e = predicted - measured
    raw = np.linalg.norm(e, axis=1)
    aligned = np.linalg.norm(e - e.mean(axis=0), axis=1)
    return {"rmse_raw_mm": float(np.sqrt(np.mean(raw**2))),
            "rmse_aligned_mm": float(np.sqrt(np.mean(aligned**2))),
            "mean_aligned_mm": float(aligned.mean()), "mean_raw_mm": float(raw.mean()),
            "p95_aligned_mm": float(np.percentile(aligned, 95)),
            "p95_raw_mm": float(np.percentile(raw, 95))}  # fmt: skip


#: The model chosen on two splits of train.csv (held-out patterns; never on val.csv):
#: friction, every cable's hole angle and the segments' stiffening fitted.
OPTIONS = FitOptions(friction=True, hole_offsets=True, stiffening=True, time_limit_s=280.0)
#: The rows of the wiring's recording (one cable pulled, the others released by up to
#: 10 mm), which train.csv repeats: a regime the robot is not run in; their commands are
#: replayed (friction follows the recording) but their tips are not fitted.
PULL_ROWS = re.compile(r"_tendon\d+_")


def fitted_tips(labels: list[str], tips: NDArray[np.float64]) -> NDArray[np.float64]:
    """The tips the fit uses [mm] (S, 3): the pull rows' as NaN (not fitted)."""
    out = tips.copy()
    out[[bool(PULL_ROWS.search(label)) for label in labels]] = np.nan
    return out


def fit_train(
    data: Path = DATA, progress: Callable[[str], None] | None = None
) -> tuple[Robot, ArcFit]:
    """The FTDCR v4 and its model fitted to train.csv alone."""
    robot = ftdcr_robot(data)
    labels, commands, tips = load(data / "train.csv")
    return robot, fit_arc_model(robot, commands, fitted_tips(labels, tips), options=OPTIONS,
                                progress=progress)  # fmt: skip


#: The models compared by ``--choose`` (the features beyond the statics and the base pose).
CANDIDATES = {
    "friction": FitOptions(friction=True, time_limit_s=280.0),
    "friction + per-cable holes": FitOptions(friction=True, hole_offsets=True, time_limit_s=280.0),
    "friction + stiffening": FitOptions(friction=True, stiffening=True, time_limit_s=280.0),
    "friction + per-cable holes + stiffening": OPTIONS,
}
#: The splits of train.csv a model is chosen on: the patterns held out (never val.csv).
SPLITS = {"A (pair13_* held out)": re.compile(r"_pair13_"),
          "B (pair*_same* held out)": re.compile(r"_pair\d+_same")}  # fmt: skip


def choose(data: Path) -> None:
    """Print each candidate model's held-out error on each split of train.csv, with and
    without the pull rows' tips fitted (the choice of OPTIONS and PULL_ROWS)."""
    robot = ftdcr_robot(data)
    labels, commands, tips = load(data / "train.csv")
    for name, options in CANDIDATES.items():
        for pulls in (True, False):
            held = []
            for pattern in SPLITS.values():
                out = np.array([bool(pattern.search(label)) for label in labels])
                used = tips.copy() if pulls else fitted_tips(labels, tips)
                used[out] = np.nan  # the friction runs on along the whole recording
                fit = fit_arc_model(robot, commands, used, options=options)
                predicted = predict(robot, fit.parameters, commands)
                held.append(errors(predicted[out], tips[out])["rmse_aligned_mm"])
            print(f"{name:40s} pull rows {'fitted' if pulls else 'replayed'}: held-out RMSE "
                  + ", ".join(f"{k} {v:.2f}" for k, v in zip(SPLITS, held, strict=True))
                  + f", mean {np.mean(held):.2f} mm", flush=True)  # fmt: skip


def figure(predicted: NDArray, measured: NDArray, out: Path) -> Path:
    """Predicted against measured tips on val.csv (x, y, z over the samples, and the
    top view), mean offset removed as in the lab's convention; a PNG in ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shifted = predicted - (predicted - measured).mean(axis=0)
    fig, axes = plt.subplots(2, 2, figsize=(11, 8))
    for k, name in enumerate("xyz"):
        ax = axes.flat[k]
        ax.plot(measured[:, k], "k-", lw=1.0, label="measured")
        ax.plot(shifted[:, k], "r-", lw=0.8, label="predicted")
        ax.set_xlabel("sample of val.csv")
        ax.set_ylabel(f"tip {name} [mm]")
    axes.flat[0].legend()
    ax = axes.flat[3]
    ax.plot(measured[:, 0], measured[:, 1], "k.", ms=2, label="measured")
    ax.plot(shifted[:, 0], shifted[:, 1], "r.", ms=2, label="predicted")
    ax.set_aspect("equal")
    ax.set_xlabel("tip x [mm]")
    ax.set_ylabel("tip y [mm]")
    e = errors(predicted, measured)
    fig.suptitle(f"FTDCR v4, val.csv: RMSE {e['rmse_aligned_mm']:.2f} mm (mean offset "
                 f"removed), {e['rmse_raw_mm']:.2f} mm raw")  # fmt: skip
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / "ftdcr_val_predicted_vs_measured.png"
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def residual_figure(labels: list[str], predicted: NDArray, measured: NDArray, base: NDArray,
                    out: Path) -> Path:  # fmt: skip
    """The aligned error on val.csv by motion family against how far the tip is from the
    base's axis (``base`` the fitted base position), a PNG in ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    e = predicted - measured
    e = e - e.mean(axis=0)
    size = np.linalg.norm(e, axis=1)
    reach = np.linalg.norm((measured - base)[:, :2], axis=1)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for family in ("all3_same", "all3_scurve", "all3_spiral"):
        rows = np.array([family in label for label in labels])
        axes[0].plot(np.flatnonzero(rows), size[rows], ".", ms=3, label=family)
        axes[1].plot(reach[rows], size[rows], ".", ms=3, label=family)
    axes[0].set_xlabel("sample of val.csv")
    axes[1].set_xlabel("tip's distance from the base's axis [mm]")
    for ax in axes:
        ax.set_ylabel("|error| [mm], mean offset removed")
    axes[0].legend()
    fig.tight_layout()
    path = out / "ftdcr_val_residuals.png"
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DATA)
    parser.add_argument("--out", type=Path, default=None, help="folder for the figure")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.add_argument(
        "--choose", action="store_true", help="compare the models on splits of train.csv (~15 min)"
    )
    args = parser.parse_args()
    if args.choose:
        choose(args.data)
        return
    _, train_u, train_tips = load(args.data / "train.csv")
    val_labels, val_u, val_tips = load(args.data / "val.csv")
    load_before = os.getloadavg()[0]
    started = time.perf_counter()
    robot, fit = fit_train(args.data, None if args.json else print)
    seconds = time.perf_counter() - started
    report = {"fit_s": seconds, "load_average_1min": [load_before, os.getloadavg()[0]],
              "cpus": os.cpu_count(), "converged": fit.converged, "message": fit.message,
              "evaluations": fit.evaluations,
              "train": errors(predict(robot, fit.parameters, train_u), train_tips),
              "val": errors(predict(robot, fit.parameters, val_u), val_tips),
              "lab_rmse_aligned_mm": LAB_RMSE,
              "parameters": {k: v for k, v in vars(fit.parameters).items()},
              "std": fit.std}  # fmt: skip
    if args.out is not None:
        predicted = predict(robot, fit.parameters, val_u)
        report["figure"] = str(figure(predicted, val_tips, args.out))
        base = np.asarray(fit.parameters.base_position)
        drawn = residual_figure(val_labels, predicted, val_tips, base, args.out)
        report["residual_figure"] = str(drawn)
    if args.json:
        print(json.dumps(report, indent=1))
        return
    print(f"fit: {seconds:.1f} s on {os.cpu_count()} cores, load average "
          f"{load_before:.1f} -> {os.getloadavg()[0]:.1f}; {fit.message}")  # fmt: skip
    for part in ("train", "val"):
        e = report[part]
        print(f"{part:5s}: RMSE {e['rmse_aligned_mm']:.2f} mm aligned (lab {LAB_RMSE[part]} mm), "
              f"{e['rmse_raw_mm']:.2f} mm raw; mean {e['mean_aligned_mm']:.2f} / "
              f"{e['mean_raw_mm']:.2f} mm; p95 {e['p95_aligned_mm']:.2f} / "
              f"{e['p95_raw_mm']:.2f} mm (aligned / raw)")  # fmt: skip
    for name, value in vars(fit.parameters).items():
        shown = [round(v, 4) for v in value] if isinstance(value, tuple) else round(value, 4)
        print(f"  {name} = {shown}")
    if args.out is not None:
        print(f"figures: {report['figure']}, {report['residual_figure']}")


if __name__ == "__main__":
    main()
