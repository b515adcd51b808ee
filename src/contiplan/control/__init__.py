"""Talking to a robot's controller.

- :mod:`~contiplan.control.commands`: cable-length command trajectories: rates, time scaling.
- :mod:`~contiplan.control.command_files`: their files (CSV, JSON), written through
  :mod:`contiplan.io.outputs`.
- :mod:`~contiplan.control.stream`: streaming commands to a controller, and a simulated
  controller.
"""
