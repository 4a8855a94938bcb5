"""Levels of the pixel model at exact ties: a log intensity that returns exactly to a level reaches it.

The pixel model computes each level afresh from the log intensity at reset and
whole numbers of thresholds (tsmsim.sensor.pixel_model). These tests hold it to
the threshold rule evaluated independently here in exact rational arithmetic
(:class:`fractions.Fraction`) on the very float values the model receives:

- with thresholds, log intensities, times and leak rates that are dyadic
  rationals, float arithmetic is exact too, so every comparison, ties
  included, must come out as in the rational rule, also with ``C+ != C-``,
  leak and a refractory period;
- with any thresholds (the default 0.2 included), a log intensity that comes
  back exactly to its value at reset must reach the level there again, as it
  does in the rational rule.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from tsmsim.sensor import DEFAULT_CONTRAST_THRESHOLD, DEFAULT_LOG_EPS, PixelModel, SensorConfig

GRID = 2.0 ** -8  # log units: the dyadic grid of the exact cases (all their sums are exact in float64)
DT = 2.0 ** -6  # s between samples in the exact cases
AMBIGUOUS = 1e-9  # a comparison this close to a tie could go either way in float64 (log units or seconds)


def exact_rule(samples, times, c_pos, c_neg, refractory=0.0, leak_rate=0.0):
    """The threshold rule for one pixel, in rational arithmetic.

    The reference starts at ``samples[0]`` and moves by whole thresholds;
    between samples the log intensity, plus the leak drift
    ``C+ * leak_rate * (t - t0)`` against a fixed reference, is linear in
    time, and each level it reaches (a tie reaches it) gives one event at
    the time it is reached, emitted unless within ``refractory`` of the last
    emitted one.

    Returns
    -------
    per_interval : list of list of (Fraction, int)
        Emitted events ``(time, polarity)`` of each sample interval.
    margin : float
        The smallest distance of a level that did not tie from the sample
        it was compared with, or of a gap between events from the
        refractory period: where it is below ``AMBIGUOUS`` the float model
        may decide differently, and the case is not a fair test.
    """
    c_pos, c_neg = Fraction(c_pos), Fraction(c_neg)
    refractory, leak = Fraction(refractory), Fraction(leak_rate)
    t0 = Fraction(times[0])
    ref, t_last, margin, per_interval = Fraction(samples[0]), None, np.inf, []
    for k in range(len(samples) - 1):
        ta, tb = Fraction(times[k]), Fraction(times[k + 1])
        la = Fraction(samples[k]) + c_pos * leak * (ta - t0)
        lb = Fraction(samples[k + 1]) + c_pos * leak * (tb - t0)
        events = []
        if lb != la:
            polarity, step = (1, c_pos) if lb > la else (-1, -c_neg)
            while (ref + step - lb) * polarity <= 0:
                ref += step
                t = ta + (ref - la) / (lb - la) * (tb - ta)
                gap = None if t_last is None else t - t_last
                if gap is not None:  # crossing times are rounded in float64: even an exact tie is ambiguous
                    margin = min(margin, abs(float(gap - refractory)))
                if gap is None or gap >= refractory:
                    events.append((t, polarity))
                    t_last = t
            if ref + step != lb:
                margin = min(margin, abs(float(ref + step - lb)))
        per_interval.append(events)
    return per_interval, margin


def run_pixels(config: SensorConfig, times, paths) -> list[list[tuple[np.ndarray, np.ndarray]]]:
    """Drive a 1 x N sensor with one log-intensity path per pixel: ``(t, p)`` of each pixel and interval."""
    paths = np.asarray(paths, dtype=np.float64)
    model = PixelModel(height=1, width=paths.shape[0], config=config)
    model.reset_log(paths[None, :, 0], times[0])
    chunks = [model.step_log(paths[None, :, k], t) for k, t in enumerate(times[1:], start=1)]
    return [[(c.t[c.x == x], c.p[c.x == x]) for c in chunks] for x in range(paths.shape[0])]


def assert_matches_exact_rule(config: SensorConfig, times, paths, check_ambiguity: bool = True) -> None:
    got = run_pixels(config, times, paths)
    for x, path in enumerate(paths):
        expected, margin = exact_rule(path, times, config.contrast_threshold_pos, config.contrast_threshold_neg,
                                      config.refractory_period, config.leak_rate)
        if check_ambiguity:
            assert margin > AMBIGUOUS, "the exact case was built so that no comparison is near a tie"
        for k, ((t, p), want) in enumerate(zip(got[x], expected)):
            where = f"pixel {x}, interval {k} ({float(path[k])!r} -> {float(path[k + 1])!r})"
            assert p.tolist() == [polarity for _, polarity in want], where
            np.testing.assert_allclose(t, [float(time) for time, _ in want], rtol=0, atol=1e-12, err_msg=where)


@st.composite
def dyadic_returning_paths(draw, n_pixels: int = 3):
    """Thresholds on a 1/64 grid and per-pixel paths that go out and come back the same way.

    Each sample is ``base + a * C+ - b * C- + e / 256`` with small integers
    ``a``, ``b`` and ``e`` (mostly 0: samples on levels), and the path is
    followed by its reverse, so every value is visited again; all of it is
    exact in float64.
    """
    c_pos = draw(st.integers(2, 40)) / 64
    c_neg = c_pos if draw(st.booleans()) else draw(st.integers(2, 40)) / 64
    length = draw(st.integers(2, 8))
    paths = []
    for _ in range(n_pixels):
        base = draw(st.integers(-1800, 0)) * GRID
        out = [base]
        for _ in range(length - 1):
            a, b = draw(st.integers(0, 6)), draw(st.integers(0, 6))
            e = draw(st.sampled_from([0, 0, 0, 1, -1, 3, -5]))
            out.append(base + a * c_pos - b * c_neg + e * GRID)
        tail = out[-2::-1]
        paths.append(out + tail + draw(st.lists(st.sampled_from(out), max_size=4)))
    n_samples = min(len(p) for p in paths)
    return c_pos, c_neg, [p[:n_samples] for p in paths]


@given(dyadic_returning_paths())
def test_paths_returning_to_earlier_levels_give_the_exact_events(case):
    c_pos, c_neg, paths = case
    times = DT * np.arange(len(paths[0]))
    config = SensorConfig(contrast_threshold_pos=c_pos, contrast_threshold_neg=c_neg)
    assert_matches_exact_rule(config, times, paths, check_ambiguity=False)  # dyadic: every tie is exact


@given(
    case=dyadic_returning_paths(),
    leak_rate=st.sampled_from([0.0, 0.5, 4.0, 16.0]),
    refractory=st.sampled_from([0.0, 0.0043, 0.0123, 0.031]),
)
def test_leak_and_refractory_keep_the_exact_events(case, leak_rate, refractory):
    c_pos, c_neg, paths = case
    times = 1.0 + DT * np.arange(len(paths[0]))  # reset at t = 1 s: the leak drift counts from there
    config = SensorConfig(contrast_threshold_pos=c_pos, contrast_threshold_neg=c_neg,
                          leak_rate=leak_rate, refractory_period=refractory)
    # Levels and samples are exact, but crossing times are rounded: skip the rare gaps within 1e-9 s of the period.
    margins = [exact_rule(p, times, c_pos, c_neg, refractory, leak_rate)[1] for p in paths]
    assume(min(margins) > AMBIGUOUS or refractory == 0)
    assert_matches_exact_rule(config, times, paths, check_ambiguity=False)


def object_passing(background: float, objects, n_between: int) -> np.ndarray:
    """Intensity samples of a pixel that objects pass over: ``background -> object -> background`` for each.

    Each transition is sampled ``n_between`` times on the way, linearly in
    intensity; the last sample of each transition is exactly the next value.
    """
    values = [background]
    for obj in objects:
        for start, end in ((background, obj), (obj, background)):
            values += list(np.linspace(start, end, n_between + 2)[1:])
    return np.array(values)


def per_transition(counts, n_between: int) -> list[int]:
    per = n_between + 1
    return [int(sum(counts[i:i + per])) for i in range(0, len(counts), per)]


@pytest.mark.parametrize("n_between", [0, 1, 4, 9])
def test_an_object_passing_twice_over_the_background_gives_the_same_events_each_way(n_between):
    # A 0.2 object passes twice over a 0.8 background: log(0.801 / 0.201) = 1.3826 = 6.91 thresholds of
    # 0.2, so 6 OFF events as it arrives and 6 ON as it leaves, the 6th exactly at the background's level.
    intensity = object_passing(0.8, [0.2, 0.2], n_between)
    samples = np.log(intensity + DEFAULT_LOG_EPS)
    times = 1e-3 * np.arange(len(samples))
    expected, margin = exact_rule(samples, times, DEFAULT_CONTRAST_THRESHOLD, DEFAULT_CONTRAST_THRESHOLD)
    assert margin > AMBIGUOUS
    assert per_transition([len(e) for e in expected], n_between) == [6, 6, 6, 6]
    model = PixelModel(height=1, width=1)
    model.reset(np.full((1, 1), intensity[0]), times[0])
    events = [model.step(np.full((1, 1), value), t) for value, t in zip(intensity[1:], times[1:])]
    assert per_transition([len(e) for e in events], n_between) == [6, 6, 6, 6]
    assert [e.p.tolist() for e in events] == [[p for _, p in want] for want in expected]


@given(
    background=st.floats(0.05, 1.0),
    objects=st.lists(st.floats(0.0, 1.0), min_size=1, max_size=4),
    n_between=st.integers(0, 5),
    threshold=st.one_of(st.just(DEFAULT_CONTRAST_THRESHOLD), st.floats(0.05, 0.5)),
)
def test_returns_to_the_background_reach_its_level_for_any_threshold(background, objects, n_between, threshold):
    # Not dyadic: only the returns to the background are exact ties (net count 0, level = log at reset);
    # cases where another level falls within rounding of a sample are left out.
    intensity = np.stack([object_passing(background, objects, n_between),
                          object_passing(background, objects[::-1], n_between)])
    samples = np.log(intensity + DEFAULT_LOG_EPS)
    times = 1e-3 * np.arange(samples.shape[1])
    margins = [exact_rule(p, times, threshold, threshold)[1] for p in samples]
    assume(min(margins) > AMBIGUOUS)
    config = SensorConfig(contrast_threshold_pos=threshold, contrast_threshold_neg=threshold)
    assert_matches_exact_rule(config, times, samples)
