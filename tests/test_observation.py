"""Observations of moving obstacles from outside: parsing and its drop kinds, the UDP and
line feeds end to end, the feed spec of ``--observations``, and the tracker's clock,
velocity estimate and prediction."""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import socket
import sys
import time
from collections.abc import Sequence

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from contiplan.dynamic.feeds import _LONG, LineFeed, UdpFeed, _Framer, open_feed
from contiplan.dynamic.observations import (
    KINDS,
    MALFORMED,
    MAX_MESSAGE,
    NON_FINITE,
    OUT_OF_ORDER,
    OVERSIZED,
    UNKNOWN_ID,
    DropCounts,
    Dropped,
    Observation,
    parse_observation,
)
from contiplan.dynamic.tracker import Tracker
from contiplan.errors import InputError

M = 3  # obstacles in the scenario of these tests
DEADLINE = 2.0  # [s] the longest a test waits for asynchronous delivery


def message(
    t: object = 1.25, id: object = 2, center: Sequence[object] = (150.0, -80.0, 420.0), **extra
) -> bytes:
    return json.dumps({"t": t, "id": id, "center": list(center), **extra}).encode()


def kind_of(raw: bytes | str, n: int = M, max_bytes: int = MAX_MESSAGE) -> str | None:
    """The drop kind of ``raw``, or None when it parses."""
    try:
        parse_observation(raw, n, max_bytes)
    except Dropped as dropped:
        assert dropped.kind in KINDS
        return dropped.kind
    return None


def poll_until(feed, done, deadline: float = DEADLINE) -> list[Observation]:
    """Poll ``feed`` until ``done(observations)`` or the deadline; everything polled."""
    got: list[Observation] = []
    end = time.monotonic() + deadline
    while True:
        got += feed.poll()
        if done(got) or time.monotonic() > end:
            return got
        time.sleep(0.005)


# --- parsing -------------------------------------------------------------------------------

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
observations = st.builds(
    Observation,
    t=st.floats(min_value=0.0, max_value=1e9, allow_nan=False),
    id=st.integers(0, M - 1),
    center=st.tuples(finite, finite, finite),
)


@given(observations, st.booleans(), st.booleans())
def test_a_valid_message_comes_back_equal(obs, as_text, extra_keys):
    extra = {"radius": 20.0, "frame": "base", "nested": {"a": [1, None]}} if extra_keys else {}
    raw = message(obs.t, obs.id, obs.center, **extra)
    assert parse_observation(raw.decode() if as_text else raw, M) == obs


def test_integers_are_numbers_and_whitespace_around_is_allowed():
    obs = parse_observation(b'  {"t": 2, "id": 0, "center": [1, -2, 3]}\r\n', M)
    assert obs == Observation(2.0, 0, (1.0, -2.0, 3.0))
    assert isinstance(obs.t, float) and all(isinstance(c, float) for c in obs.center)


