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

Cost: the kernels take the events in runs that share a flow (all events for
one flow; sorted by pixel, or by block, once, for a field), so each run's
flow is read once and its gradient summed in a register. A bilinear vote
costs about 5 ns per event and its gradient about 6 ns, on this project's
2-core machine; a Gaussian splat of 1 px (64 pixels, 4 exponentials) about
75 ns and its gradient about 110 ns. Fields and blocks of at least
:data:`PARALLEL_MIN_EVENTS` events are split into :data:`EVENT_BANDS` bands
for the numba threads; one flow stays on one thread and in the events' own
order, so that it gives the same sums, bit for bit, as a plain loop over
the events.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

from estimator.defaults import DEFAULT_VARIANCE_SIGMA
from estimator.representation import (
    as_flow, as_shape, blur_kernel, select_window, splat_arguments, vote_kernel, warped_cell, warped_image_kernel,
)
from estimator.splat import (
    DEFAULT_SPLAT, gaussian_cell, gaussian_splat_kernel, gaussian_taps_and_slopes, warped_position,
)

__all__ = ["EVENT_BANDS", "MIN_EVENTS", "PARALLEL_MIN_EVENTS", "BlockVarianceLoss", "VarianceLoss", "variance_loss"]

MIN_EVENTS = 2
"""Fewest events in a window for the variance loss to depend on the flow."""

EVENT_BANDS = 2
"""A flow field over a window of at least :data:`PARALLEL_MIN_EVENTS` events is evaluated in this
many bands of pixels (or blocks) with about as many events each, one per numba thread: each band's
events are splatted into an image of its own, the images added in band order, and each band
writes the gradients of its own pixels. The result does not depend on the number of threads."""

PARALLEL_MIN_EVENTS = 20_000
"""Fewer events than this are warped by one thread: a parallel launch would cost more. A single
flow is always warped by one thread, in the events' order (the patch solver's grid search shares
its flows among the threads instead)."""


