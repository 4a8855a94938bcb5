"""Dense solvers: TV building blocks, the exact two-term threshold, recovery of analytic translations."""

from __future__ import annotations

import numba
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from estimator.losses.variance import PARALLEL_MIN_EVENTS
from estimator.metrics import flow_warp_loss
from estimator.representation import EventArrays
from estimator.solvers.dense_surface_matching import (
    DenseParams,
    dense_surface_matching_flow,
    prox_two_abs_linear,
)
from estimator.solvers import DENSE_METHODS, DENSE_PARAMS, dense_params
from estimator.solvers.dense_variance import DenseVarianceParams, _tv_prox_kernel, dense_variance_flow
from estimator.solvers.tv import (
    PARALLEL_MIN_PIXELS,
    _box_dual_ascent_kernel,
    _dual_ascent_kernel,
    anisotropic_tv_norm,
    divergence,
    forward_gradient,
    masked_downsample,
    project_dual,
    pyramid_shapes,
    smoothed_downsample,
    tv_denoise,
    tv_norm,
    upsample_flow,
)
from estimator.window import Window
from tsmsim.testing.analytic import checkerboard_events, pattern_events, rectangle_events, textured_rectangle

DT = 0.005
TAU = 0.050
T0 = 0.100
WINDOW = Window(T0, TAU, DT)
TRUE_FLOW = np.array([2.0, -1.0])  # px per dt
VELOCITY = TRUE_FLOW / DT  # px/s
AEE_BOUND = 0.1  # px per dt, over the pixels with data


def _aee(flow: np.ndarray, mask: np.ndarray) -> float:
    return float(np.linalg.norm(flow[mask] - TRUE_FLOW, axis=1).mean())


@pytest.fixture(scope="module")
def checkerboard():
    shape = (48, 48)
    return shape, checkerboard_events(shape, VELOCITY, T0 - TAU - DT, T0 + DT, square=8)


@pytest.fixture(scope="module")
def rectangle():
    shape = (96, 96)
    return shape, rectangle_events(shape, VELOCITY, T0 - TAU - DT, T0 + DT, corner=(-20, 50), size=(40, 30))


# --------------------------------------------------------------------------- TV building blocks

_finite = st.floats(-10, 10, allow_nan=False, width=64)


@st.composite
def _field_and_dual(draw):
    h = draw(st.integers(1, 7))
    w = draw(st.integers(1, 7))
    u = draw(arrays(np.float64, (h, w, 2), elements=_finite))
    p = draw(arrays(np.float64, (h, w, 2, 2), elements=_finite))
    return u, p


@given(_field_and_dual())
def test_divergence_is_negative_adjoint_of_gradient(field_and_dual):
    u, p = field_and_dual
    lhs = float(np.sum(forward_gradient(u) * p))
    rhs = -float(np.sum(u * divergence(p)))
    assert lhs == pytest.approx(rhs, rel=1e-12, abs=1e-9)


@given(arrays(np.float64, (3, 4, 2, 2), elements=_finite), st.floats(0.0, 5.0))
def test_dual_projection_lands_in_disc_and_fixes_points_inside(p, radius):
    projected = project_dual(p, radius)
    norm_in = np.linalg.norm(p, axis=-1)
    norm_out = np.linalg.norm(projected, axis=-1)
    assert np.all(norm_out <= radius * (1 + 1e-12) + 1e-12)
    inside = norm_in <= radius
    np.testing.assert_array_equal(projected[inside], p[inside])
    # outside points keep their direction
    outside = ~inside & (norm_in > 0)
    np.testing.assert_allclose(
        projected[outside] * norm_in[outside][:, None], p[outside] * norm_out[outside][:, None], atol=1e-9,
    )


@pytest.mark.parametrize("kernel", [_dual_ascent_kernel, _box_dual_ascent_kernel], ids=["disc", "box"])
def test_parallel_bands_do_not_change_the_dual_step(kernel):
    rng = np.random.default_rng(1)
    u_bar = rng.standard_normal((130, 130, 2))
    p0 = rng.standard_normal((130, 130, 2, 2))
    serial, banded = p0.copy(), p0.copy()
    kernel(u_bar, serial, 0.3, 0.8, 1)
    kernel(u_bar, banded, 0.3, 0.8, 3)
    np.testing.assert_array_equal(serial, banded)
    assert not np.array_equal(serial, p0)