BAD = [
    # not JSON / not an object
    (b"", MALFORMED),
    (b"hello", MALFORMED),
    (b'{"t": 1, "id": 0, "center": [1, 2, 3]', MALFORMED),
    (b'{"t": 1, "id": 0, "center": [1, 2, 3]} {}', MALFORMED),
    (b"[1.0, 0, [1, 2, 3]]", MALFORMED),
    (b"null", MALFORMED),
    (b"\xff\xfe{}", MALFORMED),
    ('\ufeff{"t": 1, "id": 0, "center": [1, 2, 3]}', MALFORMED),
    # keys missing, duplicated or of the wrong type
    (b'{"id": 0, "center": [1, 2, 3]}', MALFORMED),
    (b'{"t": 1, "center": [1, 2, 3]}', MALFORMED),
    (b'{"t": 1, "id": 0}', MALFORMED),
    (b'{"t": 1, "t": 2, "id": 0, "center": [1, 2, 3]}', MALFORMED),
    (message(t="1"), MALFORMED),
    (message(t=None), MALFORMED),
    (message(t=True), MALFORMED),
    (message(id="2"), MALFORMED),
    (message(id=1.0), MALFORMED),
    (message(id=True), MALFORMED),
    (message(id=None), MALFORMED),
    (message(center=(1.0, 2.0)), MALFORMED),
    (message(center=(1.0, 2.0, 3.0, 4.0)), MALFORMED),
    (message(center=(1.0, "2", 3.0)), MALFORMED),
    (message(center=(1.0, False, 3.0)), MALFORMED),
    (message(center=([1.0], 2.0, 3.0)), MALFORMED),
    (b'{"t": 1, "id": 0, "center": {"x": 1, "y": 2, "z": 3}}', MALFORMED),
    (b'{"t": 1, "id": 0, "center": "1 2 3"}', MALFORMED),
    (message(t=-0.5), MALFORMED),
    # ids outside the scenario
    (message(id=M), UNKNOWN_ID),
    (message(id=-1), UNKNOWN_ID),
    (message(id=10**30), UNKNOWN_ID),
    # not finite, including the tokens Python's json accepts
    (b'{"t": NaN, "id": 0, "center": [1, 2, 3]}', NON_FINITE),
    (b'{"t": Infinity, "id": 0, "center": [1, 2, 3]}', NON_FINITE),
    (b'{"t": 1, "id": 0, "center": [1, -Infinity, 3]}', NON_FINITE),
    (b'{"t": 1, "id": 0, "center": [1, 2, NaN]}', NON_FINITE),
    (b'{"t": 1e999, "id": 0, "center": [1, 2, 3]}', NON_FINITE),
    (b'{"t": 1, "id": 0, "center": [1, -1e400, 3]}', NON_FINITE),
    (b'{"t": 1' + b"0" * 400 + b', "id": 0, "center": [1, 2, 3]}', NON_FINITE),
    (b'{"t": 1, "id": 0, "center": [1, 2, 3], "radius": NaN}', NON_FINITE),
    # too long, whatever it holds
    (b"x" * (MAX_MESSAGE + 1), OVERSIZED),
    (message(extra="a" * MAX_MESSAGE), OVERSIZED),
    ("é" * (MAX_MESSAGE // 2 + 1), OVERSIZED),  # 2 bytes a character in UTF-8
]


@pytest.mark.parametrize("raw, kind", BAD, ids=[f"{i}-{k}" for i, (_, k) in enumerate(BAD)])
def test_each_bad_message_is_dropped_with_its_kind(raw, kind):
    assert kind_of(raw) == kind


def test_the_size_limit_is_checked_before_parsing_and_is_inclusive():
    good = message(t=1.0, id=0)
    exact = good + b" " * (64 - len(good))
    assert len(exact) == 64
    assert kind_of(exact, max_bytes=64) is None
    assert kind_of(exact + b" ", max_bytes=64) == OVERSIZED
    # a message both too long and malformed is oversized: it is never parsed
    assert kind_of(b"{" * 65, max_bytes=64) == OVERSIZED


def test_deep_nesting_is_malformed_not_a_crash():
    assert kind_of(b"[" * 50_000, max_bytes=100_000) == MALFORMED
    assert kind_of(b'{"a":' * 20_000 + b"1" + b"}" * 20_000, max_bytes=200_000) == MALFORMED


def test_dropped_is_internal_not_an_input_error():
    assert not issubclass(Dropped, InputError)
    with pytest.raises(Dropped) as caught:
        parse_observation(b"x" * 5000, M)
    assert caught.value.kind == OVERSIZED
    assert len(str(caught.value)) < 200


def test_bad_arguments_to_parse_are_input_errors():
    for n in (0, -1, 1.5, True):
        with pytest.raises(InputError, match="n_obstacles"):
            parse_observation(message(), n)
    with pytest.raises(InputError, match="max_bytes"):
        parse_observation(message(), M, 0)


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4)
    ),  # fmt: skip
    max_leaves=12,
)
field_values = json_values | st.integers(-2, M + 1) | st.lists(json_values, min_size=3, max_size=3)


def oracle(value: object) -> bool:
    """Whether a decoded JSON value is a valid observation, checked independently."""

    def number(x: object) -> bool:
        try:
            return type(x) in (int, float) and math.isfinite(float(x))  # type: ignore[arg-type]
        except OverflowError:
            return False

    def any_non_finite(x: object) -> bool:
        if isinstance(x, float):
            return not math.isfinite(x)
        if isinstance(x, list):
            return any(any_non_finite(v) for v in x)
        if isinstance(x, dict):
            return any(any_non_finite(v) for v in x.values())
        return False

    if type(value) is not dict or not {"t", "id", "center"} <= value.keys():
        return False
    if any_non_finite(value):  # NaN / Infinity tokens are refused anywhere in the text
        return False
    t, index, center = value["t"], value["id"], value["center"]
    return (
        number(t)
        and t >= 0
        and type(index) is int
        and 0 <= index < M
        and type(center) is list
        and len(center) == 3
        and all(number(c) for c in center)
    )


