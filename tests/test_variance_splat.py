"""Laws of the splats of the image of warped events: unit weight, sub-pixel shift invariance, exact
gradients, the axis bias of bilinear votes and its absence with Gaussian splats."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from estimator import Window, image_of_warped_events, make_loss
from estimator.losses import loss_options, variance_loss
from estimator.representation import EventArrays, blur_kernel, gaussian_weights
from estimator.solvers import DenseVarianceParams
from estimator.splat import DEFAULT_SPLAT, MIN_GAUSSIAN_SIGMA, SPLATS, gaussian_radius
from tsmsim.testing.analytic import pattern_events, rectangle_events, textured_rectangle

T0, TAU, DT = 0.1, 0.05, 0.005
WINDOW = Window(T0, TAU, DT)
TIMES = dict(t_ref=T0, dt=DT, t_start=WINDOW.start, t_end=WINDOW.end)
STEP = 1e-6
"""Central-difference step, px per dt."""


@st.composite
def windows(draw, shape=(9, 11), max_per_pixel=4):
    """Random events of the window at random pixels."""
    h, w = shape
    n = draw(st.integers(2, max_per_pixel * h * w))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    return EventArrays(rng.integers(0, w, n), rng.integers(0, h, n), rng.uniform(WINDOW.start, WINDOW.end, n),
                       rng.choice([-1, 1], n).astype(np.int8))


def _fraction_distance(events, flow):
    """Smallest distance of a warped coordinate to an integer: where the splat's square of pixels moves."""
    per_event = flow if flow.ndim == 1 else flow[events.y, events.x]
    warped = np.stack([events.x, events.y], axis=-1) - ((events.t - T0) / DT)[:, None] * per_event
    return float(np.min(np.abs(warped - np.round(warped))))


def _central_differences(loss, flow):
    grad = np.zeros_like(flow)
    for index in np.ndindex(flow.shape):
        bump = np.zeros_like(flow)
        bump[index] = STEP
        grad[index] = (loss(flow + bump)[0] - loss(flow - bump)[0]) / (2 * STEP)
    return grad


# -- the splat itself -------------------------------------------------------------------------------------------------


def test_the_splats_are_named_and_bilinear_stays_the_default():
    assert SPLATS == ("bilinear", "gaussian")
    assert DEFAULT_SPLAT == "bilinear"
    assert loss_options("variance")["splat"] == DEFAULT_SPLAT
    assert DenseVarianceParams().splat == DEFAULT_SPLAT


@pytest.mark.parametrize("sigma", [0.5, 1.0, 2.5])
def test_gaussian_splat_of_one_event_is_the_lowered_sampled_gaussian_of_weight_one(sigma):
    x, y, flow = 20, 21, np.array([0.37, -1.61])  # the event at t0 - dt lands at (20.37, 19.39)
    events = EventArrays(np.array([x]), np.array([y]), np.array([T0 - DT]), np.ones(1, np.int8))
    image = image_of_warped_events(events, (40, 44), flow, **TIMES, sigma=sigma, splat="gaussian")
    r = gaussian_radius(sigma)
    spread, edge = 0.5 / sigma**2, np.exp(-r * r * 0.5 / sigma**2)

    def taps(position):
        d = np.arange(int(np.floor(position)) - r + 1, int(np.floor(position)) + r + 1) - position
        k = np.exp(-spread * d * d) - edge * (1 + spread * (r * r - d * d))
        return int(np.floor(position)) - r + 1, k / k.sum()

    col0, wx = taps(x + flow[0])
    row0, wy = taps(y + flow[1])
    expected = np.zeros((40, 44))
    expected[row0:row0 + 2 * r, col0:col0 + 2 * r] = np.outer(wy, wx)
    np.testing.assert_allclose(image, expected, rtol=1e-12, atol=1e-15)
    assert image.sum() == pytest.approx(1.0, abs=1e-12)
    assert np.all(image >= 0)


@given(events=windows(shape=(8, 8)), flow=st.tuples(st.floats(-1, 1), st.floats(-1, 1)),
       sigma=st.sampled_from([0.6, 1.0, 1.8]))
def test_every_gaussian_splat_inside_the_image_carries_weight_one(events, flow, sigma):
    # Pixels 20..27 of a 48 px image; a warp of at most 10 px and a splat of at most 8 stay inside.
    inside = EventArrays(events.x + 20, events.y + 20, events.t, events.p)
    image = image_of_warped_events(inside, (48, 48), np.array(flow), **TIMES, sigma=sigma, splat="gaussian")
    assert image.sum() == pytest.approx(events.t.shape[0], rel=1e-12)
    assert np.all(image >= 0)


