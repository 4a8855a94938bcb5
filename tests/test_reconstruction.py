"""The Reconstruction baseline (Bardow et al., CVPR 2016): its operator, proximal maps, solver and outputs."""

from __future__ import annotations

import numpy as np
import pytest

from estimator import Window, estimate_flow, event_mask
from estimator.solvers import DENSE_METHODS, ReconstructionParams, dense_params, reconstruction_flow
from estimator.solvers import _reconstruction_kernels as kern
from estimator.solvers import reconstruction as rec
from tsmsim.testing.analytic import checkerboard_events, rectangle_events

pytestmark = pytest.mark.usefixtures("one_numba_thread")

WINDOW = Window(0.1)
SHAPE = (40, 56)
TRUE_FLOW = np.array([1.0, 0.5])  # px per dt; slices are dt long, so px per slice too


@pytest.fixture(scope="module")
def rectangle():
    # A sharp bright 16 x 12 px rectangle, its events from well before the window to after it.
    return rectangle_events(SHAPE, TRUE_FLOW / WINDOW.dt, 0.0, WINDOW.end + 0.01, corner=(8, 6), size=(16, 12))


@pytest.fixture(scope="module")
def solved(rectangle):
    return reconstruction_flow(rectangle, SHAPE, WINDOW, track_gap=0)


# --------------------------------------------------------------------------- the operator, by brute force


def _random_problem(rng, k=3, h=5, w=6):
    L = rng.normal(size=(k + 1, h, w))
    u = rng.normal(scale=1.5, size=(k, h, w, 2))
    u0 = rng.normal(scale=1.5, size=(k, h, w, 2))
    lin = {n: np.empty((k, h, w), np.int64) for n in ("bi", "bj")}
    lin.update({n: np.empty((k, h, w)) for n in ("bfx", "bfy", "gx", "gy")})
    kern.bilinear_setup(u0, lin["bi"], lin["bj"], lin["bfx"], lin["bfy"])
    kern.sampled_gradient(rng.normal(size=(k + 1, h, w)), lin["bi"], lin["bj"], lin["bfx"], lin["bfy"], lin["gx"],
                          lin["gy"])
    return L, u, lin


def _apply(L, u, lin):
    k, h, w, _ = u.shape
    rows = rec._rows(k, h, w)
    kern.apply_a(L, u, lin["bi"], lin["bj"], lin["bfx"], lin["bfy"], lin["gx"], lin["gy"], *rows)
    return rows


def _matrix(lin, k, h, w):
    """The operator as a dense matrix, column by column (rows: du, dl, tu, tl, bc, flattened)."""
    n_l, n_u = (k + 1) * h * w, k * h * w * 2
    cols = []
    for j in range(n_l + n_u):
        x = np.zeros(n_l + n_u)
        x[j] = 1.0
        rows = _apply(x[:n_l].reshape(k + 1, h, w), x[n_l:].reshape(k, h, w, 2), lin)
        cols.append(np.concatenate([r.ravel() for r in rows]))
    return np.array(cols).T


def test_the_adjoint_is_the_transpose():
    rng = np.random.default_rng(1)
    L, u, lin = _random_problem(rng)
    k, h, w, _ = u.shape
    ys = [rng.normal(size=r.shape) for r in rec._rows(k, h, w)]
    pu, pl, qu, tl_dual, bc_dual = ys
    half = rng.uniform(size=tl_dual.shape)  # the tl rows' dual is split between the event and temporal terms
    out_l, out_u = np.empty_like(L), np.empty_like(u)
    kern.apply_at(pu, pl, qu, half * tl_dual, (1 - half) * tl_dual, bc_dual, lin["bi"], lin["bj"], lin["bfx"],
                  lin["bfy"], lin["gx"], lin["gy"], out_l, out_u)
    forward = sum(float((r * y).sum()) for r, y in zip(_apply(L, u, lin), ys))
    backward = float((out_l * L).sum() + (out_u * u).sum())
    assert forward == pytest.approx(backward, rel=1e-12)


