"""Time one patch flow estimate (grid search + L-BFGS-B) for each loss.

A 32 x 32 patch of a sharp checkerboard (8 px squares) translating at
(1.3, -0.7) px per dt, tau = 50 ms, dt = 5 ms: a few thousand events in the
window. Prints milliseconds per estimate after JIT warm-up, the median of
repeated runs, split into building the loss, the grid search and the
refinement.

Run: ``python benchmarks/bench_patch.py [--repeats N]``
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from _analytic_events import translating_checkerboard  # noqa: E402

from estimator.defaults import DEFAULT_DT, DEFAULT_TAU  # noqa: E402
from estimator.losses import make_loss  # noqa: E402
from estimator.solvers.patch import estimate_patch_flow, loss_landscape  # noqa: E402

SHAPE = (32, 32)
FLOW = (1.3, -0.7)
T0 = 0.1


def _median_ms(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=200)
    args = parser.parse_args()
    velocity = (FLOW[0] / DEFAULT_DT, FLOW[1] / DEFAULT_DT)
    events = translating_checkerboard(SHAPE, 8.0, velocity, T0 - DEFAULT_TAU - DEFAULT_DT, T0 + 2 * DEFAULT_DT)
    window = np.count_nonzero((events.t > T0 - DEFAULT_TAU) & (events.t <= T0 + DEFAULT_DT))
    print(f"patch {SHAPE[1]}x{SHAPE[0]}, tau {DEFAULT_TAU * 1e3:g} ms, dt {DEFAULT_DT * 1e3:g} ms, "
          f"{window} events in (t0 - tau, t0 + dt], true flow {FLOW} px per dt")
    for name in ("surface_matching", "variance"):
        loss = make_loss(name, events, SHAPE, T0, DEFAULT_TAU, DEFAULT_DT)
        result = estimate_patch_flow(loss)
        grid = result.grid_u
        build = _median_ms(lambda: make_loss(name, events, SHAPE, T0, DEFAULT_TAU, DEFAULT_DT), args.repeats)
        search = _median_ms(lambda: loss_landscape(loss, grid, grid), args.repeats)
        coarse = _median_ms(lambda: estimate_patch_flow(loss, refine=False), args.repeats)
        total = _median_ms(lambda: estimate_patch_flow(loss), args.repeats)
        print(f"{name:>17}: {total:7.3f} ms per patch estimate (loss built beforehand: {build:.3f} ms; "
              f"grid {grid.size}x{grid.size}: {search:.3f} ms; without refinement {coarse:.3f} ms); "
              f"flow {np.round(result.flow, 4)}, {result.iterations} L-BFGS-B iterations")


if __name__ == "__main__":
    main()
