"""The event container: validation on construction, keyword-only sizes, the (a, b] window rule."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tsmsim.events import MAX_SENSOR_SIDE, Events


def make(x=(0, 1), y=(0, 1), t=(0.0, 0.1), p=(1, -1), width=4, height=3):
    return Events(np.asarray(x), np.asarray(y), np.asarray(t), np.asarray(p), width=width, height=height)


def test_sizes_are_keyword_only():
    with pytest.raises(TypeError):
        Events([0], [0], [0.0], [1], 4, 3)  # noqa: the old positional (width, height) order
    assert make().shape == (3, 4)


@pytest.mark.parametrize("value, message", [
    (-1, r"events.x must lie in 0..3 .* got -1 at index 0"),
    (4, r"events.x must lie in 0..3 .* got 4 at index 0"),
    (70000, r"events.x must lie in 0..3"),
    (1.7, r"events.x must hold whole pixel coordinates, got 1.7"),
    (np.nan, r"events.x must hold whole pixel coordinates"),
])
def test_coordinates_a_cast_would_change_are_refused(value, message):
    with pytest.raises(ValueError, match=message):
        make(x=np.array([value, 1]))


def test_whole_float_coordinates_are_accepted_exactly():
    events = make(x=np.array([2.0, 3.0]), y=np.array([1.0, 2.0]))
    assert events.x.tolist() == [2, 3] and events.y.tolist() == [1, 2]


def test_integer_timestamps_are_refused_with_the_unit_conversion_named():
    with pytest.raises(TypeError, match="float seconds.*from_microseconds"):
        make(t=np.array([0, 100], np.int64))


@given(st.integers(0, 2**52), st.integers(0, 10**6))
def test_microseconds_convert_exactly(start_us, step_us):
    t_us = np.array([start_us, start_us + step_us], np.int64)
    events = Events.from_microseconds([0, 1], [0, 0], t_us, [1, 1], width=2, height=1)
    assert np.array_equal(np.rint(events.t * 1e6).astype(np.int64), t_us)


def test_epoch_seconds_are_valid_seconds():
    t = np.array([1.7e9, 1.7e9 + 1e-3])  # Unix time: detected by dtype, never by size
    assert np.array_equal(make(t=t).t, t)


@pytest.mark.parametrize("t, message", [
    ((0.1, 0.0), r"non-decreasing, got t\[0\]=0.1 s then t\[1\]=0.0 s"),
    ((0.0, np.inf), "finite seconds"),
])
def test_bad_times_are_refused(t, message):
    with pytest.raises(ValueError, match=message):
        make(t=np.array(t))


@pytest.mark.parametrize("p", [(1, 0), (2, -1), (1, -2)])
def test_polarity_must_be_plus_or_minus_one(p):
    with pytest.raises(ValueError, match=r"events.p must be \+1 or -1"):
        make(p=np.array(p))


@pytest.mark.parametrize("side", [0, MAX_SENSOR_SIDE + 1, -3])
def test_sensor_sides_are_bounded(side):
    with pytest.raises(ValueError, match=f"width must be in 1..{MAX_SENSOR_SIDE}"):
        Events.empty(width=side, height=1)


def test_lengths_must_agree():
    with pytest.raises(ValueError, match="events.x must be a 1-D array of length 2"):
        make(x=np.array([0, 1, 2]))


@given(st.lists(st.integers(0, 20), min_size=1, max_size=30), st.integers(0, 20), st.integers(0, 20))
def test_between_is_the_half_open_window_a_excluded_b_included(ticks, a, b):
    t = np.sort(np.asarray(ticks, np.float64)) * 0.01
    events = Events(np.zeros(t.size), np.zeros(t.size), t, np.ones(t.size), width=1, height=1)
    lo, hi = sorted((a * 0.01, b * 0.01))
    assert np.array_equal(events.between(lo, hi).t, t[(t > lo) & (t <= hi)])


def test_concatenate_refuses_chunks_out_of_order_or_of_another_sensor():
    first, second = make(t=(0.0, 0.2)), make(t=(0.1, 0.3))
    with pytest.raises(ValueError, match="time order"):
        Events.concatenate([first, second], width=4, height=3)
    with pytest.raises(ValueError, match="chunk 0 is for a 4x3 sensor, expected 5x3"):
        Events.concatenate([first], width=5, height=3)
