"""Event representations: time surfaces and the image of warped events.

A time surface of polarity ``p`` at reference time ``t_ref`` holds, at each
pixel, the latest timestamp of a ``p`` event in ``(t_ref - tau, t_ref]``,
relative to ``t_ref`` (so values lie in ``(-tau, 0]``). Pixels without such an
event are undefined: NaN in :attr:`TimeSurfaces.values`, False in
:attr:`TimeSurfaces.defined`, never zero.

The image of warped events moves each event of a time window along a flow
to a reference time, ``x' = x - (t - t_ref) / dt * u`` with ``u`` in pixels
per ``dt``, and accumulates the events there by bilinear voting, blurred by
a Gaussian of :data:`~estimator.defaults.DEFAULT_VARIANCE_SIGMA` px unless
told otherwise. The numba kernels ``vote_kernel`` and ``blur_kernel`` are
the single place that warps and blurs; the variance loss builds on them.
They, ``warped_cell`` and ``event_flows`` are internal to the estimator
(importable, not in ``__all__``): they assume validated input.

Every time interval is half-open, ``(a, b]`` (see :mod:`estimator.window`),
and every function taking more than one time takes them by keyword.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numba
import numpy as np

from estimator.defaults import DEFAULT_VARIANCE_SIGMA

__all__ = [
    "BLUR_TRUNCATE", "POLARITIES", "EventArrays", "TimeSurfaces", "as_event_arrays", "as_flow", "as_shape",
    "gaussian_weights", "image_of_warped_events", "select_window", "time_surfaces",
]

POLARITIES = (1, -1)
"""Polarity of each channel of a :class:`TimeSurfaces`: channel 0 is +1, channel 1 is -1."""

BLUR_TRUNCATE = 4.0
"""The Gaussian blur of an image of warped events is cut off at this many sigmas."""


class EventArrays(NamedTuple):
    """Events as plain arrays: ``x``, ``y`` int64 pixels, ``t`` float64 s, ``p`` int8 +1/-1."""

    x: np.ndarray
    y: np.ndarray
    t: np.ndarray
    p: np.ndarray


def as_event_arrays(events: Any) -> EventArrays:
    """Read events from an object with ``x, y, t, p`` attributes or a 4-tuple.

    Also accepts a structured array with fields ``x, y, t, p``. Polarity may
    be given as +1/-1 or as 1/0 (a boolean "on" flag); it is returned as +1/-1.
    """
    if isinstance(events, np.ndarray) and events.dtype.names:
        x, y, t, p = (events[name] for name in ("x", "y", "t", "p"))
    elif all(hasattr(events, a) for a in ("x", "y", "t", "p")):
        x, y, t, p = events.x, events.y, events.t, events.p
    elif isinstance(events, (tuple, list)) and len(events) == 4:
        x, y, t, p = events
    else:
        raise TypeError(
            "events must have attributes x, y, t, p or be a tuple (x, y, t, p), "
            f"got {type(events).__name__}"
        )
    x = np.asarray(x).astype(np.int64, copy=False).reshape(-1)
    y = np.asarray(y).astype(np.int64, copy=False).reshape(-1)
    t = np.asarray(t, dtype=np.float64).reshape(-1)
    p = np.asarray(p).reshape(-1)
    if not (x.shape == y.shape == t.shape == p.shape):
        raise ValueError(f"x, y, t, p must have the same length, got {x.size}, {y.size}, {t.size}, {p.size}")
    p = np.where(p > 0, 1, -1).astype(np.int8)
    return EventArrays(x, y, t, p)


@dataclass(frozen=True, eq=False)
class TimeSurfaces:
    """Time surfaces of both polarities at one reference time.

    Attributes
    ----------
    values : (2, H, W) float64
        Latest event time minus ``t_ref``, in seconds, in ``(-tau, 0]``;
        NaN where undefined. Channel order is :data:`POLARITIES`.
    t_ref : float
        Reference time in seconds.
    tau : float
        Window length in seconds.
    """

    values: np.ndarray
    t_ref: float
    tau: float

    @property
    def defined(self) -> np.ndarray:
        """(2, H, W) bool: pixels with at least one event in the window."""
        return ~np.isnan(self.values)

    @property
    def shape(self) -> tuple[int, int]:
        return self.values.shape[1:]


def as_shape(shape: tuple[int, int]) -> tuple[int, int]:
    """Validate an image size ``(H, W)`` in pixels, both ``>= 1``; return it as two ints."""
    if len(shape) != 2 or int(shape[0]) <= 0 or int(shape[1]) <= 0:
        raise ValueError(f"shape must be (height, width) with positive sizes, got {shape!r}")
    return int(shape[0]), int(shape[1])


def time_surfaces(events: Any, shape: tuple[int, int], *, t_ref: float, tau: float) -> TimeSurfaces:
    """Latest-timestamp surfaces of both polarities.

    Parameters
    ----------
    events : object with ``x, y, t, p`` or tuple
        Events in any order; see :func:`as_event_arrays`.
    shape : (H, W)
        Sensor size; events outside it are ignored.
    t_ref : float
        Reference time in seconds (keyword only, like ``tau``).
    tau : float
        Window in seconds, ``> 0``: events with ``t_ref - tau < t <= t_ref`` count.

    Returns
    -------
    TimeSurfaces
        ``values[c, y, x]`` is the latest such event time minus ``t_ref``.

    Notes
    -----
    For a :class:`~estimator.window.Window` ``w`` the method's surface is
    ``time_surfaces(events, shape, t_ref=w.t0, tau=w.tau)`` and the shifted
    one ``time_surfaces(events, shape, t_ref=w.end, tau=w.tau)``.
    """
    if not (np.isfinite(tau) and tau > 0):
        raise ValueError(f"tau must be a positive number of seconds, got {tau!r}")
    if not np.isfinite(t_ref):
        raise ValueError(f"t_ref must be a finite time in seconds, got {t_ref!r}")
    h, w = as_shape(shape)
    ev = as_event_arrays(events)
    values = np.full((2, h, w), np.nan)
    _latest_kernel(ev.x, ev.y, ev.t, ev.p, float(t_ref), float(tau), values)
    return TimeSurfaces(values, float(t_ref), float(tau))


@numba.njit(cache=True, nogil=True)
def _latest_kernel(x, y, t, p, t_ref, tau, values):
    h, w = values.shape[1], values.shape[2]
    t_start = t_ref - tau
    for k in range(t.shape[0]):
        tk = t[k]
        if tk <= t_start or tk > t_ref:
            continue
        xk, yk = x[k], y[k]
        if xk < 0 or yk < 0 or xk >= w or yk >= h:
            continue
        c = 0 if p[k] > 0 else 1
        rel = tk - t_ref
        old = values[c, yk, xk]
        if not (old >= rel):  # also true when old is NaN
            values[c, yk, xk] = rel


def as_flow(flow: Any, shape: tuple[int, int]) -> np.ndarray:
    """Validate a flow in pixels per ``dt``: one flow ``(2,)`` or a per-pixel field ``(H, W, 2)``.

    Parameters
    ----------
    flow : array_like, (2,) or (H, W, 2)
        ``[..., 0]`` is the x component. Values must be finite.
    shape : (H, W)
        Image size the per-pixel field must match.

    Returns
    -------
    np.ndarray
        The flow as a float64 C-contiguous array of the same shape.
    """
    arr = np.ascontiguousarray(flow, dtype=np.float64)
    if arr.shape == (2,):
        finite = math.isfinite(arr[0]) and math.isfinite(arr[1])  # faster than numpy on two numbers
    else:
        h, w = as_shape(shape)
        if arr.shape != (h, w, 2):
            raise ValueError(f"flow must have shape (2,) or {(h, w, 2)} (px per dt, [..., 0] = x), got {arr.shape}")
        finite = bool(np.all(np.isfinite(arr)))
    if not finite:
        raise ValueError(f"flow must be finite, got {np.count_nonzero(~np.isfinite(arr))} non-finite values")
    return arr


def select_window(events: Any, shape: tuple[int, int], *, t_start: float, t_end: float) -> EventArrays:
    """Events of ``(t_start, t_end]`` inside an image, in their input order.

    Parameters
    ----------
    events : object with ``x, y, t, p`` or tuple
        Events in any order; see :func:`as_event_arrays`.
    shape : (H, W)
        Image size; events outside it are left out.
    t_start, t_end : float
        Window in seconds, finite, ``t_start <= t_end``: events with
        ``t_start < t <= t_end`` are kept (for a :class:`~estimator.window.Window`
        ``w``, ``t_start=w.start, t_end=w.end``).

    Returns
    -------
    EventArrays
        Contiguous copies of the kept events.
    """
    h, w = as_shape(shape)
    if not (np.isfinite(t_start) and np.isfinite(t_end) and t_start <= t_end):
        raise ValueError(f"need finite t_start <= t_end in seconds, got t_start={t_start!r}, t_end={t_end!r}")
    ev = as_event_arrays(events)
    keep = (ev.t > t_start) & (ev.t <= t_end) & (ev.x >= 0) & (ev.x < w) & (ev.y >= 0) & (ev.y < h)
    return EventArrays(*(np.ascontiguousarray(a[keep]) for a in ev))


def gaussian_weights(sigma: float) -> np.ndarray:
    """Normalised 1-D Gaussian taps of standard deviation ``sigma`` px, cut at :data:`BLUR_TRUNCATE` sigmas.

    ``sigma = 0`` gives the single tap ``[1.0]`` (no blur). The taps are
    symmetric, so the zero-padded blur they define is a symmetric linear map.
    """
    if not (np.isfinite(sigma) and sigma >= 0):
        raise ValueError(f"sigma must be a finite blur width >= 0 in pixels, got {sigma!r}")
    radius = int(np.ceil(BLUR_TRUNCATE * sigma))
    if radius == 0:
        return np.ones(1)
    offsets = np.arange(-radius, radius + 1, dtype=np.float64)
    taps = np.exp(-0.5 * (offsets / sigma) ** 2)
    return taps / taps.sum()


def image_of_warped_events(
    events: Any, shape: tuple[int, int], flow: Any, *,
    t_ref: float, dt: float, t_start: float, t_end: float, sigma: float = DEFAULT_VARIANCE_SIGMA,
) -> np.ndarray:
    """Image of the events of ``(t_start, t_end]`` warped to ``t_ref`` along ``flow``.

    Each event moves to ``x' = x - (t - t_ref) / dt * u`` and splits its unit
    vote bilinearly among the four pixels around ``x'``; votes that land
    outside the image are lost. The image is then blurred by a Gaussian of
    ``sigma`` px with zero padding (mass blurred past the border is lost too).

    Parameters
    ----------
    events : object with ``x, y, t, p`` or tuple
        Events in any order; see :func:`as_event_arrays`. Polarity is ignored.
    shape : (H, W)
        Image size; events outside it are ignored.
    flow : (2,) or (H, W, 2) array_like
        Flow in px per ``dt``: one for all events, or a field looked up at each
        event's own pixel ``[y, x]``.
    t_ref : float
        Time the events are warped to, seconds (keyword only, like all times).
    dt : float
        Time unit of the flow, seconds, ``> 0``.
    t_start, t_end : float
        Window in seconds: events with ``t_start < t <= t_end`` count.
    sigma : float
        Gaussian blur in pixels, ``>= 0``; 0 means none. Default
        :data:`~estimator.defaults.DEFAULT_VARIANCE_SIGMA`, that of every
        variance in the estimator.

    Returns
    -------
    (H, W) float64
        Vote counts (each event carries total weight 1).
    """
    h, w = as_shape(shape)
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
    if not np.isfinite(t_ref):
        raise ValueError(f"t_ref must be a finite time in seconds, got {t_ref!r}")
    taps = gaussian_weights(sigma)
    u = as_flow(flow, (h, w))
    ev = select_window(events, (h, w), t_start=t_start, t_end=t_end)
    flow_x, flow_y = event_flows(u, ev)
    image = np.zeros((h, w))
    vote_kernel(ev.x, ev.y, ev.t, float(t_ref), float(dt), flow_x, flow_y, image)
    if taps.size == 1:
        return image
    blurred = np.empty_like(image)
    blur_kernel(image, taps, np.empty_like(image), blurred)
    return blurred


def event_flows(flow: np.ndarray, ev: EventArrays) -> tuple[np.ndarray, np.ndarray]:
    """Flow components seen by each event: length-1 arrays for one flow, per event for a field."""
    if flow.ndim == 1:
        return flow[:1].copy(), flow[1:].copy()
    return np.ascontiguousarray(flow[ev.y, ev.x, 0]), np.ascontiguousarray(flow[ev.y, ev.x, 1])


@numba.njit(cache=True, nogil=True)
def warped_cell(x, y, t, t_ref, dt, flow_x, flow_y, k, h, w):
    """Where event ``k`` lands when warped to ``t_ref``: ``x' = x - (t - t_ref)/dt * u``.

    Returns ``(inside, i0, j0, fx, fy, scale)``: the bilinear cell's top-left
    pixel ``(i0, j0)``, the fractional offsets, ``scale = (t - t_ref)/dt`` (so
    ``dx'/du = -scale``); ``inside`` is False when no vote lands in the image.
    ``flow_x, flow_y`` have length 1 (one flow) or one entry per event.
    """
    e = k if flow_x.shape[0] > 1 else 0
    scale = (t[k] - t_ref) / dt
    xs = x[k] - scale * flow_x[e]
    ys = y[k] - scale * flow_y[e]
    if not (-1.0 < xs < w and -1.0 < ys < h):
        return False, 0, 0, 0.0, 0.0, scale
    i0 = int(np.floor(xs))
    j0 = int(np.floor(ys))
    return True, i0, j0, xs - i0, ys - j0, scale


@numba.njit(cache=True, nogil=True)
def vote_kernel(x, y, t, t_ref, dt, flow_x, flow_y, image):
    """Add the bilinear votes of events warped to ``t_ref`` to ``image`` (H, W).

    ``flow_x, flow_y`` have length 1 (one flow) or one entry per event.
    """
    h, w = image.shape
    for k in range(t.shape[0]):
        inside, i0, j0, fx, fy, _ = warped_cell(x, y, t, t_ref, dt, flow_x, flow_y, k, h, w)
        if not inside:
            continue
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
def blur_kernel(image, taps, scratch, out):
    """Separable blur of ``image`` (H, W) with symmetric ``taps``, zero padding, into ``out``.

    Each pass adds one tap at a time over contiguous rows, so the inner loops vectorise.
    """
    h, w = image.shape
    radius = taps.shape[0] // 2
    scratch[:, :] = 0.0
    for j in range(h):
        for d in range(taps.shape[0]):
            shift = d - radius
            tap = taps[d]
            for i in range(max(0, -shift), min(w, w - shift)):
                scratch[j, i] += tap * image[j, i + shift]
    out[:, :] = 0.0
    for j in range(h):
        for d in range(max(0, radius - j), min(taps.shape[0], h + radius - j)):
            source = j + d - radius
            tap = taps[d]
            for i in range(w):
                out[j, i] += tap * scratch[source, i]
