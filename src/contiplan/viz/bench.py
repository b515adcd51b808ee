"""Box plots of a benchmark's runs (planning time, tip path length) per planner."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from matplotlib.figure import Figure


def box_plots(runs: Sequence[Mapping[str, Any]], planners: Sequence[str]) -> Figure:
    """Planning time [ms] (all runs, log scale) and tip path length [mm] (reached runs)."""
    figure = Figure(figsize=(11, 4.8), layout="constrained")
    time_axis, path_axis = figure.subplots(1, 2)
    times = [[r["planning_time_s"] * 1e3 for r in runs
              if r["planner"] == p and r["planning_time_s"]] for p in planners]  # fmt: skip
    paths = [[r["tip_path_mm"] for r in runs
              if r["planner"] == p and r["status"] == "reached" and r["tip_path_mm"]]
             for p in planners]  # fmt: skip
    panels = ((time_axis, times, "planning time [ms]"),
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
