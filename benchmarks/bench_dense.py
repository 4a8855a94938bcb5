"""Time the dense solvers on one 346 x 260 window, next to scikit-image's TV-L1.

The scene: a 200 x 130 px rectangle filled with a sharp checkerboard (16 px
squares) on a dark ground, translating at 2, -1 px per dt, dt = 5 ms,
tau = 50 ms, exact event times (:mod:`tsmsim.testing.analytic`): some 60 000 events in ``(t0 - tau, t0 + dt]``.

Prints, after JIT warm-up, the median and fastest wall time of repeated runs
(on a shared machine the fastest is the least disturbed) of

* dense surface matching with its default parameters, with the AEE over the
  pixels with data and the time per pyramid level, for all numba threads and
  for one thread;
* :func:`skimage.registration.optical_flow_tvl1` (its defaults) on the two
  346 x 260 intensity images of the same scene at ``t0`` and ``t0 + dt``, and
  the ratio of the two times;
* dense variance (contrast maximisation with TV) with its defaults;
* dense surface matching with every time-surface variant
  (:data:`estimator.representation.SURFACE_VARIANTS`), all else default, on
  this window and on a full-frame one (a checkerboard of 16 px squares
  filling the 346 x 260 frame, same motion, some 250 000 events): the solver
  works on the region of the events, so the rectangle's window costs less
  than a frame full of texture. The ratio to skimage is that of the medians
  on the rectangle's window.

Run: ``.venv/bin/python benchmarks/bench_dense.py [--repeats N] [--threading-layer workqueue]``
(``--variants-only`` skips the first part.)
"""

from __future__ import annotations

import argparse
import os
import time

import numba
import numpy as np

from estimator import Window
from estimator.representation import DEFAULT_DENSE_VARIANT, available_surface_variants
from estimator.solvers.dense_surface_matching import DenseParams, dense_surface_matching_flow
from estimator.solvers.dense_variance import dense_variance_flow
from tsmsim.testing.analytic import checkerboard_events, pattern_events, pattern_frame, textured_rectangle

SHAPE = (260, 346)
FLOW = np.array([2.0, -1.0])
"""True flow, px per dt."""
T0 = 0.1
CORNER_AT_T0 = (60.0, 60.0)
SIZE = (200.0, 130.0)
SQUARE = 16.0
TARGET_MS = 100.0
"""The dense surface-matching target on this window."""


class _Timing:
    """Wall-clock milliseconds of repeated calls after one warm-up call: median and fastest."""

    def __init__(self, fn, repeats: int) -> None:
        start = time.perf_counter()
        self.result = fn()
        self.first = 1e3 * (time.perf_counter() - start)
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            self.result = fn()
            times.append(time.perf_counter() - start)
        self.median = 1e3 * float(np.median(times))
        self.fastest = 1e3 * float(np.min(times))

    def __str__(self) -> str:
        return f"median {self.median:7.1f} ms, fastest {self.fastest:7.1f} ms"


