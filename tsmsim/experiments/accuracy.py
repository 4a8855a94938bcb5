"""Accuracy of the methods on simulated scenes: one flow per image, and dense.

For each scene: simulate up to ``t0 + dt`` (noise-free by default), estimate
one global flow (grid + quasi-Newton, :mod:`estimator.solvers.patch`) with
each loss and a dense flow with each method (:func:`estimator.estimate_flow`;
``"reconstruction"`` has no loss, so it is dense only), and score them
against :func:`tsmsim.groundtruth.event_flow_truth` over the pixels with
events in the window ``(t0 - tau, t0 + dt]`` and valid ground truth (the
cases of :mod:`tsmsim.experiments.cases`).
Outliers are reported at both thresholds of
:data:`estimator.metrics.OUTLIER_THRESHOLDS_PX_PER_DT` (0.5 and 3 px per dt).
:func:`intensity_errors` scores the Reconstruction method's log intensity
against the rendered log frames.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from estimator import DENSE_METHODS, LOSSES, FlowMetrics, Window, estimate_flow, evaluate_flow
from tsmsim.experiments.cases import DEFAULT_T0, AccuracyCase, simulate_case
from tsmsim.experiments.scene_sets import CATALOGUE_ORDER

__all__ = ["DEFAULT_T0", "AccuracyCase", "AccuracyRow", "IntensityErrors", "accuracy_rows", "format_rows",
           "intensity_errors", "simulate_case"]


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


def accuracy_rows(case: AccuracyCase, search_radius: float = 3.0,
                  methods: tuple[str, ...] | None = None) -> list[AccuracyRow]:
    """Global and dense estimates of ``case`` with each of ``methods`` (default every dense method).

    A method that is also a loss (:data:`estimator.LOSSES`) gets a global row and a dense row;
    ``"reconstruction"`` a dense row only.
    """
    rows = []
    shape = case.events.shape
    for method in (tuple(DENSE_METHODS) if methods is None else methods):
        if method in LOSSES:
            result, ms = _timed(lambda: estimate_flow(case.events, shape, case.window, method, dense=False,
                                                      search_radius=search_radius))
            u, v = result.info["global_flow"]
            rows.append(AccuracyRow(case.scene, method, "global", evaluate_flow(result.flow, case.truth, case.mask),
                                    ms, (u, v)))
        dense, ms = _timed(lambda: estimate_flow(case.events, shape, case.window, method))
        rows.append(AccuracyRow(case.scene, method, "dense", evaluate_flow(dense.flow, case.truth, case.mask), ms))
    return rows


@dataclass(frozen=True)
class IntensityErrors:
    """Log-intensity errors of a Reconstruction estimate against the rendered log frames, log units.

    Attributes
    ----------
    temporal_rms : float
        RMS over the slice boundaries and the pixels of ``mask`` of
        ``L_k - mean_k L_k`` minus the same of the rendered log frames: the error once each
        pixel's offset, which events cannot see, is removed.
    temporal_rms_zero : float
        The same for an estimate constant in time (the frames' own RMS change): the figure
        to beat.
    image_rms : float
        RMS over the pixels solved of ``L_K`` minus the log frame at ``t0 + dt``, both less
        their mean: how well the TV's choice of offsets recovers the image itself.
    image_rms_zero : float
        The same for a flat image (the frame's own standard deviation).
    n_pixels : int
        Pixels of ``temporal_rms``.
    """

    temporal_rms: float
    temporal_rms_zero: float
    image_rms: float
    image_rms_zero: float
    n_pixels: int


def intensity_errors(scene, state, log_eps: float | None = None, mask=None) -> IntensityErrors:
    """Score the slices of a Reconstruction estimate against the log frames of ``scene``.

    Parameters
    ----------
    scene : str or Scene
        The scene the events came from.
    state : estimator.solvers.ReconstructionState
        ``result.state`` of :func:`estimator.solvers.reconstruction_flow` (the log
        intensity of every slice boundary, NaN outside the region solved).
    log_eps : float, optional
        ``eps`` of ``log(I + eps)`` (default the sensor's,
        :data:`tsmsim.sensor.pixel_model.DEFAULT_LOG_EPS`).
    mask : (H, W) bool, optional
        Pixels of ``temporal_rms`` (e.g. those with an event in the slices); default every
        pixel solved. Pixels outside the region solved are left out either way.

    Returns
    -------
    IntensityErrors
    """
    from tsmsim.experiments.cases import _scene
    from tsmsim.render import make_renderer
    from tsmsim.sensor.pixel_model import DEFAULT_LOG_EPS, log_intensity

    renderer = make_renderer(_scene(scene))
    est = np.asarray(state.intensity, dtype=np.float64)
    n = est.shape[0]
    times = state.t_end - state.slice_length * np.arange(n - 1, -1, -1)
    eps = DEFAULT_LOG_EPS if log_eps is None else log_eps
    frames = np.stack([log_intensity(renderer.render(max(float(t), 0.0)), eps) for t in times])
    solved = np.all(np.isfinite(est), axis=0)
    mask = solved if mask is None else solved & np.asarray(mask, bool)
    d_est = est[:, mask] - est[:, mask].mean(axis=0)
    d_true = frames[:, mask] - frames[:, mask].mean(axis=0)
    last_est = est[-1][solved] - est[-1][solved].mean()
    last_true = frames[-1][solved] - frames[-1][solved].mean()
    def rms(values):
        return float(np.sqrt(np.mean(values ** 2)))

    return IntensityErrors(rms(d_est - d_true), rms(d_true), rms(last_est - last_true), rms(last_true), int(mask.sum()))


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
