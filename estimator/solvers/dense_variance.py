"""Dense optical flow by contrast maximisation with TV regularisation (the variance baseline).

Minimises, over a per-pixel flow ``u`` (H, W, 2) in pixels per ``dt``,

    E(u) = -Var(IWE(u)) / Var(IWE(0)) + lambda_tv * TV(u) / (H W),

where ``IWE(u)`` is the image of the events of ``(t0 - tau, t0 + dt]`` (a
:class:`~estimator.window.Window`) warped to ``t0`` with each event's own
pixel's flow, splatted by ``splat`` (default :data:`~estimator.splat.DEFAULT_SPLAT`)
with a Gaussian of ``sigma`` px (default
:data:`~estimator.defaults.DEFAULT_VARIANCE_SIGMA`; the
``"variance"`` loss of :mod:`estimator.losses.registry`, the window of the
paper's baseline). Dividing by ``Var(IWE(0))`` makes the data term
independent of the event count: it is minus the flow warp loss
(:func:`estimator.metrics.flow_warp_loss`), ``-1`` at zero flow and lower
where the image is sharper. Dividing TV by the pixel count makes
``lambda_tv`` the price of a mean flow jump of one px/dt between neighbours
against the whole image's relative contrast.

The data term is not convex and has no proximal map, so the solver is
proximal gradient (forward-backward): ``u <- prox_{s lambda TV}(u - s grad)``
with the exact gradient of :func:`estimator.losses.variance.variance_loss`,
the TV proximal map of :func:`estimator.solvers.tv.tv_denoise` (Chambolle-Pock
on ROF, dual warm-started between steps; computed by :func:`_tv_prox_kernel`,
the same arithmetic bit for bit, in one serial sweep per iteration rather than
two parallel launches: on a shared 2-core machine a launch can wait
milliseconds for a busy core, and a TV map makes twenty) and the step ``s`` found by
backtracking on the usual sufficient-decrease test (Beck and Teboulle,
SIAM J. Imaging Sci. 2, 2009). A trial step needs the data term's value
only; its gradient is computed from the same image of warped events once
the step is accepted (:class:`~estimator.losses.variance.BlockVarianceLoss`),
so a rejected trial costs one pass over the events and an accepted one two.
The start's grid searches (130 single flows) run on every ``k``-th event in time
order, some 50 000 to 100 000 of them (:data:`GLOBAL_SEARCH_EVENTS`), then its best
grid point and neighbours and the refinement on all events
(:func:`_global_start`): on the 11 catalogue scenes and 4 own scenes this gives
the same start, to the last printed digit, as the full search. The four levels
then make about 170 passes over the events (15 steps each, about 1.9 trials
per step), and the TV maps take a tenth to a fifth of the time: the time grows
with the event count. Measured on this project's 2-core machine, bilinear
splat, one numba thread, CPU seconds per estimate at a load average of 5 to 13
(best of 2, this version and the one before it alternating in one process):
brick (280 000 events) 0.98 s (1.21 before), grass (410 000) 0.53 (0.83),
checkerboard (621 000) 1.28 (1.65), checkerboard_blurred 1.16 (1.46), gravel
0.99 (1.30), rotation 1.06 (1.23), tilted_plane (1.4 million) 2.28 (3.15); the
flows are the same bits except the checkerboard's (AEE 0.0584 to 0.0578 px per
dt, :data:`STALL_REJECTIONS`). With two threads, at a load average of about 2:
brick 0.73 s wall, grass 0.43, checkerboard 0.96 to 1.3, tilted_plane 1.6 to
2.9. Reaching 1 s on the largest windows would take fewer passes: halving the
TV iterations, accepting any descent, or stopping a level on a relative
objective change of 0.1 to 0.3 % over 3 steps each moved some scene's AEE by
more than 0.005 px per dt or 2 % (brick +0.036, +0.032 and +0.006), so the
solver keeps its steps. (``benchmarks/bench_variance.py`` times wall clock.) The
Gaussian splat takes some 15 times a bilinear vote per event.

Coarse to fine, but in the flow only: at level ``l`` the flow is constant
on blocks of fine pixels (the cells of :func:`estimator.solvers.tv.pyramid_shapes`,
fine pixel ``y -> floor(scale y)`` per level, as in
:func:`estimator.solvers.tv.masked_downsample`), while the image of warped
events stays at full resolution; the gradient of a block is the sum of its
pixels' gradients (the exact adjoint), and its TV weight is ``lambda_tv``
times the block side (a jump between two blocks is a jump across that many
fine pixel edges). Binning the events into coarse pixels instead, the
analogue of an image pyramid, aliases fine textures (a checkerboard of
8 px squares is a uniform grey at 1/8 scale) and sends the variance to the
wrong flow, so it would not be a fair baseline. The coarse levels therefore
do not widen the basin of the variance; the start does: by default the best
single global flow, found by the patch solver's grid search and refinement
(:func:`estimator.solvers.patch.estimate_patch_flow`) over ``|u_x|, |u_y| <=
global_search_radius`` px per dt on the full-resolution loss (its grid
searches on a subsample of the events when there are many, see
:func:`_global_start`); ``initial="zero"`` starts from zero flow instead. (A Gaussian scale space,
the blur growing with the level, was tried too: it widens the basin but
moves the optimum of a textured rectangle by 0.7 px per dt at 4 px blur.)

Known behaviour, measured on the analytic scenes of the tests: one global
motion is recovered exactly from the global start (which the dense steps
then cannot improve); with two objects moving differently the global start
is a compromise between them, and the dense steps either stall at a kink of
the loss (the gradient is one-sided where events sit on pixel centres) or,
from zero, collapse events; the variance loss's basin is a few tenths of a
px per dt wide on sharp edges, so local steps cannot cross to the true
flow. This is the baseline as specified, not a tuned competitor. With
``splat="gaussian"`` the loss has no kinks to stall at, and on the
catalogue's translating photographs the dense steps then move away from a
better global start to a worse flow (brick 0.159 against 0.125 px per dt,
grass 0.182 against 0.025): bilinear kinks on the true ``v = 0`` of those
scenes hold the bilinear solver at its start.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np

from estimator.defaults import DEFAULT_VARIANCE_SIGMA
from estimator.losses.registry import make_loss
from estimator.losses.variance import MIN_EVENTS, BlockVarianceLoss
from estimator.representation import EventArrays, as_shape, select_window
from estimator.solvers.dense_surface_matching import DenseResult
from estimator.solvers.patch import (
    DEFAULT_COARSE_STEP,
    DEFAULT_GRID_STEP,
    DEFAULT_SEARCH_RADIUS,
    estimate_patch_flow,
    refine_patch_flow,
)
from estimator.solvers.tv import pyramid_shapes, tv_norm
from estimator.splat import DEFAULT_SPLAT, validate_splat
from estimator.window import Window, require_window

__all__ = ["DEFAULT_VARIANCE_LAMBDA_TV", "DenseVarianceParams", "dense_variance_flow"]

DEFAULT_VARIANCE_LAMBDA_TV = 10.0
"""TV weight of the variance solver: 1 px/dt of jump at every pixel costs 10 times the zero-flow contrast.