class _Runs:
    """Events ordered in runs that share a flow, and the bands of runs the threads take.

    Run ``r`` is events ``starts[r]`` to ``starts[r + 1]`` of ``x, y, scale``;
    band ``b`` is runs ``bounds[b]`` to ``bounds[b + 1]``.
    """

    def __init__(self, x: np.ndarray, y: np.ndarray, scale: np.ndarray, starts: np.ndarray, banded: bool) -> None:
        self.x, self.y, self.scale, self.starts = x, y, scale, starts
        n_runs = starts.shape[0] - 1
        n = x.shape[0]
        if banded and n >= PARALLEL_MIN_EVENTS and n_runs >= EVENT_BANDS:
            targets = np.arange(EVENT_BANDS + 1) * n // EVENT_BANDS
            self.bounds = np.clip(np.searchsorted(starts, targets), 0, n_runs)
            self.bounds[0], self.bounds[-1] = 0, n_runs
        else:
            self.bounds = np.array([0, n_runs])

    @classmethod
    def grouped(cls, x: np.ndarray, y: np.ndarray, scale: np.ndarray, group: np.ndarray, n_groups: int) -> _Runs:
        """The events as one run per group (``group`` ints in ``[0, n_groups)``), banded."""
        sorted_x, sorted_y, sorted_scale = np.empty_like(x), np.empty_like(y), np.empty_like(scale)
        starts = _group_kernel(x, y, scale, group, n_groups, sorted_x, sorted_y, sorted_scale)
        return cls(sorted_x, sorted_y, sorted_scale, starts, banded=True)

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
    ``t_ref=w.t0, dt=w.dt, t_start=w.start, t_end=w.end``. Calling it with a flow ``(2,)`` or ``(H, W, 2)`` in px per ``dt`` returns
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
        self._one = _Runs(ev.x, ev.y, self._scale, np.array([0, self.n_events]), banded=False)
        self._per_pixel: _Runs | None = None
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
            self._per_pixel = _Runs.grouped(ev.x, ev.y, self._scale, ev.y * self.shape[1] + ev.x,
                                            self.shape[0] * self.shape[1])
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
            ev = self.events
            _grid_kernel(ev.x, ev.y, self._scale, gu, gv, *self._splat, self.shape[0], self.shape[1],
                         max(1, numba.get_num_threads()), out)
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
        if runs.n_bands == 1:
            warped_image_kernel(runs.x, runs.y, runs.scale, runs.starts, flow_x, flow_y, *self._splat, work.votes,
                                work.scratch, work.image)
        else:
            _banded_image_kernel(runs.x, runs.y, runs.scale, runs.starts, runs.bounds, flow_x, flow_y, *self._splat,
                                 work.bands, work.votes, work.scratch, work.image)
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
        _banded_gather_kernel(runs.x, runs.y, runs.scale, runs.starts, runs.bounds, flow_x, flow_y,
                              *self._splat[:4], d_votes, grad_x, grad_y)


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
        group = np.ascontiguousarray(block, dtype=np.int64).reshape(-1)[ev.y * loss.shape[1] + ev.x]
        self._runs = _Runs.grouped(ev.x, ev.y, loss._scale, group, n_blocks)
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
def _group_kernel(x, y, scale, group, n_groups, sorted_x, sorted_y, sorted_scale):
    """Stable counting sort of the events by ``group`` (ints in ``[0, n_groups)``) into the ``sorted_`` arrays.

    Returns ``starts``: group ``g`` holds sorted events ``starts[g]`` to
    ``starts[g + 1]``, in their input order.
    """
    starts = np.zeros(n_groups + 1, np.int64)
    for k in range(group.shape[0]):
        starts[group[k] + 1] += 1
    for g in range(n_groups):
        starts[g + 1] += starts[g]
    filled = starts[:-1].copy()
    for k in range(group.shape[0]):
        slot = filled[group[k]]
        sorted_x[slot] = x[k]
        sorted_y[slot] = y[k]
        sorted_scale[slot] = scale[k]
        filled[group[k]] = slot + 1
    return starts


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


@numba.njit(cache=True, nogil=True, parallel=True)
def _banded_image_kernel(x, y, scale, starts, bounds, flow_x, flow_y, gaussian, spread, edge, ratio, taps, bands,
                         votes, scratch, out):
    """:func:`~estimator.representation.warped_image_kernel` with the runs split into bands.

    Band ``b`` (runs ``bounds[b]`` to ``bounds[b + 1]``) is splatted into
    ``bands[b]`` by one thread; the images are added in band order.
    """
    n_bands = bounds.shape[0] - 1
    for band in numba.prange(n_bands):
        lo, hi = bounds[band], bounds[band + 1]
        image = bands[band]
        image[:, :] = 0.0
        if gaussian:
            gaussian_splat_kernel(x, y, scale, starts[lo:hi + 1], flow_x[lo:hi], flow_y[lo:hi], spread, edge, ratio,
                                  image)
        else:
            vote_kernel(x, y, scale, starts[lo:hi + 1], flow_x[lo:hi], flow_y[lo:hi], image)
    blurred = not gaussian and taps.shape[0] > 1
    total = votes if blurred else out
    total[:, :] = bands[0]
    for band in range(1, n_bands):
        total += bands[band]
    if blurred:
        blur_kernel(votes, taps, scratch, out)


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