def check(raw: bytes | str) -> Observation | None:
    """Parse ``raw``; only Dropped may escape, and an accepted one satisfies the format."""
    try:
        obs = parse_observation(raw, M)
    except Dropped as dropped:
        assert dropped.kind in KINDS
        return None
    assert 0 <= obs.id < M and math.isfinite(obs.t) and obs.t >= 0
    assert len(obs.center) == 3 and all(math.isfinite(c) for c in obs.center)
    return obs


@given(st.binary(max_size=2 * MAX_MESSAGE))
def test_arbitrary_bytes_never_raise_anything_but_dropped(raw):
    check(raw)


@given(st.text(max_size=200))
def test_arbitrary_text_never_raises_anything_but_dropped(raw):
    check(raw)


@given(json_values | st.fixed_dictionaries({"t": field_values, "id": field_values,
                                            "center": field_values}))  # fmt: skip
def test_arbitrary_json_is_accepted_exactly_when_it_is_an_observation(value):
    raw = json.dumps(value, allow_nan=True)
    obs = check(raw)
    valid = len(raw.encode()) <= MAX_MESSAGE and oracle(value)
    assert (obs is not None) == valid
    if obs is not None:
        assert obs == Observation(value["t"], value["id"], tuple(value["center"]))


@given(observations, st.data())
def test_mutated_valid_messages_never_raise_anything_but_dropped(obs, data):
    raw = bytearray(message(obs.t, obs.id, obs.center))
    for _ in range(data.draw(st.integers(1, 4))):
        at = data.draw(st.integers(0, len(raw)))
        action = data.draw(st.sampled_from(["insert", "delete", "replace"]))
        byte = data.draw(st.integers(0, 255))
        if action == "insert":
            raw[at:at] = bytes([byte])
        elif at < len(raw):
            raw[at : at + 1] = b"" if action == "delete" else bytes([byte])
    check(bytes(raw))


def test_observation_validates_its_own_fields():
    assert Observation(1, 0, [1, 2, 3]).center == (1.0, 2.0, 3.0)
    for t, index, center in [
        (-1.0, 0, (0, 0, 0)),
        (math.nan, 0, (0, 0, 0)),
        (1.0, -1, (0, 0, 0)),
        (1.0, True, (0, 0, 0)),
        (1.0, 0, (0, 0)),
        (1.0, 0, (0, math.inf, 0)),
        (1.0, 0, "123"),
    ]:
        with pytest.raises(InputError):
            Observation(t, index, center)


# --- drop counts ---------------------------------------------------------------------------


def test_drop_counts_count_by_kind_and_serialise_as_plain_keys():
    drops = DropCounts()
    for kind, n in zip(KINDS, (1, 2, 3, 4, 5), strict=True):
        drops.record(kind, n)
    assert drops.as_dict() == {
        "malformed": 1,
        "oversized": 2,
        "unknown_id": 3,
        "non_finite": 4,
        "out_of_order": 5,
    }
    assert drops.total == 15
    assert json.loads(json.dumps(drops.as_dict())) == drops.as_dict()
    assert (drops + drops).total == 30 and drops.total == 15
    with pytest.raises(InputError, match="kind"):
        drops.record("late")


# --- the UDP feed --------------------------------------------------------------------------


@contextlib.contextmanager
def sender(feed: UdpFeed):
    family = socket.AF_INET6 if ":" in feed.address[0] else socket.AF_INET
    with socket.socket(family, socket.SOCK_DGRAM) as sock:
        yield lambda data: sock.sendto(data, feed.address)


def test_the_udp_feed_binds_loopback_by_default_and_is_live():
    with UdpFeed(n_obstacles=M) as feed:
        assert feed.address[0] == "127.0.0.1"
        assert feed.address[1] > 0
        assert feed.live is True
        assert feed.poll() == []  # nothing sent: returns at once, empty


