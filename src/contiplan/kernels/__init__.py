"""Compiled code (numba): the planners' hot path, one configuration at a time.

- :mod:`~contiplan.kernels.model`: the model packed for compiled code and the compiled
  FK, clearance, potential and certified motion check.
- :mod:`~contiplan.kernels.shapes`: compiled distances to obstacle shapes.
"""
