"""Ctrl-C for the command line: stop at once and cleanly, whatever is running.

A ``KeyboardInterrupt`` raised wherever the main thread happens to be can land inside
numba's compiler, LLVM, a physics step or a worker pool's bookkeeping, and leave them broken
(``RuntimeError: no compiled object yet ...``) or waiting. So the ``contiplan`` process never
raises it: :func:`install` makes SIGINT (Ctrl-C) and SIGTERM end the process from a handler
that

1. kills the worker processes this process started (``bench --workers N``);
2. removes the temporary files and folders of every write in progress
   (:func:`contiplan.io.outputs.discard_partial`; a finished output only ever appears by a
   rename, so nothing half-written is left behind, and an output being replaced keeps its
   old version);
3. flushes stdout and stderr, prints ``contiplan: interrupted`` on stderr (``contiplan:
   terminated`` for SIGTERM) and ends the process with :func:`os._exit`, status 130
   (128 + SIGINT, as shells report it; 143 for SIGTERM), without a traceback.

The handler runs in the main thread as soon as the interpreter gets there. When the main
thread is inside compiled code for a while (the planners' loops, which release the GIL), a
watcher thread woken by the signal's wake-up file descriptor does the same after
:data:`WATCHER_DELAY_S`. A command that must answer Ctrl-C itself (``stream`` sends STOP to
the controller) runs that part under :func:`raising`, where Ctrl-C is a ``KeyboardInterrupt``
again; the watcher still ends the process after :data:`RAISING_GRACE_S` if the command has
not by then.
"""

from __future__ import annotations

import contextlib
import faulthandler
import os
import signal
import sys
import threading
from collections.abc import Iterator
from types import FrameType
from typing import NoReturn, TextIO

#: Exit status after Ctrl-C (128 + SIGINT).
EXIT_INTERRUPTED = 130
#: Exit status after SIGTERM (128 + SIGTERM).
EXIT_TERMINATED = 143
#: How long [s] the watcher leaves the main thread to handle the signal itself.
WATCHER_DELAY_S = 0.2
#: How long [s] a command running under :func:`raising` has to finish after Ctrl-C.
RAISING_GRACE_S = 0.8

#: After this long [s] stopping, the process ends whatever is blocking it (status 1).
BACKSTOP_S = 5.0

_SIGNALS: dict[int, tuple[int, str]] = {signal.SIGINT: (EXIT_INTERRUPTED, "interrupted"),
            signal.SIGTERM: (EXIT_TERMINATED, "terminated")}  # fmt: skip

_stopping = threading.RLock()
_stopper: list[int] = []  # the thread ident that is stopping the process, once one is
_raising = [0]  # depth of raising() blocks
_owner = [0]  # the pid that installed the handler (a forked child must not act as it)
_signalled = threading.Event()


def is_command_line() -> bool:
    """True when this process is the ``contiplan`` command: its script, or
    ``python -m contiplan`` (the package's ``__init__`` makes the same test to cover its own
    imports before this module is loaded)."""
    if os.path.basename(sys.argv[0] if sys.argv else "") in ("contiplan", "contiplan.exe"):
        return True
    argv = list(getattr(sys, "orig_argv", ()))
    return "-mcontiplan" in argv or any(
        a == "-m" and b == "contiplan" for a, b in zip(argv, argv[1:], strict=False)
    )


def install() -> bool:
    """Take over SIGINT and SIGTERM for the command line (see the module docstring).

    Only in the main thread of the ``contiplan`` process (:func:`is_command_line`): a
    program that imports contiplan keeps its own Ctrl-C. Returns True when installed.
    """
    if not is_command_line() or threading.current_thread() is not threading.main_thread():
        return False
    if installed():
        return True
    read, write = os.pipe()
    os.set_blocking(write, False)
    for signum in _SIGNALS:
        signal.signal(signum, _on_signal)
    signal.set_wakeup_fd(write, warn_on_full_buffer=False)
    _owner[0] = os.getpid()
    threading.Thread(target=_watch, args=(read,), name="contiplan-interrupt", daemon=True).start()
    os.register_at_fork(after_in_child=_in_child)
    return True


