"""Mesh scenes: renders per second at 346 x 260 and end-to-end events per second (OpenGL, EGL on the CPU).

Run: ``NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/bench_mesh.py``. Prints, for each catalogue mesh
scene, the wall and CPU time per intensity render (one OpenGL id/depth pass plus the numba
texture kernel), per pass alone (``MeshRenderer._raster``), and of :func:`tsmsim.simulate.simulate`
over the scene.
"""

from __future__ import annotations

import time

import numpy as np

from tsmsim.render import make_renderer
from tsmsim.scene import load_scene
from tsmsim.sensor import SensorConfig
from tsmsim.simulate import simulate

SCENES = ("boxes_depth", "rotating_object")
RENDERS = 200


def _timed(fn, n):
    wall, cpu = time.perf_counter(), time.process_time()
    for i in range(n):
        fn(i)
    return (time.perf_counter() - wall) / n, (time.process_time() - cpu) / n


def main() -> None:
    for name in SCENES:
        scene = load_scene(name)
        r = make_renderer(scene)
        times = np.linspace(0.0, scene.duration, RENDERS)
        r.render(0.0)
        wall, cpu = _timed(lambda i: r.render(times[i] + 1e-7), RENDERS)
        pwall, pcpu = _timed(lambda i: r._raster(times[i] + 2e-7, 1), RENDERS)
        print(f"{name}: {1 / wall:.0f} renders/s wall ({1 / cpu:.0f} per CPU s); pass alone "
              f"{1 / pwall:.0f}/s wall ({1 / pcpu:.0f} per CPU s); {scene.shape[1]} x {scene.shape[0]}")
        wall, cpu = time.perf_counter(), time.process_time()
        result = simulate(scene, SensorConfig(), seed=0)
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        n = len(result.events.t)
        print(f"{name}: simulate {scene.duration:g} s: {n:,} events in {wall:.2f} s wall / {cpu:.2f} CPU s: "
              f"{n / wall / 1e3:.1f} k events/s wall ({n / cpu / 1e3:.1f} k per CPU s)")


if __name__ == "__main__":
    main()
