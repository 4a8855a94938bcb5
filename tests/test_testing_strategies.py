"""Laws of the hypothesis strategies of tsmsim.testing: valid draws, bounds that hold, small shrunk cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import find, given, settings
from hypothesis import strategies as st

from estimator import Window
from tsmsim.events import Events
from tsmsim.groundtruth import max_speed
from tsmsim.render.planar import PlanarRenderer
from tsmsim.scene import scene_from_dict
from tsmsim.sensor import SensorConfig
from tsmsim.testing import strategies as tst

FEW = settings(max_examples=4)
"""Examples per texture or motion kind: each builds a scene."""
WINDOW = tst.DEFAULT_WINDOW


def _largest_speed(scene: dict) -> float:
    """Largest image speed (px/s) over the frame at 9 times of the scene's duration."""
    renderer = PlanarRenderer(scene_from_dict(scene))
    return max(max_speed(renderer, float(t)) for t in np.linspace(0.0, scene["duration"], 9))


@pytest.mark.parametrize("kind", tst.TEXTURE_KINDS)
@FEW
@given(data=st.data())
def test_every_texture_kind_makes_scenes_the_loader_accepts(kind, data):
    scene = data.draw(tst.scenes(tst.textures((kind,))))
    built = scene_from_dict(scene)
    assert built.shape == tst.DEFAULT_SHAPE and built.duration == tst.scene_duration(WINDOW) > WINDOW.end
    assert len(built.foreground) == len(scene.get("foreground", []))


@pytest.mark.parametrize("kind", tst.MOTION_KINDS)
@FEW
@given(data=st.data())
def test_drawn_motions_stay_within_their_speed_bounds(kind, data):
    window = Window(0.07, 0.04, 0.004)
    fragment = tst.textures(("checkerboard",))
    scene = data.draw(tst.scenes(fragment, tst.motions((kind,), window=window, min_speed=0.5, max_speed=1.5),
                                 window=window))
    fastest = _largest_speed(scene) * window.dt  # px per dt
    assert fastest <= 1.5 * (1 + 1e-9)
    if kind != "homography":  # bounded below by its closed-form estimate only
        assert fastest >= 0.5 * (1 - 1e-3)


@FEW
@given(motion=tst.motions(("speed_change",)))
def test_a_speed_change_happens_inside_the_window(motion):
    times, values = motion["translation"]["times"], np.array(motion["translation"]["values"])
    assert WINDOW.start < times[1] < WINDOW.end and times[-1] == tst.scene_duration(WINDOW)
    before = values[1] / times[1]
    after = (values[2] - values[1]) / (times[2] - times[1])
    assert np.all(np.isfinite(before)) and np.all(np.isfinite(after))


def test_sprites_keep_their_place_and_angle_at_t0_under_a_rotation_about_another_centre():
    layer = {"origin": [14.5, 29.5], "texture": {"kind": "uniform", "width": 12, "height": 2, "value": 0.85},
             "motion": {"kind": "affine", "center": [20.0, 30.0], "angle": {"times": [0.0, 1.0], "values": [1.2, 1.2]}}}
    fragment = {"background": {"texture": {"kind": "uniform", "width": 8, "height": 8, "value": 0.15}},
                "foreground": [layer]}
    motion = {"kind": "affine", "angular_velocity": 3.0, "center": [5.0, 7.0]}
    scene = find(tst.scenes(st.just(fragment), st.just(motion)), lambda s: True)
    moved = scene_from_dict(scene).foreground[0].motion
    h, w = layer["texture"]["height"], layer["texture"]["width"]
    centre = moved.homography(0.0) @ [(w - 1) / 2, (h - 1) / 2, 1.0]
    np.testing.assert_allclose(centre[:2] / centre[2], layer["motion"]["center"], atol=1e-9)
    assert moved.angle.value(0.0)[0] == pytest.approx(layer["motion"]["angle"]["values"][0])
    assert moved.angle.derivative(0.02)[0] == pytest.approx(3.0)


@given(config=tst.sensor_configs(thresholds=(0.15, 0.3), max_mismatch=0.02, max_shot_noise_rate=2.0))
def test_sensor_configs_are_valid_and_within_bounds(config):
    assert isinstance(config, SensorConfig)
    if config != SensorConfig.realistic():
        assert 0.15 <= config.contrast_threshold_pos <= 0.3 and 0.15 <= config.contrast_threshold_neg <= 0.3
        assert config.threshold_mismatch <= 0.02 and config.shot_noise_rate <= 2.0


def test_sensor_configs_shrink_to_the_noise_free_default_and_offer_the_realistic_preset():
    assert find(tst.sensor_configs(), lambda c: True) == SensorConfig()
    assert find(tst.sensor_configs(), lambda c: c.shot_noise_rate > 0) == SensorConfig.realistic()


