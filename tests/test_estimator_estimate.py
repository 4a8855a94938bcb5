"""One call for the common case: estimate_flow gives what the solvers give, in one shape, with its mask."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from estimator import (
    DENSE_METHODS, LOSSES, EventArrays, FlowEstimate, Window, dense_flow, estimate_flow, estimate_patch_flow,
    event_mask, make_loss,
)
from estimator.solvers import dense_params
from tsmsim.testing.analytic import checkerboard_events

WINDOW = Window(0.1)
SHAPE = (32, 40)
TRUE_FLOW = np.array([1.0, -0.5])  # px per dt


@pytest.fixture(scope="module")
def events():
    # Events from before the window to after it: estimate_flow must use (t0 - tau, t0 + dt] only.
    return checkerboard_events(SHAPE, TRUE_FLOW / WINDOW.dt, WINDOW.start - 0.01, WINDOW.end + 0.01, square=8)


@pytest.mark.parametrize("method", sorted(DENSE_METHODS))
def test_dense_estimate_is_the_dense_solvers_flow(events, method):
    result = estimate_flow(events, SHAPE, WINDOW, method)
    assert isinstance(result, FlowEstimate)
    assert result.window == WINDOW and result.method == method
    np.testing.assert_array_equal(result.flow, dense_flow(method, events, SHAPE, WINDOW).flow)
    assert result.info["solver"] == "dense"
    assert result.info["n_events"] == int(np.count_nonzero(WINDOW.contains(events.t)))


@pytest.mark.parametrize("method", sorted(LOSSES))
def test_global_estimate_is_the_patch_solvers_flow_at_every_pixel(events, method):
    # The paper's surfaces: the default's lock to whole pixels on this sharp scene (docs/results.md).
    options = {"variant": "paper"} if method == "surface_matching" else {}
    result = estimate_flow(events, SHAPE, WINDOW, method, dense=False, **options)
    expected = estimate_patch_flow(make_loss(method, events, SHAPE, WINDOW, **options)).flow
    assert result.flow.shape == SHAPE + (2,) and result.flow.flags.writeable
    np.testing.assert_array_equal(result.flow, np.broadcast_to(expected, SHAPE + (2,)))
    assert result.info["global_flow"] == [float(expected[0]), float(expected[1])]
    assert result.info["solver"] == "global"
    assert np.hypot(*(expected - TRUE_FLOW)) < 0.05


@pytest.mark.parametrize("dense", [True, False])
def test_data_mask_is_the_pixels_with_events_in_the_window(events, dense):
    result = estimate_flow(events, SHAPE, WINDOW, dense=dense)
    expected = event_mask(events, SHAPE, t_start=WINDOW.start, t_end=WINDOW.end)
    np.testing.assert_array_equal(result.data_mask, expected)
    assert 0 < expected.sum() < expected.size  # the checkerboard leaves part of the sensor without events


def test_velocity_is_the_flow_per_second(events):
    result = estimate_flow(events, SHAPE, WINDOW, dense=False)
    np.testing.assert_allclose(result.velocity, result.flow / 0.005, rtol=1e-15)


def test_options_reach_the_solver(events):
    options = dict(lambda_tv=0.3, n_warps=2)
    result = estimate_flow(events, SHAPE, WINDOW, **options)
    direct = dense_flow("surface_matching", events, SHAPE, WINDOW, dense_params("surface_matching", **options))
    np.testing.assert_array_equal(result.flow, direct.flow)
    assert not np.array_equal(result.flow, estimate_flow(events, SHAPE, WINDOW).flow)
    sigma = estimate_flow(events, SHAPE, WINDOW, "variance", dense=False, sigma=0.0, grid_step=0.5, refine=False)
    loss = make_loss("variance", events, SHAPE, WINDOW, sigma=0.0)
    np.testing.assert_array_equal(sigma.flow[0, 0], estimate_patch_flow(loss, grid_step=0.5, refine=False).flow)


@pytest.mark.parametrize(
    ("dense", "method", "option", "accepted"),
    [(True, "surface_matching", "rho", "lambda_tv"), (True, "variance", "search_radius", "sigma"),
     (False, "surface_matching", "lambda_tv", "search_radius"), (False, "variance", "rho", "sigma")],
)
def test_unknown_options_are_named_with_the_accepted_ones(events, dense, method, option, accepted):
    with pytest.raises(TypeError, match=f"'{option}'.*{accepted}"):
        estimate_flow(events, SHAPE, WINDOW, method, dense=dense, **{option: 1.0})


@pytest.mark.parametrize("dense", [True, False])
def test_unknown_method_is_named_with_the_known_ones(events, dense):
    with pytest.raises(ValueError, match="'tvl1'.*surface_matching.*variance"):
        estimate_flow(events, SHAPE, WINDOW, "tvl1", dense=dense)


def test_window_must_be_a_window_and_dense_a_keyword(events):
    with pytest.raises(TypeError, match="Window"):
        estimate_flow(events, SHAPE, (0.1, 0.05, 0.005))
    with pytest.raises(TypeError):
        estimate_flow(events, SHAPE, WINDOW, "variance", False)


def test_an_empty_window_gives_zero_flow_and_no_data():
    empty = EventArrays(np.empty(0, np.int64), np.empty(0, np.int64), np.empty(0), np.empty(0, np.int8))
    for dense in (True, False):
        result = estimate_flow(empty, (8, 8), WINDOW, dense=dense)
        np.testing.assert_array_equal(result.flow, 0.0)
        assert not result.data_mask.any() and result.info["n_events"] == 0


def test_flow_estimate_is_frozen(events):
    result = estimate_flow(events, SHAPE, WINDOW, dense=False)
    with pytest.raises(dataclasses.FrozenInstanceError):
        result.method = "variance"  # type: ignore[misc]
