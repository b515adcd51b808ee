"""A thousand malformed or hostile requests: each answered 4xx with an error message (never a
traceback, never a 5xx), the service up afterwards and its memory flat."""

from __future__ import annotations

import contextlib
import http.client
import json
import math
import urllib.parse
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from contiplan.io.scenario_files import load_scenario, scenario_to_dict
from tests.service_helpers import start_server

ENDPOINTS = ("/v1/plan", "/v1/fk", "/v1/ik", "/v1/clearance", "/v1/scenes")
BASE = scenario_to_dict(load_scenario("paper-single"))
#: Fields of the scenario and their wrong values: every one of these is refused.
WRONG = st.one_of(
    st.text(max_size=5),
    st.booleans(),
    st.none(),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
)
NUMBER_PATHS = (
    ("robot", "body_radius"),
    ("robot", "cable_radius"),
    ("goal", "tolerance"),
    ("robot", "disks_per_segment"),
)


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    started = start_server(tmp_path_factory.mktemp("serve"), "--workers", "1", "--max-body", "1")
    yield started
    assert started.stop() == 0


def rss_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise AssertionError("no VmRSS")


def body_with(path: tuple[str, ...], value: object, endpoint: str) -> dict:
    doc = json.loads(json.dumps(BASE))
    table = doc
    for key in path[:-1]:
        table = table[key]
    table[path[-1]] = value
    return envelope(doc, endpoint)


def envelope(scenario: object, endpoint: str, **extra: object) -> dict:
    body: dict = {"scenario": scenario, **extra}
    if endpoint in ("/v1/fk", "/v1/clearance"):
        body.setdefault("angles", [[0.0, 0.0, 0.0, 0.0]])
    return body


def hostile() -> st.SearchStrategy[tuple[str, bytes]]:
    endpoint = st.sampled_from(ENDPOINTS)
    raw_bytes = st.binary(max_size=64).filter(lambda b: not _json_object(b))
    not_json = st.tuples(endpoint, raw_bytes)
    wrong_type = st.builds(
        lambda e, p, v: (e, _dump(body_with(p, v, e))),
        endpoint,
        st.sampled_from(NUMBER_PATHS),
        WRONG,
    )
    not_finite = st.builds(
        lambda e, p, t: (e, _dump(body_with(p, 1.5, e)).replace(b"1.5", t)),
        endpoint,
        st.sampled_from(NUMBER_PATHS),
        st.sampled_from([b"NaN", b"Infinity", b"-Infinity", b"1e999"]),
    )
    huge = st.builds(
        lambda e, n: (e, _dump(body_with(("start", "angles"), [0.0] * n, e))),
        endpoint,
        st.integers(5, 60_000),
    )
    unknown = st.builds(
        lambda e, k: (e, _dump({**envelope("paper-single", e), f"x_{k}": 1})),
        endpoint,
        st.text(max_size=8),
    )
    nested = st.builds(
        lambda e, n: (
            e,
            b'{"scenario": "paper-single", "options": {"a": ' + b"[" * n + b"0" + b"]" * n + b"}}",
        ),
        endpoint,
        st.integers(33, 20_000),
    )
    files = st.sampled_from(
        [
            "/etc/passwd",
            "../../../../etc/shadow",
            "~/.ssh/id_rsa",
            "C:\\Windows\\win.ini",
            "/proc/self/environ",
            "vessel.stl",
            "..",
            ".",
            "a/../../b.stl",
            "\x00.stl",
        ]
    )
    paths = st.builds(
        lambda e, f: (e, _dump(body_with(("obstacles",), [{"shape": "mesh", "file": f}], e))),
        endpoint,
        files,
    )
    names = st.builds(
        lambda e, f: (e, _dump({**envelope("paper-single", e), "files": {f: "AA=="}})),
        endpoint,
        files,
    )
    not_a_scene = st.builds(
        lambda e, s: (
            e,
            _dump({"scene": s, "angles": [[0, 0, 0, 0]]})
            if e in ("/v1/fk", "/v1/clearance")
            else _dump({"scene": s}),
        ),
        endpoint,
        st.text(min_size=1, max_size=40),
    )
    too_big = st.builds(
        lambda e, n: (e, _dump({"scenario": "paper-single", "options": {"x": "y" * n}})),
        endpoint,
        st.integers(1_050_000, 1_200_000),
    )
    return st.one_of(
        not_json, wrong_type, not_finite, huge, unknown, nested, paths, names, not_a_scene, too_big
    )


def _dump(value: object) -> bytes:
    return json.dumps(value).encode()


def _json_object(raw: bytes) -> bool:
    try:
        return isinstance(json.loads(raw), dict)
    except (ValueError, RecursionError):
        return False


@pytest.mark.filterwarnings("ignore::hypothesis.errors.HypothesisWarning")  # large examples
def test_a_thousand_hostile_requests_are_answered_4xx_and_leave_the_service_well(server):
    parts = urllib.parse.urlsplit(server.url)
    conn = http.client.HTTPConnection(parts.hostname, parts.port, timeout=120)
    seen: list[int] = []
    sizes: list[int] = []

    def post(path: str, raw: bytes) -> tuple[int, bytes]:
        nonlocal conn
        for _ in range(2):
            try:
                with contextlib.suppress(BrokenPipeError, ConnectionResetError):
                    # a body refused before it is all sent (413): the answer is still there
                    conn.request("POST", path, raw, {"Content-Type": "application/json"})
                response = conn.getresponse()
                body = response.read()
                if response.getheader("Connection", "").lower() == "close":
                    conn.close()
                return response.status, body
            except (ConnectionError, http.client.HTTPException):
                conn.close()
                conn = http.client.HTTPConnection(parts.hostname, parts.port, timeout=120)
        raise AssertionError("the service stopped answering")

    @settings(
        max_examples=1000,
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=list(HealthCheck),
    )
    @given(hostile())
    def hammer(request: tuple[str, bytes]) -> None:
        path, raw = request
        status, body = post(path, raw)
        assert 400 <= status < 500, (path, raw[:200], status, body[:300])
        answer = json.loads(body)
        assert isinstance(answer["error"], str) and answer["error"]
        assert "Traceback" not in answer["error"]
        seen.append(status)
        if len(seen) in (100, 1000) or len(seen) % 250 == 0:
            sizes.append(rss_kb(server.pid))

    hammer()
    assert len(seen) >= 1000
    assert set(seen) <= {404, 413, 422}
    status, body = post("/v1/plan", _dump({"scenario": "paper-single"}))
    assert status == 200 and json.loads(body)["status"] == "reached"
    growth = (sizes[-1] - sizes[0]) / 1024
    assert growth < 40, f"the service's memory grew by {growth:.0f} MB: {sizes}"
    assert not math.isnan(growth)