def test_the_steps_are_pock_and_chambolles_for_the_weighted_matrix():
    rng = np.random.default_rng(2)
    _, u, lin = _random_problem(rng, k=3, h=4, w=5)
    k, h, w, _ = u.shape
    params = ReconstructionParams(lambda_intensity_time=0.3, lambda_flow_time=0.7, lambda_bc=1.3)
    a = np.abs(_matrix(lin, k, h, w))
    sizes = [r.size for r in rec._rows(k, h, w)]
    p = params
    row_weight = np.concatenate([np.full(n, wt) for n, wt in zip(
        sizes, [p.lambda_flow_tv, p.lambda_intensity_tv, p.lambda_flow_time, p.lambda_events + p.lambda_intensity_time,
                p.lambda_bc])])
    col_l, col_u = np.empty((k + 1, h, w)), np.empty((k, h, w, 2))
    kern.column_sums(h, w, k, lin["bi"], lin["bj"], lin["bfx"], lin["bfy"], lin["gx"], lin["gy"], params.weights(),
                     col_l, col_u)
    np.testing.assert_allclose(np.concatenate([col_l.ravel(), col_u.ravel()]), row_weight @ a, rtol=1e-12)
    bc_rows = a[-sizes[-1]:]
    np.testing.assert_allclose(params.lambda_bc / bc_rows.sum(axis=1),
                               params.lambda_bc / (2 + np.abs(lin["gx"]) + np.abs(lin["gy"])).ravel(), rtol=1e-12)


def _brute_dual_prox(g, v, sigma, bound):
    """``argmin_y (y - v)^2 / (2 sigma) + g*(y)`` with ``g*`` itself found by brute force on a grid of ``r``."""
    r = np.linspace(-15, 15, 6001)
    y = np.linspace(-bound, bound, 701)
    conj = np.max(y[:, None] * r[None, :] - g(r)[None, :], axis=1)
    return y[np.argmin((y - v) ** 2 / (2 * sigma) + conj)]


@pytest.mark.parametrize("v", [-2.3, -0.4, 0.05, 0.7, 3.1])
def test_each_terms_proximal_map_matches_a_brute_force_minimum(v):
    sigma, weight = 0.6, 1.4
    step = 2 * weight / 700
    huber = np.vectorize(lambda r: kern.huber(r, 0.3))
    assert kern.huber_dual_prox(v, sigma, weight, 0.3) == pytest.approx(
        _brute_dual_prox(lambda r: weight * huber(r), v, sigma, weight), abs=2 * step)
    assert kern.dead_zone_dual_prox(v, sigma, weight, 0.4, 0.2) == pytest.approx(
        _brute_dual_prox(lambda r: weight * np.maximum(0, np.abs(r - 0.4) - 0.2), v, sigma, weight), abs=2 * step)
    assert kern.abs_dual_prox(v, sigma, weight, -0.5) == pytest.approx(
        _brute_dual_prox(lambda r: weight * np.abs(r - 0.5), v, sigma, weight), abs=2 * step)


def _bilinear(img, qx, qy):
    h, w = img.shape
    qx, qy = np.clip(qx, 0, w - 1), np.clip(qy, 0, h - 1)
    j, i = np.minimum(np.floor(qx).astype(int), w - 2), np.minimum(np.floor(qy).astype(int), h - 2)
    fx, fy = qx - j, qy - i
    return ((1 - fy) * ((1 - fx) * img[i, j] + fx * img[i, j + 1]) + fy * ((1 - fx) * img[i + 1, j]
                                                                          + fx * img[i + 1, j + 1]))


def test_the_energy_is_its_terms_by_brute_force_and_the_linearisation_is_exact_at_its_point():
    rng = np.random.default_rng(3)
    k, h, w = 3, 5, 6
    L, u = rng.normal(size=(k + 1, h, w)), rng.normal(scale=1.5, size=(k, h, w, 2))
    signed = rng.integers(-2, 3, size=(k, h, w)).astype(float)
    params = ReconstructionParams(lambda_intensity_time=0.3, eps_flow=0.1)
    prob = rec._Problem(signed, params.contrast * signed, np.where(signed != 0, 0.0, params.contrast), params)
    yy, xx = np.mgrid[0:h, 0:w]
    bc = sum(np.abs(_bilinear(L[i + 1], xx + u[i, ..., 0], yy + u[i, ..., 1]) - L[i]).sum() for i in range(k))
    huber = np.vectorize(kern.huber)
    tv_u = sum(huber(np.diff(u, axis=ax), params.eps_flow).sum() for ax in (1, 2))
    tv_l = sum(huber(np.diff(L, axis=ax), params.eps_intensity).sum() for ax in (1, 2))
    d = np.diff(L, axis=0)
    expected = (params.lambda_flow_tv * tv_u + params.lambda_intensity_tv * tv_l
                + params.lambda_flow_time * np.abs(np.diff(u, axis=0)).sum()
                + params.lambda_events * np.maximum(0, np.abs(d - prob.centre) - prob.width).sum()
                + params.lambda_intensity_time * np.abs(d).sum() + params.lambda_bc * bc)
    assert rec.energy(prob, L, u) == pytest.approx(expected, rel=1e-12)
    rec._linearise(prob, L, u)
    primal, _ = rec.linearised_gap(prob, L, u, L, u, rec._Duals(k, h, w))
    assert primal == pytest.approx(expected, rel=1e-12)  # at its own point the warp's problem is the energy


