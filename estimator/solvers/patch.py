"""One flow per patch: a grid search over the loss, then quasi-Newton refinement.

:func:`estimate_patch_flow` evaluates a loss (see :mod:`estimator.losses`) on
a square grid of single flows ``[-R, R]^2`` with spacing ``grid_step``,
takes the best grid point, and refines it with L-BFGS-B using the loss's
exact gradient. The refinement is bounded to the grid cells around the best
point (clipped to the search box): the grid has already shown the loss to be
higher further out, and the surface-matching loss jumps at integer offsets,
across which a quasi-Newton step has no business. Ties on the grid go to the
point nearest zero flow, so a loss that is flat (an empty window) gives
flow ``(0, 0)``.

:func:`patch_events` cuts a patch out of a recording and shifts its
coordinates so that the patch is an image of its own.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from scipy.optimize import minimize

from estimator.losses.registry import GridLoss, Loss
from estimator.representation import EventArrays, as_event_arrays

__all__ = [
    "DEFAULT_COARSE_STEP", "DEFAULT_GRID_STEP", "DEFAULT_SEARCH_RADIUS", "Patch", "PatchResult",
    "estimate_patch_flow", "loss_landscape", "patch_events",
]

DEFAULT_SEARCH_RADIUS = 3.0
"""Half width of the square of flows searched, px per dt."""

DEFAULT_GRID_STEP = 0.25
"""Spacing of the final grid search, px per dt."""

DEFAULT_COARSE_STEP = 1.0
"""Spacing of the first, whole-box grid search, px per dt."""

REFINE_FTOL = 1e-9
"""L-BFGS-B stops when the loss, scaled by the grid's spread, falls by less than this (relative)."""

REFINE_GTOL = 1e-6
"""L-BFGS-B stops when the scaled projected gradient is below this, per px per dt."""

REFINE_MAX_ITERATIONS = 50
"""At most this many L-BFGS-B iterations."""


@dataclass(frozen=True, eq=False)
class PatchResult:
    """Result of :func:`estimate_patch_flow`.

    Attributes
    ----------
    flow : (2,) float64
        Estimated flow ``(u, v)`` in px per dt.
    loss : float
        Loss at ``flow``.
    landscape : (ny, nx) float64
        Loss at each grid flow ``(grid_u[i], grid_v[j])`` in ``landscape[j, i]``.
    grid_u : (nx,) float64
        x components of the grid, px per dt.
    grid_v : (ny,) float64
        y components of the grid, px per dt.
    iterations : int
        L-BFGS-B iterations of the refinement (0 without it).
    """

    flow: np.ndarray
    loss: float
    landscape: np.ndarray
    grid_u: np.ndarray
    grid_v: np.ndarray
    iterations: int


class Patch(NamedTuple):
    """Events of a rectangular patch, in the patch's own coordinates.

    Attributes
    ----------
    events : EventArrays
        Events with ``x0 <= x < x1`` and ``y0 <= y < y1``, shifted by ``(-x0, -y0)``.
    shape : (H, W)
        ``(y1 - y0, x1 - x0)``.
    origin : (x0, y0)
        Where the patch's pixel ``(0, 0)`` lies in the full image.
    """

    events: EventArrays
    shape: tuple[int, int]
    origin: tuple[int, int]


def patch_events(events: Any, x0: int, y0: int, x1: int, y1: int) -> Patch:
    """Select the events of the patch ``[x0, x1) x [y0, y1)`` and shift them to its origin.

    Parameters
    ----------
    events : object with ``x, y, t, p`` or tuple
        Events of the full image; see :func:`estimator.representation.as_event_arrays`.
    x0, y0, x1, y1 : int
        Patch bounds in pixels, ``x0 < x1`` and ``y0 < y1`` (half-open).

    Returns
    -------
    Patch
        The patch's events in its own coordinates, its shape and origin, ready
        for ``make_loss(name, patch.events, patch.shape, t0, tau, dt)``.
    """
    bounds = (x0, y0, x1, y1)
    if not all(isinstance(b, (int, np.integer)) for b in bounds) or x1 <= x0 or y1 <= y0:
        raise ValueError(f"patch bounds must be integers with x0 < x1 and y0 < y1, got {bounds!r}")
    ev = as_event_arrays(events)
    keep = (ev.x >= x0) & (ev.x < x1) & (ev.y >= y0) & (ev.y < y1)
    shifted = EventArrays(ev.x[keep] - x0, ev.y[keep] - y0, ev.t[keep], ev.p[keep])
    return Patch(shifted, (int(y1 - y0), int(x1 - x0)), (int(x0), int(y0)))


