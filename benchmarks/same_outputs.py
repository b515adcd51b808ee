"""Are two source trees' outputs the same? Records what the commands print, then compares.

A refactoring must leave every output as it was, but for times. This runs the commands of
the built-in scenarios and suites on one tree and keeps their JSON in a folder; a second run
on another tree gives a second folder; ``compare`` lists every value that differs (times
aside), every key that went missing, and the keys that were added (allowed).

    python3 benchmarks/same_outputs.py record SRC OUT     # SRC: a tree's src/ folder
    python3 benchmarks/same_outputs.py compare BEFORE AFTER

``compare`` exits 1 when a value differs or a key is missing. Recording takes about a
minute and a half on two cores (cluttered-200 and random-100 are benched on one worker).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

SCENARIOS = ("paper-single", "paper-double", "shelf", "vessel", "vessel-cloud")
#: name of the output file -> the command's arguments after ``contiplan``
COMMANDS: dict[str, list[str]] = {
    **{f"plan-{name}": ["plan", name, "--json"] for name in SCENARIOS},
    "plan-paper-single-margin-5": ["plan", "paper-single", "--margin", "5", "--json"],
    "plan-paper-double-rrt-connect": ["plan", "paper-double", "--planner", "rrt-connect", "--json"],
    "track-paper-single": ["track", "paper-single", "--json"],
    "bench-cluttered-200": ["bench", "cluttered-200", "--workers", "1", "--json"],
    "bench-random-100-dense": ["bench", "random-100", "--workers", "1", "--dense-check", "--json"],
}
#: What the service answers, asked in-process: (scenario, seed) per output file.
SERVICE = {"service-paper-double-5": ("paper-double", 5)}


def record(src: Path, out: Path) -> None:
    """Each command's JSON, run on the tree ``src``, into the folder ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "PYTHONPATH": str(src.resolve())}
    for name, args in COMMANDS.items():
        done = subprocess.run([sys.executable, "-m", "contiplan", *args], env=env,
                              capture_output=True, text=True)  # fmt: skip
        (out / f"{name}.json").write_text(done.stdout)
        print(f"{name}: exit {done.returncode}", file=sys.stderr)
    asked = json.dumps(SERVICE)
    script = (
        "import json, sys\n"
        "from contiplan.io.scenario_files import load_scenario, scenario_to_dict\n"
        "from contiplan.service import jobs\n"
        f"for name, (scenario, seed) in json.loads({asked!r}).items():\n"
        "    doc = scenario_to_dict(load_scenario(scenario))\n"
        "    answer = jobs.run(jobs.Job('plan', doc, params={'seed': seed}))\n"
        f"    open({str(out)!r} + '/' + name + '.json', 'wb').write(answer.body)\n"
    )
    subprocess.run([sys.executable, "-c", script], env=env, check=True)


def _is_time(key: str) -> bool:
    return (
        key.endswith("time_s")
        or key == "real_time_factor"
        or ("time" in key and key.endswith("_s"))
    )


def _walk(a: Any, b: Any, where: str, bad: list[str], added: set[str]) -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        for key in a:
            if _is_time(key):
                continue
            if key not in b:
                bad.append(f"{where}.{key}: missing")
            else:
                _walk(a[key], b[key], f"{where}.{key}", bad, added)
        added.update(f"{where.split('[')[0]}.{key}" for key in b if key not in a)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            bad.append(f"{where}: {len(a)} items, then {len(b)}")
        for i, (x, y) in enumerate(zip(a, b, strict=False)):
            _walk(x, y, f"{where}[{i}]", bad, added)
    elif isinstance(a, str) and isinstance(b, str) and "/src/contiplan/" in a:
        # a file shipped with the package: the same file if the same within its tree
        if a.split("/src/contiplan/")[-1] != b.split("/src/contiplan/")[-1]:
            bad.append(f"{where}: {a!r}, then {b!r}")
    elif a != b or type(a) is not type(b):
        bad.append(f"{where}: {a!r}, then {b!r}")


def _load(path: Path) -> Any:
    text = path.read_text()
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return [json.loads(line) for line in text.splitlines() if line.strip()]


def compare(before: Path, after: Path) -> bool:
    """Print each output's verdict; True when every value is the same but for times."""
    same = True
    for path in sorted(before.glob("*.json")):
        if not (after / path.name).exists():
            print(f"{path.name}: missing in {after}")
            same = False
            continue
        bad: list[str] = []
        added: set[str] = set()
        _walk(_load(path), _load(after / path.name), path.stem, bad, added)
        extra = f" (keys added: {', '.join(sorted(added)[:6])})" if added else ""
        print(f"{path.name}: {'the same' if not bad else f'{len(bad)} differences'}{extra}")
        for line in bad[:10]:
            print("    " + line)
        same = same and not bad
    return same


def main() -> None:
    if len(sys.argv) != 4 or sys.argv[1] not in ("record", "compare"):
        sys.exit(__doc__)
    first, second = Path(sys.argv[2]), Path(sys.argv[3])
    if sys.argv[1] == "record":
        record(first, second)
    else:
        sys.exit(0 if compare(first, second) else 1)


if __name__ == "__main__":
    main()
