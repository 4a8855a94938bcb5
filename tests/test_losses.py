"""Laws of the losses: exact gradients, the time-surface identity, the variance maximum, the registry."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from estimator.losses import (
    LOSSES, RHOS, available_losses, available_rhos, get_rho, loss_options, make_loss, register_loss,
    surface_matching_loss, variance_loss,
)
from estimator.representation import (
    DEFAULT_SURFACE_VARIANT, SURFACE_VARIANTS, EventArrays, SurfaceVariant, surface_variant, time_surfaces,
)
from estimator.window import Window
from tsmsim.testing.analytic import rectangle_events

SHAPE = (7, 8)
T0, TAU, DT = 0.1, 0.02, 0.004
WINDOW = Window(T0, TAU, DT)
STEP = 1e-6
"""Central-difference step in px per dt."""

LOSS_CONFIGS = [("surface_matching", {"rho": rho}) for rho in sorted(RHOS)] + [
    ("surface_matching", {"rho": "l1", "normalise": True}),
    ("surface_matching", {"rho": "l1", "normalise": True, "variant": "filled_gaussian"}),
    ("surface_matching", {"variant": SurfaceVariant("oldest", "gaussian", 0.8, normalise_time=True)}),
] + [("surface_matching", {"variant": name}) for name in sorted(SURFACE_VARIANTS)] + [
    ("variance", {"sigma": 0.0}),
    ("variance", {"sigma": 1.0}),
]
"""Every registered loss with every penalty, every time-surface variant, and the named options."""


def _variant_of(options):
    return surface_variant(options.get("variant", DEFAULT_SURFACE_VARIANT))


def test_every_registered_loss_is_checked():
    assert {name for name, _ in LOSS_CONFIGS} == set(available_losses())
    assert {opts["rho"] for _, opts in LOSS_CONFIGS if "rho" in opts} == set(available_rhos())
    named = {opts["variant"] for _, opts in LOSS_CONFIGS if isinstance(opts.get("variant"), str)}
    assert named == set(SURFACE_VARIANTS)


@st.composite
def windows(draw, shape=SHAPE, max_per_pixel=6):
    """Random events around t0: random pixels, times in (t0 - tau, t0 + dt] and a bit beyond, polarities.

    Up to ``max_per_pixel`` events per pixel, so that most surfaces are dense
    enough for many pixels to have all four neighbours defined.
    """
    h, w = shape
    n = draw(st.integers(2, max_per_pixel * h * w))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    return EventArrays(
        rng.integers(0, w, n), rng.integers(0, h, n),
        rng.uniform(T0 - TAU - DT, T0 + 2 * DT, n), rng.choice([-1, 1], n).astype(np.int8),
    )


def _offsets_away_from_kinks(draw, size):
    """Flows whose fractional parts lie in [0.1, 0.9]: x + u stays inside one pixel cell for u +- STEP."""
    whole = draw(st.lists(st.integers(-2, 2), min_size=size, max_size=size))
    frac = draw(st.lists(st.floats(0.1, 0.9), min_size=size, max_size=size))
    return np.array(whole, dtype=np.float64) + np.array(frac)


def _warped_fraction_distance(events, flow, t_ref, dt):
    """Smallest distance of any warped event coordinate to an integer (a kink of the bilinear votes)."""
    per_event = flow if flow.ndim == 1 else flow[events.y, events.x]
    scale = ((events.t - t_ref) / dt)[:, None]
    warped = np.stack([events.x, events.y], axis=-1) - scale * per_event
    return float(np.min(np.abs(warped - np.round(warped)))) if warped.size else 1.0


def _central_differences(loss, flow):
    grad = np.zeros_like(flow)
    for index in np.ndindex(flow.shape):
        bump = np.zeros_like(flow)
        bump[index] = STEP
        grad[index] = (loss(flow + bump)[0] - loss(flow - bump)[0]) / (2 * STEP)
    return grad


def _assert_gradient_exact(loss, flow):
    # Between kinks each loss is smooth; central differences then err by about
    # STEP**2 * f''' (below 1e-9 of the gradient scale here) plus rounding,
    # 1e-16 * |f| / STEP (below 1e-9 too). A wrong factor, sign or missing
    # term shows up at order 1.
    value, grad = loss(flow)
    assert np.isfinite(value)
    assert grad.shape == flow.shape
    numeric = _central_differences(loss, flow)
    assume(np.any(numeric != 0))  # a window with no terms would check nothing
    scale = max(np.max(np.abs(numeric)), 1e-12)
    np.testing.assert_allclose(grad, numeric, rtol=1e-5, atol=1e-6 * scale)


@pytest.mark.parametrize(("name", "options"), LOSS_CONFIGS, ids=lambda c: str(c))
@given(events=windows(), data=st.data())
def test_gradient_of_single_flow_matches_central_differences(name, options, events, data):
    flow = _offsets_away_from_kinks(data.draw, 2)
    loss = make_loss(name, events, SHAPE, WINDOW, **options)
    if name == "variance":
        for sign in (-1, 1):
            assume(_warped_fraction_distance(events, flow + sign * STEP, T0, DT) > 1e-4)
    _assert_gradient_exact(loss, flow)


@pytest.mark.parametrize(("name", "options"), LOSS_CONFIGS, ids=lambda c: str(c))
@given(events=windows(shape=(5, 6)), data=st.data())
def test_gradient_of_per_pixel_flow_matches_central_differences(name, options, events, data):
    flow = _offsets_away_from_kinks(data.draw, 5 * 6 * 2).reshape(5, 6, 2) * 0.5
    loss = make_loss(name, events, (5, 6), WINDOW, **options)
    if name == "variance":
        assume(_warped_fraction_distance(events, flow, T0, DT) > 1e-4)
    else:
        frac = flow - np.floor(flow)
        assume(np.all((frac > 1e-3) & (frac < 1 - 1e-3)))
    _assert_gradient_exact(loss, flow)


@pytest.mark.parametrize(("name", "options"), LOSS_CONFIGS, ids=lambda c: str(c))
@given(events=windows(), flow=st.tuples(st.floats(-3, 3), st.floats(-3, 3)))
def test_per_pixel_gradient_sums_to_the_single_flow_gradient(name, options, events, flow):
    loss = make_loss(name, events, SHAPE, WINDOW, **options)
    single_value, single_grad = loss(np.array(flow))
    field_value, field_grad = loss(np.broadcast_to(np.array(flow), SHAPE + (2,)))
    assert field_value == pytest.approx(single_value, rel=1e-12, abs=1e-15)
    np.testing.assert_allclose(field_grad.sum(axis=(0, 1)), single_grad, rtol=1e-9, atol=1e-12)


def _reference_surface_matching(surface, shifted, flow, rho):
    """The documented rule, written plainly: terms where S is defined and all four neighbours
    of the cell x + floor(u) are (masked), or every term with the neighbours beyond the image
    read at the nearest pixel (filled), weighted by the fractions of u."""
    h, w = surface.shape
    total, terms = 0.0, 0
    whole = np.floor(flow)
    fx, fy = flow - whole
    for c, y, x in zip(*np.nonzero(surface.defined)):
        i0, j0 = x + int(whole[0]), y + int(whole[1])
        if surface.variant.extends_border:
            cols = np.clip([i0, i0 + 1], 0, w - 1)
            rows = np.clip([j0, j0 + 1], 0, h - 1)
            block = shifted.values[c][np.ix_(rows, cols)]
        elif i0 < 0 or j0 < 0 or i0 + 1 >= w or j0 + 1 >= h:
            continue
        else:
            block = shifted.values[c, j0:j0 + 2, i0:i0 + 2]
        if np.isnan(block).any():
            continue
        weights = np.array([[(1 - fx) * (1 - fy), fx * (1 - fy)], [(1 - fx) * fy, fx * fy]])
        total += float(RHOS[rho](np.sum(weights * block) - surface.values[c, y, x])[0])
        terms += 1
    return total, terms


@pytest.mark.parametrize(("rho", "variant"), [(rho, "paper") for rho in sorted(RHOS)]
                         + [("l1", name) for name in sorted(SURFACE_VARIANTS) if name != "paper"])
@given(events=windows(), flow=st.tuples(st.floats(-3.5, 3.5), st.floats(-3.5, 3.5)))
def test_surface_matching_follows_the_documented_term_rule(rho, variant, events, flow):
    surface = time_surfaces(events, SHAPE, t_ref=T0, tau=TAU, variant=variant)
    shifted = time_surfaces(events, SHAPE, t_ref=T0 + DT, tau=TAU, variant=variant)
    expected, terms = _reference_surface_matching(surface, shifted, np.array(flow), rho)
    value, _ = surface_matching_loss(surface, shifted, np.array(flow), rho=rho)
    assert value == pytest.approx(expected, rel=1e-12, abs=1e-15)
    mean, _ = surface_matching_loss(surface, shifted, np.array(flow), rho=rho, normalise=True)
    assert mean == pytest.approx(expected / terms if terms else 0.0, rel=1e-12, abs=1e-15)


@pytest.mark.parametrize(("name", "options"), LOSS_CONFIGS, ids=lambda c: str(c))
@given(
    events=windows(),
    grid_u=st.lists(st.floats(-3, 3), min_size=1, max_size=5),
    grid_v=st.lists(st.floats(-3, 3), min_size=1, max_size=4),
)
def test_batched_grid_equals_one_call_per_flow(name, options, events, grid_u, grid_v):
    loss = make_loss(name, events, SHAPE, WINDOW, **options)
    batched = loss.evaluate_grid(np.array(grid_u), np.array(grid_v))
    one_by_one = np.array([[loss(np.array([u, v]))[0] for u in grid_u] for v in grid_v])
    np.testing.assert_allclose(batched, one_by_one, rtol=1e-10, atol=1e-13)


@pytest.mark.parametrize(("name", "options"), LOSS_CONFIGS, ids=lambda c: str(c))
@pytest.mark.parametrize("far", [50.0, 1e12, -1e300])
def test_flows_far_beyond_the_image_give_finite_losses(name, options, far):
    events = EventArrays(
        np.arange(40) % 8, np.arange(40) % 7, np.linspace(T0 - TAU, T0 + DT, 40), np.ones(40, np.int8),
    )
    loss = make_loss(name, events, SHAPE, WINDOW, **options)
    masked = name == "surface_matching" and not _variant_of(options).extends_border
    # beyond the image a filled surface is read at its border alone, as at twice the image size
    beyond = np.sign(far) * 2.0 * max(SHAPE)
    for flow, there, flat in ((np.array([far, 0.5]), np.array([beyond, 0.5]), np.s_[0]),
                              (np.array([0.5, far]), np.array([0.5, beyond]), np.s_[1]),
                              (np.full(SHAPE + (2,), far), np.full(SHAPE + (2,), beyond), np.s_[...])):
        value, grad = loss(flow)
        assert np.isfinite(value) and np.all(np.isfinite(grad))
        if masked:
            assert value == 0.0
        elif name == "surface_matching":
            assert value == loss(there)[0]
            # no change along a component that reads only the border (up to the kernels' fastmath rounding)
            assert np.all(np.abs(grad[flat]) <= 1e-12)
    grid = loss.evaluate_grid(np.array([far, 0.0]), np.array([0.25, far]))
    assert np.all(np.isfinite(grid))
    if masked:
        assert grid[0, 0] == 0.0 and grid[1, 1] == 0.0


# -- the time-surface identity ---------------------------------------------------------------------------------------

# Dyadic times (t0, dt, tau powers of two, edges on half pixels, speeds 2 and 1 px per dt): every
# timestamp and every surface value is exact in float64, so the identity holds bit for bit.
EXACT_T0, EXACT_DT, EXACT_TAU = 0.25, 2.0**-8, 2.0**-5
EXACT_SHAPE = (48, 48)
EXACT_FLOW = (2, -1)


def _exact_rectangle_events():
    velocity = (EXACT_FLOW[0] / EXACT_DT, EXACT_FLOW[1] / EXACT_DT)
    return rectangle_events(EXACT_SHAPE, velocity, 0.0, EXACT_T0 + 2 * EXACT_DT, corner=(24.5, 16.5), size=(10.0, 10.0),
                            t_pattern=EXACT_T0)


def test_shifted_surface_at_x_plus_u_equals_surface_at_x_for_integer_flow():
    events = _exact_rectangle_events()
    surface = time_surfaces(events, EXACT_SHAPE, t_ref=EXACT_T0, tau=EXACT_TAU).values
    shifted = time_surfaces(events, EXACT_SHAPE, t_ref=EXACT_T0 + EXACT_DT, tau=EXACT_TAU).values
    u, v = EXACT_FLOW
    h, w = EXACT_SHAPE
    here = surface[:, max(0, -v):h - max(0, v), max(0, -u):w - max(0, u)]
    there = shifted[:, max(0, v):h + min(0, v), max(0, u):w + min(0, u)]
    both = ~np.isnan(here) & ~np.isnan(there)
    assert both.sum() > 200
    np.testing.assert_array_equal(there[both], here[both])
    # Where S is defined, S' at x + u is too (the pattern at x + u one dt later is the same).
    assert np.all(~np.isnan(there[~np.isnan(here)]))


@pytest.mark.parametrize(("rho", "variant"), [(rho, "paper") for rho in sorted(RHOS)]
                         + [("l1", name) for name in sorted(SURFACE_VARIANTS) if name != "paper"])
def test_surface_matching_loss_is_zero_at_true_integer_flow_and_positive_at_others(rho, variant):
    loss = make_loss("surface_matching", _exact_rectangle_events(), EXACT_SHAPE, Window(EXACT_T0, EXACT_TAU, EXACT_DT),
                     rho=rho, variant=variant)
    offsets = np.arange(-3, 4)
    values = {(int(du), int(dv)): loss(np.array(EXACT_FLOW) + [du, dv])[0] for du in offsets for dv in offsets}
    assert values.pop((0, 0)) == 0.0
    assert min(values.values()) > 0.0


# -- the variance maximum --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("flow", [(2.0, -1.0), (1.3, -0.7), (-0.6, 0.45)])
@pytest.mark.parametrize("sigma", [0.0, 1.0])
def test_variance_loss_is_least_at_the_true_flow(flow, sigma):
    # A rectangle that stays inside the image over the whole window (no votes lost at the border).
    velocity = (flow[0] / DT, flow[1] / DT)
    events = rectangle_events((48, 48), velocity, 0.0, T0 + 2 * DT, corner=(19.0, 19.0), size=(10.0, 10.0),
                              t_pattern=T0)
    loss = make_loss("variance", events, (48, 48), Window(T0, 0.04, DT), sigma=sigma)
    at_truth = loss(np.array(flow))[0]
    for offset in [(0.1, 0), (-0.1, 0), (0, 0.1), (0, -0.1), (0.3, 0.3), (-0.5, 0.2), (1, -1)]:
        assert loss(np.array(flow) + offset)[0] > at_truth


# -- degenerate windows ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("name", "options"), LOSS_CONFIGS, ids=lambda c: str(c))
@pytest.mark.parametrize("n_events", [0, 1])
def test_empty_and_one_event_windows_give_zero_loss_and_zero_gradient(name, options, n_events):
    variant = _variant_of(options)
    events = EventArrays(np.full(n_events, 3), np.full(n_events, 2), np.full(n_events, T0 - DT), np.ones(n_events, np.int8))
    loss = make_loss(name, events, SHAPE, WINDOW, **options)
    if n_events == 1 and name == "surface_matching" and (variant.extends_border or variant.smoothing != "none"):
        # A filled or smoothed surface makes terms of one event: it is data, and the loss is finite.
        value, grad = loss(np.array([0.3, -1.2]))
        assert np.isfinite(value) and value > 0 and grad.shape == (2,) and np.all(np.isfinite(grad))
        return
    for flow in (np.array([0.3, -1.2]), np.full(SHAPE + (2,), 0.7)):
        value, grad = loss(flow)
        assert value == 0.0
        assert np.array_equal(grad, np.zeros_like(flow))
    assert np.array_equal(loss.evaluate_grid(np.array([0.0, 1.5]), np.array([-1.0])), np.zeros((1, 2)))


def test_variance_loss_function_matches_the_registry_entry():
    events = rectangle_events((20, 20), (200.0, 100.0), 0.0, T0 + DT, corner=(5.0, 5.0), size=(7.0, 7.0), t_pattern=T0)
    times = dict(t_ref=T0, dt=DT, t_start=WINDOW.start, t_end=WINDOW.end)
    direct = variance_loss(events, (20, 20), np.array([0.8, 0.4]), **times, sigma=1.0)
    registered = make_loss("variance", events, (20, 20), WINDOW, sigma=1.0)(np.array([0.8, 0.4]))
    assert direct[0] == registered[0]
    np.testing.assert_array_equal(direct[1], registered[1])


# -- the penalties ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(RHOS))
def test_penalty_is_zero_at_zero_even_and_its_derivative_is_exact(name):
    rho = get_rho(name)
    r = np.linspace(-0.01, 0.01, 41)
    value, derivative = rho(r)
    assert rho(np.zeros(1))[0][0] == 0.0
    np.testing.assert_array_equal(value, rho(-r)[0])
    assert np.all(value >= 0)
    h = 1e-9
    numeric = (rho(r + h)[0] - rho(r - h)[0]) / (2 * h)
    np.testing.assert_allclose(derivative, numeric, rtol=1e-5, atol=1e-6)


def test_l1_penalty_is_absolute_value_beyond_its_smoothing_band():
    value, derivative = get_rho("l1")(np.array([-0.003, 0.001, 0.02]))
    np.testing.assert_allclose(value, [0.003, 0.001, 0.02], rtol=0.02)
    np.testing.assert_allclose(derivative, [-1, 1, 1], rtol=1e-3)


# -- bad input -------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("changes", "error", "named"),
    [
        ({"shape": (0, 5)}, ValueError, r"\(0, 5\)"), ({"name": "contrast"}, ValueError, "'contrast'"),
        ({"window": (T0, TAU, DT)}, TypeError, r"Window.*tuple"), ({"window": T0}, TypeError, "Window.*float"),
    ],
)
def test_make_loss_rejects_bad_input_naming_the_value(changes, error, named):
    arguments = {"name": "surface_matching", "shape": SHAPE, "window": WINDOW} | changes
    events = EventArrays(np.array([1]), np.array([1]), np.array([T0]), np.ones(1, np.int8))
    with pytest.raises(error, match=named):
        make_loss(arguments.pop("name"), events, **arguments)


def test_make_loss_takes_one_window_not_three_times():
    events = EventArrays(np.array([1]), np.array([1]), np.array([T0]), np.ones(1, np.int8))
    with pytest.raises(TypeError):
        make_loss("surface_matching", events, SHAPE, T0, TAU, DT)


@pytest.mark.parametrize("name", sorted(LOSSES))
def test_losses_see_the_events_of_the_half_open_window(name):
    # The window is (t0 - tau, t0 + dt]: an event at t0 - tau (or before) changes no loss,
    # one at t0 + dt does (it is in the shifted surface and in the warped events).
    rng = np.random.default_rng(5)
    n = 6 * SHAPE[0] * SHAPE[1]
    base = EventArrays(rng.integers(0, SHAPE[1], n), rng.integers(0, SHAPE[0], n),
                       rng.uniform(WINDOW.start, WINDOW.t0, n), np.ones(n, np.int8))
    flow = np.array([0.6, 0.3])

    def loss_with(extra_t):
        extra = EventArrays(np.array([3]), np.array([3]), np.array([extra_t]), np.ones(1, np.int8))
        events = EventArrays(*(np.concatenate(pair) for pair in zip(base, extra)))
        return make_loss(name, events, SHAPE, WINDOW)(flow)[0]

    without = make_loss(name, base, SHAPE, WINDOW)(flow)[0]
    assert loss_with(WINDOW.start) == without
    assert loss_with(WINDOW.start - 1e-3) == without
    assert loss_with(WINDOW.end + 1e-9) == without
    assert loss_with(WINDOW.end) != without


def test_unknown_loss_error_lists_the_known_names():
    with pytest.raises(ValueError, match="surface_matching.*variance"):
        make_loss("nope", EventArrays(*(np.zeros(0),) * 4), SHAPE, WINDOW)


def test_unknown_option_and_unknown_rho_are_named():
    events = EventArrays(np.array([1]), np.array([1]), np.array([T0]), np.ones(1, np.int8))
    with pytest.raises(TypeError, match="'sigma'"):
        make_loss("surface_matching", events, SHAPE, WINDOW, sigma=1.0)
    with pytest.raises(ValueError, match="'huber'"):
        make_loss("surface_matching", events, SHAPE, WINDOW, rho="huber")


@pytest.mark.parametrize("name", sorted(LOSSES))
@pytest.mark.parametrize("shape", [(3,), (2, 2), (SHAPE[0], SHAPE[1] + 1, 2), (SHAPE[0], SHAPE[1], 3)])
def test_wrong_flow_shape_is_named(name, shape):
    events = EventArrays(np.array([1]), np.array([1]), np.array([T0]), np.ones(1, np.int8))
    loss = make_loss(name, events, SHAPE, WINDOW)
    with pytest.raises(ValueError, match=str(shape).replace("(", r"\(").replace(")", r"\)")):
        loss(np.zeros(shape))


def test_register_loss_adds_a_builder_and_refuses_a_taken_name():
    @register_loss("test_constant")
    def _constant(events, shape, window, level=1.0):
        class Constant:
            name = "test_constant"

            def __call__(self, flow):
                return level, np.zeros_like(np.asarray(flow, dtype=float))

        return Constant()

    try:
        assert "test_constant" in available_losses()
        assert loss_options("test_constant") == {"level": 1.0}
        loss = make_loss("test_constant", EventArrays(*(np.zeros(0),) * 4), SHAPE, WINDOW, level=2.0)
        assert loss(np.zeros(2))[0] == 2.0
        with pytest.raises(ValueError, match="test_constant"):
            register_loss("test_constant")(_constant)
    finally:
        del LOSSES["test_constant"]
