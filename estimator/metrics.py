"""Flow accuracy: endpoint error, outliers, angular error, and the flow warp loss.

All metrics compare an estimated flow with a ground truth in the *same* unit
(px per ``dt`` throughout the estimator; see :mod:`estimator.units`) and
are taken over a mask: by default in this project the pixels with at least
one event in the window (:func:`event_mask`) where the ground truth is
valid. Pixels whose ground truth or estimate is not finite are left out as
well. A mean over no pixel is NaN (and ``n_pixels`` says 0).

* Endpoint error ``EE = |u - u_gt|``, its mean ``AEE``.
* Outliers (the KITTI rule with two thresholds): ``EE > threshold`` and
  ``EE > 5 %`` of ``|u_gt|``, reported at each of
  :data:`OUTLIER_THRESHOLDS_PX_PER_DT` = 0.5 and 3 px per dt. The threshold
  is in the unit of the flows passed, px per ``dt`` for the estimator's
  flows (pass displacements over the benchmark's interval to get KITTI's
  3 px). At the paper's dt = 5 ms a 3 px per dt error is 600 px/s, so the
  3 px rate is almost always 0; the 0.5 px rate is the one that tells
  estimates apart.
* Angular error (Barron, Fleet and Beauchemin, IJCV 12, 1994): the angle
  between the space-time vectors ``(u, v, 1)`` and ``(u_gt, v_gt, 1)``.
* Flow warp loss (Stoffregen et al., ECCV 2020): ``Var(IWE(u)) / Var(IWE(0))``,
  how much sharper the image of warped events gets; no ground truth needed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from estimator.defaults import DEFAULT_VARIANCE_SIGMA
from estimator.representation import as_shape, image_of_warped_events, select_window
from estimator.window import Window, require_window

__all__ = [
    "OUTLIER_RELATIVE",
    "OUTLIER_THRESHOLDS_PX_PER_DT",
    "FlowMetrics",
    "angular_error",
    "average_endpoint_error",
    "endpoint_error",
    "evaluate_flow",
    "event_mask",
    "flow_warp_loss",
    "outlier_percentage",
]

OUTLIER_THRESHOLDS_PX_PER_DT = (0.5, 3.0)
"""The endpoint errors above which :func:`evaluate_flow` counts outliers, px per dt (the flows' unit):
0.5, where estimates at dt = 5 ms differ, and KITTI's 3. An outlier also exceeds
:data:`OUTLIER_RELATIVE` of the ground-truth magnitude."""

OUTLIER_RELATIVE = 0.05
"""An outlier's endpoint error also exceeds this fraction of the ground-truth magnitude (KITTI 2015)."""


def _flow_pair(flow: Any, gt: Any) -> tuple[np.ndarray, np.ndarray]:
    flow = np.asarray(flow, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    if flow.ndim != 3 or flow.shape[2] != 2:
        raise ValueError(f"flow must have shape (H, W, 2), got {flow.shape}")
    if gt.shape != flow.shape:
        raise ValueError(f"ground truth must have the flow's shape {flow.shape}, got {gt.shape}")
    return flow, gt


def _valid(flow: np.ndarray, gt: np.ndarray, mask: Any) -> np.ndarray:
    """Mask of the pixels to evaluate: ``mask`` (all if None) where both flows are finite."""
    finite = np.isfinite(flow).all(axis=2) & np.isfinite(gt).all(axis=2)
    if mask is None:
        return finite
    mask = np.asarray(mask)
    if mask.shape != flow.shape[:2]:
        raise ValueError(f"mask must have shape {flow.shape[:2]} (the flow's H, W), got {mask.shape}")
    if mask.dtype != bool:
        raise ValueError(f"mask must be a boolean array, got dtype {mask.dtype}")
    return mask & finite


def _mean(values: np.ndarray) -> float:
    return float(values.mean()) if values.size else float("nan")


def endpoint_error(flow: Any, gt: Any, mask: Any = None) -> np.ndarray:
    """Per-pixel endpoint error ``|flow - gt|``.

    Parameters
    ----------
    flow, gt : (H, W, 2) array_like
        Estimate and ground truth, same unit.
    mask : (H, W) bool, optional
        Pixels to evaluate (all by default).

    Returns
    -------
    (H, W) float64
        The error, NaN outside the mask and where either flow is not finite.
    """
    flow, gt = _flow_pair(flow, gt)
    valid = _valid(flow, gt, mask)
    error = np.full(flow.shape[:2], np.nan)
    error[valid] = np.linalg.norm(flow[valid] - gt[valid], axis=1)
    return error


def average_endpoint_error(flow: Any, gt: Any, mask: Any) -> float:
    """Mean endpoint error over ``mask`` (None: all pixels); NaN if no pixel counts."""
    error = endpoint_error(flow, gt, mask)
    return _mean(error[np.isfinite(error)])


def outlier_percentage(flow: Any, gt: Any, mask: Any, *, threshold: float) -> float:
    """Percentage of outliers: masked pixels with ``EE > threshold`` and ``EE > 5 % |gt|`` (the KITTI rule).

    Parameters
    ----------
    flow, gt : (H, W, 2) array_like
        Estimate and ground truth, same unit (px per dt in the estimator).
    mask : (H, W) bool or None
        Pixels to evaluate (None: all).
    threshold : float
        Endpoint error in the flows' unit (px per dt for the estimator's
        flows), ``> 0``; :data:`OUTLIER_THRESHOLDS_PX_PER_DT` holds the two
        that :func:`evaluate_flow` reports.

    Returns
    -------
    float
        Percentage, 0-100; NaN if no pixel counts.
    """
    if not (np.isfinite(threshold) and threshold > 0):
        raise ValueError(f"threshold must be a finite endpoint error > 0 (px per dt), got {threshold!r}")
    flow, gt = _flow_pair(flow, gt)
    valid = _valid(flow, gt, mask)
    error = np.linalg.norm(flow[valid] - gt[valid], axis=1)
    magnitude = np.linalg.norm(gt[valid], axis=1)
    outlier = (error > threshold) & (error > OUTLIER_RELATIVE * magnitude)
    return 100.0 * _mean(outlier.astype(np.float64))


def angular_error(flow: Any, gt: Any, mask: Any) -> float:
    """Mean angular error in degrees between ``(u, v, 1)`` and ``(u_gt, v_gt, 1)`` (Barron et al.).

    Computed as ``atan2(|a x b|, a . b)``, accurate for small angles too.
    NaN if no pixel counts.
    """
    flow, gt = _flow_pair(flow, gt)
    valid = _valid(flow, gt, mask)
    ones = np.ones((int(valid.sum()), 1))
    a = np.concatenate([flow[valid], ones], axis=1)
    b = np.concatenate([gt[valid], ones], axis=1)
    cross = np.linalg.norm(np.cross(a, b), axis=1)
    dot = np.einsum("ij,ij->i", a, b)
    return _mean(np.degrees(np.arctan2(cross, dot)))


@dataclass(frozen=True)
class FlowMetrics:
    """Accuracy of a flow against ground truth over a mask.

    Attributes
    ----------
    aee : float
        Average endpoint error, in the flows' unit (px per dt in the estimator).
    outlier_pct_0_5px : float
        Percentage (0-100) of pixels with ``EE > 0.5`` px per dt (the flows'
        unit) and ``EE >`` :data:`OUTLIER_RELATIVE` ``|gt|``.
    outlier_pct_3px : float
        The same with ``EE > 3`` px per dt (KITTI's threshold).
    angular_error_deg : float
        Mean angular error, degrees.
    n_pixels : int
        Pixels evaluated (the others are NaN when this is 0).
    """

    aee: float
    outlier_pct_0_5px: float
    outlier_pct_3px: float
    angular_error_deg: float
    n_pixels: int


def evaluate_flow(flow: Any, gt: Any, mask: Any) -> FlowMetrics:
    """All of :class:`FlowMetrics` for ``flow`` against ``gt`` over ``mask`` (None: all pixels).

    Parameters
    ----------
    flow, gt : (H, W, 2) array_like
        Estimate and ground truth in px per dt (the outlier thresholds are in that unit).
    mask : (H, W) bool or None
        Pixels to evaluate, e.g. ``event_mask(events, shape, window) & gt_valid``.

    Returns
    -------
    FlowMetrics
    """
    flow, gt = _flow_pair(flow, gt)
    small, large = OUTLIER_THRESHOLDS_PX_PER_DT
    return FlowMetrics(
        aee=average_endpoint_error(flow, gt, mask),
        outlier_pct_0_5px=outlier_percentage(flow, gt, mask, threshold=small),
        outlier_pct_3px=outlier_percentage(flow, gt, mask, threshold=large),
        angular_error_deg=angular_error(flow, gt, mask),
        n_pixels=int(_valid(flow, gt, mask).sum()),
    )


def event_mask(events: Any, shape: tuple[int, int], *, t_start: float, t_end: float) -> np.ndarray:
    """Pixels with at least one event in ``(t_start, t_end]``: (H, W) bool.

    Parameters
    ----------
    events : object with ``x, y, t, p`` or tuple
        Events in any order.
    shape : (H, W)
        Image size; events outside it are left out.
    t_start, t_end : float
        Window in seconds, keyword only: events with ``t_start < t <= t_end``
        count. For an estimation :class:`~estimator.window.Window` ``w``,
        ``t_start=w.start, t_end=w.end`` gives the pixels with data, the
        default mask of the metrics in this project (with valid ground truth)
        and ``FlowEstimate.data_mask``.

    Returns
    -------
    (H, W) bool
    """
    h, w = as_shape(shape)
    ev = select_window(events, (h, w), t_start=t_start, t_end=t_end)
    mask = np.zeros((h, w), bool)
    mask[ev.y, ev.x] = True
    return mask


def flow_warp_loss(
    events: Any, shape: tuple[int, int], window: Window, flow: Any, *, sigma: float = DEFAULT_VARIANCE_SIGMA,
) -> float:
    """Flow warp loss ``Var(IWE(flow)) / Var(IWE(0))``: above 1 when the flow sharpens the events.

    The images of warped events are those of the ``"variance"`` loss: the
    events of ``(window.start, window.end]`` warped to ``window.t0``.

    Parameters
    ----------
    events : object with ``x, y, t, p`` or tuple
        Events in any order.
    shape : (H, W)
        Image size.
    window : Window
        Reference time, window and shift; ``window.dt`` is the flow's unit.
    flow : (2,) or (H, W, 2) array_like
        Flow in px per ``dt``.
    sigma : float
        Blur of the images of warped events, px (default
        :data:`~estimator.defaults.DEFAULT_VARIANCE_SIGMA`, the variance loss's own).

    Returns
    -------
    float
        The ratio; 1.0 when ``Var(IWE(0))`` is 0 (no event: no flow is better than another).
    """
    window = require_window(window)
    times = dict(t_ref=window.t0, dt=window.dt, t_start=window.start, t_end=window.end, sigma=sigma)
    sharp = image_of_warped_events(events, shape, flow, **times)
    still = image_of_warped_events(events, shape, np.zeros(2), **times)
    reference = float(still.var())
    if reference == 0.0:
        return 1.0
    return float(sharp.var()) / reference
