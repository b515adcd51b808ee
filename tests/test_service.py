"""The planning service as a user runs it (``contiplan serve`` in its own process): its
answers are the command line's, bad input is 422 naming the field, files travel in the
request, and the metrics count what happened."""

from __future__ import annotations

import base64
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from contiplan.client import Client, ServiceError
from contiplan.io.records import TIMING_FIELDS
from contiplan.io.scenario_files import load_scenario, save_scenario, scenario_to_dict
from tests.service_helpers import SOURCE, start_server

ENV = {**os.environ, "PYTHONPATH": str(SOURCE)}


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("serve")
    data = tmp / "data"
    data.mkdir()
    (data / "cube.stl").write_bytes(_cube_stl())
    started = start_server(tmp, "--workers", "2", "--max-body", "2", "--data-dir", str(data))
    yield started
    assert started.stop() == 0


@pytest.fixture(scope="module")
def client(server):
    with Client(server.url) as c:
        yield c


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "contiplan", *args], capture_output=True,
                          text=True, env=ENV, timeout=600)  # fmt: skip


def without_timings(record: dict) -> dict:
    return {k: v for k, v in record.items() if k not in TIMING_FIELDS}


def test_health_ready_and_the_openapi_document(client):
    assert client.health() == {"status": "ok"}
    assert client.ready()
    status, raw = client.request("GET", "/openapi.json")
    doc = json.loads(raw)
    assert status == 200
    for path in ("/v1/plan", "/v1/fk", "/v1/ik", "/v1/clearance", "/v1/scenes", "/v1/health",
                 "/v1/ready", "/v1/metrics"):  # fmt: skip
        assert path in doc["paths"], path
    body = doc["paths"]["/v1/plan"]["post"]["requestBody"]["content"]["application/json"]
    assert body["schema"]["$ref"].endswith("/PlanBody")
    assert "ScenarioDocument" in doc["components"]["schemas"]


def test_a_plan_is_what_plan_json_prints(client, tmp_path):
    """Byte for byte the same JSON (timings aside), for a built-in and for a file."""
    from contiplan.bench.suites import builtin_suite

    path = tmp_path / "cluttered.toml"
    save_scenario(builtin_suite("cluttered-200")[7], path)
    for args, sent in ((["paper-double", "--seed", "5"], ("paper-double", 5)),
                       ([str(path), "--seed", "2"], (str(path), 2))):  # fmt: skip
        local = cli("plan", *args, "--json")
        assert local.returncode in (0, 1), local.stderr
        status, raw = client.request("POST", "/v1/plan", {
            "scenario": sent[0] if sent[0] == "paper-double" else scenario_to_dict(
                load_scenario(sent[0])), "seed": sent[1]})  # fmt: skip
        assert status == 200
        assert raw.endswith(b"\n") and raw.count(b"\n") == 1
        assert without_timings(json.loads(raw)) == without_timings(json.loads(local.stdout))


def test_plan_server_prints_what_plan_prints(server, tmp_path):
    path = tmp_path / "scene.json"
    save_scenario(load_scenario("paper-single"), path)
    for args in (["paper-single", "--seed", "3", "--json"], [str(path), "--json"],
                 ["paper-double", "--option", "max_iterations=20000"]):  # fmt: skip
        here = cli("plan", *args)
        there = cli("plan", *args, "--server", server.url)
        assert there.returncode == here.returncode, there.stderr
        if "--json" in args:
            assert without_timings(json.loads(there.stdout)) == \
                without_timings(json.loads(here.stdout))  # fmt: skip
        else:  # the printed summary: the same but for the planning time
            assert _no_times(there.stdout) == _no_times(here.stdout)


def test_plan_server_loads_no_compiled_code(server):
    """The command line only sends the request: numba and scipy stay unloaded (a call takes
    about half a second instead of the seconds of loading the kernels)."""
    code = (
        "import sys\n"
        "from contiplan.cli import main\n"
        "try:\n"
        f"    main(['plan', 'paper-single', '--json', '--server', {server.url!r}],\n"
        "         standalone_mode=False)\n"
        "finally:\n"
        "    print(sorted(m for m in ('numba', 'scipy') if m in sys.modules), file=sys.stderr)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=ENV,
                          timeout=600)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["status"] == "reached"
    assert done.stderr.strip().splitlines()[-1] == "[]"


def test_plan_server_reports_bad_input_as_the_command_line_does(server):
    here = cli("plan", "paper-single", "--option", "step0=-1")
    there = cli("plan", "paper-single", "--option", "step0=-1", "--server", server.url)
    assert here.returncode == there.returncode == 2
    assert there.stderr == here.stderr and there.stdout == ""


