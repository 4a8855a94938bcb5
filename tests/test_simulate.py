"""Scene -> events end to end: silence, determinism, sampling bound, streaming."""

import numpy as np
import pytest

from tsmsim.events import Events
from tsmsim.groundtruth import layer_displacement
from tsmsim.io import read_events, read_ground_truth, read_metadata, read_scene_toml
from tsmsim.scene import load_scene, scene_from_dict
from tsmsim.sensor import SamplingConfig, SensorConfig
from tsmsim.simulate import simulate, simulate_chunks

STATIC = {
    "duration": 0.05,
    "camera": {"width": 64, "height": 48},
    "background": {"texture": {"kind": "photo", "name": "brick"}},
    "foreground": [{"origin": [10.0, 10.0], "texture": {"kind": "uniform", "width": 20, "height": 10}}],
}


def _small(name: str):
    """A bundled scene shortened to 30 ms, to keep the tests fast."""
    import dataclasses

    scene = load_scene(name)
    return dataclasses.replace(scene, duration=0.03)


def test_static_scene_without_noise_gives_no_events():
    result = simulate(scene_from_dict(STATIC))
    assert len(result.events) == 0
    # Nothing moves, so the motion rule sets no rate and there is no floor: the two ends only.
    np.testing.assert_array_equal(result.render_times, [0.0, scene_from_dict(STATIC).duration])
    with_floor = simulate(scene_from_dict(STATIC), sampling=SamplingConfig(min_rate=200.0))
    assert len(with_floor.events) == 0 and len(with_floor.render_times) > 10


def test_noise_needs_no_renders_of_a_still_scene():
    # Shot noise is drawn per interval, uniformly in time: two renders give the same rate as many.
    sensor = SensorConfig(shot_noise_rate=50.0)
    sparse = simulate(scene_from_dict(STATIC), sensor, seed=3)
    dense = simulate(scene_from_dict(STATIC), sensor, sampling=SamplingConfig(min_rate=1000.0), seed=3)
    pixels = STATIC["camera"]["width"] * STATIC["camera"]["height"]
    expected = 50.0 * pixels * scene_from_dict(STATIC).duration
    for result in (sparse, dense):
        assert abs(len(result.events) - expected) < 5 * np.sqrt(expected)


def test_same_seed_gives_identical_events_and_another_seed_differs():
    scene = _small("rectangle")
    sensor = SensorConfig(threshold_mismatch=0.03, shot_noise_rate=20.0, leak_rate=1.0, refractory_period=1e-4)
    a = simulate(scene, sensor, seed=7).events
    b = simulate(scene, sensor, seed=7).events
    c = simulate(scene, sensor, seed=8).events
    assert len(a) > 1000
    for field in ("x", "y", "t", "p"):
        assert getattr(a, field).tobytes() == getattr(b, field).tobytes()
    assert a != c


@pytest.mark.parametrize("name", ["rectangle", "speed_change", "zoom", "objects"])
def test_adaptive_sampling_keeps_every_pixel_within_lambda(name):
    scene = _small(name)
    lam = 0.4
    times = simulate(scene, sampling=SamplingConfig(max_displacement=lam, min_rate=200.0)).render_times
    assert np.all(np.diff(times) > 0) and times[0] == 0.0 and times[-1] == pytest.approx(scene.duration)
    h, w = scene.shape
    ys, xs = np.mgrid[0:h:4, 0:w:4].astype(float)
    pts = np.stack([xs, ys, np.ones_like(xs)], -1).reshape(-1, 3)
    worst = 0.0
    for t0, t1 in zip(times[:-1], times[1:]):
        for layer in scene.layers:
            d, front = layer_displacement(layer.motion, t0, t1, pts)
            worst = max(worst, float(np.hypot(d[front, 0], d[front, 1]).max()))
    assert worst <= lam * (1 + 1e-9)
    assert worst > 0.5 * lam  # the bound is used, not oversampled by orders of magnitude


def test_events_are_time_sorted_in_the_window_with_both_polarities():
    scene = _small("checkerboard")
    ev = simulate(scene).events
    ev.validate()
    assert ev.t[0] > 0 and ev.t[-1] <= scene.duration
    assert set(np.unique(ev.p)) == {-1, 1}


def test_rectangle_fires_only_along_its_path():
    scene = _small("rectangle")
    ev = simulate(scene).events
    # The rectangle spans x 130..209, y 120..169 at t=0 and moves by (12, -6) px in 30 ms.
    assert ev.x.min() >= 129 and ev.x.max() <= 222
    assert ev.y.min() >= 113 and ev.y.max() <= 170
    on_leading_edge = (ev.x > 210) & (ev.y > 125) & (ev.y < 160)
    assert np.all(ev.p[on_leading_edge] == 1)  # bright rectangle arriving over dark background


def test_streamed_chunks_equal_the_in_memory_run(monkeypatch):
    import tsmsim.simulate as sim

    scene = _small("objects")
    whole = simulate(scene).events
    monkeypatch.setattr(sim, "CHUNK_EVENTS", 1000)
    chunks = list(simulate_chunks(scene))
    assert len(chunks) > 3
    assert Events.concatenate(chunks, width=scene.camera.width, height=scene.camera.height) == whole


def test_simulation_to_a_file_is_self_describing(tmp_path, monkeypatch):
    import tsmsim.simulate as sim

    monkeypatch.setattr(sim, "GT_BATCH", 2)  # ground truth computed and written two samples at a time
    out = tmp_path / "rect.h5"
    summary = sim.simulate_to_file(load_scene("rectangle"), out, t_end=0.02, seed=3)
    assert summary.path == out and summary.n_velocity_maps == 3 and summary.n_displacement_maps == 2
    events = read_events(out)
    assert len(events) > 1000 and events.t.max() <= 0.02
    gt = read_ground_truth(out)
    assert gt.times.tolist() == pytest.approx([0.0, 0.01, 0.02])
    np.testing.assert_allclose(gt.intervals, [[0.0, 0.005], [0.01, 0.015]], atol=1e-12)
    np.testing.assert_allclose(gt.displacement[0][140, 150], [2.0, -1.0], atol=1e-6)
    assert 'name = "rectangle"' in read_scene_toml(out)
    assert read_metadata(out)["seed"] == 3 and read_metadata(out)["textures"] == []


@pytest.mark.parametrize("batch", [1, 3])
def test_ground_truth_in_the_file_is_the_renderers_whatever_the_batch(tmp_path, monkeypatch, batch):
    """The file holds compute_ground_truth's maps bit for bit, however many go to the file at once
    (1, the default: the renderer's own arrays; 3: batches, the last one short)."""
    import tsmsim.simulate as sim
    from tsmsim.groundtruth import compute_ground_truth
    from tsmsim.render import make_renderer

    monkeypatch.setattr(sim, "GT_BATCH", batch)
    scene = _small("objects")
    out = tmp_path / "objects.h5"
    sim.simulate_to_file(scene, out, t_end=0.03, gt_period=0.005, gt_dt=0.004)
    times, intervals = sim.default_ground_truth_times(0.0, 0.03, 0.005, 0.004)
    assert len(times) == 7 and len(intervals) == 6  # one velocity map more: the last has no interval
    expected = compute_ground_truth(make_renderer(scene), times, intervals)
    found = read_ground_truth(out)
    assert found == expected
    assert found.velocity_mask.any() and not found.velocity_mask.all()  # a scene with edges: masks vary
