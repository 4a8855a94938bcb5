"""The simulator laws of tsmsim.testing.laws, applied to tsmsim's own simulator, and shown able to fail.

Each property draws a small scene (16 x 24 px, 15 ms), simulates it, renders
the frames again at the run's render times (the samples the pixel model
used) and holds the events to the laws: counts equal the threshold crossings
exactly, for the ideal sensor, with threshold mismatch, refractory period and
leak; the refractory gap holds (shot noise included); ground-truth velocity
integrates to the displacement.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tsmsim.events import Events
from tsmsim.groundtruth import compute_ground_truth
from tsmsim.render.planar import PlanarRenderer
from tsmsim.scene import scene_from_dict
from tsmsim.sensor import PixelModel, SensorConfig, log_intensity
from tsmsim.simulate import simulate_chunks
from tsmsim.testing.laws import (
    LawResult,
    check_event_counts,
    check_event_stream,
    check_flow_integrates,
    check_refractory_gap,
    event_counts,
    integrate_flow,
    threshold_crossings,
)

SHAPE = (16, 24)
DURATION = 0.015
EXAMPLES = max(4, settings().max_examples // 3)  # 8 with the ci profile, 166 with thorough

velocities = st.tuples(st.floats(-600, 600), st.floats(-600, 600)).map(list)


@st.composite
def scenes(draw) -> dict:
    """A noise-textured background under a drawn affine motion, with an optional moving checkerboard sprite."""
    motion = {"kind": "affine", "velocity": draw(velocities)}
    if draw(st.booleans()):
        motion["angular_velocity"] = draw(st.floats(-20, 20))
    if draw(st.booleans()):
        motion["scale_rate"] = draw(st.floats(-10, 10))
    scene = {
        "name": "drawn", "duration": DURATION, "camera": {"height": SHAPE[0], "width": SHAPE[1]},
        "background": {"texture": {"kind": "noise", "width": 48, "height": 40, "seed": draw(st.integers(0, 99)),
                                   "scale": draw(st.floats(1.0, 4.0))}, "motion": motion},
    }
    if draw(st.booleans()):
        scene["foreground"] = [{
            "origin": [draw(st.floats(0, 16)), draw(st.floats(0, 10))],
            "texture": {"kind": "checkerboard", "width": 8, "height": 6, "square": 2},
            "motion": {"kind": "affine", "velocity": draw(velocities)},
        }]
    return scene


pytestmark = pytest.mark.usefixtures("one_numba_thread")


def simulate_with_samples(scene_dict: dict, sensor: SensorConfig, seed: int):
    """Events of a run and the samples its pixel model saw: ``(events, log_intensity (T, H, W), times, model)``.

    ``model`` is a fresh :class:`PixelModel` built with the run's seed: its
    thresholds are the run's (drawn first from the seed), which is how a user
    gets the per-pixel thresholds of a mismatched sensor.
    """
    scene = scene_from_dict(scene_dict)
    times: list[float] = []
    chunks = list(simulate_chunks(scene, sensor, seed=seed, render_times=times))
    events = Events.concatenate(chunks, width=SHAPE[1], height=SHAPE[0])
    renderer = PlanarRenderer(scene)
    samples = np.stack([log_intensity(renderer.render(t), sensor.log_eps) for t in times])
    model = PixelModel(height=SHAPE[0], width=SHAPE[1], config=sensor, seed=seed)
    return events, samples, np.asarray(times), model


def counts_law(events, samples, times, model: PixelModel, **overrides) -> LawResult:
    config = model.config
    arguments = dict(contrast_pos=model.threshold_pos, contrast_neg=model.threshold_neg,
                     refractory=config.refractory_period, leak_rate=config.leak_rate)
    return check_event_counts(events, samples, times, **{**arguments, **overrides})


# --- the laws hold on tsmsim ------------------------------------------------------------------------------


@settings(max_examples=EXAMPLES)
@given(scene=scenes(), seed=st.integers(0, 2**31))
def test_ideal_sensor_events_equal_the_threshold_crossings_exactly(scene, seed):
    sensor = SensorConfig()
    events, samples, times, model = simulate_with_samples(scene, sensor, seed)
    result = counts_law(events, samples, times, model).raise_on_failure()
    assert result.figure == 0 and result.bound == 0
    check_event_stream(events, shape=SHAPE, t_start=0.0, t_end=DURATION).raise_on_failure()
    # The scalar thresholds of the ideal sensor give the same law.
    check_event_counts(events, samples, times, contrast_pos=sensor.contrast_threshold_pos,
                       contrast_neg=sensor.contrast_threshold_neg).raise_on_failure()


@settings(max_examples=EXAMPLES)
@given(scene=scenes(), seed=st.integers(0, 2**31), mismatch=st.floats(0.01, 0.08))
def test_no_event_is_lost_under_threshold_mismatch(scene, seed, mismatch):
    sensor = SensorConfig(threshold_mismatch=mismatch)
    events, samples, times, model = simulate_with_samples(scene, sensor, seed)
    assert np.ptp(model.threshold_pos) > 0
    counts_law(events, samples, times, model).raise_on_failure()


@settings(max_examples=EXAMPLES)
@given(scene=scenes(), seed=st.integers(0, 2**31), refractory=st.sampled_from([5e-5, 2e-4, 1e-3]),
       leak_rate=st.sampled_from([0.0, 30.0]))
def test_refractory_and_leak_keep_the_count_law_and_the_gap(scene, seed, refractory, leak_rate):
    sensor = SensorConfig(threshold_mismatch=0.03, refractory_period=refractory, leak_rate=leak_rate)
    events, samples, times, model = simulate_with_samples(scene, sensor, seed)
    counts_law(events, samples, times, model).raise_on_failure()
    gap = check_refractory_gap(events, refractory).raise_on_failure()
    assert gap.figure >= refractory


@settings(max_examples=EXAMPLES)
@given(scene=scenes(), seed=st.integers(0, 2**31))
def test_shot_noise_obeys_the_refractory_gap(scene, seed):
    sensor = SensorConfig(threshold_mismatch=0.03, refractory_period=1e-4, shot_noise_rate=500.0)
    events, _, _, _ = simulate_with_samples(scene, sensor, seed)
    check_refractory_gap(events, 1e-4).raise_on_failure()
    check_event_stream(events, shape=SHAPE, t_start=0.0, t_end=DURATION).raise_on_failure()


@settings(max_examples=4 * EXAMPLES)
@given(seed=st.integers(0, 2**31), n_samples=st.integers(1, 12), speed=st.floats(0.01, 1.0),
       refractory=st.sampled_from([0.0, 1e-3]), leak_rate=st.sampled_from([0.0, 40.0]),
       split=st.integers(0, 11))
def test_the_rule_matches_a_pixel_model_driven_with_any_samples(seed, n_samples, speed, refractory, leak_rate,
                                                                split):
    """What a user with their own renderer does: feed samples to the model, hold its events to the rule.

    Also: the rule continued from a split point with the state it returned gives the same counts.
    """
    rng = np.random.default_rng(seed)
    times = np.concatenate([[0.0], np.cumsum(rng.uniform(1e-4, 3e-3, n_samples - 1))])
    samples = np.cumsum(rng.normal(0.0, speed, size=(n_samples, 5, 7)), axis=0)
    config = SensorConfig(threshold_mismatch=0.05, refractory_period=refractory, leak_rate=leak_rate)
    model = PixelModel(height=5, width=7, config=config, seed=seed)
    model.reset_log(samples[0], times[0])
    chunks = [model.step_log(s, t) for s, t in zip(samples[1:], times[1:])]
    events = Events.concatenate(chunks, width=7, height=5)
    counts_law(events, samples, times, model).raise_on_failure()
    k = min(split, n_samples - 1)
    arguments = dict(contrast_pos=model.threshold_pos, contrast_neg=model.threshold_neg, refractory=refractory,
                     leak_rate=leak_rate)
    first = threshold_crossings(samples[: k + 1], times[: k + 1], **arguments)
    second = threshold_crossings(samples[k:], times[k:], continue_from=first, **arguments)
    whole = threshold_crossings(samples, times, **arguments)
    np.testing.assert_array_equal(first.on + second.on, whole.on)
    np.testing.assert_array_equal(first.off + second.off, whole.off)
    np.testing.assert_array_equal(second.reference, whole.reference)


flow_motions = st.one_of(
    st.fixed_dictionaries({"kind": st.just("affine"), "velocity": velocities,
                           "angular_velocity": st.floats(-30, 30), "scale_rate": st.floats(-15, 15)}),
    st.builds(lambda a, b: {"kind": "affine",
                            "translation": {"times": [0.0, 0.01, 0.03], "values": [[0.0, 0.0], a, b]}},
              st.tuples(st.floats(-6, 6), st.floats(-6, 6)).map(list),
              st.tuples(st.floats(-6, 6), st.floats(-6, 6)).map(list)),
    st.builds(lambda linear, angular, tilt: {"kind": "plane", "depth": 1.0, "plane_rotation": [tilt, 0.0, 0.0],
                                             "camera": {"kind": "twist", "linear": linear, "angular": angular}},
              st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-2, 2)).map(list),
              st.tuples(st.floats(-2, 2), st.floats(-2, 2), st.floats(-3, 3)).map(list),
              st.floats(-0.5, 0.5)),
)


@settings(max_examples=EXAMPLES)
@given(motion=flow_motions, sprite=st.booleans(), t_start=st.floats(0.0, 0.01), length=st.floats(0.002, 0.01))
def test_ground_truth_velocity_integrates_to_the_displacement(motion, sprite, t_start, length):
    scene = {"name": "flow", "duration": 0.03, "camera": {"height": SHAPE[0], "width": SHAPE[1], "focal": 20.0},
             "background": {"texture": {"kind": "noise", "width": 48, "height": 40, "seed": 1}, "motion": motion}}
    if sprite:
        scene["foreground"] = [{"origin": [6.0, 4.0], "texture": {"kind": "uniform", "width": 8, "height": 6},
                                "motion": {"kind": "affine", "velocity": [-300.0, 150.0],
                                           "angular_velocity": 10.0}}]
    renderer = PlanarRenderer(scene_from_dict(scene))
    t_end = t_start + length
    times = np.linspace(t_start, t_end, 11)
    truth = compute_ground_truth(renderer, times, [(t_start, t_end)])
    result = check_flow_integrates(truth.velocity, truth.times, truth.displacement[0], t_start=t_start,
                                   t_end=t_end, velocity_mask=truth.velocity_mask,
                                   displacement_mask=truth.displacement_mask[0]).raise_on_failure()
    assert result.figure <= 0.01


# --- each law can fail, and says where --------------------------------------------------------------------


@pytest.fixture(scope="module")
def mismatched_run():
    scene = {"name": "fixed", "duration": DURATION, "camera": {"height": SHAPE[0], "width": SHAPE[1]},
             "background": {"texture": {"kind": "noise", "width": 48, "height": 40, "seed": 4},
                            "motion": {"kind": "affine", "velocity": [400.0, -250.0]}}}
    return simulate_with_samples(scene, SensorConfig(threshold_mismatch=0.05), 3)


def test_a_dropped_event_fails_the_count_law_naming_its_pixel(mismatched_run):
    events, samples, times, model = mismatched_run
    assert len(events) > 500
    i = len(events) // 2
    keep = np.arange(len(events)) != i
    fewer = {"x": events.x[keep], "y": events.y[keep], "t": events.t[keep], "p": events.p[keep]}
    result = counts_law(fewer, samples, times, model)
    polarity = "ON" if events.p[i] > 0 else "OFF"
    assert not result.passed and result.figure == 1 and result.where == (events.x[i], events.y[i])
    assert f"(x={events.x[i]}, y={events.y[i]}), {polarity}" in result.message
    with pytest.raises(AssertionError, match=rf"at 1 pixel\(s\); worst at \(x={events.x[i]}, y={events.y[i]}\)"):
        result.raise_on_failure()
    assert counts_law(fewer, samples, times, model, tolerance=1).passed


def test_the_nominal_thresholds_fail_a_mismatched_sensor(mismatched_run):
    """The mismatch law is not vacuous: the configured threshold does not explain a mismatched sensor."""
    events, samples, times, model = mismatched_run
    result = counts_law(events, samples, times, model, contrast_pos=0.2, contrast_neg=0.2)
    assert not result.passed and result.figure >= 1


def test_an_event_outside_the_samples_fails_the_count_law(mismatched_run):
    events, samples, times, model = mismatched_run
    late = {"x": np.append(events.x, 0), "y": np.append(events.y, 0), "t": np.append(events.t, times[-1] + 1e-3),
            "p": np.append(events.p, 1)}
    result = counts_law(late, samples, times, model)
    assert not result.passed and "1 event(s) lie outside the sampled interval" in result.message


def test_events_closer_than_the_refractory_period_fail_the_gap_law():
    events = {"x": np.array([3, 5, 3, 5]), "y": np.array([2, 2, 2, 2]),
              "t": np.array([0.0010, 0.0010, 0.00101, 0.0030]), "p": np.array([1, 1, -1, 1])}
    result = check_refractory_gap(events, 1e-4)
    assert not result.passed and result.where == (3, 2)
    assert result.figure == pytest.approx(1e-5)
    with pytest.raises(AssertionError, match=r"smallest gap 1e-05 s < refractory 0.0001 s at pixel \(x=3, y=2\)"):
        result.raise_on_failure()
    assert check_refractory_gap(events, 1e-5 / 2).passed
    alone = check_refractory_gap({k: v[:2] for k, v in events.items()}, 1e-4)
    assert alone.passed and alone.figure == np.inf


def test_a_displacement_half_a_pixel_off_fails_the_integration_law():
    scene = {"name": "turn", "duration": 0.03, "camera": {"height": SHAPE[0], "width": SHAPE[1]},
             "background": {"texture": {"kind": "noise", "width": 48, "height": 40, "seed": 1},
                            "motion": {"kind": "affine", "velocity": [200.0, 100.0], "angular_velocity": 20.0}}}
    times = np.linspace(0.01, 0.02, 6)
    truth = compute_ground_truth(PlanarRenderer(scene_from_dict(scene)), times, [(0.01, 0.02)])
    arguments = dict(t_start=0.01, t_end=0.02, velocity_mask=truth.velocity_mask,
                     displacement_mask=truth.displacement_mask[0])
    good = check_flow_integrates(truth.velocity, times, truth.displacement[0], **arguments)
    assert good.passed and good.figure < 1e-5
    off = truth.displacement[0].copy()
    off[7, 11, 0] += 0.5
    result = check_flow_integrates(truth.velocity, times, off, **arguments)
    assert not result.passed and result.where == (11, 7) and result.figure == pytest.approx(0.5, abs=1e-4)
    with pytest.raises(AssertionError, match=r"at 1 pixel\(s\): largest error 0.5 px at \(x=11, y=7\)"):
        result.raise_on_failure()


def test_a_malformed_stream_fails_naming_the_first_bad_event():
    events = {"x": np.array([0, 1, 2, 30]), "y": np.array([0, 0, 0, 0]), "t": np.array([0.1, 0.3, 0.2, 0.4]),
              "p": np.array([1, 0, -1, 1])}
    result = check_event_stream(events, shape=SHAPE)
    assert not result.passed and result.where == (1,) and result.figure == 3
    assert "1 x timestamp earlier than the previous event's" in result.message
    assert "1 x polarity not -1 or +1" in result.message and "1 x x outside [0, 24)" in result.message
    assert check_event_stream(events, t_end=0.35).figure == 3  # unsorted, polarity, late


# --- the rule on hand-computed cases and the inputs ---------------------------------------------------------


def test_threshold_rule_on_a_hand_computed_ramp():
    # L: 0 -> 1 over [0, 1] s then 1 -> 0.4 over [1, 2] s with C = 0.25 (exact in binary): 4 ON, then
    # the reference 1.0 falls to 0.75 and 0.5 (0.25 would need L <= 0.25): 2 OFF.
    samples = np.array([0.0, 1.0, 0.4]).reshape(3, 1, 1)
    crossings = threshold_crossings(samples, [0.0, 1.0, 2.0], contrast_pos=0.25, contrast_neg=0.25)
    assert (crossings.on.item(), crossings.off.item(), crossings.reference.item()) == (4, 2, 0.5)
    assert crossings.last_event_time.item() == pytest.approx(1.0 + 0.5 / 0.6)
    # A refractory period of 0.45 s keeps the ON events at 0.25 and 0.75 s and the OFF at 1.4167 s.
    refractory = threshold_crossings(samples, [0.0, 1.0, 2.0], contrast_pos=0.25, contrast_neg=0.25,
                                     refractory=0.45)
    assert (refractory.on.item(), refractory.off.item(), refractory.reference.item()) == (2, 1, 0.5)


def test_a_return_to_a_level_reaches_it_again():
    # The scale issue's case: a 0.2 object passing twice over a 0.8 background, default threshold 0.2 and
    # eps 1e-3. Exactly, each transition crosses 6 levels (log(0.801 / 0.201) = 6.91 thresholds) and the
    # 6th on the way back is the background's own level: [6, 6, 6, 6]. Levels built by adding 0.2 step by
    # step miss the return crossings ([6, 5, 5, 5]).
    from tsmsim.sensor import log_intensity

    intensity = np.array([0.8, 0.5, 0.2, 0.5, 0.8, 0.5, 0.2, 0.5, 0.8])
    samples = log_intensity(intensity.reshape(-1, 1), 1e-3).reshape(-1, 1, 1)
    times = np.arange(intensity.size) * 1e-3
    per_transition = []
    state = None
    for k in range(0, intensity.size - 1, 2):
        crossings = threshold_crossings(samples[k:k + 3], times[k:k + 3], contrast_pos=0.2, contrast_neg=0.2,
                                        continue_from=state)
        per_transition.append(int(crossings.on.item() + crossings.off.item()))
        state = crossings
    assert per_transition == [6, 6, 6, 6]
    model = PixelModel(height=1, width=1)
    model.reset_log(samples[0], times[0])
    events = Events.concatenate([model.step_log(s, t) for s, t in zip(samples[1:], times[1:])], width=1, height=1)
    assert len(events) == 24


def test_event_counts_accept_events_objects_mappings_and_structured_arrays():
    events = Events([1, 1, 0], [0, 0, 1], [0.1, 0.2, 0.3], [1, -1, 1], width=2, height=2)
    table = np.zeros(3, dtype=[("x", "u2"), ("y", "u2"), ("t", "f8"), ("p", "i1")])
    table["x"], table["y"], table["t"], table["p"] = events.x, events.y, events.t, events.p
    for given_events in (events, {"x": events.x, "y": events.y, "t": events.t, "p": events.p}, table):
        on, off = event_counts(given_events, (2, 2))
        np.testing.assert_array_equal(on, [[0, 1], [1, 0]])
        np.testing.assert_array_equal(off, [[0, 1], [0, 0]])


def test_bad_inputs_raise_errors_naming_the_value():
    samples = np.zeros((3, 2, 2))
    with pytest.raises(ValueError, match=r"log_intensity must have shape \(T, H, W\), got shape \(2, 2\)"):
        threshold_crossings(samples[0], [0.0, 1.0], contrast_pos=0.2, contrast_neg=0.2)
    with pytest.raises(ValueError, match=r"times must increase strictly, got 0.5 s after 1.0 s at index 2"):
        threshold_crossings(samples, [0.0, 1.0, 0.5], contrast_pos=0.2, contrast_neg=0.2)
    with pytest.raises(ValueError, match=r"times must have shape \(3,\)"):
        threshold_crossings(samples, [0.0, 1.0], contrast_pos=0.2, contrast_neg=0.2)
    with pytest.raises(ValueError, match=r"contrast_neg must be a number or have the sensor shape \(2, 2\)"):
        threshold_crossings(samples, [0.0, 1.0, 2.0], contrast_pos=0.2, contrast_neg=np.ones((3, 3)))
    with pytest.raises(ValueError, match=r"contrast_pos must be finite and > 0 log units, got -0.1"):
        threshold_crossings(samples, [0.0, 1.0, 2.0], contrast_pos=-0.1, contrast_neg=0.2)
    with pytest.raises(ValueError, match=r"refractory must be a finite number >= 0 \(seconds\), got -1"):
        check_refractory_gap({"x": [0], "y": [0], "t": [0.0], "p": [1]}, -1)
    with pytest.raises(TypeError, match="events must have columns x, y, t, p; the mapping has no key 'p'"):
        check_refractory_gap({"x": [0], "y": [0], "t": [0.0]}, 1e-4)
    with pytest.raises(ValueError, match=r"event 0 at \(x=5, y=0\) lies outside the 2 x 2 sensor"):
        event_counts({"x": [5], "y": [0], "t": [0.0], "p": [1]}, (2, 2))
    with pytest.raises(ValueError, match=r"events.p must be \+1 or -1, got 0 at index 0 \(for 0/1 polarities"):
        event_counts({"x": [0], "y": [0], "t": [0.0], "p": [0]}, (2, 2))
    velocity = np.zeros((3, 2, 2, 2))
    with pytest.raises(ValueError, match=r"velocity maps must cover \[t_start, t_end\] = \[0.0, 3.0\] s"):
        integrate_flow(velocity, [0.0, 1.0, 2.0], t_start=0.0, t_end=3.0)
    with pytest.raises(ValueError, match=r"velocity must have shape \(K, H, W, 2\), got \(3, 2, 2, 3\)"):
        integrate_flow(np.zeros((3, 2, 2, 3)), [0.0, 1.0, 2.0], t_start=0.0, t_end=1.0)
    with pytest.raises(ValueError, match=r"displacement must have shape \(2, 2, 2\)"):
        check_flow_integrates(velocity, [0.0, 1.0, 2.0], np.zeros((3, 3, 2)), t_start=0.0, t_end=1.0)
    nothing = check_flow_integrates(velocity, [0.0, 1.0, 2.0], np.zeros((2, 2, 2)), t_start=0.0, t_end=1.0,
                                    displacement_mask=np.zeros((2, 2), bool))
    assert not nothing.passed and "checked nothing" in nothing.message
