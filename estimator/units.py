"""Flow units: the estimator works in pixels per ``dt``; convert to px/s or to a displacement.

A flow ``u`` in px per ``dt`` is the displacement over the shift ``dt`` (in
seconds) between the two time surfaces. Under the constant-velocity
assumption of the method, the velocity is ``u / dt`` px/s and the
displacement over an interval of ``T`` seconds is ``u * T / dt`` px.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["from_velocity", "to_displacement", "to_velocity"]


def _positive_seconds(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive number of seconds, got {value!r}")
    return value


def to_velocity(flow_px_per_dt: Any, dt: float) -> np.ndarray:
    """Flow in px per ``dt`` -> velocity in px/s.

    Parameters
    ----------
    flow_px_per_dt : array_like, (..., 2)
        Flow in pixels per ``dt``.
    dt : float
        The shift in seconds, ``> 0``.

    Returns
    -------
    float64 array, same shape
        Velocity in px/s.
    """
    return np.asarray(flow_px_per_dt, dtype=np.float64) / _positive_seconds("dt", dt)


def from_velocity(velocity_px_per_s: Any, dt: float) -> np.ndarray:
    """Velocity in px/s -> flow in px per ``dt`` (``dt`` in seconds, ``> 0``)."""
    return np.asarray(velocity_px_per_s, dtype=np.float64) * _positive_seconds("dt", dt)


def to_displacement(flow_px_per_dt: Any, *, dt: float, interval: float) -> np.ndarray:
    """Flow in px per ``dt`` -> displacement in px over ``interval`` seconds.

    Parameters
    ----------
    flow_px_per_dt : array_like, (..., 2)
        Flow in pixels per ``dt``.
    dt : float
        The shift in seconds, ``> 0`` (keyword only, like ``interval``).
    interval : float
        Duration in seconds, finite; negative gives the displacement back in time.

    Returns
    -------
    float64 array, same shape
        Displacement in pixels, assuming the velocity constant over ``interval``.
    """
    interval = float(interval)
    if not math.isfinite(interval):
        raise ValueError(f"interval must be a finite number of seconds, got {interval!r}")
    return np.asarray(flow_px_per_dt, dtype=np.float64) * (interval / _positive_seconds("dt", dt))