# --------------------------------------------------------------------------- the solver


def test_recovers_a_sharp_rectangles_flow(rectangle, solved):
    # Measured with the defaults: AEE 0.166, median 0.180 px per dt over the last slice's event pixels (0.132 with 100
    # iterations per warp); the bound is 1.8 times the measurement. Zero flow would give 1.12.
    mask = event_mask(rectangle, SHAPE, t_start=WINDOW.t0, t_end=WINDOW.end)
    error = np.hypot(*(solved.flow[mask] - TRUE_FLOW).T)
    assert error.mean() < 0.3, error.mean()
    assert np.median(error) < 0.3


def test_the_pyramid_carries_fast_motion():
    # 2.2 px per slice: beyond one linearisation. Measured AEE 0.039 px per dt with the default 3 levels
    # (2 built on this 43 x 60 px region), 0.398 with one.
    shape, flow = (64, 96), np.array([2.0, -1.0])
    events = rectangle_events(shape, flow / WINDOW.dt, 0.0, WINDOW.end, corner=(10, 40), size=(30, 24))
    mask = event_mask(events, shape, t_start=WINDOW.t0, t_end=WINDOW.end)
    errors = {}
    for levels in (1, 3):
        result = reconstruction_flow(events, shape, WINDOW, ReconstructionParams(n_levels=levels))
        errors[levels] = np.hypot(*(result.flow[mask] - flow).T).mean()
    assert len(result.info["level_shapes"]) == 2
    assert errors[3] < 0.1 and errors[1] > 2 * errors[3], errors


def test_flow_does_not_run_off_where_the_warp_leaves_the_image():
    # A checkerboard leaving through the right border at 1.5 px per dt. Measured AEE 0.083 px per dt (the
    # largest flow 3.9, in the last column); with the brightness-constancy gradient kept where the sample
    # point is clamped to the border, 0.253 (largest 5.5).
    flow = np.array([1.5, 0.0])
    events = checkerboard_events(SHAPE, flow / WINDOW.dt, 0.0, WINDOW.end, square=6)
    mask = event_mask(events, SHAPE, t_start=WINDOW.start, t_end=WINDOW.end)
    result = reconstruction_flow(events, SHAPE, WINDOW)
    assert np.hypot(*(result.flow[mask] - flow).T).mean() < 0.15


def test_the_energy_never_rises_over_a_warp_and_falls_overall(solved):
    energies = np.array(solved.info["energies"])
    assert len(energies) == ReconstructionParams().n_warps + 1
    assert np.all(np.diff(energies) <= 1e-9 * energies[0])
    assert energies[-1] < 0.6 * energies[0]  # measured 0.38
    assert sum(step > 0 for step in solved.info["steps"]) >= len(solved.info["steps"]) - 1


def test_the_primal_dual_gap_is_positive_and_shrinks(rectangle):
    params = ReconstructionParams(n_warps=2, n_iterations=200)
    result = reconstruction_flow(rectangle, SHAPE, WINDOW, params, track_gap=25)
    for gaps in result.info["gaps"]:
        gaps = np.array(gaps)
        assert np.all(gaps >= -1e-9 * abs(gaps).max())  # weak duality: the dual objective never exceeds the primal
        assert gaps[-1] < 0.25 * gaps[0]  # measured 0.15 and 0.06 after 200 iterations (0.03, 0.01 after 400)
        assert np.all(gaps[4:] <= gaps[:4].min())  # after the first quarter, below all of it