def loss_landscape(loss: Loss, u_range: Any, v_range: Any) -> np.ndarray:
    """Loss at every single flow ``(u_range[i], v_range[j])``, for plotting.

    Parameters
    ----------
    loss : Loss
        Any loss; one with ``evaluate_grid`` is evaluated in one batched call.
    u_range, v_range : (nx,), (ny,) array_like
        Flow components in px per dt.

    Returns
    -------
    (ny, nx) float64
        ``landscape[j, i]`` is the loss at ``(u_range[i], v_range[j])``.
    """
    gu = np.asarray(u_range, dtype=np.float64).reshape(-1)
    gv = np.asarray(v_range, dtype=np.float64).reshape(-1)
    if isinstance(loss, GridLoss):
        return loss.evaluate_grid(gu, gv)
    return np.array([[loss(np.array([u, v]))[0] for u in gu] for v in gv])


def estimate_patch_flow(
    loss: Loss, search_radius: float = DEFAULT_SEARCH_RADIUS, grid_step: float = DEFAULT_GRID_STEP,
    refine: bool = True, coarse_step: float | None = DEFAULT_COARSE_STEP,
) -> PatchResult:
    """One flow for a patch: grid search, then L-BFGS-B from the best grid point.

    Parameters
    ----------
    loss : Loss
        A loss of a single flow, e.g. from :func:`estimator.losses.make_loss`.
    search_radius : float
        Flows in ``[-search_radius, search_radius]^2`` px per dt are searched, ``> 0``.
    grid_step : float
        Spacing of the final grid in px per dt, ``0 < grid_step <= search_radius``.
    refine : bool
        Refine the best grid point with L-BFGS-B and the loss's gradient,
        bounded to the grid cells around it (inside the search box).
    coarse_step : float or None
        If larger than ``grid_step``: first search the whole box with this
        spacing, then a ``grid_step`` grid reaching ``coarse_step`` around the
        best coarse point. ``None`` searches the whole box at ``grid_step``.

    Returns
    -------
    PatchResult
        ``landscape``, ``grid_u`` and ``grid_v`` are those of the ``grid_step``
        grid (the whole box when ``coarse_step`` is None).
    """
    radius = _positive("search_radius", search_radius)
    step = _positive("grid_step", grid_step)
    if step > radius:
        raise ValueError(f"grid_step must be at most search_radius={radius!r} px per dt, got {step!r}")
    centre = np.zeros(2)
    if coarse_step is not None and _positive("coarse_step", coarse_step) > step:
        coarse = _grid(0.0, radius, coarse_step, radius)
        centre = _best(loss_landscape(loss, coarse, coarse), coarse, coarse, np.zeros(2))[0]
        reach = coarse_step
    else:
        reach = radius
    grid_u = _grid(centre[0], reach, step, radius)
    grid_v = _grid(centre[1], reach, step, radius)
    landscape = loss_landscape(loss, grid_u, grid_v)
    start, best_loss = _best(landscape, grid_u, grid_v, centre)
    spread = float(landscape.max() - landscape.min())
    if not refine or spread == 0.0:
        return PatchResult(start, best_loss, landscape, grid_u, grid_v, 0)
    bounds = [(max(c - step, -radius), min(c + step, radius)) for c in start]
    # Scale the objective to O(1) so that the stopping rule does not depend on the loss's units.
    result = minimize(
        lambda flow: tuple(part / spread for part in loss(flow)), start, jac=True, method="L-BFGS-B",
        bounds=bounds, options={"ftol": REFINE_FTOL, "gtol": REFINE_GTOL, "maxiter": REFINE_MAX_ITERATIONS},
    )
    refined_loss = float(result.fun) * spread
    if refined_loss < best_loss:
        return PatchResult(np.asarray(result.x, dtype=np.float64), refined_loss, landscape, grid_u, grid_v, int(result.nit))
    return PatchResult(start, best_loss, landscape, grid_u, grid_v, int(result.nit))


def _positive(label: str, value: float) -> float:
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{label} must be a positive flow in px per dt, got {value!r}")
    return float(value)


def _grid(centre: float, reach: float, step: float, radius: float) -> np.ndarray:
    """``centre + step * k`` for integers ``|step * k| <= reach``, inside ``[-radius, radius]``."""
    half = int(np.floor(reach / step + 1e-9))
    grid = centre + step * np.arange(-half, half + 1, dtype=np.float64)
    return grid[np.abs(grid) <= radius + 1e-9 * step]


def _best(landscape: np.ndarray, grid_u: np.ndarray, grid_v: np.ndarray, centre: np.ndarray):
    """Grid flow of least loss (ties: the one nearest ``centre``) and its loss."""
    if not np.all(np.isfinite(landscape)):
        raise ValueError(f"the loss gave {np.count_nonzero(~np.isfinite(landscape))} non-finite values on the grid")
    gv, gu = np.meshgrid(grid_v, grid_u, indexing="ij")
    ties = np.flatnonzero(landscape == landscape.min())
    distance = (gu.flat[ties] - centre[0]) ** 2 + (gv.flat[ties] - centre[1]) ** 2
    best = ties[np.argmin(distance)]
    return np.array([gu.flat[best], gv.flat[best]]), float(landscape.flat[best])
