"""The bad-input matrix (issue 7): every command, malformed files and values.

Each case exits with status 2, prints one line on stderr naming the field or flag and the
value, prints no traceback and leaves no output file behind.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from contiplan.io.scenario_files import load_scenario, scenario_to_dict
from contiplan.io.toml_writer import to_toml

GOOD = scenario_to_dict(load_scenario("paper-single"))


def scenario_file(tmp: Path, name: str, mutate=None, suffix: str = ".toml", text=None) -> str:
    path = tmp / f"{name}{suffix}"
    if text is not None:
        path.write_text(text)
        return str(path)
    doc = json.loads(json.dumps(GOOD))
    if mutate:
        mutate(doc)
    path.write_text(to_toml(doc) if suffix == ".toml" else json.dumps(doc))
    return str(path)


def _set(table: str, key: str, value):
    def mutate(doc):
        doc[table][key] = value

    return mutate


def _drop(table: str, key: str):
    def mutate(doc):
        del doc[table][key]

    return mutate


# (case, argv builder taking the temp folder, text that must appear in the message)
CASES = [
    ("plan: negative length (TOML)",
     lambda t: ["plan", scenario_file(t, "a", _set("robot", "segment_lengths", [250, -5]))],
     "robot.segment_lengths[1] = -5"),
    ("plan: negative length (JSON)",
     lambda t: ["plan", scenario_file(t, "a", _set("robot", "segment_lengths", [250, -5]),
                                      ".json")], "robot.segment_lengths[1] = -5"),
    ("plan: missing body radius", lambda t: ["plan", scenario_file(t, "b", _drop("robot",
                                                                                "body_radius"))],
     "body_radius"),
    ("plan: k = 0", lambda t: ["plan", scenario_file(t, "c", _set("robot", "disks_per_segment",
                                                                   0))], "disks_per_segment"),
    ("plan: unknown model", lambda t: ["plan", scenario_file(t, "d", _set("robot", "model",
                                                                           "bendy"))], "bendy"),
    ("plan: chain without l", lambda t: ["plan", scenario_file(t, "e", _set("robot", "model",
                                                                             "disk-chain"))],
     "disk_half_spacing"),
    ("plan: start too short", lambda t: ["plan", scenario_file(t, "f", _set("start", "angles",
                                                                             [0, 0]))],
     "start.angles"),
    ("plan: NaN goal (JSON)", lambda t: ["plan", scenario_file(
        t, "g", text='{"name": "x", "robot": {"segment_lengths": [250], "disks_per_segment": 5,'
        ' "body_radius": 30, "cable_radius": 20}, "start": {"angles": [0, 0]},'
        ' "goal": {"position": [NaN, 0, 400]}}', suffix=".json")], "goal.position[0]"),
    ("plan: inf radius (TOML)", lambda t: ["plan", scenario_file(
        t, "h", text=to_toml(GOOD).replace("radius = 20.0", "radius = inf"))], "radius"),
    ("plan: zero tolerance", lambda t: ["plan", scenario_file(t, "i", _set("goal", "tolerance",
                                                                            0.0))],
     "goal.tolerance"),
    ("plan: min above max", lambda t: ["plan", scenario_file(t, "j", _set(
        "robot", "angle_min", [4, -3, -3, -3]))], "robot.angle_min[0]"),
    ("plan: empty file", lambda t: ["plan", scenario_file(t, "k", text="")], "k.toml"),
    ("plan: bad TOML syntax", lambda t: ["plan", scenario_file(t, "l", text="name = \n[robot")],
     "l.toml"),
    ("plan: bad JSON syntax", lambda t: ["plan", scenario_file(t, "m", text="{", suffix=".json")],
     "m.json"),
    ("plan: unknown suffix", lambda t: ["plan", scenario_file(t, "n", text="x", suffix=".yaml")],
     "n.yaml"),
    ("plan: unknown built-in", lambda t: ["plan", "paper-triple"], "paper-triple"),
    ("plan: unknown planner", lambda t: ["plan", "paper-single", "--planner", "astar"], "astar"),
    ("plan: bad option value", lambda t: ["plan", "paper-single", "--option", "step0=-1"],
     "planner.step0 = -1"),
    ("plan: unknown option", lambda t: ["plan", "paper-single", "--option", "warp=9"],
     "planner.warp"),
    ("plan: option without =", lambda t: ["plan", "paper-single", "--option", "warp"],
     "--option = 'warp'"),
    ("plan: negative time limit", lambda t: ["plan", "paper-single", "--time-limit", "-2"],
     "--time-limit = -2"),
    ("plan: seed not a number", lambda t: ["plan", "paper-single", "--seed", "abc"], "--seed"),
    ("plan: planner table typo", lambda t: ["plan", scenario_file(
        t, "o", _set("planner", "stepsize", 1.0))], "planner.stepsize"),
    ("fk: too few angles", lambda t: ["fk", "paper-single", "--angles", "0.1,0.2"], "--angles"),
    ("fk: not numbers", lambda t: ["fk", "paper-single", "--angles", "a,b,c,d"], "--angles"),
    ("fk: NaN angle", lambda t: ["fk", "paper-single", "--angles", "nan,0,0,0"], "--angles"),
    ("fk: missing --angles", lambda t: ["fk", "paper-single"], "--angles"),
    ("track: no tracking table", lambda t: ["track", scenario_file(
        t, "p", lambda d: d.pop("tracking"))], "tracking"),
    ("track: negative bound", lambda t: ["track", "paper-single", "--bound", "-1"],
     "--bound = -1"),
    ("track: zero direction", lambda t: ["track", scenario_file(
        t, "q", _set("tracking", "direction", [0, 0, 0]))], "tracking.direction"),
    ("bench: missing suite file", lambda t: ["bench", str(t / "none.jsonl")], "none.jsonl"),
    ("bench: bad planner list", lambda t: ["bench", "paper-single", "--planners", ","],
     "--planners"),
    ("bench: zero seeds", lambda t: ["bench", "paper-single", "--seeds", "0"], "--seeds = 0"),
    ("bench: bad JSON line", lambda t: ["bench", scenario_file(t, "r", text="{\n",
                                                               suffix=".jsonl")], "r.jsonl"),
    ("suite: zero count", lambda t: ["suite", "--n", "0", "--out", str(t / "s.jsonl")],
     "--n = 0"),
    ("suite: bad segments", lambda t: ["suite", "--segments", "x", "--out", str(t / "s.jsonl")],
     "--segments = 'x'"),
    ("show: unknown built-in", lambda t: ["show", "nowhere"], "nowhere"),
    ("export: negative rate", lambda t: ["export", plan_file(t), "--rate", "-5"], "--rate = -5"),
    ("export: unknown format", lambda t: ["export", plan_file(t), "--rate", "100", "--format",
                                          "xml"], "--format"),
    ("export: zero speed limit", lambda t: ["export", plan_file(t), "--rate", "100",
                                            "--max-cable-speed", "0"], "--max-cable-speed = 0"),
    ("export: missing plan", lambda t: ["export", str(t / "none.json"), "--rate", "100"],
     "none.json"),
    ("export: plan not JSON", lambda t: ["export", scenario_file(t, "s", text="{",
                                                                 suffix=".json"), "--rate",
                                         "100"], "s.json"),
    ("export: not a plan", lambda t: ["export", scenario_file(t, "u", text='{"a": 1}',
                                                              suffix=".json"), "--rate", "100"],
     "u.json"),
    ("stream: missing device", lambda t: ["stream", plan_file(t), "--port",
                                          str(t / "ttyNONE")], "--port"),
    ("stream: negative baud", lambda t: ["stream", plan_file(t), "--dry-run", "--baud", "-1"],
     "--baud = -1"),
    ("stream: zero rate", lambda t: ["stream", plan_file(t), "--dry-run", "--rate", "0"],
     "--rate = 0"),
    ("stream: unknown template field", lambda t: ["stream", plan_file(t), "--dry-run",
                                                  "--format", "{bogus}"], "--format = '{bogus}'"),
    ("stream: negative timeout", lambda t: ["stream", plan_file(t), "--dry-run", "--timeout",
                                            "-1"], "--timeout = -1"),
    ("controller-sim: missing device", lambda t: ["controller-sim", "--port",
                                                  str(t / "ttyNONE")], "--port"),
]  # fmt: skip

_PLAN: dict[str, str] = {}


def plan_file(tmp: Path) -> str:
    """A real plan.json (made once per session), copied into the case's folder."""
    if "text" not in _PLAN:
        done = subprocess.run([sys.executable, "-m", "contiplan", "plan", "paper-single",
                               "--json"], capture_output=True, text=True, timeout=120)  # fmt: skip
        _PLAN["text"] = done.stdout
    path = tmp / "plan.json"
    path.write_text(_PLAN["text"])
    return str(path)


