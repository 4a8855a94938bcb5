"""Estimate flow from an event file and score it against the file's ground truth.

The library behind ``tsmsim estimate`` and ``tsmsim evaluate``:
:func:`estimate_file` runs an estimator on the events of one
:class:`estimator.Window`, :func:`flow_truth` gives the true flow over the
same window, and :func:`evaluate_flow_file` compares the two on the default
mask of this project: pixels with at least one event in the window
``(t0 - tau, t0 + dt]`` and valid ground truth.

Over a whole recording: :func:`times_every` and :func:`check_times` choose
the reference times whose windows fit in it, :func:`estimate_sequence`
estimates their flows in parallel (:func:`tsmsim.executor.run_tasks`, each
task reading only its own window's events) and yields them in time order,
and :func:`evaluate_sequence` scores a stored sequence window by window.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from estimator import DEFAULT_DT, DEFAULT_TAU, FlowMetrics, Window, estimate_flow, evaluate_flow, event_mask
from estimator.solvers import WARM_STARTS
from tsmsim.events import Events
from tsmsim.executor import default_workers, run_tasks
from tsmsim.io import describe_events, read_events, read_ground_truth, read_metadata
from tsmsim.io.flow import FlowFile
from tsmsim.io.flow_sequence import FlowSequence

__all__ = [
    "ChainTask", "Evaluation", "FlowTruth", "SequenceEvaluation", "SequenceTimes", "WindowError", "WindowTask",
    "check_times", "estimate_chain", "estimate_file", "estimate_sequence", "estimate_window", "evaluate_flow_file", "evaluate_sequence",
    "flow_truth", "ground_truth_displacement", "read_window", "recording_span", "times_every",
]

TIME_MATCH_TOLERANCE = 1e-9
"""Seconds within which a stored ground-truth time counts as the window's own."""

WARM_CHAIN = 8
"""Windows per task of :func:`estimate_sequence` for a method that warm-starts
(:data:`estimator.solvers.WARM_STARTS`): each window of a chain starts from the
solution of the one before, and chains run in parallel. A fixed length, so that
the flows do not depend on the number of workers."""


class WindowError(ValueError):
    """A window that holds no data of the recording: the message gives the recording's time span."""


def read_window(events_path: str | os.PathLike, window: Window) -> Events:
    """The events of ``(t0 - tau, t0 + dt]`` in ``events_path`` (only those are read from an HDF5 file).

    Raises
    ------
    WindowError
        The window holds none of the file's events; the message gives the
        recording's time span, so a window on the wrong clock (a real
        recording whose clock starts at 913.7 s, a ``t0`` past the end) is
        found at once.
    """
    events = read_events(events_path, between=(window.start, window.end))
    if not len(events):  # only now the whole file is described, for the message
        summary = describe_events(events_path)
        if not summary.n_events:
            raise WindowError(f"{events_path} holds no events")
        raise WindowError(
            f"the window ({window.start:.6g}, {window.end:.6g}] s (t0={window.t0:g} s, tau={window.tau:g} s, "
            f"dt={window.dt:g} s) holds no events of {events_path}, which spans "
            f"{summary.t_first:.6f} .. {summary.t_last:.6f} s"
        )
    return events


def estimate_file(events_path: str | os.PathLike, window: Window, method: str = "surface_matching",
                  **options: Any) -> FlowFile:
    """Dense flow in px per ``dt`` of the events in ``events_path`` over ``window``.

    Raises
    ------
    WindowError
        The window holds no event of the file.
    """
    return _estimate_events(read_window(events_path, window), window, method, options)


def _estimate_events(events: Events, window: Window, method: str, options: dict) -> FlowFile:
    return _estimate_warm(events, window, method, options, None)[0]


def _estimate_warm(events: Events, window: Window, method: str, options: dict, state: Any) -> tuple[FlowFile, Any]:
    """The window's flow file and the solver's state for the next window (None for most methods)."""
    result = estimate_flow(events, events.shape, window, method=method, warm_start=state, **options)
    flow = FlowFile(result.flow, result.data_mask, window.t0, window.tau, window.dt, method, result.info,
                    result.intensity)
    return flow, result.state