@numba.njit(cache=True, nogil=True, parallel=True)
def _banded_gather_kernel(x, y, scale, starts, bounds, flow_x, flow_y, gaussian, spread, edge, ratio, d_votes,
                          grad_x, grad_y):
    """Add ``dL/du`` of each run's events to ``grad_x[r], grad_y[r]``, ``d_votes`` being ``dL/dV``.

    One band of runs per thread (see :func:`_banded_image_kernel`); each run
    is written by its band only.
    """
    for band in numba.prange(bounds.shape[0] - 1):
        lo, hi = bounds[band], bounds[band + 1]
        if gaussian:
            _gaussian_gather(x, y, scale, starts[lo:hi + 1], flow_x[lo:hi], flow_y[lo:hi], spread, edge, ratio,
                             d_votes, grad_x[lo:hi], grad_y[lo:hi])
        else:
            _bilinear_gather(x, y, scale, starts[lo:hi + 1], flow_x[lo:hi], flow_y[lo:hi], d_votes, grad_x[lo:hi],
                             grad_y[lo:hi])


@numba.njit(cache=True, nogil=True)
def _bilinear_gather(x, y, scale, starts, flow_x, flow_y, d_votes, grad_x, grad_y):
    """Add ``dL/du = -scale * dL/dx'`` of each run's events to its ``grad_x, grad_y``; ``d_votes`` is ``dL/dV``."""
    h, w = d_votes.shape
    flat = d_votes.reshape(-1)
    for run in range(flow_x.shape[0]):
        u = flow_x[run]
        v = flow_y[run]
        sum_x = 0.0
        sum_y = 0.0
        for k in range(starts[run], starts[run + 1]):
            xs, ys = warped_position(x, y, scale, k, u, v)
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
                inside, i0, j0, fx, fy = warped_cell(x, y, scale, k, u, v, h, w)
                if not inside:
                    continue
                ga = d_votes[j0, i0] if (j0 >= 0 and i0 >= 0) else 0.0
                gb = d_votes[j0, i0 + 1] if (j0 >= 0 and i0 + 1 < w) else 0.0
                gc = d_votes[j0 + 1, i0] if (j0 + 1 < h and i0 >= 0) else 0.0
                gd = d_votes[j0 + 1, i0 + 1] if (j0 + 1 < h and i0 + 1 < w) else 0.0
            # x' = x - scale * u, so dx'/du = -scale.
            sum_x -= scale[k] * ((1.0 - fy) * (gb - ga) + fy * (gd - gc))
            sum_y -= scale[k] * ((1.0 - fx) * (gc - ga) + fx * (gd - gb))
        grad_x[run] += sum_x
        grad_y[run] += sum_y


@numba.njit(cache=True, nogil=True)
def _gaussian_gather(x, y, scale, starts, flow_x, flow_y, spread, edge, ratio, d_image, grad_x, grad_y):
    """Add ``dL/du`` of each run's Gaussian splats to its ``grad_x, grad_y``; ``d_image`` is ``dL/dI``."""
    h, w = d_image.shape
    flat = d_image.reshape(-1)
    n = ratio.shape[0]
    radius = n // 2
    wx = np.empty(n)
    wy = np.empty(n)
    sx = np.empty(n)
    sy = np.empty(n)
    for run in range(flow_x.shape[0]):
        u = flow_x[run]
        v = flow_y[run]
        sum_x = 0.0
        sum_y = 0.0
        for k in range(starts[run], starts[run + 1]):
            xs, ys = warped_position(x, y, scale, k, u, v)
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
            sum_x -= scale[k] * d_xs
            sum_y -= scale[k] * d_ys
        grad_x[run] += sum_x
        grad_y[run] += sum_y


@numba.njit(cache=True, nogil=True, parallel=True)
def _grid_kernel(x, y, scale, grid_u, grid_v, gaussian, spread, edge, ratio, taps, h, w, n_bands, out):
    """``out[j, i]`` = the loss at flow ``(grid_u[i], grid_v[j])``; one band of grid flows per thread."""
    n_flows = grid_u.shape[0] * grid_v.shape[0]
    starts = np.array([0, x.shape[0]])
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
            warped_image_kernel(x, y, scale, starts, flow_x, flow_y, gaussian, spread, edge, ratio, taps, votes,
                                scratch, image)
            out[jv, iu] = _variance_kernel(image)[0]
