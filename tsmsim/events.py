"""The event container.

An event is ``(x, y, t, p)``: pixel column, pixel row, time in float64
seconds and polarity +1 (brighter) or -1 (darker). :class:`Events` holds
them as four parallel arrays sorted by time, with the sensor size, and
slices them by time, polarity and region without copying where it can.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Events"]

COORD_DTYPE = np.uint16
POLARITY_DTYPE = np.int8


@dataclass(frozen=True, eq=False)
class Events:
    """Events of one sensor, sorted by time.

    Parameters
    ----------
    x, y : (N,) uint16
        Pixel column and row, ``0 <= x < width``, ``0 <= y < height``.
    t : (N,) float64
        Timestamps in seconds, non-decreasing.
    p : (N,) int8
        Polarity, +1 or -1.
    width, height : int
        Sensor size in pixels.
    """

    x: np.ndarray
    y: np.ndarray
    t: np.ndarray
    p: np.ndarray
    width: int
    height: int

    def __post_init__(self) -> None:
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise ValueError(
                f"sensor size must be positive, got width={self.width}, height={self.height}"
            )
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        object.__setattr__(self, "x", np.ascontiguousarray(self.x, dtype=COORD_DTYPE))
        object.__setattr__(self, "y", np.ascontiguousarray(self.y, dtype=COORD_DTYPE))
        object.__setattr__(self, "t", np.ascontiguousarray(self.t, dtype=np.float64))
        object.__setattr__(self, "p", np.ascontiguousarray(self.p, dtype=POLARITY_DTYPE))
        n = self.t.shape[0]
        for name in ("x", "y", "t", "p"):
            arr = getattr(self, name)
            if arr.ndim != 1 or arr.shape[0] != n:
                raise ValueError(
                    f"events.{name} must be a 1-D array of length {n} (the length of t), "
                    f"got shape {arr.shape}"
                )

    @classmethod
    def empty(cls, width: int, height: int) -> "Events":
        """No events, for a sensor of ``width`` x ``height`` pixels."""
        return cls(
            np.empty(0, COORD_DTYPE), np.empty(0, COORD_DTYPE),
            np.empty(0, np.float64), np.empty(0, POLARITY_DTYPE), width, height,
        )

    @classmethod
    def concatenate(cls, chunks: "list[Events]", width: int, height: int) -> "Events":
        """Join time-ordered chunks (each sorted, each after the previous)."""
        if not chunks:
            return cls.empty(width, height)
        return cls(
            np.concatenate([c.x for c in chunks]),
            np.concatenate([c.y for c in chunks]),
            np.concatenate([c.t for c in chunks]),
            np.concatenate([c.p for c in chunks]),
            width, height,
        )

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def shape(self) -> tuple[int, int]:
        """Sensor shape ``(height, width)``, the shape of an image of it."""
        return (self.height, self.width)

    def validate(self) -> None:
        """Raise ``ValueError`` unless the events are in range and time-sorted."""
        if len(self) == 0:
            return
        if int(self.x.max()) >= self.width or int(self.y.max()) >= self.height:
            raise ValueError(
                f"event coordinates out of the {self.width}x{self.height} sensor: "
                f"max x={int(self.x.max())}, max y={int(self.y.max())}"
            )
        bad = np.flatnonzero((self.p != 1) & (self.p != -1))
        if bad.size:
            raise ValueError(f"polarity must be +1 or -1, got {int(self.p[bad[0]])} at index {bad[0]}")
        if not np.all(np.isfinite(self.t)):
            raise ValueError("event timestamps must be finite")
        if np.any(np.diff(self.t) < 0):
            raise ValueError("event timestamps must be non-decreasing")

    def _take(self, sl) -> "Events":
        return Events(self.x[sl], self.y[sl], self.t[sl], self.p[sl], self.width, self.height)

    def between(self, t_start: float, t_end: float) -> "Events":
        """Events with ``t_start <= t < t_end`` (a view, found by binary search)."""
        if not t_end >= t_start:
            raise ValueError(f"empty or reversed window: t_start={t_start}, t_end={t_end}")
        i0, i1 = np.searchsorted(self.t, [t_start, t_end], side="left")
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
