"""Files: what contiplan reads and writes.

- :mod:`~contiplan.io.scenario`: the scenario format, built-in scenarios.
- :mod:`~contiplan.io.records`: records of results as JSON, saved plans.
- :mod:`~contiplan.io.outputs`: how every output file and folder is written.
"""
