"""Report folders: `contiplan demo`, `contiplan plan --out`, `contiplan plot`, end to end.

The demo runs once, through the command line's real code path, with a small animation
(``--frames``); its files are then checked for what they hold: the plan JSON against the
planner, the CSV against SPEC units and the records, the PNGs for their size and ink, the
GIF for its frames, and the page for the plotly frames of every animated sample.
"""

from __future__ import annotations

import base64
import csv
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image

from contiplan import load_scenario, tip
from contiplan.cli import main
from contiplan.cli.demo import write_demo
from contiplan.io.outputs import MANIFEST
from contiplan.io.records import TIMING_FIELDS, plan_record, record_json, trajectory_of
from contiplan.pipeline import plan_scenario
from contiplan.sim import mujoco_available
from contiplan.viz import backbone, motion_samples
from contiplan.viz import figures as figs
from contiplan.viz.animation import FRAME_DPI, FRAME_SIZE, has_ffmpeg
from contiplan.viz.report import ScenarioRun, trajectory_columns, write_scenario_report
from contiplan.viz.viewer import frame_name, frames_in

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")

FRAMES = 6
SCENARIOS = ("paper-single", "paper-double")
FIGURES = {  # stem -> size [in]
    "scene": figs.SIZE_3D,
    "attitude-angles": figs.SIZE_TALL,
    "cable-lengths": figs.SIZE_TALL,
    "smoothed-trajectory": figs.SIZE_TALL,
    "clearance": figs.SIZE_WIDE,
    "tracking": (14.0, 7.5),
}
PLAN_KEYS = {"status", "reason", "planner", "seed", "iterations", "planning_time_s",
             "tip_error_mm", "min_clearance_mm", "waypoints", "trajectory"}  # fmt: skip


def colors(pixels: np.ndarray) -> int:
    """Number of distinct colours in an RGB image (h, w, 3)."""
    packed = pixels.astype(np.uint32)
    return len(np.unique((packed[..., 0] << 16) | (packed[..., 1] << 8) | packed[..., 2]))


def invoke(*args: str):
    return CliRunner().invoke(main, list(args))


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """``contiplan demo --out DIR --frames 6 --json``: (folder, printed JSON)."""
    out = tmp_path_factory.mktemp("demo") / "report"
    result = invoke(
        "demo", "--out", str(out), "--frames", str(FRAMES), "--json", "--no-calibration"
    )  # the calibration section: below
    assert result.exit_code == 0, result.output + result.stderr
    return out, json.loads(result.stdout)


def assert_png(path: Path, size_in: tuple[float, float], dpi: float = figs.DPI) -> np.ndarray:
    with Image.open(path) as image:
        assert image.format == "PNG"
        assert image.size == (round(size_in[0] * dpi), round(size_in[1] * dpi)), path
        pixels = np.asarray(image.convert("RGB"))
    assert colors(pixels) > 300, f"{path} looks blank"
    return pixels


# --------------------------------------------------------------------------------------------
# The demo
# --------------------------------------------------------------------------------------------


def test_demo_writes_every_file(demo):
    out, _ = demo
    for name in ("index.html", "summary.json", "summary.csv", MANIFEST):
        assert (out / name).stat().st_size > 300, name
    for scenario in SCENARIOS:
        folder = out / scenario
        expected = ["index.html", MANIFEST, "plan.json", "plan-apf-traverse.json", "track.json",
                    "trajectory.csv", "tracking.csv", "animation.gif"]  # fmt: skip
        expected += [f"figures/{stem}.{ext}" for stem in FIGURES for ext in ("png", "svg")]
        if has_ffmpeg():
            expected.append("animation.mp4")
        for name in expected:
            assert (folder / name).is_file(), f"{scenario}/{name} missing"
            assert (folder / name).stat().st_size > 1000, f"{scenario}/{name} is tiny"
        manifest = json.loads((folder / MANIFEST).read_text())
        assert manifest["generator"] == "contiplan" and manifest["frames"] == FRAMES
        assert set(expected) - {MANIFEST} <= set(manifest["files"])
        for name, size in manifest["files"].items():
            assert (folder / name).stat().st_size == size, name
    # nothing left over from the atomic build
    assert [p.name for p in out.parent.iterdir()] == [out.name]


