"""Ctrl-C is always clean (issue 22, item 2): whenever it comes, the command ends with status
130 and ``contiplan: interrupted`` on stderr, without a traceback, leaving no partial output,
its worker processes gone, soon after the signal.

Each case is a real ``contiplan`` process (``python -m contiplan``) sent SIGINT after a delay.
"Cold cache" means a fresh, empty ``NUMBA_CACHE_DIR``: the process is importing at 0.5 s and
compiling the hot path at 2, 10 and (on a loaded two-core machine) 30 s, where a
``KeyboardInterrupt`` inside numba's compiler used to end in a traceback.

About time: the only timed assertion is from the signal to the end of the process. It is
designed to take well under a second (the handler runs at once, or within
``WATCHER_DELAY_S`` from the watcher thread when the main thread is inside compiled code);
the tests allow :data:`SLACK_S` because CI machines are shared and a process that is ready to
exit may still wait that long for a core. Any hang is far beyond it.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from contiplan.cli import interrupts
from contiplan.control.stream import Faults
from tests.test_stream import SimThread, pty_pair

#: Longest accepted time [s] from SIGINT to the end of the process (see the module docstring).
SLACK_S = 5.0
#: Longest wait [s] for a command to reach the moment a test interrupts it.
SETUP_S = 180.0


def child_env() -> dict[str, str]:
    """The environment of a child run in another folder: PYTHONPATH made absolute, so that
    the child imports the contiplan this test imports."""
    env = dict(os.environ)
    paths = [os.path.abspath(p) for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    if paths:
        env["PYTHONPATH"] = os.pathsep.join(paths)
    return env


def start(args: list[str], cwd: Path, cold: bool) -> subprocess.Popen:
    env = child_env()
    if cold:
        env["NUMBA_CACHE_DIR"] = str(cwd / "numba-cache")
    return subprocess.Popen([sys.executable, "-m", "contiplan", *args], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip


def interrupt(process: subprocess.Popen) -> tuple[str, str, float]:
    """Send SIGINT; (stdout, stderr, seconds from the signal to the process's end)."""
    sent = time.monotonic()
    process.send_signal(signal.SIGINT)
    try:
        out, err = process.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        process.kill()
        out, err = process.communicate()
        pytest.fail(f"still running 60 s after SIGINT; stderr: {err[-2000:]}")
    return out, err, time.monotonic() - sent


def assert_clean(process: subprocess.Popen, err: str, took: float) -> None:
    assert process.returncode == 130, err
    assert "Traceback" not in err, err
    assert err.strip().splitlines()[-1] == "contiplan: interrupted", err
    assert took < SLACK_S, f"{took:.2f} s from SIGINT to exit"


def leftovers(folder: Path) -> list[str]:
    """What a command left in ``folder``: partial outputs are hidden (``.name.*``)."""
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


@pytest.mark.parametrize("delay", [0.5, 2.0, 10.0, 30.0])
def test_ctrl_c_during_a_cold_start_of_bench(tmp_path, delay):
    """Importing (0.5 s), compiling (2, 10 s), compiling or planning (30 s) on a cold cache."""
    out = tmp_path / "report"
    process = start(["bench", "random-200", "--planners", "bas-apf", "--out", str(out)],
                    tmp_path, cold=True)  # fmt: skip
    time.sleep(delay)
    assert process.poll() is None, process.communicate()[1]
    stdout, err, took = interrupt(process)
    assert_clean(process, err, took)
    assert stdout == ""
    assert not out.exists() and leftovers(tmp_path) == []


def _children(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                found.append(int(entry.name))
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"  # a zombie is dead, waiting to be reaped


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_ctrl_c_stops_bench_workers_too(tmp_path):
    process = start(["bench", "random-200", "--planners", "bas-apf", "--seeds", "100",
                     "--workers", "2"],
                    tmp_path, cold=False)  # fmt: skip
    deadline = time.monotonic() + SETUP_S
    workers: list[int] = []
    while len(workers) < 2 and time.monotonic() < deadline and process.poll() is None:
        time.sleep(0.2)
        workers = [p for p in _children(process.pid) if "resource_tracker" not in
                   Path(f"/proc/{p}/cmdline").read_text(errors="replace")]  # fmt: skip
    assert len(workers) >= 2, "the workers never started"
    time.sleep(1.0)  # let them get into their runs
    _, err, took = interrupt(process)
    assert_clean(process, err, took)
    deadline = time.monotonic() + SLACK_S
    while any(_alive(p) for p in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(p) for p in workers)


def _wait_for_partial(process: subprocess.Popen, folder: Path) -> None:
    deadline = time.monotonic() + SETUP_S
    while not leftovers(folder):
        assert process.poll() is None, process.communicate()[1]
        assert time.monotonic() < deadline, "no partial output ever appeared"
        time.sleep(0.02)


def test_ctrl_c_while_writing_a_folder_leaves_nothing_half_written(tmp_path, plan_path):
    out = tmp_path / "figures"
    process = start(["plot", str(plan_path), "--out", str(out)], tmp_path, cold=False)
    _wait_for_partial(process, tmp_path)
    time.sleep(0.3)  # inside the drawing
    _, err, took = interrupt(process)
    assert_clean(process, err, took)
    assert not out.exists() and leftovers(tmp_path) == []


def test_ctrl_c_while_replacing_a_folder_keeps_the_old_one(tmp_path, plan_path):
    out = tmp_path / "figures"
    command = [sys.executable, "-m", "contiplan", "plot", str(plan_path), "--out", str(out)]
    done = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    before = sorted(p.relative_to(out) for p in out.rglob("*"))
    process = start(["plot", str(plan_path), "--out", str(out)], tmp_path, cold=False)
    _wait_for_partial(process, tmp_path)
    time.sleep(0.3)
    _, err, took = interrupt(process)
    assert_clean(process, err, took)
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == before
    assert leftovers(tmp_path) == []


def test_ctrl_c_while_streaming_sends_stop_then_exits_130(plan_path):
    with pty_pair() as (controller_end, device):
        sim = SimThread(controller_end, faults=Faults())
        process = subprocess.Popen(
            [sys.executable, "-m", "contiplan", "stream", str(plan_path), "--port", device],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        deadline = time.monotonic() + SETUP_S
        while len(sim.commands()) < 20:  # paced at the control rate: a stream of seconds
            assert process.poll() is None, process.communicate()[1]
            assert time.monotonic() < deadline, "the stream never started"
            time.sleep(0.05)
        _, err, took = interrupt(process)
        sim.join()
    assert_clean(process, err, took)
    assert "stream stopped" in err
    assert "STOP" in sim.controller.received


SPIN = """
import numba
import contiplan.cli  # the command line's Ctrl-C handling, as the contiplan script has it

@numba.njit(nogil=True, cache=False)
def spin(n):
    x = 0.0
    for i in range(n):
        x += (i % 7) * 1e-9
    return x

spin(10)
print("ready", flush=True)
spin(10**12)  # far longer than any test: only the watcher thread can end the process
"""


def test_ctrl_c_inside_compiled_code_ends_the_process_from_the_watcher(tmp_path):
    """The main thread inside a compiled loop cannot run a Python signal handler until the
    loop returns; the watcher thread, woken by the signal's wake-up descriptor, ends the
    process all the same."""
    script = tmp_path / "contiplan"  # the command line's name: the handler is installed
    script.write_text(SPIN)
    process = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, cwd=tmp_path,
                               env=child_env())  # fmt: skip
    assert process.stdout is not None
    assert process.stdout.readline().strip() == "ready", process.communicate()[1]
    time.sleep(0.5)  # inside spin(10**12)
    _, err, took = interrupt(process)
    assert_clean(process, err, took)


def test_a_program_that_imports_contiplan_keeps_its_own_ctrl_c():
    """Only the contiplan command takes over the signals; pytest here is not it."""
    assert not interrupts.is_command_line()
    assert interrupts.install() is False
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