@dataclass(frozen=True)
class FlowTruth:
    """The true flow over ``(t0, t0 + dt)``: ``displacement`` (H, W, 2) px, ``valid`` (H, W), and whence."""

    displacement: np.ndarray
    valid: np.ndarray
    source: str


def ground_truth_displacement(gt, window: Window) -> FlowTruth:
    """The stored displacement map over ``(t0, t0 + dt)``, else the stored velocity at ``t0`` times ``dt``."""
    t0, dt = window.t0, window.dt
    if gt.intervals.size:
        match = np.flatnonzero(np.all(np.abs(gt.intervals - [t0, t0 + dt]) < TIME_MATCH_TOLERANCE, axis=1))
        if match.size:
            k = int(match[0])
            return FlowTruth(gt.displacement[k].astype(np.float64), gt.displacement_mask[k], "displacement map")
    if gt.times.size:
        k = int(np.argmin(np.abs(gt.times - t0)))
        if abs(gt.times[k] - t0) < TIME_MATCH_TOLERANCE:
            return FlowTruth(gt.velocity[k].astype(np.float64) * dt, gt.velocity_mask[k], "velocity x dt")
    raise ValueError(
        f"the ground truth has no displacement map for ({t0}, {t0 + dt}) and no velocity at t0={t0}; "
        f"simulate with --gt-period/--gt-dt so that t0 is a ground-truth time"
    )


def _truth_of(events_path: str | os.PathLike) -> Callable[[Window, Events], FlowTruth]:
    """``truth(window, events)`` for the file: its scene (rendered once) or its stored ground truth (read once)."""
    from tsmsim.groundtruth import event_flow_truth
    from tsmsim.render import make_renderer
    from tsmsim.stored import stored_scene

    scene = stored_scene(events_path)
    if scene is not None:
        renderer = make_renderer(scene)

        def from_scene(window: Window, events: Events) -> FlowTruth:
            latest = events.latest_times(window.start, window.end)
            truth, valid = event_flow_truth(renderer, window.t0, window.tau, window.dt, latest)
            return FlowTruth(truth.astype(np.float64), valid,
                             "motion of the layers that fired the events (from the stored scene)")

        return from_scene
    gt = read_ground_truth(events_path)
    if gt is None:
        raise ValueError(f"{events_path}: holds neither a scene nor ground truth")
    return lambda window, events: ground_truth_displacement(gt, window)


def flow_truth(events_path: str | os.PathLike, window: Window, events: Events | None = None) -> FlowTruth:
    """The true flow over ``(t0, t0 + dt)`` in px for the events of ``events_path``.

    With the scene stored in the file: :func:`tsmsim.groundtruth.event_flow_truth`
    (the motion of what fired each pixel's events in the window). Without it:
    the stored displacement map or velocity (:func:`ground_truth_displacement`).
    """
    truth = _truth_of(events_path)
    return truth(window, read_window(events_path, window) if events is None else events)


@dataclass(frozen=True)
class Evaluation:
    """Metrics of a flow against the truth, and where the truth came from."""

    metrics: FlowMetrics
    source: str


def _score(flow: FlowFile, events_path: str | os.PathLike, events: Events,
           truth_of: Callable[[Window, Events], FlowTruth]) -> Evaluation:
    """Metrics of ``flow`` on the default mask (``n_pixels`` 0 and NaN metrics where it is empty)."""
    window = Window(flow.t0, flow.tau, flow.dt)
    if flow.flow.shape[:2] != events.shape:
        raise ValueError(f"the flow is {flow.flow.shape[:2]} (H, W) but {events_path} is from a "
                         f"{events.shape} sensor")
    truth = truth_of(window, events)
    mask = truth.valid & event_mask(events, events.shape, t_start=window.start, t_end=window.end)
    return Evaluation(evaluate_flow(flow.flow, truth.displacement, mask), truth.source)