def _untimed(value):
    """A record without its wall times."""
    if isinstance(value, dict):
        return {
            k: _untimed(v)
            for k, v in value.items()
            if not k.endswith(("time_s", "time_ms", "seconds"))
        }
    if isinstance(value, list):
        return [_untimed(v) for v in value]
    return value


def test_the_demo_in_one_process_writes_what_its_workers_write(demo, tmp_path):
    """By default the scenarios share worker processes; in this process alone the report
    holds the same files and the same results, wall times aside."""
    out, printed = demo
    alone = write_demo(tmp_path / "alone", frames=FRAMES, workers=1)
    assert _untimed(alone.rows) == _untimed(printed["results"])
    listing = lambda root: sorted(str(p.relative_to(root)) for p in root.rglob("*"))  # noqa: E731
    assert listing(alone.path) == listing(out)
    for scenario in SCENARIOS:
        for name in ("plan.json", "track.json"):
            ours, theirs = (json.loads((root / scenario / name).read_text())
                            for root in (alone.path, out))  # fmt: skip
            assert _untimed(ours) == _untimed(theirs), f"{scenario}/{name}"


def test_demo_runs_the_paper_experiment_in_physics(demo):
    """With mujoco, the demo executes each BAS-APF plan on the physics model (gravity on)."""
    pytest.importorskip("mujoco")
    out, _ = demo
    rows = json.loads((out / "summary.json").read_text())["results"]
    for scenario in SCENARIOS:
        folder = out / scenario / "simulation"
        for name in ("simulate.json", "coordinates.png", "errors.png", "tensions.png"):
            assert (folder / name).stat().st_size > 1000, name
        saved = json.loads((folder / "simulate.json").read_text())
        row = next(r for r in rows if r["scenario"] == scenario and r["planner"] == "bas-apf")
        assert row["sim_max_error_mm"] == pytest.approx(saved["max_error_mm"])
        assert 0 < row["sim_max_error_mm"] < 50 and row["sim_contacts"] >= 0


def test_demo_results(demo):
    out, printed = demo
    rows = printed["results"]
    assert [(r["scenario"], r["planner"]) for r in rows] == [
        (s, p) for s in SCENARIOS for p in ("bas-apf", "apf-traverse")
    ]
    for row in rows:
        if row["planner"] == "bas-apf":
            assert row["status"] == "reached" and row["tip_error_mm"] <= 0.5
            assert row["tracking_status"] == "reached"
            assert 0 < row["tracking_max_error_mm"] <= 0.2
        else:  # the paper's point (Fig. 6): traversal stops in a local minimum
            assert row["status"] == "failed" and "local minimum" in row["reason"]
            assert row["tracking_max_error_mm"] is None
        assert row["min_clearance_mm"] > 0 and row["iterations"] > 0
    assert json.loads((out / "summary.json").read_text())["results"] == rows
    with (out / "summary.csv").open() as handle:
        table = list(csv.DictReader(handle))
    assert [r["planner"] for r in table] == [r["planner"] for r in rows]
    assert printed["report"] == str(out.absolute())


def test_demo_prints_where_the_report_is_and_a_table(tmp_path, monkeypatch):
    monkeypatch.setattr("contiplan.cli.demo.DEMO_SCENARIOS", ("paper-single",))
    monkeypatch.setattr("contiplan.cli.report.DEMO_SCENARIOS", ("paper-single",))
    monkeypatch.setattr("contiplan.cli.demo_calibration.EXCITATION_S", 20.0)  # a short one
    out = tmp_path / "d"
    result = invoke("demo", "--out", str(out), "--frames", "2", "--calibration")
    assert result.exit_code == 0, result.stderr
    lines = result.stdout.splitlines()
    assert lines[0].startswith(f"report: {out.absolute()}")
    assert "index.html" in lines[0]
    text = result.stdout
    for word in ("paper-single", "bas-apf", "apf-traverse", "reached", "failed", "iterations",
                 "tip error", "min clear", "tip path", "tracking max", "[ms]"):  # fmt: skip
        assert word in text, word
    assert "━" in result.stderr or "done" in result.stderr  # the progress bar, on stderr
    if mujoco_available():  # the calibration section: files, page, summary, printed line
        for name in ("robot.toml", "measured.csv", "calibrated.toml", "calibrate.json",
                     "hidden-robot.toml", "errors.png"):  # fmt: skip
            assert (out / "calibration" / name).stat().st_size > 300, name
        summary = json.loads((out / "summary.json").read_text())["calibration"]
        assert summary["validation_rms_after_mm"] < summary["validation_rms_before_mm"]
        assert "calibration/calibrated.toml" in (out / "index.html").read_text()
        assert "calibration: held-out tip prediction RMS" in result.stdout
        load_scenario(out / "calibration" / "calibrated.toml")


