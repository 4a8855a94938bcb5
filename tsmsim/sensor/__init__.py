"""tsmsim.sensor: the ESIM-like pixel model and the adaptive choice of render times.

:class:`PixelModel` turns intensity samples into events (thresholds with
optional mismatch, refractory period, leak, shot noise;
:meth:`SensorConfig.realistic` is a preset with all four on);
:func:`next_sample_time` chooses render times so that the linear-in-time
model of the log intensity between samples holds.
"""

from tsmsim.sensor.pixel_model import (
    DEFAULT_CONTRAST_THRESHOLD,
    DEFAULT_LOG_EPS,
    MINIMUM_THRESHOLD,
    PixelModel,
    SensorConfig,
    log_intensity,
)
from tsmsim.sensor.sampling import (
    DEFAULT_MAX_DISPLACEMENT,
    SamplingConfig,
    longest_step,
    max_log_rate,
    next_sample_time,
    next_sample_time_checked,
)

__all__ = [
    "DEFAULT_CONTRAST_THRESHOLD",
    "DEFAULT_LOG_EPS",
    "DEFAULT_MAX_DISPLACEMENT",
    "MINIMUM_THRESHOLD",
    "PixelModel",
    "SamplingConfig",
    "SensorConfig",
    "log_intensity",
    "longest_step",
    "max_log_rate",
    "next_sample_time",
    "next_sample_time_checked",
]
