"""Records are written by orjson when they can be: the text must hold exactly the document
the walk of ``jsonable`` gives (same keys in the same order, same types, every float the
same number), on one line without spaces."""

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
    _assert_same_document(dumps(value), value)


def _assert_same_document(text, value):
    """``text`` is one line and, read back and written by Python's encoder, the
    very text of ``jsonable(value)`` (a float written in another spelling reads back as
    the same number; an int written for a float, or a reordered key, would show)."""
    assert "\n" not in text
    assert json.dumps(json.loads(text)) == json.dumps(jsonable(value), allow_nan=False)


def test_a_plan_record_is_written_the_same_both_ways(plan_path):
    record = json.loads(plan_path.read_text())
    record["min_clearance_mm"] = float("inf")
    _assert_same_document(dumps(record), record)
    record["min_clearance_mm"] = 1.5
    _assert_same_document(dumps(record), record)
    record["iterations"] = 2**70  # beyond orjson: the walk of jsonable
    _assert_same_document(dumps(record), record)
