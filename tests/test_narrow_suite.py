"""The narrow-passage suite: solvable by construction, within 0.3-2 mm of its witness."""

from __future__ import annotations

import numpy as np
import pytest

from contiplan.bench.narrow_suites import (
    NARROW_SUITES,
    draw_narrow,
    narrow_suite,
    witness_clearance,
)
from contiplan.io.scenario_files import scenario_to_dict
from contiplan.planning.dense_check import path_clearance
from contiplan.planning.problem import Problem
from tests.checks import assert_same_data


@pytest.fixture(scope="module")
def shipped():
    return narrow_suite("narrow-100")


def test_the_shipped_suite_is_what_its_definition_draws(shipped):
    spec, count, _ = NARROW_SUITES["narrow-100"]
    assert len(shipped) == count
    for made, kept in zip(draw_narrow("narrow-100", 2), shipped[:2], strict=True):
        assert_same_data(scenario_to_dict(made), scenario_to_dict(kept), atol=1e-6,
                         where=made.name)  # fmt: skip
    for s in shipped:
        assert spec.obstacles[0] <= len(s.scene.shapes) <= spec.obstacles[1]
        assert s.robot.n_segments in spec.segments


def test_every_witness_is_certified_and_passes_within_two_millimetres(shipped):
    """The straight motion to goal.angles clears every obstacle by 0.3-2 mm (each obstacle
    was placed at its own drawn gap), and the certified check proves it free."""
    spec = NARROW_SUITES["narrow-100"][0]
    for s in shipped:
        problem = Problem.from_scenario(s)
        witness = np.stack([np.asarray(s.start), np.asarray(s.goal.angles)])
        assert problem.path_is_free(witness), s.name
        clearance = witness_clearance(s)
        assert spec.gap[0] - 0.01 <= clearance <= spec.gap[1] + 0.01, (s.name, clearance)


def test_a_dense_independent_check_agrees_on_the_witnesses(shipped):
    """Dense numpy sampling of the body along the witness (no kernel, no closed form) finds
    no clearance below the certified one, and comes close to it."""
    for s in shipped[:10]:
        witness = np.stack([np.asarray(s.start), np.asarray(s.goal.angles)])
        dense = path_clearance(s.robot, s.scene, witness)
        assert dense >= witness_clearance(s) - 0.01, s.name
        assert dense <= witness_clearance(s) + 1.0, s.name


def test_bas_apf_reaches_the_first_scenarios_with_verified_trajectories(shipped):
    from contiplan.pipeline import plan_scenario

    reached = sum(plan_scenario(s, "bas-apf", 0).reached for s in shipped[:10])
    assert reached >= 9
