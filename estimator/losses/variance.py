"""The contrast-maximisation baseline: negative variance of the image of warped events.

With ``I_u`` the image of warped events (:func:`estimator.representation.image_of_warped_events`),
``B`` the zero-padded Gaussian blur of ``sigma`` px (default
:data:`~estimator.defaults.DEFAULT_VARIANCE_SIGMA`, the same at every entry
point) and ``N = H * W``, the loss is

    L(u) = -Var(B I_u) = -(1/N) sum_x (B I_u(x) - mean(B I_u))**2,

negated so that every loss of the estimator is minimised. Its gradient is the
exact chain rule: ``dL/d(B I) = -(2/N) (B I - mean)``; ``B`` is a symmetric
matrix (symmetric taps, zero padding), so ``dL/dI = B dL/d(B I)``; and each
event's bilinear weights are linear in its warped position
``x' = x - (t - t_ref)/dt * u`` within a pixel cell. ``L`` is continuous in
``u`` and smooth between the kinks where some event's ``x'`` crosses a pixel
row or column; the gradient there is the one-sided derivative from the cell
``floor(x')``.

A window with fewer than :data:`MIN_EVENTS` events carries no motion: its
loss is 0.0 with zero gradient.

The loss has kinks where many events cross a pixel column or row
together -- at the true flow of a sharp edge, all of its events do -- so
solvers must tolerate one-sided gradients there.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

from estimator.defaults import DEFAULT_VARIANCE_SIGMA
from estimator.representation import (
    as_flow, as_shape, blur_kernel, event_flows, gaussian_weights, select_window, vote_kernel, warped_cell,
)

__all__ = ["MIN_EVENTS", "VarianceLoss", "variance_loss"]

MIN_EVENTS = 2
"""Fewest events in a window for the variance loss to depend on the flow."""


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
        Gaussian blur in pixels, ``>= 0`` (default
        :data:`~estimator.defaults.DEFAULT_VARIANCE_SIGMA`).

    The ``"variance"`` entry of :func:`~estimator.losses.registry.make_loss`
    builds it from a :class:`~estimator.window.Window` ``w`` with
    ``t_ref=w.t0, dt=w.dt, t_start=w.start, t_end=w.end``. Calling it with a flow ``(2,)`` or ``(H, W, 2)`` in px per ``dt`` returns
    ``(loss, gradient)``, the gradient shaped like the flow.
    """

    name = "variance"

    def __init__(
        self, events: Any, shape: tuple[int, int], *, t_ref: float, dt: float,
        t_start: float, t_end: float, sigma: float = DEFAULT_VARIANCE_SIGMA,
    ) -> None:
        self.shape = as_shape(shape)
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
        if not np.isfinite(t_ref):
            raise ValueError(f"t_ref must be a finite time in seconds, got {t_ref!r}")
        self.t_ref = float(t_ref)
        self.dt = float(dt)
        self.sigma = float(sigma)
        self._taps = gaussian_weights(sigma)
        self.events = select_window(events, self.shape, t_start=t_start, t_end=t_end)

    def __call__(self, flow: Any) -> tuple[float, np.ndarray]:
        u = as_flow(flow, self.shape)
        ev = self.events
        if ev.t.shape[0] < MIN_EVENTS:
            return 0.0, np.zeros_like(u)
        flow_x, flow_y = event_flows(u, ev)
        grad_x = np.zeros_like(flow_x)
        grad_y = np.zeros_like(flow_y)
        h, w = self.shape
        value = _variance_kernel(
            ev.x, ev.y, ev.t, self.t_ref, self.dt, flow_x, flow_y, self._taps, h, w, grad_x, grad_y,
        )
        if u.ndim == 1:
            return float(value), np.array([grad_x[0], grad_y[0]])
        pixel = ev.y * w + ev.x
        grad = np.stack(
            [np.bincount(pixel, grad_x, h * w), np.bincount(pixel, grad_y, h * w)], axis=-1,
        )
        return float(value), grad.reshape(h, w, 2)

    def evaluate_grid(self, grid_u: np.ndarray, grid_v: np.ndarray) -> np.ndarray:
        """Loss at every single flow ``(grid_u[i], grid_v[j])``: a (len(grid_v), len(grid_u)) array."""
        gu = np.ascontiguousarray(grid_u, dtype=np.float64)
        gv = np.ascontiguousarray(grid_v, dtype=np.float64)
        out = np.zeros((gv.shape[0], gu.shape[0]))
        ev = self.events
        if ev.t.shape[0] >= MIN_EVENTS:
            h, w = self.shape
            _variance_grid_kernel(ev.x, ev.y, ev.t, self.t_ref, self.dt, gu, gv, self._taps, h, w, out)
        return out


