"""The ESIM-like pixel model: log intensity samples in, events out.

Each pixel keeps the log intensity ``L = log(I + eps)`` of the last sample and
a reference level ``ref``. Between two samples ``L`` is taken as linear in
time. Each time ``L`` crosses ``ref + C+`` (rising) or ``ref - C-``
(falling) the pixel emits one event at the exact interpolated crossing time
and moves ``ref`` by that threshold, so a change of several thresholds within
one interval gives several events, each at its own time (Gehrig et al.,
"ESIM: an Open Event Camera Simulator", CoRL 2018).

Options, all off by default:

- **Threshold mismatch**: per-pixel ``C+`` and ``C-`` drawn once, when the
  model is built, from a normal law around the configured value and clipped
  at :data:`MINIMUM_THRESHOLD`. They are never redrawn per sample (redrawing
  per sample loses events on slow ramps).
- **Refractory period**: a crossing that comes less than
  ``refractory_period`` after the pixel's previous emitted event is not
  emitted, but it still moves the reference, as in ESIM. So a fast edge
  gives one event and the pixel's reference ends where the edge took it.
- **Leak**: the reference drifts down by ``C+ * leak_rate`` per second, so a
  static pixel emits ON events at ``leak_rate`` Hz. The drift is linear in
  time like ``L``, so leak events get exact crossing times too.
- **Shot noise**: per sample interval the number of noise events is drawn
  from ``Poisson(rate * dt * H * W)``, then their pixels, times and
  polarities uniformly. Noise events obey the refractory period (they are
  merged, in time order, with the pixel's crossings before the refractory
  filter) and do not move the reference: they model spurious read-outs, not
  changes of the photoreceptor.

Determinism: a two-pass numba kernel (count events per row, prefix sum, fill)
writes each pixel's events, in time order, at a fixed offset, so the output
does not depend on the number of threads; a stable sort by time then orders
the chunk, ties broken by pixel index ``y * width + x``. All random draws come
from one ``numpy.random.Generator`` in a fixed order: the same seed gives the
same events, bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numba
import numpy as np

from tsmsim.events import COORD_DTYPE, POLARITY_DTYPE, Events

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

_MAX_SENSOR_SIDE = int(np.iinfo(COORD_DTYPE).max) + 1
_INSERTION_SORT_MAX = 32  # buckets up to this size are insertion-sorted, larger ones merge-sorted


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
    _check_nonnegative(image, "image")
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
        height: int,
        width: int,
        config: SensorConfig = SensorConfig(),
        seed: int | np.random.Generator = 0,
    ) -> None:
        for name, value in (("height", height), ("width", width)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise TypeError(f"{name} must be an int, got {value!r}")
            if not 1 <= int(value) <= _MAX_SENSOR_SIDE:
                raise ValueError(f"{name} must be in [1, {_MAX_SENSOR_SIDE}] pixels, got {value!r}")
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
        self._reference = np.zeros(shape)
        self._last_event_time = np.full(shape, -np.inf)
        self._time: float | None = None
        self._row_active = np.empty(self._width, np.int64)
        self._row_reference = np.empty(self._width, np.float64)
        self._row_last_event = np.empty(self._width, np.float64)
        capacity = self._height * self._width
        self._buffers = [
            np.empty(capacity, COORD_DTYPE), np.empty(capacity, COORD_DTYPE),
            np.empty(capacity, np.float64), np.empty(capacity, POLARITY_DTYPE),
        ]
        self._no_noise = (
            np.zeros(self._height * self._width + 1, np.int64),
            np.empty(0, np.float64),
            np.empty(0, POLARITY_DTYPE),
        )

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
        ``log(image + eps)`` and forgets previous events (refractory state).
        Thresholds are kept.

        Parameters
        ----------
        image : (H, W) array of real numbers
            Linear intensity ``>= 0``, e.g. float32 or float64 in ``[0, 1]``.
        t : float
            Time in seconds.
        """
        t = _check_time(t)
        self._load_log(self._log_prev, image, "image", from_log=False)
        np.copyto(self._reference, self._log_prev)
        self._last_event_time.fill(-np.inf)
        self._time = t

    def reset_log(self, log_image: np.ndarray, t: float) -> None:
        """Like :meth:`reset`, from log intensity ``(H, W)`` directly."""
        t = _check_time(t)
        self._load_log(self._log_prev, log_image, "log_image", from_log=True)
        np.copyto(self._reference, self._log_prev)
        self._last_event_time.fill(-np.inf)
        self._time = t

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
        image = _as_real_array(image, name)
        if image.shape != self.shape:
            raise ValueError(f"{name} has shape {image.shape}, expected the sensor shape {self.shape}")
        if from_log:
            np.copyto(out, image)
        else:
            _check_nonnegative(image, name)
            np.add(image, self._config.log_eps, out=out, dtype=np.float64)
            np.log(out, out=out)
        if not np.isfinite(out).all():
            y, x = np.argwhere(~np.isfinite(out))[0]
            raise ValueError(f"{name} must be finite, got {image[y, x]!r} at (y={y}, x={x})")

    def _advance(self, t: float) -> Events:
        t_prev = self._time
        n = self._run_kernel(t)
        x, y, times, polarity = _sort_by_time(*(b[:n] for b in self._buffers), t_prev, t)
        return Events(x, y, times, polarity, self._width, self._height)

    def _run_kernel(self, t: float) -> int:
        """Advance the state to ``t`` (log_next already loaded); the unsorted events are in ``self._buffers[:n]``."""
        t_prev = self._time
        noise_offsets, noise_t, noise_p = self._draw_noise(t_prev, t)
        n, *self._buffers = _step_kernel(
            self._log_prev, self._log_next, self._reference, self._last_event_time,
            self._threshold_pos, self._threshold_neg,
            t_prev, t, self._config.leak_rate * (t - t_prev), self._config.refractory_period,
            noise_offsets, noise_t, noise_p,
            self._row_active, self._row_reference, self._row_last_event, *self._buffers,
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


def _check_nonnegative(image: np.ndarray, name: str) -> None:
    if image.size and not image.min() >= 0:  # also catches NaN
        y, x = np.argwhere(~(image >= 0))[0]
        raise ValueError(f"{name} must hold intensities >= 0, got {image[y, x]!r} at (y={y}, x={x})")


_JIT = dict(cache=True, nogil=True, error_model="numpy")


@numba.njit(inline="always", **_JIT)
def _crossing_time(level, l0, t_prev, time_per_log, t_first, t_now):
    """When the linear log intensity from ``l0`` at ``t_prev`` reaches ``level``, kept in ``(t_prev, t_now]``."""
    return min(max(t_prev + (level - l0) * time_per_log, t_first), t_now)


@numba.njit(inline="always", **_JIT)
def _emit(t_event, polarity, t_last, refractory, n, out_t, out_p):
    """Emit an event unless it falls in the refractory period; returns ``(n, t_last)``.

    Writes only while ``n`` is inside the buffers, so the caller can count
    past their end and retry with larger ones.
    """
    if t_event - t_last < refractory:
        return n, t_last
    if n < out_t.shape[0]:
        out_t[n] = t_event
        out_p[n] = polarity
    return n + 1, t_event


@numba.njit(**_JIT)
def _noisy_pixel_events(
    l0, l1_eff, ref, step, direction, t_prev, t_first, t_now, t_last, refractory,
    noise_t, noise_p, j0, j1, n, out_t, out_p,
):
    """Events of a pixel with noise events ``noise_t[j0:j1]`` (sorted) in the interval.

    Crossings and noise events are merged in time order (a crossing first on
    a tie) before the refractory filter; noise does not move the reference.
    Returns ``(n, reference, t_last)``.
    """
    time_per_log = (t_now - t_prev) / (l1_eff - l0)
    level = ref + step
    crossing_t = np.inf
    if direction != 0 and (level - l1_eff) * direction <= 0:
        crossing_t = _crossing_time(level, l0, t_prev, time_per_log, t_first, t_now)
    j = j0
    noise_next = noise_t[j] if j < j1 else np.inf
    while min(crossing_t, noise_next) < np.inf:
        if crossing_t <= noise_next:
            n, t_last = _emit(crossing_t, direction, t_last, refractory, n, out_t, out_p)
            ref = level
            level = ref + step
            crossing_t = np.inf
            if (level - l1_eff) * direction <= 0:
                crossing_t = _crossing_time(level, l0, t_prev, time_per_log, t_first, t_now)
        else:
            n, t_last = _emit(noise_next, noise_p[j], t_last, refractory, n, out_t, out_p)
            j += 1
            noise_next = noise_t[j] if j < j1 else np.inf
    return n, ref, t_last


@numba.njit(**_JIT)
def _grow(buffer, needed):
    grown = np.empty(max(2 * buffer.shape[0], needed), buffer.dtype)
    grown[: buffer.shape[0]] = buffer
    return grown


@numba.njit(**_JIT)
def _step_kernel(
    log_prev, log_next, reference, last_event_time, threshold_pos, threshold_neg,
    t_prev, t_now, leak_dt, refractory, noise_offsets, noise_t, noise_p,
    row_active, row_reference, row_last_event, out_x, out_y, out_t, out_p,
):
    """Advance every pixel from ``t_prev`` to ``t_now``: one serial pass, row by row.

    The reference drifts down by ``C+ * leak_dt`` over the interval, which is
    the same as the log intensity ending that much higher against a fixed
    reference. For each row, a branch-free scan finds the pixels that cross
    a threshold or have noise; the others only drift. Then the events of
    those pixels are written in pixel order, each pixel's in time order, and
    the row's new state is committed. If the buffers fill up, the row is
    redone with larger ones (the state is committed only after), so the
    output never depends on the buffer size. Returns ``(n, out_x, out_y,
    out_t, out_p)``, the events in ``[:n]`` of the (possibly new) buffers.
    """
    height, width = log_prev.shape
    t_first = np.nextafter(t_prev, np.inf)
    has_noise = noise_t.shape[0] > 0
    n = 0
    for y in range(height):
        n_active = 0
        for x in range(width):
            cp = threshold_pos[y, x]
            drift = cp * leak_dt
            ref = reference[y, x]
            l1_eff = log_next[y, x] + drift
            is_active = (ref + cp <= l1_eff) | (ref - threshold_neg[y, x] >= l1_eff)
            if has_noise:
                is_active |= noise_offsets[y * width + x + 1] > noise_offsets[y * width + x]
            row_active[n_active] = x
            n_active += is_active
            row_reference[x] = ref - drift
        n_row_start = n
        while True:
            n = n_row_start
            for a in range(n_active):
                x = row_active[a]
                cp = threshold_pos[y, x]
                drift = cp * leak_dt
                l0 = log_prev[y, x]
                l1_eff = log_next[y, x] + drift
                ref = reference[y, x]
                t_last = last_event_time[y, x]
                direction, step = (1, cp) if l1_eff > l0 else (-1, -threshold_neg[y, x])
                n_pixel_start = n
                j0, j1 = noise_offsets[y * width + x], noise_offsets[y * width + x + 1]
                if j0 == j1 and l1_eff != l0:
                    time_per_log = (t_now - t_prev) / (l1_eff - l0)
                    level = ref + step
                    while (level - l1_eff) * direction <= 0:
                        crossing_t = _crossing_time(level, l0, t_prev, time_per_log, t_first, t_now)
                        n, t_last = _emit(crossing_t, direction, t_last, refractory, n, out_t, out_p)
                        ref = level
                        level = ref + step
                else:
                    direction = 0 if l1_eff == l0 else direction
                    n, ref, t_last = _noisy_pixel_events(
                        l0, l1_eff, ref, step, direction, t_prev, t_first, t_now, t_last,
                        refractory, noise_t, noise_p, j0, j1, n, out_t, out_p,
                    )
                row_reference[x] = ref - drift
                row_last_event[a] = t_last
                for e in range(n_pixel_start, min(n, out_t.shape[0])):
                    out_x[e] = x
                    out_y[e] = y
            if n <= out_t.shape[0]:
                break
            out_x, out_y = _grow(out_x, n), _grow(out_y, n)
            out_t, out_p = _grow(out_t, n), _grow(out_p, n)
        for x in range(width):
            reference[y, x] = row_reference[x]
        for a in range(n_active):
            last_event_time[y, row_active[a]] = row_last_event[a]
    return n, out_x, out_y, out_t, out_p


@numba.njit(**_JIT)
def _sort_by_time(x, y, t, p, t_start, t_end):
    """Stable sort of events by time, all in ``(t_start, t_end]``.

    Bucket sort: bucket ``floor((t - t_start) / (t_end - t_start) * n)`` is
    monotone in ``t``, so a stable scatter into buckets followed by a stable
    sort inside each bucket (insertion for small buckets, merge sort for
    large ones) is a stable sort of the whole chunk, in O(n) for spread-out
    times.
    """
    n = t.shape[0]
    sx = np.empty(n, x.dtype)
    sy = np.empty(n, y.dtype)
    st = np.empty(n, t.dtype)
    sp = np.empty(n, p.dtype)
    if n == 0:
        return sx, sy, st, sp
    scale = n / (t_end - t_start)
    starts = np.zeros(n + 1, np.int64)
    bucket = np.empty(n, np.int64)
    for i in range(n):
        b = min(max(int((t[i] - t_start) * scale), 0), n - 1)
        bucket[i] = b
        starts[b + 1] += 1
    for b in range(n):
        starts[b + 1] += starts[b]
    fill = starts[:n].copy()
    for i in range(n):
        k = fill[bucket[i]]
        fill[bucket[i]] = k + 1
        sx[k] = x[i]
        sy[k] = y[i]
        st[k] = t[i]
        sp[k] = p[i]
    for b in range(n):
        lo, hi = starts[b], starts[b + 1]
        if hi - lo <= 1:
            continue
        if hi - lo <= _INSERTION_SORT_MAX:
            for i in range(lo + 1, hi):
                ti, xi, yi, pi = st[i], sx[i], sy[i], sp[i]
                k = i - 1
                while k >= lo and st[k] > ti:
                    st[k + 1], sx[k + 1], sy[k + 1], sp[k + 1] = st[k], sx[k], sy[k], sp[k]
                    k -= 1
                st[k + 1], sx[k + 1], sy[k + 1], sp[k + 1] = ti, xi, yi, pi
        else:
            order = np.argsort(st[lo:hi], kind="mergesort") + lo
            st[lo:hi] = st[order]
            sx[lo:hi] = sx[order]
            sy[lo:hi] = sy[order]
            sp[lo:hi] = sp[order]
    return sx, sy, st, sp
