"""Event representations: time surfaces.

A time surface of polarity ``p`` at reference time ``t_ref`` holds, at each
pixel, the latest timestamp of a ``p`` event in ``(t_ref - tau, t_ref]``,
relative to ``t_ref`` (so values lie in ``(-tau, 0]``). Pixels without such an
event are undefined: NaN in :attr:`TimeSurfaces.values`, False in
:attr:`TimeSurfaces.defined`, never zero.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numba
import numpy as np

__all__ = ["POLARITIES", "EventArrays", "TimeSurfaces", "as_event_arrays", "time_surfaces"]

POLARITIES = (1, -1)
"""Polarity of each channel of a :class:`TimeSurfaces`: channel 0 is +1, channel 1 is -1."""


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


def _check_shape(shape: tuple[int, int]) -> tuple[int, int]:
    if len(shape) != 2 or int(shape[0]) <= 0 or int(shape[1]) <= 0:
        raise ValueError(f"shape must be (height, width) with positive sizes, got {shape!r}")
    return int(shape[0]), int(shape[1])


def time_surfaces(events: Any, shape: tuple[int, int], t_ref: float, tau: float) -> TimeSurfaces:
    """Latest-timestamp surfaces of both polarities.

    Parameters
    ----------
    events : object with ``x, y, t, p`` or tuple
        Events in any order; see :func:`as_event_arrays`.
    shape : (H, W)
        Sensor size; events outside it are ignored.
    t_ref : float
        Reference time in seconds.
    tau : float
        Window in seconds, ``> 0``: events with ``t_ref - tau < t <= t_ref`` count.

    Returns
    -------
    TimeSurfaces
        ``values[c, y, x]`` is the latest such event time minus ``t_ref``.
    """
    if not (np.isfinite(tau) and tau > 0):
        raise ValueError(f"tau must be a positive number of seconds, got {tau!r}")
    if not np.isfinite(t_ref):
        raise ValueError(f"t_ref must be a finite time in seconds, got {t_ref!r}")
    h, w = _check_shape(shape)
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