def test_bad_input_is_422_with_the_command_line_message(client, tmp_path):
    doc = scenario_to_dict(load_scenario("paper-single"))
    doc["robot"]["segment_lengths"] = [250.0, -5.0]
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    local = cli("plan", str(path), "--json")
    assert local.returncode == 2
    with pytest.raises(ServiceError) as raised:
        client.plan(doc)
    assert raised.value.status == 422
    assert f"contiplan: error: {raised.value.message}\n" == local.stderr
    assert raised.value.field == "robot.segment_lengths[1]"
    status, raw = client.request("POST", "/v1/plan", {"scenario": "paper-single", "seed": "3"})
    assert status == 422 and json.loads(raw)["error"].startswith("seed = '3'")


def test_fk_and_clearance_agree_with_fk_json(client):
    rows = [[0.4, 0.0, 0.6, 0.0], [0.1, 1.0, -0.3, 0.5], [0.0, 0.0, 0.0, 0.0]]
    results = client.fk(rows, "paper-single")
    clear = client.clearance(rows, "paper-single")
    for row, result, value in zip(rows, results, clear["clearance_mm"], strict=True):
        local = json.loads(cli("fk", "paper-single", "--angles", ",".join(map(str, row)),
                               "--json").stdout)  # fmt: skip
        assert result == local
        assert value == pytest.approx(local["clearance_mm"], abs=1e-9)
    assert clear["free"] == [r["free"] for r in results]
    with pytest.raises(ServiceError) as raised:
        client.fk([[0.1, 0.2, 0.3]], "paper-single")
    assert raised.value.status == 422 and raised.value.field == "angles[0]"


def test_ik_finds_a_free_configuration_at_the_goal(client):
    found = client.ik("paper-single", seed=1)
    assert found["status"] == "reached"
    assert found["tip_error_mm"] <= 0.05 and found["clearance_mm"] > 0


def test_a_scene_is_uploaded_once_and_planned_by_its_id(client):
    doc = scenario_to_dict(load_scenario("paper-single"))
    doc["obstacles"].append({"shape": "mesh", "file": "cube.stl", "position": [-150.0, 0, 300]})
    body = {"scenario": doc, "files": {"cube.stl": base64.b64encode(_cube_stl()).decode()}}
    status, raw = client.request("POST", "/v1/scenes", body)
    assert status == 201
    scene = json.loads(raw)["scene"]
    assert client.request("POST", "/v1/scenes", body)[1] == raw  # same content, same id
    plan = client.plan(scene=scene, seed=1, start={"angles": [0.1, 0.0, 0.0, 0.0]})
    assert plan["status"] == "reached"
    assert plan["waypoints"][0] == [0.1, 0.0, 0.0, 0.0]
    assert plan["scenario"]["obstacles"][-1]["file"] == "cube.stl"
    status, raw = client.request("POST", "/v1/plan", {"scene": "0" * 32})
    assert status == 404


def test_no_file_a_request_names_is_opened(client):
    """Only files sent with the request, or inside --data-dir."""
    doc = scenario_to_dict(load_scenario("paper-single"))
    for name in ("/etc/passwd", "../../../etc/passwd", "vessel.stl", "data/../../x.stl"):
        doc["obstacles"] = [{"shape": "mesh", "file": name}]
        status, raw = client.request("POST", "/v1/plan", {"scenario": doc})
        assert status == 422, name
        assert json.loads(raw)["field"] == "obstacles[0].file"
    doc["obstacles"] = [{"shape": "mesh", "file": "cube.stl", "position": [-150.0, 0, 300]}]
    assert client.plan(doc)["status"] == "reached"  # inside --data-dir
    status, raw = client.request("POST", "/v1/plan", {"scenario": doc, "files": {
        "../x.stl": base64.b64encode(b"solid").decode()}})  # fmt: skip
    assert status == 422 and "plain file name" in json.loads(raw)["error"]


