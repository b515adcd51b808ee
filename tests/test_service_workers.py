"""The service under stress, on one worker and a queue of one: backpressure (503), a killed
worker (500, replaced), a client that goes away (its work stopped), SIGTERM (the request in
flight answered, then exit 0), and the token off loopback (401)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
import urllib.parse

import pytest

from contiplan.client import Client
from contiplan.io.scenario_files import load_scenario, scenario_to_dict
from tests.service_helpers import SOURCE, start_server

#: Configurations of a slow request: forward kinematics of a 16-segment robot (seconds).
SLOW_ROWS = 1500


def slow_body() -> dict:
    """A request that keeps a worker busy for a few seconds, the same way every time."""
    doc = scenario_to_dict(load_scenario("paper-single"))
    doc["robot"]["segment_lengths"] = [60.0] * 16
    doc["robot"]["disks_per_segment"] = 64
    del doc["robot"]["angle_min"], doc["robot"]["angle_max"]
    doc["start"]["angles"] = [0.0] * 32
    doc["goal"] = {"position": [100.0, 0.0, 800.0]}
    return {"scenario": doc, "angles": [[0.01] * 32] * SLOW_ROWS}


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    started = start_server(tmp_path_factory.mktemp("serve"), "--workers", "1", "--queue", "1")
    yield started
    started.stop()


def post_later(
    url: str, path: str, body: dict, out: list, token: str | None = None
) -> threading.Thread:
    def run() -> None:
        with Client(url, token, timeout=300) as client:
            out.append(client.request("POST", path, body))

    thread = threading.Thread(target=run)
    thread.start()
    return thread


def wait_busy(client: Client, busy: int = 1, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while f'contiplan_workers{{state="busy"}} {busy:.1f}' not in client.metrics():
        assert time.monotonic() < deadline, "no worker took the request"
        time.sleep(0.02)


def wait_ready(client: Client, timeout: float = 300.0) -> None:
    deadline = time.monotonic() + timeout
    while not (client.ready() and 'contiplan_workers{state="warm"} 1.0' in client.metrics()):
        assert time.monotonic() < deadline, "the worker was not replaced"
        time.sleep(0.1)


def test_a_full_queue_is_503_with_retry_after(server):
    with Client(server.url) as client:
        answers: list = []
        threads = [post_later(server.url, "/v1/fk", slow_body(), answers)]
        wait_busy(client)
        threads.append(post_later(server.url, "/v1/fk", slow_body(), answers))  # waits
        deadline = time.monotonic() + 30
        while "contiplan_queue_length 1.0" not in client.metrics():
            assert time.monotonic() < deadline
            time.sleep(0.02)
        parts = urllib.parse.urlsplit(server.url)
        import http.client

        conn = http.client.HTTPConnection(parts.hostname, parts.port, timeout=60)
        conn.request("POST", "/v1/plan", json.dumps({"scenario": "paper-single"}))
        refused = conn.getresponse()
        assert refused.status == 503
        assert int(refused.getheader("Retry-After")) >= 1
        assert "queue" in json.loads(refused.read())["error"]
        for thread in threads:
            thread.join(300)
        assert [status for status, _ in answers] == [200, 200]
        assert 'contiplan_worker_events_total{event="rejected"} 1.0' in client.metrics()


def test_a_killed_worker_is_replaced_and_its_request_answered_500(server):
    with Client(server.url) as client:
        answers: list = []
        thread = post_later(server.url, "/v1/fk", slow_body(), answers)
        wait_busy(client)
        (worker,) = server.workers()
        os.kill(worker, signal.SIGKILL)
        thread.join(120)
        status, raw = answers[0]
        assert status == 500
        assert "killed by SIGKILL" in json.loads(raw)["error"]
        wait_ready(client)
        assert server.workers() != [worker]
        assert client.plan("paper-single")["status"] == "reached"
        assert 'contiplan_worker_events_total{event="crashed"} 1.0' in client.metrics()


def test_the_work_of_a_client_that_goes_away_is_stopped(server):
    import http.client

    with Client(server.url) as client:
        wait_ready(client)
        (worker,) = server.workers()
        parts = urllib.parse.urlsplit(server.url)
        conn = http.client.HTTPConnection(parts.hostname, parts.port, timeout=60)
        conn.request("POST", "/v1/fk", json.dumps(slow_body()))
        wait_busy(client)
        conn.close()  # the client goes away
        deadline = time.monotonic() + 60
        while 'contiplan_worker_events_total{event="cancelled"} 1.0' not in client.metrics():
            assert time.monotonic() < deadline, "the request was not cancelled"
            time.sleep(0.05)
        wait_ready(client)
        assert server.workers() != [worker]  # its worker was stopped, another started
        assert client.plan("paper-single")["status"] == "reached"


def test_sigterm_answers_the_request_in_flight_then_exits_0(tmp_path):
    server = start_server(tmp_path, "--workers", "1")
    with Client(server.url) as client:
        answers: list = []
        thread = post_later(server.url, "/v1/fk", slow_body(), answers)
        wait_busy(client)
    server.process.send_signal(signal.SIGTERM)
    thread.join(300)
    assert answers and answers[0][0] == 200
    assert len(json.loads(answers[0][1])["results"]) == SLOW_ROWS
    assert server.process.wait(120) == 0
    assert server.workers() == []


def test_off_loopback_a_token_is_required(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(SOURCE)}
    refused = subprocess.run([sys.executable, "-m", "contiplan", "serve", "--host", "0.0.0.0",
                              "--port", "0"], capture_output=True, text=True, env=env,
                             timeout=120)  # fmt: skip
    assert refused.returncode == 2
    assert "--host = '0.0.0.0'" in refused.stderr and "--token-file" in refused.stderr
    token = tmp_path / "token"
    token.write_text("s3cret-token\n")
    server = start_server(tmp_path, "--host", "0.0.0.0", "--workers", "1", "--token-file",
                          str(token))  # fmt: skip
    try:
        with Client(server.url) as anonymous:
            for path in ("/v1/health", "/v1/plan", "/openapi.json", "/v1/metrics"):
                status, raw = anonymous.request("POST" if path == "/v1/plan" else "GET", path,
                                                {"scenario": "paper-single"}
                                                if path == "/v1/plan" else None)  # fmt: skip
                assert status == 401, path
                assert "token" in json.loads(raw)["error"]
        with Client(server.url, "wrong-token") as wrong:
            assert wrong.request("GET", "/v1/health")[0] == 401
        with Client(server.url, "s3cret-token") as right:
            assert right.health() == {"status": "ok"}
            assert right.plan("paper-single")["status"] == "reached"
    finally:
        assert server.stop() == 0