def test_the_udp_feed_keeps_the_good_and_counts_the_bad():
    goods = [Observation(0.1 * i, i % M, (float(i), -1.0, 2.5)) for i in range(6)]
    bad = {
        MALFORMED: [b"not json", b'{"t": 1, "id": 0}', b"", b"[1, 2, 3]"],
        OVERSIZED: [message(extra="x" * 5000), b" " * (MAX_MESSAGE + 1)],
        UNKNOWN_ID: [message(id=M), message(id=-3)],
        NON_FINITE: [b'{"t": NaN, "id": 0, "center": [1, 2, 3]}'],
    }
    with UdpFeed(n_obstacles=M) as feed, sender(feed) as send:
        bad_iter = [raw for raws in bad.values() for raw in raws]
        for i, obs in enumerate(goods):
            send(message(obs.t, obs.id, obs.center, radius=20.0))
            if i < len(bad_iter):
                send(bad_iter[i])
        for raw in bad_iter[len(goods) :]:
            send(raw)
        n_bad = len(bad_iter)
        got = poll_until(feed, lambda g: len(g) >= len(goods) and feed.drops.total >= n_bad)
        assert got == goods  # in arrival order
        assert feed.drops.as_dict() == {
            "malformed": len(bad[MALFORMED]),
            "oversized": len(bad[OVERSIZED]),
            "unknown_id": len(bad[UNKNOWN_ID]),
            "non_finite": len(bad[NON_FINITE]),
            "out_of_order": 0,
        }
        assert feed.last_drop is not None
        assert feed.poll() == []


def test_a_datagram_may_hold_several_lines():
    goods = [Observation(1.0, 0, (1.0, 2.0, 3.0)), Observation(1.5, 1, (4.0, 5.0, 6.0))]
    with UdpFeed(n_obstacles=M) as feed, sender(feed) as send:
        lines = [message(o.t, o.id, o.center) for o in goods]
        send(lines[0] + b"\n" + b"garbage\n\n" + lines[1] + b"\n")
        got = poll_until(feed, lambda g: len(g) >= 2)
        assert got == goods
        assert feed.drops.as_dict()[MALFORMED] == 1 and feed.drops.total == 1


def test_the_size_limit_of_a_datagram_is_inclusive():
    with UdpFeed(n_obstacles=M, max_bytes=100) as feed, sender(feed) as send:
        good = message(t=1.0, id=0)
        send(good + b" " * (100 - len(good)))
        send(good + b" " * (101 - len(good)))
        got = poll_until(feed, lambda g: len(g) >= 1 and feed.drops.total >= 1)
        assert got == [Observation(1.0, 0, (150.0, -80.0, 420.0))]
        assert feed.drops.oversized == 1 and feed.drops.total == 1


def test_a_closed_udp_feed_returns_nothing():
    feed = UdpFeed(n_obstacles=M)
    feed.close()
    feed.close()
    assert feed.poll() == []


@pytest.mark.parametrize("host, port", [("", 0), (" 127.0.0.1", 0), ("127.0.0.1", -1),
                                        ("127.0.0.1", 70000), ("127.0.0.1", True),
                                        ("no such host.invalid", 0)])  # fmt: skip
def test_bad_udp_addresses_are_input_errors(host, port):
    with pytest.raises(InputError):
        UdpFeed(host, port, n_obstacles=M)


def test_a_port_in_use_is_an_input_error():
    with UdpFeed(n_obstacles=M) as feed:
        with pytest.raises(InputError, match="cannot bind"):
            UdpFeed("127.0.0.1", feed.address[1], n_obstacles=M)
        with pytest.raises(InputError, match="--observations"):
            open_feed(f"udp://127.0.0.1:{feed.address[1]}", M)


# --- the line feed -------------------------------------------------------------------------


def test_a_line_feed_replays_a_recording(tmp_path):
    goods = [Observation(0.5 * i, i % M, (1.0 * i, 2.0, 3.0)) for i in range(5)]
    lines = [message(o.t, o.id, o.center, frame="base") for o in goods]
    body = [
        lines[0],
        b"",  # blank lines are skipped, not counted
        b"   ",
        lines[1],
        b"{broken",
        lines[2] + b"\r",
        b'{"t": 1, "id": 0, "center": [1, 2, 3], "pad": "' + b"x" * 5000 + b'"}',
        message(id=7),
        lines[3],
        lines[4],  # the last line has no newline
    ]
    path = tmp_path / "run.jsonl"
    path.write_bytes(b"\n".join(body))
    feed = open_feed(str(path), M)
    assert isinstance(feed, LineFeed) and feed.live is False
    with feed:
        got = poll_until(feed, lambda g: feed.exhausted)
        assert feed.exhausted and feed.error is None
        assert got == goods
        assert feed.drops.as_dict() == {
            "malformed": 1,
            "oversized": 1,
            "unknown_id": 1,
            "non_finite": 0,
            "out_of_order": 0,
        }
        assert feed.poll() == []
    assert feed._stream.closed  # the feed opened it, the feed closed it