def test_box_dual_step_clips_each_entry_to_the_weight():
    u_bar = np.zeros((3, 4, 2))
    u_bar[:, 2:, 0] = 5.0  # a jump of 5 between columns 1 and 2 in the x component
    p = np.zeros((3, 4, 2, 2))
    _box_dual_ascent_kernel(u_bar, p, 1.0, 0.8, 1)
    np.testing.assert_array_equal(p[:, 1, 0, 0], 0.8)
    p[:, 1, 0, 0] = 0.0
    np.testing.assert_array_equal(p, 0.0)


@given(_field_and_dual())
def test_anisotropic_tv_is_invariant_under_mirrors_and_quarter_turns(field_and_dual):
    u, _ = field_and_dual
    tv = anisotropic_tv_norm(u)
    assert anisotropic_tv_norm(u[:, ::-1] * [-1, 1]) == pytest.approx(tv, rel=1e-12, abs=1e-12)
    assert anisotropic_tv_norm(u[::-1] * [1, -1]) == pytest.approx(tv, rel=1e-12, abs=1e-12)
    turned = np.stack([-u[..., 1], u[..., 0]], axis=-1).transpose(1, 0, 2)[:, ::-1]
    assert anisotropic_tv_norm(turned) == pytest.approx(tv, rel=1e-12, abs=1e-12)
    assert anisotropic_tv_norm(u) >= tv_norm(u) - 1e-9  # |a| + |b| >= sqrt(a^2 + b^2)


def test_gradient_of_constant_field_is_zero_and_tv_counts_jumps():
    u = np.zeros((5, 6, 2))
    assert np.all(forward_gradient(u + 3.0) == 0)
    u[:, 3:, 0] = 2.0  # one vertical jump of 2 along 5 rows
    assert tv_norm(u) == pytest.approx(10.0)
    assert anisotropic_tv_norm(u) == pytest.approx(10.0)
    u[3:, :, 1] = 1.0  # and a horizontal jump of 1 along 6 columns in the other component
    assert anisotropic_tv_norm(u) == pytest.approx(16.0)


def test_tv_denoise_keeps_constant_field_and_flattens_small_noise():
    rng = np.random.default_rng(0)
    constant = np.full((12, 10, 2), 1.5)
    denoised, _ = tv_denoise(constant, 0.3, 50)
    np.testing.assert_allclose(denoised, constant, atol=1e-12)
    noisy = constant + 0.05 * rng.standard_normal(constant.shape)
    denoised, _ = tv_denoise(noisy, 1.0, 300)
    assert tv_norm(denoised) < 0.05 * tv_norm(noisy)
    # the ROF minimiser keeps the mean (the divergence sums to zero)
    np.testing.assert_allclose(denoised.mean(axis=(0, 1)), noisy.mean(axis=(0, 1)), atol=1e-9)


def test_masked_downsample_averages_only_defined_values():
    values = np.full((1, 4, 4), np.nan)
    values[0, 0, 0] = 1.0
    values[0, 0, 1] = 3.0  # block (0, 0): mean of 1 and 3
    values[0, 3, 3] = -2.0  # block (1, 1): a single defined value
    coarse = masked_downsample(values, 0.5)
    assert coarse.shape == (1, 2, 2)
    assert coarse[0, 0, 0] == 2.0
    assert coarse[0, 1, 1] == -2.0
    assert np.isnan(coarse[0, 0, 1]) and np.isnan(coarse[0, 1, 0])


def test_smoothed_downsample_keeps_constants_and_averages_defined_values_only():
    values = np.full((2, 12, 10), 0.7)
    values[1, :, :4] = np.nan
    coarse = smoothed_downsample(values, 0.5, 1.0)
    assert coarse.shape == (2, 6, 5)
    np.testing.assert_allclose(coarse[0], 0.7, rtol=1e-12)
    np.testing.assert_allclose(coarse[1, :, 2:], 0.7, rtol=1e-12)
    assert np.isnan(coarse[1, :, :2]).all()
    np.testing.assert_array_equal(smoothed_downsample(values, 0.5, 0.0), masked_downsample(values, 0.5))


def test_smoothed_downsample_removes_a_pattern_the_coarse_grid_cannot_hold():
    stripes = np.tile([0.0, 0.0, 1.0, 1.0], 8)[None, None, :] * np.ones((1, 16, 1))  # period 4: 2 coarse px
    assert np.ptp(masked_downsample(stripes, 0.5)) == 1.0
    assert np.ptp(smoothed_downsample(stripes, 0.5, 1.0)[0, 2:-2, 2:-2]) < 0.35  # measured 0.29


