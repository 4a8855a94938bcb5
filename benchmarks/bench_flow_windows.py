"""Flow windows per second over a 346 x 260 recording (the catalogue's brick), on 1 and 2 worker processes.

Simulates the catalogue scene (default brick, 346 x 260, 0.1 s) once into a
temporary folder, then times :func:`tsmsim.evaluation.estimate_sequence` (what
``tsmsim estimate --every`` runs) over the windows from ``t0 = tau`` every
``--every`` seconds, for surface_matching and variance, with ``workers`` 1
(this process, numba on every CPU) and 2 (two spawned processes, CPUs // 2
numba threads each). The wall time includes starting the worker processes,
as a user's run does; the flows of both are checked to be equal, bit for bit.

Also times the reads a window costs: its events from the HDF5 event file
(``read_events(path, between=...)``, what each task does), and one window of
the written flow sequence (:meth:`tsmsim.io.FlowSequence.window`); medians
of ``--repeats`` reads.

Run: ``.venv/bin/python benchmarks/bench_flow_windows.py [--scene brick] [--every 0.005] [--repeats 20]``
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from estimator import DEFAULT_DT, DEFAULT_TAU, DENSE_METHODS, Window
from tsmsim.evaluation import estimate_sequence, times_every
from tsmsim.executor import default_workers
from tsmsim.io import read_events, read_flow_sequence, write_flow_sequence
from tsmsim.scene import load_scene
from tsmsim.simulate import simulate_to_file


def _median_ms(fn, repeats: int) -> float:
    fn()  # warm: the file system's cache, h5py's plugin
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="brick", help="catalogue scene (default brick)")
    parser.add_argument("--every", type=float, default=0.005, help="step between windows in s (default 0.005)")
    parser.add_argument("--repeats", type=int, default=20, help="reads timed per median (default 20)")
    args = parser.parse_args()

    scene = load_scene(args.scene)
    with tempfile.TemporaryDirectory() as folder:
        events_path = Path(folder) / f"{scene.name}.h5"
        start = time.perf_counter()
        summary = simulate_to_file(scene, events_path)
        print(f"scene {scene.name}: {scene.camera.width} x {scene.camera.height}, {summary.n_events:,} events "
              f"over {scene.duration:g} s (simulated in {time.perf_counter() - start:.1f} s); "
              f"{default_workers()} CPUs")
        times = times_every(events_path, args.every, tau=DEFAULT_TAU, dt=DEFAULT_DT).times
        print(f"{times.size} windows, t0 = {times[0]:g} .. {times[-1]:g} s every {args.every:g} s, "
              f"tau = {DEFAULT_TAU * 1e3:g} ms, dt = {DEFAULT_DT * 1e3:g} ms")
        # compile (or load from numba's cache) in this process, so that workers=1 is not charged for it
        for method in DENSE_METHODS:
            list(estimate_sequence(events_path, times[:1], method=method))

        print(f"{'method':18s} {'workers':>7s} {'wall [s]':>9s} {'windows/s':>10s}")
        last = None
        for method in DENSE_METHODS:
            flows = {}
            for workers in (1, 2):
                start = time.perf_counter()
                flows[workers] = list(estimate_sequence(events_path, times, method=method, workers=workers))
                seconds = time.perf_counter() - start
                print(f"{method:18s} {workers:7d} {seconds:9.2f} {times.size / seconds:10.2f}")
            same = all(np.array_equal(a.flow, b.flow) and np.array_equal(a.data_mask, b.data_mask)
                       for a, b in zip(flows[1], flows[2]))
            print(f"{'':18s} flows of 1 and 2 workers equal bit for bit: {same}")
            last = flows[1]

        window = Window(float(times[times.size // 2]))
        n_window = len(read_events(events_path, between=(window.start, window.end)))
        read_ms = _median_ms(lambda: read_events(events_path, between=(window.start, window.end)), args.repeats)
        all_ms = _median_ms(lambda: read_events(events_path), max(3, args.repeats // 5))
        print(f"read one window's events ({n_window:,} of {summary.n_events:,}) from the event file: "
              f"median {read_ms:.2f} ms (the whole file: {all_ms:.1f} ms)")
        sequence_path = write_flow_sequence(Path(folder) / "flows.h5", last)
        sequence = read_flow_sequence(sequence_path)
        flow_ms = _median_ms(lambda: sequence.window(times.size // 2), args.repeats)
        size_mb = sequence_path.stat().st_size / 1e6
        print(f"read one window of the flow sequence ({size_mb:.1f} MB for {len(sequence)} windows): "
              f"median {flow_ms:.2f} ms")


if __name__ == "__main__":
    main()
