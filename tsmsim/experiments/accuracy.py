"""Accuracy of both losses on simulated scenes: one flow per image, and dense.

For each scene: simulate up to ``t0 + dt`` (noise-free by default), estimate
one global flow (grid + quasi-Newton, :mod:`estimator.solvers.patch`) and a
dense flow with each method (:func:`estimator.estimate_flow`), and score them
against :func:`tsmsim.groundtruth.event_flow_truth` over the pixels with
events in the window ``(t0 - tau, t0 + dt]`` and valid ground truth (the
cases of :mod:`tsmsim.experiments.cases`).
Outliers are reported at both thresholds of
:data:`estimator.metrics.OUTLIER_THRESHOLDS_PX_PER_DT` (0.5 and 3 px per dt).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from estimator import DENSE_METHODS, FlowMetrics, Window, estimate_flow, evaluate_flow
from tsmsim.experiments.cases import DEFAULT_T0, AccuracyCase, simulate_case
from tsmsim.experiments.scene_sets import CATALOGUE_ORDER

__all__ = ["DEFAULT_T0", "AccuracyCase", "AccuracyRow", "accuracy_rows", "format_rows", "simulate_case"]


@dataclass(frozen=True)
class AccuracyRow:
    """One estimate: ``solver`` is ``"global"`` (one flow) or ``"dense"``."""

    scene: str
    method: str
    solver: str
    metrics: FlowMetrics
    milliseconds: float
    global_flow: tuple[float, float] | None = None


def _timed(fn):
    start = time.perf_counter()
    out = fn()
    return out, 1e3 * (time.perf_counter() - start)


def accuracy_rows(case: AccuracyCase, search_radius: float = 3.0) -> list[AccuracyRow]:
    """Global and dense estimates of ``case`` with every dense method's loss."""
    rows = []
    shape = case.events.shape
    for method in DENSE_METHODS:
        result, ms = _timed(lambda: estimate_flow(case.events, shape, case.window, method, dense=False,
                                                  search_radius=search_radius))
        u, v = result.info["global_flow"]
        rows.append(AccuracyRow(case.scene, method, "global", evaluate_flow(result.flow, case.truth, case.mask), ms,
                                (u, v)))
        dense, ms = _timed(lambda: estimate_flow(case.events, shape, case.window, method))
        rows.append(AccuracyRow(case.scene, method, "dense", evaluate_flow(dense.flow, case.truth, case.mask), ms))
    return rows


def format_rows(rows: list[AccuracyRow]) -> str:
    """A plain-text table of :class:`AccuracyRow` s (outliers at 0.5 and 3 px per dt)."""
    lines = [f"{'scene':22s} {'method':17s} {'solver':7s} {'AEE px':>8s} {'>0.5px %':>8s} {'>3px %':>7s} "
             f"{'AE deg':>7s} {'pixels':>7s} {'ms':>8s}  global flow"]
    for r in rows:
        flow = f"({r.global_flow[0]:+.3f}, {r.global_flow[1]:+.3f})" if r.global_flow else ""
        m = r.metrics
        lines.append(f"{r.scene:22s} {r.method:17s} {r.solver:7s} {m.aee:8.4f} {m.outlier_pct_0_5px:8.2f} "
                     f"{m.outlier_pct_3px:7.2f} {m.angular_error_deg:7.2f} {m.n_pixels:7d} {r.milliseconds:8.1f}  {flow}")
    return "\n".join(lines)


def main(scenes=None) -> None:
    """Print the accuracy table for ``scenes`` (default: the catalogue, :data:`CATALOGUE_ORDER`)."""
    names = scenes or CATALOGUE_ORDER
    rows = []
    for name in names:
        rows.extend(accuracy_rows(simulate_case(name)))
    window = Window(DEFAULT_T0)
    print(f"t0 = {window.t0} s, tau = {window.tau * 1e3:g} ms, dt = {window.dt * 1e3:g} ms, noise-free, C = 0.2; "
          "flow and outlier thresholds in px per dt")
    print(format_rows(rows))
