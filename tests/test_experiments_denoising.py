"""The background-activity filter on the simulator's noise (tsmsim.experiments.denoising)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tsmsim.experiments.cases import simulate_events
from tsmsim.experiments.denoising import denoise_markdown, denoise_rows, noise_labels
from tsmsim.scene import scene_from_dict
from tsmsim.sensor import SensorConfig

T_END = 0.055  # s: the events of the window t0 = 50 ms, dt = 5 ms
REALISTIC = SensorConfig.realistic()


def tiny(name, background, foreground=()):
    return scene_from_dict({"name": name, "duration": 0.06, "camera": {"width": 96, "height": 72},
                            "background": background, "foreground": list(foreground)})


DARK = {"texture": {"kind": "uniform", "width": 120, "height": 90, "value": 0.2}}
RECTANGLE = tiny("tiny_rectangle", DARK, [{
    "origin": [30.0, 24.0], "texture": {"kind": "uniform", "width": 30, "height": 20, "value": 0.8},
    "motion": {"kind": "affine", "velocity": [200.0, 100.0]}}])
STATIC = tiny("tiny_static", {"texture": {"kind": "photo", "name": "camera"}})


def test_noise_labels_find_exactly_the_events_the_quiet_run_lacks():
    noisy = simulate_events(RECTANGLE, REALISTIC, seed=1, t_end=T_END)
    quiet = simulate_events(RECTANGLE, replace(REALISTIC, shot_noise_rate=0.0), seed=1, t_end=T_END)
    noise = noise_labels(noisy, quiet)
    expected = 1.0 * 96 * 72 * T_END  # Poisson mean of the shot noise
    assert abs(noise.sum() - expected) <= 5 * np.sqrt(expected)
    # The quiet run's events are the noisy run's others, less the few a noise event's refractory period hid.
    assert 0 <= len(quiet) - (~noise).sum() <= 0.01 * len(quiet)
    assert not noise_labels(quiet, quiet).any()


def test_filter_keeps_a_moving_rectangle_and_removes_realistic_noise():
    (row,) = denoise_rows(RECTANGLE, t_end=T_END)
    assert row.n_signal > 2000 and row.n_noise > 200
    assert row.signal_kept_pct >= 95 and row.noise_removed_pct >= 80  # measured 99.4 and 90.8


def test_filter_removes_nearly_all_noise_of_a_static_scene():
    rows = denoise_rows(STATIC, t_end=T_END, windows_s=(0.002, 0.005, 0.02))
    assert all(r.n_signal == 0 and r.n_noise > 200 for r in rows)
    removed = [r.noise_removed_pct for r in rows]
    assert removed == sorted(removed, reverse=True)  # a longer window lets more noise through
    assert removed[1] >= 92  # 1 - exp(-8 x 1 Hz x 5 ms) = 96 % inside the sensor
    assert "| tiny_static | 5 | 1 | 0 |" in denoise_markdown(rows)


def test_noise_free_sensor_is_refused():
    with pytest.raises(ValueError, match="shot_noise_rate must be > 0 Hz .*got 0.0"):
        denoise_rows(RECTANGLE, SensorConfig(), t_end=T_END)
