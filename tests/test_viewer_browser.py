"""The report page in a real headless browser (Debian's chromium): it loads without console
errors, plotly renders the 3-D view (SVG layers and a WebGL canvas), and a screenshot shows it.

Skipped, saying why, when no chromium is installed (``.ci/run`` installs it).
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from contiplan import load_scenario
from contiplan.io.outputs import MANIFEST
from contiplan.io.records import plan_record, record_json, track_record
from contiplan.pipeline import plan_scenario, track_scenario
from contiplan.viz.report import ScenarioRun, write_scenario_report

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")

BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
#: Console messages of software WebGL in a headless browser, not of the page.
BENIGN = ("GL Driver Message", "willReadFrequently", "software WebGL")
WINDOW = (1400, 1000)


def browser() -> str:
    for name in BROWSERS:
        path = shutil.which(name)
        if path:
            return path
    pytest.skip(
        "no chromium on PATH: install it (apt-get install -y chromium) to run the browser "
        "test of the report page"
    )


def run_browser(url: str, profile: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    """Headless chromium on ``url``; the flags keep it off the (closed) network."""
    command = [
        browser(), "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
        "--no-first-run", "--disable-background-networking", "--disable-component-update",
        "--disable-sync", f"--user-data-dir={profile}", "--enable-logging=stderr", "--v=0",
        # WebGL on the CPU, asked for explicitly (the implicit fallback is deprecated)
        "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
        f"--window-size={WINDOW[0]},{WINDOW[1]}", "--virtual-time-budget=15000",
        *extra, url,
    ]  # fmt: skip
    return subprocess.run(command, capture_output=True, text=True, timeout=180)


def console_problems(stderr: str) -> list[str]:
    """The page's console messages and uncaught errors in chromium's log, benign ones out."""

    def console(line: str) -> bool:
        return bool(re.search(r":CONSOLE[:(\]]", line)) and not any(b in line for b in BENIGN)

    return [line for line in stderr.splitlines() if "Uncaught" in line or console(line)]


@pytest.fixture(scope="module")
def page(tmp_path_factory) -> Path:
    """A scenario report (both planners, tracking, 5 frames) written by the real code."""
    scenario = load_scenario("paper-double")
    bas = plan_scenario(scenario, "bas-apf", 0)
    plans = [plan_record(bas), plan_record(plan_scenario(scenario, "apf-traverse", 0))]
    tracking = track_record(bas, track_scenario(bas))
    run = ScenarioRun(scenario, tuple(json.loads(record_json(r)) for r in plans),
                      json.loads(record_json(tracking)))  # fmt: skip
    folder = write_scenario_report(tmp_path_factory.mktemp("page") / "report", run, frames=5)
    return folder / "index.html"


def test_the_console_check_catches_errors(tmp_path):
    bad = tmp_path / "bad.html"
    bad.write_text('<html><body><script>console.error("bad"); null.x;</script></body></html>')
    done = run_browser(bad.as_uri(), tmp_path / "profile", "--dump-dom")
    assert done.returncode == 0, done.stderr[-2000:]
    problems = console_problems(done.stderr)
    assert any("Uncaught TypeError" in p for p in problems)
    assert any('"bad"' in p for p in problems)


def test_page_loads_without_console_errors_and_plotly_renders(page, tmp_path):
    done = run_browser(page.as_uri(), tmp_path / "profile", "--dump-dom")
    assert done.returncode == 0, done.stderr[-2000:]
    assert console_problems(done.stderr) == []
    dom = done.stdout
    assert "js-plotly-plot" in dom  # plotly took over the div
    assert dom.count('class="main-svg"') >= 2  # its SVG layers
    assert "gl-container" in dom and "<canvas" in dom  # the WebGL 3-D scene
    assert "slider-container" in dom and "updatemenu" in dom  # play/pause and the slider
    manifest = json.loads((page.parent / MANIFEST).read_text())
    assert dom.count('<img src="data:image/png;base64,') == len(manifest["figures"])


def test_screenshot_shows_the_scene(page, tmp_path):
    shot = tmp_path / "shot.png"
    done = run_browser(page.as_uri(), tmp_path / "profile", f"--screenshot={shot}")
    assert done.returncode == 0, done.stderr[-2000:]
    with Image.open(shot) as image:
        assert image.size == WINDOW
        pixels = np.asarray(image.convert("RGB")).astype(int)
    packed = (pixels[..., 0] << 16) | (pixels[..., 1] << 8) | pixels[..., 2]
    assert len(np.unique(packed)) > 1000  # shaded spheres, lines, text: not blank
    # the obstacles, shaded red by WebGL, in the top of the page where the 3-D view is
    red = (pixels[..., 0] > 110) & (pixels[..., 1] < 70) & (pixels[..., 2] < 70)
    assert red.sum() > 1500, red.sum()
