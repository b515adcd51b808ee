"""Local worker processes (``bench --workers N``, the demo's scenarios): how a worker is set
up, and how its pool is stopped at once."""

from __future__ import annotations

import os
import signal
import sys
from concurrent.futures import ProcessPoolExecutor

#: Linux's prctl option: the signal a process gets when its parent ends.
PR_SET_PDEATHSIG = 1


def worker_setup(parent: int) -> None:
    """Set up a local worker process of the process ``parent`` (its pid): Ctrl-C is the
    parent's to answer (it stops its workers), and on Linux the worker dies with the parent,
    however the parent ends."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
        except (OSError, AttributeError):
            pass
        if os.getppid() != parent:  # the parent ended before the line above
            os._exit(1)


def stop_now(pool: ProcessPoolExecutor) -> None:
    """Kill the pool's workers and drop its queued work (on Ctrl-C or an error in the
    parent: the workers stop now, not after their tasks)."""
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        process.kill()
    pool.shutdown(wait=False, cancel_futures=True)