def test_plan_json_is_the_plan_command_json(demo):
    out, _ = demo
    for scenario in SCENARIOS:
        saved = json.loads((out / scenario / "plan.json").read_text())
        assert set(saved) >= PLAN_KEYS
        fresh = json.loads(record_json(plan_record(plan_scenario(load_scenario(scenario),
                                                                 "bas-apf", 0))))  # fmt: skip
        assert saved["planning_time_s"] > 0
        for key in TIMING_FIELDS:
            fresh.pop(key)
            saved.pop(key)
        assert saved == fresh
        text = (out / scenario / "plan.json").read_text()
        assert text.count("\n") == 1 and text.endswith("}\n")  # one line, as --json prints


def test_trajectory_csv_columns_and_values(demo):
    out, _ = demo
    units = {"t": "s", "beta": "rad", "gamma": "rad", "dl": "mm", "tip": "mm", "clearance": "mm"}
    for scenario in SCENARIOS:
        s = load_scenario(scenario)
        record = json.loads((out / scenario / "plan.json").read_text())
        with (out / scenario / "trajectory.csv").open() as handle:
            rows = list(csv.reader(handle))
        header, body = rows[0], np.array(rows[1:], dtype=float)
        assert header == trajectory_columns(2)
        assert len(header) == 1 + 4 + 8 + 3 + 1
        for column in header:
            quantity, unit = column.split("_")[0], column.rsplit("_", 1)[1]
            assert units[quantity] == unit, column  # SPEC: s, rad, mm
        sampled = record["trajectory"]
        assert body.shape == (len(sampled["t"]), len(header))
        np.testing.assert_array_equal(body[:, 0], sampled["t"])
        np.testing.assert_array_equal(body[:, 1:5], sampled["angles"])
        np.testing.assert_array_equal(body[:, 5:13], sampled["cable_length_changes"])
        np.testing.assert_array_equal(body[:, 13:16], sampled["tip"])
        np.testing.assert_allclose(body[:, 13:16], tip(s.robot, body[:, 1:5]), atol=1e-9)
        np.testing.assert_allclose(body[:, 16], s.scene.clearance(s.robot, body[:, 1:5]))
        assert body[:, 16].min() > 0
        track = json.loads((out / scenario / "track.json").read_text())
        with (out / scenario / "tracking.csv").open() as handle:
            tracked = np.array(list(csv.reader(handle))[1:], dtype=float)
        np.testing.assert_array_equal(tracked[:, 13:16], track["trajectory"]["tip"])


def test_figures_and_animation_files(demo):
    out, _ = demo
    for scenario in SCENARIOS:
        folder = out / scenario
        for stem, size in FIGURES.items():
            pixels = assert_png(folder / "figures" / f"{stem}.png", size)
            assert np.mean(np.any(pixels < 200, axis=-1)) > 0.01
            assert "<svg" in (folder / "figures" / f"{stem}.svg").read_text()[:2000]
        with Image.open(folder / "animation.gif") as gif:
            assert gif.n_frames == FRAMES
            assert gif.size == tuple(round(v * FRAME_DPI) for v in FRAME_SIZE)
            gif.seek(0)
            first = np.asarray(gif.convert("RGB"))
            gif.seek(FRAMES - 1)
            last = np.asarray(gif.convert("RGB"))
        assert colors(first) > 20
        assert np.mean(np.any(first != last, axis=-1)) > 0.005  # the robot moved
        if has_ffmpeg():
            assert (folder / "animation.mp4").read_bytes()[4:8] == b"ftyp"


