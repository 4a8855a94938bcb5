"""Batch throughput: a sweep of catalogue runs on 1 and on 2 local worker processes.

Run: ``.venv/bin/python benchmarks/bench_batch.py [--duration S] [--max-workers N] [--repeats R]``.
The sweep is four catalogue scenes (346 x 260) x the ideal and realistic sensors, one seed,
``--duration`` simulated seconds each (default 0.1): 8 runs. Each worker count writes into a fresh
folder with :func:`tsmsim.batch.run_sweep`, the worker processes' start included (1 worker runs in
this process with numba on every CPU; N workers run numba on CPUs // N threads each); the counts
take turns ``--repeats`` times (default 2) and the fastest of each is printed: runs/s, events/s and
the speed-up over 1 worker. Every file's SHA-256 is compared with the first run's (the HDF5 layout
is not always the same: see docs/batch.md). One warm-up run first fills numba's cache.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
from pathlib import Path

from tsmsim.batch import BatchSummary, read_manifest, run_sweep, sweep_from_dict
from tsmsim.executor import default_workers

SCENES = ("brick", "grass", "checkerboard", "objects")


def sweep(duration: float):
    return sweep_from_dict({"sweep": {"name": "bench", "duration": duration, "axes": {
        "scene": list(SCENES), "sensor": ["ideal", "realistic"], "seed": [0]}}}, source="bench_batch")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=0.1, help="simulated seconds per run (default 0.1)")
    parser.add_argument("--max-workers", type=int, default=2, help="largest worker count timed (default 2)")
    parser.add_argument("--repeats", type=int, default=2, help="turns of every worker count (default 2)")
    args = parser.parse_args()
    runs = sweep(args.duration)
    best: dict[int, BatchSummary] = {}
    reference, differing = None, set()
    with tempfile.TemporaryDirectory() as tmp:
        warm = sweep_from_dict({"sweep": {"duration": 0.01, "axes": {"scene": ["brick"]}}}, source="warm-up")
        run_sweep(warm, Path(tmp) / "warm", workers=1)
        for turn in range(args.repeats):
            for workers in range(1, args.max_workers + 1):
                folder = Path(tmp) / f"turn{turn}-workers{workers}"
                summary = run_sweep(runs, folder, workers=workers)
                if workers not in best or summary.seconds < best[workers].seconds:
                    best[workers] = summary
                digests = {name: record["sha256"] for name, record in read_manifest(folder).items()}
                reference = reference or digests
                differing |= {name for name in digests if digests[name] != reference[name]}
                shutil.rmtree(folder)
    print(f"{len(runs.runs)} runs ({', '.join(SCENES)} x ideal, realistic), {args.duration:g} s each, 346 x 260; "
          f"{default_workers()} CPUs; fastest of {args.repeats}")
    print(f"{'workers':>7s} {'wall s':>8s} {'runs/s':>8s} {'M events/s':>11s} {'speed-up':>9s}")
    for workers, summary in best.items():
        print(f"{workers:7d} {summary.seconds:8.2f} {summary.runs_per_second:8.2f} "
              f"{summary.n_events / summary.seconds / 1e6:11.2f} {best[1].seconds / summary.seconds:9.2f}")
    print(f"{best[1].n_events:,} events per sweep; files whose SHA-256 differed between runs: {len(differing)}")


if __name__ == "__main__":
    main()
