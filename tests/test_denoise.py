"""Laws of the background-activity filter (estimator.denoise)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from estimator import EventArrays, background_activity_filter, background_activity_mask
from estimator.denoise import DEFAULT_BAF_WINDOW_S

SHAPE = (24, 32)


def reference_mask(x, y, t, radius, window_s):
    """The rule read literally, O(N^2): kept if another pixel within ``radius`` fired in ``(t - window_s, t]``
    before it in (stable) time order."""
    order = np.argsort(t, kind="stable")
    keep = np.zeros(len(t), bool)
    for k, i in enumerate(order):
        for j in order[:k]:
            near = max(abs(x[i] - x[j]), abs(y[i] - y[j])) <= radius and (x[i], y[i]) != (x[j], y[j])
            keep[i] |= near and t[i] - t[j] < window_s
    return keep


@st.composite
def event_sets(draw, max_events=60):
    n = draw(st.integers(0, max_events))
    x = np.array(draw(st.lists(st.integers(0, 7), min_size=n, max_size=n)), np.int64)
    y = np.array(draw(st.lists(st.integers(0, 5), min_size=n, max_size=n)), np.int64)
    t = np.array(draw(st.lists(st.integers(0, 400), min_size=n, max_size=n)), np.float64) * 1e-4  # ties happen
    p = np.array(draw(st.lists(st.sampled_from([-1, 1]), min_size=n, max_size=n)), np.int8)
    return x, y, t, p


def poisson_noise(rng, shape, rate_hz, duration_s):
    """Shot noise: Poisson count, uniform pixels and times, random polarity, sorted by time."""
    n = rng.poisson(rate_hz * duration_s * shape[0] * shape[1])
    t = np.sort(rng.uniform(0, duration_s, n))
    return rng.integers(0, shape[1], n), rng.integers(0, shape[0], n), t, rng.choice([-1, 1], n)


@given(event_sets(), st.integers(1, 2), st.sampled_from([2e-4, 1e-3, 5e-3]))
def test_mask_is_the_rule_read_literally(events, radius, window_s):
    x, y, t, _ = events
    keep = background_activity_mask(events, (6, 8), radius_px=radius, window_s=window_s)
    np.testing.assert_array_equal(keep, reference_mask(x, y, t, radius, window_s))


@given(event_sets(), st.data())
def test_filter_is_causal_later_events_never_change_a_fate(events, data):
    x, y, t, p = events
    order = np.argsort(t, kind="stable")
    x, y, t, p = x[order], y[order], t[order], p[order]
    k = data.draw(st.integers(0, len(t)))
    full = background_activity_mask((x, y, t, p), (6, 8))
    prefix = background_activity_mask((x[:k], y[:k], t[:k], p[:k]), (6, 8))
    np.testing.assert_array_equal(prefix, full[:k])


@given(event_sets(), st.randoms(use_true_random=False))
def test_fate_does_not_depend_on_input_order_or_polarity(events, random):
    x, y, t, p = events
    distinct = np.unique(t, return_index=True)[1]  # with ties, the order given breaks them: keep distinct times
    x, y, t, p = x[distinct], y[distinct], t[distinct], p[distinct]
    keep = background_activity_mask((x, y, t, p), (6, 8))
    perm = np.array(random.sample(range(len(t)), len(t)), np.int64)
    np.testing.assert_array_equal(background_activity_mask((x[perm], y[perm], t[perm], -p[perm]), (6, 8)),
                                  keep[perm])


def test_isolated_shot_noise_on_an_empty_sensor_is_removed():
    # Events on a grid 2 px apart never neighbour each other, whatever their times.
    rng = np.random.default_rng(3)
    gy, gx = np.mgrid[0:SHAPE[0]:2, 0:SHAPE[1]:2]
    n = gx.size
    t = rng.uniform(0, 0.001, n)  # all within one window: only space keeps them apart
    keep = background_activity_mask((gx.ravel(), gy.ravel(), t, rng.choice([-1, 1], n)), SHAPE)
    assert not keep.any()


def test_a_pixel_never_supports_itself():
    x = np.zeros(5, np.int64)
    t = np.arange(5) * 1e-5
    assert not background_activity_mask((x + 3, x + 3, t, np.ones(5)), SHAPE).any()


def test_support_window_is_half_open():
    neighbours = (np.array([3, 4]), np.array([3, 3]), np.array([0.0, DEFAULT_BAF_WINDOW_S]), np.array([1, 1]))
    assert not background_activity_mask(neighbours, SHAPE)[1]  # exactly window_s earlier: outside (t - w, t]
    neighbours[2][1] = np.nextafter(DEFAULT_BAF_WINDOW_S, 0)
    assert background_activity_mask(neighbours, SHAPE)[1]
    neighbours[0][1] = 5  # two pixels away: outside radius 1
    assert not background_activity_mask(neighbours, SHAPE)[1]


def test_events_of_a_moving_edge_are_kept():
    # A straight edge at 30 deg moving 1 px per 5 ms along its normal over 64 x 48 pixels: each pixel
    # fires when the edge reaches its centre (three events, 0.2 ms apart), plus time jitter of 0.2 ms.
    rng = np.random.default_rng(0)
    h, w, speed = 48, 64, 200.0
    yy, xx = np.mgrid[0:h, 0:w]
    normal = np.array([np.cos(np.pi / 6), np.sin(np.pi / 6)])
    fire = (xx * normal[0] + yy * normal[1]).ravel() / speed
    t = np.concatenate([fire + k * 2e-4 for k in range(3)]) + rng.uniform(0, 2e-4, 3 * fire.size)
    x, y = np.tile(xx.ravel(), 3), np.tile(yy.ravel(), 3)
    keep = background_activity_mask((x, y, t, np.ones_like(t)), (h, w))
    assert keep.mean() >= 0.95


def test_pure_noise_survives_at_the_poisson_rate():
    # An event survives when one of its n neighbours fired in the window before it: for Poisson noise
    # of r Hz per pixel, with probability 1 - exp(-n r w) (n = 8 inside, 5 on a side, 3 in a corner).
    rng = np.random.default_rng(5)
    shape, rate, duration, window = (96, 128), 2.0, 1.0, 0.005
    x, y, t, p = poisson_noise(rng, shape, rate, duration)
    keep = background_activity_mask((x, y, t, p), shape, window_s=window)
    late = t > window  # earlier events have less than a full window before them
    sides = (x == 0) | (x == shape[1] - 1), (y == 0) | (y == shape[0] - 1)
    n_neighbours = np.where(sides[0] & sides[1], 3, np.where(sides[0] | sides[1], 5, 8))[late]
    probability = 1 - np.exp(-n_neighbours * rate * window)
    expected, sd = probability.sum(), np.sqrt((probability * (1 - probability)).sum())
    assert abs(keep[late].sum() - expected) <= 5 * sd


def test_filter_returns_the_kept_events_in_the_order_given():
    rng = np.random.default_rng(1)
    x, y, t, p = poisson_noise(rng, SHAPE, 2000.0, 0.01)
    structured = np.zeros(len(t), dtype=[("x", "<u2"), ("y", "<u2"), ("t", "<f8"), ("p", "i1")])
    structured["x"], structured["y"], structured["t"], structured["p"] = x, y, t, p
    keep = background_activity_mask(structured, SHAPE)
    assert 0 < keep.sum() < len(t)
    kept = background_activity_filter(structured, SHAPE)
    assert isinstance(kept, EventArrays)
    for name in ("x", "y", "t", "p"):
        np.testing.assert_array_equal(getattr(kept, name), structured[name][keep])


def test_same_events_give_the_same_mask():
    rng = np.random.default_rng(2)
    events = poisson_noise(rng, SHAPE, 500.0, 0.05)
    assert background_activity_mask(events, SHAPE).tobytes() == background_activity_mask(events, SHAPE).tobytes()


@pytest.mark.parametrize(("kwargs", "error", "message"), [
    ({"radius_px": 0}, ValueError, "radius_px must be >= 1 px.*got 0"),
    ({"radius_px": 1.5}, TypeError, "radius_px must be an integer.*got 1.5"),
    ({"window_s": 0.0}, ValueError, "window_s must be a finite number of seconds > 0, got 0.0"),
    ({"window_s": float("nan")}, ValueError, "window_s .*got nan"),
])
def test_bad_parameters_are_named(kwargs, error, message):
    with pytest.raises(error, match=message):
        background_activity_mask(([0], [0], [0.0], [1]), SHAPE, **kwargs)


def test_events_outside_the_image_or_without_a_time_are_named():
    with pytest.raises(ValueError, match=r"event 1 at \(x=32, y=0\) lies outside the 32 x 24 image"):
        background_activity_mask(([0, 32], [0, 0], [0.0, 0.1], [1, 1]), SHAPE)
    with pytest.raises(ValueError, match="event 0 has time nan"):
        background_activity_mask(([0], [0], [np.nan], [1]), SHAPE)
