"""Simulator throughput: rendering, ground truth and the whole scene -> events pipeline.

Run: ``.venv/bin/python benchmarks/bench_simulator.py``. 346 x 260 sensor,
a textured plane translating at 200 px/s, C = 0.2, no noise. Prints frames
per second of the renderer (one planar layer, with cv2.warpPerspective on
the same texture timed beside it as a peer), ground-truth maps per second
and end-to-end events per second of :func:`tsmsim.simulate.simulate_chunks`.
"""

from __future__ import annotations

import time

import cv2
import numpy as np

from tsmsim.groundtruth import displacement_between, velocity_at
from tsmsim.render.planar import PlanarRenderer
from tsmsim.scene import scene_from_dict
from tsmsim.sensor import SensorConfig
from tsmsim.simulate import simulate_chunks

WIDTH, HEIGHT = 346, 260


def plane_scene(texture: dict, duration: float = 0.2):
    return scene_from_dict({
        "duration": duration,
        "camera": {"width": WIDTH, "height": HEIGHT},
        "background": {"texture": texture, "motion": {"kind": "affine", "velocity": [200.0, 0.0]}},
    })


def best_rate(fn, n: int, repeats: int = 5) -> float:
    """Calls per second, best of ``repeats`` runs of ``n`` calls (after one warm-up call)."""
    fn(0)
    best = 0.0
    for _ in range(repeats):
        start = time.perf_counter()
        for i in range(n):
            fn(i)
        best = max(best, n / (time.perf_counter() - start))
    return best


def main() -> None:
    scene = plane_scene({"kind": "photo", "name": "brick"})
    renderer = PlanarRenderer(scene)
    texture = scene.background.texture.intensity
    motion = scene.background.motion

    ours = best_rate(lambda i: renderer.render(i * 1e-4), 2000)
    peer = best_rate(lambda i: cv2.warpPerspective(
        texture, motion.homography(i * 1e-4), (WIDTH, HEIGHT), flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REFLECT), 2000)
    ss2 = best_rate(lambda i: PlanarRenderer.render(ss_renderer, i * 1e-4), 300) if (
        ss_renderer := PlanarRenderer(scene, 2)) else 0.0
    vel = best_rate(lambda i: velocity_at(renderer, i * 1e-4), 50)
    disp = best_rate(lambda i: displacement_between(renderer, i * 1e-4, i * 1e-4 + 0.005), 50)

    print(f"sensor {WIDTH}x{HEIGHT}, one planar layer (brick photo), translating 200 px/s")
    print(f"{'what':46s} {'rate':>14s}")
    print(f"{'render, numba bilinear (frames/s)':46s} {ours:14,.0f}")
    print(f"{'render, cv2.warpPerspective peer (frames/s)':46s} {peer:14,.0f}   ratio ours/peer {ours / peer:.2f}")
    print(f"{'render, 2x2 supersampling (frames/s)':46s} {ss2:14,.0f}")
    print(f"{'ground-truth velocity maps (maps/s)':46s} {vel:14,.1f}")
    print(f"{'ground-truth displacement maps (maps/s)':46s} {disp:14,.1f}")

    for name, tex in (("brick", {"kind": "photo", "name": "brick"}),
                      ("checkerboard", {"kind": "checkerboard", "width": 512, "height": 512, "square": 16})):
        scene = plane_scene(tex, duration=0.5)
        list(simulate_chunks(plane_scene(tex, duration=0.01)))  # JIT warm-up
        times: list[float] = []
        start = time.perf_counter()
        n = sum(len(c) for c in simulate_chunks(scene, SensorConfig(), render_times=times))
        elapsed = time.perf_counter() - start
        print(f"{'end to end, ' + name + ' 0.5 s (events/s)':46s} {n / elapsed:14,.0f}"
              f"   {n:,} events, {len(times)} renders, {elapsed:.2f} s")


if __name__ == "__main__":
    main()