def _aee(flow: np.ndarray, mask: np.ndarray) -> float:
    return float(np.linalg.norm(flow[mask] - FLOW, axis=1).mean())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--variants-only", action="store_true", help="time only the variants (and skimage)")
    parser.add_argument("--threading-layer", default=None, choices=["omp", "tbb", "workqueue"],
                        help="numba threading layer (default: numba's choice). On a machine shared with other "
                             "busy processes, omp's barriers wait for descheduled threads; workqueue does not")
    args = parser.parse_args()
    if args.threading_layer:
        numba.config.THREADING_LAYER = args.threading_layer

    window = Window(T0)
    dt, tau = window.dt, window.tau
    velocity = FLOW / dt
    corner = (CORNER_AT_T0[0] - velocity[0] * T0, CORNER_AT_T0[1] - velocity[1] * T0)
    pattern = textured_rectangle(corner, SIZE, SQUARE)
    events = pattern_events(pattern, SHAPE, velocity, T0 - tau - dt, T0 + dt)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"window {SHAPE[1]} x {SHAPE[0]}, {len(events.t)} events, true flow {FLOW} px per dt; "
          f"{os.cpu_count()} cores, {numba.get_num_threads()} numba threads, load average {load:.2f}")

    params = DenseParams()
    print(f"defaults: {params}")
    threads = numba.get_num_threads()
    frame0 = pattern_frame(pattern, SHAPE, velocity, T0)
    frame1 = pattern_frame(pattern, SHAPE, velocity, T0 + dt)
    if args.variants_only:
        _time_variants(events, window, velocity, _tvl1_timing(frame0, frame1, args.repeats), args.repeats)
        return
    surface = _Timing(lambda: dense_surface_matching_flow(events, SHAPE, window, params), args.repeats)
    result = surface.result
    levels = ", ".join(f"{1e3 * s:.1f}" for s in result.info["level_s"])
    print(f"dense surface matching ({threads} threads, numba threading layer {numba.threading_layer()}): "
          f"{surface}  (first call with JIT {surface.first:.0f} ms)")
    print(f"  AEE {_aee(result.flow, result.data_mask):.4f} px per dt over {int(result.data_mask.sum())} pixels "
          f"with data; per level (finest first) {levels} ms; iterations per warp {result.info['level_iterations']}")
    numba.set_num_threads(1)
    single = _Timing(lambda: dense_surface_matching_flow(events, SHAPE, window, params), args.repeats)
    numba.set_num_threads(threads)
    print(f"dense surface matching (1 thread):  {single}")
    for label, timing in ((f"{threads} threads", surface), ("1 thread", single)):
        verdict = "meets" if timing.fastest <= TARGET_MS else "MISSES"
        print(f"  {label}: fastest {timing.fastest:.1f} ms {verdict} the {TARGET_MS:.0f} ms target")

    tvl1 = _tvl1_timing(frame0, frame1, args.repeats)
    skimage_flow = np.stack([tvl1.result[1], tvl1.result[0]], axis=-1)  # (rows, cols) -> (x, y)
    inside = frame0 > 0
    print(f"skimage optical_flow_tvl1 (two frames): {tvl1}; AEE {_aee(skimage_flow, inside):.4f} px "
          f"inside the rectangle")
    for label, timing in ((f"{threads} threads", surface), ("1 thread", single)):
        print(f"ratio dense surface matching ({label}) / skimage TV-L1: median {timing.median / tvl1.median:.3f}, "
              f"fastest {timing.fastest / tvl1.fastest:.3f}")

    variance = _Timing(lambda: dense_variance_flow(events, SHAPE, window), max(1, args.repeats // 3))
    vres = variance.result
    print(f"dense variance: {variance}  (first call {variance.first:.0f} ms); "
          f"AEE {_aee(vres.flow, vres.data_mask):.4f} px per dt over {int(vres.data_mask.sum())} pixels with events; "
          f"global start {vres.info.get('global_flow')}")
    _time_variants(events, window, velocity, tvl1, args.repeats)


def _tvl1_timing(frame0: np.ndarray, frame1: np.ndarray, repeats: int) -> _Timing:
    from skimage.registration import optical_flow_tvl1

    return _Timing(lambda: optical_flow_tvl1(frame0, frame1), repeats)


def _time_variants(events, window: Window, velocity: np.ndarray, tvl1: _Timing, repeats: int) -> None:
    """Median and fastest time of every time-surface variant, all numba threads and one, on both windows."""
    full = checkerboard_events(SHAPE, velocity, T0 - window.tau - window.dt, T0 + window.dt, square=SQUARE)
    threads = numba.get_num_threads()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"time-surface variants (default {DEFAULT_DENSE_VARIANT!r}; full frame: {len(full.t)} events; "
          f"load average {load:.2f}):")
    for variant in available_surface_variants():
        params = DenseParams(variant=variant)
        row = []
        for label, window_events in (("rectangle", events), ("full frame", full)):
            for n_threads in sorted({threads, 1}, reverse=True):
                numba.set_num_threads(n_threads)
                timing = _Timing(lambda: dense_surface_matching_flow(window_events, SHAPE, window, params), repeats)
                result = timing.result
                row.append(f"{label}, {n_threads} thread{'s' if n_threads > 1 else ''}: {timing.median:6.1f} / "
                           f"{timing.fastest:6.1f} ms")
                if label == "rectangle" and n_threads == 1:
                    ratio = timing.median / tvl1.median
                    aee = _aee(result.flow, result.data_mask)
            numba.set_num_threads(threads)
        verdict = "meets" if float(row[1].split("/")[0].split(":")[1]) <= TARGET_MS else "MISSES"
        print(f"  {variant:30s} median / fastest: " + "; ".join(row)
              + f"; AEE {aee:.4f} on the rectangle; 1-thread median / skimage {ratio:.3f}; {verdict} "
              f"{TARGET_MS:.0f} ms on the rectangle (1 thread, median)")


if __name__ == "__main__":
    main()
