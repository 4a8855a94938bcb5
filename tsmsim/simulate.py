"""Scene -> events: render at adaptively chosen times and run the pixel model.

The loop renders the scene at ``t``, asks the renderer for the largest
image speed (at the start of the proposed step, then a bound over the whole
step), picks the next render time so that no pixel moves more than
``lambda`` px (and, optionally, no pixel's log intensity changes by more than
``max_log_change``), renders again and lets the pixel model turn the pair of
samples into events. :func:`simulate_chunks` yields the events in time-ordered
chunks (bounded memory, for streaming to disk); :func:`simulate` collects them.

Any :class:`tsmsim.render.Renderer` can be simulated: the loop only calls its
``render``, ``max_speed`` and ``speed_bound``, and the ground truth its
``velocity`` and ``displacement``.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from tsmsim.events import Events
from tsmsim.groundtruth import GroundTruth, compute_ground_truth
from tsmsim.render.base import Renderer
from tsmsim.render import make_renderer
from tsmsim.scene.scene import Scene
from tsmsim.sensor import (
    PixelModel,
    SamplingConfig,
    SensorConfig,
    log_intensity,
    max_log_rate,
    next_sample_time_checked,
)

__all__ = [
    "GT_BATCH", "STAGES", "SimulationResult", "SimulationSummary", "default_ground_truth_times", "simulate",
    "simulate_chunks", "simulate_to_file",
]

STAGES = ("render", "speed", "pixel_model", "ground_truth", "write")
"""The stages whose wall seconds :func:`simulate_chunks` and :func:`simulate_to_file` add up in ``stage_seconds``:
rendering, the speed bounds of the sampler, the pixel model (threshold crossings and the
sort by time), the ground-truth maps, and compressing and writing the file."""

CHUNK_EVENTS = 1_000_000
"""Events gathered before a chunk is yielded (bounds memory while streaming)."""

GT_DT = 0.005
"""Default interval (s) of the ground-truth displacement maps: the paper's dt."""
GT_PERIOD = 0.010
"""Default spacing (s) of ground-truth samples."""

GT_BATCH = 1
"""Ground-truth samples computed and written at a time by :func:`simulate_to_file` (bounds memory).
With 1 each map goes from the renderer to the file as it is (no batch arrays to fill: at 100 Hz
the copies and the page faults of fresh batch arrays cost as much as the maps' kernels)."""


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
    renderer: Renderer | None = None,
    stage_seconds: dict[str, float] | None = None,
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
    renderer : Renderer, optional
        What renders ``scene`` (default: the scene's own,
        :func:`tsmsim.render.make_renderer` with ``supersampling``).
    stage_seconds : dict, optional
        Wall seconds of the stages ``"render"``, ``"speed"`` and
        ``"pixel_model"`` (see :data:`STAGES`) are added to it.
    """
    t0, t1 = _window(scene, t_start, t_end)
    renderer = make_renderer(scene, supersampling) if renderer is None else renderer
    timer = _StageTimer(stage_seconds)
    h, w = scene.shape
    model = PixelModel(height=h, width=w, config=sensor, seed=seed)
    t = t0
    with timer("render"):
        image = renderer.render(t)
    model.reset(image, t)
    if render_times is not None:
        render_times.append(t)
    use_brightness = sampling.max_log_change is not None
    log_prev = log_intensity(image, sensor.log_eps) if use_brightness else None
    log_rate, pending, n_pending = 0.0, [], 0
    while t < t1:
        with timer("speed"):
            t_next = next_sample_time_checked(t, t1, renderer.max_speed, sampling, log_rate, renderer.speed_bound)
        with timer("render"):
            image = renderer.render(t_next)
        with timer("pixel_model"):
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


class _StageTimer:
    """``with timer("stage"):`` adds the block's wall seconds to ``seconds[stage]`` (nothing if None)."""

    def __init__(self, seconds: dict[str, float] | None):
        self._seconds = seconds
        self._stage = ""
        self._started = 0.0

    def __call__(self, stage: str) -> "_StageTimer":
        self._stage = stage
        return self

    def __enter__(self) -> None:
        self._started = time.perf_counter()

    def __exit__(self, *exc) -> None:
        if self._seconds is not None:
            elapsed = time.perf_counter() - self._started
            self._seconds[self._stage] = self._seconds.get(self._stage, 0.0) + elapsed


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
        make_renderer(scene, supersampling),
        default_times if gt_times is None else gt_times,
        default_intervals if gt_intervals is None else gt_intervals,
    )
    return SimulationResult(Events.concatenate(chunks, width=w, height=h), gt, np.asarray(times))


def _ground_truth_batch(renderer: Renderer, times: np.ndarray, intervals: np.ndarray) -> GroundTruth:
    """:func:`compute_ground_truth` of ``times`` and ``intervals``; for at most one of each, the
    renderer's own maps seen as stacks of one (no copy), asked in the same order."""
    if len(times) > 1 or len(intervals) > 1:
        return compute_ground_truth(renderer, times, intervals)
    h, w = renderer.shape
    vel, vmask = np.empty((0, h, w, 2), np.float32), np.empty((0, h, w), bool)
    disp, dmask = vel, vmask
    if len(times):
        values, mask = renderer.velocity(float(times[0]))
        vel, vmask = values[None], mask[None]
    if len(intervals):
        values, mask = renderer.displacement(float(intervals[0, 0]), float(intervals[0, 1]))
        disp, dmask = values[None], mask[None]
    return GroundTruth(times, vel, vmask, intervals, disp, dmask)


