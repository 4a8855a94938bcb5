"""Laws of the exact events of sharp translating patterns (tsmsim.testing.analytic)."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from estimator.representation import time_surfaces
from tsmsim.testing.analytic import (
    STATE_PROBE, bars, checkerboard, checkerboard_events, line_segment, pattern_events, pattern_frame, rectangle,
    rectangle_events, step_edge, textured_rectangle,
)

SHAPE = (24, 32)
T_START, T_END = 0.0, 0.06
PATTERNS = {
    "checkerboard": checkerboard(6.0, 80.0, offset=(0.3, 0.7)),
    "rectangle": rectangle((4.2, 5.6), (11.0, 7.0)),
    "textured_rectangle": textured_rectangle((3.1, 2.4), (17.0, 13.0), 4.0),
    "bars": bars(7.0, 80.0, duty=0.3, offset=0.45),
    "horizontal_bars": bars(5.0, 80.0, duty=0.6, vertical=False),
    "step_edge": step_edge(9.3),
    "line_segment": line_segment((2.7, 6.2), 14.0, thickness=2.0),
}
VELOCITY = (173.0, -61.0)
"""px/s: slow enough for the frame-sampling checks below, crossing times off any grid."""


def _digest(events) -> tuple[str, int]:
    """Leading SHA-256 hex digits of the events sorted by (t, y, x), and their number."""
    order = np.lexsort((events.x, events.y, events.t))
    h = hashlib.sha256()
    for values, dtype in zip(events, (np.int64, np.int64, np.float64, np.int8)):
        h.update(np.ascontiguousarray(np.asarray(values)[order], dtype).tobytes())
    return h.hexdigest()[:16], len(events.t)


def _value_at(pattern, events, t):
    """Each event's pixel's intensity at times ``t`` (one per event)."""
    return pattern.intensity(events.x - VELOCITY[0] * t, events.y - VELOCITY[1] * t)


@pytest.mark.parametrize("name", sorted(PATTERNS))
def test_every_event_is_a_change_of_its_pixel_with_its_sign(name):
    pattern = PATTERNS[name]
    events = pattern_events(pattern, SHAPE, VELOCITY, T_START, T_END)
    assert len(events.t) > 20
    before = _value_at(pattern, events, events.t - 10 * STATE_PROBE)
    after = _value_at(pattern, events, events.t + 10 * STATE_PROBE)
    assert np.all(np.sign(after - before) == events.p)


@pytest.mark.parametrize("name", sorted(PATTERNS))
def test_every_change_seen_in_frames_has_an_event_in_its_interval(name):
    pattern = PATTERNS[name]
    events = pattern_events(pattern, SHAPE, VELOCITY, T_START, T_END)
    times = np.linspace(T_START + 1e-7, T_END, 601)  # 0.1 ms: at most 0.02 px per step; no edge at the start
    frames = np.stack([pattern_frame(pattern, SHAPE, VELOCITY, t) for t in times])
    step, y, x = np.nonzero(np.diff(frames, axis=0))
    pixel_events = {}
    for ex, ey, et, ep in zip(events.x, events.y, events.t, events.p):
        pixel_events.setdefault((int(ex), int(ey)), []).append((et, ep))
    for k, yy, xx in zip(step, y, x):
        inside = [p for t, p in pixel_events.get((int(xx), int(yy)), []) if times[k] < t <= times[k + 1]]
        rise = frames[k + 1, yy, xx] > frames[k, yy, xx]
        assert inside and inside[-1] == (1 if rise else -1), (name, xx, yy, times[k])


def test_crossing_times_are_exact():
    # Pixel x meets the edge at 9.3 px when x - 173 t = 9.3.
    events = pattern_events(step_edge(9.3), SHAPE, VELOCITY, T_START, T_END)
    np.testing.assert_allclose(events.t, (events.x - 9.3) / VELOCITY[0], rtol=0, atol=1e-15)
    assert np.all(events.p == -1)  # the dark side arrives
    assert sorted(set(events.x.tolist())) == list(range(10, 20))  # 9.3 + 173 * 0.06 = 19.68


def test_the_interval_is_open_on_the_left_and_closed_on_the_right():
    pattern = step_edge(10.0)
    crossing = 2.0 / 100.0  # pixel 12 meets the edge at 0.02 s
    shape, velocity = (1, 16), (100.0, 0.0)
    assert 12 in pattern_events(pattern, shape, velocity, 0.0, crossing).x
    assert 12 not in pattern_events(pattern, shape, velocity, crossing, 0.05).x


def test_a_pixel_fires_once_per_time_and_a_corner_through_its_centre_fires_nothing():
    # Diagonal motion at 1 px per 10 ms: squares' corners pass through pixel centres with x = y (mod 4),
    # both edges at once, and the checkerboard's parity does not change there.
    events = checkerboard_events((12, 12), (100.0, 100.0), 0.0, 0.08, square=4.0)
    keys = set(zip(events.x.tolist(), events.y.tolist(), events.t.tolist()))
    assert len(keys) == len(events.t)
    on_corners = (events.x - events.y) % 4 == 0
    assert not np.any(on_corners)
    assert np.all(np.diff(events.t) >= 0)


def test_a_rectangle_fires_on_entering_and_on_leaving_each_pixel_it_passes():
    events = rectangle_events((20, 40), (300.0, 0.0), 0.0, 0.1, corner=(-8.5, 5.5), size=(6.0, 4.0))
    for x in range(0, 20):
        for y in range(6, 10):
            mine = events.p[(events.x == x) & (events.y == y)]
            assert mine.tolist() == [1, -1]
    assert set(events.y.tolist()) == {6, 7, 8, 9}


@given(flow=st.tuples(st.integers(-2, 2), st.integers(-2, 2)).filter(lambda f: f != (0, 0)),
       corner=st.tuples(st.floats(8, 12), st.floats(8, 12)))
def test_the_shifted_surface_at_x_plus_u_equals_the_surface_at_x_for_integer_flow(flow, corner):
    dt, tau, t0 = 2.0**-8, 2.0**-5, 0.25
    velocity = (flow[0] / dt, flow[1] / dt)
    pattern = textured_rectangle(corner, (10.0, 9.0), 3.0)
    events = pattern_events(pattern, (32, 32), velocity, 0.0, t0 + dt, t_pattern=t0)
    here = time_surfaces(events, (32, 32), t_ref=t0, tau=tau, variant="paper").values
    there = time_surfaces(events, (32, 32), t_ref=t0 + dt, tau=tau, variant="paper").values
    u, v = flow
    inner = here[:, 4:28, 4:28]
    shifted = there[:, 4 + v:28 + v, 4 + u:28 + u]
    both = ~np.isnan(inner) & ~np.isnan(shifted)
    assert both.sum() > 50
    np.testing.assert_allclose(shifted[both], inner[both], rtol=0, atol=1e-12)


def test_events_equal_those_of_the_generators_this_module_replaced():
    """Digests of the old tests/_dense_analytic.py and tests/_analytic_events.py outputs (same events, sorted)."""
    board = checkerboard_events((48, 64), (400.0, -200.0), 0.045, 0.105, square=8)
    assert _digest(board) == ("3c2da24c4f9c9046", 12672)
    v = (2 / 2.0**-8, -1 / 2.0**-8)
    exact = rectangle_events((48, 48), v, 0.0, 0.25 + 2 * 2.0**-8, corner=(24.5, 16.5), size=(10.0, 10.0),
                             t_pattern=0.25)
    assert _digest(exact) == ("89ee3c415a8eeee0", 1020)
    shifted = checkerboard_events((32, 32), (120.0, 90.0), 0.045, 0.11, square=8.0, offset=(8.25, 0.25))
    assert _digest(shifted) == ("4fa7505039b29627", 1792)


def test_pattern_frame_shows_the_pattern_moved_by_velocity_times_time():
    pattern = rectangle((2.0, 3.0), (4.0, 2.0))
    frame = pattern_frame(pattern, (8, 12), (100.0, 50.0), 0.03, t_pattern=0.01)  # moved by (2, 1) px
    expected = np.zeros((8, 12))
    expected[4:6, 4:8] = 1.0
    np.testing.assert_array_equal(frame, expected)


def test_bars_refuse_a_duty_outside_the_open_unit_interval():
    with pytest.raises(ValueError, match="duty"):
        bars(4.0, 10.0, duty=1.0)