def evaluate_flow_file(flow: FlowFile, events_path: str | os.PathLike) -> Evaluation:
    """Metrics of ``flow`` against the ground truth of the events in ``events_path``.

    The mask: pixels with at least one event in ``(t0 - tau, t0 + dt]`` and
    valid ground truth.

    Raises
    ------
    WindowError
        The flow's window holds no event of the file.
    ValueError
        No ground truth for the window, a flow of another sensor size, or an
        empty mask (no pixel to score).
    """
    window = Window(flow.t0, flow.tau, flow.dt)
    evaluation = _score(flow, events_path, read_window(events_path, window), _truth_of(events_path))
    if not evaluation.metrics.n_pixels:
        raise ValueError(f"no pixel to score in {events_path}: none has both an event in "
                         f"({window.start:g}, {window.end:g}] s and valid ground truth")
    return evaluation


# ------------------------------------------------------------------ sequences

TIME_DECIMALS = 9
"""Times of a regular grid (:func:`times_every`) are rounded to the nanosecond, so that the grid from
0.05 s every 0.01 s holds 0.06 s itself (0.05 + 0.01 is 0.060000000000000005 in float64) and its windows
are those of ``--t0 0.06``."""


def recording_span(events_path: str | os.PathLike) -> tuple[float, float]:
    """``(start, end)`` in s: the time a recording covers, which every window must fit in.

    A tsmsim simulation covers ``(t_start, t_end]`` of its metadata (its
    first event comes a little after ``t_start``); any other recording spans
    its first to its last event.

    Raises
    ------
    ValueError
        The file holds no events.
    """
    metadata = read_metadata(events_path)
    start, end = metadata.get("t_start"), metadata.get("t_end")
    if isinstance(start, (int, float)) and isinstance(end, (int, float)) and start < end:
        return float(start), float(end)
    summary = describe_events(events_path)
    if not summary.n_events:
        raise ValueError(f"{events_path} holds no events")
    return summary.t_first, summary.t_last


def _fits(t0: np.ndarray, span: tuple[float, float], tau: float, dt: float) -> np.ndarray:
    """Whether each window ``(t0 - tau, t0 + dt]`` lies inside ``span`` (to :data:`TIME_MATCH_TOLERANCE`)."""
    return (t0 - tau >= span[0] - TIME_MATCH_TOLERANCE) & (t0 + dt <= span[1] + TIME_MATCH_TOLERANCE)


def _fit_range(span: tuple[float, float], tau: float, dt: float) -> str:
    return (f"the recording spans {span[0]:.6g} .. {span[1]:.6g} s, so with tau={tau:g} s and dt={dt:g} s "
            f"t0 must lie in {span[0] + tau:.6g} .. {span[1] - dt:.6g} s")


@dataclass(frozen=True)
class SequenceTimes:
    """Reference times of a sequence: ``times`` (N,) s whose windows fit, and how many of the asked did not."""

    times: np.ndarray
    skipped: int
    span: tuple[float, float]


