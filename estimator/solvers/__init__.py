"""Flow solvers: one flow per patch, and dense fields with TV regularisation.

* :mod:`estimator.solvers.patch`: one flow per patch, grid search and quasi-Newton refinement.
* :mod:`estimator.solvers.dense_surface_matching`: the paper's dense method, TV-L1 primal-dual
  on the linearised time-surface residuals, warps, coarse to fine, on the time-surface variant
  ``DenseParams(variant=...)`` (:data:`estimator.representation.SURFACE_VARIANTS`).
* :mod:`estimator.solvers.dense_variance`: the contrast-maximisation baseline made dense with
  the same TV term, by proximal gradient.
* :mod:`estimator.solvers.reconstruction`: the Reconstruction baseline (Bardow et al., CVPR 2016),
  log intensity and flow jointly over a window of time slices, by preconditioned primal-dual.
* :mod:`estimator.solvers.tv`: the shared TV and primal-dual building blocks and pyramid helpers.

All flows are in pixels per ``dt``. :func:`dense_flow` picks a dense solver by name and
takes a :class:`~estimator.window.Window`; :func:`dense_params` builds its parameters
from keyword options.
"""

from dataclasses import fields
from typing import Any

from estimator.solvers.dense_surface_matching import (
    DenseParams,
    DenseResult,
    dense_surface_matching_flow,
    prox_two_abs_linear,
)
from estimator.solvers.dense_variance import DenseVarianceParams, dense_variance_flow
from estimator.solvers.patch import PatchResult, estimate_patch_flow, loss_landscape, patch_events
from estimator.solvers.reconstruction import (
    ReconstructionParams,
    ReconstructionResult,
    ReconstructionState,
    reconstruction_flow,
    reconstruction_start,
)
from estimator.window import Window

__all__ = [
    "DENSE_METHODS",
    "DENSE_PARAMS",
    "EVENT_START",
    "WARM_STARTS",
    "DenseParams",
    "DenseResult",
    "DenseVarianceParams",
    "PatchResult",
    "ReconstructionParams",
    "ReconstructionResult",
    "ReconstructionState",
    "dense_flow",
    "dense_params",
    "dense_surface_matching_flow",
    "dense_variance_flow",
    "estimate_patch_flow",
    "loss_landscape",
    "patch_events",
    "prox_two_abs_linear",
    "reconstruction_flow",
    "reconstruction_start",
]

DENSE_METHODS = {
    "surface_matching": dense_surface_matching_flow,
    "variance": dense_variance_flow,
    "reconstruction": reconstruction_flow,
}
"""The dense solvers by name: the paper's method, the contrast-maximisation baseline and the
Reconstruction baseline (joint intensity and flow)."""

DENSE_PARAMS = {
    "surface_matching": DenseParams,
    "variance": DenseVarianceParams,
    "reconstruction": ReconstructionParams,
}
"""The parameter class of each solver of :data:`DENSE_METHODS`, by the same names."""


WARM_STARTS = frozenset({"reconstruction"})
"""Solvers that start from the previous window's solution when given its ``state``
(:func:`dense_flow`'s ``state``; a sequence passes it from window to window)."""

EVENT_START = {"reconstruction": reconstruction_start}
"""Solvers whose events may start before ``window.start``: ``fn(window, params) -> start`` in s.
The others use the events of ``(window.start, window.end]``."""


def _check_method(method: str) -> None:
    if method not in DENSE_METHODS:
        raise ValueError(f"unknown dense method {method!r}; expected one of {list(DENSE_METHODS)}")


def dense_params(method: str, **options: Any) -> DenseParams | DenseVarianceParams | ReconstructionParams:
    """The parameters of the dense solver ``method`` with ``options`` replacing defaults.

    Parameters
    ----------
    method : str
        A key of :data:`DENSE_METHODS`.
    **options
        Fields of that solver's parameter class (:data:`DENSE_PARAMS`), e.g.
        ``lambda_tv=2.0``; each is validated by the class.

    Returns
    -------
    DenseParams, DenseVarianceParams or ReconstructionParams

    Raises
    ------
    ValueError
        For an unknown method (listing the known ones) or a bad value.
    TypeError
        For an option the solver does not have, naming it and listing the accepted ones.
    """
    _check_method(method)
    params_class = DENSE_PARAMS[method]
    accepted = [f.name for f in fields(params_class)]
    unknown = sorted(set(options) - set(accepted))
    if unknown:
        raise TypeError(f"dense method {method!r} has no option(s) {unknown}; it accepts {accepted}")
    return params_class(**options)


def dense_flow(
    method: str, events: Any, shape: tuple[int, int], window: Window,
    params: DenseParams | DenseVarianceParams | ReconstructionParams | None = None, *, state: Any = None,
) -> DenseResult:
    """Dense flow in px per ``dt`` at ``window.t0`` by the solver called ``method``.

    Parameters
    ----------
    method : str
        A key of :data:`DENSE_METHODS`.
    events : object with ``x, y, t, p`` or tuple
        Events in any order; those of ``(window.start, window.end]`` are used (for a method
        of :data:`EVENT_START`, those from its own start).
    shape : (H, W)
        Sensor size.
    window : Window
        Reference time, window and shift in seconds.
    params : DenseParams, DenseVarianceParams or ReconstructionParams, optional
        That solver's parameters (its defaults when None; see :func:`dense_params`).
    state : optional
        For a method of :data:`WARM_STARTS`: the ``state`` of the previous window's
        result, a warm start (ignored by the solver where the windows do not line up).

    Returns
    -------
    DenseResult
        For ``"reconstruction"`` a :class:`ReconstructionResult`, with the log intensity
        and the ``state`` for the next window.

    Raises
    ------
    ValueError
        For an unknown method, or a ``state`` given to a method that takes none.
    """
    _check_method(method)
    if state is None:
        return DENSE_METHODS[method](events, shape, window, params)
    if method not in WARM_STARTS:
        raise ValueError(f"dense method {method!r} takes no warm-start state; those that do: {sorted(WARM_STARTS)}")
    return DENSE_METHODS[method](events, shape, window, params, state=state)
