"""Events <-> tonic's structured arrays: dtypes, conversions, exact round trip at microsecond resolution."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tsmsim import Events
from tsmsim.events import STRUCTURED_DTYPE


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 2**40), st.integers(0, 99), st.integers(0, 49), st.booleans()),
                max_size=30))
def test_whole_microseconds_round_trip_exactly(rows):
    rows.sort(key=lambda row: row[0])
    t_us = np.array([r[0] for r in rows], np.int64)
    events = Events.from_microseconds([r[1] for r in rows], [r[2] for r in rows], t_us,
                                      [1 if r[3] else -1 for r in rows], width=100, height=50)
    array = events.to_structured()
    assert array.dtype == STRUCTURED_DTYPE
    np.testing.assert_array_equal(array["t"], t_us)
    assert Events.from_structured(array, width=100, height=50) == events


def test_seconds_become_rounded_microseconds_and_polarity_becomes_bool():
    events = Events([3, 4], [1, 2], [0.0000014, 0.5000016], [1, -1], width=8, height=8)
    array = events.to_structured()
    assert array["t"].tolist() == [1, 500002] and array["p"].tolist() == [True, False]
    assert array["x"].dtype == np.int16 and array["t"].dtype == np.int64
    back = Events.from_structured(array, width=8, height=8)
    np.testing.assert_array_equal(back.t, [1e-6, 0.500002])
    np.testing.assert_array_equal(back.p, [1, -1])


def test_integer_polarity_0_1_is_read_and_anything_else_refused():
    array = np.array([(1, 1, 5, 0), (2, 1, 6, 1)], dtype=[("x", int), ("y", int), ("t", int), ("p", int)])
    assert Events.from_structured(array, width=4, height=4).p.tolist() == [-1, 1]
    array["p"][0] = -1
    with pytest.raises(ValueError, match=r"field p must be 0 \(OFF\) or 1 \(ON\) as in tonic, got -1 at index 0"):
        Events.from_structured(array, width=4, height=4)
    with pytest.raises(ValueError, match="missing t"):
        Events.from_structured(np.zeros(2, dtype=[("x", int), ("y", int), ("p", int)]), width=4, height=4)


def test_coordinates_int16_cannot_hold_are_refused():
    with pytest.raises(ValueError, match=r"events.x\[0\] = 40000 does not fit tonic's int16"):
        Events([40000], [0], [0.0], [1], width=40001, height=1).to_structured()


def test_tonic_transforms_see_the_same_events():
    tonic = pytest.importorskip("tonic")
    rng = np.random.default_rng(3)
    n = 500
    events = Events.from_microseconds(rng.integers(0, 34, n), rng.integers(0, 26, n),
                                      np.sort(rng.integers(0, 100_000, n)), rng.choice([-1, 1], n),
                                      width=34, height=26)
    array = events.to_structured()
    frames = tonic.transforms.ToFrame(sensor_size=(34, 26, 2), event_count=n)(array)
    assert frames.shape == (1, 2, 26, 34)  # (bins, polarity, H, W)
    for polarity, channel in ((-1, 0), (1, 1)):
        mine = np.zeros((26, 34), int)
        chosen = events.with_polarity(polarity)
        np.add.at(mine, (chosen.y, chosen.x), 1)
        np.testing.assert_array_equal(frames[0, channel], mine)
    flipped = tonic.transforms.RandomFlipLR(sensor_size=(34, 26, 2), p=1.0)(array)
    back = Events.from_structured(flipped, width=34, height=26)
    np.testing.assert_array_equal(back.x, 33 - events.x)
    np.testing.assert_array_equal(back.t, events.t)
