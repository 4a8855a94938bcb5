"""Background-activity denoising: the nearest-neighbour support filter.

An event is kept when another event fired at one of its neighbouring pixels
shortly before it; otherwise it is taken for background activity (shot
noise, leak) and removed (Delbruck, "Frame-free dynamic digital vision",
Symposium on Secure-Life Electronics, 2008; the ``BackgroundActivityFilter``
of jAER). Moving edges fire runs of neighbouring pixels within a short time,
so their events support each other; shot noise is independent per pixel, so
an isolated noise event has no neighbour within the window.

The rule, exactly:

* neighbourhood: the pixels within Chebyshev distance ``radius_px`` of the
  event's pixel, **the pixel itself excluded** (as in the classic filter: a
  hot or noisy pixel must not support itself, and a single pixel's own
  repeated events say nothing about a moving edge);
* support: a neighbour's latest event (of either polarity) lies in
  ``(t - window_s, t]``, the half-open interval of the estimator (see
  :mod:`estimator.window`);
* every event, kept or removed, then becomes its pixel's latest event (the
  classic filter's timestamp map), so the fate of an event depends only on
  the events before it in time: the filter is causal and runs in one pass.

Events are taken in time order; events with equal times in the order given
(a stable sort), an earlier one of a tie supporting a later one.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

from estimator.representation import EventArrays, as_event_arrays, as_shape

__all__ = [
    "DEFAULT_BAF_RADIUS_PX",
    "DEFAULT_BAF_WINDOW_S",
    "background_activity_filter",
    "background_activity_mask",
]

DEFAULT_BAF_RADIUS_PX = 1
"""Neighbourhood of the filter: the 8 pixels around the event's (Chebyshev distance 1)."""

DEFAULT_BAF_WINDOW_S = 0.005
"""Support window of the filter, seconds: the paper's ``dt``.

An isolated shot-noise event survives when one of its 8 neighbours fired in
the window before it, with probability ``1 - exp(-8 r window_s)`` for noise
of ``r`` Hz per pixel: 3.9 % at 1 Hz. An edge moving at ``s`` px per 5 ms
reaches the next pixel after ``5 / s`` ms: faster than 1 px per dt, the
pixel behind an edge fired within the window, and along an edge the
neighbours fire at about the same time at any speed. Measured on the simulator's
realistic noise (1 Hz, ``benchmarks/bench_denoise.py``, events of 0-55 ms):
96.5 % of the noise of a static scene removed (99.2 % at 1 ms, 92.8 % at
10 ms); 97.8-99.7 % of the scene's events kept at 1 to 2.5 px per dt, but
81-84 % at 0.3 px per dt (91 % at 10 ms, 60 % at 2 ms); where the scene
fires everywhere, noise next to it is supported and stays (brick: 66 %
removed, an 8 px grating: 2 %)."""


def _check_events(events: Any, shape: tuple[int, int]) -> tuple[EventArrays, tuple[int, int]]:
    ev = as_event_arrays(events)
    h, w = as_shape(shape)
    outside = (ev.x < 0) | (ev.x >= w) | (ev.y < 0) | (ev.y >= h)
    if outside.any():
        i = int(np.argmax(outside))
        raise ValueError(f"event {i} at (x={ev.x[i]}, y={ev.y[i]}) lies outside the {w} x {h} image "
                         f"(expected 0 <= x < {w}, 0 <= y < {h})")
    if not np.all(np.isfinite(ev.t)):
        i = int(np.argmax(~np.isfinite(ev.t)))
        raise ValueError(f"event {i} has time {float(ev.t[i])!r}; expected finite times in seconds")
    return ev, (h, w)


def background_activity_mask(events: Any, shape: tuple[int, int], *, radius_px: int = DEFAULT_BAF_RADIUS_PX,
                             window_s: float = DEFAULT_BAF_WINDOW_S) -> np.ndarray:
    """Which events the background-activity filter keeps (see the module notes for the rule).

    Parameters
    ----------
    events : object with ``x, y, t, p``, structured array or tuple
        Events in any order (see :func:`estimator.representation.as_event_arrays`), all
        inside the image; times in seconds.
    shape : (H, W)
        Sensor size in pixels.
    radius_px : int
        Chebyshev radius of the neighbourhood in pixels, ``>= 1`` (the pixel itself never counts).
    window_s : float
        Support window in seconds, ``> 0``: a neighbour's event in ``(t - window_s, t]`` keeps
        an event at ``t``.

    Returns
    -------
    (N,) bool
        True for the kept events, in the order given; index any event container with it.

    Raises
    ------
    ValueError
        An event outside the image or with a time that is not finite, ``radius_px < 1``,
        ``window_s`` not finite and ``> 0``; the message names the value.
    TypeError
        ``radius_px`` not an integer.

    Examples
    --------
    >>> keep = background_activity_mask(events, (260, 346))  # doctest: +SKIP
    >>> denoised = events.x[keep], events.y[keep], events.t[keep], events.p[keep]  # doctest: +SKIP
    """
    if isinstance(radius_px, bool) or not isinstance(radius_px, (int, np.integer)):
        raise TypeError(f"radius_px must be an integer number of pixels, got {radius_px!r}")
    if radius_px < 1:
        raise ValueError(f"radius_px must be >= 1 px (the event's own pixel never supports it), got {radius_px}")
    if isinstance(window_s, bool) or not (isinstance(window_s, (int, float, np.integer, np.floating))
                                          and np.isfinite(window_s) and window_s > 0):
        raise ValueError(f"window_s must be a finite number of seconds > 0, got {window_s!r}")
    ev, (h, w) = _check_events(events, shape)
    order = np.argsort(ev.t, kind="stable") if np.any(np.diff(ev.t) < 0) else np.arange(ev.t.shape[0])
    keep = np.empty(ev.t.shape[0], np.bool_)
    _support_kernel(ev.x, ev.y, ev.t, order, h, w, int(radius_px), float(window_s), keep)
    return keep


def background_activity_filter(events: Any, shape: tuple[int, int], *, radius_px: int = DEFAULT_BAF_RADIUS_PX,
                               window_s: float = DEFAULT_BAF_WINDOW_S) -> EventArrays:
    """The events the background-activity filter keeps, as :class:`~estimator.representation.EventArrays`.

    Parameters are those of :func:`background_activity_mask`; the kept events
    stay in the order given. To keep your own container type (a recording's
    event class, a structured array), index it with
    :func:`background_activity_mask` instead.

    Returns
    -------
    EventArrays
        ``x``, ``y`` int64 px, ``t`` float64 s, ``p`` int8 +1/-1 of the kept events.
    """
    ev = as_event_arrays(events)
    keep = background_activity_mask(ev, shape, radius_px=radius_px, window_s=window_s)
    return EventArrays(*(column[keep] for column in ev))


@numba.njit(cache=True, nogil=True)
def _support_kernel(x, y, t, order, height, width, radius, window_s, keep):
    """One causal pass over the events in ``order``: ``keep[i]`` is whether event ``i`` had support."""
    latest = np.full((height, width), -np.inf)
    for k in range(order.shape[0]):
        i = order[k]
        xi, yi, ti = x[i], y[i], t[i]
        supported = False
        for yy in range(max(yi - radius, 0), min(yi + radius + 1, height)):
            for xx in range(max(xi - radius, 0), min(xi + radius + 1, width)):
                if (yy != yi or xx != xi) and ti - latest[yy, xx] < window_s:
                    supported = True
                    break
            if supported:
                break
        keep[i] = supported
        latest[yi, xi] = ti
