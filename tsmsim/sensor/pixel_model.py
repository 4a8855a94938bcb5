"""The ESIM-like pixel model: log intensity samples in, events out.

Each pixel keeps the log intensity ``L = log(I + eps)`` of the last sample and
a reference level ``ref``. Between two samples ``L`` is taken as linear in
time. Each time ``L`` reaches ``ref + C+`` (rising) or ``ref - C-``
(falling) the pixel emits one event at the exact interpolated crossing time
and moves ``ref`` by that threshold, so a change of several thresholds within
one interval gives several events, each at its own time (Gehrig et al.,
"ESIM: an Open Event Camera Simulator", CoRL 2018). A log intensity exactly
at a level reaches it.

The reference is never accumulated: each pixel keeps the log intensity
``L0`` at reset and the integer counts ``n_on`` and ``n_off`` of the ON and
OFF crossings since, and every level is computed afresh as
``ref = L0 + ((n_on - n_off) * C+ + n_off * (C+ - C-))``, which is
``L0 + n_on * C+ - n_off * C-``. With ``C+ == C-`` this is
``L0 + (n_on - n_off) * C`` rounded once, so a pixel that goes ``k``
thresholds up and ``k`` down is back at ``L0`` exactly, and a log intensity
that returns exactly to a level it left reaches it again (adding ``C`` to
``ref`` step by step lets rounding build up and loses such crossings).

Options, all off by default (:meth:`SensorConfig.realistic` turns all four on):

- **Threshold mismatch**: per-pixel ``C+`` and ``C-`` drawn once, when the
  model is built, from a normal law around the configured value and clipped
  at :data:`MINIMUM_THRESHOLD`. They are never redrawn per sample (redrawing
  per sample loses events on slow ramps).
- **Refractory period**: a crossing that comes less than
  ``refractory_period`` after the pixel's previous emitted event is not
  emitted, but it still moves the reference, as in ESIM. So a fast edge
  gives one event and the pixel's reference ends where the edge took it.
- **Leak**: the reference drifts down by ``C+ * leak_rate`` per second, so a
  static pixel emits ON events at ``leak_rate`` Hz. The drift since reset,
  ``C+ * leak_rate * (t - t_reset)``, is computed afresh at each sample too
  and is linear in time like ``L``, so leak events get exact crossing times.
- **Shot noise**: per sample interval the number of noise events is drawn
  from ``Poisson(rate * dt * H * W)``, then their pixels, times and
  polarities uniformly. Noise events obey the refractory period (they are
  merged, in time order, with the pixel's crossings before the refractory
  filter) and do not move the reference: they model spurious read-outs, not
  changes of the photoreceptor.

Determinism: one serial numba pass, row by row, writes each pixel's events in
time order, pixels in index order; a stable sort by time then orders the
chunk, ties broken by pixel index ``y * width + x`` (then by the order the
pixel emitted them). All random draws come from one
``numpy.random.Generator`` in a fixed order: the same seed gives the same
events, bit for bit. The kernels use no threads: on the shared 2-core
machine this was written on, numba's OpenMP parallel regions ran up to ten
times slower than serial code whenever another process was busy, and a serial
pass is deterministic by construction.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numba
import numpy as np

from tsmsim.events import COORD_DTYPE, MAX_SENSOR_SIDE, POLARITY_DTYPE, Events

__all__ = [
    "DEFAULT_CONTRAST_THRESHOLD",
    "DEFAULT_LOG_EPS",
    "MINIMUM_THRESHOLD",
    "PixelModel",
    "SensorConfig",
    "log_intensity",
]

DEFAULT_CONTRAST_THRESHOLD = 0.2
"""Default contrast threshold ``C+ = C-``, in log units (ESIM's and v2e's typical value)."""

DEFAULT_LOG_EPS = 1e-3
"""Default ``eps`` in ``L = log(I + eps)``, for linear intensity in ``[0, 1]``."""

MINIMUM_THRESHOLD = 0.01
"""Smallest contrast threshold in log units: the configured ``C+``/``C-`` must be at
least this, and thresholds drawn with mismatch are clipped at it."""

_INSERTION_SORT_MAX = 32  # time buckets larger than this are merge-sorted before the insertion pass


@dataclass(frozen=True)
class SensorConfig:
    """Parameters of the pixel model.

    Parameters
    ----------
    contrast_threshold_pos, contrast_threshold_neg : float
        ``C+`` and ``C-`` in log units, ``>= MINIMUM_THRESHOLD``.
    threshold_mismatch : float
        Standard deviation, in log units, of the per-pixel ``C+`` and ``C-``
        around their configured values, ``>= 0``. Drawn once per
        :class:`PixelModel`, clipped at :data:`MINIMUM_THRESHOLD`.
    refractory_period : float
        Seconds, ``>= 0``. Crossings within this time after a pixel's last
        emitted event are not emitted but still move the reference.
    log_eps : float
        ``eps > 0`` in ``L = log(I + eps)``, same unit as the intensity.
    leak_rate : float
        Hz, ``>= 0``: the reference drifts down by ``C+ * leak_rate`` per
        second, giving ON events at about ``leak_rate`` on a static scene.
    shot_noise_rate : float
        Hz per pixel, ``>= 0``: Poisson noise events, random polarity, times
        uniform in each sample interval.
    """

    contrast_threshold_pos: float = DEFAULT_CONTRAST_THRESHOLD
    contrast_threshold_neg: float = DEFAULT_CONTRAST_THRESHOLD
    threshold_mismatch: float = 0.0
    refractory_period: float = 0.0
    log_eps: float = DEFAULT_LOG_EPS
    leak_rate: float = 0.0
    shot_noise_rate: float = 0.0

    def __post_init__(self) -> None:
        for field in fields(self):
            value = getattr(self, field.name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise TypeError(f"SensorConfig.{field.name} must be a real number, got {value!r}")
            if not np.isfinite(value):
                raise ValueError(f"SensorConfig.{field.name} must be finite, got {value!r}")
            object.__setattr__(self, field.name, float(value))
        for name in ("contrast_threshold_pos", "contrast_threshold_neg"):
            value = getattr(self, name)
            if value < MINIMUM_THRESHOLD:
                raise ValueError(
                    f"SensorConfig.{name} must be at least {MINIMUM_THRESHOLD} log units, got {value!r}"
                )
        for name in ("threshold_mismatch", "refractory_period", "leak_rate", "shot_noise_rate"):
            value = getattr(self, name)
            if value < 0:
                raise ValueError(f"SensorConfig.{name} must be >= 0, got {value!r}")
        if self.log_eps <= 0:
            raise ValueError(f"SensorConfig.log_eps must be > 0, got {self.log_eps!r}")

    @classmethod
    def realistic(cls) -> SensorConfig:
        """A sensor with the imperfections of a real one, everything else at the defaults.

        - ``threshold_mismatch = 0.03`` log units: each pixel's ``C+`` and
          ``C-`` drawn once from a normal law of 15 % of the default
          threshold (0.2) around it;
        - ``refractory_period = 1e-4`` s (0.1 ms);
        - ``leak_rate = 0.1`` Hz: a static pixel's first leak event comes
          ``1 / leak_rate`` = 10 s after the start, so leak events are absent
          from runs shorter than that; the drift (``C+ * 0.1`` per second)
          still shifts crossing times slightly;
        - ``shot_noise_rate = 1.0`` Hz per pixel: on a 346 x 260 sensor
          about 90 noise events per ms, 4,950 in a 55 ms window.

        Returns
        -------
        SensorConfig
            ``SensorConfig(threshold_mismatch=0.03, refractory_period=1e-4,
            leak_rate=0.1, shot_noise_rate=1.0)``.
        """
        return cls(threshold_mismatch=0.03, refractory_period=1e-4, leak_rate=0.1, shot_noise_rate=1.0)


def log_intensity(image: np.ndarray, eps: float = DEFAULT_LOG_EPS) -> np.ndarray:
    """Log intensity ``L = log(I + eps)`` as the pixel model computes it.

    Parameters
    ----------
    image : (H, W) array of real numbers
        Linear intensity ``>= 0``.
    eps : float
        ``> 0``, same unit as ``image``.

    Returns
    -------
    (H, W) float64
        ``log(image + eps)``, computed in float64.
    """
    if not (np.isfinite(eps) and eps > 0):
        raise ValueError(f"eps must be a finite number > 0, got {eps!r}")
    image = _as_real_array(image, "image")
    if image.size:
        _check_intensity(image, "image")
    out = np.add(image, eps, dtype=np.float64)
    return np.log(out, out=out)


class PixelModel:
    """ESIM-like event pixels of an ``height`` x ``width`` sensor.

    Parameters
    ----------
    height, width : int
        Sensor size in pixels, each in ``[1, 65536]``.
    config : SensorConfig
        Thresholds, noise and timing options.
    seed : int or numpy.random.Generator
        Source of the threshold mismatch (drawn here, once) and of the
        noise (drawn at each :meth:`step`). A Generator is used, not copied.

    Notes
    -----
    Call :meth:`reset` with the first image, then :meth:`step` (or
    :meth:`step_log`) with each later sample, at strictly increasing times.
    The events of a step lie in ``(t_prev, t]``.
    """

    def __init__(
        self,
        *,
        height: int,
        width: int,
        config: SensorConfig = SensorConfig(),
        seed: int | np.random.Generator = 0,
    ) -> None:
        for name, value in (("height", height), ("width", width)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise TypeError(f"{name} must be an int, got {value!r}")
            if not 1 <= int(value) <= MAX_SENSOR_SIDE:
                raise ValueError(f"{name} must be in [1, {MAX_SENSOR_SIDE}] pixels, got {value!r}")
        if not isinstance(config, SensorConfig):
            raise TypeError(f"config must be a SensorConfig, got {type(config).__name__}")
        self._height, self._width = int(height), int(width)
        self._config = config
        self._rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        shape = (self._height, self._width)
        self._threshold_pos = _draw_thresholds(
            config.contrast_threshold_pos, config.threshold_mismatch, shape, self._rng
        )
        self._threshold_neg = _draw_thresholds(
            config.contrast_threshold_neg, config.threshold_mismatch, shape, self._rng
        )
        self._log_prev = np.zeros(shape)
        self._log_next = np.zeros(shape)
        # The reference is L at reset plus whole thresholds; the next levels up and down are kept
        # for the scan that finds the crossing pixels, recomputed from the counts whenever they change.
        self._log_at_reset = np.zeros(shape)
        self._n_on = np.zeros(shape, np.int64)
        self._n_off = np.zeros(shape, np.int64)
        self._level_up = np.zeros(shape)
        self._level_down = np.zeros(shape)
        self._last_event_time = np.full(shape, -np.inf)
        self._time: float | None = None
        self._reset_time = 0.0
        self._row_is_active = np.empty(self._width, np.bool_)
        self._row_active = np.empty(self._width, np.uint32)
        self._row_n_on = np.empty(self._width, np.int64)
        self._row_n_off = np.empty(self._width, np.int64)
        self._row_last_event = np.empty(self._width, np.float64)
        capacity = self._height * self._width
        self._buffers = [np.empty(capacity, np.int64), np.empty(capacity, np.float64)]
        self._no_noise = (np.zeros(1, np.int64), np.empty(0, np.float64), np.empty(0, POLARITY_DTYPE))

    @property
    def config(self) -> SensorConfig:
        """The configuration in use."""
        return self._config

    @property
    def shape(self) -> tuple[int, int]:
        """Sensor shape ``(height, width)``."""
        return (self._height, self._width)

    @property
    def threshold_pos(self) -> np.ndarray:
        """(H, W) float64, read-only: each pixel's ``C+`` in log units."""
        return _read_only(self._threshold_pos)

    @property
    def threshold_neg(self) -> np.ndarray:
        """(H, W) float64, read-only: each pixel's ``C-`` in log units."""
        return _read_only(self._threshold_neg)

    @property
    def time(self) -> float | None:
        """Time in seconds of the last sample (reset or step); None before :meth:`reset`."""
        return self._time

    def reset(self, image: np.ndarray, t: float) -> None:
        """Start (or restart) at time ``t`` from ``image``.

        Sets each pixel's reference and last log intensity to
        ``log(image + eps)``, forgets previous crossings and events
        (refractory state) and restarts the leak drift. Thresholds are kept.

        Parameters
        ----------
        image : (H, W) array of real numbers
            Linear intensity ``>= 0``, e.g. float32 or float64 in ``[0, 1]``.
        t : float
            Time in seconds.
        """
        t = _check_time(t)
        self._load_log(self._log_prev, image, "image", from_log=False)
        self._restart(t)

    def reset_log(self, log_image: np.ndarray, t: float) -> None:
        """Like :meth:`reset`, from log intensity ``(H, W)`` directly."""
        t = _check_time(t)
        self._load_log(self._log_prev, log_image, "log_image", from_log=True)
        self._restart(t)

    def _restart(self, t: float) -> None:
        """Reference at the loaded sample ``log_prev``, no crossings, no events yet, leak from ``t``."""
        np.copyto(self._log_at_reset, self._log_prev)
        self._n_on.fill(0)
        self._n_off.fill(0)
        _refresh_levels(self._log_at_reset, self._n_on, self._n_off, self._threshold_pos, self._threshold_neg,
                        self._level_up, self._level_down)
        self._last_event_time.fill(-np.inf)
        self._time = self._reset_time = t

    def step(self, image: np.ndarray, t: float) -> Events:
        """Events between the previous sample and this one.

        Parameters
        ----------
        image : (H, W) array of real numbers
            Linear intensity ``>= 0`` at time ``t``.
        t : float
            Time in seconds, later than the previous sample.

        Returns
        -------
        Events
            Events with ``t_prev < t_event <= t``, sorted by time, ties broken
            by pixel index ``y * width + x``.
        """
        t = self._check_step_time(t)
        self._load_log(self._log_next, image, "image", from_log=False)
        return self._advance(t)

    def step_log(self, log_image: np.ndarray, t: float) -> Events:
        """Like :meth:`step`, from log intensity ``L = log(I + eps)`` (H, W) directly."""
        t = self._check_step_time(t)
        self._load_log(self._log_next, log_image, "log_image", from_log=True)
        return self._advance(t)

    def _check_step_time(self, t: float) -> float:
        if self._time is None:
            raise ValueError("PixelModel.step called before reset: call reset(image, t) first")
        t = _check_time(t)
        if not t > self._time:
            raise ValueError(f"sample time must increase: got t={t!r} after t={self._time!r}")
        return t

    def _load_log(self, out: np.ndarray, image: np.ndarray, name: str, from_log: bool) -> None:
        """Validate a sample and write its log intensity (float64) into ``out``."""
        image = _as_real_array(image, name)
        if image.shape != self.shape:
            raise ValueError(f"{name} has shape {image.shape}, expected the sensor shape {self.shape}")
        if from_log:
            _check_finite(image, name)
            np.copyto(out, image)
        else:
            _check_intensity(image, name)
            np.add(image, self._config.log_eps, out=out, dtype=np.float64)
            np.log(out, out=out)

    def _advance(self, t: float) -> Events:
        t_prev = self._time
        n = self._run_kernel(t)
        x, y, times, polarity = _sort_by_time(*(b[:n] for b in self._buffers), t_prev, t)
        return Events(x, y, times, polarity, width=self._width, height=self._height)

    def _run_kernel(self, t: float) -> int:
        """Advance the state to ``t`` (log_next already loaded); the unsorted events are in ``self._buffers[:n]``."""
        t_prev = self._time
        noise_offsets, noise_t, noise_p = self._draw_noise(t_prev, t)
        leak = self._config.leak_rate
        n, *self._buffers = _step_kernel(
            self._log_prev, self._log_next, self._log_at_reset, self._n_on, self._n_off,
            self._level_up, self._level_down, self._last_event_time, self._threshold_pos, self._threshold_neg,
            t_prev, t, leak * (t_prev - self._reset_time), leak * (t - self._reset_time),
            self._config.refractory_period, noise_offsets, noise_t, noise_p,
            self._row_is_active, self._row_active, self._row_n_on, self._row_n_off, self._row_last_event,
            *self._buffers,
        )
        self._log_prev, self._log_next = self._log_next, self._log_prev
        self._time = t
        return n

    def _draw_noise(self, t_prev: float, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Shot noise of one interval, sorted by (pixel, time), with per-pixel offsets."""
        rate = self._config.shot_noise_rate
        if rate == 0:
            return self._no_noise
        n_pixels = self._height * self._width
        dt = t - t_prev
        n = int(self._rng.poisson(rate * dt * n_pixels))
        pixel = self._rng.integers(0, n_pixels, size=n)
        times = t - self._rng.random(n) * dt  # uniform in (t_prev, t]
        np.maximum(times, np.nextafter(t_prev, np.inf), out=times)
        polarity = (self._rng.integers(0, 2, size=n) * 2 - 1).astype(POLARITY_DTYPE)
        order = np.lexsort((times, pixel))
        offsets = np.zeros(n_pixels + 1, np.int64)
        np.cumsum(np.bincount(pixel, minlength=n_pixels), out=offsets[1:])
        return offsets, times[order], polarity[order]


def _draw_thresholds(
    nominal: float, mismatch: float, shape: tuple[int, int], rng: np.random.Generator
) -> np.ndarray:
    if mismatch == 0:
        return np.full(shape, nominal)
    return np.maximum(rng.normal(nominal, mismatch, size=shape), MINIMUM_THRESHOLD)


def _read_only(array: np.ndarray) -> np.ndarray:
    view = array.view()
    view.flags.writeable = False
    return view


def _check_time(t: float) -> float:
    if isinstance(t, bool) or not isinstance(t, (int, float, np.integer, np.floating)) or not np.isfinite(t):
        raise ValueError(f"time must be a finite number of seconds, got {t!r}")
    return float(t)


def _as_real_array(image: np.ndarray, name: str) -> np.ndarray:
    image = np.asarray(image)
    if image.dtype == bool or not (np.issubdtype(image.dtype, np.floating) or np.issubdtype(image.dtype, np.integer)):
        raise TypeError(f"{name} must hold real numbers (float32/float64), got dtype {image.dtype}")
    if image.ndim != 2:
        raise ValueError(f"{name} must be a 2-D (H, W) array, got shape {image.shape}")
    return image


def _check_intensity(image: np.ndarray, name: str) -> None:
    """Raise unless every value is finite and >= 0 (two reductions; NaN fails the first)."""
    if not (image.min() >= 0 and image.max() < np.inf):
        y, x = np.argwhere(~((image >= 0) & (image < np.inf)))[0]
        raise ValueError(f"{name} must hold finite intensities >= 0, got {image[y, x].item()!r} at (y={y}, x={x})")


def _check_finite(image: np.ndarray, name: str) -> None:
    """Raise unless every value is finite."""
    if not (np.isfinite(image.min()) and np.isfinite(image.max())):
        y, x = np.argwhere(~np.isfinite(image))[0]
        raise ValueError(f"{name} must be finite, got {image[y, x].item()!r} at (y={y}, x={x})")


_JIT = dict(cache=True, nogil=True, error_model="numpy")

# Inside the kernels an event's pixel and polarity travel as one int64 word,
# (y << 32) | (x << 16) | (1 if ON else 0), so that sorting moves two arrays.
_Y_SHIFT = 32
_X_SHIFT = 16
_X_MASK = 0xFFFF


@numba.njit(inline="always", **_JIT)
def _crossing_time(level, l0, t_prev, time_per_log, t_first, t_now):
    """When the linear log intensity from ``l0`` at ``t_prev`` reaches ``level``, kept in ``(t_prev, t_now]``."""
    return min(max(t_prev + (level - l0) * time_per_log, t_first), t_now)


@numba.njit(inline="always", **_JIT)
def _emit(word, t_event, t_last, refractory, n, out_word, out_t):
    """Emit an event unless it falls in the refractory period; returns ``(n, t_last)``.

    Writes only while ``n`` is inside the buffers, so the caller can count
    past their end and retry with larger ones.
    """
    if t_event - t_last < refractory:
        return n, t_last
    if n < out_t.shape[0]:
        out_word[n] = word
        out_t[n] = t_event
    return n + 1, t_event


@numba.njit(inline="always", **_JIT)
def _level(log_at_reset, n_on, n_off, cp, cn):
    """The reference after ``n_on`` ON and ``n_off`` OFF crossings: ``L0 + n_on * C+ - n_off * C-``.

    Written so that with ``C+ == C-`` the offset is ``(n_on - n_off) * C``
    with one rounding: the same net count gives the same level, bit for bit.
    """
    return log_at_reset + ((n_on - n_off) * cp + n_off * (cp - cn))


@numba.njit(**_JIT)
def _refresh_levels(log_at_reset, n_on, n_off, threshold_pos, threshold_neg, level_up, level_down):
    """Recompute every pixel's next levels up and down from its crossing counts."""
    height, width = log_at_reset.shape
    for y in range(height):
        for x in range(width):
            base, cp, cn = log_at_reset[y, x], threshold_pos[y, x], threshold_neg[y, x]
            level_up[y, x] = _level(base, n_on[y, x] + 1, n_off[y, x], cp, cn)
            level_down[y, x] = _level(base, n_on[y, x], n_off[y, x] + 1, cp, cn)


@numba.njit(**_JIT)
def _noisy_pixel_events(
    pixel_word, l0, l1, base, n_on, n_off, cp, cn, direction, t_prev, t_first, t_now, t_last, refractory,
    noise_t, noise_p, j0, j1, n, out_word, out_t,
):
    """Events of a pixel with noise events ``noise_t[j0:j1]`` (sorted) in the interval.

    Crossings (``direction`` +1, -1, or 0 for none) and noise events are
    merged in time order, a crossing first on a tie, before the refractory
    filter; noise does not move the reference. Returns ``(n, n_on, n_off,
    t_last)``.
    """
    time_per_log = (t_now - t_prev) / (l1 - l0)
    rising = direction > 0
    crossing_word = pixel_word | np.int64(rising)
    level = _level(base, n_on + rising, n_off + (not rising), cp, cn)
    crossing_t = np.inf
    if direction != 0 and (level - l1) * direction <= 0:
        crossing_t = _crossing_time(level, l0, t_prev, time_per_log, t_first, t_now)
    j = j0
    noise_next = noise_t[j] if j < j1 else np.inf
    while min(crossing_t, noise_next) < np.inf:
        if crossing_t <= noise_next:
            n, t_last = _emit(crossing_word, crossing_t, t_last, refractory, n, out_word, out_t)
            n_on += rising
            n_off += not rising
            level = _level(base, n_on + rising, n_off + (not rising), cp, cn)
            crossing_t = np.inf
            if (level - l1) * direction <= 0:
                crossing_t = _crossing_time(level, l0, t_prev, time_per_log, t_first, t_now)
        else:
            noise_word = pixel_word | np.int64(noise_p[j] > 0)
            n, t_last = _emit(noise_word, noise_next, t_last, refractory, n, out_word, out_t)
            j += 1
            noise_next = noise_t[j] if j < j1 else np.inf
    return n, n_on, n_off, t_last


@numba.njit(**_JIT)
def _grow(buffer, needed):
    grown = np.empty(max(2 * buffer.shape[0], needed), buffer.dtype)
    grown[: buffer.shape[0]] = buffer
    return grown


@numba.njit(**_JIT)
def _step_kernel(
    log_prev, log_next, log_at_reset, n_on_map, n_off_map, level_up, level_down, last_event_time,
    threshold_pos, threshold_neg, t_prev, t_now, leak_prev, leak_now, refractory,
    noise_offsets, noise_t, noise_p,
    row_is_active, row_active, row_n_on, row_n_off, row_last_event, out_word, out_t,
):
    """Advance every pixel from ``t_prev`` to ``t_now``: one serial pass, row by row.

    ``leak_prev`` and ``leak_now`` are ``leak_rate * (t - t_reset)`` at the
    two samples: the reference has drifted down by ``C+`` times that, which
    is the same as the log intensity being that much higher against the
    levels of the counts. For each row, a branch-free scan finds the pixels
    that reach their next level up or down, or have noise; the others keep
    their state. Then the events of those pixels are written in pixel
    order, each pixel's in time order, and their state is updated. If the
    buffers fill up, the row's state is restored from ``row_*`` and the row
    redone with larger buffers, so the output never depends on the buffer
    size. Without leak the scan does not read ``C+``, and without a
    refractory period the last event times are neither read nor kept: the
    kernel is bound by memory traffic. Returns ``(n, out_word, out_t)``, the
    events in ``[:n]`` of the (possibly new) buffers.
    """
    height, width = log_prev.shape
    t_first = np.nextafter(t_prev, np.inf)
    has_noise = noise_t.shape[0] > 0
    uses_t_last = refractory > 0  # with no refractory period every crossing is kept
    n = 0
    for y in range(height):
        if leak_now == 0:
            for x in range(width):
                l1 = log_next[y, x]
                row_is_active[x] = (level_up[y, x] <= l1) | (level_down[y, x] >= l1)
        else:
            for x in range(width):
                l1 = log_next[y, x] + threshold_pos[y, x] * leak_now
                row_is_active[x] = (level_up[y, x] <= l1) | (level_down[y, x] >= l1)
        if has_noise:
            for x in range(width):
                row_is_active[x] |= noise_offsets[y * width + x + 1] > noise_offsets[y * width + x]
        n_active = 0
        for x in range(width):
            row_active[n_active] = x
            n_active += row_is_active[x]
        n_row_start = n
        while True:
            n = n_row_start
            capacity = out_t.shape[0]
            for a in range(n_active):
                x = row_active[a]  # unsigned: indexing with it needs no negative-index wraparound
                cp, cn = threshold_pos[y, x], threshold_neg[y, x]
                l0 = log_prev[y, x] + cp * leak_prev
                l1 = log_next[y, x] + cp * leak_now
                base = log_at_reset[y, x]
                n_on, n_off = n_on_map[y, x], n_off_map[y, x]
                t_last = last_event_time[y, x] if uses_t_last else -np.inf
                row_n_on[a], row_n_off[a], row_last_event[a] = n_on, n_off, t_last  # to redo the row
                rising = l1 > l0
                direction = 1 if rising else -1
                pixel_word = (y << _Y_SHIFT) | (x << _X_SHIFT)
                j0 = j1 = 0
                if has_noise:
                    j0, j1 = noise_offsets[y * width + x], noise_offsets[y * width + x + 1]
                if j0 == j1 and l1 != l0:
                    # The first crossing without branches (most pixels have one), the rest in a loop.
                    word = pixel_word | np.int64(rising)
                    time_per_log = (t_now - t_prev) / (l1 - l0)
                    level = level_up[y, x] if rising else level_down[y, x]
                    # The level after this one, computed before knowing whether this one is crossed, so
                    # that the loop test does not wait on the count update.
                    level_after = _level(base, n_on + 2 * rising, n_off + 2 * (not rising), cp, cn)
                    crossed = (level - l1) * direction <= 0
                    crossing_t = _crossing_time(level, l0, t_prev, time_per_log, t_first, t_now)
                    keep = crossed & (crossing_t - t_last >= refractory)
                    if n < capacity:
                        out_word[n] = word
                        out_t[n] = crossing_t
                    n += keep
                    t_last = crossing_t if keep else t_last
                    n_on += crossed & rising
                    n_off += crossed & (not rising)
                    level = level_after if crossed else level
                    while crossed and (level - l1) * direction <= 0:
                        crossing_t = _crossing_time(level, l0, t_prev, time_per_log, t_first, t_now)
                        n, t_last = _emit(word, crossing_t, t_last, refractory, n, out_word, out_t)
                        n_on += rising
                        n_off += not rising
                        level = _level(base, n_on + rising, n_off + (not rising), cp, cn)
                    # level is now the next one in the direction of travel.
                    other = _level(base, n_on + (not rising), n_off + rising, cp, cn)
                    level_up[y, x] = level if rising else other
                    level_down[y, x] = other if rising else level
                else:
                    n, n_on, n_off, t_last = _noisy_pixel_events(
                        pixel_word, l0, l1, base, n_on, n_off, cp, cn, 0 if l1 == l0 else direction,
                        t_prev, t_first, t_now, t_last, refractory,
                        noise_t, noise_p, j0, j1, n, out_word, out_t,
                    )
                    level_up[y, x] = _level(base, n_on + 1, n_off, cp, cn)
                    level_down[y, x] = _level(base, n_on, n_off + 1, cp, cn)
                n_on_map[y, x] = n_on
                n_off_map[y, x] = n_off
                if uses_t_last:
                    last_event_time[y, x] = t_last
            if n <= capacity:
                break
            for a in range(n_active):  # restore the row's state
                x = row_active[a]
                n_on, n_off = row_n_on[a], row_n_off[a]
                base, cp, cn = log_at_reset[y, x], threshold_pos[y, x], threshold_neg[y, x]
                n_on_map[y, x] = n_on
                n_off_map[y, x] = n_off
                level_up[y, x] = _level(base, n_on + 1, n_off, cp, cn)
                level_down[y, x] = _level(base, n_on, n_off + 1, cp, cn)
                if uses_t_last:
                    last_event_time[y, x] = row_last_event[a]
            out_word, out_t = _grow(out_word, n), _grow(out_t, n)
    return n, out_word, out_t


@numba.njit(**_JIT)
def _sort_by_time(word, t, t_start, t_end):
    """Events sorted by time (stable), unpacked: ``(x, y, t, p)``.

    ``word`` and ``t`` hold events in ``(t_start, t_end]``. Bucket sort:
    bucket ``floor((t - t_start) / (t_end - t_start) * n)`` is monotone in
    ``t``, so a stable scatter into the buckets leaves only inversions inside
    buckets. Buckets of more than ``_INSERTION_SORT_MAX`` events are
    merge-sorted, then one stable insertion pass over the whole chunk orders
    the small ones: O(n) for spread-out times, never worse than O(n log n)
    plus ``_INSERTION_SORT_MAX`` moves per event.
    """
    n = t.shape[0]
    sorted_word = np.empty(n, word.dtype)
    sorted_t = np.empty(n, t.dtype)
    if n > 0:
        scale = n / (t_end - t_start)
        ends = np.zeros(n + 1, np.int32)
        bucket = np.empty(n, np.int32)
        for i in range(n):
            b = min(max(int((t[i] - t_start) * scale), 0), n - 1)
            bucket[i] = b
            ends[b + 1] += 1
        has_large_bucket = False
        for b in range(n):
            has_large_bucket |= ends[b + 1] > _INSERTION_SORT_MAX
            ends[b + 1] += ends[b]
        for i in range(n):
            k = ends[bucket[i]]
            ends[bucket[i]] = k + 1
            sorted_word[k] = word[i]
            sorted_t[k] = t[i]
        if has_large_bucket:  # ends[b] is now the end of bucket b
            lo = 0
            for b in range(n):
                hi = ends[b]
                if hi - lo > _INSERTION_SORT_MAX:
                    order = np.argsort(sorted_t[lo:hi], kind="mergesort") + lo
                    sorted_word[lo:hi] = sorted_word[order]
                    sorted_t[lo:hi] = sorted_t[order]
                lo = hi
        for i in range(1, n):
            ti = sorted_t[i]
            if sorted_t[i - 1] <= ti:
                continue
            wi = sorted_word[i]
            k = i - 1
            while k >= 0 and sorted_t[k] > ti:
                sorted_t[k + 1] = sorted_t[k]
                sorted_word[k + 1] = sorted_word[k]
                k -= 1
            sorted_t[k + 1] = ti
            sorted_word[k + 1] = wi
    x = np.empty(n, COORD_DTYPE)
    y = np.empty(n, COORD_DTYPE)
    p = np.empty(n, POLARITY_DTYPE)
    for i in range(n):
        w = sorted_word[i]
        y[i] = w >> _Y_SHIFT
        x[i] = (w >> _X_SHIFT) & _X_MASK
        p[i] = 2 * (w & 1) - 1
    return x, y, sorted_t, p
