"""The plan's report (:mod:`contiplan.planning.report`): measured once by the pipeline, after
the verification, and written under one schema by ``plan --json``, ``bench``, the service and
the client."""

from __future__ import annotations

import collections
import json
import typing

import numpy as np
import pytest
from click.testing import CliRunner

from contiplan.bench.runs import Task, run_one
from contiplan.cli import main
from contiplan.client import PlanRecord
from contiplan.io.records import plan_record
from contiplan.io.scenario_files import load_scenario, scenario_to_dict
from contiplan.pipeline import plan_scenario
from contiplan.planning.measures import SPEED_SAMPLES
from contiplan.planning.problem import Problem
from contiplan.planning.report import plan_fields, plan_schema, run_fields
from contiplan.planning.trajectory import Trajectory


def _counting(monkeypatch, owner: type, name: str, counts: collections.Counter, key=None):
    """Wrap ``owner.name`` so that each call adds one to ``counts[key(args) or name]``."""
    original = getattr(owner, name)

    def counted(*args, **kwargs):
        counts[key(*args) if key else name] += 1
        return original(*args, **kwargs)

    monkeypatch.setattr(owner, name, counted)


def test_plan_json_samples_the_trajectorys_clearance_once_and_its_speed_once(monkeypatch):
    """The figures of ``plan paper-single --json`` come from one pass each: the trajectory's
    clearance is sampled in one batch, and its fastest joint is found once for the report
    (the clearance's and the tip path's sample counts, and the peak speed at 3 knots, share
    the same 200 times)."""
    counts: collections.Counter = collections.Counter()
    _counting(monkeypatch, Problem, "clearances", counts)
    _counting(monkeypatch, Problem, "path_is_free", counts)
    _counting(monkeypatch, Trajectory, "velocity", counts,
              key=lambda _, t: f"velocity x {np.size(t)}")  # fmt: skip
    done = CliRunner().invoke(main, ["plan", "paper-single", "--json"])
    assert done.exit_code == 0, done.output
    record = json.loads(done.output)
    assert record["trajectory_knots"] * 40 <= SPEED_SAMPLES  # the peak at the same times
    assert counts["clearances"] == 1
    assert counts[f"velocity x {SPEED_SAMPLES}"] == 1
    assert counts["path_is_free"] == 1  # the planner's path, certified once (Problem.finish)


def test_a_bench_run_takes_the_pipelines_verification(monkeypatch):
    """No second motion check of the raw path and no second tip error: the run is verified
    as the pipeline verified it."""
    counts: collections.Counter = collections.Counter()
    _counting(monkeypatch, Problem, "path_is_free", counts)
    _counting(monkeypatch, Problem, "tip_error", counts)
    run = run_one(Task(scenario_to_dict(load_scenario("paper-single")), "bas-apf", 0))
    assert run["status"] == "reached" and run["verified"] and not run["wrong_answer"]
    assert counts == {"path_is_free": 1, "tip_error": 1}


@pytest.mark.parametrize("planner", ["bas-apf", "rrt-connect"])
def test_a_bench_run_and_the_plan_record_carry_the_same_report(planner):
    """Same figures under each one's keys: a run's ``tip_path_mm`` is the delivered
    trajectory's, the plan record's ``tip_path_mm`` the raw path's."""
    scenario = load_scenario("paper-double")
    outcome = plan_scenario(scenario, planner, 1)
    record = plan_record(outcome)
    run = run_one(Task(scenario_to_dict(scenario), planner, 1))
    assert run["status"] == record["status"] == "reached"
    assert outcome.reached == outcome.report.verification.delivered
    assert run["tip_path_mm"] == record["trajectory_tip_path_mm"]
    assert run["raw_tip_path_mm"] == record["tip_path_mm"]
    assert run["joint_path_rad"] == record["joint_path_rad"]
    assert run["min_clearance_mm"] == record["min_clearance_mm"]
    assert run["trajectory_min_clearance_mm"] == record["trajectory_min_clearance_mm"]
    assert run["tip_error_mm"] == record["tip_error_mm"]
    assert run_fields(outcome.report)["tip_path_mm"] == outcome.report.delivered.tip_path_mm
    # an independent measure of the delivered tip path: the chords of the record's 201 tips
    tips = np.asarray(record["trajectory"]["tip"])
    chords = float(np.linalg.norm(np.diff(tips, axis=0), axis=1).sum())
    assert chords == pytest.approx(record["trajectory_tip_path_mm"], rel=1e-3)


def test_the_plan_record_holds_the_report_as_its_schema_says(plan_path):
    record = json.loads(plan_path.read_text())
    schema = plan_schema()
    optional = {"shape_deviation_mm"}  # robots on a stage only
    assert set(schema) - optional <= set(record)
    outcome = plan_scenario(load_scenario("paper-single"), seed=0)
    for key, value in plan_fields(outcome.report).items():
        assert record[key] == value, key
    for key in set(schema) - optional:
        kind = schema[key][0]
        types = typing.get_args(kind) or (kind,)
        plain = tuple(float if t is float else t for t in types if t is not type(None))
        assert isinstance(record[key], plain) or (record[key] is None and None.__class__ in types)


def test_the_clients_record_declares_the_report_as_the_schema_says():
    hints = typing.get_type_hints(PlanRecord)
    schema = plan_schema()
    assert {k: hints.get(k) for k in schema} == {k: kind for k, (kind, _) in schema.items()}


def test_the_services_plan_answer_is_made_from_the_report():
    from contiplan.service.routes import PlanAnswer

    for key, (kind, doc) in plan_schema().items():
        field = PlanAnswer.model_fields[key]
        assert (field.annotation, field.description) == (kind, doc), key


def test_every_key_of_the_report_is_described_on_the_plan_commands_page():
    from tests.test_reference_docs import COMMANDS_PAGE, _named, _section

    plan = _section(COMMANDS_PAGE, "`contiplan plan")
    assert [key for key in plan_schema() if not _named(plan, key)] == []
