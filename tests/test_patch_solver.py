"""Laws of the patch solver: it recovers the flow of sharp translating patterns, and degrades gracefully."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from estimator.defaults import DEFAULT_DT
from estimator.losses import available_losses, make_loss
from estimator.representation import EventArrays
from estimator.solvers.patch import estimate_patch_flow, loss_landscape, patch_events
from estimator.window import Window
from tsmsim.testing.analytic import rectangle_events

T0 = 0.1
WINDOW = Window(T0)
PATCH = (32, 32)
ACCURACY = 0.02
"""px per dt: the brief's bound on the error for sharp patterns."""


def sharp(name: str) -> dict:
    """Options for exact sharp-edge laws: the paper's masked surfaces.

    The default filled-and-smoothed surfaces lock the flow to whole pixels on
    a sharp rectangle over flat ground (measured: 0.34 px at (1.3, -0.7); see
    docs/results.md); the identity S'(x + u) = S(x) is exact for the paper's."""
    return {"variant": "paper"} if name == "surface_matching" else {}


def _rectangle_in_patch(flow, shape=PATCH, t_corners=T0):
    """A 10 x 8 px bright rectangle centred in the patch at t0, moving at ``flow`` px per dt.

    With tau = 50 ms = 10 dt and |flow| <= 2.2 px per dt its trail stays in the patch.
    """
    velocity = (flow[0] / DEFAULT_DT, flow[1] / DEFAULT_DT)
    cy, cx = shape[0] / 2, shape[1] / 2
    return rectangle_events(shape, velocity, 0.0, T0 + 2 * DEFAULT_DT, corner=(cx - 5.0, cy - 4.0), size=(10.0, 8.0),
                            t_pattern=t_corners)


@pytest.mark.parametrize("name", available_losses())
@pytest.mark.parametrize("flow", [(2.0, -1.0), (1.3, -0.7), (-0.6, 0.45), (-1.75, -0.3)])
def test_recovers_the_flow_of_a_translating_rectangle(name, flow):
    loss = make_loss(name, _rectangle_in_patch(flow), PATCH, WINDOW, **sharp(name))
    result = estimate_patch_flow(loss)
    assert np.hypot(*(result.flow - flow)) < ACCURACY
    assert result.loss <= result.landscape.min()
    assert result.loss == pytest.approx(loss(result.flow)[0])


def test_surface_matching_is_blind_to_motion_along_the_edges_of_a_rectangle_moving_across_them():
    # The aperture problem, made total by the rule that drops terms with undefined neighbours:
    # moving in y only, the rectangle's time surfaces are a strip whose values depend on y alone,
    # so every shift along x keeps S'(x + u) = S(x) where both are defined, and the loss is zero.
    loss = make_loss("surface_matching", _rectangle_in_patch((0.0, 2.0)), PATCH, WINDOW, variant="paper")
    along = [loss(np.array([du, 2.0]))[0] for du in (-2.0, -1.0, 1.0, 2.0, 3.0)]
    assert max(along) < 1e-12
    assert loss(np.array([0.0, 1.0]))[0] > 1e-3


@pytest.mark.parametrize("name", available_losses())
def test_both_refinements_reach_the_same_flow(name):
    loss = make_loss(name, _rectangle_in_patch((1.3, -0.7)), PATCH, WINDOW)
    ours = estimate_patch_flow(loss, optimizer="bfgs")
    scipy = estimate_patch_flow(loss, optimizer="l-bfgs-b")
    assert np.hypot(*(ours.flow - scipy.flow)) < 5e-3


@pytest.mark.parametrize("name", available_losses())
def test_one_whole_box_grid_finds_the_same_flow_as_coarse_to_fine(name):
    loss = make_loss(name, _rectangle_in_patch((-0.6, 0.45)), PATCH, WINDOW)
    whole = estimate_patch_flow(loss, coarse_step=None)
    assert whole.landscape.shape == (25, 25)
    np.testing.assert_array_equal(whole.grid_u, np.arange(-3, 3.01, 0.25))
    assert np.hypot(*(whole.flow - estimate_patch_flow(loss).flow)) < 5e-3


def test_patch_cut_from_a_larger_recording_recovers_its_flow():
    flow = (1.5, 0.5)
    events = _rectangle_in_patch(flow, shape=(64, 80))
    patch = patch_events(events, 24, 16, 56, 48)
    assert patch.shape == PATCH and patch.origin == (24, 16)
    loss = make_loss("surface_matching", patch.events, patch.shape, WINDOW, **sharp("surface_matching"))
    assert np.hypot(*(estimate_patch_flow(loss).flow - flow)) < ACCURACY