@pytest.mark.parametrize(("case", "argv", "needle"), CASES, ids=[c[0] for c in CASES])
def test_bad_input_exits_2_with_one_line_and_no_output(tmp_path, case, argv, needle):
    args = argv(tmp_path)
    before = set(tmp_path.iterdir())
    done = subprocess.run([sys.executable, "-m", "contiplan", *args], capture_output=True,
                          text=True, timeout=120, cwd=tmp_path)  # fmt: skip
    assert done.returncode == 2, (done.returncode, done.stderr)
    assert "Traceback" not in done.stderr
    assert done.stdout == ""
    message = [line for line in done.stderr.splitlines() if line.strip()]
    assert needle in done.stderr, done.stderr
    assert len(message) == 1 or message[0].startswith("Usage:"), done.stderr
    assert set(tmp_path.iterdir()) == before  # nothing written


def test_matrix_covers_at_least_30_inputs_across_commands(tmp_path):
    assert len(CASES) >= 30
    commands = {argv(tmp_path)[0] for _, argv, _ in CASES}
    assert {"plan", "fk", "track", "bench", "suite", "show", "export", "stream",
            "controller-sim"} <= commands  # fmt: skip


def test_ctrl_c_exits_130_and_leaves_no_partial_output(tmp_path):
    out = tmp_path / "report"
    process = subprocess.Popen(
        [sys.executable, "-m", "contiplan", "bench", "random-200", "--planners",
         "bas-apf,rrt-connect", "--seeds", "5", "--workers", "1", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    time.sleep(4.0)
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    assert not out.exists()
    assert [p for p in os.listdir(tmp_path) if p.startswith(".")] == []
