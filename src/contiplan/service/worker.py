"""A planning worker's life: warm up, then answer jobs one at a time, until told to stop.

The worker plans a built-in scenario once before anything else (the compiled code loaded,
or compiled on a first run), then says ``("ready", seconds)``. Each ``("job", Job)`` is
answered ``("answer", Answer)``; ``None`` or a closed pipe ends it. It ignores Ctrl-C (the
service stops its workers itself), and SIGTERM lets the job in hand finish first.
"""

from __future__ import annotations

import signal
import sys
from multiprocessing.connection import Connection
from types import FrameType

_busy = False
_stopping = False


def main(conn: Connection, warm: bool) -> None:
    """The worker's loop (the target of its process)."""
    global _busy
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _on_term)
    from contiplan.service import jobs

    seconds = jobs.warm() if warm else 0.0
    conn.send(("ready", seconds))
    while not _stopping:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            return
        if message is None:
            return
        kind, payload = message
        if kind == "job":
            _busy = True
            answer = jobs.run(payload)
            _busy = False
            try:
                conn.send(("answer", answer))
            except (BrokenPipeError, OSError):
                return


def _on_term(signum: int, frame: FrameType | None) -> None:
    global _stopping
    if not _busy:
        sys.exit(0)
    _stopping = True
