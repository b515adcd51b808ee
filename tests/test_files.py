"""No data lost (issue 16): every command that writes refuses to replace what contiplan did
not write, unless told (--force), and writes atomically."""

from __future__ import annotations

import json

import pytest

from contiplan.io import outputs as files
from tests.test_cli import invoke

PRECIOUS = "my thesis, not a contiplan output\n"


@pytest.fixture
def users_folder(tmp_path):
    folder = tmp_path / "results"
    folder.mkdir()
    (folder / "thesis.tex").write_text(PRECIOUS)
    return folder


@pytest.fixture
def users_file(tmp_path):
    path = tmp_path / "notes.txt"
    path.write_text(PRECIOUS)
    return path


FOLDER_COMMANDS = {
    "bench": ["bench", "paper-single", "--planners", "bas-apf", "--workers", "1"],
    "plan": ["plan", "paper-single", "--json"],
    "demo": ["demo", "--frames", "2"],
    "bench-kernels": ["bench-kernels", "--scaling"],
    "plot": ["plot", "{plan}"],
    "simulate": ["simulate", "{plan}", "--json"],
    "dynamic": ["dynamic", "paper-single", "--duration", "1"],
    "dynamic --suite": ["dynamic", "dynamic-100", "--suite", "--limit", "1"],
}
FILE_COMMANDS = {
    "suite": (["suite", "--n", "1"], "--out"),
    "export": (["export", "{plan}"], "--out"),
    "bench --ompl-log": (
        ["bench", "paper-single", "--planners", "bas-apf", "--workers", "1"],
        "--ompl-log",
    ),  # fmt: skip
}


def _args(args: list[str], plan_path) -> list[str]:
    return [a.replace("{plan}", str(plan_path)) for a in args]


@pytest.mark.parametrize("command", sorted(FOLDER_COMMANDS))
def test_a_folder_of_the_users_is_never_replaced(command, users_folder, plan_path):
    if command == "simulate":
        pytest.importorskip("mujoco")
    result = invoke(*_args(FOLDER_COMMANDS[command], plan_path), "--out", str(users_folder))
    assert result.exit_code == 2, result.output
    assert "--out" in result.stderr and "--force" in result.stderr
    assert [p.name for p in users_folder.iterdir()] == ["thesis.tex"]
    assert (users_folder / "thesis.tex").read_text() == PRECIOUS


@pytest.mark.parametrize("command", sorted(FILE_COMMANDS))
def test_a_file_of_the_users_is_never_overwritten(command, users_file, plan_path):
    args, flag = FILE_COMMANDS[command]
    result = invoke(*_args(args, plan_path), flag, str(users_file))
    assert result.exit_code == 2, result.output
    assert flag in result.stderr and "--force" in result.stderr
    assert users_file.read_text() == PRECIOUS


def test_the_reported_case_bench_out_keeps_the_users_file(users_folder):
    """Issue 16's report: `bench ... --out results/` used to delete results/'s files."""
    args = ["bench", "paper-single", "--planners", "bas-apf", "--workers", "1"]
    assert invoke(*args, "--out", str(users_folder)).exit_code == 2
    assert (users_folder / "thesis.tex").read_text() == PRECIOUS
    forced = invoke(*args, "--out", str(users_folder), "--force")
    assert forced.exit_code == 0, forced.output
    assert not (users_folder / "thesis.tex").exists()  # told to, it replaced it
    manifest = json.loads((users_folder / files.MANIFEST).read_text())
    assert manifest["generator"] == "contiplan" and manifest["kind"] == "bench"
    assert {"bench.json", "runs.csv", "boxplots.png"} <= set(manifest["files"])
    again = invoke(*args, "--out", str(users_folder))  # its own output: replaced freely
    assert again.exit_code == 0, again.output


@pytest.mark.parametrize("command", ["suite", "export"])
def test_force_overwrites_and_a_second_run_replaces_its_own_file(command, users_file,
                                                                 plan_path):  # fmt: skip
    args, flag = FILE_COMMANDS[command]
    forced = invoke(*_args(args, plan_path), flag, str(users_file), "--force")
    assert forced.exit_code == 0, forced.output
    assert users_file.read_text().startswith("# contiplan")
    again = invoke(*_args(args, plan_path), flag, str(users_file))
    assert again.exit_code == 0, again.output


def test_every_output_is_readable_and_no_temporary_is_left(tmp_path, plan_path):
    target = tmp_path / "cmd.csv"
    assert invoke("export", str(plan_path), "--out", str(target)).exit_code == 0
    assert target.stat().st_mode & 0o044 == 0o044  # readable by group and others
    assert [p.name for p in tmp_path.iterdir()] == ["cmd.csv"]


def test_a_file_target_that_is_a_folder_or_has_no_folder_is_bad_input(tmp_path, plan_path):
    for target, why in ((tmp_path, "is a folder"), (tmp_path / "no" / "x.csv", "does not exist")):
        result = invoke("export", str(plan_path), "--out", str(target))
        assert result.exit_code == 2 and why in result.stderr
