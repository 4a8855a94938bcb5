"""One call for the common case: flow of the events of one window.

:func:`estimate_flow` picks the loss (``method``) and the solver (``dense``),
passes keyword options on to them, and returns a :class:`FlowEstimate`
whose ``flow`` is always a field ``(H, W, 2)`` in px per ``dt`` and whose
``data_mask`` is always the pixels with events in the window, whichever
solver ran.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from estimator.losses.registry import LOSSES, available_losses, loss_options, make_loss
from estimator.metrics import event_mask
from estimator.representation import as_shape, select_window
from estimator.solvers import DENSE_METHODS, DENSE_PARAMS, EVENT_START, WARM_STARTS, dense_flow, dense_params
from estimator.solvers.patch import estimate_patch_flow
from estimator.units import to_velocity
from estimator.window import Window, require_window

__all__ = ["FlowEstimate", "estimate_flow"]

_PATCH_OPTIONS = [
    p.name for p in inspect.signature(estimate_patch_flow).parameters.values() if p.kind is p.KEYWORD_ONLY
]
"""Options of the patch solver (its keyword-only parameters), accepted by ``estimate_flow(..., dense=False)``."""


@dataclass(frozen=True, eq=False)
class FlowEstimate:
    """The flow of one window, as :func:`estimate_flow` returns it.

    Attributes
    ----------
    flow : (H, W, 2) float64
        Flow in px per ``window.dt``, ``[..., 0]`` along x. With
        ``dense=False`` every pixel holds the same global flow.
    data_mask : (H, W) bool
        Pixels with at least one event in ``(window.start, window.end]``
        (:func:`estimator.metrics.event_mask` of ``window.start, window.end``): where the estimate rests on
        data. Elsewhere the dense solvers fill the flow in from the
        neighbours through TV. (The dense surface-matching solver's own,
        narrower mask of active data terms is ``dense_flow(...).data_mask``.)
    window : Window
        The times of the estimate.
    method : str
        The loss: a key of :data:`~estimator.solvers.DENSE_METHODS` (dense)
        or of :data:`~estimator.losses.registry.LOSSES` (global).
    info : dict
        ``solver`` (``"dense"`` or ``"global"``), ``n_events`` (events in the
        window inside the image), and the solver's own entries: for dense
        those of :class:`~estimator.solvers.DenseResult`, for global
        ``global_flow`` ``[u, v]`` px per dt, ``loss`` and ``iterations``.
    intensity : (H, W) float32 or None
        The log intensity at ``window.end`` where the method estimates one
        (``"reconstruction"``; up to a per-pixel offset events cannot see), else None.
    state : object or None
        For a method of :data:`~estimator.solvers.WARM_STARTS`, what the next window's
        :func:`estimate_flow` takes as ``warm_start``; else None.
    """

    flow: np.ndarray
    data_mask: np.ndarray
    window: Window
    method: str
    info: dict[str, Any] = field(default_factory=dict)
    intensity: np.ndarray | None = None
    state: Any = None

    @property
    def velocity(self) -> np.ndarray:
        """(H, W, 2) float64: the flow in px/s (``flow / window.dt``)."""
        return to_velocity(self.flow, self.window.dt)


def _accepted_options(method: str, dense: bool) -> list[str]:
    if dense:
        return [f.name for f in fields(DENSE_PARAMS[method])]
    return list(loss_options(method)) + _PATCH_OPTIONS


def estimate_flow(
    events: Any, shape: tuple[int, int], window: Window, method: str = "surface_matching", *,
    dense: bool = True, warm_start: Any = None, **options: Any,
) -> FlowEstimate:
    """Estimate the flow at ``window.t0`` from the events of the window.

    Parameters
    ----------
    events : object with ``x, y, t, p`` or tuple
        Events in any order (see :func:`estimator.representation.as_event_arrays`);
        those of ``(window.start, window.end]`` inside the image are used.
    shape : (H, W)
        Sensor size in pixels.
    window : Window
        Reference time ``t0``, time-surface window ``tau`` and shift ``dt``, seconds.
    method : str
        The loss: ``"surface_matching"`` (the paper's), ``"variance"``
        (contrast maximisation) or, dense only, ``"reconstruction"`` (joint intensity
        and flow, :mod:`estimator.solvers.reconstruction`; its slices may reach back
        before ``window.start``); with ``dense=False`` any registered loss.
    dense : bool
        True: a flow per pixel by the dense TV solver of ``method``
        (:func:`estimator.solvers.dense_flow`). False: one global flow for the
        whole image by the patch solver (:func:`estimator.solvers.estimate_patch_flow`),
        broadcast to every pixel.
    warm_start : optional
        The ``state`` of the previous window's estimate, for a dense method of
        :data:`~estimator.solvers.WARM_STARTS` (``"reconstruction"``): its solver starts
        from that solution shifted to this window. None: a cold start.
    **options
        With ``dense=True``: fields of the solver's parameters
        (:data:`~estimator.solvers.DENSE_PARAMS`, e.g. ``lambda_tv``, the
        time-surface ``variant`` for ``"surface_matching"``, ``sigma`` for
        ``"variance"``). With ``dense=False``: the loss's options
        (:func:`~estimator.losses.registry.loss_options`, e.g. ``rho``,
        ``variant``, ``sigma``) and the patch solver's (``search_radius``, ``grid_step``,
        ``refine``, ``coarse_step``, ``optimizer``).

    Returns
    -------
    FlowEstimate
        ``flow`` (H, W, 2) in px per ``dt``, ``data_mask``, ``window``, ``method``, ``info``.

    Raises
    ------
    ValueError
        For an unknown ``method`` (listing those available for this ``dense``),
        a bad shape or a bad option value, or a ``warm_start`` for a method that
        takes none.
    TypeError
        If ``window`` is not a :class:`~estimator.window.Window`, or for an
        unknown option (naming it and listing the accepted ones).

    Examples
    --------
    >>> result = estimate_flow(events, (260, 346), Window(0.1), lambda_tv=2.0)  # doctest: +SKIP
    >>> result.velocity[result.data_mask].mean(axis=0)  # px/s  # doctest: +SKIP
    """
    h, w = as_shape(shape)
    window = require_window(window)
    registry = DENSE_METHODS if dense else LOSSES
    if method not in registry:
        known = list(DENSE_METHODS) if dense else available_losses()
        raise ValueError(f"unknown method {method!r} for dense={dense}; expected one of {known}")
    if warm_start is not None and not (dense and method in WARM_STARTS):
        raise ValueError(f"method {method!r} (dense={dense}) takes no warm_start; dense methods that do: "
                         f"{sorted(WARM_STARTS)}")
    accepted = _accepted_options(method, dense)
    unknown = sorted(set(options) - set(accepted))
    if unknown:
        solver = "dense" if dense else "global (dense=False)"
        raise TypeError(f"method {method!r}, {solver}, has no option(s) {unknown}; it accepts {accepted}")

    ev = select_window(events, (h, w), t_start=window.start, t_end=window.end)
    info: dict[str, Any] = {"solver": "dense" if dense else "global", "n_events": int(ev.t.shape[0])}
    intensity = state = None
    if dense:
        params = dense_params(method, **options)
        source = ev
        if method in EVENT_START:
            start = EVENT_START[method](window, params)
            if start < window.start:
                source = select_window(events, (h, w), t_start=start, t_end=window.end)
        result = dense_flow(method, source, (h, w), window, params, state=warm_start)
        flow = result.flow
        info.update(result.info)
        intensity = getattr(result, "intensity", None)
        state = getattr(result, "state", None)
    else:
        loss_keys = set(loss_options(method))
        loss = make_loss(method, ev, (h, w), window, **{k: v for k, v in options.items() if k in loss_keys})
        patch = estimate_patch_flow(loss, **{k: v for k, v in options.items() if k not in loss_keys})
        flow = np.broadcast_to(patch.flow, (h, w, 2)).copy()
        info.update(global_flow=[float(c) for c in patch.flow], loss=patch.loss, iterations=patch.iterations)
    data_mask = event_mask(ev, (h, w), t_start=window.start, t_end=window.end)
    return FlowEstimate(flow=flow, data_mask=data_mask, window=window, method=method, info=info,
                        intensity=intensity, state=state)
