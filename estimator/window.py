"""The estimation window: reference time ``t0``, time-surface window ``tau``, shift ``dt``.

Every time interval of the estimator is half-open on the left, ``(a, b]``:
an event at ``t`` belongs to it when ``a < t <= b``. For a :class:`Window`

* the surface ``S`` at ``t0`` holds the events of ``(t0 - tau, t0]``;
* the shifted surface ``S'`` at ``t0 + dt`` holds those of ``(t0 + dt - tau, t0 + dt]``;
* the window's events, the union of both (and what the variance loss warps
  to ``t0``), are those of ``(t0 - tau, t0 + dt]``, from :attr:`Window.start`
  to :attr:`Window.end`.

Flow estimated in a window is in pixels per ``dt`` (see :mod:`estimator.units`).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Any

import numpy as np

from estimator.defaults import DEFAULT_DT, DEFAULT_TAU
from estimator.representation import EventArrays, as_event_arrays

__all__ = ["Window"]


def _seconds(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"Window {name} must be a real number of seconds, got {type(value).__name__} {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"Window {name} must be a finite number of seconds, got {value!r}")
    return value


@dataclass(frozen=True)
class Window:
    """The times of one flow estimate, validated once on construction.

    Parameters
    ----------
    t0 : float
        Reference time in seconds, finite.
    tau : float
        Time-surface window in seconds, ``> 0`` (default
        :data:`~estimator.defaults.DEFAULT_TAU`, the paper's 50 ms).
    dt : float
        Shift of the second surface in seconds, ``0 < dt < tau`` (default
        :data:`~estimator.defaults.DEFAULT_DT`, the paper's 5 ms); the
        unit of the flow.

    Raises
    ------
    TypeError
        If a time is not a real number.
    ValueError
        If a time is not finite, ``tau <= 0``, ``dt <= 0`` or ``dt >= tau``;
        the message names the value and what was expected.

    Examples
    --------
    >>> w = Window(0.1)
    >>> w.tau, w.dt
    (0.05, 0.005)
    >>> w.contains([0.05, 0.1, 0.105])  # start < t <= end, start = 0.05, end = 0.105
    array([False,  True,  True])
    """

    t0: float
    tau: float = DEFAULT_TAU
    dt: float = DEFAULT_DT

    def __post_init__(self) -> None:
        t0 = _seconds("t0", self.t0)
        tau = _seconds("tau", self.tau)
        dt = _seconds("dt", self.dt)
        if tau <= 0:
            raise ValueError(f"Window tau must be > 0 seconds, got tau={tau!r}")
        if dt <= 0:
            raise ValueError(f"Window dt must be > 0 seconds, got dt={dt!r}")
        if dt >= tau:
            raise ValueError(f"Window dt must be shorter than tau, got dt={dt!r} >= tau={tau!r}")
        object.__setattr__(self, "t0", t0)
        object.__setattr__(self, "tau", tau)
        object.__setattr__(self, "dt", dt)

    @property
    def start(self) -> float:
        """``t0 - tau`` in seconds: the window's events are later than this."""
        return self.t0 - self.tau

    @property
    def end(self) -> float:
        """``t0 + dt`` in seconds: the window's events are at most this late; the shifted surface's reference."""
        return self.t0 + self.dt

    def contains(self, t: Any) -> np.ndarray:
        """Which times lie in the window, ``start < t <= end``, in any order.

        Parameters
        ----------
        t : array_like of float
            Times in seconds.

        Returns
        -------
        bool array, shape of ``t``
        """
        t = np.asarray(t, dtype=np.float64)
        return (t > self.start) & (t <= self.end)

    def sorted_range(self, t: Any) -> slice:
        """Index range of the window's times in ascending times ``t``, by binary search.

        Parameters
        ----------
        t : (N,) array_like of float
            Times in seconds, sorted ascending (not checked: use
            :meth:`contains` or :meth:`select` for times in any order).

        Returns
        -------
        slice
            ``t[slice]`` are the times with ``start < t <= end``.
        """
        i0, i1 = np.searchsorted(np.asarray(t, dtype=np.float64), [self.start, self.end], side="right")
        return slice(int(i0), int(i1))

    def select(self, events: Any) -> EventArrays:
        """The events of the window, ``start < t <= end``, in their input order.

        Parameters
        ----------
        events : object with ``x, y, t, p`` or tuple
            Events in any order; see :func:`estimator.representation.as_event_arrays`.

        Returns
        -------
        EventArrays
            The events in the window (all pixels, inside the image or not).
        """
        ev = as_event_arrays(events)
        keep = self.contains(ev.t)
        return EventArrays(*(np.ascontiguousarray(a[keep]) for a in ev))


def require_window(window: Any) -> Window:
    """``window`` itself if it is a :class:`Window`; TypeError naming what was given otherwise."""
    if not isinstance(window, Window):
        raise TypeError(
            f"window must be an estimator.Window(t0, tau, dt), got {type(window).__name__} {window!r}"
        )
    return window
