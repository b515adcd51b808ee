"""The compiled model crosses into compiled code as plain nested tuples (``wire``) and is read
back with its classes (``model_of``): the same values, field by field."""

from __future__ import annotations

import numpy as np
import pytest

from contiplan import load_scenario
from contiplan.dynamic.spacetime_check import SpaceTime, Timed, timed_of
from contiplan.kernels.model import Model, model_of, wire
from contiplan.planning.problem import Problem


def _same(a, b, where="model"):
    """a and b hold the same values in the same named fields, recursively."""
    if isinstance(a, tuple):
        assert type(a) is type(b), where
        for name in a._fields:
            _same(getattr(a, name), getattr(b, name), f"{where}.{name}")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and np.array_equal(a, b), where
    else:
        assert type(a) is type(b) and a == b, where


def test_wire_is_plain_tuples_of_the_same_leaves():
    model = Problem.from_scenario(load_scenario("shelf")).kernel.model
    wired = wire(model)

    def plain(value):
        return type(value) is tuple and all(plain(v) for v in value if isinstance(v, tuple))

    assert plain(wired)
    assert len(wired) == len(Model._fields)
    assert wired[Model._fields.index("gains")] == tuple(model.gains)


@pytest.mark.parametrize("name", ["paper-double", "shelf", "vessel"])
def test_model_of_reads_back_every_field(name):
    kernel = Problem.from_scenario(load_scenario(name)).kernel
    _same(kernel.model, model_of(kernel.wired))


def test_the_timed_model_reads_back_every_field():
    scenario = load_scenario("paper-double")
    check = SpaceTime.from_scene(scenario.robot, scenario.scene)
    back = timed_of(check._wired)
    assert isinstance(back, Timed)
    for name in Timed._fields:
        wired = check._wired[Timed._fields.index(name)]
        part = getattr(back, name)
        assert [type(v) for v in wired] == [type(v) for v in part], name
        for a, b in zip(wired, part, strict=True):
            assert np.array_equal(a, b) if isinstance(a, np.ndarray) else a == b


@pytest.mark.parametrize("n", [1, 2, 7, 300])
def test_a_batch_is_each_configuration_evaluated_alone(n):
    """The batch's rows, split among threads, are the one-configuration evaluation's floats."""
    problem = Problem.from_scenario(load_scenario("shelf"))
    rng = np.random.default_rng(n)
    qs = rng.uniform(problem.lower, problem.upper, (n, problem.robot.dof))
    batch = problem.kernel.evaluate_batch(qs)
    alone = np.array([problem.kernel.evaluate(q) for q in qs])
    np.testing.assert_array_equal(batch, alone)
