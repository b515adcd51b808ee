"""``contiplan ik``: a collision-free configuration whose tip is at the scenario's goal."""

from __future__ import annotations

import math
from typing import Any

import click
import numpy as np

from contiplan.cli.common import EXIT_NOT_REACHED, SCENARIO, echo_json
from contiplan.errors import InputError
from contiplan.io.scenario import Scenario
from contiplan.planning.ik import IKOptions, IKResult, solve_ik
from contiplan.planning.problem import Problem
from contiplan.validate import number


@click.command(name="ik")
@click.argument("scenario", type=SCENARIO)
@click.option(
    "--seed", type=click.IntRange(min=0), default=None,
    help="Seed of the random restarts (default: the scenario's planner seed, else 0).",
)  # fmt: skip
@click.option(
    "--tolerance", type=float, default=None,
    help="Largest tip error [mm] (default: a tenth of the goal's tolerance).",
)  # fmt: skip
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def ik(scenario: Scenario, seed: int | None, tolerance: float | None, as_json: bool) -> None:
    """Inverse kinematics: a free configuration of SCENARIO's robot with its tip at the goal.

    Levenberg-Marquardt with joint limits and random restarts; the solution clears every
    obstacle. Exit status 0 when one is found, 1 when not, 2 for bad input.
    """
    number("--tolerance", tolerance, "mm", 0.0, allow_none=True)
    if seed is None:
        seed = scenario.planner.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise InputError("planner.seed", seed, "must be a whole number >= 0")
    problem = Problem.from_scenario(scenario)
    # load the compiled code first, so that time_s is the search's and not the loading's
    solve_ik(problem, np.random.default_rng(0), IKOptions(max_iterations=1, restarts=1))
    result = solve_ik(problem, np.random.default_rng(seed), IKOptions(tolerance=tolerance))
    record = ik_record(scenario, problem, result, seed, tolerance)
    if as_json:
        echo_json(record)
    else:
        _print(record)
    if not result.success:
        raise SystemExit(EXIT_NOT_REACHED)


def ik_record(
    scenario: Scenario,
    problem: Problem,
    result: IKResult,
    seed: int,
    tolerance: float | None,
) -> dict[str, Any]:
    """The JSON object of ``contiplan ik --json``."""
    return {
        "status": "reached" if result.success else "failed",
        "reason": result.reason,
        "angles": result.q,
        "tip": problem.tip(result.q),
        "tip_error_mm": result.tip_error_mm,
        "clearance_mm": result.clearance_mm,
        "iterations": result.iterations,
        "time_s": result.time_s,
        # extras
        "scenario": scenario.name,
        "seed": seed,
        "restarts": result.restarts,
        "goal": problem.goal,
        "tolerance_mm": problem.tolerance / 10 if tolerance is None else tolerance,
    }


def _print(record: dict[str, Any]) -> None:
    status = record["status"].upper() + (f" - {record['reason']}" if record["reason"] else "")
    clearance = record["clearance_mm"]
    clear = "no obstacles" if not math.isfinite(clearance) else f"{clearance:.3f} mm"
    lines = [
        f"{record['scenario']}: inverse kinematics (seed {record['seed']}): {status}",
        "  angles           [" + ", ".join(f"{v:.6f}" for v in record["angles"]) + "] rad",
        "  tip              [" + ", ".join(f"{v:.4f}" for v in record["tip"]) + "] mm",
        f"  tip error        {record['tip_error_mm']:.5f} mm "
        f"(tolerance {record['tolerance_mm']:g} mm)",
        f"  clearance        {clear}",
        f"  search           {record['iterations']} iterations, {record['restarts']} restarts, "
        f"{record['time_s'] * 1e3:.2f} ms",
    ]
    click.echo("\n".join(lines))
