"""Figures of a simulated execution (matplotlib, Agg): the paper's Figs. 16-17 and tensions.

Nothing here simulates: every figure draws a :class:`~contiplan.sim.run.SimulationResult`.
matplotlib is imported here only, and this module only when figures are asked for.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from contiplan.sim.run import SimulationResult

#: The paper's error band (§4.2, Fig. 17): every axis within +-20 mm.
PAPER_BAND_MM = 20.0
AXES = ("x", "y", "z")


def pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")  # files only, never a window
    import matplotlib.pyplot as plt

    return plt


def _shade_contacts(ax: Any, result: SimulationResult) -> None:
    for event in result.events:
        ax.axvspan(event.start_s, max(event.end_s, event.start_s + 0.02), color="tab:red",
                   alpha=0.15, lw=0)  # fmt: skip


def coordinates_figure(result: SimulationResult) -> Any:
    """Planned and executed tip coordinates [mm] against time [s] (the paper's Fig. 16)."""
    plt = pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 7.0), sharex=True, constrained_layout=True)
    for i, ax in enumerate(axes):
        ax.plot(result.t, result.planned_tip[:, i], "--", color="0.35", label="planned")
        ax.plot(result.t, result.tip[:, i], color=f"C{i}", label="executed")
        _shade_contacts(ax, result)
        ax.set_ylabel(f"{AXES[i]} [mm]")
        ax.axvline(0.0, color="0.7", lw=0.8)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize="small")
    axes[-1].set_xlabel("time [s] (settling before 0; red: contact with an obstacle)")
    fig.suptitle("Tip coordinates, planned and executed")
    return fig


def errors_figure(result: SimulationResult) -> Any:
    """Per-axis tip error [mm] and relative error [%] against time (the paper's Fig. 17)."""
    plt = pyplot()
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7.5, 6.0), sharex=True,
                                      constrained_layout=True)  # fmt: skip
    err = result.error
    band = max(PAPER_BAND_MM, float(np.abs(err).max()) * 1.1)
    top.axhspan(-PAPER_BAND_MM, PAPER_BAND_MM, color="0.9", label="paper's band +-20 mm")
    for i in range(3):
        top.plot(result.t, err[:, i], color=f"C{i}", label=f"e{AXES[i]}")
    _shade_contacts(top, result)
    top.set_ylim(-band, band)
    top.set_ylabel("executed - planned [mm]")
    top.legend(loc="best", fontsize="small", ncol=4)
    top.grid(alpha=0.3)
    relative = 100 * np.linalg.norm(err, axis=1) / result.robot_length
    bottom.axhline(5.0, color="0.5", ls="--", label="paper's 5 %")
    bottom.plot(result.t, relative, color="k", label="|e| / robot length")
    _shade_contacts(bottom, result)
    bottom.set_ylim(0, max(6.0, float(relative.max()) * 1.1))
    bottom.set_ylabel("relative error [%]")
    bottom.set_xlabel("time [s]")
    bottom.legend(loc="best", fontsize="small")
    bottom.grid(alpha=0.3)
    summary = result.summary()
    fig.suptitle(f"Tip error: max {summary['max_error_mm']:.2f} mm "
                 f"({100 * summary['relative_error']:.2f} % of "
                 f"{result.robot_length:g} mm), {summary['contacts']} contact(s)")  # fmt: skip
    return fig


def tensions_figure(result: SimulationResult) -> Any:
    """Cable tensions [N] against time, one line per cable."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 3.8), constrained_layout=True)
    n_cables, per = result.tensions.shape[1], result.cables_per_segment
    for c in range(n_cables):
        segment, cable = divmod(c, per)
        style = "-" if segment % 2 == 0 else "--"
        ax.plot(result.t, result.tensions[:, c], style, color=f"C{cable % 10}",
                label=f"cable {segment + 1}.{cable + 1}")  # fmt: skip
    ax.set_xlabel("time [s]")
    ax.set_ylabel("tension [N]")
    ax.legend(loc="best", fontsize="x-small", ncol=4)
    ax.grid(alpha=0.3)
    ax.set_title("Cable tensions")
    return fig


FIGURES = {
    "coordinates.png": coordinates_figure,
    "errors.png": errors_figure,
    "tensions.png": tensions_figure,
}


def stage_figure(result: SimulationResult) -> Any:
    """A robot on an insertion stage: commanded and executed insertion s [mm]
    against time, and the stage's error [mm]."""
    plt = pyplot()
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7.5, 5.5), sharex=True,
                                      constrained_layout=True)  # fmt: skip
    top.plot(result.t, result.planned_insertion, "--", color="0.35", label="commanded")
    top.plot(result.t, result.insertion, color="C0", label="executed")
    top.set_ylabel("insertion s [mm]")
    top.legend(loc="best", fontsize="small")
    top.grid(alpha=0.3)
    bottom.plot(result.t, result.stage_error, color="C3")
    _shade_contacts(bottom, result)
    bottom.set_ylabel("executed - commanded [mm]")
    bottom.set_xlabel("time [s]")
    bottom.grid(alpha=0.3)
    fig.suptitle("Insertion stage")
    return fig


#: Figures of robots on an insertion stage only.
STAGE_FIGURES = {"stage.png": stage_figure}