def times_every(events_path: str | os.PathLike, every: float, *, tau: float = DEFAULT_TAU,
                dt: float = DEFAULT_DT, start: float | None = None, end: float | None = None) -> SequenceTimes:
    """Reference times ``start, start + every, ...`` up to ``end``, keeping those whose window fits.

    Parameters
    ----------
    events_path : path-like
        The recording (see :func:`recording_span` for the time it covers).
    every : float
        Step between reference times in s, ``> 0``.
    tau, dt : float
        The window ``(t0 - tau, t0 + dt]`` of every estimate, s.
    start, end : float, optional
        First and last reference time in s (``end`` included when on the
        grid); default the earliest and latest ``t0`` whose window fits,
        ``span start + tau`` and ``span end - dt``. Grid times whose window
        does not fit are dropped and counted in ``skipped``.

    Returns
    -------
    SequenceTimes
        Times rounded to the nanosecond (:data:`TIME_DECIMALS`).

    Raises
    ------
    ValueError
        ``every <= 0``, a non-finite bound, ``end < start``, or no grid time
        whose window fits (the message gives the recording's span and the
        range ``t0`` must lie in).
    """
    window = Window(0.0, tau, dt)  # validates tau and dt
    if not (isinstance(every, (int, float)) and math.isfinite(every) and every > 0):
        raise ValueError(f"every must be a finite step > 0 in s, got {every!r}")
    for name, value in (("start", start), ("end", end)):
        if value is not None and not math.isfinite(value):
            raise ValueError(f"{name} must be a finite time in s, got {value!r}")
    span = recording_span(events_path)
    first = span[0] + window.tau if start is None else float(start)
    last = span[1] - window.dt if end is None else float(end)
    if last < first:
        raise ValueError(f"the times from start={first:.6g} s to end={last:.6g} s are empty (end < start); "
                         + _fit_range(span, window.tau, window.dt))
    count = math.floor((last - first) / every + 1e-9) + 1  # the tolerance keeps an end that is on the grid
    grid = np.round(first + every * np.arange(count), TIME_DECIMALS)
    keep = _fits(grid, span, window.tau, window.dt)
    if not keep.any():
        raise ValueError(f"no window fits in {events_path}: the times {grid[0]:.6g} .. {grid[-1]:.6g} s every "
                         f"{every:g} s all fall outside; " + _fit_range(span, window.tau, window.dt))
    return SequenceTimes(grid[keep], int(np.count_nonzero(~keep)), span)


def check_times(events_path: str | os.PathLike, times: Iterable[float], *, tau: float = DEFAULT_TAU,
                dt: float = DEFAULT_DT) -> SequenceTimes:
    """Check listed reference times: finite, strictly increasing, every window inside the recording.

    Listed times are all kept or refused (not skipped): a benchmark asks for
    a flow at each of its times.

    Returns
    -------
    SequenceTimes
        ``times`` as float64, ``skipped`` 0.

    Raises
    ------
    ValueError
        No time, a non-finite time, a time not after the one before it, or a
        window outside the recording (the message names the first such time
        and the range ``t0`` must lie in).
    """
    window = Window(0.0, tau, dt)
    times = np.asarray(list(times), dtype=np.float64)
    if times.ndim != 1 or not times.size:
        raise ValueError(f"expected at least one reference time, got {times.size}")
    if not np.all(np.isfinite(times)):
        raise ValueError(f"reference times must be finite, got t0={float(times[~np.isfinite(times)][0])!r}")
    if times.size > 1 and not np.all(np.diff(times) > 0):
        k = int(np.flatnonzero(np.diff(times) <= 0)[0])
        raise ValueError(f"reference times must increase, got t0={float(times[k])!r} s then "
                         f"t0={float(times[k + 1])!r} s (times {k + 1} and {k + 2})")
    span = recording_span(events_path)
    outside = ~_fits(times, span, window.tau, window.dt)
    if outside.any():
        k = int(np.flatnonzero(outside)[0])
        raise ValueError(f"t0={float(times[k])!r} s (time {k + 1} of {times.size}) has its window "
                         f"({times[k] - window.tau:.6g}, {times[k] + window.dt:.6g}] s outside {events_path}: "
                         + _fit_range(span, window.tau, window.dt))
    return SequenceTimes(times, 0, span)


@dataclass(frozen=True)
class WindowTask:
    """One window of :func:`estimate_sequence`: the file's path, never its events, so a task pickles small.

    Attributes
    ----------
    events_path : str
        Absolute path of the recording (a Dask worker must see the same path).
    window : Window
        The times of the estimate.
    method : str
        The estimator (a key of :data:`estimator.DENSE_METHODS`).
    options : dict
        Keyword options of :func:`estimator.estimate_flow`.
    numba_threads : int or None
        numba threads for the worker process (None: leave as it is); the
        estimators' results do not depend on it.
    """

    events_path: str
    window: Window
    method: str
    options: dict = field(default_factory=dict)
    numba_threads: int | None = None