def test_masked_downsample_keeps_a_ramp_linear_at_block_centres():
    ramp = np.arange(8, dtype=float)[None, None, :] * np.ones((1, 6, 1))  # value = x
    coarse = masked_downsample(ramp, 0.5)
    np.testing.assert_allclose(coarse[0, 0], 2 * np.arange(4) + 0.5)  # block centres 0.5, 2.5, ...


def test_upsampled_constant_flow_is_rescaled_to_fine_pixels():
    coarse = np.broadcast_to(np.array([0.75, -0.25]), (5, 7, 2))
    fine = upsample_flow(coarse, (10, 14), 0.5)
    np.testing.assert_allclose(fine, np.broadcast_to([1.5, -0.5], (10, 14, 2)))


def test_pyramid_stops_before_levels_get_too_small():
    assert pyramid_shapes((260, 346), 4, 0.5) == [(260, 346), (130, 173), (65, 87), (33, 44)]
    assert pyramid_shapes((40, 40), 6, 0.5) == [(40, 40), (20, 20)]


# --------------------------------------------------------------------------- the two-term threshold


def _pointwise_objective(u, w, a, b, step, active):
    u0, u1 = float(u[0]), float(u[1])
    value = ((u0 - w[0]) ** 2 + (u1 - w[1]) ** 2) / (2 * step)
    for k in range(2):
        if active[k]:
            value += abs(a[k, 0] * u0 + a[k, 1] * u1 + b[k])
    return value


def _ternary_min(f, lo, hi, iterations=60):
    """Minimise a convex function of one variable on [lo, hi] (to float precision)."""
    for _ in range(iterations):
        m1 = lo + (hi - lo) / 3
        m2 = hi - (hi - lo) / 3
        if f(m1) <= f(m2):
            hi = m2
        else:
            lo = m1
    return 0.5 * (lo + hi)


def _brute_force_prox(w, a, b, step, active):
    """Nested ternary search: min over u1 of (min over u0), both convex; box from the subgradient bound."""
    reach = step * sum(np.linalg.norm(a[k]) for k in range(2) if active[k]) + 1e-9

    w, a, b = w.tolist(), a.tolist(), b.tolist()
    a = np.array(a)

    def inner(u1):
        u0 = _ternary_min(lambda s: _pointwise_objective((s, u1), w, a, b, step, active),
                          w[0] - reach, w[0] + reach)
        return u0, _pointwise_objective((u0, u1), w, a, b, step, active)

    u1 = _ternary_min(lambda s: inner(s)[1], w[1] - reach, w[1] + reach)
    return np.array([inner(u1)[0], u1])


_coefficient = st.floats(-4, 4, allow_nan=False, width=64)


@st.composite
def _prox_problem(draw):
    w = np.array([draw(_coefficient), draw(_coefficient)])
    a1 = np.array([draw(_coefficient), draw(_coefficient)])
    kind = draw(st.sampled_from(["general", "parallel", "zero"]))
    if kind == "general":
        a2 = np.array([draw(_coefficient), draw(_coefficient)])
    elif kind == "parallel":
        a2 = draw(st.floats(-3, 3, allow_nan=False)) * a1
    else:
        a2 = np.zeros(2)
    b = np.array([draw(_coefficient), draw(_coefficient)])
    step = draw(st.floats(0.05, 2.0))
    active = np.array([draw(st.booleans()), draw(st.booleans())])
    return w, np.stack([a1, a2]), b, step, active


@given(_prox_problem())
def test_threshold_step_solves_two_term_proximal_problem_exactly(problem):
    w, a, b, step, active = problem
    ours = prox_two_abs_linear(w[None], a[None], b[None], step, active[None])[0]
    brute = _brute_force_prox(w, a, b, step, active)
    f_ours = _pointwise_objective(ours, w, a, b, step, active)
    f_brute = _pointwise_objective(brute, w, a, b, step, active)
    assert f_ours <= f_brute + 1e-9 * (1 + abs(f_brute))
    # strong convexity: |u - u*|^2 <= 2 step (f(u) - f(u*)), so the minimisers coincide
    assert np.linalg.norm(ours - brute) <= 1e-4 * (1 + np.linalg.norm(w))


