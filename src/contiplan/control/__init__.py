"""Talking to a robot's controller.

- :mod:`~contiplan.control.commands`: cable-length command trajectories and their files.
- :mod:`~contiplan.control.stream`: streaming commands to a controller, and a simulated
  controller.
"""
