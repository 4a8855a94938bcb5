"""Scene -> events: render at adaptively chosen times and run the pixel model.

The loop renders the scene at ``t``, asks the motion model for the largest
image speed (at both ends of the proposed step), picks the next render time
so that no pixel moves more than ``lambda`` px (and, optionally, no pixel's log intensity changes by more than
``max_log_change``), renders again and lets the pixel model turn the pair of
samples into events. :func:`simulate_chunks` yields the events in time-ordered
chunks (bounded memory, for streaming to disk); :func:`simulate` collects them.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from tsmsim.events import Events
from tsmsim.groundtruth import GroundTruth, compute_ground_truth, max_speed
from tsmsim.render.planar import PlanarRenderer
from tsmsim.scene.scene import Scene
from tsmsim.sensor import (
    PixelModel,
    SamplingConfig,
    SensorConfig,
    log_intensity,
    max_log_rate,
    next_sample_time_checked,
)

__all__ = ["SimulationResult", "default_ground_truth_times", "simulate", "simulate_chunks"]

CHUNK_EVENTS = 1_000_000
"""Events gathered before a chunk is yielded (bounds memory while streaming)."""

GT_DT = 0.005
"""Default interval (s) of the ground-truth displacement maps: the paper's dt."""
GT_PERIOD = 0.010
"""Default spacing (s) of ground-truth samples."""


@dataclass(frozen=True)
class SimulationResult:
    """Events of a run, their ground truth and the render times used."""

    events: Events
    ground_truth: GroundTruth
    render_times: np.ndarray


def _window(scene: Scene, t_start: float, t_end: float | None) -> tuple[float, float]:
    t_end = scene.duration if t_end is None else float(t_end)
    if not (np.isfinite(t_start) and np.isfinite(t_end) and t_end > t_start):
        raise ValueError(f"simulation window must satisfy t_start < t_end, got t_start={t_start}, t_end={t_end}")
    return float(t_start), t_end


def simulate_chunks(
    scene: Scene,
    sensor: SensorConfig = SensorConfig(),
    sampling: SamplingConfig = SamplingConfig(),
    seed: int | np.random.Generator = 0,
    supersampling: int = 1,
    t_start: float = 0.0,
    t_end: float | None = None,
    progress: Callable[[float], None] | None = None,
    render_times: list[float] | None = None,
) -> Iterator[Events]:
    """Yield the events of ``scene`` in time-ordered chunks.

    Parameters
    ----------
    scene : Scene
        What to simulate.
    sensor : SensorConfig
        Pixel model parameters (thresholds, noise, refractory period).
    sampling : SamplingConfig
        Adaptive render-time rules.
    seed : int or numpy.random.Generator
        Seeds threshold mismatch and noise; the same seed gives the same events.
    supersampling : int
        Render samples per pixel along each axis.
    t_start, t_end : float
        Time window in seconds (``t_end`` defaults to the scene's duration).
    progress : callable, optional
        Called with the current time after each render.
    render_times : list, optional
        If given, every render time is appended to it.
    """
    t0, t1 = _window(scene, t_start, t_end)
    renderer = PlanarRenderer(scene, supersampling)
    h, w = scene.shape
    model = PixelModel(height=h, width=w, config=sensor, seed=seed)
    t = t0
    image = renderer.render(t)
    model.reset(image, t)
    if render_times is not None:
        render_times.append(t)
    use_brightness = sampling.max_log_change is not None
    log_prev = log_intensity(image, sensor.log_eps) if use_brightness else None
    log_rate, pending, n_pending = 0.0, [], 0
    speeds: dict[float, float] = {}  # a step's end speed is the next step's start speed

    def speed_at(when: float) -> float:
        if when not in speeds:
            speeds.clear()  # only the latest times are asked again
            speeds[when] = max_speed(renderer, when)
        return speeds[when]

    while t < t1:
        t_next = next_sample_time_checked(t, t1, speed_at, sampling, log_rate)
        image = renderer.render(t_next)
        chunk = model.step(image, t_next)
        if use_brightness:
            log_now = log_intensity(image, sensor.log_eps)
            log_rate = max_log_rate(log_prev, log_now, t_next - t)
            log_prev = log_now
        t = t_next
        if render_times is not None:
            render_times.append(t)
        if progress is not None:
            progress(t)
        if len(chunk):
            pending.append(chunk)
            n_pending += len(chunk)
        if n_pending >= CHUNK_EVENTS:
            yield Events.concatenate(pending, width=w, height=h)
            pending, n_pending = [], 0
    if pending:
        yield Events.concatenate(pending, width=w, height=h)


def default_ground_truth_times(t_start: float, t_end: float, period: float = GT_PERIOD,
                               dt: float = GT_DT) -> tuple[np.ndarray, np.ndarray]:
    """Sample times every ``period`` s and ``(t, t + dt)`` intervals within the window."""
    if not period > 0 or not dt > 0:
        raise ValueError(f"ground-truth period and dt must be > 0 s, got period={period}, dt={dt}")
    times = np.arange(t_start, t_end + 1e-12, period)
    intervals = np.array([(t, t + dt) for t in times if t + dt <= t_end + 1e-12]).reshape(-1, 2)
    return times, intervals


def simulate(
    scene: Scene,
    sensor: SensorConfig = SensorConfig(),
    sampling: SamplingConfig = SamplingConfig(),
    seed: int | np.random.Generator = 0,
    supersampling: int = 1,
    t_start: float = 0.0,
    t_end: float | None = None,
    gt_times=None,
    gt_intervals=None,
) -> SimulationResult:
    """Simulate ``scene`` in memory: events, ground truth and render times.

    ``gt_times`` (s) and ``gt_intervals`` (``(t0, t1)`` pairs in s) choose the
    ground-truth samples; both default to :func:`default_ground_truth_times`.
    Other parameters are those of :func:`simulate_chunks`.
    """
    t0, t1 = _window(scene, t_start, t_end)
    times: list[float] = []
    chunks = list(simulate_chunks(scene, sensor, sampling, seed, supersampling, t0, t1, render_times=times))
    h, w = scene.shape
    default_times, default_intervals = default_ground_truth_times(t0, t1)
    gt = compute_ground_truth(
        PlanarRenderer(scene, supersampling),
        default_times if gt_times is None else gt_times,
        default_intervals if gt_intervals is None else gt_intervals,
    )
    return SimulationResult(Events.concatenate(chunks, width=w, height=h), gt, np.asarray(times))
