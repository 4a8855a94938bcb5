"""The contrast-maximisation baseline: negative variance of the image of warped events.

With ``I_u`` the image of warped events (:func:`estimator.representation.image_of_warped_events`:
bilinear votes blurred by a Gaussian ``B`` of ``sigma`` px, or Gaussian
splats of ``sigma`` px, see :mod:`estimator.splat`; default
:data:`~estimator.defaults.DEFAULT_VARIANCE_SIGMA` and
:data:`~estimator.splat.DEFAULT_SPLAT`, the same at every entry point) and
``N = H * W``, the loss is

    L(u) = -Var(I_u) = -(1/N) sum_x (I_u(x) - mean(I_u))**2,

negated so that every loss of the estimator is minimised. Its gradient is the
exact chain rule: ``dL/dI = -(2/N) (I - mean)`` (the mean's own derivative
cancels, the residuals summing to 0). For bilinear votes ``V``, ``I = B V``
and ``B`` is a symmetric matrix (symmetric taps, zero padding), so ``dL/dV =
B dL/dI``; each event's bilinear weights are linear in its warped position
``x' = x - (t - t_ref)/dt * u`` within a pixel cell. ``L`` is then continuous
in ``u`` and smooth between the kinks where some event's ``x'`` crosses a
pixel row or column; the gradient there is the one-sided derivative from the
cell ``floor(x')``. For Gaussian splats each event's weights and their
derivatives are continuous in ``x'``
(:func:`estimator.splat.gaussian_taps_and_slopes`), a pixel entering or
leaving the support with zero weight and zero slope: ``L`` has a continuous
gradient, with no kink on pixel rows or columns.

A window with fewer than :data:`MIN_EVENTS` events carries no motion: its
loss is 0.0 with zero gradient.

With bilinear votes the loss has kinks where many events cross a pixel
column or row together -- at the true flow of a sharp edge, all of its
events do -- so solvers must tolerate one-sided gradients there.

:meth:`VarianceLoss.on_blocks` gives the same loss as a function of a flow
constant on blocks of pixels (the dense solver's pyramid levels), with the
exact gradient per block, and evaluates the value alone when asked, keeping
the image for the gradient at the same flow.

Cost: the kernels take the events in runs of one pixel each (:class:`_FieldRuns`),
the runs of one flow adjacent (all pixels for a single flow; a pixel's own flow
for a field; a block's pixels, in pixel order, for a block flow), each
pixel's events in their input order: a run's pixel and flow are read once, its
events stream only their ``scale`` (8 bytes, not the 24 of ``x, y, scale``),
and its gradient is summed in a register. On this project's 2-core machine
(shared, one thread), an image of the 280 000 events of the catalogue's brick
window takes about 2 to 3 ms, the 0.4 ms blur included, and its gradient
about as much again; 1.4 million events (tilted_plane) about 10 to 15 ms. A
Gaussian splat of 1 px (64 pixels, 4 exponentials) costs about 15 times a
bilinear vote. Fields and blocks of at least :data:`PARALLEL_MIN_EVENTS`
events are split into :data:`EVENT_BANDS` bands of whole flows for the numba
threads, each band splatted into an image of its own and the images added in
band order; one flow stays on one thread, so the result does not depend on the
thread count. Event order changes the sums in their last bits only: ordering
a block's events by pixel (rather than in input order, as before) moved the
catalogue's dense AEE by at most 0.001 px per dt.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

from estimator.defaults import DEFAULT_VARIANCE_SIGMA
from estimator.representation import as_flow, as_shape, blur_kernel, select_window, splat_arguments
from estimator.splat import DEFAULT_SPLAT, gaussian_cell, gaussian_taps, gaussian_taps_and_slopes, warped_point

__all__ = ["EVENT_BANDS", "MIN_EVENTS", "PARALLEL_MIN_EVENTS", "BlockVarianceLoss", "VarianceLoss", "variance_loss"]

MIN_EVENTS = 2
"""Fewest events in a window for the variance loss to depend on the flow."""

EVENT_BANDS = 2
"""A flow field over a window of at least :data:`PARALLEL_MIN_EVENTS` events is evaluated in this
many bands of whole flows (pixels, or blocks) with about as many events each, one per numba thread:
each band's events are splatted into an image of its own, the images added in band order, and each
band writes the gradients of its own flows. The result does not depend on the number of threads."""

PARALLEL_MIN_EVENTS = 20_000
"""Fewer events than this are warped by one thread: a parallel launch would cost more. A single
flow is always warped by one thread, pixel by pixel (the patch solver's grid search shares its
flows among the threads instead, each value the same as a call with that flow gives)."""


class _FieldRuns:
    """Events of a flow field ordered in runs of one pixel each, grouped by the flow they share.

    Run ``r`` holds the events of pixel ``(run_x[r], run_y[r])``: events
    ``starts[r]`` to ``starts[r + 1]`` of ``scale`` (in their input order), moved by
    flow ``run_flow[r]`` (a pixel's own flow for a field, its block's for a block
    flow). The runs of one flow are adjacent, in pixel order; band ``b`` is runs
    ``bounds[b]`` to ``bounds[b + 1]`` and never splits a flow's runs, so that
    each band writes the gradients of its own flows only. A run's pixel is read
    once, and its events stream only their ``scale``.
    """

    def __init__(self, x: np.ndarray, y: np.ndarray, scale: np.ndarray, pixel_flow: np.ndarray, n_flows: int,
                 shape: tuple[int, int]) -> None:
        h, w = shape
        (self.run_x, self.run_y, self.run_flow, self.starts, flow_runs,
         self.scale) = _pixel_runs_kernel(x, y, scale, pixel_flow, n_flows, h, w)
        n_runs = self.run_x.shape[0]
        n = x.shape[0]
        if n_flows > 1 and n >= PARALLEL_MIN_EVENTS and n_runs >= EVENT_BANDS:
            # band edges at flow boundaries: the first flow whose runs start at or after each target event
            first_event = self.starts[flow_runs]
            targets = np.arange(EVENT_BANDS + 1) * n // EVENT_BANDS
            self.bounds = flow_runs[np.clip(np.searchsorted(first_event, targets), 0, n_flows)]
            self.bounds[0], self.bounds[-1] = 0, n_runs
        else:
            self.bounds = np.array([0, n_runs])

    @property
    def n_bands(self) -> int:
        return self.bounds.shape[0] - 1


class VarianceLoss:
    """Negative variance of the image of warped events, as a function of the flow.

    Parameters
    ----------
    events : object with ``x, y, t, p`` or tuple
        Events in any order; those of ``(t_start, t_end]`` inside the image count.
    shape : (H, W)
        Image size.
    t_ref : float
        Time the events are warped to, seconds (keyword only, like all times).
    dt : float
        Time unit of the flow, seconds, ``> 0``.
    t_start, t_end : float
        Window in seconds: events with ``t_start < t <= t_end``.
    sigma : float
        Gaussian width in pixels (default
        :data:`~estimator.defaults.DEFAULT_VARIANCE_SIGMA`): the blur after
        bilinear votes, ``>= 0``, or the Gaussian splat's, ``>=``
        :data:`~estimator.splat.MIN_GAUSSIAN_SIGMA`.
    splat : {"bilinear", "gaussian"}
        How each event's vote is spread over pixels (default
        :data:`~estimator.splat.DEFAULT_SPLAT`; see :mod:`estimator.splat`).

    The ``"variance"`` entry of :func:`~estimator.losses.registry.make_loss`
    builds it from a :class:`~estimator.window.Window` ``w`` with
    ``t_ref=w.t0, dt=w.dt, t_start=w.start, t_end=w.end``. Calling it with a flow ``(2,)`` or
    ``(H, W, 2)`` in px per ``dt`` returns
    ``(loss, gradient)``, the gradient shaped like the flow.
    """

    name = "variance"

    def __init__(
        self, events: Any, shape: tuple[int, int], *, t_ref: float, dt: float,
        t_start: float, t_end: float, sigma: float = DEFAULT_VARIANCE_SIGMA, splat: str = DEFAULT_SPLAT,
    ) -> None:
        self.shape = as_shape(shape)
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
        if not np.isfinite(t_ref):
            raise ValueError(f"t_ref must be a finite time in seconds, got {t_ref!r}")
        self._splat = splat_arguments(splat, sigma)
        self.splat = splat
        self.t_ref = float(t_ref)
        self.dt = float(dt)
        self.sigma = float(sigma)
        self.events = select_window(events, self.shape, t_start=t_start, t_end=t_end)
        ev = self.events
        self._scale = (ev.t - self.t_ref) / self.dt
        self._one = _FieldRuns(ev.x, ev.y, self._scale, np.zeros(self.shape[0] * self.shape[1], np.int64), 1,
                               self.shape)
        self._per_pixel: _FieldRuns | None = None
        self._work = _Workspace(self.shape, EVENT_BANDS)

    @property
    def n_events(self) -> int:
        """Events of the window inside the image."""
        return int(self.events.t.shape[0])

    def __call__(self, flow: Any) -> tuple[float, np.ndarray]:
        u = as_flow(flow, self.shape)
        if self.n_events < MIN_EVENTS:
            return 0.0, np.zeros_like(u)
        if u.ndim == 1:
            value, grad_x, grad_y = self._evaluate(self._one, u[:1].copy(), u[1:].copy(), self._work, True)
            return value, np.array([grad_x[0], grad_y[0]])
        if self._per_pixel is None:
            ev = self.events
            n_pixels = self.shape[0] * self.shape[1]
            self._per_pixel = _FieldRuns(ev.x, ev.y, self._scale, np.arange(n_pixels), n_pixels, self.shape)
        value, grad_x, grad_y = self._evaluate(self._per_pixel, u[..., 0].ravel(), u[..., 1].ravel(), self._work,
                                               True)
        return value, np.stack([grad_x, grad_y], axis=-1).reshape(u.shape)

    def evaluate_grid(self, grid_u: np.ndarray, grid_v: np.ndarray) -> np.ndarray:
        """Loss at every single flow ``(grid_u[i], grid_v[j])``: a (len(grid_v), len(grid_u)) array.

        The flows are shared among the numba threads, each warping all events
        for its flows; each value is the one a call with that flow returns.
        """
        gu = np.ascontiguousarray(grid_u, dtype=np.float64)
        gv = np.ascontiguousarray(grid_v, dtype=np.float64)
        out = np.zeros((gv.shape[0], gu.shape[0]))
        if self.n_events >= MIN_EVENTS:
            one = self._one
            _grid_kernel(one.run_x, one.run_y, one.run_flow, one.starts, one.scale, gu, gv, *self._splat,
                         self.shape[0], self.shape[1], max(1, numba.get_num_threads()), out)
        return out

    def on_blocks(self, block: np.ndarray, block_shape: tuple[int, int]) -> BlockVarianceLoss:
        """This loss as a function of a flow constant on blocks of pixels.

        Parameters
        ----------
        block : (H, W) int array
            Index of the block of each pixel, a flat index into ``block_shape``.
        block_shape : (h, w)
            Shape of the block flow.

        Returns
        -------
        BlockVarianceLoss
        """
        return BlockVarianceLoss(self, block, block_shape)

    def _evaluate(self, runs, flow_x, flow_y, work, with_gradient):
        """``(value, grad_x, grad_y)`` per run (zeros, unread, without ``with_gradient``); image in ``work``."""
        _field_image_kernel(runs.run_x, runs.run_y, runs.run_flow, runs.starts, runs.scale, runs.bounds, flow_x, flow_y,
                            *self._splat, work.bands, work.votes, work.scratch, work.image)
        value, work.mean = _variance_kernel(work.image)
        grad_x = np.zeros(flow_x.shape[0])
        grad_y = np.zeros(flow_y.shape[0])
        if with_gradient:
            self._gradient(runs, flow_x, flow_y, work, grad_x, grad_y)
        return value, grad_x, grad_y

    def _gradient(self, runs, flow_x, flow_y, work, grad_x, grad_y):
        """Add the gradient of the image in ``work`` (built at these flows) to ``grad_x, grad_y``."""
        d_votes = _back_kernel(work.image, work.mean, self._splat[4], self._splat[0], work.votes, work.scratch,
                               work.back)
        _field_gather_kernel(runs.run_x, runs.run_y, runs.run_flow, runs.starts, runs.scale, runs.bounds, flow_x,
                             flow_y, *self._splat[:4], d_votes, grad_x, grad_y)


class BlockVarianceLoss:
    """A :class:`VarianceLoss` of a flow constant on blocks of pixels (see :meth:`VarianceLoss.on_blocks`).

    ``value(flow)`` builds the image of warped events and returns the loss;
    ``value_and_gradient(flow)`` returns the loss and its exact gradient per
    block, ``(h, w, 2)``, the sum of the gradients of the block's pixels,
    and builds the image again only when the last ``value`` was at another
    flow. ``flow`` is ``(h, w, 2)`` in px per ``dt``.
    """

    def __init__(self, loss: VarianceLoss, block: np.ndarray, block_shape: tuple[int, int]) -> None:
        self.loss = loss
        self.block_shape = as_shape(block_shape)
        block = np.asarray(block)
        if block.shape != loss.shape or not np.issubdtype(block.dtype, np.integer):
            raise ValueError(f"block must be an integer array of shape {loss.shape}, got {block.dtype} {block.shape}")
        n_blocks = self.block_shape[0] * self.block_shape[1]
        if block.size and (block.min() < 0 or block.max() >= n_blocks):
            raise ValueError(f"block indices must lie in [0, {n_blocks}), got {block.min()}..{block.max()}")
        ev = loss.events
        self._runs = _FieldRuns(ev.x, ev.y, loss._scale, np.ascontiguousarray(block, dtype=np.int64).reshape(-1),
                                n_blocks, loss.shape)
        self._work = _Workspace(loss.shape, EVENT_BANDS)
        self._built_at: np.ndarray | None = None
        self._value = 0.0

    def value(self, flow: np.ndarray) -> float:
        """The loss at the block flow ``flow`` (h, w, 2), px per dt."""
        flow_x, flow_y = self._components(flow)
        if self.loss.n_events < MIN_EVENTS:
            return 0.0
        self._value, _, _ = self.loss._evaluate(self._runs, flow_x, flow_y, self._work, False)
        self._built_at = np.array(flow, dtype=np.float64)
        return self._value

    def value_and_gradient(self, flow: np.ndarray) -> tuple[float, np.ndarray]:
        """The loss and its gradient ``(h, w, 2)`` at the block flow ``flow``."""
        flow_x, flow_y = self._components(flow)
        if self.loss.n_events < MIN_EVENTS:
            return 0.0, np.zeros(self.block_shape + (2,))
        if self._built_at is None or not np.array_equal(self._built_at, flow):
            self.value(flow)
        grad_x = np.zeros(flow_x.shape[0])
        grad_y = np.zeros(flow_y.shape[0])
        self.loss._gradient(self._runs, flow_x, flow_y, self._work, grad_x, grad_y)
        return self._value, np.stack([grad_x, grad_y], axis=-1).reshape(self.block_shape + (2,))

    def _components(self, flow: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        u = as_flow(flow, self.block_shape)
        if u.ndim != 3:
            raise ValueError(f"a block flow must have shape {self.block_shape + (2,)}, got {u.shape}")
        return u[..., 0].ravel(), u[..., 1].ravel()


class _Workspace:
    """The (H, W) arrays of one evaluation: the image and its mean, work arrays, and one image per band."""

    def __init__(self, shape: tuple[int, int], n_bands: int) -> None:
        self.image = np.zeros(shape)
        self.votes = np.zeros(shape)
        self.scratch = np.zeros(shape)
        self.back = np.zeros(shape)
        self.bands = np.zeros((n_bands,) + shape)
        self.mean = 0.0


def variance_loss(
    events: Any, shape: tuple[int, int], flow: Any, *, t_ref: float, dt: float,
    t_start: float, t_end: float, sigma: float = DEFAULT_VARIANCE_SIGMA, splat: str = DEFAULT_SPLAT,
) -> tuple[float, np.ndarray]:
    """Negative variance of the image of warped events and its exact gradient.

    Parameters
    ----------
    events : object with ``x, y, t, p`` or tuple
        Events in any order; those of ``(t_start, t_end]`` inside the image count.
    shape : (H, W)
        Image size.
    flow : (2,) or (H, W, 2) array_like
        Flow in px per ``dt``; a field is looked up at each event's own pixel.
    t_ref : float
        Time the events are warped to, seconds (keyword only, like all times).
    dt : float
        Time unit of the flow, seconds, ``> 0``.
    t_start, t_end : float
        Window in seconds: events with ``t_start < t <= t_end``.
    sigma : float
        Gaussian width in pixels (default
        :data:`~estimator.defaults.DEFAULT_VARIANCE_SIGMA`): the blur after
        bilinear votes or the Gaussian splat's (see :class:`VarianceLoss`).
    splat : {"bilinear", "gaussian"}
        How each event's vote is spread (default :data:`~estimator.splat.DEFAULT_SPLAT`).

    Returns
    -------
    loss : float
        ``-Var`` of the image of warped events, in votes squared.
    gradient : float64 array shaped like ``flow``
        ``dL/du``; for a field, entry ``[y, x]`` sums over the events at that pixel.
    """
    return VarianceLoss(
        events, shape, t_ref=t_ref, dt=dt, t_start=t_start, t_end=t_end, sigma=sigma, splat=splat,
    )(flow)


@numba.njit(cache=True, nogil=True)
def _variance_kernel(image):
    """``(-Var(image), mean(image))`` of a C-contiguous image."""
    values = image.reshape(-1)
    n = values.shape[0]
    mean = values.sum() / n
    total = 0.0
    for i in range(n):
        centred = values[i] - mean
        total += centred * centred
    return -total / n, mean


@numba.njit(cache=True, nogil=True)
def _back_kernel(image, mean, taps, gaussian, residual, scratch, back):
    """``dL/dV``, the derivative of the loss with respect to the splatted votes ``V``.

    ``dL/dI = -(2/N) (I - mean)`` into ``residual``; for blurred bilinear
    votes, ``I = B V`` and ``dL/dV = B dL/dI`` (into ``back``). Returns the
    array holding ``dL/dV``; ``image`` is left as it is.
    """
    values = image.reshape(-1)
    out = residual.reshape(-1)
    n = values.shape[0]
    for i in range(n):
        out[i] = -2.0 * (values[i] - mean) / n
    if gaussian or taps.shape[0] == 1:
        return residual
    blur_kernel(residual, taps, scratch, back)
    return back


@numba.njit(cache=True, nogil=True)
def _pixel_runs_kernel(x, y, scale, pixel_flow, n_flows, h, w):
    """The layout of :class:`_FieldRuns`: one run per pixel with events, the runs ordered by flow, then pixel.

    ``pixel_flow`` (H W,) is the flow index of each pixel, in ``[0, n_flows)``.
    Returns ``(run_x, run_y, run_flow, starts, flow_runs, sorted_scale)``: flow
    ``f`` has runs ``flow_runs[f]`` to ``flow_runs[f + 1]``.
    """
    n_pixels = h * w
    count = np.zeros(n_pixels, np.int64)
    for k in range(x.shape[0]):
        count[y[k] * w + x[k]] += 1
    flow_runs = np.zeros(n_flows + 1, np.int64)
    for pixel in range(n_pixels):
        if count[pixel] > 0:
            flow_runs[pixel_flow[pixel] + 1] += 1
    for f in range(n_flows):
        flow_runs[f + 1] += flow_runs[f]
    n_runs = flow_runs[n_flows]
    run_pixel = np.empty(n_runs, np.int64)
    filled = flow_runs[:-1].copy()
    for pixel in range(n_pixels):
        if count[pixel] > 0:
            run_pixel[filled[pixel_flow[pixel]]] = pixel
            filled[pixel_flow[pixel]] += 1
    run_x = np.empty(n_runs, np.int64)
    run_y = np.empty(n_runs, np.int64)
    run_flow = np.empty(n_runs, np.int64)
    starts = np.zeros(n_runs + 1, np.int64)
    slot = np.empty(n_pixels, np.int64)
    for r in range(n_runs):
        pixel = run_pixel[r]
        run_y[r], run_x[r] = divmod(pixel, w)
        run_flow[r] = pixel_flow[pixel]
        slot[pixel] = starts[r]
        starts[r + 1] = starts[r] + count[pixel]
    sorted_scale = np.empty(x.shape[0])
    for k in range(x.shape[0]):
        pixel = y[k] * w + x[k]
        sorted_scale[slot[pixel]] = scale[k]
        slot[pixel] += 1
    return run_x, run_y, run_flow, starts, flow_runs, sorted_scale


@numba.njit(cache=True, nogil=True)
def _field_votes(run_x, run_y, run_flow, starts, scale, lo, hi, flow_x, flow_y, image):
    """Add the bilinear votes of runs ``lo`` to ``hi`` of a :class:`_FieldRuns` to ``image`` (H, W).

    The same votes as :func:`estimator.representation.vote_kernel` at each
    event's ``x' = x - scale * u``.
    """
    h, w = image.shape
    flat = image.reshape(-1)
    for run in range(lo, hi):
        f = run_flow[run]
        u = flow_x[f]
        v = flow_y[f]
        x0 = float(run_x[run])
        y0 = float(run_y[run])
        for k in range(starts[run], starts[run + 1]):
            s = scale[k]
            xs, ys = warped_point(x0, y0, s, u, v)
            if 0.0 <= xs < w - 1 and 0.0 <= ys < h - 1:  # all four pixels inside: unsigned indices, no border tests
                i0 = np.uint64(xs)
                j0 = np.uint64(ys)
                fx = xs - i0
                fy = ys - j0
                corner = j0 * np.uint64(w) + i0
                flat[corner] += (1.0 - fx) * (1.0 - fy)
                flat[corner + np.uint64(1)] += fx * (1.0 - fy)
                flat[corner + np.uint64(w)] += (1.0 - fx) * fy
                flat[corner + np.uint64(w + 1)] += fx * fy
                continue
            if not (-1.0 < xs < w and -1.0 < ys < h):
                continue
            i0 = int(np.floor(xs))
            j0 = int(np.floor(ys))
            fx = xs - i0
            fy = ys - j0
            if j0 >= 0:
                if i0 >= 0:
                    image[j0, i0] += (1.0 - fx) * (1.0 - fy)
                if i0 + 1 < w:
                    image[j0, i0 + 1] += fx * (1.0 - fy)
            if j0 + 1 < h:
                if i0 >= 0:
                    image[j0 + 1, i0] += (1.0 - fx) * fy
                if i0 + 1 < w:
                    image[j0 + 1, i0 + 1] += fx * fy


@numba.njit(cache=True, nogil=True)
def _field_splats(run_x, run_y, run_flow, starts, scale, lo, hi, flow_x, flow_y, spread, edge, ratio, image):
    """Add the Gaussian splats of runs ``lo`` to ``hi`` of a :class:`_FieldRuns` to ``image`` (H, W).

    The same splats as :func:`estimator.splat.gaussian_splat_kernel`.
    """
    h, w = image.shape
    flat = image.reshape(-1)
    n = ratio.shape[0]
    radius = n // 2
    wx = np.empty(n)
    wy = np.empty(n)
    for run in range(lo, hi):
        f = run_flow[run]
        u = flow_x[f]
        v = flow_y[f]
        x0 = float(run_x[run])
        y0 = float(run_y[run])
        for k in range(starts[run], starts[run + 1]):
            s = scale[k]
            xs, ys = warped_point(x0, y0, s, u, v)
            inside, col0, row0, fx, fy = gaussian_cell(xs, ys, radius, h, w)
            if not inside:
                continue
            gaussian_taps(fx, radius, spread, edge, ratio, wx)
            gaussian_taps(fy, radius, spread, edge, ratio, wy)
            if col0 >= 0 and row0 >= 0 and col0 + n <= w and row0 + n <= h:  # the whole square: unsigned indices
                corner = np.uint64(row0) * np.uint64(w) + np.uint64(col0)
                for a in range(n):
                    weight = wy[a]
                    for b in range(np.uint64(n)):
                        flat[corner + b] += weight * wx[b]
                    corner += np.uint64(w)
                continue
            b_lo, b_hi = max(0, -col0), min(n, w - col0)
            for a in range(max(0, -row0), min(n, h - row0)):
                weight = wy[a]
                row = image[row0 + a]
                for b in range(b_lo, b_hi):
                    row[col0 + b] += weight * wx[b]


@numba.njit(cache=True, nogil=True)
def _field_band_image(run_x, run_y, run_flow, starts, scale, lo, hi, flow_x, flow_y, gaussian, spread, edge, ratio,
                      image):
    image[:, :] = 0.0
    if gaussian:
        _field_splats(run_x, run_y, run_flow, starts, scale, lo, hi, flow_x, flow_y, spread, edge, ratio, image)
    else:
        _field_votes(run_x, run_y, run_flow, starts, scale, lo, hi, flow_x, flow_y, image)


@numba.njit(cache=True, nogil=True, parallel=True)
def _field_bands_parallel(run_x, run_y, run_flow, starts, scale, bounds, flow_x, flow_y, gaussian, spread, edge,
                          ratio, bands):
    for band in numba.prange(bounds.shape[0] - 1):
        _field_band_image(run_x, run_y, run_flow, starts, scale, bounds[band], bounds[band + 1], flow_x, flow_y,
                          gaussian, spread, edge, ratio, bands[band])


@numba.njit(cache=True, nogil=True)
def _field_image_kernel(run_x, run_y, run_flow, starts, scale, bounds, flow_x, flow_y, gaussian, spread, edge, ratio,
                        taps, bands, votes, scratch, out):
    """The image of warped events of a :class:`_FieldRuns` into ``out``, one band per thread.

    Band ``b`` is splatted into ``bands[b]`` (into ``votes`` or ``out``
    directly for a single band) and the bands added in band order, so the
    image does not depend on the thread count; bilinear votes are then
    blurred by ``taps`` (one tap: no blur).
    """
    n_bands = bounds.shape[0] - 1
    blurred = not gaussian and taps.shape[0] > 1
    total = votes if blurred else out
    if n_bands == 1:
        _field_band_image(run_x, run_y, run_flow, starts, scale, bounds[0], bounds[1], flow_x, flow_y, gaussian,
                          spread, edge, ratio, total)
    else:
        _field_bands_parallel(run_x, run_y, run_flow, starts, scale, bounds, flow_x, flow_y, gaussian, spread, edge,
                              ratio, bands)
        total[:, :] = bands[0]
        for band in range(1, n_bands):
            total += bands[band]
    if blurred:
        blur_kernel(votes, taps, scratch, out)


@numba.njit(cache=True, nogil=True)
def _field_bilinear_gather(run_x, run_y, run_flow, starts, scale, lo, hi, flow_x, flow_y, d_votes, grad_x, grad_y):
    """Add ``dL/du`` of runs ``lo`` to ``hi`` to their flows' ``grad_x, grad_y``; ``d_votes`` is ``dL/dV``."""
    h, w = d_votes.shape
    flat = d_votes.reshape(-1)
    for run in range(lo, hi):
        f = run_flow[run]
        u = flow_x[f]
        v = flow_y[f]
        x0 = float(run_x[run])
        y0 = float(run_y[run])
        sum_x = 0.0
        sum_y = 0.0
        for k in range(starts[run], starts[run + 1]):
            s = scale[k]
            xs, ys = warped_point(x0, y0, s, u, v)
            if 0.0 <= xs < w - 1 and 0.0 <= ys < h - 1:  # all four pixels inside: unsigned indices, no border tests
                i = np.uint64(xs)
                j = np.uint64(ys)
                fx = xs - i
                fy = ys - j
                corner = j * np.uint64(w) + i
                ga = flat[corner]
                gb = flat[corner + np.uint64(1)]
                gc = flat[corner + np.uint64(w)]
                gd = flat[corner + np.uint64(w + 1)]
            else:
                if not (-1.0 < xs < w and -1.0 < ys < h):
                    continue
                i0 = int(np.floor(xs))
                j0 = int(np.floor(ys))
                fx = xs - i0
                fy = ys - j0
                ga = d_votes[j0, i0] if (j0 >= 0 and i0 >= 0) else 0.0
                gb = d_votes[j0, i0 + 1] if (j0 >= 0 and i0 + 1 < w) else 0.0
                gc = d_votes[j0 + 1, i0] if (j0 + 1 < h and i0 >= 0) else 0.0
                gd = d_votes[j0 + 1, i0 + 1] if (j0 + 1 < h and i0 + 1 < w) else 0.0
            # x' = x - scale * u, so dx'/du = -scale.
            sum_x -= s * ((1.0 - fy) * (gb - ga) + fy * (gd - gc))
            sum_y -= s * ((1.0 - fx) * (gc - ga) + fx * (gd - gb))
        grad_x[f] += sum_x
        grad_y[f] += sum_y


