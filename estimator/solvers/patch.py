"""One flow per patch: a grid search over the loss, then quasi-Newton refinement.

:func:`estimate_patch_flow` evaluates a loss (see :mod:`estimator.losses`) on
a coarse grid of single flows over the search box ``[-R, R]^2`` (step 1 px
per dt), then on a fine grid (step ``grid_step``) around the best coarse
point, and refines the best fine point with the loss's exact gradient: by
default a projected BFGS written for two unknowns, or scipy's L-BFGS-B. The
refinement is bounded to the fine grid cells around the best point (inside
the search box): the grid has already shown the loss to be higher further
out, and the surface-matching loss jumps at integer offsets, across which a
quasi-Newton step has no business. Ties on a grid go to the point nearest
its centre (zero flow for the coarse grid), so a flat loss (an empty
window) gives flow ``(0, 0)``.

:func:`patch_events` cuts a patch out of a recording and shifts its
coordinates so that the patch is an image of its own.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from scipy.optimize import minimize

from estimator.losses.registry import Loss
from estimator.representation import EventArrays, as_event_arrays

__all__ = [
    "DEFAULT_COARSE_STEP", "DEFAULT_GRID_STEP", "DEFAULT_SEARCH_RADIUS", "Patch", "PatchResult",
    "estimate_patch_flow", "loss_landscape", "patch_events", "refine_patch_flow",
]

DEFAULT_SEARCH_RADIUS = 3.0
"""Half width of the square of flows searched, px per dt."""

DEFAULT_GRID_STEP = 0.25
"""Spacing of the final grid search, px per dt."""

DEFAULT_COARSE_STEP = 1.0
"""Spacing of the first, whole-box grid search, px per dt."""

REFINE_XTOL = 1e-3
"""The BFGS refinement stops when a step moves the flow by less than this, px per dt."""

REFINE_MAX_ITERATIONS = 50
"""At most this many refinement iterations."""

ARMIJO = 1e-4
"""Sufficient-decrease constant of the BFGS line search."""

LBFGSB_FTOL = 1e-9
"""L-BFGS-B stops when the loss, scaled by the grid's spread, falls by less than this (relative)."""

LBFGSB_GTOL = 1e-6
"""L-BFGS-B stops when the scaled projected gradient is below this, per px per dt."""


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
        Iterations of the refinement (0 without it).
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
        for ``make_loss(name, patch.events, patch.shape, window)``.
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
    evaluate_grid = getattr(loss, "evaluate_grid", None)  # a GridLoss; isinstance on a Protocol is slow
    if evaluate_grid is not None:
        return evaluate_grid(gu, gv)
    return np.array([[loss(np.array([u, v]))[0] for u in gu] for v in gv])


