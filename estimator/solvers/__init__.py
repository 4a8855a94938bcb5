"""Flow solvers: one flow per patch, and dense fields with TV regularisation.

* :mod:`estimator.solvers.patch`: one flow per patch, grid search and quasi-Newton refinement.
* :mod:`estimator.solvers.dense_surface_matching`: the paper's dense method, TV-L1 primal-dual
  on the linearised time-surface residuals, warps, coarse to fine, on the time-surface variant
  ``DenseParams(variant=...)`` (:data:`estimator.representation.SURFACE_VARIANTS`).
* :mod:`estimator.solvers.dense_variance`: the contrast-maximisation baseline made dense with
  the same TV term, by proximal gradient.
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
from estimator.window import Window

__all__ = [
    "DENSE_METHODS",
    "DENSE_PARAMS",
    "DenseParams",
    "DenseResult",
    "DenseVarianceParams",
    "PatchResult",
    "dense_flow",
    "dense_params",
    "dense_surface_matching_flow",
    "dense_variance_flow",
    "estimate_patch_flow",
    "loss_landscape",
    "patch_events",
    "prox_two_abs_linear",
]

DENSE_METHODS = {
    "surface_matching": dense_surface_matching_flow,
    "variance": dense_variance_flow,
}
"""The dense solvers by name: the paper's method and the contrast-maximisation baseline."""

DENSE_PARAMS = {
    "surface_matching": DenseParams,
    "variance": DenseVarianceParams,
}
"""The parameter class of each solver of :data:`DENSE_METHODS`, by the same names."""


def _check_method(method: str) -> None:
    if method not in DENSE_METHODS:
        raise ValueError(f"unknown dense method {method!r}; expected one of {list(DENSE_METHODS)}")


def dense_params(method: str, **options: Any) -> DenseParams | DenseVarianceParams:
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
    DenseParams or DenseVarianceParams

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
    params: DenseParams | DenseVarianceParams | None = None,
) -> DenseResult:
    """Dense flow in px per ``dt`` at ``window.t0`` by the solver called ``method``.

    Parameters
    ----------
    method : str
        A key of :data:`DENSE_METHODS`.
    events : object with ``x, y, t, p`` or tuple
        Events in any order; those of ``(window.start, window.end]`` are used.
    shape : (H, W)
        Sensor size.
    window : Window
        Reference time, window and shift in seconds.
    params : DenseParams or DenseVarianceParams, optional
        That solver's parameters (its defaults when None; see :func:`dense_params`).

    Returns
    -------
    DenseResult
    """
    _check_method(method)
    return DENSE_METHODS[method](events, shape, window, params)