@given(st.floats(-5, 5), st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3),
       st.floats(0.05, 2.0))
def test_threshold_step_in_one_dimension_matches_brute_force(w0, a1, b1, a2, b2, step):
    # Both terms act on u_x only: u_y stays at w_y and u_x solves a 1-D problem.
    w = np.array([w0, 0.7])
    a = np.array([[a1, 0.0], [a2, 0.0]])
    b = np.array([b1, b2])
    ours = prox_two_abs_linear(w[None], a[None], b[None], step)[0]

    def f(s):
        return (s - w0) ** 2 / (2 * step) + abs(a1 * s + b1) + abs(a2 * s + b2)

    reach = step * (abs(a1) + abs(a2)) + 1e-9
    grid = np.linspace(w0 - reach, w0 + reach, 20001)
    values = (grid - w0) ** 2 / (2 * step) + np.abs(a1 * grid + b1) + np.abs(a2 * grid + b2)
    best = _ternary_min(f, grid[max(values.argmin() - 1, 0)], grid[min(values.argmin() + 1, grid.size - 1)])
    assert ours[1] == 0.7
    assert f(ours[0]) <= f(best) + 1e-12 * (1 + abs(f(best)))
    assert ours[0] == pytest.approx(best, abs=1e-6)


def test_single_active_term_gives_the_tvl1_threshold():
    a = np.array([[[2.0, 0.0], [0.0, 0.0]]] * 3)
    b = np.array([[-10.0, 0.0], [0.5, 0.0], [10.0, 0.0]])
    w = np.zeros((3, 2))
    out = prox_two_abs_linear(w, a, b, 0.5, np.array([[True, False]] * 3))
    # rho(w) = b: far below -> move +step a; inside -> onto the line; far above -> -step a
    np.testing.assert_allclose(out, [[1.0, 0.0], [-0.25, 0.0], [-1.0, 0.0]])


# --------------------------------------------------------------------------- dense surface matching


def test_surface_matching_recovers_translating_checkerboard(checkerboard):
    shape, events = checkerboard
    result = dense_surface_matching_flow(events, shape, WINDOW)
    assert result.flow.shape == shape + (2,) and result.flow.dtype == np.float64
    assert result.data_mask.mean() > 0.8  # most pixels have data: the bound below is not vacuous
    assert _aee(result.flow, result.data_mask) <= AEE_BOUND


def test_surface_matching_recovers_translating_rectangle(rectangle):
    shape, events = rectangle
    result = dense_surface_matching_flow(events, shape, WINDOW)
    assert result.data_mask.sum() > 500
    assert _aee(result.flow, result.data_mask) <= AEE_BOUND


def test_surface_matching_separates_two_motions():
    # Two textured rectangles side by side, moving at (2, -1) and (-1, 1.5) px per dt.
    shape = (96, 128)
    flows = (np.array([2.0, -1.0]), np.array([-1.0, 1.5]))
    chunks = []
    for left_at_t0, flow in zip((8, 72), flows):
        corner = (left_at_t0 - flow[0] / DT * T0, 20 - flow[1] / DT * T0)
        chunks.append(pattern_events(textured_rectangle(corner, (48, 56), 8), shape, flow / DT, T0 - TAU - DT, T0 + DT))
    events = EventArrays(*(np.concatenate(parts) for parts in zip(*chunks)))
    # The paper's surfaces; the default filled_gaussian gives 0.275 here (sharp edges, flat ground).
    result = dense_surface_matching_flow(events, shape, WINDOW, DenseParams(variant="paper"))
    truth = np.empty(shape + (2,))
    truth[:, :64], truth[:, 64:] = flows
    mask = result.data_mask
    assert np.linalg.norm(result.flow[mask] - truth[mask], axis=1).mean() <= AEE_BOUND
    for half, flow in ((np.s_[:, :64], flows[0]), (np.s_[:, 64:], flows[1])):
        assert mask[half].sum() > 2000
        np.testing.assert_allclose(np.median(result.flow[half][mask[half]], axis=0), flow, atol=0.05)


def test_surface_matching_data_mask_needs_both_surfaces(checkerboard):
    shape, events = checkerboard
    result = dense_surface_matching_flow(events, shape, WINDOW, DenseParams(variant="paper"))
    # x + u leaves the sensor in the last two columns and the first row: no data there
    assert not result.data_mask[:, -2:].any()
    assert not result.data_mask[0, :].any()


