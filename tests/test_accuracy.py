"""Accuracy where the surface-matching identity is exact: sharp edges, noise-free.

The scenes are the catalogue's rectangle ((2, -1) px per dt) and unblurred
checkerboard ((1, 0) px per dt), tau = 50 ms, dt = 5 ms, t0 = 50 ms. Natural
textures are measured, not asserted (``benchmarks/bench_accuracy.py``).
"""

import numpy as np
import pytest

from estimator import Window, estimate_flow, estimate_patch_flow, evaluate_flow, make_loss
from tsmsim.experiments.accuracy import DEFAULT_T0, accuracy_rows, format_rows, simulate_case

TRUE_FLOW = {"rectangle": (2.0, -1.0), "checkerboard": (1.0, 0.0)}


# The checkerboard case costs about a minute in all: it runs with the slow tests (make test-slow).
@pytest.fixture(scope="module", params=[pytest.param("checkerboard", marks=pytest.mark.thorough), "rectangle"])
def case(request):
    return simulate_case(request.param)


def test_case_holds_the_papers_window_at_t0(case):
    assert case.window == Window(DEFAULT_T0, 0.050, 0.005)
    assert case.events.t.max() <= case.window.end


def test_truth_is_the_scene_motion_on_every_evaluated_pixel(case):
    assert case.mask.sum() > 1000
    np.testing.assert_allclose(case.truth[case.mask], np.broadcast_to(TRUE_FLOW[case.scene], (case.mask.sum(), 2)),
                               atol=1e-9)


def test_surface_matching_global_flow_within_two_hundredths_of_a_pixel(case):
    result = estimate_flow(case.events, case.events.shape, case.window, "surface_matching", dense=False)
    assert np.hypot(*(np.array(result.info["global_flow"]) - TRUE_FLOW[case.scene])) <= 0.02
    # The one call is the patch solver on the loss of the window.
    loss = make_loss("surface_matching", case.events, case.events.shape, case.window)
    np.testing.assert_array_equal(result.flow[0, 0], estimate_patch_flow(loss).flow)


def test_variance_global_flow_is_close_but_biased_on_the_rectangle(case):
    # Measured, reported in the notes: the variance optimum lies 0.037 px off on the
    # rectangle ((1.975, -0.973)) and 0.009 px off on the checkerboard; surface
    # matching is exact on both. This pins the measured behaviour, not the 0.02 claim.
    result = estimate_flow(case.events, case.events.shape, case.window, "variance", dense=False)
    error = np.hypot(*(result.flow[0, 0] - TRUE_FLOW[case.scene]))
    assert error <= {"rectangle": 0.05, "checkerboard": 0.02}[case.scene]


def test_dense_surface_matching_aee_at_most_a_tenth_of_a_pixel(case):
    result = estimate_flow(case.events, case.events.shape, case.window)
    assert np.all(np.isfinite(result.flow))
    assert evaluate_flow(result.flow, case.truth, case.mask).aee <= 0.1


def test_window_outside_the_scene_is_named():
    with pytest.raises(ValueError, match=r"window \(-0.04"):
        simulate_case("rectangle", Window(0.01))


def test_accuracy_table_reports_outliers_at_both_thresholds(case):
    rows = accuracy_rows(case, methods=("surface_matching", "variance"))
    assert {(r.method, r.solver) for r in rows} == {(m, s) for m in ("surface_matching", "variance")
                                                    for s in ("global", "dense")}
    table = format_rows(rows)
    assert ">0.5px %" in table and ">3px %" in table
