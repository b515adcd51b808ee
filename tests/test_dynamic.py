"""Closed loop among moving obstacles (SPEC §12): the replanner, safe stops, observations from
outside, the command, and the dynamic-100 suite. Every executed motion is re-checked by
``contiplan.planning.dense_check.timed_clearance`` (numpy, dense in time, obstacles where they truly
were)."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from contiplan.bench.dynamic_suites import static_plan
from contiplan.dynamic.closed_loop import run_dynamic
from contiplan.dynamic.replanner import Action, Replanner, ReplannerOptions
from contiplan.io.scenario_files import load_scenario, scenario_from_dict, scenario_to_dict
from contiplan.planning.dense_check import timed_clearance
from contiplan.scene.obstacle_motion import Waypoints
from contiplan.scene.obstacles import Scene
from tests.checks import assert_same_data


def _scenario(obstacles: list[dict], name: str = "moving") -> dict:
    data = scenario_to_dict(load_scenario("paper-single"))
    data.pop("tracking", None)
    data["name"] = name
    data["obstacles"] = obstacles
    return data


def _sweeper(until: float, speed_period: float = 0.5) -> dict:
    """A sphere sweeping back and forth across the free plan's path, through the tip's
    place halfway along it, faster than the robot's tip can move, until ``until``; then it
    leaves upwards."""
    rows, t, y = [], 0.0, -300.0
    while t < until:
        rows.append([t, 104.0, y, 486.0])
        t, y = t + speed_period, -y
    rows.append([t + 1.0, 104.0, y, 1500.0])
    return {"center": rows[0][1:], "radius": 15.0, "motion": {"waypoints": rows}}


def _executed_clearance(scenario, result) -> float:
    return timed_clearance(scenario.robot, scenario.scene, result.times, result.angles,
                           joint_step=0.001, travel=0.1)  # fmt: skip


def test_an_obstacle_faster_than_the_robot_cutting_its_path_makes_it_wait_not_collide():
    scenario = scenario_from_dict(_scenario([_sweeper(4.0)]))
    # run blind, the free plan would be hit
    free = static_plan(scenario_from_dict(_scenario([])), 0.5)
    assert timed_clearance(scenario.robot, scenario.scene, free.times, free.angles) < 0
    assert scenario.scene.max_speed > 1000.0  # mm/s; the tip moves at most ~260 mm/s

    result = run_dynamic(scenario)
    assert result.status == "reached", result.reason
    # it paused or stepped back for the sphere at least once (a safe stop, then resumed)
    assert sum(result.actions.get(a, 0) for a in ("wait", "hold", "retreat")) > 0
    assert result.time_to_goal_s > free.end
    assert result.min_clearance_mm > 0
    assert _executed_clearance(scenario, result) > 0
    tip = result.tips[-1]
    assert np.linalg.norm(tip - scenario.goal.position) <= scenario.goal.tolerance


def test_a_goal_occupied_for_good_ends_in_a_safe_stop_with_a_reason():
    goal = list(load_scenario("paper-single").goal.position)
    sitter = {"center": [goal[0], 300.0, goal[2]], "radius": 15.0,
              "motion": {"waypoints": [[0.0, goal[0], 300.0, goal[2]], [1.0, *goal]]}}  # fmt: skip
    scenario = scenario_from_dict(_scenario([sitter]))
    result = run_dynamic(scenario, duration=6.0)
    assert result.status == "stopped"
    assert "not reached within 6 s" in result.reason
    assert result.time_to_goal_s is None
    assert _executed_clearance(scenario, result) > 0


def test_stale_observations_end_in_a_safe_stop(tmp_path):
    scenario = scenario_from_dict(_scenario([_sweeper(20.0)]))
    obstacle = scenario.scene.obstacles[0]
    lines = [json.dumps({"t": t, "id": 0, "center": list(obstacle.center_at(t))})
             for t in np.arange(0.0, 1.0, 0.01)]  # fmt: skip
    recording = tmp_path / "seen.jsonl"
    recording.write_text("\n".join(lines) + "\n")
    from contiplan.dynamic.feeds import open_feed

    with open_feed(str(recording), 1) as feed:
        result = run_dynamic(scenario, feed=feed, stale_after=0.25)
    assert result.status == "stopped"
    assert "obstacle 0" in result.reason and "old" in result.reason
    assert 1.2 <= result.times[-1] <= 1.3  # stopped as the last observation aged past 0.25 s
    assert result.clearance_against == "observations"
    assert result.min_clearance_mm > 0


def test_the_replanner_keeps_a_certified_motion_and_repairs_one_that_is_not():
    scenario = scenario_from_dict(_scenario([_sweeper(4.0)]))
    replanner = Replanner.from_scenario(scenario, ReplannerOptions())
    q = np.asarray(scenario.start, dtype=float)
    obstacle = scenario.scene.obstacles[0]
    far = (np.array([[104.0, 0.0, 2000.0]]), np.zeros(1), np.zeros((1, 3)))
    first = replanner.update(0.0, q, far)
    assert first.action is Action.REPLAN and first.safe_until == pytest.approx(2.0)
    assert replanner.update(0.01, first.path.at(0.01), far).action is Action.KEEP
    # the sphere now sweeps across the path: the motion is no longer kept as it is
    near = (np.array([obstacle.center_at(0.5)]), np.array([0.5]), np.array([[0, -1200.0, 0]]))
    repaired = replanner.update(0.5, first.path.at(0.5), near)
    assert repaired.action is not Action.KEEP and repaired.changed


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def compiled_loop():
    """The closed loop's compiled code, compiled (or loaded) here and cached on disk: a live
    run in a subprocess then starts at once, whatever ran before it, instead of compiling
    while its observations arrive."""
    run_dynamic(scenario_from_dict(_scenario([_sweeper(2.0)], "warm-up")), duration=0.5)


def test_observations_over_udp_drive_a_live_run_end_to_end(tmp_path, compiled_loop):
    """`contiplan dynamic --observations udp://127.0.0.1:PORT`: a tracker thread sends the
    sphere's positions at 100 Hz on the loopback, with junk among them; the run follows,
    counts and drops the junk, and arrives without touching the sphere."""
    scenario = scenario_from_dict(_scenario([_sweeper(2.0)], "udp"))
    path = tmp_path / "udp.json"
    path.write_text(json.dumps(scenario_to_dict(scenario)))
    port = _free_port()
    process = subprocess.Popen(
        [sys.executable, "-m", "contiplan", "dynamic", str(path), "--json", "--duration", "15",
         "--observations", f"udp://127.0.0.1:{port}"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    stop = threading.Event()
    junk = [b"not json", b'{"t": 1, "id": 7, "center": [0, 0, 0]}', b"x" * 5000,
            b'{"t": NaN, "id": 0, "center": [0, 0, 0]}']  # fmt: skip

    def send() -> None:
        obstacle = scenario.scene.obstacles[0]
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as out:
            started, tick = time.monotonic(), 0
            while not stop.is_set() and process.poll() is None:
                t = time.monotonic() - started
                message = {"t": t, "id": 0, "center": list(obstacle.center_at(t))}
                out.sendto(json.dumps(message).encode(), ("127.0.0.1", port))
                if tick % 50 == 0:
                    out.sendto(junk[(tick // 50) % len(junk)], ("127.0.0.1", port))
                tick += 1
                time.sleep(0.01)

    sender = threading.Thread(target=send, daemon=True)
    sender.start()
    try:
        out, err = process.communicate(timeout=60)
    finally:
        stop.set()
        sender.join(5)
    assert process.returncode == 0, err
    record = json.loads(out)
    assert record["status"] == "reached"
    assert record["clearance_against"] == "observations"
    assert record["min_clearance_mm"] > 0
    observed = record["observations"]
    assert observed["received"] > 100
    assert sum(observed["dropped"].values()) >= 2
    # the run's clock is the sender's (it starts at the first observation's t): the executed
    # motion, re-checked against where the sphere truly was then, is free
    times = np.asarray(record["executed"]["t"])
    angles = np.asarray(record["executed"]["angles"])
    assert np.all(np.diff(times) >= 0) and times[0] > 0
    assert timed_clearance(scenario.robot, scenario.scene, times, angles) > 0


def test_the_command_prints_the_spec_object_and_exits_by_status(tmp_path):
    scenario = scenario_from_dict(_scenario([_sweeper(1.0)]))
    path = tmp_path / "s.json"
    path.write_text(json.dumps(scenario_to_dict(scenario)))
    done = subprocess.run([sys.executable, "-m", "contiplan", "dynamic", str(path), "--json",
                           "--rate", "50"], capture_output=True, text=True)  # fmt: skip
    assert done.returncode == 0, done.stderr
    record = json.loads(done.stdout)
    for key in ("status", "reason", "time_to_goal_s", "executed", "min_clearance_mm",
                "cycle_time_s", "replans"):  # fmt: skip
        assert key in record
    assert set(record["cycle_time_s"]) >= {"p50", "p99", "max"}
    t = np.asarray(record["executed"]["t"])
    assert len(record["executed"]["angles"]) == len(t) == len(record["executed"]["tip"])
    assert np.all(np.diff(np.floor(t * 50 + 1e-6)) <= 1)  # at least one sample per tick
    assert t[0] == 0.0 and record["status"] == "reached"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--rate", "0"], "--rate"),
        (["--duration", "-1"], "--duration"),
        (["--joint-speed", "nan"], "--joint-speed"),
        (["--strategy", "fastest"], "--strategy"),
        (["--observations", "tcp://127.0.0.1:5"], "--observations"),
        (["--observations", "udp://127.0.0.1:99999"], "--observations"),
        (["--observations", "/no/such/file.jsonl"], "--observations"),
    ],
)
def test_bad_input_exits_2_naming_the_flag(args, message):
    done = subprocess.run([sys.executable, "-m", "contiplan", "dynamic", "paper-single", *args],
                          capture_output=True, text=True)  # fmt: skip
    assert done.returncode == 2
    assert done.stdout == ""
    assert message in done.stderr and "Traceback" not in done.stderr


def test_a_stopped_run_exits_1_with_its_json(tmp_path):
    goal = list(load_scenario("paper-single").goal.position)
    sitter = {"center": goal, "radius": 15.0}
    data = _scenario([sitter, _sweeper(1.0)])
    path = tmp_path / "s.json"
    path.write_text(json.dumps(data))
    done = subprocess.run([sys.executable, "-m", "contiplan", "dynamic", str(path), "--json",
                           "--duration", "2"], capture_output=True, text=True)  # fmt: skip
    assert done.returncode == 1
    assert json.loads(done.stdout)["status"] == "stopped"


def test_the_shipped_dynamic_suite_is_its_definition_and_solvable():
    from contiplan.bench.dynamic_suites import (
        DYNAMIC_SUITES,
        certified_delay,
        draw_dynamic,
        load_dynamic_suite,
    )

    shipped = load_dynamic_suite("dynamic-100")
    spec, count, _ = DYNAMIC_SUITES["dynamic-100"]
    assert len(shipped) == count
    # The moving spheres are placed where the static plan passes, which compiled code and
    # numpy compute with last bits that vary by CPU: the same draw within 10 nm.
    for made, kept in zip(draw_dynamic("dynamic-100", 2), shipped[:2], strict=True):
        assert_same_data(scenario_to_dict(made), scenario_to_dict(kept), atol=1e-5,
                         where=made.name)  # fmt: skip
    for s in shipped:
        moving = [o for o in s.scene.obstacles if o.moving]
        assert 1 <= len(moving) <= 8
        assert s.scene.max_speed <= 100.0 + 1e-9
    for s in shipped[:10]:
        assert certified_delay(s, spec) is not None  # some wait makes the static plan safe


def test_a_slice_of_dynamic_100_is_reached_without_a_collision():
    from contiplan.bench.dynamic_suites import load_dynamic_suite

    reached = 0
    for scenario in load_dynamic_suite("dynamic-100")[:8]:
        result = run_dynamic(scenario)
        assert result.status != "collided", (scenario.name, result.reason)
        assert _executed_clearance(scenario, result) > 0, scenario.name
        reached += result.reached
    assert reached >= 7


def test_obstacles_standing_still_are_the_same_problem_as_before():
    """Without moving obstacles the loop runs the static plan's kind of motion: reached,
    clear of the standing spheres."""
    scenario = load_scenario("paper-double")
    result = run_dynamic(scenario)
    assert result.reached
    assert timed_clearance(scenario.robot, Scene(scenario.scene.obstacles), result.times,
                           result.angles) > 0  # fmt: skip


def test_waypoint_motion_rejects_rows_out_of_order_on_the_command_line(tmp_path):
    data = _scenario([{"center": [0, 0, 900.0], "radius": 5.0,
                       "motion": {"waypoints": [[0.0, 0, 0, 900], [0.0, 1, 1, 900]]}}])  # fmt: skip
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    done = subprocess.run([sys.executable, "-m", "contiplan", "dynamic", str(path)],
                          capture_output=True, text=True)  # fmt: skip
    assert done.returncode == 2
    assert "obstacles[0].motion.waypoints[1][0]" in done.stderr
    assert isinstance(Waypoints([[0.0, 0, 0, 900]]), Waypoints)