def test_surface_matching_is_deterministic_across_thread_counts():
    shape = (128, 136)  # at least PARALLEL_MIN_PIXELS: the finest level runs the parallel kernels
    assert shape[0] * shape[1] >= PARALLEL_MIN_PIXELS
    events = checkerboard_events(shape, VELOCITY, T0 - TAU - DT, T0 + DT, square=8)
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        single = dense_surface_matching_flow(events, shape, WINDOW)
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        parallel = dense_surface_matching_flow(events, shape, WINDOW)
    finally:
        numba.set_num_threads(before)
    np.testing.assert_array_equal(single.flow, parallel.flow)
    np.testing.assert_array_equal(single.data_mask, parallel.data_mask)


def _no_events():
    return EventArrays(np.empty(0, np.int64), np.empty(0, np.int64), np.empty(0), np.empty(0, np.int8))


def _one_event():
    return EventArrays(np.array([5]), np.array([6]), np.array([T0 - 0.01]), np.array([1], np.int8))


@pytest.mark.parametrize("make_events", [_no_events, _one_event], ids=["empty", "one-event"])
@pytest.mark.parametrize(
    "solve", [dense_surface_matching_flow, dense_variance_flow], ids=["surface-matching", "variance"],
)
def test_empty_and_single_event_windows_give_zero_flow(make_events, solve):
    result = solve(make_events(), (20, 24), WINDOW)
    assert result.flow.shape == (20, 24, 2)
    np.testing.assert_array_equal(result.flow, 0.0)
    assert result.data_mask.shape == (20, 24)


@pytest.mark.parametrize(
    "solve", [dense_surface_matching_flow, dense_variance_flow], ids=["surface-matching", "variance"],
)
@pytest.mark.parametrize("window", [(T0, TAU, DT), T0, None], ids=["tuple", "float", "none"])
def test_solvers_take_a_window_object(solve, window):
    with pytest.raises(TypeError, match="Window"):
        solve(_no_events(), (8, 8), window)


@pytest.mark.parametrize(
    "solve", [dense_surface_matching_flow, dense_variance_flow], ids=["surface-matching", "variance"],
)
def test_solvers_use_the_events_of_the_half_open_window(solve):
    # Events at or before t0 - tau, or after t0 + dt, change nothing.
    shape = (32, 32)
    events = checkerboard_events(shape, VELOCITY, T0 - TAU - DT, T0 + 3 * DT, square=8)
    keep = WINDOW.contains(events.t)
    assert (events.t <= WINDOW.start).any() and (events.t > WINDOW.end).any()
    inside = EventArrays(*(a[keep] for a in events))
    both = solve(events, shape, WINDOW)
    only = solve(inside, shape, WINDOW)
    np.testing.assert_array_equal(both.flow, only.flow)
    np.testing.assert_array_equal(both.data_mask, only.data_mask)


def test_dense_params_build_each_solvers_parameters_and_name_unknown_options():
    assert set(DENSE_PARAMS) == set(DENSE_METHODS)
    assert dense_params("surface_matching", lambda_tv=2.0) == DenseParams(lambda_tv=2.0)
    assert dense_params("variance", sigma=0.5) == DenseVarianceParams(sigma=0.5)
    with pytest.raises(TypeError, match=r"'sigma'.*lambda_tv"):
        dense_params("surface_matching", sigma=0.5)
    with pytest.raises(ValueError, match="'tvl1'"):
        dense_params("tvl1")


