"""Shared by the service's tests: a server started as a user starts it, and a controller
that runs the online loop over the network."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

SOURCE = Path(__file__).resolve().parents[1] / "src"


@dataclass
class Server:
    """A ``contiplan serve`` process on a free port."""

    process: subprocess.Popen
    url: str
    log: Path

    @property
    def pid(self) -> int:
        return self.process.pid

    def workers(self) -> list[int]:
        """Process ids of the server's worker processes (its children running the
        multiprocessing start-up code, not its resource tracker)."""
        out = []
        for entry in Path("/proc").iterdir():
            if not entry.name.isdigit():
                continue
            try:
                stat = (entry / "stat").read_text().rsplit(")", 1)[1].split()
                cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ")
            except OSError:
                continue
            if int(stat[1]) == self.pid and b"spawn_main" in cmd:
                out.append(int(entry.name))
        return sorted(out)

    def stop(self) -> int:
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(90)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(10)
        return self.process.returncode


def start_server(tmp: Path, *args: str, ready: bool = True, timeout: float = 600.0) -> Server:
    """``contiplan serve --port 0 ARGS``; waits until it listens (and, with ``ready``, until
    its workers are warm)."""
    from contiplan.client import Client

    log = tmp / f"serve-{time.monotonic_ns()}.log"
    env = {**os.environ, "PYTHONPATH": str(SOURCE)}
    handle = log.open("w")
    process = subprocess.Popen([sys.executable, "-m", "contiplan", "serve", "--port", "0", *args],
                               stdout=handle, stderr=subprocess.STDOUT, env=env)  # fmt: skip
    deadline = time.monotonic() + timeout
    url = None
    while url is None:
        found = re.search(r"listening on (http://\S+)", log.read_text())
        if found:
            url = found.group(1).replace("0.0.0.0", "127.0.0.1")
        elif process.poll() is not None or time.monotonic() > deadline:
            process.kill()
            raise AssertionError(f"the server did not start:\n{log.read_text()}")
        else:
            time.sleep(0.1)
    server = Server(process, url, log)
    if ready:
        token_file = next((args[i + 1] for i, a in enumerate(args) if a == "--token-file"), None)
        token = Path(token_file).read_text().strip() if token_file else None
        with Client(url, token) as client:
            while not client.ready():
                if time.monotonic() > deadline or process.poll() is not None:
                    server.stop()
                    raise AssertionError(f"the workers did not warm up:\n{log.read_text()}")
                time.sleep(0.2)
    return server


def run_online(client, scenario, rate: float = 50.0, duration: float = 30.0, seed: int = 0):
    """Drive ``scenario``'s robot through ``/v1/dynamic`` as a controller would: each tick,
    send the time, the configuration and the moving obstacles where they truly are, then
    run the command for one tick. (times, angles, commands)."""
    from contiplan.scene.obstacle_motion import Waypoints  # noqa: F401  (the scenario's motions)

    dt = 1.0 / rate
    moving = [i for i, o in enumerate(scenario.scene.obstacles) if o.moving]
    q = np.asarray(scenario.start, dtype=float)
    t = 0.0
    times, angles, commands = [t], [q.copy()], []
    with client.dynamic(scenario, rate=rate, seed=seed) as session:
        assert session.started["moving"] == moving
        while t < duration:
            observed = [{"t": t, "id": i, "center": list(scenario.scene.obstacles[i].center_at(t))}
                        for i in moving]  # fmt: skip
            command = session.tick(t, q, observed)
            commands.append(command)
            if command["at_goal"]:
                break
            path_t = np.asarray(command["path"]["t"])
            path_q = np.asarray(command["path"]["angles"])
            end = t + dt
            q = np.array([np.interp(end, path_t, path_q[:, j]) for j in range(len(q))])
            t = end
            times.append(t)
            angles.append(q.copy())
    return np.asarray(times), np.stack(angles), commands
