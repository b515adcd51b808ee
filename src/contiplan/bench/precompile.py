"""Compiling contiplan's kernels ahead of their first use.

numba compiles the hot path (forward kinematics, clearances, the potential, the planners'
loops, the motion checks) the first time it runs, which takes a minute or more, and caches
the machine code in ``__pycache__`` beside the sources. :func:`compile_kernels` runs every
compiled entry point once, on built-in scenarios, so that no later command compiles.

An install does it: ``pip install`` runs ``python -m contiplan.bench.precompile`` on the
package it is about to install (``setup.py``), so the first ``contiplan`` command after
installing loads the kernels instead of compiling them. The cache is valid only for the
numba release and the CPU that wrote it; elsewhere numba compiles again on first use, as it
would without it.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable

#: The built-in scenario every planner is compiled on (the service warms up on it too).
SCENARIO = "paper-single"
#: The planners compiled without optional packages (OMPL's need one; follow-the-leader a
#: robot on a stage, and shares their compiled code).
PLANNERS = ("bas-apf", "bas-apf-paper", "apf-traverse", "rrt-connect")
#: Simulated time [s] of the closed-loop run that compiles the dynamic replanner's code.
DYNAMIC_SECONDS = 0.5


def compile_planning() -> None:
    """Run every planner of :data:`PLANNERS` (with its smoothing, verification and plan
    record), inverse and forward kinematics and tip tracking once on :data:`SCENARIO`."""
    import contiplan.pipeline as pipeline
    from contiplan.io.records import dumps, plan_record
    from contiplan.io.scenario_files import load_scenario
    from contiplan.planning.planners import PLANNERS as SPECS
    from contiplan.planning.problem import Problem

    scenario = load_scenario(SCENARIO)
    problem = Problem.from_scenario(scenario)
    for name in PLANNERS:
        spec = SPECS[name]
        if spec.warm is not None:
            spec.warm(problem)
        outcome = pipeline.plan_scenario(scenario, name, 0, {"time_limit": 2.0})
        dumps(plan_record(outcome))
        if name == PLANNERS[0]:
            pipeline.track_scenario(outcome)
    pipeline.ik_record(scenario, 0, None)
    pipeline.fk_records(scenario, [scenario.start], ["angles"])


def compile_dynamic() -> None:
    """Run the closed loop among moving obstacles briefly on the first scenario of the
    built-in ``dynamic-100`` suite (the replanner and its space-time check)."""
    from contiplan.bench.dynamic_suites import load_dynamic_suite
    from contiplan.dynamic.closed_loop import run_dynamic

    run_dynamic(load_dynamic_suite("dynamic-100")[0], duration=DYNAMIC_SECONDS)


#: What :func:`compile_kernels` runs, in order, with a name for its progress.
STEPS: tuple[tuple[str, Callable[[], None]], ...] = (
    ("planners", compile_planning),
    ("dynamic replanner", compile_dynamic),
)


def compile_kernels(progress: Callable[[str], None] | None = None) -> float:
    """Compile (or load, when cached) every kernel contiplan's commands use; seconds taken.
    ``progress`` is called with each step's name before it runs."""
    started = time.perf_counter()
    for name, step in STEPS:
        if progress is not None:
            progress(name)
        step()
    return time.perf_counter() - started


def _announce(step: str) -> None:
    print(f"contiplan: compiling the kernels of the {step}", file=sys.stderr, flush=True)


def main() -> int:
    """``python -m contiplan.bench.precompile``: compile the kernels, saying so on stderr."""
    seconds = compile_kernels(_announce)
    print(f"contiplan: kernels compiled and cached in {seconds:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
