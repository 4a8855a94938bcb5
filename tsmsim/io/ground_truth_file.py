"""The ground truth of an event file, read lazily: one map at a time, with bounded memory.

:func:`tsmsim.io.read_ground_truth` loads every map at once, which for a
60 s recording of 640 x 480 at 100 Hz is 9.4 GB. :func:`open_ground_truth`
reads only the times and intervals, and any map on demand; its
:meth:`GroundTruthFile.summary` goes through the maps a block at a time
(at most :data:`BLOCK_BYTES` of maps in memory).

Examples
--------
>>> with open_ground_truth("run.h5") as gt:  # doctest: +SKIP
...     velocity, mask = gt.velocity(gt.nearest_velocity_index(0.05))
...     print(gt.summary())
"""

from __future__ import annotations

import math
import operator
import os
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from tsmsim.io._formats import format_of

__all__ = ["BLOCK_BYTES", "INTERVAL_TOLERANCE", "GroundTruthFile", "GroundTruthSummary", "open_ground_truth"]

BLOCK_BYTES = 1 << 22
"""Bytes of maps (4 MiB) :meth:`GroundTruthFile.summary` holds at a time."""

INTERVAL_TOLERANCE = 1e-9
"""Default tolerance in seconds of :meth:`GroundTruthFile.find_interval` on each end of an interval."""


@dataclass(frozen=True)
class GroundTruthSummary:
    """What :meth:`GroundTruthFile.summary` finds in a file's ground truth.

    Attributes
    ----------
    n_velocity : int
        Velocity maps.
    n_displacement : int
        Displacement maps.
    speed_min, speed_max : float
        Smallest and largest speed in px/s over the valid pixels of all
        velocity maps; NaN when no pixel is valid (or a valid pixel holds NaN).
    valid_fraction : float
        Fraction of the pixels of all velocity maps that are valid, 0 to 1;
        NaN without velocity maps.
    """

    n_velocity: int
    n_displacement: int
    speed_min: float
    speed_max: float
    valid_fraction: float


def _expect(path: Path, key: str, shape: tuple[int, ...], dtype: np.dtype, expected_shape: tuple,
            kinds: str, what: str) -> None:
    """Raise naming ``key`` unless ``shape`` and ``dtype`` fit; a str in ``expected_shape`` is any length."""
    fits = len(shape) == len(expected_shape) and all(
        isinstance(e, str) or s == e for s, e in zip(shape, expected_shape))
    if not fits or dtype.kind not in kinds:
        wanted = "(" + ", ".join(map(str, expected_shape)) + ("," if len(expected_shape) == 1 else "") + ")"
        raise ValueError(f"{path}: '{key}' must be {what} of shape {wanted}, got {dtype} of shape {shape}")


