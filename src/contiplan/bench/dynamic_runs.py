"""Closed-loop runs over a suite of moving-obstacle scenarios, by replanning strategy.

A *strategy* is how the loop gets its motion each cycle: ``repair`` (the default
:class:`~contiplan.dynamic.replanner.Replanner`: keep, wait, replan when needed) or
``scratch-PLANNER`` (replan from scratch every cycle with that planner, e.g.
``scratch-bas-apf``, ``scratch-ompl-bitstar``; the same safety layer, the same ticks and
observations). :func:`summarise` gives, per strategy, the counts of reached, stopped and
collided runs, the lowest clearance over every executed motion (re-checked densely against
the obstacles' true positions) and the cycle times over every tick of every run.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from contiplan.dynamic.closed_loop import DEFAULT_DURATION, DynamicResult, run_dynamic
from contiplan.dynamic.replanner import ReplannerOptions
from contiplan.errors import InputError
from contiplan.io.scenario import Scenario
from contiplan.planning.planners import PLANNERS

#: The default strategy.
REPAIR = "repair"
SCRATCH = "scratch-"


def strategy_options(name: str, base: ReplannerOptions) -> ReplannerOptions:
    """The replanner's options for strategy ``name`` (``repair`` or ``scratch-PLANNER``)."""
    if name == REPAIR:
        return base
    planner = name.removeprefix(SCRATCH)
    if name.startswith(SCRATCH) and planner in PLANNERS:
        return replace(base, reuse=False, planner=planner)
    valid = ", ".join([REPAIR, *(SCRATCH + p for p in PLANNERS)])
    raise InputError("--strategy", name, f"unknown strategy (strategies: {valid})")


def run_suite(
    scenarios: Sequence[Scenario],
    strategies: Sequence[str],
    base: ReplannerOptions,
    seed: int = 0,
    duration: float = DEFAULT_DURATION,
    progress: Callable[[int], None] | None = None,
) -> dict[str, list[tuple[Scenario, DynamicResult]]]:
    """Every scenario with every strategy (in this process); results by strategy."""
    chosen = {name: strategy_options(name, base) for name in strategies}
    out: dict[str, list[tuple[Scenario, DynamicResult]]] = {name: [] for name in chosen}
    done = 0
    for scenario in scenarios:
        for name, options in chosen.items():
            out[name].append((scenario, run_dynamic(scenario, options, seed, duration)))
            done += 1
            if progress is not None:
                progress(done)
    return out


def summarise(results: dict[str, list[tuple[Scenario, DynamicResult]]]) -> dict[str, Any]:
    """The suite's JSON: ``strategies`` {name: figures} and ``runs`` [one object per run]."""
    strategies = {}
    runs = []
    for name, pairs in results.items():
        statuses = [r.status for _, r in pairs]
        cycles = np.concatenate([r.cycle_times_s for _, r in pairs]) if pairs else np.zeros(0)
        goal_times = [r.time_to_goal_s for _, r in pairs if r.time_to_goal_s is not None]
        strategies[name] = {
            "runs": len(pairs),
            "reached": statuses.count("reached"),
            "stopped": statuses.count("stopped"),
            "collided": statuses.count("collided"),
            "success_rate": statuses.count("reached") / len(pairs) if pairs else 0.0,
            "min_clearance_mm": min((r.min_clearance_mm for _, r in pairs), default=None),
            "cycle_time_s": _quantiles(cycles),
            "cycles": int(len(cycles)),
            "median_time_to_goal_s": float(np.median(goal_times)) if goal_times else None,
            "replans": int(sum(r.replans for _, r in pairs)),
        }
        for scenario, r in pairs:
            runs.append({"scenario": scenario.name, "strategy": name, "status": r.status,
                         "reason": r.reason, "time_to_goal_s": r.time_to_goal_s,
                         "min_clearance_mm": r.min_clearance_mm,
                         "cycle_time_s": _quantiles(r.cycle_times_s), "replans": r.replans,
                         "actions": r.actions})  # fmt: skip
    return {"strategies": strategies, "runs": runs}


def _quantiles(cycles: np.ndarray) -> dict[str, float]:
    if len(cycles) == 0:
        return {"p50": 0.0, "p99": 0.0, "max": 0.0}
    return {"p50": float(np.quantile(cycles, 0.5)), "p99": float(np.quantile(cycles, 0.99)),
            "max": float(cycles.max())}  # fmt: skip