@pytest.mark.parametrize(
    "bad",
    [dict(lambda_tv=0.0), dict(lambda_tv=np.nan), dict(n_warps=0), dict(n_iterations=1.5), dict(n_levels=0),
     dict(pyramid_scale=1.0), dict(theta=1.5), dict(tau_primal=1.0, sigma_dual=1.0),
     dict(coarse_iteration_factor=0.5), dict(pyramid_sigma=-0.5), dict(variant="blurred"), dict(variant=None)],
)
def test_bad_dense_params_are_rejected(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        DenseParams(**bad)


@pytest.mark.parametrize(
    "bad", [dict(lambda_tv=-1.0), dict(n_steps=0), dict(sigma=-1.0), dict(initial="median"),
            dict(global_grid_step=20.0)],
)
def test_bad_variance_params_are_rejected(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        DenseVarianceParams(**bad)


def test_prox_rejects_mismatched_shapes():
    with pytest.raises(ValueError, match=r"a must have shape \(3, 2, 2\)"):
        prox_two_abs_linear(np.zeros((3, 2)), np.zeros((2, 2, 2)), np.zeros((3, 2)), 1.0)


# --------------------------------------------------------------------------- dense variance


def test_variance_recovers_translating_checkerboard(checkerboard):
    shape, events = checkerboard
    result = dense_variance_flow(events, shape, WINDOW)
    assert result.data_mask.mean() > 0.9
    assert _aee(result.flow, result.data_mask) <= AEE_BOUND


def test_variance_recovers_translating_rectangle(rectangle):
    shape, events = rectangle
    result = dense_variance_flow(events, shape, WINDOW)
    assert _aee(result.flow, result.data_mask) <= AEE_BOUND


def test_variance_solver_never_loses_contrast_from_its_start(rectangle):
    # Backtracking forward-backward never increases E = -Var/Var0 + TV, and TV(0) = 0.
    shape, events = rectangle
    result = dense_variance_flow(events, shape, WINDOW, DenseVarianceParams(initial="zero", n_steps=5))
    assert sum(level["steps"] for level in result.info["levels"]) > 0
    assert flow_warp_loss(events, shape, WINDOW, result.flow) >= 1.0


@pytest.mark.parametrize("shape", [(1, 1), (1, 6), (7, 1), (2, 3), (33, 44), (130, 173)])
def test_variance_solvers_tv_map_is_tv_denoise_bit_for_bit(shape):
    # The fused serial kernel does tv_denoise's arithmetic in its order, with a planar dual.
    rng = np.random.default_rng(sum(shape))
    f = rng.normal(size=shape + (2,))
    dual = rng.normal(size=shape + (2, 2)) * 0.3
    expected, expected_dual = tv_denoise(f, 0.2, 7, dual)
    h, w = shape
    out, p = np.empty(shape + (2,)), np.empty((2, 2, h, w))
    planar = np.ascontiguousarray(dual.transpose(2, 3, 0, 1))
    _tv_prox_kernel(f, 0.2, 7, planar, p, np.empty((2, h, w)), np.empty((2, h, w)), np.zeros(w), out)
    np.testing.assert_array_equal(out, expected)
    np.testing.assert_array_equal(p.transpose(2, 3, 0, 1), expected_dual)
    np.testing.assert_array_equal(planar, dual.transpose(2, 3, 0, 1))  # the warm start is not modified


def test_variance_solver_is_deterministic_across_thread_counts():
    shape = (96, 104)  # enough events for the banded (parallel) kernels of the dense levels
    events = checkerboard_events(shape, VELOCITY, T0 - TAU - DT, T0 + DT, square=8)
    assert WINDOW.contains(events.t).sum() >= PARALLEL_MIN_EVENTS
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        single = dense_variance_flow(events, shape, WINDOW)
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        parallel = dense_variance_flow(events, shape, WINDOW)
    finally:
        numba.set_num_threads(before)
    np.testing.assert_array_equal(single.flow, parallel.flow)


def test_variance_global_start_on_a_subsample_matches_the_full_search(checkerboard, monkeypatch):
    # With many events the grid searches of the start run on every k-th event, then the best grid
    # point is checked against its neighbours and refined on all events: here the same start.
    import estimator.solvers.dense_variance as dense_variance
    from estimator.losses.registry import make_loss
    from estimator.representation import select_window
    from estimator.solvers.patch import estimate_patch_flow

    shape, events = checkerboard
    ev = select_window(events, shape, t_start=WINDOW.start, t_end=WINDOW.end)
    params = DenseVarianceParams()
    loss = make_loss("variance", ev, shape, WINDOW, sigma=params.sigma, splat=params.splat)
    full = estimate_patch_flow(loss, search_radius=params.global_search_radius, grid_step=params.global_grid_step).flow
    np.testing.assert_array_equal(dense_variance._global_start(loss, ev, shape, WINDOW, params), full)  # k <= 1
    monkeypatch.setattr(dense_variance, "GLOBAL_SEARCH_EVENTS", ev.t.shape[0] // 4)  # k = 4
    sub = dense_variance._global_start(loss, ev, shape, WINDOW, params)
    np.testing.assert_allclose(sub, full, atol=1e-6)
    np.testing.assert_allclose(sub, TRUE_FLOW, atol=0.02)
