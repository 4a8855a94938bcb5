"""Cases of the accuracy runs: the events of one window of a scene and the truth they are scored against.

A case is simulated with a sensor (a :class:`~tsmsim.sensor.SensorConfig`,
or a named :class:`NoiseSetting`), and scored over the pixels the *scene*
fired in the window: the truth and the mask come from the signal run, the
same scene, seed and sensor with shot noise and leak off
(:func:`signal_sensor`). Its thresholds (mismatch included, drawn first from
the seed) and refractory period are the noisy run's, and shot noise does
not move a pixel's reference, so the signal run's events are the noisy
run's signal events, up to the slight shift of crossing times by the leak's
drift and the few crossings a noise event's refractory period hides. So the
same pixels are scored with and without noise, and a noise event at a pixel
the scene left still does not add that pixel to the mask.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from estimator import Window, background_activity_mask, event_mask
from tsmsim.events import Events
from tsmsim.groundtruth import event_flow_truth
from tsmsim.render import make_renderer
from tsmsim.scene import Scene, load_scene
from tsmsim.sensor import SensorConfig
from tsmsim.simulate import simulate_chunks

__all__ = [
    "DEFAULT_T0",
    "NOISE_SETTINGS",
    "AccuracyCase",
    "NoiseSetting",
    "denoised",
    "noise_setting",
    "signal_sensor",
    "simulate_case",
    "simulate_cases",
    "simulate_events",
]

DEFAULT_T0 = 0.05
"""Reference time of the accuracy runs (s): the first with a full 50 ms window."""


@dataclass(frozen=True)
class NoiseSetting:
    """A named sensor for the comparisons.

    Attributes
    ----------
    name : str
        The name the tables print.
    sensor : SensorConfig
        The pixel model of the simulation.
    denoise : bool
        Whether the events go through :func:`estimator.background_activity_filter`
        (its defaults) before estimation.
    """

    name: str
    sensor: SensorConfig
    denoise: bool = False


NOISE_SETTINGS = {setting.name: setting for setting in (
    NoiseSetting("none", SensorConfig()),
    NoiseSetting("realistic", SensorConfig.realistic()),
    NoiseSetting("realistic+baf", SensorConfig.realistic(), denoise=True),
)}
"""The named noise settings: noise-free, :meth:`SensorConfig.realistic`, and the realistic
sensor's events after the background-activity filter."""


def noise_setting(setting: str | NoiseSetting) -> NoiseSetting:
    """``setting`` itself, or the :data:`NOISE_SETTINGS` entry of that name."""
    if isinstance(setting, NoiseSetting):
        return setting
    if setting not in NOISE_SETTINGS:
        raise ValueError(f"unknown noise setting {setting!r}; expected one of {', '.join(NOISE_SETTINGS)} "
                         "or a NoiseSetting")
    return NOISE_SETTINGS[setting]


def signal_sensor(sensor: SensorConfig) -> SensorConfig:
    """``sensor`` without its noise sources (shot noise and leak), for the signal run (see module notes)."""
    return replace(sensor, shot_noise_rate=0.0, leak_rate=0.0)


@dataclass(frozen=True, eq=False)
class AccuracyCase:
    """The events of one estimation window of a scene and the truth they are scored against.

    Attributes
    ----------
    scene : str
        Scene name.
    events : Events
        The simulated events up to ``window.end`` (after the filter where ``noise`` says so).
    window : estimator.Window
        The estimation window ``(t0, tau, dt)``.
    truth : (H, W, 2) float64
        True flow in px over ``(t0, t0 + dt)``, i.e. px per dt.
    mask : (H, W) bool
        Pixels the signal run fired in the window, with valid truth (see module notes).
    noise : str
        Name of the noise setting (:data:`NOISE_SETTINGS`; :func:`simulate_case` names its sensor
        ``"none"`` if noise-free, else ``"custom"``).
    """

    scene: str
    events: Events
    window: Window
    truth: np.ndarray
    mask: np.ndarray
    noise: str = "none"


