"""Time the dense variance solver on 346 x 260 windows of two catalogue scenes, for each splat.

The scenes: the catalogue's ``brick`` and ``grass`` (photographs translating at 1 px per dt),
simulated noise-free up to ``t0 + dt``, window ``t0`` = 50 ms, tau = 50 ms, dt = 5 ms
(:func:`tsmsim.experiments.accuracy.simulate_case`, the window of the accuracy table):
some 280 000 and 410 000 events in ``(t0 - tau, t0 + dt]``.

Prints, after a warm-up call that compiles the kernels, the median and fastest wall time of
repeated :func:`estimator.solvers.dense_variance.dense_variance_flow` calls with its default
parameters and each splat of :data:`estimator.splat.SPLATS`, the time per pyramid level, the
AEE against the ground truth, and the global start. On a machine shared with other busy
processes the fastest call is the least disturbed.

For comparison, the solver before its kernels were rewritten (commit 88eb1c1 and earlier: one
loss evaluation with gradient per trial step, per-event flows gathered and gradients reduced
by numpy) took, on this 2-core machine in the same session, 3.3 s (brick) and 2.4 s (grass)
per estimate with the bilinear splat, 12.8 s on tilted_plane (1.4 M events); see
docs/throughput.md and the git history of docs/results.md for the table it came from (2,962 and 2,368 ms there).

With one-pixel runs in the variance kernels and the fused serial TV map, one numba thread, CPU
seconds per estimate at a load average of 5 to 6: brick 1.13 s, grass 0.84, checkerboard 1.74,
checkerboard_blurred 1.47, rotation 1.24, tilted_plane 3.3. With the start's grid searches on a
subsample of some 50 000 events, a branch-free TV row kernel and faster backtracking on a level
that starts on a kink (this version; the same flows except the checkerboard's, AEE 0.0584 to
0.0578), alternating with the previous version in one process at a load average of 5 to 13:
brick 0.98 s (1.21), grass 0.53 (0.83), checkerboard 1.28 (1.65), tilted_plane 2.28 (3.15).
This script at a load average of about 2, fastest of 3 wall times, bilinear: two threads brick
728 ms, grass 421, checkerboard 954, tilted_plane 1576; one thread 895, 513, 1249, 2198. The
1 s target per window is met up to some 600 000 events, not on tilted_plane's 1.4 million.

Run: ``.venv/bin/python benchmarks/bench_variance.py [--repeats N] [--scenes brick grass] [--splat bilinear]``
"""

from __future__ import annotations

import argparse
import os
import time

import numba
import numpy as np

from estimator.solvers.dense_variance import DenseVarianceParams, dense_variance_flow
from estimator.splat import SPLATS
from tsmsim.experiments.accuracy import simulate_case


def _timed(fn, repeats: int) -> tuple[object, float, float]:
    """``(last result, median ms, fastest ms)`` of ``repeats`` calls."""
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - start)
    return result, 1e3 * float(np.median(times)), 1e3 * float(np.min(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--scenes", nargs="+", default=["brick", "grass"])
    parser.add_argument("--splat", nargs="+", choices=SPLATS, default=list(SPLATS),
                        help="splats to time (default: all of estimator.splat.SPLATS)")
    args = parser.parse_args()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"{os.cpu_count()} cores, {numba.get_num_threads()} numba threads, load average {load:.2f}")
    for name in args.scenes:
        case = simulate_case(name)
        shape = case.events.shape
        n_events = int(case.window.contains(np.asarray(case.events.t)).sum())
        for splat in args.splat:
            params = DenseVarianceParams(splat=splat)
            dense_variance_flow(case.events, (32, 32), case.window, params)  # compiles the kernels
            result, median, fastest = _timed(lambda: dense_variance_flow(case.events, shape, case.window, params),
                                             args.repeats)
            error = np.linalg.norm(result.flow - case.truth, axis=-1)[case.mask]
            levels = ", ".join(f"{1e3 * level['seconds']:.0f}" for level in result.info["levels"])
            start = ", ".join(f"{c:+.4f}" for c in result.info["global_flow"])
            print(f"{name:6s} {shape[1]} x {shape[0]}, {n_events} events, splat {splat:8s}: "
                  f"median {median:7.0f} ms, fastest {fastest:7.0f} ms per dense estimate; "
                  f"levels (finest first) {levels} ms; AEE {error.mean():.4f} px per dt; global start ({start})")


if __name__ == "__main__":
    main()
