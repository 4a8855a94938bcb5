"""Laws of the adaptive choice of render times (tsmsim.sensor.sampling)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from tsmsim.sensor import SamplingConfig, longest_step, max_log_rate, next_sample_time, next_sample_time_checked
from tsmsim.sensor.sampling import BOUND_TOLERANCE

RELATIVE_SLACK = 1e-12  # float rounding of the bounds themselves


def rounding(t: float, t_next: float) -> float:
    """How far ``t_next - t`` can be from the step that was added to ``t`` (a few ulps of t)."""
    return 4 * float(np.spacing(max(abs(t), abs(t_next))))


@st.composite
def sampling_configs(draw):
    min_rate = draw(st.one_of(st.none(), st.floats(1.0, 1e4)))
    return SamplingConfig(
        max_displacement=draw(st.floats(0.05, 2.0)),
        max_log_change=draw(st.one_of(st.none(), st.floats(0.01, 1.0))),
        min_rate=min_rate,
        max_rate=draw(st.floats(min_rate or 1.0, 1e7)),
    )


def longest(config: SamplingConfig) -> float:
    """The step the rate floor allows, seconds (infinite without a floor)."""
    return np.inf if config.min_rate is None else 1 / config.min_rate


times = st.floats(-100.0, 100.0)
durations = st.floats(1e-6, 10.0)
speeds = st.one_of(st.just(0.0), st.floats(1e-3, 1e6))


def capped(step: float, config: SamplingConfig, error: float = 0.0) -> bool:
    """True when the max_rate floor decided the step."""
    return step <= (1 + RELATIVE_SLACK) / config.max_rate + error


@given(config=sampling_configs(), t=times, duration=durations, speed=speeds, log_rate=speeds)
def test_next_time_lies_in_the_interval(config, t, duration, speed, log_rate):
    t_end = t + duration
    assume(t_end > t)
    t_next = next_sample_time(t, t_end, speed, log_rate, config)
    assert t < t_next <= t_end


@given(config=sampling_configs(), t=times, duration=durations, speed=speeds, log_rate=speeds)
def test_no_pixel_moves_more_than_lambda_between_samples(config, t, duration, speed, log_rate):
    t_next = next_sample_time(t, t + duration, speed, log_rate, config)
    step, error = t_next - t, rounding(t, t_next)
    assert capped(step, config, error) or speed * (step - error) <= config.max_displacement * (1 + RELATIVE_SLACK)


@given(config=sampling_configs(), t=times, duration=durations, speed=speeds, log_rate=speeds)
def test_log_change_between_samples_is_bounded(config, t, duration, speed, log_rate):
    assume(config.max_log_change is not None)
    t_next = next_sample_time(t, t + duration, speed, log_rate, config)
    step, error = t_next - t, rounding(t, t_next)
    assert capped(step, config, error) or log_rate * (step - error) <= config.max_log_change * (1 + RELATIVE_SLACK)


@given(config=sampling_configs(), t=times, duration=durations, speed=speeds, log_rate=speeds)
def test_sampling_rate_stays_within_its_bounds(config, t, duration, speed, log_rate):
    t_end = t + duration
    t_next = next_sample_time(t, t_end, speed, log_rate, config)
    step, error = t_next - t, rounding(t, t_end)
    assert step <= longest(config) * (1 + RELATIVE_SLACK) + error
    assert step >= min(1 / config.max_rate, t_end - t) - error


@given(config=sampling_configs(), speed=st.floats(1e-3, 1e6))
def test_the_step_is_the_tightest_rule(config, speed):
    # With only the motion and rate rules active, the step is exactly the smallest one.
    step = next_sample_time(0.0, 1e6, speed, 0.0, config)
    expected = max(min(config.max_displacement / speed, longest(config)), 1 / config.max_rate)
    assert step == pytest.approx(expected, rel=1e-12)


@given(
    config=sampling_configs(),
    speed0=st.floats(0.0, 1e4),
    acceleration=st.floats(0.0, 1e7),
    t=st.floats(0.0, 10.0),
)
def test_checked_step_bounds_displacement_under_acceleration(config, speed0, acceleration, t):
    # Speed grows linearly: the largest speed over a step is at its end.
    def speed_at(time):
        return speed0 + acceleration * (time - t)

    t_next = next_sample_time_checked(t, t + 1.0, speed_at, config)
    step = t_next - t
    displacement = speed0 * step + 0.5 * acceleration * step**2  # exact integral of the speed
    assert t < t_next <= t + 1.0
    assert capped(step / 2, config) or displacement <= config.max_displacement * (1 + BOUND_TOLERANCE)


def test_unchecked_step_overshoots_under_acceleration():
    # The documented limit: evaluated at the start only, a speeding-up motion moves more than lambda.
    config = SamplingConfig(max_displacement=0.5, min_rate=1.0)
    speed0, acceleration = 100.0, 1e6
    step = next_sample_time(0.0, 1.0, speed0, 0.0, config)
    assert speed0 * step + 0.5 * acceleration * step**2 > config.max_displacement
    checked = next_sample_time_checked(0.0, 1.0, lambda time: speed0 + acceleration * time, config)
    assert speed0 * checked + 0.5 * acceleration * checked**2 <= config.max_displacement


def test_steps_reach_the_end_of_the_sequence():
    config = SamplingConfig(max_displacement=0.5, min_rate=100.0)
    t, t_end, n_steps = 0.0, 0.25, 0
    while t < t_end:
        t = next_sample_time(t, t_end, 256.0, 0.0, config)  # 256 px/s: 2**-9 s per step, exact
        n_steps += 1
    assert t == t_end
    assert n_steps == 128


def test_max_log_rate_is_the_largest_change_per_second():
    before = np.array([[0.0, 1.0], [2.0, 3.0]])
    after = np.array([[0.5, 1.0], [1.0, 3.1]])
    assert max_log_rate(before, after, 0.01) == pytest.approx(100.0)
    with pytest.raises(ValueError, match="shape"):
        max_log_rate(before, after[:1], 0.01)
    with pytest.raises(ValueError, match="dt"):
        max_log_rate(before, after, 0.0)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("max_displacement", 0.0),
        ("max_displacement", -1.0),
        ("max_log_change", 0.0),
        ("max_log_change", float("nan")),
        ("min_rate", -5.0),
        ("max_rate", float("inf")),
    ],
)
def test_bad_sampling_config_raises_naming_the_field(field, value):
    with pytest.raises(ValueError, match=f"SamplingConfig.{field} .*got {value!r}"):
        SamplingConfig(**{field: value})


def test_max_rate_below_min_rate_is_rejected():
    with pytest.raises(ValueError, match="SamplingConfig.max_rate.*min_rate"):
        SamplingConfig(min_rate=1000.0, max_rate=10.0)


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        ((1.0, 1.0, 0.0, 0.0), "t_end must be later"),
        ((1.0, 0.5, 0.0, 0.0), "t_end must be later"),
        ((0.0, 1.0, -1.0, 0.0), "max_speed"),
        ((0.0, 1.0, 0.0, float("nan")), "max_log_rate"),
        ((float("nan"), 1.0, 0.0, 0.0), "finite"),
    ],
)
def test_bad_arguments_are_rejected(arguments, message):
    with pytest.raises(ValueError, match=message):
        next_sample_time(*arguments, SamplingConfig())


def test_without_a_floor_a_still_scene_is_rendered_at_its_ends_only():
    config = SamplingConfig()
    assert config.min_rate is None
    assert next_sample_time(0.0, 60.0, 0.0, 0.0, config) == 60.0
    assert next_sample_time_checked(0.0, 60.0, lambda time: 0.0, config) == 60.0


def test_without_a_floor_the_motion_sets_the_rate():
    # 20 px/s at lambda: lambda / 20 s per render, not a fixed 1 ms.
    config = SamplingConfig(max_displacement=0.25)
    assert next_sample_time_checked(0.0, 60.0, lambda time: 20.0, config) == pytest.approx(0.25 / 20.0, rel=1e-12)


@given(speed=st.floats(1e-2, 1e6), lam=st.floats(0.01, 2.0), t0=st.floats(0.0, 100.0))
def test_constant_speed_takes_no_halvings(speed, lam, t0):
    # The end-of-step check recomputes lambda / speed * speed, a rounding unit off lambda at most:
    # within BOUND_TOLERANCE it must not halve, over a whole sequence of steps.
    config = SamplingConfig(max_displacement=lam, max_rate=1e12)  # no cap: the motion rule alone
    expected = lam / speed
    t = t0
    for _ in range(50):
        t_next = next_sample_time_checked(t, t0 + 1e9, lambda time: speed, config, speed_bound=lambda a, b: speed)
        assert t_next - t == pytest.approx(expected, rel=1e-6)
        t = t_next


def test_a_speed_bound_over_the_step_catches_a_peak_the_ends_miss():
    # Speed peaks in the middle of the first proposed step: 1 px/s at both ends, 1000 px/s at t = 0.25.
    def speed_at(time):
        return 1.0 + 999.0 * max(0.0, 1.0 - abs(time - 0.25) / 0.01)

    config = SamplingConfig(max_displacement=0.5)
    ends_only = next_sample_time_checked(0.0, 0.5, speed_at, config)
    assert ends_only == 0.5  # the end speed is 1 px/s: the peak is missed

    def bound(a, b):
        return max(speed_at(a), speed_at(0.5 * (a + b)), speed_at(b))

    checked = next_sample_time_checked(0.0, 0.5, speed_at, config, speed_bound=bound)
    assert bound(0.0, checked) * checked <= config.max_displacement * (1 + BOUND_TOLERANCE)
    assert checked < 0.25


@given(config=sampling_configs(), speed=st.floats(1e-3, 1e5), duration=st.floats(1e-3, 10.0))
def test_longest_step_bounds_every_step_in_the_window(config, speed, duration):
    # A speed that varies over the window: every step the sampler takes inside it is at most longest_step.
    def speed_at(time):
        return speed * (1.0 + 0.5 * np.sin(7.0 * time))

    bound = longest_step(speed_at, 0.0, duration, config)
    t = 0.0
    for _ in range(200):
        if t >= duration:
            break
        t_next = next_sample_time(t, duration, speed_at(t), 0.0, config)
        assert t_next - t <= bound * (1 + 1e-9) + rounding(t, t_next) or t_next == duration
        t = t_next
