"""Benchmarks: suites of scenarios and runs of planners over them.

- :mod:`~contiplan.bench.runs`: every planner on every scenario and seed, summarised.
- :mod:`~contiplan.bench.suites`: random static suites (``random-*``, ``cluttered-200``).
- :mod:`~contiplan.bench.dynamic_suites`, :mod:`~contiplan.bench.dynamic_runs`: moving
  obstacles (``dynamic-100``) and closed-loop runs over them.
- :mod:`~contiplan.bench.deploy_suites`: follow-the-leader deployments (``deploy-120``).
- :mod:`~contiplan.bench.ompl_log`: OMPL's benchmark log format.
- :mod:`~contiplan.bench.kernel_timing`: timings of the compiled hot path.
"""