def test_a_warm_start_continues_the_previous_window(rectangle, solved):
    later = Window(WINDOW.t0 + WINDOW.dt)
    cold = reconstruction_flow(rectangle, SHAPE, later)
    warm = reconstruction_flow(rectangle, SHAPE, later, state=solved.state)
    assert warm.info["warm_start"] and not cold.info["warm_start"]
    assert warm.info["energies"][-1] < cold.info["energies"][-1]  # measured 0.59 of it
    # A shift that is not a whole number of slices is no warm start.
    odd = reconstruction_flow(rectangle, SHAPE, Window(WINDOW.t0 + 0.4 * WINDOW.dt), ReconstructionParams(n_warps=1,
                              n_iterations=1), state=solved.state)
    assert not odd.info["warm_start"]


def test_same_input_same_bytes(rectangle):
    params = ReconstructionParams(n_warps=2, n_iterations=20)
    a, b = (reconstruction_flow(rectangle, SHAPE, WINDOW, params) for _ in range(2))
    assert a.flow.tobytes() == b.flow.tobytes() and a.intensity.tobytes() == b.intensity.tobytes()


# --------------------------------------------------------------------------- registration and outputs


def test_registered_with_its_intensity_and_a_window_of_k_slices(rectangle):
    assert "reconstruction" in DENSE_METHODS
    params = dict(n_warps=1, n_iterations=5)
    default = estimate_flow(rectangle, SHAPE, WINDOW, "reconstruction", **params)
    assert default.info["n_slices"] == 11 and default.info["slice_length"] == pytest.approx(WINDOW.dt)
    assert default.intensity.shape == SHAPE and default.intensity.dtype == np.float32
    assert default.info["n_slice_events"] == default.info["n_events"]  # the default holds the window's events
    np.testing.assert_array_equal(default.data_mask, event_mask(rectangle, SHAPE, t_start=WINDOW.start,
                                                                t_end=WINDOW.end))
    longer = estimate_flow(rectangle, SHAPE, WINDOW, "reconstruction", n_slices=16, **params)
    assert longer.info["n_slices"] == 16 and longer.info["n_slice_events"] > longer.info["n_events"]
    assert rec.reconstruction_start(WINDOW, ReconstructionParams(n_slices=16)) == pytest.approx(WINDOW.end - 16 * 0.005)
    finer = estimate_flow(rectangle, SHAPE, WINDOW, "reconstruction", slices_per_dt=2, **params)
    assert finer.info["n_slices"] == 22 and finer.info["slice_length"] == pytest.approx(WINDOW.dt / 2)


@pytest.mark.parametrize(("option", "value"), [("n_slices", 1), ("contrast", 0.0), ("lambda_bc", -1.0),
                                               ("n_warps", 0), ("eps_flow", float("nan")), ("slices_per_dt", 1.5)])
def test_bad_parameters_are_named(option, value):
    with pytest.raises(ValueError, match=option):
        dense_params("reconstruction", **{option: value})


def test_too_few_events_give_zero_flow():
    result = reconstruction_flow(([3], [4], [0.099], [1]), SHAPE, WINDOW)
    assert not result.flow.any() and not result.data_mask.any() and result.info["total_iterations"] == 0


def test_intensity_errors_see_through_the_per_pixel_offset():
    from tsmsim.experiments.accuracy import intensity_errors
    from tsmsim.render import make_renderer
    from tsmsim.scene import load_scene
    from tsmsim.sensor.pixel_model import log_intensity

    renderer = make_renderer(load_scene("rectangle"))
    times = 0.055 - 0.005 * np.arange(11, -1, -1)
    frames = np.stack([log_intensity(renderer.render(t)) for t in times])
    offset = np.random.default_rng(4).normal(size=frames.shape[1:])  # what events cannot see
    exact = intensity_errors("rectangle", rec.ReconstructionState(0.055, 0.005, frames + offset, None))
    assert exact.temporal_rms < 1e-12 and exact.temporal_rms_zero > 0.01
    assert exact.image_rms > 0.5  # the image error does see the offset
    still = intensity_errors("rectangle", rec.ReconstructionState(0.055, 0.005, np.repeat(frames[:1], 12, 0), None))
    assert still.temporal_rms == pytest.approx(still.temporal_rms_zero, rel=1e-12)
