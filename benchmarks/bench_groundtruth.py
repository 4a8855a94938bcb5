"""Time the planar ground truth at 640 x 480: numba kernels against the numpy reference.

Two families of scenes, each with 1, 2 and 4 layers:

* ``sprites``: a smooth-noise background (800 x 600 texels, reflect border)
  panning and turning slowly; with 2 layers an opaque checkerboard sprite
  (160 x 120) crossing and rotating over it; with 4 layers also a soft-edged
  alpha sprite (128 x 128) and a small uniform rectangle, all occluding one
  another;
* ``plane``: a checkerboard plane tilted by 0.4 rad, seen in perspective by a
  camera under a constant twist (repeat border); with 2 and 4 layers the
  same sprites over it.

For each scene it prints the time of one velocity map (``velocity_at`` at
t), of one displacement map (``displacement_between`` from t to t + 5 ms)
and of both together (the velocity at t, then the displacement from t: a
planar renderer keeps its matrices and visibility at t for the second, as
:func:`~tsmsim.groundtruth.compute_ground_truth` asks them), masks included,
for the kernels (:mod:`tsmsim.groundtruth`) and for the pre-numba numpy
implementation kept as the tests' oracle (``tests/_groundtruth_reference.py``),
the ratio of the two "together" times, and whether the two agree (masks
equal, values within 1e-6 px or px/s). Every call asks a time not asked
before (t moves on by 0.1 ms a call), so that nothing a renderer keeps of
earlier calls helps. Times are the fastest of ``--repeats`` calls after a
warm-up (on a shared machine the fastest is the least disturbed) and,
beside it, the CPU time of that call's thread. By default everything runs on
one thread, so that the figures are CPU-honest: numba on one (the
reference's coverage kernel is parallel and is held to one too), and
numpy's BLAS on one (the reference's matrix products), unless
``OPENBLAS_NUM_THREADS`` says otherwise. ``--threads N`` gives numba N
threads and sets :data:`tsmsim.render.flow_kernels.THREADS` to N: the
visibility, velocity and displacement kernels spread blocks of rows over
them; the CPU time shown is then the calling thread's alone, so it
undercounts: compare wall times.

Run: ``.venv/bin/python benchmarks/bench_groundtruth.py [--repeats N] [--reference-repeats N] [--threads N]``
"""

from __future__ import annotations

import os

# Before numpy loads its BLAS: threads other than the caller's escape the per-thread CPU clock.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import sys
import time
from pathlib import Path

import numba
import numpy as np

from tsmsim.groundtruth import displacement_between, velocity_at
from tsmsim.render import flow_kernels
from tsmsim.render.planar import PlanarRenderer
from tsmsim.scene import motion as mo
from tsmsim.scene import texture as tx
from tsmsim.scene.scene import Camera, Layer, Scene

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import _groundtruth_reference as reference  # noqa: E402  (the tests' oracle)

WIDTH, HEIGHT = 640, 480
T, DT = 0.04, 0.005
"""Velocity at T; displacement from T to T + DT (s)."""
TARGET_MS = 5.0
"""Goal: one velocity map, one displacement map and their masks together."""


def _sprites() -> list[Layer]:
    """Three occluders: an opaque checkerboard, a soft alpha disc of noise, a small rectangle."""
    checker = Layer(tx.checkerboard(160, 120, square=20),
                    mo.AffineMotion(translation=mo.constant([150.0, 120.0], [300.0, 120.0]),
                                    angle=mo.constant(0.2, 1.5), center=(230.0, 180.0)), "transparent")
    yy, xx = np.mgrid[0:128, 0:128]
    disc = np.clip(1.2 - np.hypot(xx - 63.5, yy - 63.5) / 55.0, 0.0, 1.0).astype(np.float32)
    soft = Layer(tx.Texture(tx.noise(128, 128, seed=3).intensity, disc),
                 mo.AffineMotion(translation=mo.constant([300.0, 200.0], [-200.0, 150.0]),
                                 log_scale=mo.constant(0.0, 0.8), center=(364.0, 264.0)), "transparent")
    box = Layer(tx.uniform(100, 60, 0.9),
                mo.AffineMotion(translation=mo.constant([420.0, 80.0], [-350.0, 250.0])), "transparent")
    return [checker, soft, box]