@dataclass(frozen=True)
class SimulationSummary:
    """What :func:`simulate_to_file` wrote.

    Attributes
    ----------
    scene : str
        The scene's name.
    path : pathlib.Path
        The file written.
    n_events, n_renders : int
        Events written and render times used.
    t_start, t_end : float
        Simulated window in seconds.
    seconds : float
        Wall time of the event simulation (ground truth excluded), seconds.
    n_velocity_maps, n_displacement_maps : int
        Ground-truth samples written (0 for files that hold events only).
    total_seconds : float
        Wall time of the whole run: events, ground truth and the file.
    stage_seconds : dict
        Wall seconds per stage of :data:`STAGES`.
    """

    scene: str
    path: Path
    n_events: int
    n_renders: int
    t_start: float
    t_end: float
    seconds: float
    n_velocity_maps: int
    n_displacement_maps: int
    total_seconds: float = float("nan")
    stage_seconds: dict = field(default_factory=dict)

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall second of the whole run (above 1: faster than real time)."""
        return (self.t_end - self.t_start) / self.total_seconds if self.total_seconds > 0 else float("nan")


def simulate_to_file(
    scene: Scene,
    path: str | os.PathLike,
    *,
    sensor: SensorConfig = SensorConfig(),
    sampling: SamplingConfig = SamplingConfig(),
    seed: int = 0,
    supersampling: int = 1,
    t_start: float = 0.0,
    t_end: float | None = None,
    gt_period: float = GT_PERIOD,
    gt_dt: float = GT_DT,
    progress: Callable[[float], None] | None = None,
) -> SimulationSummary:
    """Simulate ``scene`` straight into an event file, streamed with bounded memory.

    The file (format by suffix, see :mod:`tsmsim.io`) gets the events, the
    ground truth at the times of :func:`default_ground_truth_times`, the
    scene's TOML text and the run's metadata (seed, sensor and sampling
    settings, and where each file texture came from, see
    :func:`tsmsim.scene.texture_manifest`), so that the scene can be rebuilt
    from the file alone. Text files hold events only. The file appears
    complete or not at all (written under a temporary name, then renamed).

    Parameters
    ----------
    scene : Scene
        What to simulate.
    path : path-like
        Output file; an existing file is replaced (check with
        :func:`tsmsim.io.check_output` first).
    sensor, sampling, seed, supersampling, t_start, t_end, progress
        As for :func:`simulate_chunks`.
    gt_period : float
        Seconds between ground-truth velocity samples, ``> 0``.
    gt_dt : float
        Interval in seconds of each displacement map, ``> 0``.

    Returns
    -------
    SimulationSummary
    """
    from tsmsim.io import FORMATS, EventFileWriter
    from tsmsim.scene import texture_manifest

    t0, t1 = _window(scene, t_start, t_end)
    times, intervals = default_ground_truth_times(t0, t1, gt_period, gt_dt)
    file_format = FORMATS.get(Path(path).suffix.lower())  # unknown: the writer says so
    events_only = bool(file_format and file_format.EVENTS_ONLY)
    metadata = {
        "scene": scene.name, "seed": int(seed), "t_start": t0, "t_end": t1, "supersampling": int(supersampling),
        "sensor": asdict(sensor), "sampling": asdict(sampling), "textures": texture_manifest(scene),
        "gt_period": float(gt_period), "gt_dt": float(gt_dt),
    }
    if events_only:
        times, intervals = times[:0], intervals[:0]
    render_times: list[float] = []
    stages: dict[str, float] = dict.fromkeys(STAGES, 0.0)
    timer = _StageTimer(stages)
    started = time.perf_counter()
    renderer = make_renderer(scene, supersampling)
    with EventFileWriter(path, width=scene.camera.width, height=scene.camera.height,
                         scene_toml=None if events_only else scene.source,
                         metadata=None if events_only else metadata) as writer:
        for chunk in simulate_chunks(scene, sensor, sampling, seed, supersampling, t0, t1, progress=progress,
                                     render_times=render_times, renderer=renderer, stage_seconds=stages):
            with timer("write"):
                writer.append(chunk)
        elapsed = time.perf_counter() - started
        for start in range(0, max(len(times), len(intervals)), GT_BATCH):  # bounded memory
            batch = slice(start, start + GT_BATCH)
            with timer("ground_truth"):
                truth = _ground_truth_batch(renderer, times[batch], intervals[batch])
            with timer("write"):
                writer.write_ground_truth(truth)
        n_events = writer.n_events
        closing = time.perf_counter()
    stages["write"] += time.perf_counter() - closing  # the final flush and rename
    return SimulationSummary(scene.name, writer.path, n_events, len(render_times), t0, t1, elapsed,
                             len(times), len(intervals), time.perf_counter() - started, stages)