def estimate_window(task: WindowTask) -> FlowFile:
    """The flow of one :class:`WindowTask`, reading only the events of its window.

    A window without events gives zero flow with an empty ``data_mask`` and
    ``info = {"solver": "none", "n_events": 0}`` (a paused camera must not
    end a run over a whole recording; :func:`estimate_file` refuses such a
    window instead).
    """
    _set_threads(task.numba_threads)
    return _sequence_window(task.events_path, task.window, task.method, task.options, None)[0]


@dataclass(frozen=True)
class ChainTask:
    """Consecutive windows of :func:`estimate_sequence` run in order, each warm-started from the one before.

    Attributes as :class:`WindowTask`'s, with ``windows`` (a tuple of Window, in time order) for ``window``.
    """

    events_path: str
    windows: tuple[Window, ...]
    method: str
    options: dict = field(default_factory=dict)
    numba_threads: int | None = None


def estimate_chain(task: ChainTask) -> list[FlowFile]:
    """The flows of a :class:`ChainTask`'s windows, in order; a window without events (see
    :func:`estimate_window`) gives zero flow and the next one starts cold."""
    _set_threads(task.numba_threads)
    flows, state = [], None
    for window in task.windows:
        flow, state = _sequence_window(task.events_path, window, task.method, task.options, state)
        flows.append(flow)
    return flows


def _set_threads(numba_threads: int | None) -> None:
    if numba_threads is not None:
        import numba

        numba.set_num_threads(max(1, min(numba_threads, numba.config.NUMBA_NUM_THREADS)))


def _sequence_window(events_path: str, window: Window, method: str, options: dict, state: Any) -> tuple[FlowFile, Any]:
    events = read_events(events_path, between=(window.start, window.end))
    if not len(events):
        return FlowFile(np.zeros((*events.shape, 2)), np.zeros(events.shape, bool), window.t0, window.tau,
                        window.dt, method, {"solver": "none", "n_events": 0}), None
    return _estimate_warm(events, window, method, options, state)


