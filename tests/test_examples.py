"""The examples/ scripts run as a user runs them (CI runs them here), and do what they say."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def run(script: str, *args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(EXAMPLES / script), *args], cwd=cwd,
                          capture_output=True, text=True, timeout=600)  # fmt: skip


def test_plan_and_plot_a_custom_robot(tmp_path):
    done = run("plan_custom_robot.py", str(tmp_path / "report"), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "three-segment-demo: reached" in done.stdout
    record = json.loads((tmp_path / "report" / "plan.json").read_text())
    assert record["status"] == "reached" and record["margin_mm"] == 2.0
    assert record["min_clearance_mm"] > 2.0
    assert (tmp_path / "report" / "index.html").is_file()


def test_benchmark_two_planners(tmp_path):
    done = run("benchmark_two_planners.py", "4", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0].startswith("bas-apf ") and lines[1].startswith("rrt-connect ")
    assert all("wrong answers 0" in line for line in lines)


@pytest.mark.skipif(sys.platform == "win32", reason="pseudo-terminals")
def test_export_and_stream_to_the_simulated_controller(tmp_path):
    done = run("export_and_stream.py", str(tmp_path / "out"), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "stream: completed" in done.stdout and "controller: completed" in done.stdout
    csv = (tmp_path / "out" / "commands.csv").read_text().splitlines()
    assert csv[0].startswith("# contiplan-cable-commands") and csv[1].startswith("t_s,")
