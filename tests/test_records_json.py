"""Records are written by the C JSON encoder when they can be: the text must be exactly
what the walk of ``jsonable`` gives."""

from __future__ import annotations

import json

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from contiplan.io.records import dumps, jsonable

NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(10**20), 10**20),
    st.booleans(),
    st.none(),
    st.text(max_size=4),
)
ARRAYS = st.builds(lambda v: np.asarray(v, dtype=float), st.lists(st.floats(width=64), max_size=6))
SCALARS = st.one_of(
    st.builds(np.float64, st.floats()),
    st.builds(np.int64, st.integers(-99, 99)),
    st.builds(np.bool_, st.booleans()),
)
VALUES = st.recursive(
    st.one_of(NUMBERS, ARRAYS, SCALARS),
    lambda inner: st.one_of(
        st.lists(inner, max_size=4),
        st.tuples(inner, inner),
        st.dictionaries(st.text(max_size=4), inner, max_size=4),
    ),
    max_leaves=20,
)


@settings(max_examples=300)
@given(VALUES)
def test_dumps_writes_what_jsonable_gives(value):
    assert dumps(value) == json.dumps(jsonable(value), allow_nan=False)


def test_a_plan_record_is_written_the_same_both_ways(plan_path):
    record = json.loads(plan_path.read_text())
    record["min_clearance_mm"] = float("inf")  # the slow walk, for the non-finite number
    assert dumps(record) == json.dumps(jsonable(record), allow_nan=False)
    record["min_clearance_mm"] = 1.5
    assert dumps(record) == json.dumps(jsonable(record), allow_nan=False)
