"""Compiled code (numba): the planners' hot path, one configuration at a time.

- :mod:`~contiplan.kernels.model`: the model packed for compiled code and the compiled
  FK, clearance, potential and certified motion check.
- :mod:`~contiplan.kernels.shapes`: compiled distances to obstacle shapes.
"""

from __future__ import annotations

from collections.abc import Callable

#: Called once each, without arguments, when numba starts compiling one of contiplan's
#: kernels in this process (never when it loads them from its cache): the command line
#: says there why the first call waits. Importing this package does not import numba.
compile_listeners: list[Callable[[], None]] = []
