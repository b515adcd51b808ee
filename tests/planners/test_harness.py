"""The compiled planners' harness: one set of state slots and status codes, options crossing
as named records of fixed types, the loop run in chunks until its status is set."""

from __future__ import annotations

from typing import get_type_hints

import numpy as np
import pytest

from contiplan import load_scenario
from contiplan.planning.planners import apf_traverse, bas_apf, harness, rrt_connect
from contiplan.planning.problem import Problem

#: Each compiled planner's own state slots and its state's length.
OWN_SLOTS = {
    "bas-apf": ((bas_apf._N, bas_apf._SINCE, bas_apf._ESCAPES, bas_apf._BEST,
                 bas_apf._ESCAPING), harness.OWN + 5),
    "rrt-connect": ((rrt_connect._SIZE, rrt_connect._SIZE + 1, rrt_connect._MET,
                     rrt_connect._MET + 1), harness.OWN + 4),
    "apf-traverse": ((apf_traverse._N, apf_traverse._HALVED), harness.OWN + 2),
}  # fmt: skip


@pytest.mark.parametrize("name", sorted(OWN_SLOTS))
def test_a_planners_own_slots_follow_the_shared_ones(name):
    slots, length = OWN_SLOTS[name]
    shared = {harness.STATUS, harness.ITERATIONS}
    assert len(shared) == harness.OWN and max(shared) < harness.OWN
    assert len(set(slots)) == len(slots)
    assert min(slots) >= harness.OWN and max(slots) < length


def test_status_codes_are_distinct_and_a_new_state_is_running():
    codes = [harness.RUNNING, harness.REACHED, harness.LOCAL_MINIMUM, harness.ITERATION_LIMIT,
             harness.TREE_FULL]  # fmt: skip
    assert len(set(codes)) == len(codes)
    state = harness.new_state(harness.OWN + 3)
    assert state.dtype == np.int64 and state.shape == (harness.OWN + 3,)
    assert state[harness.STATUS] == harness.RUNNING and state[harness.ITERATIONS] == 0
    with pytest.raises(ValueError):
        harness.new_state(harness.OWN - 1)


def test_run_compiled_loads_with_an_empty_chunk_then_runs_until_the_status_is_set():
    state = harness.new_state(harness.OWN)
    chunks: list[int] = []

    def loop(state, total, chunk):  # stands for a compiled loop: resumes from state
        chunks.append(chunk)
        done = min(state[harness.ITERATIONS] + chunk, total)
        state[harness.ITERATIONS] = done
        if done == total:
            state[harness.STATUS] = harness.REACHED

    harness.run_compiled(loop, (state, 100), state, time_limit=10.0)
    assert chunks[0] == 0
    assert state[harness.ITERATIONS] == 100 and state[harness.STATUS] == harness.REACHED
    assert sum(chunks) >= 100


@pytest.fixture(scope="module")
def problem() -> Problem:
    return Problem.from_scenario(load_scenario("paper-single"))


def test_options_cross_as_records_of_fixed_types(problem):
    """Whole numbers given for float options (and the reverse) give the same record types,
    so that numba compiles each loop once whatever Python numbers the options hold."""
    records = [
        (bas_apf._search(bas_apf.BasApfOptions(step0=1, a1=10, a2=1), problem),
         bas_apf._search(bas_apf.BasApfOptions(), problem)),
        (rrt_connect._trees(rrt_connect.RrtConnectOptions(step=1), problem),
         rrt_connect._trees(rrt_connect.RrtConnectOptions(), problem)),
        (apf_traverse._walk(apf_traverse.TraverseOptions(step=1), problem),
         apf_traverse._walk(apf_traverse.TraverseOptions(), problem)),
    ]  # fmt: skip
    for given, default in records:
        assert [type(v) for v in given] == [type(v) for v in default]
        assert [type(v) for v in default] == list(get_type_hints(type(default)).values())


def test_the_search_record_takes_each_option_by_name(problem):
    options = bas_apf.BasApfOptions(step0=0.3, a1=7.0, a2=0.5, t_max=11, max_iterations=99,
                                    halvings=2, patience=13, escape_steps=17, max_escapes=3,
                                    posture_weight=0.25, terminal_distance=42.0)  # fmt: skip
    search = bas_apf._search(options, problem)
    for name in ("step0", "a1", "a2", "t_max", "halvings", "patience", "escape_steps",
                 "max_escapes", "posture_weight", "terminal_distance"):  # fmt: skip
        assert getattr(search, name) == getattr(options, name), name
    assert (search.tol, search.res) == (problem.tolerance, problem.resolution)
    assert search.budget == 99 and search.paper is False
    paper = bas_apf._search(bas_apf.BasApfOptions(mode="paper", t_max=11), problem)
    assert paper.paper is True and paper.budget == 22 and paper.terminal_distance == 0.0