@pytest.mark.parametrize(("splat", "sigma", "bound"), [("gaussian", 1.0, 1e-3), ("gaussian", 2.0, 1e-5)])
def test_gaussian_splat_variance_does_not_see_a_subpixel_translation(splat, sigma, bound):
    # All events at t0 - dt: the flow u moves every event by exactly +u, a translation of the image.
    rng = np.random.default_rng(4)
    n = 400
    events = EventArrays(rng.integers(12, 36, n), rng.integers(12, 36, n), np.full(n, T0 - DT), np.ones(n, np.int8))
    shifts = np.linspace(0.0, 1.0, 11)
    values = {name: np.array([variance_loss(events, (48, 48), np.array([s, 0.7 * s]), **TIMES, sigma=sigma,
                                            splat=name)[0] for s in shifts]) for name in SPLATS}
    spread = {name: np.ptp(v) / np.abs(v).mean() for name, v in values.items()}
    assert spread[splat] < bound
    assert spread["bilinear"] > 20 * bound  # the bilinear image is sharper on pixel centres


@given(shape=st.tuples(st.integers(1, 12), st.integers(1, 12)), sigma=st.sampled_from([0.0, 0.5, 1.0, 2.5]),
       seed=st.integers(0, 2**32 - 1))
def test_blur_is_the_zero_padded_separable_convolution(shape, sigma, seed):
    image = np.random.default_rng(seed).normal(size=shape)
    taps = gaussian_weights(sigma)
    out = np.empty(shape)
    blur_kernel(image, taps, np.empty(shape), out)
    rows = np.array([np.convolve(row, taps)[taps.size // 2:taps.size // 2 + shape[1]] for row in image])
    expected = np.array([np.convolve(col, taps)[taps.size // 2:taps.size // 2 + shape[0]] for col in rows.T]).T
    np.testing.assert_allclose(out, expected, rtol=1e-12, atol=1e-14)


# -- exact gradients --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("sigma", [0.6, 1.0, 1.7])
@given(events=windows(), data=st.data())
def test_gaussian_splat_gradient_of_one_flow_matches_central_differences(sigma, events, data):
    flow = np.array([data.draw(st.floats(-2.5, 2.5)), data.draw(st.floats(-2.5, 2.5))])
    assume(min(_fraction_distance(events, flow + s * STEP) for s in (-1, 1)) > 1e-4)
    loss = make_loss("variance", events, (9, 11), WINDOW, sigma=sigma, splat="gaussian")
    value, grad = loss(flow)
    numeric = _central_differences(loss, flow)
    assume(np.any(numeric != 0))
    np.testing.assert_allclose(grad, numeric, rtol=1e-5, atol=1e-6 * np.abs(numeric).max())


@pytest.mark.parametrize("sigma", [0.6, 1.3])
@given(events=windows(shape=(5, 6)), seed=st.integers(0, 2**32 - 1))
def test_gaussian_splat_gradient_of_a_flow_field_matches_central_differences(sigma, events, seed):
    flow = np.random.default_rng(seed).uniform(-1.5, 1.5, (5, 6, 2))
    assume(_fraction_distance(events, flow) > 1e-4)
    loss = make_loss("variance", events, (5, 6), WINDOW, sigma=sigma, splat="gaussian")
    _, grad = loss(flow)
    numeric = _central_differences(loss, flow)
    assume(np.any(numeric != 0))
    np.testing.assert_allclose(grad, numeric, rtol=1e-5, atol=1e-6 * np.abs(numeric).max())


@pytest.mark.parametrize("splat", SPLATS)
@given(events=windows(shape=(12, 14), max_per_pixel=12), seed=st.integers(0, 2**32 - 1))
def test_block_loss_is_the_field_loss_of_the_flow_it_stands_for(splat, events, seed):
    rng = np.random.default_rng(seed)
    rows, cols = np.arange(12) // 3, np.arange(14) // 4
    block = rows[:, None] * 4 + cols[None, :]  # 3 x 4 px blocks: a (4, 4) block flow
    flow = rng.uniform(-2, 2, (4, 4, 2))
    loss = make_loss("variance", events, (12, 14), WINDOW, splat=splat)
    field_value, field_grad = loss(flow.reshape(-1, 2)[block])
    on_blocks = loss.on_blocks(block, (4, 4))
    value = on_blocks.value(flow)
    again, grad = on_blocks.value_and_gradient(flow)  # reuses the image just built
    summed = np.stack([np.bincount(block.ravel(), field_grad[..., c].ravel(), 16) for c in range(2)], -1)
    assert value == again == pytest.approx(field_value, rel=1e-12, abs=1e-15)
    np.testing.assert_allclose(grad.reshape(-1, 2), summed, rtol=1e-9, atol=1e-12)
    fresh = loss.on_blocks(block, (4, 4)).value_and_gradient(flow)
    assert fresh[0] == value
    np.testing.assert_array_equal(fresh[1], grad)


# -- the axis bias ----------------------------------------------------------------------------------------------------


def _loss_along_v(loss, u, vs):
    return np.array([loss(np.array([u, v]))[0] for v in vs])


@given(
    velocity=st.tuples(st.floats(0.3, 1.8), st.floats(0.2, 0.9)),
    corner=st.tuples(st.floats(18, 22), st.floats(18, 22)), sigma=st.sampled_from([1.0, 2.0]),
)
def test_gaussian_splat_variance_is_smooth_across_the_axis(velocity, corner, sigma):
    # A sharp rectangle in pure translation; at v = 0 every event sits on its own pixel row.
    flow = np.array(velocity)
    x0, y0 = corner
    events = rectangle_events((64, 64), tuple(flow / DT), 0.0, T0 + DT, corner=(x0, y0), size=(14.0, 11.0),
                              t_pattern=T0)
    loss = make_loss("variance", events, (64, 64), WINDOW, sigma=sigma, splat="gaussian")
    u, h = flow[0], 0.05
    left, right = _loss_along_v(loss, u, [-h, h])
    _, above = loss(np.array([u, 1e-7]))
    _, below = loss(np.array([u, -1e-7]))
    # No kink: the gradient is the same just above and below the axis, and the slope over (u, +-0.05)
    # is that gradient (a kink would put the slope halfway between two one-sided gradients).
    slope = (right - left) / (2 * h)
    scale = max(abs(above[1]), abs(slope), 1e-12)
    assert abs(above[1] - below[1]) <= 1e-3 * scale
    assert abs(slope - above[1]) <= 0.05 * scale


def test_bilinear_variance_has_a_kink_at_the_axis_and_gaussian_has_none():
    flow = np.array([1.3, 0.45])
    events = rectangle_events((64, 64), tuple(flow / DT), 0.0, T0 + DT, corner=(20.0, 22.0), size=(16.0, 12.0),
                              t_pattern=T0)
    jumps = {}
    for splat in SPLATS:
        loss = make_loss("variance", events, (64, 64), WINDOW, splat=splat)
        above, below = loss(np.array([1.3, 1e-7]))[1][1], loss(np.array([1.3, -1e-7]))[1][1]
        jumps[splat] = abs(above - below) / abs(above)
    assert jumps["bilinear"] > 0.5  # measured 1.7: the slope toward v = 0 nearly triples on the axis
    assert jumps["gaussian"] < 1e-3


def test_gaussian_splat_finds_a_sharp_translation_on_a_fine_grid_and_bilinear_does_not():
    # Exact events of a checkered rectangle (no pixel model), moving at (0.92, 0.39) px per dt.
    flow = np.array([0.92, 0.39])
    velocity = flow / DT
    pattern = textured_rectangle((30 - velocity[0] * T0, 25 - velocity[1] * T0), (40.0, 30.0), 8.0)
    events = pattern_events(pattern, (80, 96), velocity, WINDOW.start - DT, T0 + DT)
    grid_u, grid_v = np.arange(0.80, 1.0001, 0.01), np.arange(0.25, 0.5001, 0.01)
    minima = {}
    for splat in SPLATS:
        landscape = make_loss("variance", events, (80, 96), WINDOW, splat=splat).evaluate_grid(grid_u, grid_v)
        j, i = np.unravel_index(np.argmin(landscape), landscape.shape)
        minima[splat] = np.array([grid_u[i], grid_v[j]])
    np.testing.assert_allclose(minima["gaussian"], flow, atol=1e-9)  # measured: the truth, for sigma 1 and 2
    assert np.hypot(*(minima["bilinear"] - flow)) > 0.04  # measured (0.87, 0.41)


def _brick_events(shape, velocity):
    from tsmsim.scene import scene_from_dict
    from tsmsim.simulate import simulate

    h, w = shape
    scene = scene_from_dict({
        "duration": 0.12, "camera": {"width": w, "height": h},
        "background": {"texture": {"kind": "photo", "name": "brick"},
                       "motion": {"kind": "affine", "velocity": list(velocity)}},
    })
    ev = simulate(scene, t_end=0.056).events
    return EventArrays(np.asarray(ev.x, np.int64), np.asarray(ev.y, np.int64), np.asarray(ev.t), np.asarray(ev.p))


@pytest.mark.thorough
def test_bilinear_variance_of_a_brick_photo_puts_v_on_the_axis_and_gaussian_does_not():
    # The brick photograph translating at (0.92, 0.39) px per dt, 128 x 96 px, simulated (pixel model,
    # C = 0.2), window at 50 ms. The grid (step 0.02 px per dt) holds v = 0 and the truth.
    truth = np.array([0.92, 0.39])
    window = Window(0.05, TAU, DT)
    events = _brick_events((96, 128), truth / DT)
    grid_u, grid_v = np.round(np.arange(0.80, 1.0001, 0.02), 6), np.round(np.arange(-0.10, 0.5001, 0.02), 6)
    for sigma in (1.0, 2.0):
        minima = {}
        for splat in SPLATS:
            loss = make_loss("variance", events, (96, 128), window, sigma=sigma, splat=splat)
            landscape = loss.evaluate_grid(grid_u, grid_v)
            j, i = np.unravel_index(np.argmin(landscape), landscape.shape)
            minima[splat] = np.array([grid_u[i], grid_v[j]])
        assert minima["bilinear"][1] == 0.0  # measured (0.88, 0.00) at both sigmas
        # measured (0.90, 0.22) at sigma 1 and (0.90, 0.14) at 2: off the axis, nearer the truth; the rest of
        # the error is the photo's (smooth profiles: exact events of a sharp scene give the truth, above).
        assert minima["gaussian"][1] >= 0.1
        distance = {splat: np.hypot(*(m - truth)) for splat, m in minima.items()}
        assert distance["gaussian"] < distance["bilinear"] - 0.1


# -- bad input --------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("options", "named"),
    [({"splat": "nearest"}, "'nearest'"), ({"splat": "gaussian", "sigma": 0.0}, "0.0"),
     ({"splat": "gaussian", "sigma": MIN_GAUSSIAN_SIGMA / 2}, str(MIN_GAUSSIAN_SIGMA / 2))],
)
def test_bad_splats_are_refused_naming_the_value(options, named):
    events = EventArrays(np.array([1]), np.array([1]), np.array([T0]), np.ones(1, np.int8))
    with pytest.raises(ValueError, match=named):
        make_loss("variance", events, (4, 4), WINDOW, **options)
    with pytest.raises(ValueError, match=named):
        image_of_warped_events(events, (4, 4), np.zeros(2), **TIMES, **options)
    with pytest.raises(ValueError, match=named):
        DenseVarianceParams(**options)


def test_block_maps_of_the_wrong_shape_or_range_are_refused():
    events = EventArrays(np.array([1]), np.array([1]), np.array([T0]), np.ones(1, np.int8))
    loss = make_loss("variance", events, (4, 4), WINDOW)
    with pytest.raises(ValueError, match=r"\(3, 4\)"):
        loss.on_blocks(np.zeros((3, 4), int), (1, 1))
    with pytest.raises(ValueError, match="7"):
        loss.on_blocks(np.full((4, 4), 7), (2, 2))


@pytest.mark.parametrize("far", [50.0, 1e12, -1e300])
def test_gaussian_splat_flows_far_beyond_the_image_give_finite_losses(far):
    events = EventArrays(np.arange(40) % 8, np.arange(40) % 7, np.linspace(WINDOW.start, WINDOW.end, 40),
                         np.ones(40, np.int8))
    loss = make_loss("variance", events, (7, 8), WINDOW, splat="gaussian")
    for flow in (np.array([far, 0.5]), np.array([0.5, far]), np.full((7, 8, 2), far)):
        value, grad = loss(flow)
        assert np.isfinite(value) and np.all(np.isfinite(grad))
    assert np.all(np.isfinite(loss.evaluate_grid(np.array([far, 0.0]), np.array([0.25, far]))))


@pytest.mark.parametrize("dense", [False, True])
def test_the_splat_is_an_option_of_the_patch_and_dense_estimates(dense):
    from estimator import estimate_flow

    flow = np.array([1.3, 0.45])
    events = rectangle_events((40, 40), tuple(flow / DT), 0.0, T0 + DT, corner=(14.0, 12.0), size=(12.0, 10.0),
                              t_pattern=T0)
    options = {"n_steps": 2} if dense else {}
    results = {splat: estimate_flow(events, (40, 40), WINDOW, "variance", dense=dense, splat=splat, **options)
               for splat in SPLATS}
    assert not np.array_equal(results["bilinear"].flow, results["gaussian"].flow)
    for result in results.values():
        assert np.abs(result.flow[result.data_mask] - flow).mean() < 0.3