def estimate_patch_flow(
    loss: Loss, *, search_radius: float = DEFAULT_SEARCH_RADIUS, grid_step: float = DEFAULT_GRID_STEP,
    refine: bool = True, coarse_step: float | None = DEFAULT_COARSE_STEP, optimizer: str = "bfgs",
) -> PatchResult:
    """One flow for a patch: grid search, then quasi-Newton refinement from the best grid point.

    Parameters
    ----------
    loss : Loss
        A loss of a single flow, e.g. ``make_loss(name, events, shape, window)``
        (:func:`estimator.losses.make_loss`); it holds the window, so the
        solver takes no times. The other parameters are keyword only.
    search_radius : float
        Flows in ``[-search_radius, search_radius]^2`` px per dt are searched, ``> 0``.
    grid_step : float
        Spacing of the final grid in px per dt, ``0 < grid_step <= search_radius``.
    refine : bool
        Refine the best grid point with the loss's gradient, bounded to the
        grid cells around it (inside the search box).
    coarse_step : float or None
        If larger than ``grid_step``: first search the whole box with this
        spacing, then a ``grid_step`` grid reaching ``coarse_step`` around the
        best coarse point. ``None`` searches the whole box at ``grid_step``.
    optimizer : {"bfgs", "l-bfgs-b"}
        ``"bfgs"``: the projected BFGS of this module, which stops when a step
        is below :data:`REFINE_XTOL` px per dt and falls back to steepest
        descent and single-component steps at kinks (a few hundred
        microseconds). ``"l-bfgs-b"``: :func:`scipy.optimize.minimize` with
        L-BFGS-B, the objective scaled by the fine grid's spread (scipy's own
        overhead, about 50 us per evaluation, makes it slower).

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
    if optimizer not in _OPTIMIZERS:
        raise ValueError(f"unknown optimizer {optimizer!r}; expected one of {sorted(_OPTIMIZERS)}")
    centre = np.zeros(2)
    reach = radius
    if coarse_step is not None and _positive("coarse_step", coarse_step) > step:
        coarse = _grid(0.0, radius, coarse_step, radius)
        centre = _best(loss_landscape(loss, coarse, coarse), coarse, coarse, centre)[0]
        reach = coarse_step
    return _search_around(loss, centre, reach, step, radius, refine, optimizer)


def refine_patch_flow(
    loss: Loss, start: Any, *, search_radius: float = DEFAULT_SEARCH_RADIUS, grid_step: float = DEFAULT_GRID_STEP,
    optimizer: str = "bfgs",
) -> PatchResult:
    """The last stage of :func:`estimate_patch_flow` from a given start: the 3 x 3 grid of ``grid_step``
    around ``start`` (inside the search box), then the refinement of its best point.

    For a start found elsewhere, e.g. by a grid search on a cheaper loss (the dense
    variance solver searches on a subsample of the events and refines on all).

    Parameters
    ----------
    loss : Loss
        A loss of a single flow.
    start : (2,) array_like
        Flow in px per dt, inside ``[-search_radius, search_radius]^2``.
    search_radius, grid_step, optimizer
        As for :func:`estimate_patch_flow`.
    """
    radius = _positive("search_radius", search_radius)
    step = _positive("grid_step", grid_step)
    if optimizer not in _OPTIMIZERS:
        raise ValueError(f"unknown optimizer {optimizer!r}; expected one of {sorted(_OPTIMIZERS)}")
    centre = np.asarray(start, dtype=np.float64)
    if centre.shape != (2,) or not np.all(np.abs(centre) <= radius):
        raise ValueError(f"start must be a flow (u, v) inside the search box of {radius!r} px per dt, got {start!r}")
    return _search_around(loss, centre, step, step, radius, True, optimizer)


def _search_around(loss: Loss, centre: np.ndarray, reach: float, step: float, radius: float, refine: bool,
                   optimizer: str) -> PatchResult:
    """Grid search of ``step`` within ``reach`` of ``centre`` (inside the box), then the optional refinement."""
    grid_u = _grid(centre[0], reach, step, radius)
    grid_v = _grid(centre[1], reach, step, radius)
    landscape = loss_landscape(loss, grid_u, grid_v)
    start, best_loss = _best(landscape, grid_u, grid_v, centre)
    spread = float(landscape.max() - landscape.min())
    if not refine or spread == 0.0:
        return PatchResult(start, best_loss, landscape, grid_u, grid_v, 0)
    lower = np.maximum(start - step, -radius)
    upper = np.minimum(start + step, radius)
    flow, value, iterations = _OPTIMIZERS[optimizer](loss, start, lower, upper, spread)
    if value < best_loss:
        return PatchResult(flow, value, landscape, grid_u, grid_v, iterations)
    return PatchResult(start, best_loss, landscape, grid_u, grid_v, iterations)


def _refine_bfgs(loss: Loss, start: np.ndarray, lower: np.ndarray, upper: np.ndarray, spread: float):
    """Projected BFGS in the box [lower, upper]; returns (flow, loss, iterations).

    Each iteration tries the BFGS direction, then -- if no step along it
    passes the Armijo test -- steepest descent and each flow component
    alone, with the inverse Hessian reset. The fallbacks matter at kinks:
    the variance loss has a kink along u where a vertical edge's events all
    cross a pixel column together, and a quasi-Newton step that straddles
    it fails while a step in v alone still descends. Components held at a
    bound by the gradient do not move. A fallback step first tries the half
    width of the box, later four times the last step. The refinement stops
    when a step is shorter than REFINE_XTOL or nothing descends. It is
    invariant to scaling the loss, so ``spread`` is not needed. The flow has
    two components, so the algebra is written out on floats: numpy's
    per-call overhead would cost more than the loss itself.
    """
    box = (float(lower[0]), float(lower[1]), float(upper[0]), float(upper[1]))
    point = (float(start[0]), float(start[1]))
    f, grad = loss(start)
    g = (float(grad[0]), float(grad[1]))
    width = max(box[2] - box[0], box[3] - box[1]) / 2
    reach = width  # first trial length of a fallback step: the box, then a few times the last step
    h = None  # inverse Hessian (h_uu, h_uv, h_vv); None until the first curvature pair
    for iteration in range(1, REFINE_MAX_ITERATIONS + 1):
        step = None
        if h is not None:
            step = _line_search(loss, box, point, f, g, (-(h[0] * g[0] + h[1] * g[1]), -(h[1] * g[0] + h[2] * g[1])))
        if step is None:
            h = None
            scale = reach / max(abs(g[0]), abs(g[1]), np.finfo(float).tiny)
            steepest = (-scale * g[0], -scale * g[1])
            for direction in (steepest, (-np.copysign(reach, g[0]), 0.0), (0.0, -np.copysign(reach, g[1]))):
                step = _line_search(loss, box, point, f, g, direction)
                if step is not None:
                    break
        if step is None:
            return np.array(point), f, iteration
        new_point, f_new, g_new = step
        su, sv = new_point[0] - point[0], new_point[1] - point[1]
        yu, yv = g_new[0] - g[0], g_new[1] - g[1]
        curvature = su * yu + sv * yv
        if curvature > 1e-12 * np.hypot(su, sv) * np.hypot(yu, yv):
            if h is None:
                initial = curvature / (yu * yu + yv * yv)
                h = (initial, 0.0, initial)
            h = _bfgs_update(h, su, sv, yu, yv, curvature)
        point, f, g = new_point, f_new, g_new
        reach = min(width, 4 * max(abs(su), abs(sv)))
        if max(abs(su), abs(sv)) < REFINE_XTOL:
            return np.array(point), f, iteration
    return np.array(point), f, REFINE_MAX_ITERATIONS


def _line_search(loss: Loss, box: tuple, point: tuple, f: float, g: tuple, direction: tuple):
    """Backtracking along ``direction`` projected on the box: (point, loss, gradient) of the first
    step passing the Armijo test, or None when the step shrinks below REFINE_XTOL first.

    Components held at a bound by the gradient are not moved. Backtracking
    goes to the minimum of the parabola fitted to the loss along the step
    (clamped to [0.1, 0.5] of it).
    """
    du, dv = direction
    u, v = point
    if (u <= box[0] and g[0] > 0) or (u >= box[2] and g[0] < 0):
        du = 0.0
    if (v <= box[1] and g[1] > 0) or (v >= box[3] and g[1] < 0):
        dv = 0.0
    if du * g[0] + dv * g[1] >= 0:
        return None
    alpha = 1.0
    while True:
        u_new = min(max(u + alpha * du, box[0]), box[2])
        v_new = min(max(v + alpha * dv, box[1]), box[3])
        su, sv = u_new - u, v_new - v
        if max(abs(su), abs(sv)) < REFINE_XTOL:
            return None
        f_new, grad = loss(np.array([u_new, v_new]))
        slope = g[0] * su + g[1] * sv  # first-order change of f along the step
        if f_new <= f + ARMIJO * slope:
            return (u_new, v_new), f_new, (float(grad[0]), float(grad[1]))
        curvature = f_new - f - slope
        fraction = -slope / (2 * curvature) if curvature > 0 else 0.5
        alpha *= min(max(fraction, 0.1), 0.5)


def _bfgs_update(h: tuple, su: float, sv: float, yu: float, yv: float, curvature: float) -> tuple:
    """BFGS update of a symmetric 2 x 2 inverse Hessian ``(h_uu, h_uv, h_vv)``.

    ``(I - r s y^T) H (I - r y s^T) + r s s^T`` with ``r = 1 / (s . y)``.
    """
    r = 1.0 / curvature
    hy_u = h[0] * yu + h[1] * yv
    hy_v = h[1] * yu + h[2] * yv
    yhy = yu * hy_u + yv * hy_v
    factor = r * (1.0 + r * yhy)
    return (
        h[0] - r * 2 * su * hy_u + factor * su * su,
        h[1] - r * (su * hy_v + sv * hy_u) + factor * su * sv,
        h[2] - r * 2 * sv * hy_v + factor * sv * sv,
    )


def _refine_lbfgsb(loss: Loss, start: np.ndarray, lower: np.ndarray, upper: np.ndarray, spread: float):
    """scipy's L-BFGS-B on the loss scaled by ``spread`` (so its tolerances are unit-free)."""
    result = minimize(
        lambda flow: tuple(part / spread for part in loss(flow)), start, jac=True, method="L-BFGS-B",
        bounds=list(zip(lower, upper)),
        options={"ftol": LBFGSB_FTOL, "gtol": LBFGSB_GTOL, "maxiter": REFINE_MAX_ITERATIONS},
    )
    return np.asarray(result.x, dtype=np.float64), float(result.fun) * spread, int(result.nit)


_OPTIMIZERS = {"bfgs": _refine_bfgs, "l-bfgs-b": _refine_lbfgsb}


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
    rows, cols = np.divmod(np.flatnonzero(landscape == landscape.min()), grid_u.shape[0])
    nearest = np.argmin((grid_u[cols] - centre[0]) ** 2 + (grid_v[rows] - centre[1]) ** 2)
    row, col = rows[nearest], cols[nearest]
    return np.array([grid_u[col], grid_v[row]]), float(landscape[row, col])
