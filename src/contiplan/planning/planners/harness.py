"""What the compiled planners share: their state array's common slots, its status codes, and
the way their loops run in chunks.

A compiled planner (BAS-APF, APF by traversal, RRT-Connect) keeps its search in an int64
state array between chunks of iterations. Its first slots are the same for all
(:data:`STATUS`, :data:`ITERATIONS`); a planner's own slots start at :data:`OWN`. The loop
takes its options as a named record (a ``NamedTuple`` of the options' fields, passed as
:func:`~contiplan.kernels.model.wire` makes it) and the kernel's model as
``problem.kernel.wired``, and runs as ``loop(*args, chunk)`` (:func:`run_compiled`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from contiplan.planning.planners.base import run_chunked

#: The codes a compiled loop leaves in ``state[STATUS]``: still running (the time limit
#: decides), goal reached (for RRT-Connect: the trees met), trapped in a local minimum, the
#: iteration budget used up, a tree out of room.
RUNNING, REACHED, LOCAL_MINIMUM, ITERATION_LIMIT, TREE_FULL = range(5)

#: The slots every compiled search's state begins with: its status code and the iterations
#: done so far.
STATUS, ITERATIONS = 0, 1
#: The first of a planner's own slots.
OWN = 2


def new_state(slots: int) -> NDArray[np.int64]:
    """A search's state of ``slots`` int64 slots in all (the common ones included), every
    slot 0: :data:`RUNNING`, no iteration done."""
    if slots < OWN:
        raise ValueError(f"a search's state needs at least {OWN} slots, got {slots}")
    return np.zeros(slots, dtype=np.int64)


def run_compiled(
    loop: Callable[..., Any], args: tuple, state: NDArray[np.int64], time_limit: float
) -> float:
    """Run ``loop(*args, chunk)`` — up to ``chunk`` more iterations, resuming from ``state``,
    one of ``args`` — until ``state[STATUS]`` is no longer :data:`RUNNING` or ``time_limit``
    [s] has passed; returns the elapsed wall time [s] of the chunks.

    A zero-length chunk first loads (or compiles) the loop, so the clock times the search
    alone.
    """
    loop(*args, 0)

    def step(chunk: int) -> bool:
        loop(*args, chunk)
        return bool(state[STATUS] != RUNNING)

    return run_chunked(step, time_limit)