def test_poll_returns_at_once_on_an_empty_pipe_and_delivers_lines_later():
    read_end, write_end = os.pipe()
    reader = os.fdopen(read_end, "rb")
    try:
        with LineFeed(reader, M) as feed:
            assert feed.poll() == []  # nothing written: poll does not wait
            assert feed.poll() == []
            first = message(t=1.0, id=0)
            os.write(write_end, first[:10])  # half a line: nothing yet
            assert feed.poll() == []
            os.write(write_end, first[10:] + b"\n" + message(t=2.0, id=1) + b"\n")
            got = poll_until(feed, lambda g: len(g) >= 2)
            assert [(o.t, o.id) for o in got] == [(1.0, 0), (2.0, 1)]
            assert not feed.exhausted
            os.write(write_end, b"x" * 3000)  # an over-long line, never finished by a newline
            os.close(write_end)
            write_end = -1
            assert poll_until(feed, lambda g: feed.exhausted) == []
            assert feed.drops.as_dict() == {**DropCounts().as_dict(), "oversized": 1}
    finally:
        if write_end >= 0:
            os.close(write_end)
        reader.close()


def test_closing_a_line_feed_stops_its_reader_while_the_writer_is_silent():
    read_end, write_end = os.pipe()
    reader = os.fdopen(read_end, "rb")
    try:
        feed = LineFeed(reader, M, owns_stream=True)
        feed.close()
        assert not feed._thread.is_alive()
        assert reader.closed
        assert feed.poll() == []
    finally:
        os.close(write_end)
        reader.close()


def test_a_line_feed_over_a_stream_without_a_descriptor():
    goods = [Observation(float(i), 0, (0.0, 0.0, float(i))) for i in range(3)]
    data = b"\n".join([message(o.t, o.id, o.center) for o in goods] + [b"y" * 200, b"z"])
    with LineFeed(io.BytesIO(data), M, max_bytes=100) as feed:
        got = poll_until(feed, lambda g: feed.exhausted)
        assert got == goods
        assert feed.drops.oversized == 1 and feed.drops.malformed == 1


def test_stdin_is_read_as_a_line_feed(monkeypatch):
    read_end, write_end = os.pipe()
    stdin = os.fdopen(read_end, "r")
    monkeypatch.setattr(sys, "stdin", stdin)
    try:
        with open_feed("-", M) as feed:
            assert isinstance(feed, LineFeed)
            os.write(write_end, message(t=3.0, id=2) + b"\n")
            os.close(write_end)
            write_end = -1
            got = poll_until(feed, lambda g: feed.exhausted)
            assert [(o.t, o.id) for o in got] == [(3.0, 2)]
        assert not stdin.closed  # stdin is not the feed's to close
    finally:
        if write_end >= 0:
            os.close(write_end)
        stdin.close()


@given(st.lists(st.binary(max_size=12).map(lambda b: b.replace(b"\n", b"")), max_size=8),
       st.booleans(), st.data())  # fmt: skip
def test_lines_are_cut_the_same_however_the_bytes_arrive(lines, final_newline, data):
    max_bytes = 6
    stream = b"\n".join(lines) + (b"\n" if final_newline and lines else b"")
    expected = [line if len(line) <= max_bytes else _LONG for line in lines]
    if lines and not final_newline and (lines[-1] == b""):
        expected.pop()  # an empty tail after the last newline is no line
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=6)))
    framer = _Framer(max_bytes)
    got: list[object] = []
    for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True):
        got += framer.feed(stream[a:b])
        assert len(framer.pending) <= max_bytes
    got += framer.finish()
    assert got == expected


# --- the spec of --observations ------------------------------------------------------------


def test_a_udp_spec_opens_a_live_feed():
    with open_feed("udp://127.0.0.1:0", M) as feed:
        assert isinstance(feed, UdpFeed) and feed.live
        assert feed.address[0] == "127.0.0.1" and feed.address[1] > 0