@given(window=tst.windows(t0=(0.07, 0.12), tau=(0.02, 0.06), dt=(0.002, 0.02)))
def test_windows_are_valid_and_within_bounds(window):
    assert isinstance(window, Window)
    assert 0.07 <= window.t0 <= 0.12 and 0.02 <= window.tau <= 0.06
    assert 0.002 <= window.dt <= min(0.02, window.tau / 2)
    assert window.start >= tst.SIMULATION_LEAD - 1e-12


@given(events=tst.events(7, 5, max_events=30, window=WINDOW))
def test_events_are_valid_sorted_and_inside_the_sensor(events):
    assert isinstance(events, Events) and events.shape == (5, 7)
    events.validate()
    assert np.all(np.diff(events.t) >= 0)
    assert np.all((events.t > WINDOW.start - WINDOW.dt - 1e-12) & (events.t < WINDOW.end + WINDOW.dt + 1e-12))


@FEW
@given(events=tst.events(4, 4, max_events=20, window=WINDOW, all_edges=True))
def test_events_fall_exactly_on_every_edge_of_the_window_when_asked(events):
    edges = tst.window_edge_times(WINDOW)
    assert set(edges) <= set(events.t.tolist())
    assert WINDOW.start in edges and WINDOW.end in edges and WINDOW.t0 in edges
    assert np.nextafter(WINDOW.start, 1.0) in edges  # the first time inside (start, end]


def test_events_often_share_a_time_and_shrink_to_two_of_them():
    shared = find(tst.events(8, 8), lambda e: len(e) >= 2 and np.any(np.diff(e.t) == 0))
    assert len(shared) == 2 and shared.t[0] == shared.t[1]


def test_scenes_shrink_to_a_still_step_edge():
    scene = find(tst.scenes(), lambda s: True)
    assert scene["background"]["texture"]["kind"] == "bars" and scene["background"]["motion"]["velocity"] == [0, 0]
    assert "foreground" not in scene


def test_motions_shrink_to_a_translation_along_x():
    motion = find(tst.motions(), lambda m: m.get("velocity", [0, 0])[0] * WINDOW.dt > 0.5)
    assert motion == {"kind": "affine", "velocity": [1.0 / WINDOW.dt, 0.0]}


def test_sprites_shrink_to_one_small_sprite():
    fragment = find(tst.textures(("step_edge", "line_segments", "dots")), lambda f: f["foreground"])
    (sprite,) = fragment["foreground"]
    assert (sprite["texture"]["width"], sprite["texture"]["height"]) in {(8, 1), (2, 2)}  # a segment or a dot


@settings(max_examples=3)
@given(case=tst.simulated_windows(textures=tst.textures(("checkerboard", "step_edge")), motion_kinds=("translation",),
                                  min_speed=0.5))
def test_simulated_windows_carry_the_exact_flow_of_their_translation(case):
    velocity = np.array(case.scene["background"]["motion"]["velocity"])
    assert case.flow.shape == case.shape + (2,) and case.mask.shape == case.shape
    assert case.mask.sum() > 0 and case.events.t[-1] <= case.window.end
    np.testing.assert_allclose(case.flow[case.mask], np.broadcast_to(velocity * case.window.dt, (case.mask.sum(), 2)),
                               atol=1e-5)


def test_the_default_scene_simulates_to_its_flow_in_px_per_dt():
    case = tst.simulate_window(tst.default_scene())
    assert case.mask.sum() > 0.5 * case.mask.size
    np.testing.assert_allclose(case.flow[case.mask], np.broadcast_to([1.0, 0.5], (case.mask.sum(), 2)), atol=1e-5)
    assert len(case.events.between(case.window.start, case.window.end)) > 0


@pytest.mark.parametrize("call", [
    lambda: tst.textures(("cloud",)), lambda: tst.motions(("wobble",)), lambda: tst.motions(min_speed=2, max_speed=1),
    lambda: tst.windows(tau=(0.05, 0.01)), lambda: tst.events(0, 3), lambda: tst.events(3, 3, all_edges=True),
    lambda: tst.sensor_configs(thresholds=(0.001, 0.2)), lambda: tst.scenes(shape=(1, 8)),
])
def test_bad_bounds_are_refused_where_they_are_given(call):
    with pytest.raises(ValueError):
        call()


def test_the_documented_default_window_starts_after_the_simulation_lead():
    assert math.isclose(WINDOW.start, tst.SIMULATION_LEAD) and WINDOW.tau == 0.05 and WINDOW.dt == 0.005
