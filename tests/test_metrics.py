"""Flow metrics and flow units: the laws they must obey."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from estimator.metrics import (
    OUTLIER_RELATIVE,
    OUTLIER_THRESHOLDS_PX_PER_DT,
    FlowMetrics,
    angular_error,
    average_endpoint_error,
    endpoint_error,
    evaluate_flow,
    event_mask,
    flow_warp_loss,
    outlier_percentage,
)
from estimator.representation import EventArrays
from estimator.units import from_velocity, to_displacement, to_velocity
from estimator.window import Window
from tsmsim.testing.analytic import checkerboard_events

_component = st.floats(-50, 50, allow_nan=False, width=64)
_flows = arrays(np.float64, st.tuples(st.integers(1, 6), st.integers(1, 6), st.just(2)), elements=_component)


@given(_flows)
def test_identical_flows_have_zero_error(flow):
    mask = np.ones(flow.shape[:2], bool)
    assert average_endpoint_error(flow, flow, mask) == 0.0
    for threshold in OUTLIER_THRESHOLDS_PX_PER_DT:
        assert outlier_percentage(flow, flow, mask, threshold=threshold) == 0.0
    assert angular_error(flow, flow, mask) == pytest.approx(0.0, abs=1e-6)


@given(_flows, st.floats(-10, 10), st.floats(-10, 10))
def test_endpoint_error_of_a_constant_offset_is_its_length(flow, dx, dy):
    error = endpoint_error(flow + np.array([dx, dy]), flow)
    np.testing.assert_allclose(error, np.hypot(dx, dy), rtol=1e-9, atol=1e-9)


def test_endpoint_error_is_nan_outside_the_mask():
    flow = np.zeros((2, 3, 2))
    gt = np.ones((2, 3, 2))
    mask = np.array([[True, False, True], [False, True, True]])
    error = endpoint_error(flow, gt, mask)
    assert np.all(np.isnan(error[~mask]))
    np.testing.assert_allclose(error[mask], np.sqrt(2))


def test_outliers_follow_the_kitti_rule():
    gt = np.zeros((1, 4, 2))
    gt[0, :, 0] = [10.0, 100.0, 10.0, 0.0]
    flow = gt.copy()
    flow[0, 0, 0] += 3.5  # EE 3.5 > 3 and > 5 % of 10: outlier
    flow[0, 1, 0] += 3.5  # EE 3.5 > 3 but < 5 % of 100: not an outlier
    flow[0, 2, 0] += 2.9  # EE below 3 px: not an outlier
    flow[0, 3, 1] += 3.01  # zero ground truth, EE > 3: outlier
    mask = np.ones((1, 4), bool)
    assert outlier_percentage(flow, gt, mask, threshold=3.0) == pytest.approx(50.0)
    assert OUTLIER_THRESHOLDS_PX_PER_DT == (0.5, 3.0) and OUTLIER_RELATIVE == 0.05


# A 2 x 2 example worked out by hand (px per dt):
#   pixel   truth       estimate    error         EE   > 0.5 px & > 5 % |gt|   > 3 px & > 5 % |gt|
#   [0, 0]  (0, 0)      (3, 4)      (3, 4)        5    yes                     yes
#   [0, 1]  (200, 0)    (203, 4)    (3, 4)        5    no: 5 < 5 % of 200      no: 5 < 10
#   [1, 0]  (0, 0)      (0.6, 0.8)  (0.6, 0.8)    1    yes                     no
#   [1, 1]  (1, 1)      (1, 1)      (0, 0)        0    no                      no
# AEE = (5 + 5 + 1 + 0) / 4 = 2.75 (the mean squared error would be 51 / 4 = 12.75);
# outliers 2 of 4 = 50 % at 0.5 px, 1 of 4 = 25 % at 3 px.
HAND_TRUTH = np.array([[[0.0, 0.0], [200.0, 0.0]], [[0.0, 0.0], [1.0, 1.0]]])
HAND_ESTIMATE = np.array([[[3.0, 4.0], [203.0, 4.0]], [[0.6, 0.8], [1.0, 1.0]]])


def test_endpoint_errors_of_a_hand_computed_example():
    np.testing.assert_allclose(endpoint_error(HAND_ESTIMATE, HAND_TRUTH), [[5.0, 5.0], [1.0, 0.0]], rtol=1e-12)
    assert average_endpoint_error(HAND_ESTIMATE, HAND_TRUTH, None) == pytest.approx(2.75, rel=1e-12)


def test_outliers_of_a_hand_computed_example_at_both_thresholds():
    assert outlier_percentage(HAND_ESTIMATE, HAND_TRUTH, None, threshold=0.5) == 50.0
    assert outlier_percentage(HAND_ESTIMATE, HAND_TRUTH, None, threshold=3.0) == 25.0


def test_evaluate_flow_reports_a_hand_computed_example():
    # Angular errors of the hand example: [1, 1] is exact (0 degrees); the others are
    # checked by the formula in test_angular_errors_of_a_hand_computed_example.
    mask = np.array([[True, True], [True, False]])  # [1, 1] left out: AEE (5 + 5 + 1) / 3
    metrics = evaluate_flow(HAND_ESTIMATE, HAND_TRUTH, mask)
    assert metrics.aee == pytest.approx(11 / 3, rel=1e-12)
    assert metrics.outlier_pct_0_5px == pytest.approx(200 / 3, rel=1e-12)
    assert metrics.outlier_pct_3px == pytest.approx(100 / 3, rel=1e-12)
    assert metrics.n_pixels == 3
    assert metrics.angular_error_deg == pytest.approx(angular_error(HAND_ESTIMATE, HAND_TRUTH, mask), rel=1e-12)


def test_angular_errors_of_a_hand_computed_example():
    # Space-time vectors (u, v, 1): (1, 0, 1) and (0, 0, 1) are 45 degrees apart, (1, 0, 1) and
    # (-1, 0, 1) 90 degrees, equal vectors 0 degrees: the mean of the 3 x 1 flow is 45 degrees.
    estimate = np.array([[[1.0, 0.0]], [[1.0, 0.0]], [[2.0, -3.0]]])
    truth = np.array([[[0.0, 0.0]], [[-1.0, 0.0]], [[2.0, -3.0]]])
    assert angular_error(estimate[:1], truth[:1], None) == pytest.approx(45.0, rel=1e-12)
    assert angular_error(estimate, truth, None) == pytest.approx(45.0, rel=1e-12)
    metrics = evaluate_flow(estimate, truth, None)
    assert metrics.angular_error_deg == pytest.approx(45.0, rel=1e-12)
    assert metrics.aee == pytest.approx((1 + 2 + 0) / 3, rel=1e-12)
    assert metrics.outlier_pct_0_5px == pytest.approx(200 / 3, rel=1e-12)  # EE 1 and 2 > 0.5 px
    assert metrics.outlier_pct_3px == 0.0


def test_outlier_rule_at_its_edges():
    # EE exactly at a threshold is not above it; the 5 % are of the truth, not of the estimate:
    #   truth (0, 0), estimate (0.5, 0): EE 0.5, not > 0.5
    #   truth (0, 0), estimate (3, 0): EE 3, > 0.5 but not > 3
    #   truth (19.5, 0), estimate (20.5, 0): EE 1 > 0.975 = 5 % of 19.5 (though < 5 % of 20.5)
    truth = np.array([[[0.0, 0.0], [0.0, 0.0], [19.5, 0.0]]])
    estimate = np.array([[[0.5, 0.0], [3.0, 0.0], [20.5, 0.0]]])
    assert outlier_percentage(estimate, truth, None, threshold=0.5) == pytest.approx(200 / 3, rel=1e-12)
    assert outlier_percentage(estimate, truth, None, threshold=3.0) == 0.0


@pytest.mark.parametrize("threshold", [0.0, -1.0, np.nan])
def test_outlier_threshold_must_be_positive(threshold):
    with pytest.raises(ValueError, match="threshold"):
        outlier_percentage(HAND_ESTIMATE, HAND_TRUTH, None, threshold=threshold)


@given(st.floats(-20, 20), st.floats(-20, 20))
def test_angular_error_of_opposite_flows_matches_the_formula(u, v):
    g2 = u * u + v * v
    gt = np.array([[[u, v]]])
    expected = np.degrees(np.arccos((1 - g2) / (1 + g2)))
    assert angular_error(-gt, gt, np.ones((1, 1), bool)) == pytest.approx(expected, abs=1e-6)


def test_angular_error_of_a_right_angle_in_space_time():
    # (1, 0, 1) and (-1, 0, 1) are perpendicular: 90 degrees
    assert angular_error(np.array([[[1.0, 0.0]]]), np.array([[[-1.0, 0.0]]]), None) == pytest.approx(90.0)


def test_metrics_ignore_masked_and_non_finite_pixels():
    gt = np.zeros((2, 2, 2))
    flow = np.zeros((2, 2, 2))
    flow[0, 0] = [100.0, 0.0]  # masked out
    flow[0, 1] = [np.nan, 0.0]  # not finite
    flow[1, 0] = [1.0, 0.0]
    mask = np.array([[False, True], [True, True]])
    metrics = evaluate_flow(flow, gt, mask)
    assert metrics == FlowMetrics(aee=0.5, outlier_pct_0_5px=50.0, outlier_pct_3px=0.0,
                                  angular_error_deg=pytest.approx(22.5), n_pixels=2)


def test_metrics_over_no_pixel_are_nan():
    metrics = evaluate_flow(np.zeros((2, 2, 2)), np.zeros((2, 2, 2)), np.zeros((2, 2), bool))
    assert metrics.n_pixels == 0
    assert np.isnan(metrics.aee) and np.isnan(metrics.angular_error_deg)
    assert np.isnan(metrics.outlier_pct_0_5px) and np.isnan(metrics.outlier_pct_3px)


@pytest.mark.parametrize(
    "call",
    [
        lambda: average_endpoint_error(np.zeros((3, 4, 2)), np.zeros((3, 4, 2)), np.ones((4, 3), bool)),
        lambda: outlier_percentage(np.zeros((3, 4, 2)), np.zeros((3, 5, 2)), None, threshold=3.0),
        lambda: angular_error(np.zeros((3, 4)), np.zeros((3, 4)), None),
        lambda: endpoint_error(np.zeros((3, 4, 2)), np.zeros((3, 4, 2)), np.ones((3, 4))),
    ],
    ids=["mask-shape", "gt-shape", "flow-shape", "mask-dtype"],
)
def test_wrong_shapes_are_rejected_with_their_shapes(call):
    with pytest.raises(ValueError, match=r"\(|bool"):
        call()


def test_mask_error_names_both_shapes():
    with pytest.raises(ValueError, match=r"\(3, 4\).*\(4, 3\)"):
        average_endpoint_error(np.zeros((3, 4, 2)), np.zeros((3, 4, 2)), np.ones((4, 3), bool))


def test_event_mask_marks_pixels_with_events_in_the_half_open_window():
    events = EventArrays(
        np.array([0, 1, 2, 3]), np.array([0, 0, 1, 1]), np.array([1.0, 1.5, 2.0, 2.5]), np.ones(4, np.int8),
    )
    mask = event_mask(events, (2, 4), t_start=1.0, t_end=2.0)  # (1.0, 2.0]: the events at t = 1.5 and 2.0
    expected = np.zeros((2, 4), bool)
    expected[0, 1] = expected[1, 2] = True
    np.testing.assert_array_equal(mask, expected)


def test_flow_warp_loss_is_one_at_zero_flow_and_above_one_at_the_true_flow():
    dt, tau, t0 = 0.005, 0.05, 0.1
    shape = (32, 32)
    events = checkerboard_events(shape, np.array([2.0, -1.0]) / dt, t0 - tau - dt, t0 + dt, square=8)
    window = Window(t0, tau, dt)
    assert flow_warp_loss(events, shape, window, np.zeros(2)) == pytest.approx(1.0)
    assert flow_warp_loss(events, shape, window, np.array([2.0, -1.0])) > 2.0
    assert flow_warp_loss(events, shape, window, np.broadcast_to([2.0, -1.0], shape + (2,))) > 2.0


def test_flow_warp_loss_of_an_empty_window_is_one():
    empty = EventArrays(np.empty(0, np.int64), np.empty(0, np.int64), np.empty(0), np.empty(0, np.int8))
    assert flow_warp_loss(empty, (8, 8), Window(0.1, 0.05, 0.005), np.array([1.0, 0.0])) == 1.0


# --------------------------------------------------------------------------- units


@given(arrays(np.float64, (3, 2), elements=_component), st.floats(1e-4, 1.0))
def test_velocity_conversion_round_trips(flow, dt):
    np.testing.assert_allclose(from_velocity(to_velocity(flow, dt), dt), flow, rtol=1e-12, atol=1e-12)


@given(arrays(np.float64, (3, 2), elements=_component), st.floats(1e-4, 1.0), st.floats(-1.0, 1.0))
def test_displacement_is_velocity_times_interval(flow, dt, interval):
    np.testing.assert_allclose(to_displacement(flow, dt=dt, interval=interval), to_velocity(flow, dt) * interval, rtol=1e-12,
                               atol=1e-9)
    np.testing.assert_allclose(to_displacement(flow, dt=dt, interval=dt), flow, rtol=1e-12)


@pytest.mark.parametrize("dt", [0.0, -0.005, np.nan, np.inf])
def test_units_reject_bad_dt(dt):
    with pytest.raises(ValueError, match="dt"):
        to_velocity(np.zeros(2), dt)
    with pytest.raises(ValueError, match="dt"):
        to_displacement(np.zeros(2), dt=dt, interval=0.01)
