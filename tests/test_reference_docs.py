"""A reference that ships (issue 22, item 4): ``docs/`` describes every scenario field and
every command (its options, its JSON keys), in the project's own words; nothing a user
reads cites a document the user does not have."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import click
import pytest

from contiplan.cli import COMMANDS, main
from contiplan.io.schema import TABLES, ScenarioDocument, obstacle_field_names
from contiplan.planning.planners import PLANNERS
from contiplan.sim.options import PhysicsOptions

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
FORMAT = (DOCS / "scenario-format.md").read_text(encoding="utf-8")
COMMANDS_PAGE = (DOCS / "commands.md").read_text(encoding="utf-8")


def _section(page: str, title: str) -> str:
    """The text of the section whose heading starts with ``title``, up to the next one."""
    match = re.search(rf"^## {re.escape(title)}.*?(?=^## |\Z)", page, re.M | re.S)
    assert match, f"no section {title!r}"
    return match.group(0)


def _named(text: str, name: str) -> bool:
    return f"`{name}`" in text or f"`{name} " in text or f"`{name}=" in text


def test_the_pages_are_in_the_site():
    nav = (ROOT / "mkdocs.yml").read_text(encoding="utf-8")
    assert "scenario-format.md" in nav and "commands.md" in nav


@pytest.mark.parametrize("table", sorted(TABLES))
def test_every_field_of_every_table_is_described(table):
    names = obstacle_field_names() if table == "obstacles" else list(TABLES[table].model_fields)
    missing = [n for n in names if not _named(FORMAT, n)]
    assert missing == [], (table, missing)


def test_every_top_level_key_planner_option_and_physics_key_is_described():
    missing = [n for n in ScenarioDocument.model_fields if not _named(FORMAT, n)]
    planner = _section(FORMAT, "`[planner]`")
    for spec in PLANNERS.values():
        missing += [f"{spec.name}.{f.name}" for f in dataclasses.fields(spec.options)
                    if not _named(planner, f.name)]  # fmt: skip
        assert _named(planner, spec.name), spec.name
    physics = _section(FORMAT, "`[physics]`")
    missing += [f"physics.{f.name}" for f in dataclasses.fields(PhysicsOptions)
                if not _named(physics, f.name)]  # fmt: skip
    assert missing == []


def test_the_conventions_are_stated():
    assert "[w, x, y, z]" in FORMAT and "radians" in FORMAT and "millimetres" in FORMAT
    assert "degrees" in _section(FORMAT, "`[robot]`")  # cable_angles


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_command_and_option_is_described(name):
    section = _section(COMMANDS_PAGE, f"`contiplan {name}")
    command = main.get_command(click.Context(main), name)
    assert command is not None
    for param in command.params:
        if isinstance(param, click.Option) and param.name != "help":
            flags = [o for o in param.opts + param.secondary_opts if o.startswith("--")]
            assert any(flag in section for flag in flags), (name, flags)
    assert "Exit" in section or "exit" in section, name


def test_every_key_of_plan_and_fk_json_is_described(plan_path):
    plan = _section(COMMANDS_PAGE, "`contiplan plan")
    record = json.loads(Path(plan_path).read_text())
    assert [k for k in record if not _named(plan, k)] == []
    fk = _section(COMMANDS_PAGE, "`contiplan fk")
    for key in ("scenario", "angles", "within_limits", "tip", "disk_centers",
                "cable_length_changes", "clearance_mm", "free", "collision",
                "clearance_disks_mm"):  # fmt: skip
        assert _named(fk, key), key


def _cli_texts() -> list[tuple[str, str]]:
    """Every help text of the command line: the group's, each command's and option's."""
    out = [("contiplan", main.help or "")]
    for name in COMMANDS:
        command = main.get_command(click.Context(main), name)
        assert command is not None
        out.append((name, command.help or ""))
        out += [(f"{name} {p.name}", getattr(p, "help", "") or "") for p in command.params]
    return out


def test_nothing_a_user_reads_cites_a_document_they_do_not_have():
    pages = [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]
    cited = [str(p.relative_to(ROOT)) for p in pages if "SPEC" in p.read_text(encoding="utf-8")]
    cited += [where for where, text in _cli_texts() if "SPEC" in text]
    source = ROOT / "src" / "contiplan"
    shipped = [*source.glob("scenarios/*.toml"), *source.glob("data/suites/*.jsonl")]
    cited += [str(p.relative_to(ROOT)) for p in shipped
              if "SPEC" in p.read_text(encoding="utf-8").split("\n", 1)[0]
              or (p.suffix == ".toml" and "SPEC" in p.read_text(encoding="utf-8"))]  # fmt: skip
    assert cited == []
