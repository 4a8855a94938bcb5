"""Flow solvers: one flow per patch, and dense fields with TV regularisation.

* :mod:`estimator.solvers.patch`: one flow per patch, grid search and quasi-Newton refinement.
* :mod:`estimator.solvers.dense_surface_matching`: the paper's dense method, TV-L1 primal-dual
  on the linearised time-surface residuals, warps, coarse to fine.
* :mod:`estimator.solvers.dense_variance`: the contrast-maximisation baseline made dense with
  the same TV term, by proximal gradient.
* :mod:`estimator.solvers.tv`: the shared TV and primal-dual building blocks and pyramid helpers.

All flows are in pixels per ``dt``. :func:`dense_flow` picks a dense solver by name.
"""

from typing import Any

from estimator.solvers.dense_surface_matching import (
    DenseParams,
    DenseResult,
    dense_surface_matching_flow,
    prox_two_abs_linear,
)
from estimator.solvers.dense_variance import DenseVarianceParams, dense_variance_flow

DENSE_METHODS = {
    "surface_matching": dense_surface_matching_flow,
    "variance": dense_variance_flow,
}
"""The dense solvers by name: the paper's method and the contrast-maximisation baseline."""


def dense_flow(
    method: str, events: Any, shape: tuple[int, int], t0: float, tau: float, dt: float,
    params: DenseParams | DenseVarianceParams | None = None,
) -> DenseResult:
    """Dense flow in px per ``dt`` at ``t0`` by the solver called ``method`` (a key of :data:`DENSE_METHODS`).

    ``params`` is that solver's parameter object (its defaults when None);
    the other arguments are those of :func:`dense_surface_matching_flow`.
    """
    if method not in DENSE_METHODS:
        raise ValueError(f"unknown dense method {method!r}; expected one of {list(DENSE_METHODS)}")
    solve = DENSE_METHODS[method]
    if params is None:
        return solve(events, shape, t0, tau, dt)
    return solve(events, shape, t0, tau, dt, params)


__all__ = [
    "DENSE_METHODS",
    "DenseParams",
    "DenseResult",
    "DenseVarianceParams",
    "dense_flow",
    "dense_surface_matching_flow",
    "dense_variance_flow",
    "prox_two_abs_linear",
]
