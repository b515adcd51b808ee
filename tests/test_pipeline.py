"""Scenario in, verified results out (contiplan.pipeline) and its records (contiplan.io.records)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from contiplan import InputError, load_scenario, tip
from contiplan.io.records import plan_record, read_plan, record_json, saved, trajectory_of
from contiplan.io.scenario_files import scenario_from_dict, scenario_to_dict
from contiplan.pipeline import plan_scenario, track_scenario


def with_planner_table(**table):
    doc = scenario_to_dict(load_scenario("paper-single"))
    doc["planner"] = table
    return scenario_from_dict(doc)


def test_precedence_is_arguments_then_the_table_then_defaults():
    scenario = with_planner_table(name="apf-traverse", seed=4, step=0.02)
    from_table = plan_scenario(scenario)
    assert from_table.planner == "apf-traverse" and from_table.seed == 4
    assert from_table.options.step == 0.02
    overridden = plan_scenario(scenario, seed=7, overrides={"step": 0.03})
    assert overridden.seed == 7 and overridden.options.step == 0.03
    # the table's options belong to the table's planner
    other = plan_scenario(scenario, "bas-apf")
    assert other.planner == "bas-apf" and other.seed == 4


@pytest.mark.parametrize("seed", [-1, 1.5, True])
def test_a_bad_seed_names_the_field(seed):
    with pytest.raises(InputError) as err:
        plan_scenario(load_scenario("paper-single"), seed=seed)
    assert err.value.field == "seed"


def test_an_outcome_is_a_verified_trajectory_from_the_start_to_the_goal():
    outcome = plan_scenario(load_scenario("paper-double"), seed=1)
    assert outcome.reached and outcome.trajectory_clear
    assert outcome.smoothing_time_s > 0
    # the total is the wall time of all of it: more than planning and smoothing (building
    # the problem and checking the planner's path are outside both)
    assert outcome.total_time_s > outcome.result.planning_time_s + outcome.smoothing_time_s
    trajectory = outcome.trajectory
    np.testing.assert_allclose(trajectory.angles(0.0), outcome.problem.start, atol=1e-12)
    end = tip(outcome.problem.robot, trajectory.angles(trajectory.duration))
    assert np.linalg.norm(end - outcome.problem.goal) <= outcome.problem.tolerance
    for at in (0.0, trajectory.duration):
        np.testing.assert_allclose(trajectory.velocity(at), 0.0, atol=1e-9)


def test_no_tracking_table_no_tracking():
    doc = scenario_to_dict(load_scenario("paper-single"))
    del doc["tracking"]
    assert track_scenario(plan_scenario(scenario_from_dict(doc))) is None


def test_a_saved_plan_reads_back_as_the_same_trajectory(tmp_path):
    outcome = plan_scenario(load_scenario("paper-single"), seed=2)
    record = plan_record(outcome)
    path = tmp_path / "plan.json"
    path.write_text(record_json(record))
    scenario, back, trajectory = read_plan(path)
    assert back == saved(record) and scenario.name == "paper-single"
    t = np.linspace(0.0, outcome.trajectory.duration, 301)
    np.testing.assert_array_equal(trajectory.angles(t), outcome.trajectory.angles(t))
    np.testing.assert_array_equal(trajectory_of(record).angles(t), trajectory.angles(t))
    assert json.loads(path.read_text())["status"] == "reached"