def _background(kind: str) -> Layer:
    if kind == "sprites":
        return Layer(tx.noise(800, 600, seed=1),
                     mo.AffineMotion(translation=mo.constant([-80.0, -60.0], [120.0, 40.0]),
                                     angle=mo.constant(0.0, 0.3), center=(320.0, 240.0)), "reflect")
    intrinsics = mo.Intrinsics(500.0, 500.0, (WIDTH - 1) / 2, (HEIGHT - 1) / 2)
    camera = mo.ConstantTwist(linear=(0.1, -0.05, 0.2), angular=(0.05, 0.1, 0.2))
    return Layer(tx.checkerboard(512, 512, square=16),
                 mo.PlaneMotion(intrinsics, camera, (512, 512), depth=1.5, plane_rotation=(0.4, 0.0, 0.0),
                                texture_scale=2.0), "repeat")


def scene(kind: str, n_layers: int) -> Scene:
    """The ``kind`` scene ("sprites" or "plane") with ``n_layers`` layers (1, 2 or 4)."""
    return Scene(Camera(WIDTH, HEIGHT), 1.0, _background(kind), tuple(_sprites()[:n_layers - 1]))


def _fastest(fn, repeats: int) -> tuple[float, float, object]:
    """Fastest wall time (ms) of ``repeats`` calls ``fn(t)`` after a warm-up, at a new time each,
    that call's thread CPU time (ms), and the result at ``T``."""
    result = fn(T)
    best = (np.inf, np.inf)
    for i in range(repeats):
        wall, cpu = time.perf_counter(), time.thread_time()
        fn(T + 1e-4 * (i + 1))
        best = min(best, (1e3 * (time.perf_counter() - wall), 1e3 * (time.thread_time() - cpu)))
    return best[0], best[1], result


def _agree(new, old) -> bool:
    """Masks equal and values within 1e-6, for the (velocity, displacement) pairs of ``new`` and ``old``."""
    return all(np.array_equal(mask, ref_mask) and np.all(np.abs(values - ref_values) <= 1e-6)
               for (values, mask), (ref_values, ref_mask) in zip(new, old))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30, help="timed calls of the kernels per map")
    parser.add_argument("--reference-repeats", type=int, default=3, help="timed calls of the reference per map")
    parser.add_argument("--threads", type=int, default=1,
                        help="numba threads of the kernels (default 1; at most NUMBA_NUM_THREADS)")
    args = parser.parse_args()
    if not 1 <= args.threads <= numba.config.NUMBA_NUM_THREADS:
        parser.error(f"--threads must be 1 to {numba.config.NUMBA_NUM_THREADS} (NUMBA_NUM_THREADS), got {args.threads}")
    numba.set_num_threads(args.threads)
    flow_kernels.THREADS = args.threads
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"{WIDTH} x {HEIGHT}, velocity at t = {T} s, displacement over ({T}, {T + DT}) s; "
          f"{args.threads} numba thread{'s' if args.threads > 1 else ''}; {os.cpu_count()} cores, "
          f"load average {load:.2f}")
    print("ms: fastest wall (its CPU time); 'kernels' is tsmsim.groundtruth, 'numpy' the pre-numba reference")
    header = (f"{'scene':10s} {'layers':>6s} | {'velocity':>15s} {'displacement':>15s} {'together':>15s} | "
              f"{'numpy vel':>9s} {'numpy disp':>10s} {'together':>9s} | {'ratio':>6s} | agree | target")
    print(header)
    print("-" * len(header))
    for kind in ("sprites", "plane"):
        for n_layers in (1, 2, 4):
            renderer = PlanarRenderer(scene(kind, n_layers))
            vel = _fastest(lambda t: velocity_at(renderer, t), args.repeats)
            disp = _fastest(lambda t: displacement_between(renderer, t, t + DT), args.repeats)
            both = _fastest(lambda t: (velocity_at(renderer, t), displacement_between(renderer, t, t + DT)),
                            args.repeats)
            n = args.reference_repeats
            ref_vel = _fastest(lambda t: reference.velocity_at(renderer, t), n)
            ref_disp = _fastest(lambda t: reference.displacement_between(renderer, t, t + DT), n)
            ref_both = _fastest(lambda t: (reference.velocity_at(renderer, t),
                                           reference.displacement_between(renderer, t, t + DT)), n)
            verdict = "meets" if both[0] <= TARGET_MS else "MISSES"
            print(f"{kind:10s} {n_layers:6d} | {vel[0]:6.2f} ({vel[1]:5.2f}) {disp[0]:6.2f} ({disp[1]:5.2f}) "
                  f"{both[0]:6.2f} ({both[1]:5.2f}) | {ref_vel[0]:9.1f} {ref_disp[0]:10.1f} {ref_both[0]:9.1f} | "
                  f"{ref_both[0] / both[0]:5.0f}x | {'yes' if _agree(both[2], ref_both[2]) else 'NO':5s} | "
                  f"{verdict} {TARGET_MS:.0f} ms")


if __name__ == "__main__":
    main()
