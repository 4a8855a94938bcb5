"""Accuracy where the surface-matching identity is exact: sharp edges, noise-free.

The scenes are the catalogue's rectangle ((2, -1) px per dt) and unblurred
checkerboard ((1, 0) px per dt), tau = 50 ms, dt = 5 ms, t0 = 50 ms. Natural
textures are measured, not asserted (``benchmarks/bench_accuracy.py``).
"""

import numpy as np
import pytest

from estimator.losses import make_loss
from estimator.metrics import evaluate_flow
from estimator.solvers import dense_flow
from estimator.solvers.patch import estimate_patch_flow
from tsmsim.experiments.accuracy import simulate_window

TRUE_FLOW = {"rectangle": (2.0, -1.0), "checkerboard": (1.0, 0.0)}


@pytest.fixture(scope="module", params=sorted(TRUE_FLOW))
def window(request):
    return simulate_window(request.param)


def test_truth_is_the_scene_motion_on_every_evaluated_pixel(window):
    assert window.mask.sum() > 1000
    np.testing.assert_allclose(window.truth[window.mask], np.broadcast_to(TRUE_FLOW[window.scene], (window.mask.sum(), 2)),
                               atol=1e-9)


def test_surface_matching_global_flow_within_two_hundredths_of_a_pixel(window):
    loss = make_loss("surface_matching", window.events, window.events.shape, window.t0, window.tau, window.dt)
    flow = estimate_patch_flow(loss).flow
    assert np.hypot(*(flow - TRUE_FLOW[window.scene])) <= 0.02


def test_variance_global_flow_is_close_but_biased_on_the_rectangle(window):
    # Measured, reported in the notes: the variance optimum lies 0.037 px off on the
    # rectangle ((1.975, -0.973)) and 0.009 px off on the checkerboard; surface
    # matching is exact on both. This pins the measured behaviour, not the 0.02 claim.
    loss = make_loss("variance", window.events, window.events.shape, window.t0, window.tau, window.dt)
    error = np.hypot(*(estimate_patch_flow(loss).flow - TRUE_FLOW[window.scene]))
    assert error <= {"rectangle": 0.05, "checkerboard": 0.02}[window.scene]


def test_dense_surface_matching_aee_at_most_a_tenth_of_a_pixel(window):
    result = dense_flow("surface_matching", window.events, window.events.shape, window.t0, window.tau, window.dt)
    assert np.all(np.isfinite(result.flow))
    assert evaluate_flow(result.flow, window.truth, window.mask).aee <= 0.1