def _scene(scene: str | Scene) -> Scene:
    return scene if isinstance(scene, Scene) else load_scene(scene)


def simulate_events(scene: Scene, sensor: SensorConfig, *, seed: int, t_end: float) -> Events:
    """The events of ``scene`` from 0 to ``t_end`` s with ``sensor`` and ``seed``."""
    chunks = list(simulate_chunks(scene, sensor, seed=seed, t_end=t_end))
    return Events.concatenate(chunks, width=scene.camera.width, height=scene.camera.height)


def _truth(scene: Scene, signal: Events, window: Window) -> tuple[np.ndarray, np.ndarray]:
    latest = signal.latest_times(window.start, window.end)
    truth, valid = event_flow_truth(make_renderer(scene), window.t0, window.tau, window.dt, latest)
    mask = valid & event_mask(signal, signal.shape, t_start=window.start, t_end=window.end)
    return truth.astype(np.float64), mask


def _check_window(scene: Scene, window: Window) -> None:
    if not (0 <= window.start and window.end <= scene.duration):
        raise ValueError(f"window ({window.start}, {window.end}] s must lie inside the scene's 0..{scene.duration} s")


def denoised(events: Events) -> Events:
    """``events`` after :func:`estimator.background_activity_filter` with its defaults."""
    keep = background_activity_mask(events, events.shape)
    return Events(events.x[keep], events.y[keep], events.t[keep], events.p[keep],
                  width=events.width, height=events.height)


def simulate_cases(scene: str | Scene, noise: tuple[str | NoiseSetting, ...] = ("none",),
                   window: Window = Window(DEFAULT_T0), *, seed: int = 0) -> list[AccuracyCase]:
    """The cases of ``scene`` under each noise setting, simulating each distinct sensor once.

    Parameters
    ----------
    scene : str or Scene
        A scene of the catalogue, a TOML file, or a scene object.
    noise : tuple of str or NoiseSetting
        Keys of :data:`NOISE_SETTINGS` or settings; settings that share a sensor
        (``"realistic"`` and ``"realistic+baf"``) share its simulation.
    window : estimator.Window
        The estimation window (default ``t0`` = :data:`DEFAULT_T0` with the paper's tau and dt);
        ``(window.start, window.end]`` must lie inside the scene's duration.
    seed : int
        Random seed of every simulation.

    Returns
    -------
    list of AccuracyCase
        One per setting, in order; truth and mask from the signal run (see module notes),
        which is the run itself for a sensor without shot noise and leak.
    """
    scene = _scene(scene)
    settings = [noise_setting(n) for n in noise]
    _check_window(scene, window)
    runs: dict[SensorConfig, Events] = {}
    truths: dict[SensorConfig, tuple[np.ndarray, np.ndarray]] = {}

    def run(sensor: SensorConfig) -> Events:
        if sensor not in runs:
            runs[sensor] = simulate_events(scene, sensor, seed=seed, t_end=window.end)
        return runs[sensor]

    cases = []
    for setting in settings:
        events = run(setting.sensor)
        quiet = signal_sensor(setting.sensor)
        if quiet not in truths:
            truths[quiet] = _truth(scene, run(quiet), window)
        truth, mask = truths[quiet]
        cases.append(AccuracyCase(scene.name, denoised(events) if setting.denoise else events, window, truth, mask,
                                  setting.name))
    return cases


def simulate_case(scene: str | Scene, window: Window = Window(DEFAULT_T0), *,
                  sensor: SensorConfig = SensorConfig(), seed: int = 0) -> AccuracyCase:
    """Simulate ``scene`` up to ``window.end`` with ``sensor`` and pair the events with their truth.

    Parameters are those of :func:`simulate_cases`, with one sensor (default noise-free);
    the case's ``noise`` is ``"none"`` for the default sensor, else ``"custom"``.
    """
    setting = NoiseSetting("none" if sensor == SensorConfig() else "custom", sensor)
    return simulate_cases(scene, (setting,), window, seed=seed)[0]