def _expected_motion(folder: Path):
    record = json.loads((folder / "plan.json").read_text())
    track = json.loads((folder / "track.json").read_text())
    return motion_samples(trajectory_of(record), track, FRAMES)


def test_page_has_a_plotly_frame_for_every_animated_sample(demo):
    out, _ = demo
    for scenario in SCENARIOS:
        folder = out / scenario
        document = (folder / "index.html").read_text()
        frames = frames_in(document)
        motion = _expected_motion(folder)
        assert len(frames) == len(motion) == FRAMES
        assert [f["name"] for f in frames] == [frame_name(k) for k in range(FRAMES)]
        robot = load_scenario(scenario).robot
        tips = backbone(robot, motion.angles)[:, -1]
        for k, frame in enumerate(frames):
            body, _, trace = frame["data"]
            # the robot's backbone ends at the tip of sample k; the trace holds samples 0..k
            end = [array(body[axis])[-1] for axis in "xyz"]
            np.testing.assert_allclose(end, tip(robot, motion.angles[k]), atol=1e-9)
            assert len(array(trace["x"])) == k + 1
            np.testing.assert_allclose(array(trace["z"]), tips[: k + 1, 2], atol=1e-9)
        manifest = json.loads((folder / MANIFEST).read_text())
        np.testing.assert_allclose(manifest["frame_times_s"], motion.t)
        labels = [s["label"] for s in _slider_steps(document)]
        assert labels == [f"{t:.1f}" for t in motion.t]


def array(value) -> np.ndarray:
    """A plotly data array as written in the page: a list, or a base64 typed array."""
    if isinstance(value, dict) and "bdata" in value:
        return np.frombuffer(base64.b64decode(value["bdata"]), dtype=np.dtype(value["dtype"]))
    return np.asarray(value, dtype=float)


def _slider_steps(document: str) -> list[dict]:
    start = document.index('"sliders":')
    value, _ = json.JSONDecoder().raw_decode(document, document.index("[", start))
    return value[0]["steps"]


def test_pages_are_self_contained(demo):
    out, _ = demo
    top = (out / "index.html").read_text()
    assert len(frames_in(top)) == 2 * FRAMES  # both scenarios, plotly.js once
    assert top.count("Plotly.newPlot(") == 2
    pages = [(out / s / "index.html").read_text() for s in SCENARIOS]
    for document in [top, *pages]:
        assert "<script src=" not in document  # no CDN: plotly.js is inlined
        assert 'src="http' not in document and "src='http" not in document
        assert len(document) > 3_000_000  # the bundle is in there
        assert document.count("<script>") >= 1
    # the figures are embedded, so each page shows them on its own
    embedded = '<img src="data:image/png;base64,'
    assert top.count(embedded) == 2 * len(FIGURES)
    for document in pages:
        assert document.count(embedded) == len(FIGURES)
    single = pages[0]
    assert 'src="animation.gif"' in single
    assert 'src="paper-single/animation.gif"' in top
    assert 'href="paper-double/plan.json"' in top


# --------------------------------------------------------------------------------------------
# plan --out, plot
# --------------------------------------------------------------------------------------------


@pytest.fixture
def few_frames(monkeypatch):
    monkeypatch.setattr("contiplan.viz.report.PLAN_FRAMES", 3)


def test_plan_out_writes_the_report_and_keeps_the_json(tmp_path, few_frames):
    out = tmp_path / "plan"
    result = invoke("plan", "paper-single", "--json", "--seed", "2", "--out", str(out))
    assert result.exit_code == 0, result.stderr
    assert (out / "plan.json").read_text() == result.stdout  # byte for byte
    assert f"report: {out.absolute()}" in result.stderr
    for name in ("index.html", "trajectory.csv", "animation.gif", MANIFEST,
                 *(f"figures/{stem}.png" for stem in FIGURES if stem != "tracking")):  # fmt: skip
        assert (out / name).is_file(), name
    assert not (out / "figures" / "tracking.png").exists()  # plan does not track
    assert len(frames_in((out / "index.html").read_text())) == 3


