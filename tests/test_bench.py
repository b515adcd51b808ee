"""`contiplan bench` and `contiplan suite`: schema, verification, determinism, Dask = local."""

from __future__ import annotations

import json

import numpy as np
import pytest

from contiplan.bench import runs as lib
from contiplan.bench.suites import SuiteSpec, generate, write_jsonl
from tests.checks import assert_path_free
from tests.test_cli import invoke

SUMMARY_KEYS = {"success_rate", "median_time_s", "p90_time_s", "median_tip_path_mm",
                "median_joint_path_rad", "min_clearance_mm", "wrong_answers", "runs"}  # fmt: skip
RUN_KEYS = {"scenario", "planner", "seed", "status", "reason", "planning_time_s", "iterations",
            "tip_error_mm", "waypoints"}  # fmt: skip


@pytest.fixture(scope="module")
def small_suite(tmp_path_factory):
    path = tmp_path_factory.mktemp("suite") / "suite.jsonl"
    write_jsonl(generate(SuiteSpec(), 6, seed=21), path)
    return path


def test_bench_json_follows_the_contract(small_suite):
    result = invoke("bench", str(small_suite), "--planners", "bas-apf,rrt-connect", "--seeds",
                    "2", "--workers", "1", "--json")  # fmt: skip
    assert result.exit_code == 0, result.output
    record = json.loads(result.stdout)
    assert set(record["planners"]) == {"bas-apf", "rrt-connect"}
    for stats in record["planners"].values():
        assert set(stats) >= SUMMARY_KEYS
        assert stats["runs"] == 12 and stats["wrong_answers"] == 0
        assert 0 <= stats["success_rate"] <= 1
    assert len(record["runs"]) == 24
    for run in record["runs"]:
        assert set(run) >= RUN_KEYS
    assert record["planners"]["rrt-connect"]["ratios_to_first"]["median_time_s"] > 0


def test_every_reached_run_is_free_and_at_the_goal(small_suite):
    scenarios = lib.load_suite(small_suite)
    runs = lib.run_tasks(lib.tasks(scenarios, ["bas-apf"], 1))
    by_name = {s.name: s for s in scenarios}
    for run in runs:
        assert run["status"] == "reached" and run["verified"] is True
        s = by_name[run["scenario"]]
        assert_path_free(s.robot, s.scene, np.array(run["waypoints"]))


def test_a_wrong_answer_is_caught(monkeypatch):
    """A planner that claims to have reached the goal with a colliding path is counted."""
    from contiplan.planning.planners import get_planner
    from contiplan.planning.problem import PlanResult, Status

    spec = get_planner("bas-apf")

    def liar(problem, options, rng):
        path = np.array([problem.start, [0.4, 0.0, 0.6, 0.0]])  # straight through the obstacle
        return PlanResult(Status.REACHED, "", path, 1, 0.0, 0.03, 1.0, "bas-apf")

    from contiplan.planning.planners import PLANNERS

    monkeypatch.setitem(PLANNERS, "bas-apf", type(spec)(spec.name, spec.summary, spec.options,
                                                        liar))  # fmt: skip
    task = lib.tasks(lib.load_suite("paper-single"), ["bas-apf"], 1, dense_check=True)[0]
    # the pipeline's own verification of the trajectory stops the lie from reaching the user
    run = lib.run_one(task)
    assert run["planner_reached"] is True and run["status"] == "failed"
    assert "could not be verified" in run["reason"] and run["wrong_answer"] is False
    # with that verification broken, the benchmark's re-checks catch it
    import contiplan.pipeline

    smooth = contiplan.pipeline.smooth_verified
    monkeypatch.setattr(contiplan.pipeline, "smooth_verified",
                        lambda *args, **kwargs: (smooth(*args, **kwargs)[0], True))  # fmt: skip
    run = lib.run_one(task)
    assert run["wrong_answer"] is True and run["verified"] is False
    assert run["dense_trajectory_clearance_mm"] < 0
    stats = lib.summarise([run], ["bas-apf"])["bas-apf"]
    assert stats["wrong_answers"] == 1 and stats["success_rate"] == 0


def test_same_seeds_same_runs_in_process_and_in_workers(small_suite):
    work = lib.tasks(lib.load_suite(small_suite), ["bas-apf", "apf-traverse"], 2)
    here = lib.without_timing(lib.run_tasks(work, workers=1))
    pool = lib.without_timing(lib.run_tasks(work, workers=2))
    assert here == pool


def test_dask_cluster_gives_the_local_results(small_suite):
    distributed = pytest.importorskip("distributed")
    work = lib.tasks(lib.load_suite(small_suite)[:3], ["bas-apf"], 2)
    local = lib.without_timing(lib.run_tasks(work, workers=1))
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:  # fmt: skip
        with distributed.Client(cluster) as client:
            remote = lib.without_timing(lib.run_tasks(work, scheduler=client))
        from_address = lib.without_timing(lib.run_tasks(work, scheduler=cluster.scheduler_address))
    assert remote == local
    assert from_address == local