@numba.njit(cache=True, nogil=True)
def _field_gaussian_gather(run_x, run_y, run_flow, starts, scale, lo, hi, flow_x, flow_y, spread, edge, ratio,
                           d_image, grad_x, grad_y):
    """Add ``dL/du`` of runs ``lo`` to ``hi``'s Gaussian splats to their flows' gradients; ``d_image``: ``dL/dI``."""
    h, w = d_image.shape
    flat = d_image.reshape(-1)
    n = ratio.shape[0]
    radius = n // 2
    wx = np.empty(n)
    wy = np.empty(n)
    sx = np.empty(n)
    sy = np.empty(n)
    for run in range(lo, hi):
        f = run_flow[run]
        u = flow_x[f]
        v = flow_y[f]
        x0 = float(run_x[run])
        y0 = float(run_y[run])
        sum_x = 0.0
        sum_y = 0.0
        for k in range(starts[run], starts[run + 1]):
            s = scale[k]
            xs, ys = warped_point(x0, y0, s, u, v)
            inside, col0, row0, fx, fy = gaussian_cell(xs, ys, radius, h, w)
            if not inside:
                continue
            gaussian_taps_and_slopes(fx, radius, spread, edge, ratio, wx, sx)
            gaussian_taps_and_slopes(fy, radius, spread, edge, ratio, wy, sy)
            d_xs = 0.0
            d_ys = 0.0
            if col0 >= 0 and row0 >= 0 and col0 + n <= w and row0 + n <= h:  # the whole square: unsigned indices
                corner = np.uint64(row0) * np.uint64(w) + np.uint64(col0)
                for a in range(n):
                    along_x = 0.0
                    plain = 0.0
                    for b in range(np.uint64(n)):
                        r = flat[corner + b]
                        along_x += r * sx[b]
                        plain += r * wx[b]
                    d_xs += wy[a] * along_x
                    d_ys += sy[a] * plain
                    corner += np.uint64(w)
            else:
                b_lo, b_hi = max(0, -col0), min(n, w - col0)
                for a in range(max(0, -row0), min(n, h - row0)):
                    row = d_image[row0 + a]
                    along_x = 0.0
                    plain = 0.0
                    for b in range(b_lo, b_hi):
                        r = row[col0 + b]
                        along_x += r * sx[b]
                        plain += r * wx[b]
                    d_xs += wy[a] * along_x
                    d_ys += sy[a] * plain
            sum_x -= s * d_xs
            sum_y -= s * d_ys
        grad_x[f] += sum_x
        grad_y[f] += sum_y