def test_a_scenario_sent_again_is_parsed_once_and_told_apart_from_its_variants(tmp_path):
    """The parsed scenarios a process keeps serve only documents equal to theirs."""
    from contiplan.errors import InputError
    from contiplan.service import jobs

    doc = scenario_to_dict(load_scenario("paper-single"))
    first = jobs.parsed(doc)
    assert jobs.parsed(json.loads(json.dumps(doc))) is first
    assert jobs.parsed(dict(reversed(list(doc.items())))) is first  # key order
    moved = json.loads(json.dumps(doc))
    moved["start"]["angles"][0] += 0.01
    assert jobs.parsed(moved).start[0] == pytest.approx(first.start[0] + 0.01)
    for bad in (float("nan"), 1e9, None, True, "0.1"):
        broken = json.loads(json.dumps(doc))
        broken["start"]["angles"][0] = bad
        with pytest.raises(InputError, match=r"start"):
            jobs.parsed(broken)
    assert jobs.parsed(doc) is first
    (tmp_path / "cube.stl").write_bytes(_cube_stl())
    named = json.loads(json.dumps(doc))
    named["obstacles"] = [{"shape": "mesh", "file": str(tmp_path / "cube.stl"),
                           "position": [-150.0, 0, 300]}]  # fmt: skip
    assert jobs.parsed(named) is not jobs.parsed(named)  # a file may change: read again


def test_a_body_over_the_limit_is_413(client, server):
    big = json.dumps({"scenario": "paper-single", "options": {"x": "y" * 2_100_000}}).encode()
    status, _ = client.request("POST", "/v1/plan", json.loads(big))
    assert status == 413
    import http.client
    import urllib.parse

    parts = urllib.parse.urlsplit(server.url)
    conn = http.client.HTTPConnection(parts.hostname, parts.port, timeout=60)
    conn.putrequest("POST", "/v1/plan")  # chunked: no Content-Length to refuse up front
    conn.putheader("Transfer-Encoding", "chunked")
    conn.endheaders()
    try:
        for start in range(0, len(big), 65536):
            piece = big[start : start + 65536]
            conn.send(f"{len(piece):x}\r\n".encode() + piece + b"\r\n")
        conn.send(b"0\r\n\r\n")
    except (BrokenPipeError, ConnectionResetError):
        pass
    assert conn.getresponse().status == 413
    assert client.health() == {"status": "ok"}


def test_the_metrics_count_requests_latency_errors_and_the_queue(client):
    client.plan("paper-single", seed=9)
    client.request("POST", "/v1/plan", {"scenario": "paper-single", "bogus": 1})
    text = client.metrics()
    assert 'contiplan_requests_total{endpoint="/v1/plan",method="POST",status="200"}' in text
    assert 'contiplan_errors_total{endpoint="/v1/plan",method="POST",status="422"}' in text
    assert 'contiplan_request_duration_seconds_bucket{endpoint="/v1/plan",le="0.1"}' in text
    assert "contiplan_queue_length 0.0" in text
    assert 'contiplan_workers{state="warm"} 2.0' in text


def test_the_online_loop_reaches_the_goal_of_a_dynamic_scenario(client):
    """The controller on the other side of a WebSocket: goal reached, no collision on a
    dense re-check against where the obstacles truly were."""
    from contiplan.bench.dynamic_suites import load_dynamic_suite
    from contiplan.planning.dense_check import timed_clearance
    from tests.service_helpers import run_online

    scenario = load_dynamic_suite("dynamic-100")[3]
    times, angles, commands = run_online(client, scenario)
    assert commands[-1]["at_goal"]
    assert timed_clearance(scenario.robot, scenario.scene, times, angles) > 0
    assert not any(c["stale"] for c in commands)


def test_the_online_loop_stops_safely_on_stale_observations(client):
    from contiplan.bench.dynamic_suites import load_dynamic_suite

    scenario = load_dynamic_suite("dynamic-100")[3]
    moving = [i for i, o in enumerate(scenario.scene.obstacles) if o.moving]
    with client.dynamic(scenario, rate=50.0, stale_after=0.1) as session:
        seen = [{"t": 0.0, "id": i, "center": list(scenario.scene.obstacles[i].center)}
                for i in moving]  # fmt: skip
        first = session.tick(0.0, scenario.start, seen)
        assert not first["stale"]
        late = session.tick(0.5, scenario.start)  # nothing observed for 0.5 s
        assert late["stale"] and late["action"] == "hold"
        assert "safe stop" in late["reason"]
        assert np.allclose(late["path"]["angles"], [scenario.start] * 2)
        with pytest.raises(ServiceError) as raised:  # a bad tick is answered 422 ...
            session.tick(0.6, [0.0])
        assert raised.value.field == "angles"
        again = session.tick(0.7, scenario.start, [{**o, "t": 0.7} for o in seen])
        assert again["type"] == "command" and not again["stale"]  # ... and the session goes on


def _no_times(text: str) -> str:
    return "\n".join(line for line in text.splitlines() if "planning time" not in line)


def _cube_stl() -> bytes:
    import io

    import trimesh

    out = io.BytesIO()
    trimesh.creation.box((40.0, 40.0, 40.0)).export(out, file_type="stl")
    return out.getvalue()