def test_plan_out_of_a_failed_plan_exits_1_with_its_report(tmp_path, few_frames):
    out = tmp_path / "failed"
    result = invoke("plan", "paper-single", "--planner", "apf-traverse", "--out", str(out))
    assert result.exit_code == 1
    assert "FAILED" in result.stdout
    assert json.loads((out / "plan.json").read_text())["status"] == "failed"
    assert_png(out / "figures" / "scene.png", figs.SIZE_3D)


def test_out_never_replaces_a_folder_that_is_not_a_report(tmp_path):
    other = tmp_path / "mine"
    other.mkdir()
    (other / "thesis.tex").write_text("precious")
    for args in (("plan", "paper-single", "--json"), ("demo", "--frames", "2")):
        result = invoke(*args, "--out", str(other))
        assert result.exit_code == 2
        assert result.stdout == ""
        assert "--out" in result.stderr and "not a contiplan folder" in result.stderr
    assert (other / "thesis.tex").read_text() == "precious"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine"]
    afile = tmp_path / "afile"
    afile.write_text("x")
    assert invoke("plan", "paper-single", "--out", str(afile)).exit_code == 2


def test_an_existing_report_is_replaced_only_when_the_new_one_is_complete(
    tmp_path, few_frames, monkeypatch
):
    out = tmp_path / "rep"
    assert invoke("plan", "paper-single", "--out", str(out)).exit_code == 0
    before = {p: p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}
    (out / "stale.txt").write_text("from before")

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr("contiplan.viz.animation.write_animation", interrupted)
    result = invoke("plan", "paper-single", "--seed", "5", "--out", str(out))
    assert result.exit_code != 0
    # the old report is untouched and no half-built folder is left beside it
    assert {p: p.read_bytes() for p in before} == before
    assert (out / "stale.txt").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]

    monkeypatch.undo()
    monkeypatch.setattr("contiplan.viz.report.PLAN_FRAMES", 3)
    assert invoke("plan", "paper-single", "--seed", "5", "--out", str(out)).exit_code == 0
    assert not (out / "stale.txt").exists()
    assert json.loads((out / "plan.json").read_text())["seed"] == 5
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]
    assert oct(os.stat(out).st_mode & 0o777) == oct(0o755)


def test_write_scenario_report_cleans_up_after_an_error(tmp_path, monkeypatch):
    scenario = load_scenario("paper-single")
    record = json.loads(record_json(plan_record(plan_scenario(scenario, "bas-apf", 0))))

    def broken(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr("contiplan.viz.figures.save", broken)
    with pytest.raises(RuntimeError, match="disk full"):
        write_scenario_report(tmp_path / "x", ScenarioRun(scenario, (record,)), frames=2)
    assert list(tmp_path.iterdir()) == []


def test_plot_redraws_the_figures_of_a_saved_plan(demo, tmp_path):
    out, _ = demo
    # a plan saved by `contiplan plan --json`, alone in a folder
    lonely = tmp_path / "saved.json"
    shutil.copy(out / "paper-double" / "plan-apf-traverse.json", lonely)
    result = invoke("plot", str(lonely))
    assert result.exit_code == 0, result.stderr
    folder = tmp_path / "saved-figures"
    assert f"figures: {folder.absolute()}" in result.stdout
    stems = [stem for stem in FIGURES if stem != "tracking"]
    one_plan = {"attitude-angles": figs.SIZE_WIDE, "cable-lengths": figs.SIZE_WIDE}
    for stem in stems:
        assert_png(folder / f"{stem}.png", one_plan.get(stem, FIGURES[stem]))
        assert (folder / f"{stem}.svg").is_file()
    # the same figure as the report's, drawn again from the same file
    assert (folder / "scene.png").stat().st_size > 50_000
    # a report's plan.json with its track.json beside it: Fig. 13 too, into --out
    redrawn = tmp_path / "again"
    assert invoke("plot", str(out / "paper-single" / "plan.json"), "--out", str(redrawn)
                  ).exit_code == 0  # fmt: skip
    assert_png(redrawn / "tracking.png", FIGURES["tracking"])


def test_plot_of_a_bad_file_exits_2(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    result = invoke("plot", str(bad))
    assert result.exit_code == 2 and "plan" in result.stderr and result.stdout == ""
    result = invoke("plot", str(tmp_path / "missing.json"))
    assert result.exit_code == 2