@numba.njit(cache=True, nogil=True)
def _field_band_gather(run_x, run_y, run_flow, starts, scale, lo, hi, flow_x, flow_y, gaussian, spread, edge, ratio,
                       d_votes, grad_x, grad_y):
    if gaussian:
        _field_gaussian_gather(run_x, run_y, run_flow, starts, scale, lo, hi, flow_x, flow_y, spread, edge, ratio,
                               d_votes, grad_x, grad_y)
    else:
        _field_bilinear_gather(run_x, run_y, run_flow, starts, scale, lo, hi, flow_x, flow_y, d_votes, grad_x,
                               grad_y)


@numba.njit(cache=True, nogil=True, parallel=True)
def _field_gather_parallel(run_x, run_y, run_flow, starts, scale, bounds, flow_x, flow_y, gaussian, spread, edge,
                           ratio, d_votes, grad_x, grad_y):
    for band in numba.prange(bounds.shape[0] - 1):
        _field_band_gather(run_x, run_y, run_flow, starts, scale, bounds[band], bounds[band + 1], flow_x, flow_y,
                           gaussian, spread, edge, ratio, d_votes, grad_x, grad_y)


@numba.njit(cache=True, nogil=True)
def _field_gather_kernel(run_x, run_y, run_flow, starts, scale, bounds, flow_x, flow_y, gaussian, spread, edge, ratio,
                         d_votes, grad_x, grad_y):
    """Add ``dL/du`` of a :class:`_FieldRuns` to ``grad_x, grad_y`` (per flow), one band per thread.

    A band holds all the runs of its flows, so each flow is written by one band.
    """
    if bounds.shape[0] == 2:
        _field_band_gather(run_x, run_y, run_flow, starts, scale, bounds[0], bounds[1], flow_x, flow_y, gaussian,
                           spread, edge, ratio, d_votes, grad_x, grad_y)
    else:
        _field_gather_parallel(run_x, run_y, run_flow, starts, scale, bounds, flow_x, flow_y, gaussian, spread, edge,
                               ratio, d_votes, grad_x, grad_y)


