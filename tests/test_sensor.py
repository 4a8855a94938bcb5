"""Laws of the ESIM-like pixel model (tsmsim.sensor.pixel_model)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tsmsim.events import Events
from tsmsim.sensor import MINIMUM_THRESHOLD, PixelModel, SensorConfig, log_intensity

TIME_TOLERANCE = 1e-9  # s, analytic crossing times vs the model's


def reference_crossings(knot_times, knot_values, c_pos, c_neg):
    """Events of one pixel whose log intensity is piecewise linear through the knots.

    A plain Python walk over the few crossings: the reference starts at the
    first knot; on each segment, every level ``ref + C+`` (rising) or
    ``ref - C-`` (falling) that the segment reaches gives one event at the
    time the line reaches it, and becomes the reference. Levels are the
    model's, ``L0 + n_on * C+ - n_off * C-`` written as it writes them, so a
    knot exactly on a level (within rounding of the exact one) is decided
    the same way; tests/test_pixel_model_levels.py checks exact ties with
    exact arithmetic.
    """
    base, n_on, n_off = knot_values[0], 0, 0

    def level(on, off):
        return base + ((on - off) * c_pos + off * (c_pos - c_neg))

    events = []
    for (t0, l0), (t1, l1) in zip(zip(knot_times, knot_values), zip(knot_times[1:], knot_values[1:])):
        while l1 > l0 and level(n_on + 1, n_off) <= l1:
            n_on += 1
            events.append((t0 + (level(n_on, n_off) - l0) / (l1 - l0) * (t1 - t0), 1))
        while l1 < l0 and level(n_on, n_off + 1) >= l1:
            n_off += 1
            events.append((t0 + (level(n_on, n_off) - l0) / (l1 - l0) * (t1 - t0), -1))
    return events


def pixel_events(events: Events, x: int, y: int) -> tuple[np.ndarray, np.ndarray]:
    keep = (events.x == x) & (events.y == y)
    return events.t[keep], events.p[keep]


def run_log_samples(model: PixelModel, times, log_images) -> Events:
    """Reset at the first sample, step through the others, join the chunks."""
    model.reset_log(log_images[0], times[0])
    chunks = [model.step_log(image, t) for t, image in zip(times[1:], log_images[1:])]
    return Events.concatenate(chunks, width=model.shape[1], height=model.shape[0])


def smooth_texture(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    """A periodic random texture in [0.05, 1] made of a few low sinusoids."""
    yy, xx = np.mgrid[0:height, 0:width]
    image = np.zeros((height, width))
    for _ in range(4):
        fx, fy = rng.integers(1, 4, size=2)
        phase = rng.uniform(0, 2 * np.pi)
        image += np.cos(2 * np.pi * (fx * xx / width + fy * yy / height) + phase)
    return 0.05 + 0.95 * (image - image.min()) / (image.max() - image.min())


def moving_texture_run(config: SensorConfig, seed: int, n_steps: int = 12) -> Events:
    texture = smooth_texture(np.random.default_rng(123), 24, 32)
    model = PixelModel(height=24, width=32, config=config, seed=seed)
    model.reset(texture, 0.0)
    chunks = [model.step(np.roll(texture, k, axis=1), 1e-3 * k) for k in range(1, n_steps + 1)]
    return Events.concatenate(chunks, width=32, height=24)


def test_static_scene_emits_no_events():
    texture = smooth_texture(np.random.default_rng(0), 20, 30)
    config = SensorConfig(threshold_mismatch=0.05, refractory_period=1e-4)
    model = PixelModel(height=20, width=30, config=config, seed=1)
    model.reset(texture, 0.0)
    counts = [len(model.step(texture, 1e-3 * k)) for k in range(1, 50)]
    assert counts == [0] * 49


def test_ramp_example_matches_hand_computed_times():
    # L: 0 -> 1 over [0, 1] s, then 1 -> 0.4 over [1, 2] s, C = 0.25 (exact in binary).
    model = PixelModel(height=1, width=1, config=SensorConfig(contrast_threshold_pos=0.25, contrast_threshold_neg=0.25))
    events = run_log_samples(model, [0.0, 1.0, 2.0], [np.full((1, 1), v) for v in (0.0, 1.0, 0.4)])
    expected_t = [0.25, 0.5, 0.75, 1.0, 1 + 0.25 / 0.6, 1 + 0.5 / 0.6]
    np.testing.assert_allclose(events.t, expected_t, rtol=0, atol=TIME_TOLERANCE)
    assert events.p.tolist() == [1, 1, 1, 1, -1, -1]


@st.composite
def piecewise_linear_ramps(draw, n_pixels: int = 3):
    """Knot times, per-pixel knot values, thresholds and extra sample fractions."""
    n_knots = draw(st.integers(2, 6))
    durations = draw(st.lists(st.floats(1e-3, 0.5), min_size=n_knots - 1, max_size=n_knots - 1))
    knot_times = np.concatenate([[0.0], np.cumsum(durations)])
    increment = st.one_of(
        st.just(0.0),
        st.tuples(st.sampled_from([-1.0, 1.0]), st.floats(1e-3, 1.5)).map(lambda sm: sm[0] * sm[1]),
    )
    values = []
    for _ in range(n_pixels):
        start = draw(st.floats(-4.0, 0.0))
        steps = draw(st.lists(increment, min_size=n_knots - 1, max_size=n_knots - 1))
        values.append(np.concatenate([[start], start + np.cumsum(steps)]))
    c_pos = draw(st.floats(0.05, 0.5))
    c_neg = draw(st.floats(0.05, 0.5))
    extra = draw(st.lists(
        st.lists(st.floats(0.01, 0.99), max_size=3), min_size=n_knots - 1, max_size=n_knots - 1
    ))
    return knot_times, np.array(values), c_pos, c_neg, extra


@given(piecewise_linear_ramps())
def test_counts_and_times_equal_analytic_crossings(ramps):
    knot_times, knot_values, c_pos, c_neg, extra = ramps
    n_pixels = knot_values.shape[0]
    # Sample at every knot and at extra times inside segments, on the lines between knots.
    times, columns = [knot_times[0]], [knot_values[:, 0]]
    for k in range(len(knot_times) - 1):
        t0, t1 = knot_times[k], knot_times[k + 1]
        for fraction in sorted(set(extra[k])):
            if not times[-1] < t0 + fraction * (t1 - t0) < t1:
                continue  # two fractions a rounding unit apart give the same time: one sample
            times.append(t0 + fraction * (t1 - t0))
            columns.append(knot_values[:, k] + fraction * (knot_values[:, k + 1] - knot_values[:, k]))
        times.append(t1)
        columns.append(knot_values[:, k + 1])
    config = SensorConfig(contrast_threshold_pos=c_pos, contrast_threshold_neg=c_neg)
    model = PixelModel(height=1, width=n_pixels, config=config)
    events = run_log_samples(model, times, [c.reshape(1, n_pixels) for c in columns])
    for x in range(n_pixels):
        expected = reference_crossings(list(knot_times), list(knot_values[x]), c_pos, c_neg)
        t, p = pixel_events(events, x, 0)
        assert len(t) == len(expected)
        assert p.tolist() == [e[1] for e in expected]
        np.testing.assert_allclose(t, [e[0] for e in expected], rtol=0, atol=TIME_TOLERANCE)


@given(
    seed=st.integers(0, 2**31),
    contrast=st.floats(0.1, 0.4),
    mismatch=st.floats(0.01, 0.1),
    n_samples=st.integers(2, 400),
    sign=st.sampled_from([-1.0, 1.0]),
)
def test_threshold_mismatch_never_loses_events_on_slow_ramps(seed, contrast, mismatch, n_samples, sign):
    total_change = 2.0  # log units over 1 s, sampled n_samples times at random instants
    rng = np.random.default_rng(seed)
    times = np.concatenate([[0.0], np.sort(rng.uniform(0.0, 1.0, n_samples - 2)), [1.0]])
    times = np.unique(times)
    config = SensorConfig(contrast_threshold_pos=contrast, contrast_threshold_neg=contrast,
                          threshold_mismatch=mismatch)
    model = PixelModel(height=8, width=8, config=config, seed=seed)
    levels = -2.0 + sign * total_change * times
    events = run_log_samples(model, times, [np.full((8, 8), v) for v in levels])
    own_threshold = model.threshold_pos if sign > 0 else model.threshold_neg
    expected = np.floor(total_change / own_threshold)
    counts = np.zeros((8, 8))
    np.add.at(counts, (events.y, events.x), 1)
    assert np.all(np.abs(counts - expected) <= 1)
    assert np.all(events.p == sign)


def plain_python_pixel(times, logs, c_pos, c_neg, refractory, leak_rate):
    """The model's specification for one pixel, written as directly as possible.

    Each level is the log intensity at reset plus whole thresholds; the leak
    drift of the reference since reset counts as that much more log intensity.
    """
    n_on, n_off, t_last, events = 0, 0, -np.inf, []

    def level(n_on, n_off):
        return logs[0] + ((n_on - n_off) * c_pos + n_off * (c_pos - c_neg))

    for t0, t1, l0, l1 in zip(times, times[1:], logs, logs[1:]):
        l0_eff = l0 + c_pos * (leak_rate * (t0 - times[0]))
        l1_eff = l1 + c_pos * (leak_rate * (t1 - times[0]))
        rising = l1_eff > l0_eff
        polarity = 1 if rising else -1
        while l1_eff != l0_eff:
            next_level = level(n_on + 1, n_off) if rising else level(n_on, n_off + 1)
            if (next_level - l1_eff) * polarity > 0:
                break
            t_event = t0 + (next_level - l0_eff) * ((t1 - t0) / (l1_eff - l0_eff))
            t_event = min(max(t_event, np.nextafter(t0, np.inf)), t1)
            if t_event - t_last >= refractory:
                events.append((t_event, polarity))
                t_last = t_event
            n_on, n_off = n_on + rising, n_off + (not rising)
    return events


@given(
    seed=st.integers(0, 2**31),
    n_steps=st.integers(1, 12),
    refractory=st.sampled_from([0.0, 1e-3, 4e-3]),
    leak_rate=st.sampled_from([0.0, 3.0, 50.0]),
    speed=st.floats(0.01, 1.5),
)
def test_matches_a_plain_python_model(seed, n_steps, refractory, leak_rate, speed):
    rng = np.random.default_rng(seed)
    times = np.concatenate([[0.0], np.cumsum(rng.uniform(1e-4, 3e-3, n_steps))])
    logs = np.cumsum(rng.normal(0.0, speed, size=(n_steps + 1, 3, 4)), axis=0)
    config = SensorConfig(threshold_mismatch=0.05, refractory_period=refractory, leak_rate=leak_rate)
    model = PixelModel(height=3, width=4, config=config, seed=seed)
    events = run_log_samples(model, times, list(logs))
    for y in range(3):
        for x in range(4):
            expected = plain_python_pixel(
                list(times), list(logs[:, y, x]), model.threshold_pos[y, x], model.threshold_neg[y, x],
                refractory, leak_rate,
            )
            t, p = pixel_events(events, x, y)
            assert p.tolist() == [e[1] for e in expected]
            np.testing.assert_allclose(t, [e[0] for e in expected], rtol=0, atol=1e-12)


def test_refractory_period_separates_events_of_a_pixel():
    period = 2e-3
    rng = np.random.default_rng(5)
    levels = np.cumsum(rng.normal(0, 0.8, size=(60, 4, 4)), axis=0)  # fast, many crossings per step
    times = 5e-4 * np.arange(60)

    def run(refractory):
        config = SensorConfig(refractory_period=refractory, shot_noise_rate=100.0)
        return run_log_samples(PixelModel(height=4, width=4, config=config, seed=3), times, list(levels))

    with_period, without = run(period), run(0.0)
    assert len(with_period) < len(without) / 2
    for y in range(4):
        for x in range(4):
            t, _ = pixel_events(with_period, x, y)
            assert t.size > 1
            assert np.all(np.diff(t) >= period)


def test_refractory_suppressed_crossings_still_move_reference():
    config = SensorConfig(contrast_threshold_pos=0.2, contrast_threshold_neg=0.2, refractory_period=0.01)
    model = PixelModel(height=1, width=1, config=config)
    model.reset_log(np.zeros((1, 1)), 0.0)
    # A fast rise of 5.5 C gives one event, then 2 C more within the period gives none ...
    assert len(model.step_log(np.full((1, 1), 1.1), 0.001)) == 1
    assert len(model.step_log(np.full((1, 1), 1.5), 0.002)) == 0
    assert len(model.step_log(np.full((1, 1), 1.5), 0.1)) == 0
    # ... but the reference followed every crossing to 1.4, so rising 1.5 -> 1.7 crosses 1.6 only
    # (a reference left at an emitted level, 0.2, would give seven events).
    late = model.step_log(np.full((1, 1), 1.7), 0.2)
    assert len(late) == 1
    np.testing.assert_allclose(late.t, [0.15], rtol=0, atol=TIME_TOLERANCE)


NOISY = SensorConfig(threshold_mismatch=0.03, refractory_period=1e-4, leak_rate=2.0, shot_noise_rate=50.0)


def test_same_seed_gives_identical_events():
    first, second = moving_texture_run(NOISY, seed=7), moving_texture_run(NOISY, seed=7)
    assert len(first) > 0
    for name in ("x", "y", "t", "p"):
        assert getattr(first, name).tobytes() == getattr(second, name).tobytes()


def test_different_seed_gives_different_events():
    assert moving_texture_run(NOISY, seed=7) != moving_texture_run(NOISY, seed=8)


def test_shot_noise_count_is_within_five_sigma_of_rate():
    rate, duration, dt, shape = 20.0, 2.0, 0.01, (32, 32)
    model = PixelModel(height=shape[0], width=shape[1], config=SensorConfig(shot_noise_rate=rate), seed=11)
    image = np.full(shape, 0.5)
    model.reset(image, 0.0)
    chunks = [model.step(image, dt * k) for k in range(1, int(round(duration / dt)) + 1)]
    events = Events.concatenate(chunks, width=shape[1], height=shape[0])
    expected = rate * duration * shape[0] * shape[1]  # Poisson: variance = mean
    assert abs(len(events) - expected) <= 5 * np.sqrt(expected)
    n_on = int(np.sum(events.p == 1))  # Binomial(n, 1/2)
    assert abs(n_on - len(events) / 2) <= 5 * np.sqrt(len(events)) / 2


def test_leak_gives_on_events_at_leak_rate():
    leak, dt, n_steps, shape = 5.0, 0.01, 210, (6, 7)
    config = SensorConfig(leak_rate=leak, threshold_mismatch=0.05)
    model = PixelModel(height=shape[0], width=shape[1], config=config, seed=2)
    image = np.full(shape, 0.3)
    model.reset(image, 0.0)
    events = Events.concatenate([model.step(image, dt * k) for k in range(1, n_steps + 1)], width=shape[1], height=shape[0])
    assert np.all(events.p == 1)
    expected_times = np.arange(1, 11) / leak  # every 1/leak s up to 2.1 s, whatever the pixel's C+
    for y in range(shape[0]):
        for x in range(shape[1]):
            t, _ = pixel_events(events, x, y)
            np.testing.assert_allclose(t, expected_times, rtol=0, atol=TIME_TOLERANCE)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("contrast_threshold_pos", -0.1),
        ("contrast_threshold_pos", 0.0),
        ("contrast_threshold_pos", float("nan")),
        ("contrast_threshold_neg", -0.2),
        ("contrast_threshold_neg", MINIMUM_THRESHOLD / 2),
        ("threshold_mismatch", -0.01),
        ("refractory_period", -1e-3),
        ("refractory_period", float("inf")),
        ("log_eps", 0.0),
        ("log_eps", -1e-3),
        ("leak_rate", -1.0),
        ("shot_noise_rate", -0.5),
    ],
)
def test_bad_config_raises_naming_the_field(field, value):
    with pytest.raises(ValueError, match=f"SensorConfig.{field} .*got {value!r}"):
        SensorConfig(**{field: value})


def test_non_numeric_config_raises_type_error():
    with pytest.raises(TypeError, match="SensorConfig.leak_rate"):
        SensorConfig(leak_rate="fast")


def test_bad_inputs_raise_clear_errors():
    model = PixelModel(height=3, width=4)
    image = np.full((3, 4), 0.5)
    with pytest.raises(ValueError, match="before reset"):
        model.step(image, 1.0)
    model.reset(image, 1.0)
    with pytest.raises(ValueError, match="must increase.*t=1.0"):
        model.step(image, 1.0)
    with pytest.raises(ValueError, match="must increase"):
        model.step(image, 0.5)
    with pytest.raises(ValueError, match=r"\(4, 3\).*\(3, 4\)"):
        model.step(np.full((4, 3), 0.5), 2.0)
    for bad, message in ((np.nan, "nan"), (-0.1, "-0.1"), (np.inf, "inf")):
        broken = image.copy()
        broken[2, 1] = bad
        with pytest.raises(ValueError, match=rf"intensities >= 0, got .*{message}.*y=2, x=1"):
            model.step(broken, 2.0)
    with pytest.raises(ValueError, match="log_image must be finite"):
        model.step_log(np.full((3, 4), np.nan), 2.0)
    assert model.time == 1.0  # failed steps leave the state as it was
    with pytest.raises(ValueError, match="height"):
        PixelModel(height=0, width=4)
    with pytest.raises(ValueError, match="width"):
        PixelModel(height=4, width=70000)
    with pytest.raises(TypeError, match="SensorConfig"):
        PixelModel(height=4, width=4, config={"leak_rate": 1.0})


@given(
    seed=st.integers(0, 2**31),
    steps=st.lists(st.floats(1e-5, 5e-3), min_size=1, max_size=8),
    shift=st.integers(1, 3),
)
def test_events_are_sorted_and_lie_in_their_interval(seed, steps, shift):
    texture = smooth_texture(np.random.default_rng(seed), 16, 20)
    config = SensorConfig(threshold_mismatch=0.02, shot_noise_rate=200.0, contrast_threshold_pos=0.1)
    model = PixelModel(height=16, width=20, config=config, seed=seed)
    model.reset(texture, 10.0)
    t_prev = 10.0
    for k, dt in enumerate(steps, start=1):
        t = t_prev + dt
        events = model.step(np.roll(texture, shift * k, axis=1), t)
        events.validate()
        assert events.x.dtype == np.uint16 and events.p.dtype == np.int8
        assert np.all((events.t > t_prev) & (events.t <= t))
        pixel = events.y.astype(np.int64) * 20 + events.x
        order = np.lexsort((pixel, events.t))  # time, then pixel index
        assert np.array_equal(events.t[order], events.t) and np.array_equal(pixel[order], pixel)
        t_prev = t


def test_ties_in_time_are_broken_by_pixel_index():
    # Every pixel sees the same ramp: each level is crossed by all pixels at one instant.
    model = PixelModel(height=9, width=11)
    events = run_log_samples(model, [0.0, 1.0], [np.zeros((9, 11)), np.full((9, 11), 1.9)])
    assert len(events) == 9 * 11 * 9
    pixel = events.y.astype(np.int64) * 11 + events.x
    level = np.repeat(np.arange(9), 99)
    assert np.array_equal(pixel, np.tile(np.arange(99), 9))
    np.testing.assert_allclose(events.t, (level + 1) * 0.2 / 1.9, rtol=0, atol=TIME_TOLERANCE)


def test_more_events_than_pixels_are_all_kept():
    # 2 x 2 pixels, 60 crossings each: far more than the initial buffers hold.
    model = PixelModel(height=2, width=2, config=SensorConfig(contrast_threshold_pos=0.1))
    values = np.array([[6.05, 3.05], [1.05, 0.05]])
    events = run_log_samples(model, [0.0, 1.0], [np.zeros((2, 2)), values])
    counts = np.zeros((2, 2), int)
    np.add.at(counts, (events.y, events.x), 1)
    assert counts.tolist() == [[60, 30], [10, 0]]
    assert np.all(np.diff(events.t) >= 0)


def test_step_matches_step_log_of_log_intensity():
    texture = smooth_texture(np.random.default_rng(4), 12, 14).astype(np.float32)
    config = SensorConfig(log_eps=1e-2)
    direct, via_log = PixelModel(height=12, width=14, config=config), PixelModel(height=12, width=14, config=config)
    direct.reset(texture, 0.0)
    via_log.reset_log(log_intensity(texture, 1e-2), 0.0)
    for k in range(1, 5):
        frame = np.roll(texture, k, axis=0)
        assert direct.step(frame, 1e-3 * k) == via_log.step_log(log_intensity(frame, 1e-2), 1e-3 * k)


def test_thresholds_are_drawn_once_and_clipped():
    config = SensorConfig(contrast_threshold_pos=0.05, contrast_threshold_neg=0.3, threshold_mismatch=0.05)
    model = PixelModel(height=50, width=60, config=config, seed=9)
    before = model.threshold_pos.copy(), model.threshold_neg.copy()
    texture = smooth_texture(np.random.default_rng(1), 50, 60)
    model.reset(texture, 0.0)
    for k in range(1, 4):
        model.step(np.roll(texture, k, axis=1), 1e-3 * k)
    assert np.array_equal(model.threshold_pos, before[0]) and np.array_equal(model.threshold_neg, before[1])
    assert model.threshold_pos.min() == MINIMUM_THRESHOLD  # 0.05 - 0.05 * N(0,1) falls below 0.01 often
    assert abs(model.threshold_neg.std() - 0.05) < 0.005 and abs(model.threshold_neg.mean() - 0.3) < 0.005
    with pytest.raises(ValueError):
        model.threshold_pos[0, 0] = 1.0


def _small_scene(moving: bool):
    from tsmsim.scene import scene_from_dict

    background = {"texture": {"kind": "photo", "name": "camera"}}
    if moving:
        background["motion"] = {"kind": "affine", "velocity": [150.0, -80.0]}
    return scene_from_dict({"name": "preset", "duration": 0.1, "camera": {"width": 128, "height": 96},
                            "background": background})


def test_realistic_preset_holds_its_documented_values():
    preset = SensorConfig.realistic()
    assert (preset.threshold_mismatch, preset.refractory_period, preset.leak_rate, preset.shot_noise_rate) == (
        0.03, 1e-4, 0.1, 1.0)
    defaults = SensorConfig()
    for name in ("contrast_threshold_pos", "contrast_threshold_neg", "log_eps"):
        assert getattr(preset, name) == getattr(defaults, name)


def test_realistic_simulation_is_deterministic_for_a_seed():
    from tsmsim.simulate import simulate_chunks

    scene = _small_scene(moving=True)

    def run(seed):
        chunks = list(simulate_chunks(scene, SensorConfig.realistic(), seed=seed, t_end=0.03))
        return Events.concatenate(chunks, width=128, height=96)

    first, second = run(4), run(4)
    assert len(first) > 1000
    for name in ("x", "y", "t", "p"):
        assert getattr(first, name).tobytes() == getattr(second, name).tobytes()
    assert run(5) != first


def test_realistic_static_scene_has_shot_noise_at_its_rate():
    # 1 Hz per pixel on 128 x 96 pixels for 0.1 s: Poisson with mean 1229; the leak (0.1 Hz) gives a
    # static pixel its first event only after 10 s, and 0.1 ms of refractory period hides almost nothing.
    from tsmsim.simulate import simulate_chunks

    chunks = list(simulate_chunks(_small_scene(moving=False), SensorConfig.realistic(), seed=8))
    events = Events.concatenate(chunks, width=128, height=96)
    expected = 1.0 * 128 * 96 * 0.1
    assert abs(len(events) - expected) <= 5 * np.sqrt(expected)
    assert abs(int(np.sum(events.p == 1)) - len(events) / 2) <= 5 * np.sqrt(len(events)) / 2