@pytest.mark.parametrize(
    "spec",
    [
        "",
        "udp://",
        "udp://:5000",
        "udp://127.0.0.1",
        "udp://127.0.0.1:",
        "udp://127.0.0.1:abc",
        "udp://127.0.0.1:70000",
        "udp://127.0.0.1:-1",
        "udp://127.0.0.1:+5",
        "udp://127.0.0.1: 5",
        "udp://127.0.0.1:5/x",
        "udp://a b:5",
        "udp://::1:5000",
        "udp://[::1:5000",
        "tcp://127.0.0.1:5000",
    ],
)
def test_bad_specs_name_the_flag(spec):
    with pytest.raises(InputError, match="--observations") as caught:
        open_feed(spec, M)
    assert caught.value.field == "--observations" and caught.value.value == spec


def test_a_missing_recording_names_its_path(tmp_path):
    path = str(tmp_path / "nowhere.jsonl")
    with pytest.raises(InputError, match="--observations") as caught:
        open_feed(path, M)
    assert path in str(caught.value) and "no such file" in str(caught.value)
    with pytest.raises(InputError, match="directory"):
        open_feed(str(tmp_path), M)


# --- the tracker ---------------------------------------------------------------------------


@pytest.mark.parametrize("n, stale_after", [(0, 1.0), (-1, 1.0), (1.5, 1.0), (True, 1.0),
                                            (2, 0.0), (2, -1.0), (2, math.nan), (2, math.inf),
                                            (2, True), (2, "1")])  # fmt: skip
def test_tracker_arguments_are_validated(n, stale_after):
    with pytest.raises(InputError):
        Tracker(n, stale_after)


def test_out_of_order_and_repeated_times_are_dropped_and_counted():
    tracker = Tracker(2, 1.0)
    tracker.advance(10.0)
    assert tracker.add(Observation(1.0, 0, (0, 0, 0)))
    assert not tracker.add(Observation(1.0, 0, (5, 5, 5)))  # same t
    assert not tracker.add(Observation(0.5, 0, (5, 5, 5)))  # older
    assert tracker.add(Observation(0.5, 1, (5, 5, 5)))  # another obstacle has its own order
    assert tracker.out_of_order == 2
    np.testing.assert_array_equal(tracker.position(0, 1.0), [0.0, 0.0, 0.0])
    drops = DropCounts()
    drops.record(OUT_OF_ORDER, tracker.out_of_order)
    assert drops.as_dict()["out_of_order"] == 2


@given(
    st.tuples(*[st.floats(-1e6, 1e6)] * 3),
    st.tuples(*[st.floats(-1e4, 1e4)] * 3),
    st.lists(st.integers(0, 400), min_size=2, max_size=8, unique=True),
    st.floats(0.0, 200.0),
)
def test_the_velocity_of_a_constant_velocity_obstacle_is_exact(c0, v, ticks, t_query):
    c0, v = np.array(c0), np.array(v)
    times = sorted(0.25 * k for k in ticks)
    tracker = Tracker(1, 1.0)
    tracker.advance(max(times))
    for t in times:
        assert tracker.add(Observation(t, 0, tuple(c0 + v * t)))
    scale = 1.0 + np.abs(c0).max() + np.abs(v).max() * 200.0
    np.testing.assert_allclose(tracker.velocity(0), v, rtol=1e-9, atol=1e-9 * scale)
    np.testing.assert_allclose(tracker.position(0, t_query), c0 + v * t_query,
                               rtol=1e-9, atol=1e-9 * scale)  # fmt: skip