@numba.njit(cache=True, nogil=True, parallel=True)
def _grid_kernel(run_x, run_y, run_flow, starts, scale, grid_u, grid_v, gaussian, spread, edge, ratio, taps, h, w,
                 n_bands, out):
    """``out[j, i]`` = the loss at flow ``(grid_u[i], grid_v[j])``; one band of grid flows per thread.

    The runs are a single flow's (:attr:`VarianceLoss._one`), and each value
    is computed as :func:`_field_image_kernel` computes it for one band.
    """
    n_flows = grid_u.shape[0] * grid_v.shape[0]
    n_runs = run_x.shape[0]
    blurred = not gaussian and taps.shape[0] > 1
    for band in numba.prange(n_bands):
        image = np.empty((h, w))
        votes = np.empty((h, w))
        scratch = np.empty((h, w))
        flow_x = np.empty(1)
        flow_y = np.empty(1)
        for index in range(band * n_flows // n_bands, (band + 1) * n_flows // n_bands):
            jv, iu = divmod(index, grid_u.shape[0])
            flow_x[0] = grid_u[iu]
            flow_y[0] = grid_v[jv]
            _field_band_image(run_x, run_y, run_flow, starts, scale, 0, n_runs, flow_x, flow_y, gaussian, spread,
                              edge, ratio, votes if blurred else image)
            if blurred:
                blur_kernel(votes, taps, scratch, image)
            out[jv, iu] = _variance_kernel(image)[0]
