"""Box plots of a benchmark's runs (planning time, tip path length) per planner."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from matplotlib.figure import Figure


def box_plots(runs: Sequence[Mapping[str, Any]], planners: Sequence[str]) -> Figure:
    """Total time [ms] of plan + smooth + verify (all runs, log scale) and the tip path
    length [mm] of the trajectory (reached runs)."""
    figure = Figure(figsize=(11, 4.8), layout="constrained")
    time_axis, path_axis = figure.subplots(1, 2)
    times = [[r["total_time_s"] * 1e3 for r in runs
              if r["planner"] == p and r["total_time_s"]] for p in planners]  # fmt: skip
    paths = [[r["tip_path_mm"] for r in runs
              if r["planner"] == p and r["status"] == "reached" and r["tip_path_mm"]]
             for p in planners]  # fmt: skip
    panels = ((time_axis, times, "plan + smooth + verify [ms]"),
              (path_axis, paths, "tip path length [mm], reached runs"))  # fmt: skip
    for axis, data, label in panels:
        shown = [d if d else [float("nan")] for d in data]
        axis.boxplot(shown, tick_labels=list(planners), showfliers=True)
        axis.set_ylabel(label)
        axis.grid(True, axis="y", alpha=0.3)
        axis.tick_params(axis="x", rotation=20)
    time_axis.set_yscale("log")
    success = [sum(r["status"] == "reached" for r in runs if r["planner"] == p) for p in planners]
    counts = [sum(r["planner"] == p for r in runs) for p in planners]
    figure.suptitle("  ".join(f"{p}: {s}/{c} reached" for p, s, c in
                              zip(planners, success, counts, strict=True)))  # fmt: skip
    return figure


def scaling_plot(rows: Sequence[Mapping[str, Any]], fit: Mapping[str, float]) -> Figure:
    """Log-log time per BAS-APF iteration [us] against N k M, with the linear fit."""
    figure = Figure(figsize=(7.5, 5.2), layout="constrained")
    axis = figure.subplots()
    work = [r["segments"] * r["disks_per_segment"] * r["obstacles"] for r in rows]
    for n in sorted({r["segments"] for r in rows}):
        picked = [(w, r["time_per_iteration_s"] * 1e6)
                  for w, r in zip(work, rows, strict=True) if r["segments"] == n]  # fmt: skip
        xs, ys = zip(*picked, strict=True)
        axis.scatter(xs, ys, label=f"N = {n}", s=28)
    line = sorted(set(work))
    axis.plot(line, [(fit["intercept_s"] + fit["slope_s"] * w) * 1e6 for w in line], "k--",
              label=f"t = {fit['intercept_s'] * 1e6:.2f} us + {fit['slope_s'] * 1e9:.2f} ns "
                    f"x NkM (R² {fit['r2']:.3f})")  # fmt: skip
    axis.set_xscale("log")
    axis.set_yscale("log")
    axis.set_xlabel("N k M (segments x disks per segment x obstacles)")
    axis.set_ylabel("time per BAS-APF iteration [us]")
    axis.set_title(f"Remark 3, O(kMN): log-log slope {fit['exponent']:.2f} at large NkM")
    axis.grid(True, which="both", alpha=0.3)
    axis.legend()
    return figure
