"""Time one patch flow estimate (grid search + L-BFGS-B) for each loss.

A 32 x 32 patch of a sharp checkerboard (8 px squares) translating at two
flows, tau = 50 ms, dt = 5 ms: a few thousand events in the window. Prints milliseconds per estimate after JIT warm-up (median and fastest of
repeated runs; on a shared machine the fastest is the least disturbed),
split into building the loss, the grid search and the refinement, for both
refinement optimizers.

Run: ``python benchmarks/bench_patch.py [--repeats N]``
"""

from __future__ import annotations

import argparse
import os
import time

# One BLAS thread: L-BFGS-B's 2 x 2 algebra gains nothing from threads, and their
# spinning disturbs the timings on a shared machine. Set before numpy loads BLAS.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from estimator import Window  # noqa: E402
from estimator.defaults import DEFAULT_DT, DEFAULT_TAU  # noqa: E402
from estimator.losses import make_loss  # noqa: E402
from estimator.solvers.patch import estimate_patch_flow, loss_landscape  # noqa: E402
from tsmsim.testing.analytic import checkerboard_events  # noqa: E402

SHAPE = (32, 32)
SQUARE = 8.0
FLOWS = ((0.6, 0.45), (1.3, -0.7))
"""True flows in px per dt: at the first both losses are accurate, at the second the
checkerboard's jumpy time surfaces bias surface matching and its refinement works longest."""
BOARD_OFFSET = (SQUARE + 0.25, 0.25)
"""Px: the corner of a dark square at t = 0 (a bright one at (0.25, 0.25)), off the pixel centres."""
T0 = 0.1
WINDOW = Window(T0, DEFAULT_TAU, DEFAULT_DT)


class _Timing:
    """Wall-clock milliseconds of repeated calls after one warm-up call: median and fastest."""

    def __init__(self, fn, repeats: int) -> None:
        fn()
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            fn()
            times.append(time.perf_counter() - start)
        self.median = 1e3 * float(np.median(times))
        self.fastest = 1e3 * float(np.min(times))

    def __str__(self) -> str:
        return f"{self.median:.3f} ms (fastest {self.fastest:.3f})"


def _bench_scene(flow: tuple[float, float], repeats: int) -> None:
    velocity = (flow[0] / DEFAULT_DT, flow[1] / DEFAULT_DT)
    events = checkerboard_events(SHAPE, velocity, T0 - DEFAULT_TAU - DEFAULT_DT, T0 + 2 * DEFAULT_DT, square=SQUARE,
                                 offset=BOARD_OFFSET)
    window = np.count_nonzero(WINDOW.contains(events.t))
    print(f"checkerboard ({SQUARE:g} px squares) in a {SHAPE[1]}x{SHAPE[0]} patch, tau {DEFAULT_TAU * 1e3:g} ms, "
          f"dt {DEFAULT_DT * 1e3:g} ms, {window} events in (t0 - tau, t0 + dt], true flow {flow} px per dt")
    for name in ("surface_matching", "variance"):
        loss = make_loss(name, events, SHAPE, WINDOW)
        grid = estimate_patch_flow(loss).grid_u
        build = _Timing(lambda: make_loss(name, events, SHAPE, WINDOW), repeats)
        one_call = _Timing(lambda: loss(np.array(flow)), repeats)
        search = _Timing(lambda: loss_landscape(loss, grid, grid), repeats)
        coarse = _Timing(lambda: estimate_patch_flow(loss, refine=False), repeats)
        print(f"  {name}: building the loss {build}; one loss + gradient {one_call}; "
              f"one {grid.size}x{grid.size} grid {search}; coarse + fine grid, no refinement {coarse}")
        for optimizer in ("bfgs", "l-bfgs-b"):
            total = _Timing(lambda: estimate_patch_flow(loss, optimizer=optimizer), repeats)
            result = estimate_patch_flow(loss, optimizer=optimizer)
            error = np.hypot(*(result.flow - np.array(flow)))
            print(f"    {optimizer:>8}: {total} per patch estimate; flow {np.round(result.flow, 4)} "
                  f"(error {error:.4f} px), {result.iterations} iterations")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=200)
    args = parser.parse_args()
    for flow in FLOWS:
        _bench_scene(flow, args.repeats)


if __name__ == "__main__":
    main()
