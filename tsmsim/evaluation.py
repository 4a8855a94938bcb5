"""Estimate flow from an event file and score it against the file's ground truth.

The library behind ``tsmsim estimate`` and ``tsmsim evaluate``:
:func:`estimate_file` runs an estimator on the events of one
:class:`estimator.Window`, :func:`flow_truth` gives the true flow over the
same window, and :func:`evaluate_flow_file` compares the two on the default
mask of this project: pixels with at least one event in the window
``(t0 - tau, t0 + dt]`` and valid ground truth.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from estimator import FlowMetrics, Window, estimate_flow, evaluate_flow, event_mask
from tsmsim.events import Events
from tsmsim.io import describe_events, read_events, read_ground_truth
from tsmsim.io.flow import FlowFile

__all__ = [
    "Evaluation", "FlowTruth", "WindowError", "estimate_file", "evaluate_flow_file", "flow_truth",
    "ground_truth_displacement", "read_window",
]

TIME_MATCH_TOLERANCE = 1e-9
"""Seconds within which a stored ground-truth time counts as the window's own."""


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
    summary = describe_events(events_path)
    if not summary.n_events:
        raise WindowError(f"{events_path} holds no events")
    events = read_events(events_path, between=(window.start, window.end))
    if not len(events):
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
    events = read_window(events_path, window)
    result = estimate_flow(events, events.shape, window, method=method, **options)
    return FlowFile(result.flow, result.data_mask, window.t0, window.tau, window.dt, method, result.info)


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


def flow_truth(events_path: str | os.PathLike, window: Window, events: Events | None = None) -> FlowTruth:
    """The true flow over ``(t0, t0 + dt)`` in px for the events of ``events_path``.

    With the scene stored in the file: :func:`tsmsim.groundtruth.event_flow_truth`
    (the motion of what fired each pixel's events in the window). Without it:
    the stored displacement map or velocity (:func:`ground_truth_displacement`).
    """
    from tsmsim.groundtruth import event_flow_truth
    from tsmsim.render.planar import PlanarRenderer
    from tsmsim.stored import stored_scene

    scene = stored_scene(events_path)
    if scene is not None:
        events = read_window(events_path, window) if events is None else events
        latest = events.latest_times(window.start, window.end)
        truth, valid = event_flow_truth(PlanarRenderer(scene), window.t0, window.tau, window.dt, latest)
        return FlowTruth(truth.astype(np.float64), valid,
                         "motion of the layers that fired the events (from the stored scene)")
    gt = read_ground_truth(events_path)
    if gt is None:
        raise ValueError(f"{events_path}: holds neither a scene nor ground truth")
    return ground_truth_displacement(gt, window)


@dataclass(frozen=True)
class Evaluation:
    """Metrics of a flow against the truth, and where the truth came from."""

    metrics: FlowMetrics
    source: str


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
    events = read_window(events_path, window)
    if flow.flow.shape[:2] != events.shape:
        raise ValueError(f"the flow is {flow.flow.shape[:2]} (H, W) but {events_path} is from a "
                         f"{events.shape} sensor")
    truth = flow_truth(events_path, window, events)
    mask = truth.valid & event_mask(events, events.shape, t_start=window.start, t_end=window.end)
    if not mask.any():
        raise ValueError(f"no pixel to score in {events_path}: none has both an event in "
                         f"({window.start:g}, {window.end:g}] s and valid ground truth")
    return Evaluation(evaluate_flow(flow.flow, truth.displacement, mask), truth.source)
