"""Laws of the event representations: time surfaces and the image of warped events."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from estimator.defaults import DEFAULT_VARIANCE_SIGMA
from estimator.representation import (
    EventArrays, as_flow, blur_kernel, gaussian_weights, image_of_warped_events, select_window, time_surfaces,
)

DT = 0.005
T_REF = 0.1


@st.composite
def event_sets(draw, shape=(12, 14), max_events=40, t_span=(0.05, 0.106)):
    """Random events in an image: integer pixels, times in ``t_span``, random polarities."""
    h, w = shape
    n = draw(st.integers(0, max_events))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    return EventArrays(
        rng.integers(0, w, n), rng.integers(0, h, n), rng.uniform(*t_span, n), rng.choice([-1, 1], n).astype(np.int8),
    )


# -- time surfaces ---------------------------------------------------------------------------------------------------


def test_time_surface_holds_latest_event_per_polarity_and_nan_elsewhere():
    events = EventArrays(
        np.array([1, 1, 1, 2]), np.array([0, 0, 0, 1]), np.array([0.01, 0.03, 0.02, 0.04]), np.array([1, 1, -1, -1], np.int8),
    )
    surfaces = time_surfaces(events, (2, 3), t_ref=0.05, tau=0.05, variant="paper")
    assert surfaces.values[0, 0, 1] == pytest.approx(0.03 - 0.05)
    assert surfaces.values[1, 0, 1] == pytest.approx(0.02 - 0.05)
    assert surfaces.values[1, 1, 2] == pytest.approx(0.04 - 0.05)
    assert surfaces.defined.sum() == 3


def test_time_surface_window_is_open_at_start_and_closed_at_reference():
    events = EventArrays(np.array([0, 1]), np.array([0, 0]), np.array([0.0, 0.05]), np.array([1, 1], np.int8))
    surfaces = time_surfaces(events, (1, 2), t_ref=0.05, tau=0.05, variant="paper")
    assert np.isnan(surfaces.values[0, 0, 0])  # t = t_ref - tau is outside
    assert surfaces.values[0, 0, 1] == 0.0  # t = t_ref is inside


@pytest.mark.parametrize("tau", [0.0, -0.01, np.nan])
def test_time_surface_rejects_bad_tau_naming_it(tau):
    with pytest.raises(ValueError, match="tau"):
        time_surfaces(EventArrays(*(np.zeros(0),) * 4), (2, 2), t_ref=0.0, tau=tau)


# -- the image of warped events --------------------------------------------------------------------------------------


@given(events=event_sets(shape=(30, 30)), flow=st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5)))
def test_votes_of_events_that_stay_inside_sum_to_their_number(events, flow):
    # Keep the events at least 7 px from the border: with |flow| <= 0.5 px per dt and
    # |t - t_ref| <= 11 dt they move at most 5.5 px, so all four bilinear neighbours are inside.
    inside = (events.x >= 7) & (events.x < 23) & (events.y >= 7) & (events.y < 23)
    kept = EventArrays(*(a[inside] for a in events))
    image = image_of_warped_events(kept, (30, 30), np.array(flow), t_ref=T_REF, dt=DT, t_start=T_REF - 0.06,
                                   t_end=T_REF + DT, sigma=0.0)
    in_window = np.count_nonzero((kept.t > T_REF - 0.06) & (kept.t <= T_REF + DT))
    assert image.sum() == pytest.approx(in_window, abs=1e-9)
    assert np.all(image >= 0)


@given(events=event_sets(), flow=st.tuples(st.floats(-3, 3), st.floats(-3, 3)), sigma=st.sampled_from([0.0, 0.7, 1.5]))
def test_constant_per_pixel_flow_equals_single_flow(events, flow, sigma):
    field = np.broadcast_to(np.array(flow), (12, 14, 2))
    times = dict(t_ref=T_REF, dt=DT, t_start=0.05, t_end=T_REF + DT, sigma=sigma)
    single = image_of_warped_events(events, (12, 14), np.array(flow), **times)
    per_pixel = image_of_warped_events(events, (12, 14), field, **times)
    np.testing.assert_array_equal(single, per_pixel)


def test_zero_flow_image_is_the_event_count_per_pixel():
    rng = np.random.default_rng(3)
    events = EventArrays(rng.integers(0, 9, 200), rng.integers(0, 7, 200), rng.uniform(0, 1, 200), np.ones(200, np.int8))
    image = image_of_warped_events(events, (7, 9), np.zeros(2), t_ref=0.5, dt=DT, t_start=0.0, t_end=1.0, sigma=0.0)
    expected = np.zeros((7, 9))
    np.add.at(expected, (events.y, events.x), 1.0)
    np.testing.assert_array_equal(image, expected)


def test_warp_carries_an_event_back_along_the_flow_to_the_reference_time():
    # An event 3 dt after t_ref, flow (1, -2) px per dt: it lands 3 px left and 6 px down.
    events = EventArrays(np.array([10]), np.array([4]), np.array([T_REF + 3 * DT]), np.array([1], np.int8))
    image = image_of_warped_events(events, (16, 16), np.array([1.0, -2.0]), t_ref=T_REF, dt=DT, t_start=0.0, t_end=1.0,
                                   sigma=0.0)
    assert image[10, 7] == pytest.approx(1.0)
    assert image.sum() == pytest.approx(1.0)


def test_votes_landing_outside_the_image_are_lost():
    events = EventArrays(np.array([0, 5]), np.array([0, 0]), np.array([T_REF + DT, T_REF + DT]), np.ones(2, np.int8))
    image = image_of_warped_events(events, (3, 8), np.array([0.25, 0.0]), t_ref=T_REF, dt=DT, t_start=0.0, t_end=1.0,
                                   sigma=0.0)
    # The event at x = 0 moves to x' = -0.25: 3/4 of its vote falls off the image.
    assert image.sum() == pytest.approx(1.0 + 0.75)


def test_window_is_open_at_start_and_closed_at_end():
    events = EventArrays(np.array([1, 2]), np.array([0, 0]), np.array([0.0, 0.01]), np.ones(2, np.int8))
    image = image_of_warped_events(events, (1, 4), np.zeros(2), t_ref=0.0, dt=DT, t_start=0.0, t_end=0.01, sigma=0.0)
    np.testing.assert_array_equal(image, [[0.0, 0.0, 1.0, 0.0]])
    kept = select_window(events, (1, 4), t_start=0.0, t_end=0.01)
    np.testing.assert_array_equal(kept.t, [0.01])


def test_image_of_warped_events_is_blurred_by_the_variance_default():
    events = EventArrays(np.array([10]), np.array([10]), np.array([T_REF]), np.ones(1, np.int8))
    times = dict(t_ref=T_REF, dt=DT, t_start=0.0, t_end=1.0)
    default = image_of_warped_events(events, (21, 21), np.zeros(2), **times)
    np.testing.assert_array_equal(default, image_of_warped_events(events, (21, 21), np.zeros(2), **times,
                                                                  sigma=DEFAULT_VARIANCE_SIGMA))
    assert default[10, 10] < 1.0


@given(seed=st.integers(0, 2**32 - 1), sigma=st.floats(0.3, 3.0), shape=st.tuples(st.integers(1, 12), st.integers(1, 12)))
def test_zero_padded_blur_is_a_symmetric_map(seed, sigma, shape):
    # <B a, b> = <a, B b>: the variance gradient relies on B^T = B.
    rng = np.random.default_rng(seed)
    a, b = rng.normal(size=shape), rng.normal(size=shape)
    taps = gaussian_weights(sigma)
    blurred_a, blurred_b = np.empty(shape), np.empty(shape)
    blur_kernel(a, taps, np.empty(shape), blurred_a)
    blur_kernel(b, taps, np.empty(shape), blurred_b)
    assert np.sum(blurred_a * b) == pytest.approx(np.sum(a * blurred_b), rel=1e-12, abs=1e-12)


def test_blur_keeps_the_mass_of_an_interior_point():
    events = EventArrays(np.array([10]), np.array([10]), np.array([T_REF]), np.ones(1, np.int8))
    image = image_of_warped_events(events, (21, 21), np.zeros(2), t_ref=T_REF, dt=DT, t_start=0.0, t_end=1.0, sigma=1.5)
    assert image.sum() == pytest.approx(1.0, abs=1e-12)
    assert image[10, 10] == image.max()
    np.testing.assert_allclose(image, image.T, atol=1e-15)


@pytest.mark.parametrize(
    ("kwargs", "named"),
    [
        ({"dt": 0.0}, "dt"), ({"dt": -1.0}, "dt"), ({"sigma": -0.5}, "sigma"),
        ({"flow": np.zeros(3)}, r"\(3,\)"), ({"flow": np.zeros((4, 4, 2))}, r"\(4, 4, 2\)"),
        ({"flow": np.array([np.nan, 0.0])}, "finite"), ({"t_start": 1.0, "t_end": 0.0}, "t_start"),
    ],
)
def test_bad_input_raises_naming_the_value(kwargs, named):
    arguments = {"dt": DT, "flow": np.zeros(2), "t_start": 0.0, "t_end": 1.0, "sigma": 0.0} | kwargs
    events = EventArrays(np.array([1]), np.array([1]), np.array([0.5]), np.ones(1, np.int8))
    with pytest.raises(ValueError, match=named):
        image_of_warped_events(events, (3, 3), arguments.pop("flow"), t_ref=0.5, **arguments)


def test_as_flow_accepts_one_flow_or_a_field_of_the_image_shape():
    assert as_flow([1, 2], (3, 4)).shape == (2,)
    assert as_flow(np.zeros((3, 4, 2)), (3, 4)).shape == (3, 4, 2)
    with pytest.raises(ValueError, match=r"\(4, 3, 2\)"):
        as_flow(np.zeros((4, 3, 2)), (3, 4))
