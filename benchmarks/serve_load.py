"""Load on the planning service, against the command line's per-call time, in one run.

Starts ``contiplan serve`` on the loopback address with 2 workers, then 8 concurrent clients
each send 200 ``/v1/plan`` requests, drawn at random (fixed seed) between the built-in
``paper-single`` and the scenarios of the built-in suite ``cluttered-200`` (sent inline), each
with its own planner seed so that every request plans. Reported: per scene, the count, the
errors (anything but a 200 with a plan), p50 and p99 latency (request sent to answer read);
the throughput; the workers' compute time (``Server-Timing``); and, in the same run, the
wall time of one ``contiplan plan paper-single --json`` (a fresh process per call, after a
first call that loads the compiled code), and the latency of paper-single requests from one
client alone before the load. Loopback only; bounded in count and in time
(``--max-seconds``).

    PYTHONPATH=src python3 benchmarks/serve_load.py [--clients 8] [--requests 200]
        [--workers 2] [--cli-calls 3] [--max-seconds 900] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

SOURCE = Path(__file__).resolve().parents[1] / "src"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--clients", type=int, default=8)
    parser.add_argument("--requests", type=int, default=200, help="per client")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--cli-calls", type=int, default=3)
    parser.add_argument(
        "--solo",
        type=int,
        default=50,
        help="paper-single requests of one client alone, before the load",
    )
    parser.add_argument("--max-seconds", type=float, default=900.0)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    sys.path.insert(0, str(SOURCE))
    from contiplan.bench.suites import builtin_suite
    from contiplan.client import Client
    from contiplan.io.scenario_files import scenario_to_dict

    cluttered = [scenario_to_dict(s) for s in builtin_suite("cluttered-200")]
    env = {**os.environ, "PYTHONPATH": str(SOURCE)}
    log = Path(tempfile.mkdtemp(prefix="serve-load-")) / "serve.log"
    server = subprocess.Popen(
        [sys.executable, "-m", "contiplan", "serve", "--port", "0", "--workers", str(args.workers)],
        env=env,
        stdout=log.open("w"),
        stderr=subprocess.STDOUT,
    )
    try:
        url = _wait_listening(server, log)
        with Client(url) as probe:
            while not probe.ready():
                time.sleep(0.2)
            probe.plan("paper-single")  # the first request of the main process
            solo = []
            for seed in range(args.solo):
                sent = time.perf_counter()
                probe.plan("paper-single", seed=seed)
                solo.append(time.perf_counter() - sent)
        load = os.getloadavg()
        results = _run_clients(url, cluttered, args)
        load_after = os.getloadavg()
    finally:
        server.terminate()
        server.wait(120)
    cli = _cli_times(env, args.cli_calls)
    report = _report(results, cli, args, load, load_after)
    report["solo_paper_single_ms"] = {
        "p50": float(np.quantile(solo, 0.5) * 1e3),
        "p99": float(np.quantile(solo, 0.99) * 1e3),
    }
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        _print(report)


def _wait_listening(server: subprocess.Popen, log: Path) -> str:
    deadline = time.monotonic() + 600
    while time.monotonic() < deadline:
        found = re.search(r"listening on (http://\S+)", log.read_text())
        if found:
            return found.group(1)
        if server.poll() is not None:
            raise SystemExit(f"the server did not start:\n{log.read_text()}")
        time.sleep(0.1)
    raise SystemExit("the server did not start in 600 s")


def _run_clients(url: str, cluttered: list[dict], args: argparse.Namespace) -> list[dict]:
    from contiplan.client import Client

    results: list[dict] = []
    lock = threading.Lock()
    stop_at = time.monotonic() + args.max_seconds
    started = time.perf_counter()

    def client(index: int) -> None:
        rng = random.Random(index)
        with Client(url, timeout=120) as c:
            for k in range(args.requests):
                if time.monotonic() > stop_at:
                    return
                seed = index * args.requests + k
                if rng.random() < 0.5:
                    kind, body = "paper-single", {"scenario": "paper-single", "seed": seed}
                else:
                    kind = "cluttered-200"
                    body = {"scenario": cluttered[rng.randrange(len(cluttered))], "seed": seed}
                sent = time.perf_counter()
                try:
                    status, raw, timing = _post(c, body)
                    ok = status == 200 and json.loads(raw).get("status") in ("reached", "failed")
                except Exception as exc:  # counted as an error, with its kind
                    status, ok, timing = repr(exc)[:80], False, {}
                latency = time.perf_counter() - sent
                with lock:
                    results.append(
                        {
                            "kind": kind,
                            "latency": latency,
                            "ok": ok,
                            "status": status,
                            "at": sent - started,
                            **timing,
                        }
                    )

    threads = [threading.Thread(target=client, args=(i,)) for i in range(args.clients)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return results


def _post(client, body: dict) -> tuple[int, bytes, dict]:
    status, headers, raw = client._request("POST", "/v1/plan", body)
    timing = {}
    for part in headers.get("server-timing", "").split(","):
        name, _, dur = part.strip().partition(";dur=")
        if dur:
            timing[name] = float(dur) / 1e3
    return status, raw, timing


def _cli_times(env: dict, calls: int) -> list[float]:
    command = [sys.executable, "-m", "contiplan", "plan", "paper-single", "--json"]
    subprocess.run(command, env=env, capture_output=True, check=True)  # loads the compiled code
    times = []
    for _ in range(calls):
        started = time.perf_counter()
        subprocess.run(command, env=env, capture_output=True, check=True)
        times.append(time.perf_counter() - started)
    return times


def _report(results: list[dict], cli: list[float], args, load, load_after) -> dict:
    span = max(r["at"] + r["latency"] for r in results) - min(r["at"] for r in results)
    out: dict = {
        "clients": args.clients,
        "requests_per_client": args.requests,
        "workers": args.workers,
        "requests": len(results),
        "errors": sum(not r["ok"] for r in results),
        "throughput_per_s": len(results) / span,
        "wall_s": span,
        "cli_per_call_s": {"median": float(np.median(cli)), "all": cli},
        "load_average_before": load,
        "load_average_after": load_after,
        "scenes": {},
    }
    for kind in ("paper-single", "cluttered-200"):
        rows = [r for r in results if r["kind"] == kind]
        lat = np.array([r["latency"] for r in rows])
        compute = np.array([r.get("compute", np.nan) for r in rows])
        queue = np.array([r.get("queue", np.nan) for r in rows])
        out["scenes"][kind] = {
            "requests": len(rows),
            "errors": sum(not r["ok"] for r in rows),
            "p50_ms": float(np.quantile(lat, 0.5) * 1e3),
            "p99_ms": float(np.quantile(lat, 0.99) * 1e3),
            "max_ms": float(lat.max() * 1e3),
            "compute_p50_ms": float(np.nanquantile(compute, 0.5) * 1e3),
            "compute_p99_ms": float(np.nanquantile(compute, 0.99) * 1e3),
            "queue_p50_ms": float(np.nanquantile(queue, 0.5) * 1e3),
            "queue_p99_ms": float(np.nanquantile(queue, 0.99) * 1e3),
        }
    out["error_examples"] = sorted({str(r["status"]) for r in results if not r["ok"]})[:5]
    return out


def _print(r: dict) -> None:
    print(
        f"{r['clients']} clients x {r['requests_per_client']} plan requests, "
        f"{r['workers']} workers: {r['requests']} requests, {r['errors']} errors, "
        f"{r['throughput_per_s']:.1f} requests/s over {r['wall_s']:.1f} s"
    )
    print(
        f"{'scene':<15}{'requests':>9}{'errors':>8}{'p50 ms':>9}{'p99 ms':>9}{'max ms':>9}"
        f"{'compute p50/p99':>17}{'queue p50/p99':>15}"
    )
    for kind, s in r["scenes"].items():
        print(
            f"{kind:<15}{s['requests']:>9}{s['errors']:>8}{s['p50_ms']:>9.1f}{s['p99_ms']:>9.1f}"
            f"{s['max_ms']:>9.0f}{s['compute_p50_ms']:>10.1f}/{s['compute_p99_ms']:<6.1f}"
            f"{s['queue_p50_ms']:>8.1f}/{s['queue_p99_ms']:<6.1f}"
        )
    solo = r["solo_paper_single_ms"]
    print(f"one client alone, paper-single: p50 {solo['p50']:.1f} ms, p99 {solo['p99']:.1f} ms")
    cli = r["cli_per_call_s"]
    print(
        f"contiplan plan paper-single --json (a process per call): median "
        f"{cli['median']:.2f} s ({', '.join(f'{t:.2f}' for t in cli['all'])})"
    )
    print(
        f"load average before/after: {r['load_average_before'][0]:.2f} / "
        f"{r['load_average_after'][0]:.2f} (2 cores, shared)"
    )
    if r["error_examples"]:
        print("errors:", r["error_examples"])


if __name__ == "__main__":
    main()
