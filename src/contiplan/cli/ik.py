"""``contiplan ik``: a collision-free configuration whose tip is at the scenario's goal."""

from __future__ import annotations

import math
from typing import Any

import click

from contiplan.cli.common import EXIT_NOT_REACHED, SCENARIO, echo_json
from contiplan.io.scenario import Scenario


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
    from contiplan.pipeline import ik_record

    record = ik_record(scenario, seed, tolerance)
    if as_json:
        echo_json(record)
    else:
        _print(record)
    if record["status"] != "reached":
        raise SystemExit(EXIT_NOT_REACHED)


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