A per-pixel flow can raise the variance by piling events into a few pixels
(event collapse, Shiba, Aoki and Gallego, Sensors 22, 2022); on the analytic
two-object scene of the tests, TV weights from 0.05 to 1000 all let it
happen to some extent (flow warp loss 1.2 to 3 times that of the true
flow from a zero start), and 10 is about the least harmful there."""

DEFAULT_N_STEPS = 15
"""Proximal-gradient steps per pyramid level."""

DEFAULT_N_TV_ITERATIONS = 10
"""Primal-dual iterations of each TV proximal map (warm-started, so a few suffice)."""

DEFAULT_GLOBAL_SEARCH_RADIUS = DEFAULT_SEARCH_RADIUS
"""Half width of the square of single flows searched for the start, px per dt: the patch
solver's, so that the global start searches what a patch estimate searches. (A box of 8 px
per dt scanned at 2 px per dt aliased on the 32 px period of the catalogue's checkerboard and
started the dense steps 5.5 px off.)"""

DEFAULT_GLOBAL_GRID_STEP = DEFAULT_GRID_STEP
"""Spacing of the fine grid of that search, px per dt (the patch solver's)."""

GLOBAL_SEARCH_EVENTS = 50_000
"""The grid searches of the global start use every ``k``-th event in time order, ``k = n // GLOBAL_SEARCH_EVENTS``
(at least 1), so some 50 000 to 100 000 of them; the grid point they choose is checked against its eight
neighbours on all events, and the refinement uses all events."""

FIRST_STEP_MOVE = 0.5
"""The first trial step moves no pixel's flow by more than this, level px per dt."""

STEP_GROWTH = 1.5
"""After an accepted step the next trial step is this much longer."""

MIN_TRIAL_MOVE = 1e-3
"""A level has converged when no trial step that moves some pixel's flow by at least this much
(level px per dt) lowers the objective; backtracking halves the step until then."""

STALL_REJECTIONS = 4
"""After this many rejected trials of a level's first step, backtracking divides the step by 8
rather than 2 (still a power of 2, so it tries a subset of the halving's steps): a level that
starts on a kink of the bilinear loss (the catalogue's grass, gravel and zoom at their global
start) then gives up after 6 trials rather than 10; on the catalogue and the own scenes only
the checkerboard's flow changed (AEE 0.0584 to 0.0578 px per dt). Later steps halve."""


INITIAL_FLOWS = ("global", "zero")
"""Accepted values of :attr:`DenseVarianceParams.initial`."""


@dataclass(frozen=True)
class DenseVarianceParams:
    """Parameters of :func:`dense_variance_flow`.

    Attributes
    ----------
    lambda_tv : float
        TV weight, ``> 0`` (see the module docstring for its unit).
    n_steps : int
        Proximal-gradient steps per level, ``>= 1``.
    n_tv_iterations : int
        Primal-dual iterations per TV proximal map, ``>= 1``.
    n_levels : int
        Pyramid levels, ``>= 1``.
    pyramid_scale : float
        Size ratio between levels, in (0, 1).
    sigma : float
        Gaussian width of the image of warped events, px (default
        :data:`~estimator.defaults.DEFAULT_VARIANCE_SIGMA`): the blur after
        bilinear votes, ``>= 0``, or the Gaussian splat's, ``>=``
        :data:`~estimator.splat.MIN_GAUSSIAN_SIGMA`.
    splat : {"bilinear", "gaussian"}
        How each event's vote is spread over pixels (default
        :data:`~estimator.splat.DEFAULT_SPLAT`; see :mod:`estimator.splat`).
    initial : {"global", "zero"}
        Start from the best single flow at the coarsest level, or from zero.
    global_search_radius, global_grid_step : float
        Search box half width and fine grid step of that start, px per dt.
    """

    lambda_tv: float = DEFAULT_VARIANCE_LAMBDA_TV
    n_steps: int = DEFAULT_N_STEPS
    n_tv_iterations: int = DEFAULT_N_TV_ITERATIONS
    n_levels: int = 4
    pyramid_scale: float = 0.5
    sigma: float = DEFAULT_VARIANCE_SIGMA
    splat: str = DEFAULT_SPLAT
    initial: str = "global"
    global_search_radius: float = DEFAULT_GLOBAL_SEARCH_RADIUS
    global_grid_step: float = DEFAULT_GLOBAL_GRID_STEP

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lambda_tv) and self.lambda_tv > 0):
            raise ValueError(f"lambda_tv must be a finite number > 0, got {self.lambda_tv!r}")
        for name in ("n_steps", "n_tv_iterations", "n_levels"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if not (0.0 < self.pyramid_scale < 1.0):
            raise ValueError(f"pyramid_scale must be in (0, 1), got {self.pyramid_scale!r}")
        if not (math.isfinite(self.sigma) and self.sigma >= 0):
            raise ValueError(f"sigma must be a finite blur >= 0 px, got {self.sigma!r}")
        validate_splat(self.splat, self.sigma)
        if self.initial not in INITIAL_FLOWS:
            raise ValueError(f"initial must be one of {INITIAL_FLOWS}, got {self.initial!r}")
        if not (math.isfinite(self.global_search_radius) and self.global_search_radius > 0):
            raise ValueError(f"global_search_radius must be > 0 px per dt, got {self.global_search_radius!r}")
        if not (0 < self.global_grid_step <= self.global_search_radius):
            raise ValueError(
                "global_grid_step must be in (0, global_search_radius], got "
                f"{self.global_grid_step!r} with radius {self.global_search_radius!r}"
            )


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _tv_dual_row(p0, p1, ub, ubn, w, step, weight, radius_squared):
    """One row of the dual ascent of :func:`_tv_prox_kernel`, projected on the disc of ``weight``."""
    for x in range(w - 1):
        q0 = p0[x] + step * (ub[x + 1] - ub[x])
        q1 = p1[x] + step * (ubn[x] - ub[x])
        norm_squared = q0 * q0 + q1 * q1
        shrink = weight / math.sqrt(norm_squared)
        shrink = shrink if norm_squared > radius_squared else 1.0
        p0[x] = q0 * shrink
        p1[x] = q1 * shrink
    x = w - 1
    q0 = p0[x] + step * (ub[x] - ub[x])
    q1 = p1[x] + step * (ubn[x] - ub[x])
    norm_squared = q0 * q0 + q1 * q1
    if norm_squared > radius_squared:
        shrink = weight / math.sqrt(norm_squared)
        q0 *= shrink
        q1 *= shrink
    p0[x] = q0
    p1[x] = q1


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _tv_primal_row(p0, p1, p1u, ur, ubr, fr, w, step):
    """One row of the primal step of :func:`_tv_prox_kernel` and its extrapolation ``u_bar``."""
    if w == 1:
        old = ur[0]
        div = p1[0] - p1u[0]
        new = (old + step * div + step * fr[0]) / (1.0 + step)
        ur[0] = new
        ubr[0] = new + (new - old)
        return
    old = ur[0]
    div = p0[0] + p1[0] - p1u[0]
    new = (old + step * div + step * fr[0]) / (1.0 + step)
    ur[0] = new
    ubr[0] = new + (new - old)
    for x in range(1, w - 1):
        old = ur[x]
        div = p0[x] - p0[x - 1] + p1[x] - p1u[x]
        new = (old + step * div + step * fr[x]) / (1.0 + step)
        ur[x] = new
        ubr[x] = new + (new - old)
    x = w - 1
    old = ur[x]
    div = 0.0 - p0[x - 1] + p1[x] - p1u[x]
    new = (old + step * div + step * fr[x]) / (1.0 + step)
    ur[x] = new
    ubr[x] = new + (new - old)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _tv_prox_kernel(f, weight, n_iterations, dual, p, u, u_bar, zero, out):
    """:func:`estimator.solvers.tv.tv_denoise` of ``f`` (H, W, 2) into ``out``, in one sweep per iteration.

    The same Chambolle-Pock iteration on ROF with ``tau = sigma = 1/sqrt(8)``,
    the same arithmetic in the same order (so the same bits), with the dual
    ``p`` (2, 2, H, W) planar (component, direction) and the primal ``u``,
    ``u_bar`` (2, H, W): ``dual`` (planar, not modified) is projected on the
    disc of ``weight`` into ``p``, then each iteration takes the dual step of
    row ``y`` and the primal step of row ``y - 1`` in one pass (the primal
    step of a row needs the new dual of that row and the one above, the dual
    step the old ``u_bar`` of that row and the one below), one thread.
    ``zero`` is a zero row of length W. The rows are swept by
    :func:`_tv_tv_dual_row` and :func:`_tv_tv_primal_row` on planar copies, the
    projection on the disc without a branch (a factor of exactly 1.0 inside it).
    """
    h, w = f.shape[0], f.shape[1]
    step = 1.0 / math.sqrt(8.0)
    fp = np.empty((2, h, w))
    for c in range(2):
        for y in range(h):
            for x in range(w):
                fp[c, y, x] = f[y, x, c]
                u[c, y, x] = f[y, x, c]
                u_bar[c, y, x] = f[y, x, c]
                for d in range(2):
                    q = dual[c, d, y, x]
                    p[c, d, y, x] = q
        for y in range(h):
            p0 = p[c, 0, y]
            p1 = p[c, 1, y]
            for x in range(w):
                norm = math.sqrt(p0[x] ** 2 + p1[x] ** 2)
                if norm > weight:
                    p0[x] *= weight / norm
                    p1[x] *= weight / norm
    radius_squared = weight * weight
    for _ in range(n_iterations):
        for y in range(h + 1):
            if y < h:
                y_next = y + 1 if y + 1 < h else h - 1
                for c in range(2):
                    _tv_dual_row(p[c, 0, y], p[c, 1, y], u_bar[c, y], u_bar[c, y_next], w, step, weight, radius_squared)
            if y >= 1:
                r = y - 1
                for c in range(2):
                    _tv_primal_row(p[c, 0, r], p[c, 1, r] if r < h - 1 else zero, p[c, 1, r - 1] if r > 0 else zero,
                                u[c, r], u_bar[c, r], fp[c, r], w, step)
    for y in range(h):
        for x in range(w):
            for c in range(2):
                out[y, x, c] = u[c, y, x]


def _block_index(shape: tuple[int, int], shapes: list[tuple[int, int]], scale: float) -> list[np.ndarray]:
    """For each level, the (H, W) int64 index of the block (flattened level pixel) of every fine pixel."""
    h, w = shape
    rows = np.arange(h)
    cols = np.arange(w)
    index = []
    for lh, lw in shapes:
        index.append(rows[:, None] * lw + cols[None, :])
        rows = np.floor(rows * scale).astype(np.int64)
        cols = np.floor(cols * scale).astype(np.int64)
    return index


def _global_start(loss, events: EventArrays, shape: tuple[int, int], window: Window,
                  params: DenseVarianceParams) -> np.ndarray:
    """The best single flow: the patch solver's grid searches, on a subsample of the events when there are many.

    With ``n`` events, ``k = n // GLOBAL_SEARCH_EVENTS``; for ``k <= 1`` this is
    :func:`~estimator.solvers.patch.estimate_patch_flow` on ``loss``. Otherwise its coarse and
    fine grid searches (130 flows) run on every ``k``-th event in time order (a deterministic
    subsample spread evenly over the window), the best fine grid point and its eight neighbours
    (the fine grid step apart) are evaluated on all events, and the best of those is refined by
    the patch solver's BFGS on all events, bounded to the grid cells around it, as
    :func:`~estimator.solvers.patch.estimate_patch_flow` refines its best grid point.
    """
    radius, step = params.global_search_radius, params.global_grid_step
    coarse_step = max(DEFAULT_COARSE_STEP, step)
    n = events.t.shape[0]
    k = n // GLOBAL_SEARCH_EVENTS
    if k <= 1:
        return estimate_patch_flow(loss, search_radius=radius, grid_step=step, coarse_step=coarse_step).flow
    keep = np.argsort(events.t, kind="stable")[::k]
    sub = EventArrays(*(np.ascontiguousarray(a[keep]) for a in events))
    sub_loss = make_loss("variance", sub, shape, window, sigma=params.sigma, splat=params.splat)
    rough = estimate_patch_flow(sub_loss, search_radius=radius, grid_step=step, coarse_step=coarse_step,
                                refine=False).flow
    return refine_patch_flow(loss, rough, search_radius=radius, grid_step=step).flow


def _proximal_gradient(
    loss: BlockVarianceLoss, flow: np.ndarray, norm: float, weight: float, params: DenseVarianceParams,
) -> tuple[np.ndarray, dict]:
    """Forward-backward steps on ``loss(u) / norm + weight TV(u)``, with backtracking.

    A trial step needs only the loss's value; its gradient is computed (from
    the same image of warped events) once the step is accepted.
    """
    value, grad = loss.value_and_gradient(flow)
    value /= norm
    grad = grad / norm
    largest = float(np.abs(grad).max())
    step = FIRST_STEP_MOVE / largest if largest > 0 else 1.0
    lh, lw = flow.shape[:2]
    dual = np.zeros((2, 2, lh, lw))
    primal, primal_bar, zero = np.empty((2, lh, lw)), np.empty((2, lh, lw)), np.zeros(lw)
    evaluations = 1
    steps = 0
    converged = False
    for _ in range(params.n_steps):
        rejections = 0
        while True:
            candidate, candidate_dual = np.empty((lh, lw, 2)), np.empty((2, 2, lh, lw))
            _tv_prox_kernel(flow - step * grad, step * weight, params.n_tv_iterations, dual, candidate_dual, primal,
                            primal_bar, zero, candidate)
            move = candidate - flow
            if float(np.abs(move).max()) < MIN_TRIAL_MOVE:
                converged = True
                break
            new_value = loss.value(candidate) / norm
            evaluations += 1
            if new_value <= value + float(np.sum(grad * move)) + float(np.sum(move * move)) / (2 * step):
                break
            rejections += 1
            step *= 0.125 if steps == 0 and rejections >= STALL_REJECTIONS else 0.5
        if converged:
            break
        _, new_grad = loss.value_and_gradient(candidate)
        flow, dual, value, grad = candidate, candidate_dual, new_value, new_grad / norm
        steps += 1
        step *= STEP_GROWTH
    return flow, {"steps": steps, "evaluations": evaluations, "objective": value + weight * tv_norm(flow)}


def dense_variance_flow(
    events: Any, shape: tuple[int, int], window: Window, params: DenseVarianceParams | None = None,
) -> DenseResult:
    """Dense flow maximising the variance of the image of warped events, with TV.

    Parameters
    ----------
    events : object with ``x, y, t, p`` or tuple
        Events (see :func:`estimator.representation.as_event_arrays`); those
        in ``(t0 - tau, t0 + dt]`` are warped to ``t0``.
    shape : (H, W)
        Sensor size.
    window : Window
        Reference time ``t0``, window ``tau`` and shift ``dt`` (the flow's unit), seconds.
    params : DenseVarianceParams, optional
        Solver parameters (default ``DenseVarianceParams()``).

    Returns
    -------
    DenseResult
        ``flow`` (H, W, 2) float64 in px per ``dt``; ``data_mask``: pixels
        with at least one event in the window. With fewer than
        :data:`estimator.losses.variance.MIN_EVENTS` events the flow is zero.

    Raises
    ------
    ValueError
        For a bad shape.
    TypeError
        If ``window`` is not a :class:`~estimator.window.Window` or ``params``
        not a :class:`DenseVarianceParams`.
    """
    h, w = as_shape(shape)
    window = require_window(window)
    if params is None:
        params = DenseVarianceParams()
    if not isinstance(params, DenseVarianceParams):
        raise TypeError(f"params must be a DenseVarianceParams, got {type(params).__name__}")
    start = time.perf_counter()
    ev = select_window(events, (h, w), t_start=window.start, t_end=window.end)
    data_mask = np.zeros((h, w), bool)
    data_mask[ev.y, ev.x] = True
    info: dict[str, Any] = {"n_events": int(ev.t.shape[0])}
    if ev.t.shape[0] < MIN_EVENTS:
        info.update(level_shapes=[(h, w)], total_iterations=0, total_s=time.perf_counter() - start)
        return DenseResult(flow=np.zeros((h, w, 2)), data_mask=data_mask, info=info)

    scale = params.pyramid_scale
    shapes = pyramid_shapes((h, w), params.n_levels, scale)
    blocks = _block_index((h, w), shapes, scale)
    loss = make_loss("variance", ev, (h, w), window, sigma=params.sigma, splat=params.splat)
    zero_value, _ = loss(np.zeros(2))
    norm = -zero_value if zero_value < 0 else 1.0
    start_flow = np.zeros(2)
    if params.initial == "global":
        start_flow = _global_start(loss, ev, (h, w), window, params)
        info["global_flow"] = [float(c) for c in start_flow]
    coarsest = len(shapes) - 1
    flow = np.broadcast_to(start_flow, shapes[coarsest] + (2,)).copy()
    level_info = []
    for level in range(coarsest, -1, -1):
        level_start = time.perf_counter()
        lh, lw = shapes[level]
        if flow.shape[:2] != (lh, lw):  # the same fine field, on the finer blocks
            parent_rows = np.floor(np.arange(lh) * scale).astype(np.int64)
            parent_cols = np.floor(np.arange(lw) * scale).astype(np.int64)
            flow = np.ascontiguousarray(flow[parent_rows[:, None], parent_cols[None, :]])
        block_loss = loss.on_blocks(blocks[level], (lh, lw))
        block_side = (1.0 / scale) ** level
        flow, stats = _proximal_gradient(block_loss, flow, norm, params.lambda_tv * block_side / (h * w), params)
        stats["seconds"] = time.perf_counter() - level_start
        level_info.append(stats)
    info.update(
        level_shapes=shapes,
        levels=level_info[::-1],
        total_iterations=sum(s["steps"] for s in level_info) * params.n_tv_iterations,
        total_s=time.perf_counter() - start,
    )
    return DenseResult(flow=flow, data_mask=data_mask, info=info)