def estimate_sequence(events_path: str | os.PathLike, times: Iterable[float], *, tau: float = DEFAULT_TAU,
                      dt: float = DEFAULT_DT, method: str = "surface_matching", options: dict | None = None,
                      workers: int | None = 1, scheduler: str | None = None) -> Iterator[FlowFile]:
    """Dense flow at every reference time of ``times``, yielded in their order as the windows finish.

    Parameters
    ----------
    events_path : path-like
        The recording. HDF5 files are read one window at a time; the other
        formats are read whole by every window's task.
    times : iterable of float
        Reference times ``t0`` in s (see :func:`times_every`, :func:`check_times`).
    tau, dt : float
        The window ``(t0 - tau, t0 + dt]`` of every estimate, s; ``dt`` is the
        unit of the flows.
    method : str
        The estimator, as :func:`estimator.estimate_flow` takes it.
    options : dict, optional
        Its keyword options (``variant``, ...).
    workers : int or None
        Local worker processes (None: one per CPU); 1 runs in this process.
        With ``N > 1`` each worker runs numba on ``CPUs // N`` threads, so the
        machine is not oversubscribed.
    scheduler : str or None
        Address of a Dask scheduler to run the windows on instead.

    Yields
    ------
    FlowFile
        The flow of each time, in px per ``dt``, in the order of ``times``,
        the same whatever ``workers`` and ``scheduler`` are. A window without
        events: see :func:`estimate_window`. A method that warm-starts
        (Reconstruction) runs chains of :data:`WARM_CHAIN` windows, each
        window starting from the one before (:func:`estimate_chain`).

    Raises
    ------
    ValueError, TypeError
        A bad window (``dt >= tau``, ...) before any work; a bad ``method``
        or option, raised at the first window.
    """
    windows = [Window(t0, tau, dt) for t0 in times]
    path = str(Path(events_path).resolve())
    threads = None
    if scheduler is None and workers != 1:
        n_workers = default_workers() if workers is None else workers
        threads = max(1, default_workers() // max(1, n_workers))
    options = dict(options or {})
    if method in WARM_STARTS:
        chains = (ChainTask(path, tuple(windows[i:i + WARM_CHAIN]), method, options, threads)
                  for i in range(0, len(windows), WARM_CHAIN))
        for _, flows in run_tasks(estimate_chain, chains, workers=workers, scheduler=scheduler, ordered=True):
            yield from flows
        return
    tasks = (WindowTask(path, window, method, options, threads) for window in windows)
    for _, flow in run_tasks(estimate_window, tasks, workers=workers, scheduler=scheduler, ordered=True):
        yield flow


@dataclass(frozen=True)
class SequenceEvaluation:
    """Metrics of a flow sequence, window by window, and two means over the windows.

    Attributes
    ----------
    t0 : (N,) float64
        Reference time of each window, s.
    windows : tuple of FlowMetrics
        One per window; NaN metrics and ``n_pixels`` 0 where no pixel could
        be scored (no event in the window, or none with valid ground truth).
    mean : FlowMetrics
        Each metric averaged over the scored windows, each window weighing
        the same (the per-frame mean the MVSEC literature reports);
        ``n_pixels`` is the total.
    pixel_mean : FlowMetrics
        Each metric over all scored pixels of all windows, each pixel
        weighing the same (the windows' values weighted by their pixels);
        ``n_pixels`` is the total.
    n_scored : int
        Windows with at least one scored pixel.
    sources : tuple of str
        Where the ground truth came from (each distinct source once).
    """

    t0: np.ndarray
    windows: tuple[FlowMetrics, ...]
    mean: FlowMetrics
    pixel_mean: FlowMetrics
    n_scored: int
    sources: tuple[str, ...]


_METRIC_FIELDS = ("aee", "outlier_pct_0_5px", "outlier_pct_3px", "angular_error_deg")


def evaluate_sequence(sequence: FlowSequence, events_path: str | os.PathLike) -> SequenceEvaluation:
    """Score every window of ``sequence`` against the ground truth of ``events_path``.

    Each window as :func:`evaluate_flow_file` scores it (pixels with an event
    in ``(t0 - tau, t0 + dt]`` and valid ground truth), reading one window of
    flow and of events at a time; a window with no pixel to score is kept
    with NaN metrics and left out of both means.

    Raises
    ------
    ValueError
        No window with a pixel to score, a flow of another sensor size, or
        no ground truth for a window.
    """
    truth_of = _truth_of(events_path)
    results: list[FlowMetrics] = []
    sources: dict[str, None] = {}
    for flow in sequence:
        window = Window(flow.t0, flow.tau, flow.dt)
        events = read_events(events_path, between=(window.start, window.end))
        if not len(events):
            results.append(FlowMetrics(*([math.nan] * len(_METRIC_FIELDS)), n_pixels=0))
            continue
        evaluation = _score(flow, events_path, events, truth_of)
        results.append(evaluation.metrics)
        sources[evaluation.source] = None
    scored = [m for m in results if m.n_pixels]
    if not scored:
        raise ValueError(f"no pixel to score in any of the {len(results)} windows of {sequence.path} against "
                         f"{events_path}: none has both an event in its window and valid ground truth")
    pixels = np.array([m.n_pixels for m in scored], dtype=np.float64)
    values = {name: np.array([getattr(m, name) for m in scored]) for name in _METRIC_FIELDS}
    total = int(pixels.sum())
    mean = FlowMetrics(**{name: float(v.mean()) for name, v in values.items()}, n_pixels=total)
    pixel_mean = FlowMetrics(**{name: float(v @ pixels / pixels.sum()) for name, v in values.items()},
                             n_pixels=total)
    return SequenceEvaluation(sequence.t0.copy(), tuple(results), mean, pixel_mean, len(scored), tuple(sources))
