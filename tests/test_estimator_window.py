"""The estimation window: validated once, one half-open rule (a, b] for every interval."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from estimator import DEFAULT_DT, DEFAULT_TAU, EventArrays, Window, time_surfaces
from estimator.metrics import event_mask
from estimator.representation import select_window


def test_defaults_are_the_papers_50_ms_and_5_ms():
    window = Window(0.2)
    assert (window.t0, window.tau, window.dt) == (0.2, 0.050, 0.005)
    assert (window.tau, window.dt) == (DEFAULT_TAU, DEFAULT_DT)


def test_start_and_end_bound_the_window():
    window = Window(1.0, tau=0.25, dt=0.125)
    assert window.start == 0.75
    assert window.end == 1.125


@pytest.mark.parametrize(
    ("arguments", "named"),
    [
        ((0.1, 0.0, 0.005), r"tau must be > 0.*tau=0\.0"),
        ((0.1, -0.05, 0.005), r"tau=-0\.05"),
        ((0.1, 0.05, 0.0), r"dt must be > 0.*dt=0\.0"),
        ((0.1, 0.05, -0.001), r"dt=-0\.001"),
        ((0.1, 0.05, 0.05), r"dt must be shorter than tau.*dt=0\.05 >= tau=0\.05"),
        ((0.1, 0.05, 0.06), r"dt=0\.06 >= tau=0\.05"),
        ((np.nan, 0.05, 0.005), r"t0 must be a finite.*nan"),
        ((np.inf, 0.05, 0.005), r"t0.*inf"),
        ((0.1, np.inf, 0.005), r"tau must be a finite"),
        ((0.1, 0.05, np.nan), r"dt must be a finite"),
    ],
)
def test_bad_times_are_rejected_naming_the_value(arguments, named):
    with pytest.raises(ValueError, match=named):
        Window(*arguments)


@pytest.mark.parametrize("t0", ["0.1", None, True, [0.1]])
def test_non_numbers_are_rejected_naming_the_type(t0):
    with pytest.raises(TypeError, match=f"t0 must be a real number.*{type(t0).__name__}"):
        Window(t0)


def test_window_is_frozen_hashable_and_stores_floats():
    window = Window(np.float32(0.5), 1, np.float64(0.25))
    assert all(type(v) is float for v in (window.t0, window.tau, window.dt))
    assert window == Window(0.5, 1.0, 0.25) and hash(window) == hash(Window(0.5, 1.0, 0.25))
    with pytest.raises(dataclasses.FrozenInstanceError):
        window.tau = 0.1  # type: ignore[misc]


def test_contains_is_open_at_the_start_and_closed_at_the_end():
    window = Window(1.0, tau=0.5, dt=0.25)  # (0.5, 1.25]
    t = np.array([0.5, np.nextafter(0.5, 1), 1.0, 1.25, np.nextafter(1.25, 2)])
    np.testing.assert_array_equal(window.contains(t), [False, True, True, True, False])


@given(st.lists(st.floats(0.0, 2.0), max_size=60), st.floats(0.6, 1.4))
def test_sorted_range_and_select_agree_with_contains(times, t0):
    window = Window(t0, tau=0.5, dt=0.25)
    t = np.sort(np.array(times, dtype=np.float64))
    np.testing.assert_array_equal(t[window.sorted_range(t)], t[window.contains(t)])
    shuffled = np.random.default_rng(0).permutation(t)
    n = shuffled.size
    events = EventArrays(np.arange(n), np.zeros(n, np.int64), shuffled, np.ones(n, np.int8))
    kept = window.select(events)
    np.testing.assert_array_equal(kept.t, shuffled[window.contains(shuffled)])  # input order kept
    np.testing.assert_array_equal(kept.x, np.flatnonzero(window.contains(shuffled)))


def test_surfaces_and_masks_follow_the_windows_rule():
    # One event each at: t0 - tau (in nothing), just after it (in S), t0 (in S and S'),
    # t0 + dt - tau (in S, not in S'), t0 + dt (in S'), just after t0 + dt (in nothing).
    window = Window(1.0, tau=0.5, dt=0.25)
    times = np.array([window.start, np.nextafter(window.start, 2), window.t0, window.end - window.tau, window.end,
                      np.nextafter(window.end, 2)])
    n = times.size
    events = EventArrays(np.arange(n), np.zeros(n, np.int64), times, np.ones(n, np.int8))
    # The paper's masked surfaces show which events count (filled ones are defined everywhere).
    surface = time_surfaces(events, (1, n), t_ref=window.t0, tau=window.tau, variant="paper").defined[0, 0]
    shifted = time_surfaces(events, (1, n), t_ref=window.end, tau=window.tau, variant="paper").defined[0, 0]
    np.testing.assert_array_equal(surface, [False, True, True, True, False, False])
    np.testing.assert_array_equal(shifted, [False, False, True, False, True, False])
    mask = event_mask(events, (1, n), t_start=window.start, t_end=window.end)[0]
    np.testing.assert_array_equal(mask, [False, True, True, True, True, False])
    np.testing.assert_array_equal(select_window(events, (1, n), t_start=window.start, t_end=window.end).t,
                                  window.select(events).t)