@given(
    seed=st.integers(0, 2**32 - 1),
    bounds=st.tuples(st.integers(0, 15), st.integers(0, 15), st.integers(1, 16), st.integers(1, 16)),
)
def test_patch_events_keeps_exactly_the_events_inside_in_patch_coordinates(seed, bounds):
    x0, y0, width, height = bounds
    rng = np.random.default_rng(seed)
    n = 300
    events = EventArrays(rng.integers(0, 32, n), rng.integers(0, 32, n), np.sort(rng.uniform(0, 1, n)), np.ones(n, np.int8))
    patch = patch_events(events, x0, y0, x0 + width, y0 + height)
    inside = (events.x >= x0) & (events.x < x0 + width) & (events.y >= y0) & (events.y < y0 + height)
    assert patch.shape == (height, width)
    np.testing.assert_array_equal(patch.events.x, events.x[inside] - x0)
    np.testing.assert_array_equal(patch.events.y, events.y[inside] - y0)
    np.testing.assert_array_equal(patch.events.t, events.t[inside])
    assert np.all((patch.events.x >= 0) & (patch.events.x < width) & (patch.events.y >= 0) & (patch.events.y < height))


@pytest.mark.parametrize("name", available_losses())
@pytest.mark.parametrize("n_events", [0, 1])
def test_empty_and_one_event_windows_give_zero_flow_and_finite_loss(name, n_events):
    events = EventArrays(np.full(n_events, 5), np.full(n_events, 5), np.full(n_events, T0), np.ones(n_events, np.int8))
    result = estimate_patch_flow(make_loss(name, events, PATCH, WINDOW, **sharp(name)))
    np.testing.assert_array_equal(result.flow, [0.0, 0.0])
    assert result.loss == 0.0
    assert result.iterations == 0


def test_landscape_of_a_plain_callable_equals_the_batched_one():
    loss = make_loss("surface_matching", _rectangle_in_patch((1.0, 0.5)), PATCH, WINDOW, **sharp("surface_matching"))

    class PlainLoss:
        name = "plain"

        def __call__(self, flow):
            return loss(flow)

    u_range, v_range = np.linspace(-2, 2, 7), np.linspace(-1.3, 1.9, 5)
    batched = loss_landscape(loss, u_range, v_range)
    assert batched.shape == (5, 7)
    np.testing.assert_allclose(loss_landscape(PlainLoss(), u_range, v_range), batched, rtol=1e-10, atol=1e-13)
    # And the solver runs on it too, without a batched evaluation.
    assert np.hypot(*(estimate_patch_flow(PlainLoss()).flow - (1.0, 0.5))) < ACCURACY


def test_estimate_stays_inside_the_search_box():
    # True flow (2.4, 0) lies outside a search box of radius 1.5: the estimate sits on its edge.
    loss = make_loss("surface_matching", _rectangle_in_patch((2.4, 0.0)), PATCH, WINDOW)
    result = estimate_patch_flow(loss, search_radius=1.5)
    assert np.all(np.abs(result.flow) <= 1.5)
    assert result.flow[0] == pytest.approx(1.5)


@pytest.mark.parametrize(
    ("kwargs", "named"),
    [
        ({"search_radius": 0.0}, "search_radius"), ({"search_radius": -1.0}, "search_radius"),
        ({"grid_step": 0.0}, "grid_step"), ({"grid_step": 5.0}, "grid_step"),
        ({"coarse_step": -1.0}, "coarse_step"), ({"optimizer": "newton"}, "'newton'"),
    ],
)
def test_bad_solver_arguments_are_named(kwargs, named):
    loss = make_loss("surface_matching", _rectangle_in_patch((1.0, 0.0)), PATCH, WINDOW)
    with pytest.raises(ValueError, match=named):
        estimate_patch_flow(loss, **kwargs)


def test_solver_options_are_keyword_only():
    loss = make_loss("surface_matching", _rectangle_in_patch((1.0, 0.0)), PATCH, WINDOW)
    with pytest.raises(TypeError):
        estimate_patch_flow(loss, 1.5)


@pytest.mark.parametrize("bounds", [(5, 0, 5, 10), (0, 8, 10, 3), (0.5, 0, 4, 4)])
def test_bad_patch_bounds_are_named(bounds):
    with pytest.raises(ValueError, match="patch bounds"):
        patch_events(EventArrays(*(np.zeros(0),) * 4), *bounds)
