"""Adaptive choice of render times for the pixel model.

The pixel model takes the log intensity as linear between two samples, so
samples must be close enough that this holds: no pixel should move more than
``lambda`` pixels (``max_displacement``) between two render times, and,
optionally, no pixel's log intensity should change by more than
``max_log_change``. ``min_rate`` and ``max_rate`` bound the sampling rate
from both sides.

:func:`next_sample_time` uses the speed at the start of the step. The bound
``speed * step <= lambda`` on the displacement then holds only if the speed
does not increase during the step. :func:`next_sample_time_checked` also
looks at the speed at the end of the step and halves the step until both
ends satisfy the bound, which makes it hold whenever the largest speed over
the step is reached at one of its ends (speed monotone over the step, e.g.
constant acceleration).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["DEFAULT_MAX_DISPLACEMENT", "SamplingConfig", "max_log_rate", "next_sample_time", "next_sample_time_checked"]

DEFAULT_MAX_DISPLACEMENT = 0.5
"""Default ``lambda``: at most half a pixel of motion between render times."""


@dataclass(frozen=True)
class SamplingConfig:
    """Rules for choosing render times.

    Parameters
    ----------
    max_displacement : float
        ``lambda`` in px, ``> 0``: no pixel moves more than this between two
        render times (for the speed as evaluated, see the module notes).
    max_log_change : float or None
        Optional brightness rule, log units ``> 0``: the largest predicted
        ``|Delta log I|`` of a pixel between two render times.
    min_rate : float
        Hz, ``> 0``: at least this many samples per second.
    max_rate : float
        Hz, ``>= min_rate``: at most this many samples per second; it wins
        over the other rules.
    """

    max_displacement: float = DEFAULT_MAX_DISPLACEMENT
    max_log_change: float | None = None
    min_rate: float = 1000.0
    max_rate: float = 1e6

    def __post_init__(self) -> None:
        for name in ("max_displacement", "max_log_change", "min_rate", "max_rate"):
            value = getattr(self, name)
            if value is None and name == "max_log_change":
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise TypeError(f"SamplingConfig.{name} must be a real number, got {value!r}")
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"SamplingConfig.{name} must be a finite number > 0, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.max_rate < self.min_rate:
            raise ValueError(
                f"SamplingConfig.max_rate must be >= min_rate={self.min_rate!r}, got {self.max_rate!r}"
            )


def next_sample_time(
    t: float, t_end: float, max_speed: float, max_log_rate: float, config: SamplingConfig
) -> float:
    """The next render time after ``t``.

    Parameters
    ----------
    t : float
        Current render time in seconds.
    t_end : float
        End of the sequence in seconds, ``> t``; never stepped over.
    max_speed : float
        Largest image speed ``|velocity|`` over the frame at ``t``, px/s,
        ``>= 0`` (exact, from the motion model).
    max_log_rate : float
        Largest ``|dL/dt|`` estimate at ``t``, log units per second, ``>= 0``
        (0 when unknown; see :func:`max_log_rate`). Used only with
        ``config.max_log_change``.
    config : SamplingConfig
        The rules.

    Returns
    -------
    float
        ``min(t_end, t + step)`` with ``step = min(lambda / max_speed,
        max_log_change / max_log_rate, 1 / min_rate)``, raised to at least
        ``1 / max_rate``. Rules whose rate is 0 impose nothing.
    """
    t, t_end = _check_interval(t, t_end)
    step = _step(_check_rate(max_speed, "max_speed"), _check_rate(max_log_rate, "max_log_rate"), config)
    return min(t_end, t + step)


def next_sample_time_checked(
    t: float,
    t_end: float,
    max_speed_at: Callable[[float], float],
    config: SamplingConfig,
    max_log_rate: float = 0.0,
) -> float:
    """Like :func:`next_sample_time`, also checking the speed at the end of the step.

    Starts from ``next_sample_time(t, t_end, max_speed_at(t), max_log_rate,
    config)`` and halves the step while ``max_speed_at(t_next) * step >
    lambda``, but not below ``1 / max_rate``. If the largest speed over the
    step is reached at one of its ends, no pixel moves more than ``lambda``
    (unless the ``max_rate`` cap wins).

    Parameters
    ----------
    t, t_end : float
        As in :func:`next_sample_time`.
    max_speed_at : callable
        ``max_speed_at(time)`` returns the largest image speed over the frame
        at ``time``, px/s, ``>= 0``.
    config : SamplingConfig
        The rules.
    max_log_rate : float
        As in :func:`next_sample_time`.

    Returns
    -------
    float
        The next render time, in ``(t, t_end]``.
    """
    t, t_end = _check_interval(t, t_end)
    rate = _check_rate(max_log_rate, "max_log_rate")
    t_next = min(t_end, t + _step(_check_rate(max_speed_at(t), "max_speed_at(t)"), rate, config))
    min_step = 1.0 / config.max_rate
    while True:
        step = t_next - t
        speed_end = _check_rate(max_speed_at(t_next), f"max_speed_at({t_next!r})")
        if speed_end * step <= config.max_displacement or step / 2 < min_step:
            return t_next
        t_next = t + step / 2


def max_log_rate(log_prev: np.ndarray, log_now: np.ndarray, dt: float) -> float:
    """Largest ``|dL/dt|`` between two samples, log units per second.

    A backward estimate of the brightness rate for
    :func:`next_sample_time`'s ``max_log_change`` rule.

    Parameters
    ----------
    log_prev, log_now : (H, W) float arrays
        Log intensity at two render times.
    dt : float
        Time between them in seconds, ``> 0``.
    """
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a finite number of seconds > 0, got {dt!r}")
    log_prev, log_now = np.asarray(log_prev), np.asarray(log_now)
    if log_prev.shape != log_now.shape:
        raise ValueError(f"log_prev has shape {log_prev.shape} but log_now has shape {log_now.shape}")
    if log_prev.size == 0:
        return 0.0
    return float(np.max(np.abs(log_now - log_prev))) / dt


def _step(max_speed: float, max_log_rate: float, config: SamplingConfig) -> float:
    step = 1.0 / config.min_rate
    if max_speed > 0:
        step = min(step, config.max_displacement / max_speed)
    if config.max_log_change is not None and max_log_rate > 0:
        step = min(step, config.max_log_change / max_log_rate)
    return max(step, 1.0 / config.max_rate)


def _check_interval(t: float, t_end: float) -> tuple[float, float]:
    t, t_end = float(t), float(t_end)
    if not (np.isfinite(t) and np.isfinite(t_end)):
        raise ValueError(f"t and t_end must be finite seconds, got t={t!r}, t_end={t_end!r}")
    if not t_end > t:
        raise ValueError(f"t_end must be later than t, got t={t!r}, t_end={t_end!r}")
    return t, t_end


def _check_rate(value: float, name: str) -> float:
    value = float(value)
    if not (np.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return value
