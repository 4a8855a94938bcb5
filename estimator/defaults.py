"""Default parameters of the method, defined once.

The times are those of Nagata, Sekikawa and Aoki (Sensors 2021): a time
window ``tau`` of 50 ms and a shift ``dt`` of 5 ms. Every function of the
estimator that has one of these parameters takes its default from here.
"""

__all__ = ["DEFAULT_DT", "DEFAULT_TAU", "DEFAULT_VARIANCE_SIGMA"]

DEFAULT_TAU = 0.050
"""Time-surface window in seconds: the surface at ``t0`` holds the events of ``(t0 - tau, t0]``."""

DEFAULT_DT = 0.005
"""Shift in seconds between the time surface and the shifted one; the unit of the flow (px per dt)."""

DEFAULT_VARIANCE_SIGMA = 1.0
"""Gaussian blur in pixels of the image of warped events, wherever a variance is computed.

The default of the ``"variance"`` loss, :class:`~estimator.losses.variance.VarianceLoss`,
:func:`~estimator.losses.variance.variance_loss`,
:func:`~estimator.representation.image_of_warped_events`,
:func:`~estimator.metrics.flow_warp_loss` and
:class:`~estimator.solvers.dense_variance.DenseVarianceParams`: the usual choice in
contrast maximisation (on the sharp rectangles of the tests, 0, 0.5 and 1 px all give
the flow within 1e-3 px per dt). Pass ``sigma=0`` for the unblurred image."""