class GroundTruthFile:
    """The ground truth of an open event file; get one from :func:`open_ground_truth`.

    A context manager: the file stays open until :meth:`close` or the end
    of the ``with`` block.

    Attributes
    ----------
    path : pathlib.Path
        The event file.
    times : (N,) float64
        Times in seconds of the velocity maps.
    intervals : (M, 2) float64
        ``(t0, t1)`` in seconds of the displacement maps.
    shape : (int, int)
        ``(H, W)`` of every map.
    """

    def __init__(self, path: Path, frames: Any) -> None:
        self.path = path
        self._frames = frames
        layout = frames.layout
        n = layout["times"][0][0] if len(layout["times"][0]) == 1 else "N"
        m = layout["intervals"][0][0] if len(layout["intervals"][0]) == 2 else "M"
        velocity_shape = layout["velocity"][0]
        height, width = velocity_shape[1:3] if len(velocity_shape) == 4 else ("H", "W")
        checks = (
            ("times", (n,), "f", "float seconds"),
            ("intervals", (m, 2), "f", "float seconds"),
            ("velocity", (n, height, width, 2), "f", "float px/s"),
            ("velocity_mask", (n, height, width), "b", "bool"),
            ("displacement", (m, height, width, 2), "f", "float px"),
            ("displacement_mask", (m, height, width), "b", "bool"),
        )
        for name, expected, kinds, what in checks:
            shape, dtype = layout[name]
            _expect(path, frames.key(name), shape, dtype, expected, kinds, what)
        self.times = frames.read("times", 0, n).astype(np.float64)
        self.intervals = frames.read("intervals", 0, m).astype(np.float64)
        self.shape = (int(height), int(width))
        self._open = True

    def _require_open(self) -> None:
        if not self._open:
            raise ValueError(f"the ground truth of {self.path} is closed")

    def _index(self, k: Any, count: int, what: str) -> int:
        try:
            k = operator.index(k)
        except TypeError:
            raise TypeError(f"{what} index must be an integer, got {type(k).__name__} {k!r}") from None
        if not -count <= k < count:
            raise IndexError(f"{what} index {k} is out of range: {self.path} has {count} {what} maps")
        return k % count

    def _map(self, field: str, k: Any, count: int) -> tuple[np.ndarray, np.ndarray]:
        self._require_open()
        k = self._index(k, count, field)
        values = self._frames.read(field, k, k + 1)[0].astype(np.float32, copy=False)
        mask = self._frames.read(f"{field}_mask", k, k + 1)[0].astype(bool, copy=False)
        return values, mask

    def velocity(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Velocity map ``k`` (at ``times[k]``), read alone.

        Returns
        -------
        velocity : (H, W, 2) float32
            Optical flow in px/s, ``[..., 0]`` along x.
        mask : (H, W) bool
            True where the velocity is defined.

        Raises
        ------
        IndexError
            If ``k`` is not in ``-N .. N - 1``.
        """
        return self._map("velocity", k, self.times.shape[0])

    def displacement(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Displacement map ``k`` (over ``intervals[k]``), read alone.

        Returns
        -------
        displacement : (H, W, 2) float32
            Motion in px from ``intervals[k, 0]`` to ``intervals[k, 1]``.
        mask : (H, W) bool
            True where the displacement is valid.

        Raises
        ------
        IndexError
            If ``k`` is not in ``-M .. M - 1``.
        """
        return self._map("displacement", k, self.intervals.shape[0])

    def nearest_velocity_index(self, t: float) -> int:
        """Index of the velocity map whose time is nearest ``t`` (seconds); the first on a tie.

        Raises
        ------
        ValueError
            If ``t`` is not finite or the file has no velocity map.
        """
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f"t must be a finite time in seconds, got {t!r}")
        if self.times.size == 0:
            raise ValueError(f"{self.path} has no velocity maps")
        return int(np.argmin(np.abs(self.times - t)))

    def find_interval(self, t0: float, t1: float, tol: float = INTERVAL_TOLERANCE) -> int | None:
        """Index of the first displacement map over ``(t0, t1)``, each end within ``tol`` seconds; else None.

        Raises
        ------
        ValueError
            If ``tol`` is negative or not finite.
        """
        tol = float(tol)
        if not (math.isfinite(tol) and tol >= 0):
            raise ValueError(f"tol must be a finite number of seconds >= 0, got {tol!r}")
        match = np.flatnonzero(np.all(np.abs(self.intervals - [float(t0), float(t1)]) <= tol, axis=1))
        return int(match[0]) if match.size else None

    def summary(self) -> GroundTruthSummary:
        """Counts, the speed range and the valid fraction, going through the velocity maps a block at a time.

        At most :data:`BLOCK_BYTES` of maps are read at once (at least one
        map), whatever the length of the recording. Speeds are computed in
        float32, the precision of the maps (relative error below 1e-6).
        """
        self._require_open()
        n = self.times.shape[0]
        height, width = self.shape
        per_block = max(1, BLOCK_BYTES // max(1, height * width * 9))  # 2 float32 + 1 bool per pixel
        low, high, valid, found_nan = math.inf, -math.inf, 0, False
        blocks = zip(self._frames.blocks("velocity", per_block), self._frames.blocks("velocity_mask", per_block))
        for velocity, mask in blocks:
            squares = np.square(velocity, dtype=np.float32)
            speed_squared = (squares[..., 0] + squares[..., 1])[mask.astype(bool, copy=False)]
            if speed_squared.size:
                block_low, block_high = float(speed_squared.min()), float(speed_squared.max())
                found_nan |= math.isnan(block_low)
                low, high, valid = min(low, block_low), max(high, block_high), valid + speed_squared.size
        speeds = (math.nan, math.nan) if found_nan or not valid else (math.sqrt(low), math.sqrt(high))
        pixels = n * height * width
        return GroundTruthSummary(
            n_velocity=n, n_displacement=self.intervals.shape[0], speed_min=speeds[0], speed_max=speeds[1],
            valid_fraction=valid / pixels if pixels else math.nan,
        )

    def close(self) -> None:
        """Close the file (again: nothing)."""
        if self._open:
            self._open = False
            self._frames.close()

    def __enter__(self) -> "GroundTruthFile":
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 traceback: TracebackType | None) -> None:
        self.close()


def open_ground_truth(path: str | os.PathLike) -> GroundTruthFile | None:
    """Open the ground truth of an event file for reading map by map, or None if it holds none.

    Parameters
    ----------
    path : path-like
        A ``.h5``/``.hdf5`` or ``.npz`` file written by tsmsim; ``.txt`` files
        and real recordings hold no ground truth (None).

    Returns
    -------
    GroundTruthFile or None
        Open; close it (or use it in a ``with`` block).

    Raises
    ------
    ValueError
        Unknown suffix, an unreadable file, or a ground truth of the wrong
        layout (names the file and the key).
    """
    path = Path(path)
    frames = format_of(path).open_ground_truth_frames(path)
    if frames is None:
        return None
    try:
        return GroundTruthFile(path, frames)
    except BaseException:
        frames.close()
        raise
