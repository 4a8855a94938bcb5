"""Optical flow from events: time surfaces, losses, solvers and metrics.

This package never imports :mod:`tsmsim`: it works on any events given as
arrays ``x, y, t, p`` (or an object with those attributes), simulated or real.

Conventions, the same in every module:

* The times of an estimate are one :class:`Window` ``(t0, tau, dt)`` in
  seconds, validated once; functions that take more than one separate time
  take them by keyword.
* Every time interval is half-open, ``(a, b]``: a window's events are those
  with ``t0 - tau < t <= t0 + dt``.
* Flow is in pixels per ``dt`` (see :mod:`estimator.units` to convert).
* The variance is computed on images of warped events blurred by
  :data:`DEFAULT_VARIANCE_SIGMA` px unless told otherwise.

The common case is one call::

    from estimator import Window, estimate_flow
    result = estimate_flow(events, (height, width), Window(t0))
    result.flow, result.velocity, result.data_mask
"""

from estimator.defaults import DEFAULT_DT, DEFAULT_TAU, DEFAULT_VARIANCE_SIGMA
from estimator.denoise import background_activity_filter, background_activity_mask
from estimator.estimate import FlowEstimate, estimate_flow
from estimator.losses import LOSSES, available_losses, make_loss, register_loss
from estimator.metrics import FlowMetrics, evaluate_flow, event_mask
from estimator.representation import (
    DEFAULT_DENSE_VARIANT,
    DEFAULT_SURFACE_VARIANT,
    SURFACE_VARIANTS,
    EventArrays,
    SurfaceVariant,
    TimeSurfaces,
    as_event_arrays,
    available_surface_variants,
    image_of_warped_events,
    time_surfaces,
)
from estimator.solvers import DENSE_METHODS, dense_flow, estimate_patch_flow, loss_landscape
from estimator.window import Window

__all__ = [
    "DENSE_METHODS",
    "DEFAULT_DENSE_VARIANT",
    "DEFAULT_DT",
    "DEFAULT_SURFACE_VARIANT",
    "DEFAULT_TAU",
    "DEFAULT_VARIANCE_SIGMA",
    "LOSSES",
    "SURFACE_VARIANTS",
    "EventArrays",
    "FlowEstimate",
    "FlowMetrics",
    "SurfaceVariant",
    "TimeSurfaces",
    "Window",
    "as_event_arrays",
    "available_losses",
    "available_surface_variants",
    "background_activity_filter",
    "background_activity_mask",
    "dense_flow",
    "estimate_flow",
    "estimate_patch_flow",
    "evaluate_flow",
    "event_mask",
    "image_of_warped_events",
    "loss_landscape",
    "make_loss",
    "register_loss",
    "time_surfaces",
]
