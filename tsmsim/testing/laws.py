"""Laws an ESIM-like event simulator must obey, checked on its outputs.

Each ``check_*`` function takes plain arrays (events as ``x, y, t, p``
columns, log-intensity samples, velocity and displacement maps), so a
simulator other than tsmsim can be held to the same laws. Each returns a
:class:`LawResult`: the measured figure, the bound it must meet, ``passed``,
and a message naming the worst pixel or event; ``result.raise_on_failure()``
raises :class:`AssertionError` with that message.

The laws:

- :func:`check_event_stream`: timestamps finite and non-decreasing,
  polarities in ``{-1, +1}``, coordinates on the sensor, times in a window.
- :func:`check_event_counts`: each pixel's ON and OFF event counts equal the
  threshold crossings of its log intensity (:func:`threshold_crossings`),
  exactly for a noise-free sensor. With per-pixel ``(H, W)`` thresholds
  this is the *no lost events under threshold mismatch* law: thresholds
  drawn once per pixel lose and duplicate no event, whereas thresholds
  redrawn per sample do (on a slow ramp a redraw can lift the next level
  away before it is reached).
- :func:`check_refractory_gap`: consecutive events of one pixel are at least
  the refractory period apart.
- :func:`check_flow_integrates`: ground-truth velocity, integrated along the
  trajectory of each point, gives the ground-truth displacement
  (:func:`integrate_flow`).

Units: time in seconds, log intensity ``L = log(I + eps)`` in natural-log
units, velocity in px/s, displacement in px. Arrays are indexed ``[y, x]``;
flow arrays end in 2 components ``(x, y)``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

__all__ = [
    "LawResult",
    "ThresholdCrossings",
    "check_event_counts",
    "check_event_stream",
    "check_flow_integrates",
    "check_refractory_gap",
    "event_counts",
    "integrate_flow",
    "threshold_crossings",
]


@dataclass(frozen=True)
class LawResult:
    """The outcome of one law.

    Attributes
    ----------
    law : str
        Which law, e.g. ``"event counts"``.
    figure : float
        The measured figure (its unit is in ``message``): the largest count
        difference (events), the smallest gap (s), the largest integration
        error (px), the number of bad events.
    bound : float
        What ``figure`` is held to (``figure <= bound``, or ``>=`` for the
        refractory gap).
    passed : bool
        Whether the law holds.
    message : str
        One line: the figure, the bound and the worst pixel or event.
    where : tuple of int or None
        The worst pixel ``(x, y)``, or ``(index,)`` of the worst event; None
        when nothing is wrong or there is nothing to point at.
    """

    law: str
    figure: float
    bound: float
    passed: bool
    message: str
    where: tuple[int, ...] | None = None

    def raise_on_failure(self) -> LawResult:
        """Raise ``AssertionError(message)`` unless the law passed; return ``self`` otherwise."""
        if not self.passed:
            raise AssertionError(self.message)
        return self

    def __str__(self) -> str:
        return self.message


@dataclass(frozen=True, eq=False)
class ThresholdCrossings:
    """Events the threshold rule predicts for each pixel over a run of samples.

    Attributes
    ----------
    on, off : (H, W) int64
        Number of ON (+1, rising) and OFF (-1, falling) events of each pixel.
    reference : (H, W) float64
        Each pixel's reference level after the last sample, log units
        (``L0 + n_on * C+ - n_off * C-`` less the leak drift since the reset).
    last_event_time : (H, W) float64
        Time in seconds of each pixel's last emitted event, ``-inf`` if none.
    reset_level : (H, W) float64
        The reference at the last reset, ``L0``, log units.
    crossings_on, crossings_off : (H, W) int64
        ON and OFF crossings since that reset (emitted or refractory).
    reset_time : float
        Time of that reset in seconds.

    Pass the whole object as ``continue_from`` to continue with the next run
    of samples, starting from the last sample of this one.
    """

    on: np.ndarray
    off: np.ndarray
    reference: np.ndarray
    last_event_time: np.ndarray
    reset_level: np.ndarray
    crossings_on: np.ndarray
    crossings_off: np.ndarray
    reset_time: float

    @property
    def total(self) -> int:
        """Number of events over all pixels and both polarities."""
        return int(self.on.sum() + self.off.sum())


def threshold_crossings(
    log_intensity,
    times,
    *,
    contrast_pos,
    contrast_neg,
    reference=None,
    refractory: float = 0.0,
    leak_rate: float = 0.0,
    continue_from: ThresholdCrossings | None = None,
) -> ThresholdCrossings:
    """Events per pixel and polarity that the ESIM threshold rule gives for these samples.

    The rule (the one :class:`tsmsim.sensor.PixelModel` implements, without
    shot noise): each pixel keeps a reference level ``ref``, initially its
    first sample ``L[0]``. Between samples ``k`` and ``k + 1`` its log
    intensity is linear in time, from ``L[k]`` to ``L[k + 1]``. If it rises
    (``L[k + 1] > L[k]``), the pixel emits one ON event each time it reaches
    ``ref + C+`` (``ref + C+ <= L[k + 1]``) and moves ``ref`` up by ``C+``,
    as many times as the interval allows; if it falls, one OFF event each
    time it reaches ``ref - C-``, moving ``ref`` down by ``C-``. A constant
    interval emits nothing. Each event has the interpolated crossing time,
    kept in ``(t_k, t_{k+1}]``. So the reference tracks the log intensity
    and one large change gives several events. The reference is never
    accumulated: it is ``L0 + n_on * C+ - n_off * C-`` from the reset level
    ``L0`` and the counts of crossings since, so a log intensity that
    returns exactly to a level reaches it again.

    - Refractory period: a crossing less than ``refractory`` seconds after
      the pixel's previous *emitted* event (either polarity) is not
      emitted, but still moves the reference.
    - Leak: the reference drifts down by ``C+ * leak_rate * (t - t_reset)``
      (handled as the log intensity that much higher against a fixed
      reference), giving ON events on a static scene.

    The arithmetic is that of ``PixelModel``, operation for operation in
    float64 (levels ``L0 + ((n_on - n_off) * C+ + n_off * (C+ - C-))``, the
    crossing time ``t_k + (level - L[k]) * (t_{k+1} - t_k) / (L[k+1] -
    L[k])``), so the counts equal tsmsim's exactly, ties included. Another
    simulator that adds the threshold to its reference step by step may
    lose a crossing where the log intensity returns to a level it left
    (rounding builds up); only the refractory rule depends on crossing
    times.

    Parameters
    ----------
    log_intensity : (T, H, W) array of real numbers
        Log intensity ``L = log(I + eps)`` of each pixel at each sample, the
        same values the simulator used (for tsmsim:
        :func:`tsmsim.sensor.log_intensity` of the frames rendered at the
        run's render times).
    times : (T,) array of real numbers
        Sample times in seconds, strictly increasing.
    contrast_pos, contrast_neg : float or (H, W) array
        Thresholds ``C+`` and ``C-`` in log units, ``> 0``; per-pixel arrays
        model threshold mismatch (for tsmsim, ``PixelModel.threshold_pos``
        and ``threshold_neg`` of a model built with the run's seed).
    reference : (H, W) array, optional
        Reference levels of a reset at ``times[0]``, log units; default
        ``L[0]``. Not with ``continue_from``.
    refractory : float
        Refractory period in seconds, ``>= 0``.
    leak_rate : float
        Hz, ``>= 0``.
    continue_from : ThresholdCrossings, optional
        The result of the previous run of samples, whose last sample is
        ``times[0]``: its reset, counts and last event times carry on.

    Returns
    -------
    ThresholdCrossings
        Counts ``on``, ``off`` (H, W) and the state after the last sample.
    """
    log_values = _real_array(log_intensity, "log_intensity", ndim=3, shape_text="(T, H, W)")
    _require_finite(log_values, "log_intensity")
    n_samples, height, width = log_values.shape
    if n_samples == 0:
        raise ValueError(f"log_intensity must hold at least one sample, got shape {log_values.shape}")
    shape = (height, width)
    sample_times = _sample_times(times, n_samples, "times")
    c_pos = _thresholds(contrast_pos, "contrast_pos", shape)
    c_neg = _thresholds(contrast_neg, "contrast_neg", shape)
    refractory = _non_negative(refractory, "refractory", "seconds")
    leak_rate = _non_negative(leak_rate, "leak_rate", "Hz")
    if continue_from is not None:
        if reference is not None:
            raise ValueError("give reference (a reset at times[0]) or continue_from (no reset), not both")
        base = _state_map(continue_from.reset_level, "continue_from.reset_level", shape)
        n_on = _state_map(continue_from.crossings_on, "continue_from.crossings_on", shape).astype(np.int64)
        n_off = _state_map(continue_from.crossings_off, "continue_from.crossings_off", shape).astype(np.int64)
        t_last = _state_map(continue_from.last_event_time, "continue_from.last_event_time", shape)
        t_reset = float(continue_from.reset_time)
    else:
        base = log_values[0].astype(np.float64).ravel() if reference is None else _state_map(reference, "reference",
                                                                                            shape)
        _require_finite(base, "reference")
        n_on = np.zeros(height * width, np.int64)
        n_off = np.zeros(height * width, np.int64)
        t_last = np.full(height * width, -np.inf)
        t_reset = float(sample_times[0])
    c_pos, c_neg = c_pos.ravel(), c_neg.ravel()
    on = np.zeros(height * width, np.int64)
    off = np.zeros(height * width, np.int64)
    values = log_values.reshape(n_samples, -1)
    for k in range(n_samples - 1):  # one vectorised pass per sample interval
        t_prev, t_now = float(sample_times[k]), float(sample_times[k + 1])
        l0 = values[k].astype(np.float64) + c_pos * (leak_rate * (t_prev - t_reset))
        l1 = values[k + 1].astype(np.float64) + c_pos * (leak_rate * (t_now - t_reset))
        rising = l1 > l0
        direction = np.where(rising, 1.0, -1.0)
        level = _level(base, n_on + rising, n_off + ~rising, c_pos, c_neg)
        active = np.flatnonzero((l1 != l0) & ((level - l1) * direction <= 0))
        if active.size:
            _cross_interval(active, l0, l1, base, n_on, n_off, c_pos, c_neg, t_last, rising, t_prev, t_now,
                            refractory, on, off)
    t_end = float(sample_times[-1])
    reference_now = _level(base, n_on, n_off, c_pos, c_neg) - c_pos * (leak_rate * (t_end - t_reset))
    return ThresholdCrossings(on.reshape(shape), off.reshape(shape), reference_now.reshape(shape),
                              t_last.reshape(shape), base.reshape(shape), n_on.reshape(shape),
                              n_off.reshape(shape), t_reset)


def _level(base, n_on, n_off, c_pos, c_neg):
    """``L0 + n_on * C+ - n_off * C-`` written as the pixel model writes it (one rounding when C+ == C-)."""
    return base + ((n_on - n_off) * c_pos + n_off * (c_pos - c_neg))


def _cross_interval(active, l0, l1, base, n_on, n_off, c_pos, c_neg, t_last, rising, t_prev, t_now, refractory,
                    on, off) -> None:
    """Walk the crossings of the ``active`` pixels over one interval, all pixels at once, updating in place.

    Each loop turn takes every still-crossing pixel one level further, so
    the loop runs as many times as the largest number of crossings of one
    pixel in the interval.
    """
    t_first = np.nextafter(t_prev, np.inf)
    l0a, l1a, risa = l0[active], l1[active], rising[active]
    basea, ona, offa, cpa, cna = base[active], n_on[active], n_off[active], c_pos[active], c_neg[active]
    dira = np.where(risa, 1.0, -1.0)
    t_lasta = t_last[active]
    time_per_log = (t_now - t_prev) / (l1a - l0a)
    emitted = np.zeros(active.size, np.int64)
    alive = np.ones(active.size, bool)
    while alive.any():
        level = _level(basea, ona + risa, offa + ~risa, cpa, cna)
        crossed = alive & ((level - l1a) * dira <= 0)
        crossing_t = np.minimum(np.maximum(t_prev + (level - l0a) * time_per_log, t_first), t_now)
        keep = crossed & (crossing_t - t_lasta >= refractory)
        emitted += keep
        t_lasta = np.where(keep, crossing_t, t_lasta)
        ona = ona + (crossed & risa)
        offa = offa + (crossed & ~risa)
        alive = crossed
    n_on[active] = ona
    n_off[active] = offa
    t_last[active] = t_lasta
    on[active[risa]] += emitted[risa]
    off[active[~risa]] += emitted[~risa]


def event_counts(events, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """ON and OFF event counts of each pixel.

    Parameters
    ----------
    events : events
        Anything with ``x``, ``y``, ``t``, ``p`` columns: a
        :class:`tsmsim.events.Events`, an object with those attributes, a
        mapping with those keys or a structured array with those fields.
    shape : (int, int)
        Sensor ``(height, width)`` in pixels.

    Returns
    -------
    on, off : (H, W) int64
        Events with ``p = +1`` and ``p = -1`` at each pixel.

    Raises
    ------
    ValueError
        For an event off the sensor or a polarity other than +1 or -1,
        naming its index.
    """
    height, width = _shape(shape)
    x, y, _, p = _event_columns(events)
    _require_on_sensor(x, y, width, height)
    bad = (p != 1) & (p != -1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"events.p must be +1 or -1, got {p[i].item()!r} at index {i} "
                         f"(for 0/1 polarities pass p = 2 * p - 1)")
    flat = y * width + x
    on = np.bincount(flat[p > 0], minlength=height * width).reshape(height, width)
    off = np.bincount(flat[p < 0], minlength=height * width).reshape(height, width)
    return on.astype(np.int64), off.astype(np.int64)


def check_event_counts(
    events,
    log_intensity,
    times,
    *,
    contrast_pos,
    contrast_neg,
    reference=None,
    refractory: float = 0.0,
    leak_rate: float = 0.0,
    tolerance: float = 0,
) -> LawResult:
    """Law: each pixel's ON and OFF event counts equal its threshold crossings.

    Counts the events of each pixel and polarity and compares them with
    :func:`threshold_crossings` of the same samples (see there for the rule
    and the parameters). For a sensor without shot noise that uses exactly
    these samples the law is exact: ``tolerance = 0`` events. Every event
    counts, so events outside ``(times[0], times[-1]]``, which no sample
    explains, make the law fail at their pixel.

    Threshold mismatch: pass the sensor's per-pixel thresholds as ``(H, W)``
    arrays. Then the law says that no event is lost or duplicated because
    thresholds differ between pixels. A simulator that redraws thresholds
    per sample has no per-pixel thresholds for which the law holds (on slow
    ramps it loses events).

    Parameters
    ----------
    events : events
        ``x``, ``y``, ``t`` (s), ``p`` (+1/-1) columns (see :func:`event_counts`).
    log_intensity, times, contrast_pos, contrast_neg, reference, refractory, leak_rate
        As for :func:`threshold_crossings`.
    tolerance : float
        Largest allowed ``|events - crossings|`` of one pixel and polarity,
        ``>= 0``.

    Returns
    -------
    LawResult
        ``figure``: the largest count difference (events); ``where``: its
        pixel ``(x, y)``.
    """
    tolerance = _non_negative(tolerance, "tolerance", "events")
    log_values = _real_array(log_intensity, "log_intensity", ndim=3, shape_text="(T, H, W)")
    expected = threshold_crossings(log_values, times, contrast_pos=contrast_pos, contrast_neg=contrast_neg,
                                   reference=reference, refractory=refractory, leak_rate=leak_rate)
    shape = log_values.shape[1:]
    on, off = event_counts(events, shape)
    _, _, t, _ = _event_columns(events)
    sample_times = np.asarray(times, np.float64)
    outside = int(np.count_nonzero(~((t > sample_times[0]) & (t <= sample_times[-1]))))
    diff = np.stack([on - expected.on, off - expected.off])  # (2, H, W)
    worst = int(np.argmax(np.abs(diff)))
    polarity, y, x = (int(i) for i in np.unravel_index(worst, diff.shape))
    figure = int(abs(diff[polarity, y, x]))
    passed = figure <= tolerance
    n_bad = int(np.count_nonzero(np.abs(diff).max(axis=0) > tolerance))
    name = ("ON", "OFF")[polarity]
    got, want = (on, off)[polarity][y, x], (expected.on, expected.off)[polarity][y, x]
    summary = (f"{len(t)} events, {expected.total} threshold crossings predicted over "
               f"({float(sample_times[0])!r}, {float(sample_times[-1])!r}] s")
    if passed:
        message = f"event counts hold: largest difference {figure} <= tolerance {tolerance:g} events; {summary}"
    else:
        message = (f"event counts differ from the threshold crossings at {n_bad} pixel(s); worst at "
                   f"(x={x}, y={y}), {name}: {got} events, expected {want} (difference {figure} > tolerance "
                   f"{tolerance:g}); {summary}")
        if outside:
            message += f"; {outside} event(s) lie outside the sampled interval"
    return LawResult("event counts", float(figure), tolerance, passed, message, None if figure == 0 else (x, y))


def check_refractory_gap(events, refractory: float) -> LawResult:
    """Law: consecutive events of one pixel are at least ``refractory`` seconds apart.

    Sorts the events by pixel, then time (a stable lexsort) and takes the
    gaps ``t[i+1] - t[i]`` between neighbours of one pixel, of either
    polarity (the refractory period follows any emitted event; in tsmsim
    shot-noise events obey it too). Passes when the smallest gap is
    ``>= refractory``; the gap is computed as the simulator compares it, so
    a gap of exactly ``refractory`` passes.

    Parameters
    ----------
    events : events
        ``x``, ``y``, ``t`` (s), ``p`` columns (see :func:`event_counts`), in
        any order.
    refractory : float
        Refractory period in seconds, ``>= 0``.

    Returns
    -------
    LawResult
        ``figure``: the smallest gap in seconds (``inf`` if no pixel fired
        twice); ``where``: the pixel ``(x, y)``.
    """
    refractory = _non_negative(refractory, "refractory", "seconds")
    x, y, t, _ = _event_columns(events)
    order = np.lexsort((t, x, y))
    xs, ys, ts = x[order], y[order], t[order]
    same = (xs[1:] == xs[:-1]) & (ys[1:] == ys[:-1])
    gaps = np.where(same, ts[1:] - ts[:-1], np.inf)
    if not np.any(same):
        return LawResult("refractory gap", float("inf"), refractory, True,
                         f"refractory gap holds: no pixel fired twice among {len(t)} events "
                         f"(refractory {refractory:g} s)")
    i = int(np.argmin(gaps))
    gap = float(gaps[i])
    px, py = int(xs[i]), int(ys[i])
    n_short = int(np.count_nonzero(gaps < refractory))
    if gap >= refractory:
        message = (f"refractory gap holds: smallest gap {gap:.9g} s >= {refractory:g} s, at pixel "
                   f"(x={px}, y={py}), over {len(t)} events")
        return LawResult("refractory gap", gap, refractory, True, message, (px, py))
    message = (f"refractory gap broken {n_short} time(s); smallest gap {gap:.9g} s < refractory {refractory:g} s "
               f"at pixel (x={px}, y={py}), between events at t={ts[i].item()!r} s and t={ts[i + 1].item()!r} s "
               f"(indices {int(order[i])} and {int(order[i + 1])})")
    return LawResult("refractory gap", gap, refractory, False, message, (px, py))


def check_event_stream(events, *, shape: tuple[int, int] | None = None, t_start: float | None = None,
                       t_end: float | None = None) -> LawResult:
    """Law: a well-formed event stream.

    Timestamps finite and non-decreasing, polarities exactly -1 or +1,
    coordinates integers on the sensor (when ``shape`` is given) and times
    in ``(t_start, t_end]`` (each bound when given).

    Parameters
    ----------
    events : events
        ``x``, ``y``, ``t`` (s), ``p`` columns (see :func:`event_counts`).
    shape : (int, int), optional
        Sensor ``(height, width)`` in pixels.
    t_start, t_end : float, optional
        The window in seconds.

    Returns
    -------
    LawResult
        ``figure``: the number of bad events (each counted once per rule it
        breaks); ``bound`` 0; ``where``: ``(index,)`` of the first bad event.
    """
    x, y, t, p = _event_columns(events, validate=False)
    rules: list[tuple[str, np.ndarray]] = []
    finite = np.isfinite(t)
    rules.append(("non-finite timestamp", ~finite))
    back = np.zeros(t.shape, bool)
    back[1:] = t[1:] < t[:-1]
    rules.append(("timestamp earlier than the previous event's", back))
    rules.append(("polarity not -1 or +1", ~((p == 1) | (p == -1))))
    for name, values in (("x", x), ("y", y)):
        rules.append((f"{name} not an integer", ~np.isfinite(values) | (values != np.round(values))))
    if shape is not None:
        height, width = _shape(shape)
        rules.append((f"x outside [0, {width})", (x < 0) | (x >= width)))
        rules.append((f"y outside [0, {height})", (y < 0) | (y >= height)))
    if t_start is not None:
        rules.append((f"time <= t_start={t_start!r} s", finite & (t <= t_start)))
    if t_end is not None:
        rules.append((f"time > t_end={t_end!r} s", finite & (t > t_end)))
    counts = [(name, int(np.count_nonzero(bad)), bad) for name, bad in rules]
    total = sum(c for _, c, _ in counts)
    if total == 0:
        return LawResult("event stream", 0.0, 0.0, True, f"event stream well formed: {len(t)} events")
    first = min(int(np.argmax(bad)) for _, c, bad in counts if c)
    broken = "; ".join(f"{c} x {name}" for name, c, _ in counts if c)
    what = [name for name, c, bad in counts if c and bad[first]]
    message = (f"event stream malformed: {broken}; first at event {first} (x={x[first].item():g}, y={y[first].item():g}, "
               f"t={t[first].item()!r}, p={p[first].item():g}): {', '.join(what)}")
    return LawResult("event stream", float(total), 0.0, False, message, (first,))


def integrate_flow(velocity, times, *, t_start: float, t_end: float, velocity_mask=None,
                   substeps: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Displacement of the point at each pixel centre at ``t_start``, moving with the velocity field.

    Solves ``dp/dt = v(p, t)``, ``p(t_start) = (x, y)`` for every pixel at
    once, where ``v`` is bilinear in space within each map and linear in time
    between consecutive maps. Scheme: classic fourth-order Runge-Kutta with
    ``substeps`` equal steps between consecutive nodes, the nodes being
    ``t_start``, the map times inside ``(t_start, t_end)`` and ``t_end``.

    Accuracy: the Runge-Kutta error is ``O(h^4)`` in the step ``h``; the
    linear time interpolation adds ``~ dt^2 / 12 * |d2v/dt2|`` per unit time
    for maps ``dt`` apart and the bilinear sampling ``~ |d2v/dx2| / 8`` px/s
    (exact for affine velocity fields: translations, rotations, zooms).
    Near a motion boundary the four pixels around a point can belong to
    different surfaces, whose velocities bilinear sampling mixes; mask such
    pixels out with ``velocity_mask``.

    Parameters
    ----------
    velocity : (K, H, W, 2) array
        Velocity maps in px/s, ``[..., 0]`` along x, at ``times``.
    times : (K,) array
        Times of the maps in seconds, strictly increasing, with
        ``times[0] <= t_start`` and ``times[-1] >= t_end``.
    t_start, t_end : float
        The interval in seconds, ``t_start < t_end``.
    velocity_mask : (K, H, W) bool array, optional
        Where each map is valid; default everywhere.
    substeps : int
        Runge-Kutta steps per interval between nodes, ``>= 1``.

    Returns
    -------
    displacement : (H, W, 2) float64
        ``p(t_end) - p(t_start)`` in px.
    valid : (H, W) bool
        True where the trajectory stayed inside the frame (``0 <= x <= W-1``,
        ``0 <= y <= H-1``) and every velocity it sampled came from valid
        pixels (all four bilinear neighbours, in both maps around the time).
    """
    vel = _real_array(velocity, "velocity", ndim=4, shape_text="(K, H, W, 2)")
    if vel.shape[-1] != 2:
        raise ValueError(f"velocity must have shape (K, H, W, 2), got {vel.shape}")
    _require_finite(vel, "velocity")
    n_maps, height, width, _ = vel.shape
    map_times = _sample_times(times, n_maps, "times")
    mask = _mask(velocity_mask, "velocity_mask", vel.shape[:3])
    t_start, t_end = _finite(t_start, "t_start"), _finite(t_end, "t_end")
    if not t_end > t_start:
        raise ValueError(f"t_end must be later than t_start, got t_start={t_start!r} s, t_end={t_end!r} s")
    if n_maps < 2 or not (map_times[0] <= t_start and map_times[-1] >= t_end):
        span = f"[{map_times[0].item()!r}, {map_times[-1].item()!r}] s" if n_maps else "nothing"
        raise ValueError(f"velocity maps must cover [t_start, t_end] = [{t_start!r}, {t_end!r}] s with at least "
                         f"2 maps, got {n_maps} map(s) covering {span}")
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise ValueError(f"substeps must be an int >= 1, got {substeps!r}")
    inner = map_times[(map_times > t_start) & (map_times < t_end)]
    nodes = np.concatenate([[t_start], inner, [t_end]])
    ys, xs = np.mgrid[0:height, 0:width].astype(np.float64)
    start = np.stack([xs.ravel(), ys.ravel()], axis=-1)
    field = _Field(vel.astype(np.float64, copy=False), mask, map_times)
    p = start.copy()
    valid = np.ones(height * width, bool)
    for a, b in zip(nodes[:-1], nodes[1:]):
        h = (b - a) / substeps
        for s in range(substeps):
            t = a + s * h
            k1 = field.sample(p, t, valid)
            k2 = field.sample(p + 0.5 * h * k1, t + 0.5 * h, valid)
            k3 = field.sample(p + 0.5 * h * k2, t + 0.5 * h, valid)
            k4 = field.sample(p + h * k3, t + h if s < substeps - 1 else b, valid)
            p = p + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    displacement = (p - start).reshape(height, width, 2)
    return displacement, valid.reshape(height, width)


class _Field:
    """Velocity maps sampled bilinearly in space and linearly in time; samples outside or masked clear ``valid``."""

    def __init__(self, velocity: np.ndarray, mask: np.ndarray, times: np.ndarray) -> None:
        self.velocity, self.mask, self.times = velocity, mask, times
        self.n_maps, self.height, self.width = mask.shape

    def _bilinear(self, k: int, p: np.ndarray, valid: np.ndarray) -> np.ndarray:
        h, w = self.height, self.width
        x, y = p[:, 0], p[:, 1]
        valid &= (x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)
        x0 = np.clip(np.floor(x), 0, max(w - 2, 0)).astype(np.int64)
        y0 = np.clip(np.floor(y), 0, max(h - 2, 0)).astype(np.int64)
        x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
        fx = np.clip(x - x0, 0.0, 1.0)[:, None]
        fy = np.clip(y - y0, 0.0, 1.0)[:, None]
        v, m = self.velocity[k], self.mask[k]
        valid &= m[y0, x0] & m[y0, x1] & m[y1, x0] & m[y1, x1]
        top = v[y0, x0] * (1 - fx) + v[y0, x1] * fx
        bottom = v[y1, x0] * (1 - fx) + v[y1, x1] * fx
        return top * (1 - fy) + bottom * fy

    def sample(self, p: np.ndarray, t: float, valid: np.ndarray) -> np.ndarray:
        k = int(np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, self.n_maps - 2))
        t0, t1 = self.times[k], self.times[k + 1]
        weight = min(max((t - t0) / (t1 - t0), 0.0), 1.0)
        return (1 - weight) * self._bilinear(k, p, valid) + weight * self._bilinear(k + 1, p, valid)


def check_flow_integrates(
    velocity,
    times,
    displacement,
    *,
    t_start: float,
    t_end: float,
    velocity_mask=None,
    displacement_mask=None,
    tolerance: float = 0.01,
    substeps: int = 4,
) -> LawResult:
    """Law: ground-truth velocity integrates, along each point's trajectory, to the ground-truth displacement.

    Integrates ``velocity`` from each pixel centre over ``(t_start, t_end]``
    with :func:`integrate_flow` (RK4 along the trajectory, bilinear in space,
    linear in time; see there for the error terms) and compares it with
    ``displacement`` wherever both are valid. For tsmsim, the maps come from
    :func:`tsmsim.groundtruth.compute_ground_truth` (velocity at ``times``,
    displacement over ``(t_start, t_end)``). With maps 1 ms apart the
    scheme's own error stayed below 2e-4 px on tsmsim's motions
    (translations, rotations, zooms, keyframed splines, planes in
    perspective), far below the default tolerance.

    Parameters
    ----------
    velocity : (K, H, W, 2) array
        Velocity maps in px/s at ``times`` (s), covering ``[t_start, t_end]``.
    times : (K,) array
        Map times in seconds, strictly increasing.
    displacement : (H, W, 2) array
        Displacement in px over ``(t_start, t_end]`` of the point seen at each
        pixel at ``t_start``.
    t_start, t_end : float
        The interval in seconds.
    velocity_mask : (K, H, W) bool array, optional
        Where each velocity map is valid.
    displacement_mask : (H, W) bool array, optional
        Where ``displacement`` is valid.
    tolerance : float
        Largest allowed error ``|integrated - displacement|`` in px, ``>= 0``.
    substeps : int
        Runge-Kutta steps between nodes, ``>= 1``.

    Returns
    -------
    LawResult
        ``figure``: the largest error in px over the pixels compared;
        ``where``: its pixel ``(x, y)``. Fails when no pixel can be compared.
    """
    tolerance = _non_negative(tolerance, "tolerance", "px")
    disp = _real_array(displacement, "displacement", ndim=3, shape_text="(H, W, 2)")
    integrated, valid = integrate_flow(velocity, times, t_start=t_start, t_end=t_end,
                                       velocity_mask=velocity_mask, substeps=substeps)
    if disp.shape != integrated.shape:
        raise ValueError(f"displacement must have shape {integrated.shape} (H, W, 2) like the velocity maps, "
                         f"got {disp.shape}")
    compared = valid & _mask(displacement_mask, "displacement_mask", disp.shape[:2]) & np.isfinite(disp).all(-1)
    n = int(np.count_nonzero(compared))
    interval = f"over ({float(t_start)!r}, {float(t_end)!r}] s"
    if n == 0:
        return LawResult("flow integrates", float("nan"), tolerance, False,
                         f"flow integration law checked nothing: no pixel has a valid trajectory and a valid "
                         f"displacement {interval}")
    error = np.where(compared, np.hypot(*(integrated - disp).transpose(2, 0, 1)), -np.inf)
    y, x = np.unravel_index(int(np.argmax(error)), error.shape)
    figure = float(error[y, x])
    passed = figure <= tolerance
    detail = (f"largest error {figure:.3g} px at (x={x}, y={y}): integrated ({integrated[y, x, 0]:.4f}, "
              f"{integrated[y, x, 1]:.4f}) px, displacement ({disp[y, x, 0]:.4f}, {disp[y, x, 1]:.4f}) px, "
              f"{interval}, {n} pixels compared")
    if passed:
        message = f"flow integrates to the displacement: {detail} (<= tolerance {tolerance:g} px)"
    else:
        n_bad = int(np.count_nonzero(error > tolerance))
        message = (f"flow does not integrate to the displacement at {n_bad} pixel(s): {detail} "
                   f"(> tolerance {tolerance:g} px)")
    return LawResult("flow integrates", figure, tolerance, passed, message, (int(x), int(y)))


# --- input checks -------------------------------------------------------------------------------------------


def _event_columns(events, validate: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(x, y, t, p)`` as 1-D arrays (x, y int64 when validated, t float64) from any event container."""
    columns = []
    for name in ("x", "y", "t", "p"):
        if isinstance(events, Mapping):
            if name not in events:
                raise TypeError(f"events must have columns x, y, t, p; the mapping has no key {name!r}")
            value = events[name]
        elif isinstance(events, np.ndarray) and events.dtype.names is not None:
            if name not in events.dtype.names:
                raise TypeError(f"events must have columns x, y, t, p; the structured array has no field {name!r}")
            value = events[name]
        elif hasattr(events, name):
            value = getattr(events, name)
        else:
            raise TypeError(f"events must have columns x, y, t, p (attributes, keys or fields), "
                            f"got {type(events).__name__} without {name!r}")
        value = np.asarray(value)
        if value.ndim != 1:
            raise ValueError(f"events.{name} must be a 1-D array, got shape {value.shape}")
        if value.dtype == bool or not (np.issubdtype(value.dtype, np.integer)
                                       or np.issubdtype(value.dtype, np.floating)):
            raise TypeError(f"events.{name} must hold real numbers, got dtype {value.dtype}")
        columns.append(value)
    n = columns[2].shape[0]
    for name, value in zip("xytp", columns):
        if value.shape[0] != n:
            raise ValueError(f"events.{name} has length {value.shape[0]}, expected {n} (the length of events.t)")
    x, y, t, p = columns
    t = t.astype(np.float64, copy=False)
    if not validate:
        return x.astype(np.float64), y.astype(np.float64), t, p.astype(np.float64)
    for name, value in (("x", x), ("y", y)):
        if not np.issubdtype(value.dtype, np.integer):
            if not (np.isfinite(value).all() and (value == np.round(value)).all()):
                bad = int(np.flatnonzero(~np.isfinite(value) | (value != np.round(value)))[0])
                raise ValueError(f"events.{name} must hold integer pixel coordinates, got {value[bad].item()!r} "
                                 f"at index {bad}")
    return x.astype(np.int64), y.astype(np.int64), t, p


def _require_on_sensor(x: np.ndarray, y: np.ndarray, width: int, height: int) -> None:
    bad = (x < 0) | (x >= width) | (y < 0) | (y >= height)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"event {i} at (x={x[i]}, y={y[i]}) lies outside the {width} x {height} sensor")


def _shape(shape) -> tuple[int, int]:
    try:
        height, width = (int(v) for v in shape)
    except (TypeError, ValueError):
        raise ValueError(f"shape must be (height, width) in pixels, got {shape!r}") from None
    if height < 1 or width < 1:
        raise ValueError(f"shape must be (height, width) with both >= 1 px, got {shape!r}")
    return height, width


def _real_array(value, name: str, *, ndim: int, shape_text: str) -> np.ndarray:
    array = np.asarray(value)
    if array.dtype == bool or not (np.issubdtype(array.dtype, np.integer) or np.issubdtype(array.dtype, np.floating)):
        raise TypeError(f"{name} must hold real numbers, got dtype {array.dtype}")
    if array.ndim != ndim:
        raise ValueError(f"{name} must have shape {shape_text}, got shape {array.shape}")
    return array


def _require_finite(array: np.ndarray, name: str) -> None:
    if array.size and not np.isfinite(array).all():
        index = tuple(int(i) for i in np.argwhere(~np.isfinite(array))[0])
        raise ValueError(f"{name} must be finite, got {array[index].item()!r} at index {index}")


def _state_map(value, name: str, shape: tuple[int, int]) -> np.ndarray:
    """A per-pixel state ``(H, W)`` as a flat float64 copy."""
    array = _real_array(value, name, ndim=2, shape_text=f"{shape} (H, W)")
    if array.shape != shape:
        raise ValueError(f"{name} must have the sensor shape {shape} (H, W), got {array.shape}")
    return array.astype(np.float64).ravel()


def _sample_times(times, n: int, name: str) -> np.ndarray:
    array = _real_array(times, name, ndim=1, shape_text=f"({n},)")
    if array.shape[0] != n:
        raise ValueError(f"{name} must have shape ({n},), one time per sample, got {array.shape}")
    array = array.astype(np.float64)
    _require_finite(array, name)
    if n > 1 and not (np.diff(array) > 0).all():
        i = int(np.flatnonzero(np.diff(array) <= 0)[0])
        raise ValueError(f"{name} must increase strictly, got {array[i + 1].item()!r} s after {array[i].item()!r} s "
                         f"at index {i + 1}")
    return array


def _thresholds(value, name: str, shape: tuple[int, int]) -> np.ndarray:
    array = np.asarray(value)
    if array.dtype == bool or not (np.issubdtype(array.dtype, np.integer) or np.issubdtype(array.dtype, np.floating)):
        raise TypeError(f"{name} must be a number or an (H, W) array of log units, got dtype {array.dtype}")
    if array.ndim == 0:
        array = np.full(shape, float(array))
    elif array.shape != shape:
        raise ValueError(f"{name} must be a number or have the sensor shape {shape} (H, W), got {array.shape}")
    array = array.astype(np.float64)
    if not (np.isfinite(array) & (array > 0)).all():
        y, x = np.argwhere(~(np.isfinite(array) & (array > 0)))[0]
        raise ValueError(f"{name} must be finite and > 0 log units, got {array[y, x].item()!r} at (x={x}, y={y})")
    return array


def _mask(value, name: str, shape: tuple[int, ...]) -> np.ndarray:
    if value is None:
        return np.ones(shape, bool)
    array = np.asarray(value)
    if array.dtype != bool:
        raise TypeError(f"{name} must be a bool array, got dtype {array.dtype}")
    if array.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {array.shape}")
    return array


def _finite(value, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not np.isfinite(value):
        raise ValueError(f"{name} must be a finite number of seconds, got {value!r}")
    return float(value)


def _non_negative(value, name: str, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not (np.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be a finite number >= 0 ({unit}), got {value!r}")
    return float(value)