def test_velocity_is_zero_until_two_observations():
    tracker = Tracker(1, 1.0)
    np.testing.assert_array_equal(tracker.velocity(0), [0.0, 0.0, 0.0])
    tracker.add(Observation(0.0, 0, (1, 2, 3)))
    np.testing.assert_array_equal(tracker.velocity(0), [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(tracker.position(0, 5.0), [1.0, 2.0, 3.0])


def test_future_observations_wait_for_the_clock():
    tracker = Tracker(2, 1.0)
    assert tracker.now == 0.0
    assert tracker.add(Observation(2.0, 0, (20, 0, 0)))
    assert tracker.add(Observation(1.0, 0, (10, 0, 0)))  # arrives later, applies first
    assert tracker.add(Observation(0.0, 1, (7, 7, 7)))  # not in the future: applied now
    assert not tracker.add(Observation(2.0, 0, (99, 0, 0)))  # a held-back duplicate
    assert tracker.out_of_order == 1 and tracker.pending == 2
    assert not tracker.observed(0) and tracker.observed(1) and not tracker.observed_all
    tracker.advance(1.5)
    assert tracker.pending == 1 and tracker.observed_all
    np.testing.assert_array_equal(tracker.position(0, 1.0), [10.0, 0.0, 0.0])
    np.testing.assert_array_equal(tracker.velocity(0), [0.0, 0.0, 0.0])
    tracker.advance(2.0)
    assert tracker.pending == 0
    np.testing.assert_array_equal(tracker.velocity(0), [10.0, 0.0, 0.0])
    np.testing.assert_array_equal(tracker.position(0, 2.5), [25.0, 0.0, 0.0])
    with pytest.raises(InputError, match="now"):
        tracker.advance(1.0)
    with pytest.raises(InputError, match="now"):
        tracker.advance(math.inf)


@given(st.lists(st.tuples(st.integers(0, 1), st.integers(1, 50)), max_size=30, unique=True),
       st.randoms(use_true_random=False), st.integers(0, 55))  # fmt: skip
def test_a_recording_read_at_once_gives_the_same_state_in_any_arrival_order(items, rng, horizon):
    """All observations held back, then advanced: the latest and the velocity of each
    obstacle are those of its two newest observations up to the clock, whatever the order
    they arrived in."""

    def center(index: int, tick: int) -> tuple[float, float, float]:
        return (float(tick * tick), float(index), -float(tick))

    shuffled = list(items)
    rng.shuffle(shuffled)
    tracker = Tracker(2, 1.0)
    for index, tick in shuffled:
        assert tracker.add(Observation(0.5 * tick, index, center(index, tick)))
    centers, times, velocities = tracker.state(0.5 * horizon)
    for index in (0, 1):
        seen = sorted(tick for i, tick in items if i == index and tick <= horizon)
        if not seen:
            assert times[index] == -math.inf and np.isnan(centers[index]).all()
            continue
        assert times[index] == 0.5 * seen[-1]
        np.testing.assert_array_equal(centers[index], center(index, seen[-1]))
        if len(seen) == 1:
            np.testing.assert_array_equal(velocities[index], [0.0, 0.0, 0.0])
        else:
            a, b = seen[-2], seen[-1]
            expected = (np.array(center(index, b)) - center(index, a)) / (0.5 * (b - a))
            np.testing.assert_allclose(velocities[index], expected, rtol=1e-12)
    assert tracker.out_of_order == 0


def test_stale_ids_and_ages():
    tracker = Tracker(3, stale_after=0.5)
    assert tracker.stale(0.0) == [0, 1, 2]  # never observed
    assert tracker.age(1, 3.0) == math.inf
    tracker.advance(1.0)
    tracker.add(Observation(1.0, 0, (0, 0, 0)))
    tracker.add(Observation(0.75, 2, (0, 0, 0)))
    assert tracker.age(0, 1.25) == 0.25
    assert tracker.stale(1.25) == [1]  # id 2 is exactly 0.5 old: not yet stale
    assert tracker.stale(1.5) == [1, 2]
    assert tracker.stale(2.0) == [0, 1, 2]


def test_state_has_the_planners_shapes_and_is_a_copy():
    tracker = Tracker(4, 1.0)
    tracker.add(Observation(0.0, 3, (1, 2, 3)))
    centers, times, velocities = tracker.state(0.0)
    assert centers.shape == (4, 3) and times.shape == (4,) and velocities.shape == (4, 3)
    np.testing.assert_array_equal(centers[3], [1.0, 2.0, 3.0])
    assert np.isnan(centers[:3]).all() and (times[:3] == -math.inf).all()
    centers[3] = 0.0
    np.testing.assert_array_equal(tracker.state(0.0)[0][3], [1.0, 2.0, 3.0])


def test_tracker_rejects_ids_it_does_not_have_and_positions_it_cannot_know():
    tracker = Tracker(2, 1.0)
    with pytest.raises(InputError, match="id"):
        tracker.add(Observation(0.0, 2, (0, 0, 0)))
    with pytest.raises(InputError, match="not observed"):
        tracker.position(0, 1.0)
    with pytest.raises(InputError, match="id"):
        tracker.velocity(-1)


def test_the_hold_back_buffer_is_bounded():
    tracker = Tracker(1, 1.0, max_pending=2)
    assert tracker.add(Observation(1.0, 0, (0, 0, 0)))
    assert tracker.add(Observation(2.0, 0, (0, 0, 0)))
    assert not tracker.add(Observation(3.0, 0, (0, 0, 0)))
    assert tracker.overflowed == 1 and tracker.pending == 2