def test_bench_writes_its_report(tmp_path):
    out = tmp_path / "report"
    result = invoke("bench", "paper-double", "--planners", "bas-apf", "--seeds", "3",
                    "--workers", "1", "--out", str(out))  # fmt: skip
    assert result.exit_code == 0, result.output
    assert json.loads((out / "bench.json").read_text())["planners"]["bas-apf"]["runs"] == 3
    lines = (out / "runs.csv").read_text().splitlines()
    assert lines[0].startswith("scenario,planner,seed,status") and len(lines) == 4
    assert (out / "boxplots.png").stat().st_size > 10_000
    assert (out / "boxplots.svg").read_text().lstrip().startswith("<?xml")
    assert "bas-apf" in result.output and "100.0%" in result.output


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["nosuch.jsonl"], "SUITE = 'nosuch.jsonl'"),
        (["nosuite"], "SUITE = 'nosuite'"),
        (["paper-single", "--planners", "warp"], "planner = 'warp'"),
        (["paper-single", "--seeds", "0"], "--seeds = 0"),
        (["paper-single", "--workers", "0"], "--workers = 0"),
        (["paper-single", "--scheduler", "tcp://127.0.0.1:1"], "--scheduler"),
    ],  # fmt: skip
)
def test_bad_bench_input_exits_2(args, needle):
    result = invoke("bench", *args, "--workers", "1") if "--workers" not in args else invoke(
        "bench", *args)  # fmt: skip
    assert result.exit_code == 2, result.output
    assert needle in result.output and "Traceback" not in result.output


def test_suite_command_writes_scenarios(tmp_path):
    out = tmp_path / "s.jsonl"
    result = invoke("suite", "--n", "4", "--seed", "2", "--segments", "3", "--obstacles", "2-3",
                    "--out", str(out))  # fmt: skip
    assert result.exit_code == 0, result.output
    scenarios = lib.load_suite(out)
    assert len(scenarios) == 4
    assert all(s.robot.n_segments == 3 and 2 <= len(s.scene.obstacles) <= 3 for s in scenarios)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--n", "0"], "--n = 0"),
        (["--segments", "two"], "--segments = 'two'"),
        (["--obstacles", "5-1"], "--obstacles = '5-1'"),
    ],  # fmt: skip
)
def test_bad_suite_input_exits_2_and_writes_nothing(tmp_path, args, needle):
    out = tmp_path / "s.jsonl"
    result = invoke("suite", *args, "--out", str(out))
    assert result.exit_code == 2 and needle in result.output
    assert not out.exists() and list(tmp_path.iterdir()) == []


def _converters() -> list[tuple[str, list[str]]]:
    """OMPL's log converter, as commands: Debian's ompl_benchmark_statistics (package
    ompl-demos: .ci/run unpacks it and sets OMPL_BENCHMARK_STATISTICS) and the one that
    comes with the ompl wheel, those that are here."""
    import importlib.util
    import os
    import sys

    found = []
    script = os.environ.get("OMPL_BENCHMARK_STATISTICS")
    if script and os.path.isfile(script):
        found.append(("debian", [sys.executable, script]))
    if importlib.util.find_spec("ompl") and importlib.util.find_spec(
        "ompl.ompl_benchmark_statistics"
    ):
        code = ("import sys; from ompl.ompl_benchmark_statistics import main; "
                "sys.argv[0] = 'ompl_benchmark_statistics'; sys.exit(main())")  # fmt: skip
        found.append(("ompl-wheel", [sys.executable, "-c", code]))
    return found or [("none", [])]


@pytest.mark.parametrize(
    ("source", "command"), _converters(), ids=lambda v: v if isinstance(v, str) else ""
)
def test_the_ompl_log_loads_into_planner_arenas_database(tmp_path, source, command):
    """OMPL's own converter reads the log into the SQLite database Planner Arena reads, and
    the planners' times come back as the benchmark measured them."""
    import sqlite3
    import subprocess

    if not command:
        pytest.skip("no ompl_benchmark_statistics (Debian's ompl-demos, or the ompl wheel)")
    log, db = tmp_path / "bench.log", tmp_path / "bench.db"
    result = invoke("bench", "paper-double", "--planners", "bas-apf,rrt-connect", "--seeds", "3",
                    "--workers", "1", "--json", "--ompl-log", str(log))  # fmt: skip
    assert result.exit_code == 0, result.output
    record = json.loads(result.stdout)
    done = subprocess.run([*command, str(log), "-d", str(db)],
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stderr
    rows = (
        sqlite3.connect(db)
        .execute(
            "SELECT p.name, r.time, r.solved, r.problem FROM runs r "
            "JOIN plannerConfigs p ON r.plannerid = p.id ORDER BY r.id"
        )
        .fetchall()
    )
    in_order = sorted(record["runs"], key=lambda r: r["planner"] != "bas-apf")
    expected = [(f"contiplan_{r['planner']}", r["total_time_s"], int(r["status"] == "reached"), 0)
                for r in in_order]  # fmt: skip
    assert [(n, pytest.approx(t, rel=1e-12), s, p) for n, t, s, p in rows] == expected
    (name,) = sqlite3.connect(db).execute("SELECT name FROM experiments").fetchone()
    assert name == "paper-double"
