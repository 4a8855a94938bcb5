"""The event container.

An event is ``(x, y, t, p)``: pixel column, pixel row, time in float64
seconds and polarity +1 (brighter) or -1 (darker). :class:`Events` holds
them as four parallel arrays sorted by time, with the sensor size, and
slices them by time, polarity and region without copying where it can.

Time windows follow one rule throughout tsmsim and the estimator: a window
``(a, b]`` holds the events with ``a < t <= b``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Events", "MAX_SENSOR_SIDE", "STRUCTURED_DTYPE"]

COORD_DTYPE = np.uint16
POLARITY_DTYPE = np.int8

MAX_SENSOR_SIDE = int(np.iinfo(COORD_DTYPE).max) + 1
"""Largest sensor width or height in pixels: coordinates are stored as uint16."""

STRUCTURED_DTYPE = np.dtype([("x", np.int16), ("y", np.int16), ("t", np.int64), ("p", bool)])
"""tonic's event dtype (``tonic.io.events_struct``): t in integer microseconds, p True for ON."""


def _check_size(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an integer number of pixels, got {value!r}")
    if not 1 <= int(value) <= MAX_SENSOR_SIDE:
        raise ValueError(f"{name} must be in 1..{MAX_SENSOR_SIDE} pixels, got {value!r}")
    return int(value)


def _coordinates(name: str, values, size: int) -> np.ndarray:
    """Pixel coordinates as uint16, refusing what a cast would silently change (-1, 1.7, 70000)."""
    arr = np.asarray(values)
    if arr.dtype == COORD_DTYPE:
        coords = arr
    else:
        if arr.size and not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
            raise TypeError(f"events.{name} must hold integer pixel coordinates, got dtype {arr.dtype}")
        if arr.size and np.issubdtype(arr.dtype, np.floating):
            fractional = ~np.isfinite(arr) | (arr != np.round(arr))
            if fractional.any():
                raise ValueError(f"events.{name} must hold whole pixel coordinates, got "
                                 f"{arr[fractional][0].item()!r} at index {np.flatnonzero(fractional)[0]}")
        outside = (arr < 0) | (arr >= size)
        if arr.size and outside.any():
            raise ValueError(f"events.{name} must lie in 0..{size - 1} (the sensor), got "
                             f"{arr[outside][0].item()!r} at index {np.flatnonzero(outside)[0]}")
        coords = arr.astype(COORD_DTYPE)
    if coords.size and int(coords.max()) >= size:
        bad = int(np.argmax(coords >= size))
        raise ValueError(f"events.{name} must lie in 0..{size - 1} (the sensor), got {int(coords[bad])} "
                         f"at index {bad}")
    return np.ascontiguousarray(coords)


def _seconds(values) -> np.ndarray:
    arr = np.asarray(values)
    if arr.size and not np.issubdtype(arr.dtype, np.floating):
        raise TypeError(
            f"events.t must be float seconds, got dtype {arr.dtype}; integer timestamps are ambiguous "
            "(microseconds? nanoseconds?): use Events.from_microseconds for integer microseconds"
        )
    t = np.ascontiguousarray(arr, dtype=np.float64)
    if t.size:
        finite = np.isfinite(t)
        if not finite.all():
            raise ValueError(f"events.t must be finite seconds, got {t[~finite][0].item()!r} at index "
                             f"{np.flatnonzero(~finite)[0]}")
        backwards = np.flatnonzero(t[1:] < t[:-1])
        if backwards.size:
            k = int(backwards[0])
            raise ValueError(f"events.t must be non-decreasing, got t[{k}]={t[k].item()!r} s then "
                             f"t[{k + 1}]={t[k + 1].item()!r} s")
    return t


def _polarity(values) -> np.ndarray:
    arr = np.asarray(values)
    bad = (arr != 1) & (arr != -1)
    if arr.size and bad.any():
        raise ValueError(f"events.p must be +1 or -1, got {arr[bad][0].item()!r} at index {np.flatnonzero(bad)[0]}")
    return np.ascontiguousarray(arr, dtype=POLARITY_DTYPE)


@dataclass(frozen=True, eq=False, init=False)
class Events:
    """Events of one sensor, sorted by time, validated on construction.

    Parameters
    ----------
    x, y : (N,) array_like of int
        Pixel column and row, ``0 <= x < width``, ``0 <= y < height``. Stored
        as uint16; values a cast would change (negative, fractional, too
        large) are refused.
    t : (N,) array_like of float
        Timestamps in seconds, finite and non-decreasing. Integer arrays are
        refused (their unit is ambiguous): see :meth:`from_microseconds`.
    p : (N,) array_like
        Polarity, +1 or -1.
    width, height : int, keyword-only
        Sensor size in pixels, 1 to :data:`MAX_SENSOR_SIDE`.

    Raises
    ------
    ValueError, TypeError
        Naming the array, the first bad value and its index.
    """

    x: np.ndarray
    y: np.ndarray
    t: np.ndarray
    p: np.ndarray
    width: int
    height: int

    def __init__(self, x, y, t, p, *, width: int, height: int) -> None:
        width, height = _check_size("width", width), _check_size("height", height)
        t = _seconds(t)
        columns = {"x": _coordinates("x", x, width), "y": _coordinates("y", y, height), "t": t, "p": _polarity(p)}
        for name, arr in columns.items():
            if arr.ndim != 1 or arr.shape[0] != t.shape[0]:
                raise ValueError(f"events.{name} must be a 1-D array of length {t.shape[0]} (the length of t), "
                                 f"got shape {arr.shape}")
        self._set(columns["x"], columns["y"], t, columns["p"], width, height)

    def _set(self, x, y, t, p, width, height) -> None:
        for name, value in zip(("x", "y", "t", "p", "width", "height"), (x, y, t, p, width, height)):
            object.__setattr__(self, name, value)

    @classmethod
    def _trusted(cls, x, y, t, p, width: int, height: int) -> "Events":
        """Wrap arrays already known valid (slices of valid events), skipping the checks."""
        events = cls.__new__(cls)
        events._set(x, y, t, p, width, height)
        return events

    @classmethod
    def from_microseconds(cls, x, y, t_us, p, *, width: int, height: int) -> "Events":
        """Events whose timestamps are integer microseconds; ``t`` becomes ``t_us / 1e6`` s.

        Exact for every integer below 2**53 us (285 years).
        """
        t_us = np.asarray(t_us)
        if t_us.size and not np.issubdtype(t_us.dtype, np.integer):
            raise TypeError(f"t_us must be integer microseconds, got dtype {t_us.dtype}")
        return cls(x, y, t_us.astype(np.float64) / 1e6, p, width=width, height=height)

    @classmethod
    def from_structured(cls, array: np.ndarray, *, width: int, height: int) -> "Events":
        """Events from a structured array with fields x, y, t, p, in tonic's convention.

        Parameters
        ----------
        array : (N,) structured ndarray
            Fields ``x``, ``y`` (integer pixels), ``t`` (integer
            microseconds) and ``p`` (bool, or integers 0 = OFF, 1 = ON), as
            ``tonic.io.events_struct`` holds them; other fields are ignored.
            Times must be sorted.
        width, height : int, keyword-only
            Sensor size in pixels (tonic's ``sensor_size`` is ``(width, height, 2)``).

        Returns
        -------
        Events
            ``t = t_us / 1e6`` s (exact below 2**53 us), ``p = 2 * p - 1`` (0/1 -> -1/+1).

        Raises
        ------
        ValueError, TypeError
            A missing field, a polarity other than 0/1, non-integer times, or
            what :class:`Events` refuses (unsorted times, coordinates off the sensor).
        """
        names = array.dtype.names or ()
        missing = [name for name in ("x", "y", "t", "p") if name not in names]
        if missing:
            raise ValueError(f"a structured event array needs fields x, y, t, p; missing {', '.join(missing)} "
                             f"(got fields {names})")
        p = np.asarray(array["p"])
        bad = (p != 0) & (p != 1)
        if p.size and bad.any():
            raise ValueError(f"field p must be 0 (OFF) or 1 (ON) as in tonic, got {p[bad][0].item()!r} at index "
                             f"{np.flatnonzero(bad)[0]}")
        return cls.from_microseconds(array["x"], array["y"], array["t"], np.where(p.astype(bool), 1, -1),
                                     width=width, height=height)

    def to_structured(self) -> np.ndarray:
        """The events as tonic's structured array: ``x``, ``y`` int16, ``t`` int64 us, ``p`` bool.

        The dtype is ``tonic.io.events_struct``. ``t`` is rounded to the
        nearest microsecond (``round(t * 1e6)``, at most 0.5 us off), ``p``
        is True for ON (+1) and False for OFF (-1), so that
        :meth:`from_structured` gives back the events exactly when their times
        are whole microseconds.

        Returns
        -------
        (N,) structured ndarray

        Raises
        ------
        ValueError
            A coordinate above 32767 (int16 holds no more).
        """
        limit = int(np.iinfo(np.int16).max)
        for name in ("x", "y"):
            coords = getattr(self, name)
            if coords.size and int(coords.max()) > limit:
                k = int(np.argmax(coords > limit))
                raise ValueError(f"events.{name}[{k}] = {int(coords[k])} does not fit tonic's int16 "
                                 f"coordinates (at most {limit})")
        array = np.empty(len(self), dtype=STRUCTURED_DTYPE)
        array["x"], array["y"], array["p"] = self.x, self.y, self.p > 0
        array["t"] = np.rint(self.t * 1e6)
        return array

    @classmethod
    def empty(cls, *, width: int, height: int) -> "Events":
        """No events, for a sensor of ``width`` x ``height`` pixels."""
        return cls(np.empty(0, COORD_DTYPE), np.empty(0, COORD_DTYPE), np.empty(0, np.float64),
                   np.empty(0, POLARITY_DTYPE), width=width, height=height)

    @classmethod
    def concatenate(cls, chunks: "list[Events]", *, width: int, height: int) -> "Events":
        """Join time-ordered chunks of one sensor (each sorted, each after the previous)."""
        for k, chunk in enumerate(chunks):
            if chunk.shape != (height, width):
                raise ValueError(f"chunk {k} is for a {chunk.width}x{chunk.height} sensor, "
                                 f"expected {width}x{height}")
        chunks = [c for c in chunks if len(c)]
        for k in range(1, len(chunks)):
            if chunks[k].t[0] < chunks[k - 1].t[-1]:
                raise ValueError(f"chunks must come in time order: a chunk starts at {chunks[k].t[0]!r} s, "
                                 f"before the previous one ends at {chunks[k - 1].t[-1]!r} s")
        if not chunks:
            return cls.empty(width=width, height=height)
        return cls._trusted(*(np.concatenate([getattr(c, f) for c in chunks]) for f in ("x", "y", "t", "p")),
                            width, height)

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def shape(self) -> tuple[int, int]:
        """Sensor shape ``(height, width)``, the shape of an image of it."""
        return (self.height, self.width)

    @property
    def time_span(self) -> tuple[float, float] | None:
        """``(first, last)`` event time in seconds, None without events."""
        return (float(self.t[0]), float(self.t[-1])) if len(self) else None

    def validate(self) -> None:
        """Check again (the arrays are mutable): raise ``ValueError`` unless in range and time-sorted."""
        Events(self.x, self.y, self.t, self.p, width=self.width, height=self.height)

    def _take(self, sl) -> "Events":
        return Events._trusted(self.x[sl], self.y[sl], self.t[sl], self.p[sl], self.width, self.height)

    def between(self, t_start: float, t_end: float) -> "Events":
        """Events of the window ``(t_start, t_end]``: ``t_start < t <= t_end`` (a view, by binary search)."""
        if not t_end >= t_start:
            raise ValueError(f"empty or reversed window: t_start={t_start}, t_end={t_end}")
        i0, i1 = np.searchsorted(self.t, [t_start, t_end], side="right")
        return self._take(slice(int(i0), int(i1)))

    def latest_times(self, t_start: float, t_end: float) -> np.ndarray:
        """(H, W) float64: each pixel's latest event time in ``(t_start, t_end]``, NaN if none."""
        i0, i1 = np.searchsorted(self.t, [t_start, t_end], side="right")
        latest = np.full(self.height * self.width, -np.inf)
        flat = self.y[i0:i1].astype(np.int64) * self.width + self.x[i0:i1]
        np.maximum.at(latest, flat, self.t[i0:i1])
        latest[latest == -np.inf] = np.nan
        return latest.reshape(self.shape)

    def with_polarity(self, polarity: int) -> "Events":
        """Events of one polarity, +1 or -1."""
        if polarity not in (1, -1):
            raise ValueError(f"polarity must be +1 or -1, got {polarity!r}")
        return self._take(self.p == polarity)

    def in_region(self, x0: int, y0: int, x1: int, y1: int) -> "Events":
        """Events with ``x0 <= x < x1`` and ``y0 <= y < y1``; coordinates are kept."""
        keep = (self.x >= x0) & (self.x < x1) & (self.y >= y0) & (self.y < y1)
        return self._take(keep)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Events):
            return NotImplemented
        return (
            self.shape == other.shape
            and all(np.array_equal(getattr(self, f), getattr(other, f)) for f in ("x", "y", "t", "p"))
        )

    def __repr__(self) -> str:
        span = f"{self.t[0]:.6f}..{self.t[-1]:.6f} s" if len(self) else "empty"
        return f"Events(n={len(self)}, sensor={self.width}x{self.height}, {span})"
