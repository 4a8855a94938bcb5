"""Accuracy of both losses on simulated scenes: one flow per image, and dense.

For each scene: simulate up to ``t0 + dt`` (noise-free by default), estimate
one global flow (grid + quasi-Newton, :mod:`estimator.solvers.patch`) and a
dense flow with each method, and score them against
:func:`tsmsim.groundtruth.event_flow_truth` over the pixels with events in
``(t0 - tau, t0 + dt]`` and valid ground truth.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from estimator.defaults import DEFAULT_DT, DEFAULT_TAU
from estimator.losses import make_loss
from estimator.metrics import FlowMetrics, evaluate_flow, event_mask
from estimator.solvers import DENSE_METHODS, dense_flow
from estimator.solvers.patch import estimate_patch_flow
from tsmsim.events import Events
from tsmsim.groundtruth import event_flow_truth
from tsmsim.render.planar import PlanarRenderer
from tsmsim.scene import load_scene
from tsmsim.sensor import SensorConfig
from tsmsim.simulate import simulate_chunks

__all__ = ["AccuracyRow", "Window", "accuracy_rows", "format_rows", "simulate_window"]

DEFAULT_T0 = 0.05
"""Reference time of the accuracy runs (s): the first with a full 50 ms window."""


@dataclass(frozen=True)
class Window:
    """The events of one estimation window and the truth they are scored against."""

    scene: str
    events: Events
    t0: float
    tau: float
    dt: float
    truth: np.ndarray  # (H, W, 2) px over (t0, t0 + dt)
    mask: np.ndarray  # (H, W) bool: events in the window and valid truth


@dataclass(frozen=True)
class AccuracyRow:
    """One estimate: ``solver`` is ``"global"`` (one flow) or ``"dense"``."""

    scene: str
    method: str
    solver: str
    metrics: FlowMetrics
    milliseconds: float
    global_flow: tuple[float, float] | None = None


def simulate_window(scene_name: str, t0: float = DEFAULT_T0, tau: float = DEFAULT_TAU, dt: float = DEFAULT_DT,
                    sensor: SensorConfig = SensorConfig(), seed: int = 0) -> Window:
    """Simulate ``scene_name`` up to ``t0 + dt`` and pair the events with their truth."""
    scene = load_scene(scene_name)
    if not (0 <= t0 - tau and t0 + dt <= scene.duration):
        raise ValueError(f"window ({t0 - tau}, {t0 + dt}] s must lie inside the scene's 0..{scene.duration} s")
    chunks = list(simulate_chunks(scene, sensor, seed=seed, t_end=t0 + dt))
    events = Events.concatenate(chunks, width=scene.camera.width, height=scene.camera.height)
    truth, valid = event_flow_truth(PlanarRenderer(scene), t0, tau, dt, events.latest_times(t0 - tau, t0 + dt))
    mask = valid & event_mask(events, events.shape, t0 - tau, t0 + dt)
    return Window(scene.name, events, t0, tau, dt, truth.astype(np.float64), mask)


def _timed(fn):
    start = time.perf_counter()
    out = fn()
    return out, 1e3 * (time.perf_counter() - start)


def accuracy_rows(window: Window, search_radius: float = 3.0) -> list[AccuracyRow]:
    """Global and dense estimates of ``window`` with every dense method's loss."""
    rows = []
    shape = window.events.shape
    for method in DENSE_METHODS:
        loss = make_loss(method, window.events, shape, window.t0, window.tau, window.dt)
        result, ms = _timed(lambda: estimate_patch_flow(loss, search_radius=search_radius))
        field = np.broadcast_to(result.flow, shape + (2,))
        rows.append(AccuracyRow(window.scene, method, "global", evaluate_flow(field, window.truth, window.mask), ms,
                                (float(result.flow[0]), float(result.flow[1]))))
        dense, ms = _timed(lambda: dense_flow(method, window.events, shape, window.t0, window.tau, window.dt))
        rows.append(AccuracyRow(window.scene, method, "dense",
                                evaluate_flow(dense.flow, window.truth, window.mask), ms))
    return rows


def format_rows(rows: list[AccuracyRow]) -> str:
    """A plain-text table of :class:`AccuracyRow` s."""
    lines = [f"{'scene':22s} {'method':17s} {'solver':7s} {'AEE px':>8s} {'outl %':>7s} {'AE deg':>7s} "
             f"{'pixels':>7s} {'ms':>8s}  global flow"]
    for r in rows:
        flow = f"({r.global_flow[0]:+.3f}, {r.global_flow[1]:+.3f})" if r.global_flow else ""
        m = r.metrics
        lines.append(f"{r.scene:22s} {r.method:17s} {r.solver:7s} {m.aee:8.4f} {m.outlier_pct:7.2f} "
                     f"{m.angular_error_deg:7.2f} {m.n_pixels:7d} {r.milliseconds:8.1f}  {flow}")
    return "\n".join(lines)


def main(scenes=None) -> None:
    """Print the accuracy table for ``scenes`` (default: the paper's sequences and the catalogue's others)."""
    names = scenes or ["rectangle", "checkerboard", "checkerboard_blurred", "brick", "grass", "gravel",
                       "rotation", "zoom", "objects", "speed_change", "tilted_plane"]
    rows = []
    for name in names:
        rows.extend(accuracy_rows(simulate_window(name)))
    print(f"t0 = {DEFAULT_T0} s, tau = {DEFAULT_TAU * 1e3:g} ms, dt = {DEFAULT_DT * 1e3:g} ms, noise-free, C = 0.2; "
          "flow in px per dt")
    print(format_rows(rows))