@contextlib.contextmanager
def raising() -> Iterator[None]:
    """Within this block Ctrl-C raises ``KeyboardInterrupt`` in the main thread, for code
    that must answer it itself (and is quick about it: the process ends
    :data:`RAISING_GRACE_S` after the signal in any case)."""
    _raising[0] += 1
    try:
        yield
    finally:
        _raising[0] -= 1


def installed() -> bool:
    """True when :func:`install` took over the signals of this process."""
    return _owner[0] == os.getpid()


def exit_interrupted() -> NoReturn:
    """End the command after a Ctrl-C it answered itself (a ``KeyboardInterrupt`` under
    :func:`raising`, or in a program that did not :func:`install`): as :func:`stop` when
    installed, else ``contiplan: interrupted`` on stderr and ``SystemExit(130)``."""
    if installed():
        stop(signal.SIGINT)
    sys.stderr.write("contiplan: interrupted\n")
    raise SystemExit(EXIT_INTERRUPTED)


def _on_signal(signum: int, frame: FrameType | None) -> None:
    """The Python-level handler (main thread)."""
    if os.getpid() != _owner[0]:  # a forked child that kept the handler: leave quietly
        os._exit(_SIGNALS.get(signum, (EXIT_INTERRUPTED, ""))[0])
    _signalled.set()
    if _raising[0] and signum == signal.SIGINT:
        raise KeyboardInterrupt
    stop(signum)


def _watch(read: int) -> None:
    """The watcher thread: woken by every signal that has a Python handler."""
    while True:
        try:
            data = os.read(read, 64)
        except InterruptedError:
            continue
        except OSError:
            return
        if not data:
            return
        for signum in data:
            if signum not in _SIGNALS:
                continue
            grace = RAISING_GRACE_S if _raising[0] and signum == signal.SIGINT else 0.0
            # the main thread normally gets there first; this is for when it is inside
            # compiled code (or a long C call) and cannot run the handler
            threading.Event().wait(max(grace, WATCHER_DELAY_S))
            stop(signum)


def stop(signum: int = signal.SIGINT) -> None:
    """End the process now: kill the workers, remove partial outputs, say so, exit with
    128 + ``signum``. Safe from any thread and against a second signal: it returns only to
    a second signal's handler in the thread that is already stopping."""
    if not _stopping.acquire(blocking=False):
        while True:  # another thread is stopping the process: wait for it to end
            threading.Event().wait(60.0)
    if _stopper:
        return  # a second signal while this thread is stopping (the lock is re-entrant)
    _stopper.append(threading.get_ident())
    with contextlib.suppress(BaseException):
        # should a flush below block (a full pipe nobody reads), end anyway
        faulthandler.dump_traceback_later(BACKSTOP_S, exit=True, file=_devnull())
    status, word = _SIGNALS.get(signum, (EXIT_INTERRUPTED, "interrupted"))
    with contextlib.suppress(BaseException):
        _kill_workers()
    with contextlib.suppress(BaseException):
        outputs = sys.modules.get("contiplan.io.outputs")
        if outputs is not None:
            outputs.discard_partial()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(BaseException):
            stream.flush()
    with contextlib.suppress(BaseException):
        if os.isatty(2):  # a progress bar may be on the line, the cursor hidden: undo both
            os.write(2, b"\r\x1b[2K\x1b[?25h")
        os.write(2, f"contiplan: {word}\n".encode())
    os._exit(status)


def _devnull() -> TextIO:
    return open(os.devnull, "w")  # noqa: SIM115  (kept open until the process ends)


def _kill_workers() -> None:
    """SIGKILL every child process started with multiprocessing (a process pool's workers).

    Never imports: a module not loaded yet has started nothing.
    """
    multiprocessing = sys.modules.get("multiprocessing")
    if multiprocessing is None:
        return
    for child in multiprocessing.active_children():
        with contextlib.suppress(OSError, ValueError, AttributeError):
            child.kill()


def _in_child() -> None:
    """After a fork: the child (a pool worker) leaves Ctrl-C to this process, which kills
    it, and dies of SIGTERM as usual."""
    with contextlib.suppress(ValueError, OSError):
        signal.set_wakeup_fd(-1)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
