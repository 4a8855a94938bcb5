"""Adaptive choice of render times for the pixel model.

The pixel model takes the log intensity as linear between two samples, so
samples must be close enough that this holds: no pixel should move more than
``lambda`` pixels (``max_displacement``) between two render times, and,
optionally, no pixel's log intensity should change by more than
``max_log_change``. These two rules, which come from the scene's motion
and brightness, set the render rate: a slow scene gets few renders, a fast
one many. ``max_rate`` caps the rate; ``min_rate`` (off by default) can
force a floor.

:func:`next_sample_time` uses the speed at the start of the step. The bound
``speed * step <= lambda`` on the displacement then holds only if the speed
does not increase during the step. :func:`next_sample_time_checked` also
asks for a bound on the speed over the whole step (a renderer's
``speed_bound(t0, t1)``; by default the speed at the step's end) and halves
the step until ``bound * step <= lambda``. With the planar renderer's bound
(the speed at both ends and the middle) this holds whenever the speed over
the step peaks at one of those three times: speed monotone over the step
(constant acceleration) or with a single peak in its middle.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = [
    "BOUND_TOLERANCE", "DEFAULT_MAX_DISPLACEMENT", "SamplingConfig", "longest_step", "max_log_rate",
    "next_sample_time", "next_sample_time_checked",
]

DEFAULT_MAX_DISPLACEMENT = 0.25
"""Default ``lambda``: at most a quarter pixel of motion between render times. Against a fixed
20 kHz reference, per-pixel event counts correlate at >= 0.995 on every textured catalogue scene
over 0.1 s (0.9905 at 0.5 px); see benchmarks/bench_sampling_fidelity.py and docs/scale.md for
the scenes where it falls short."""

BOUND_TOLERANCE = 1e-9
"""Relative slack of the end-of-step check: a step chosen as ``lambda / speed`` at constant speed
recomputes to ``lambda`` within a few rounding units, which must not count as an overshoot."""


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
    min_rate : float or None
        Hz, ``> 0``: at least this many samples per second. None (the
        default): no floor, the motion and brightness rules decide alone (a
        static scene is rendered at its two ends only).
    max_rate : float
        Hz, ``>= min_rate``: at most this many samples per second; it wins
        over the other rules.
    """

    max_displacement: float = DEFAULT_MAX_DISPLACEMENT
    max_log_change: float | None = None
    min_rate: float | None = None
    max_rate: float = 1e6

    def __post_init__(self) -> None:
        for name in ("max_displacement", "max_log_change", "min_rate", "max_rate"):
            value = getattr(self, name)
            if value is None and name in ("max_log_change", "min_rate"):
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise TypeError(f"SamplingConfig.{name} must be a real number, got {value!r}")
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"SamplingConfig.{name} must be a finite number > 0, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.min_rate is not None and self.max_rate < self.min_rate:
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
        ``1 / max_rate``. Rules whose rate is 0 (or that are off) impose nothing.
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
    speed_bound: Callable[[float, float], float] | None = None,
) -> float:
    """Like :func:`next_sample_time`, also checking the speed over the step.

    Starts from ``next_sample_time(t, t_end, max_speed_at(t), max_log_rate,
    config)`` and halves the step while ``bound * step > lambda * (1 +
    BOUND_TOLERANCE)``, but not below ``1 / max_rate``; ``bound`` is
    ``speed_bound(t, t_next)``, or ``max_speed_at(t_next)`` without it. If
    ``bound`` is at least the largest speed over the step, no pixel moves
    more than ``lambda`` (unless the ``max_rate`` cap wins).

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
    speed_bound : callable, optional
        ``speed_bound(t0, t1)``: a bound in px/s on the image speed over
        ``[t0, t1]``, e.g. :meth:`tsmsim.render.Renderer.speed_bound`.

    Returns
    -------
    float
        The next render time, in ``(t, t_end]``.
    """
    t, t_end = _check_interval(t, t_end)
    rate = _check_rate(max_log_rate, "max_log_rate")
    # The bound is checked on the step as chosen, not on t_next - t: that difference is off by a
    # rounding unit of t, which at t = 32 s is a few 1e-9 of a microsecond step.
    step = _step(_check_rate(max_speed_at(t), "max_speed_at(t)"), rate, config)
    if t + step >= t_end:
        step = t_end - t
    min_step = 1.0 / config.max_rate
    allowed = config.max_displacement * (1.0 + BOUND_TOLERANCE)
    while True:
        t_next = t_end if step == t_end - t else t + step
        if speed_bound is None:
            bound = _check_rate(max_speed_at(t_next), f"max_speed_at({t_next!r})")
        else:
            bound = _check_rate(speed_bound(t, t_next), f"speed_bound({t!r}, {t_next!r})")
        if bound * step <= allowed or step / 2 < min_step:
            return t_next
        step = step / 2


def longest_step(max_speed_at: Callable[[float], float], t0: float, t1: float, config: SamplingConfig,
                 sample_period: float = 1e-3) -> float:
    """The longest gap between two renders the sampler can leave inside ``[t0, t1]``, seconds.

    The step taken at ``t`` is at most ``lambda / max_speed_at(t)`` (and
    ``1 / min_rate`` with a floor), so the longest is set by the slowest
    moment: ``lambda / min(max_speed_at)`` over ``t0, t0 + sample_period,
    ..., t1``, capped at ``t1 - t0`` (a scene that stands still somewhere may
    be rendered only at the window's ends). Ground truth that must look back
    to the render before an event (:func:`tsmsim.groundtruth.event_flow_truth`'s
    ``render_interval``) uses it.
    """
    t0, t1 = _check_interval(t0, t1)
    n = int(np.ceil((t1 - t0) / sample_period)) + 1
    slowest = min(_check_rate(max_speed_at(float(t)), "max_speed_at") for t in np.linspace(t0, t1, n))
    step = t1 - t0 if config.min_rate is None else min(t1 - t0, 1.0 / config.min_rate)
    if slowest > 0:
        step = min(step, config.max_displacement / slowest)
    return min(t1 - t0, max(step, 1.0 / config.max_rate))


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
    step = np.inf if config.min_rate is None else 1.0 / config.min_rate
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