def variance_loss(
    events: Any, shape: tuple[int, int], flow: Any, *, t_ref: float, dt: float,
    t_start: float, t_end: float, sigma: float = DEFAULT_VARIANCE_SIGMA,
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
        Gaussian blur in pixels, ``>= 0`` (default
        :data:`~estimator.defaults.DEFAULT_VARIANCE_SIGMA`).

    Returns
    -------
    loss : float
        ``-Var`` of the (blurred) image of warped events, in votes squared.
    gradient : float64 array shaped like ``flow``
        ``dL/du``; for a field, entry ``[y, x]`` sums over the events at that pixel.
    """
    return VarianceLoss(events, shape, t_ref=t_ref, dt=dt, t_start=t_start, t_end=t_end, sigma=sigma)(flow)


@numba.njit(cache=True, nogil=True)
def _blurred(image, taps, scratch, out):
    if taps.shape[0] == 1:
        out[:, :] = image
    else:
        blur_kernel(image, taps, scratch, out)


@numba.njit(cache=True, nogil=True)
def _variance_kernel(x, y, t, t_ref, dt, flow_x, flow_y, taps, h, w, grad_x, grad_y):
    image = np.zeros((h, w))
    scratch = np.empty((h, w))
    blurred = np.empty((h, w))
    vote_kernel(x, y, t, t_ref, dt, flow_x, flow_y, image)
    _blurred(image, taps, scratch, blurred)
    n = h * w
    mean = blurred.sum() / n
    # dL/d(BI) = -(2/N)(BI - mean); then dL/dI = B dL/d(BI), stored in `image`.
    variance = 0.0
    for j in range(h):
        for i in range(w):
            centred = blurred[j, i] - mean
            variance += centred * centred
            blurred[j, i] = -2.0 * centred / n
    _blurred(blurred, taps, scratch, image)
    per_event = flow_x.shape[0] > 1
    for k in range(t.shape[0]):
        inside, i0, j0, fx, fy, scale = warped_cell(x, y, t, t_ref, dt, flow_x, flow_y, k, h, w)
        if not inside:
            continue
        e = k if per_event else 0
        ga = image[j0, i0] if (j0 >= 0 and i0 >= 0) else 0.0
        gb = image[j0, i0 + 1] if (j0 >= 0 and i0 + 1 < w) else 0.0
        gc = image[j0 + 1, i0] if (j0 + 1 < h and i0 >= 0) else 0.0
        gd = image[j0 + 1, i0 + 1] if (j0 + 1 < h and i0 + 1 < w) else 0.0
        d_xs = (1.0 - fy) * (gb - ga) + fy * (gd - gc)
        d_ys = (1.0 - fx) * (gc - ga) + fx * (gd - gb)
        # x' = x - scale * u, so dx'/du = -scale.
        grad_x[e] -= scale * d_xs
        grad_y[e] -= scale * d_ys
    return -variance / n


@numba.njit(cache=True, nogil=True)
def _variance_grid_kernel(x, y, t, t_ref, dt, grid_u, grid_v, taps, h, w, out):
    image = np.empty((h, w))
    scratch = np.empty((h, w))
    blurred = np.empty((h, w))
    flow_x = np.empty(1)
    flow_y = np.empty(1)
    n = h * w
    for jv in range(grid_v.shape[0]):
        for iu in range(grid_u.shape[0]):
            image[:, :] = 0.0
            flow_x[0] = grid_u[iu]
            flow_y[0] = grid_v[jv]
            vote_kernel(x, y, t, t_ref, dt, flow_x, flow_y, image)
            _blurred(image, taps, scratch, blurred)
            mean = blurred.sum() / n
            variance = 0.0
            for j in range(h):
                for i in range(w):
                    centred = blurred[j, i] - mean
                    variance += centred * centred
            out[jv, iu] = -variance / n
