"""How ``tsmsim simulate`` scales: wall and CPU time, peak memory and the split by stage.

Each row runs in a fresh process (so its peak RSS is its own) and simulates
into an HDF5 file with ground truth at the default 100 Hz (``GT_PERIOD``),
as ``tsmsim simulate`` does, then prints the run's wall time, its CPU time
(the process's, over the run alone: on a loaded machine the wall time grows,
the CPU time much less), peak RSS, real-time factor (simulated seconds per
wall second), events and renders, and the wall seconds of each stage
(:data:`tsmsim.simulate.STAGES`). Wall and CPU time are those of
``simulate_to_file`` (imports and the first compilation excluded: a warm-up
run of 10 ms in the same process loads the cached kernels first).

Rows are named ``SCENE-WxH-Ds``:

- ``pan``: the scale issue's run, a low-contrast checkerboard panning at
  (20, 5) px/s (``benchmarks/scenes/pan_640x480_60s.toml``), at 1, 10 and
  60 s and at 346 x 260, 640 x 480 and 1280 x 720;
- ``brick``: the catalogue's brick photo moving (400, 200) px/s, 1 s: the
  textured, fast case (38 million events at 640 x 480).

Run:

- ``.venv/bin/python benchmarks/bench_scale.py``: every pan row (durations x
  resolutions; the 60 s rows take minutes each) and the brick row;
- ``--quick``: the 1 s rows only;
- ``--durations 1 10 --resolutions 640x480``: a subset of the pan grid;
- ``--rows pan-640x480-60s``: named rows only (the issue's target row alone).

Two side studies, in this process:

- ``--storage``: the ground truth's storage: 16 velocity and displacement
  pairs with masks (the pan, 4 sprites, a plane under 3 sprites, the brick)
  written with h5py through several Blosc filters, one map per chunk, as
  :class:`tsmsim.io.hdf5.Sink` writes them; ms per pair and kB stored;
- ``--writer-thread``: whether a thread writing maps overlaps the main
  thread's numba kernels (it does not: h5py holds the GIL while the filter
  compresses).

Set ``NUMBA_NUM_THREADS=1`` for figures that compare across machines and
loads: the renderer's kernel is parallel, and on a machine whose cores are
busy its threads wait for them (``docs/scale.md``).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
PAN = HERE / "scenes" / "pan_640x480_60s.toml"
DURATIONS = (1.0, 10.0, 60.0)
RESOLUTIONS = ((346, 260), (640, 480), (1280, 720))
TARGET = {"pan-640x480-60s": (120.0, 1024.0)}
"""The issue's target: wall seconds and peak MB of the 60 s pan at 640 x 480."""

_CHILD = r"""
import json, resource, sys, time
from tsmsim.scene import scene_from_dict
from tsmsim.simulate import simulate_to_file
spec = json.loads(sys.argv[1])
scene = scene_from_dict(spec["scene"])
simulate_to_file(scene, spec["output"], t_end=0.01)  # loads the cached kernels
cpu = time.process_time()
summary = simulate_to_file(scene, spec["output"], t_end=spec["duration"])
cpu = time.process_time() - cpu
peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps({"events": summary.n_events, "renders": summary.n_renders, "wall": summary.total_seconds,
                  "cpu": cpu, "rtf": summary.real_time_factor, "peak_mb": peak_mb, "stages": summary.stage_seconds,
                  "gt_maps": summary.n_velocity_maps + summary.n_displacement_maps}))
"""


def pan_scene(width: int, height: int) -> dict:
    """The pan of ``benchmarks/scenes/pan_640x480_60s.toml`` on a ``width`` x ``height`` camera."""
    import tomllib

    scene = tomllib.loads(PAN.read_text())
    scene["camera"] = {"width": width, "height": height}
    return scene


def brick_scene(width: int, height: int) -> dict:
    """The catalogue's brick photo moving (400, 200) px/s for 1 s."""
    return {"name": "brick_fast", "duration": 1.0, "camera": {"width": width, "height": height},
            "background": {"border": "reflect", "texture": {"kind": "photo", "name": "brick"},
                           "motion": {"kind": "affine", "velocity": [400.0, 200.0]}}}


SCENES = {"pan": pan_scene, "brick": brick_scene}


def row_name(scene: str, width: int, height: int, duration: float) -> str:
    return f"{scene}-{width}x{height}-{duration:g}s"


def parse_row(name: str) -> tuple[str, int, int, float]:
    """``"pan-640x480-60s"`` -> ``("pan", 640, 480, 60.0)``; a ValueError names what is wrong."""
    match = re.fullmatch(r"(\w+)-(\d+)x(\d+)-([0-9.]+)s", name)
    if match is None or match[1] not in SCENES:
        raise ValueError(f"row must be SCENE-WxH-Ds with SCENE one of {', '.join(SCENES)}, got {name!r}")
    scene, width, height, duration = match[1], int(match[2]), int(match[3]), float(match[4])
    if scene == "brick" and duration > 1.0:
        raise ValueError(f"the brick scene lasts 1 s, got {name!r}")
    return scene, width, height, duration


def _resolution(text: str) -> tuple[int, int]:
    match = re.fullmatch(r"(\d+)x(\d+)", text)
    if match is None:
        raise argparse.ArgumentTypeError(f"resolution must be WxH, e.g. 640x480, got {text!r}")
    return int(match[1]), int(match[2])


def run_row(name: str, folder: Path) -> dict:
    """Run the row ``name`` in a fresh process; its figures, with the file's size in MB."""
    scene, width, height, duration = parse_row(name)
    spec = {"scene": SCENES[scene](width, height), "duration": duration, "output": str(folder / f"{name}.h5")}
    done = subprocess.run([sys.executable, "-c", _CHILD, json.dumps(spec)], capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(f"{name} failed:\n{done.stderr}")
    row = json.loads(done.stdout.splitlines()[-1])
    row["size_mb"] = Path(spec["output"]).stat().st_size / 1e6
    Path(spec["output"]).unlink()
    return row


def selected_rows(args: argparse.Namespace) -> list[str]:
    """The rows the options ask for, in order."""
    if args.rows:
        for name in args.rows:
            parse_row(name)
        return list(args.rows)
    durations = args.durations or ((1.0,) if args.quick else DURATIONS)
    resolutions = args.resolutions or RESOLUTIONS
    rows = [row_name("pan", w, h, d) for d in durations for w, h in resolutions]
    if args.durations is None and args.resolutions is None:
        rows.append(row_name("brick", 640, 480, 1.0))
    return rows


def _storage_filters() -> dict:
    import hdf5plugin

    blosc, blosc2 = hdf5plugin.Blosc, hdf5plugin.Blosc2
    return {
        "zstd 5, shuffle": blosc(cname="zstd", clevel=5, shuffle=blosc.SHUFFLE),
        "zstd 1, shuffle": blosc(cname="zstd", clevel=1, shuffle=blosc.SHUFFLE),
        "zstd 1, bit shuffle": blosc(cname="zstd", clevel=1, shuffle=blosc.BITSHUFFLE),
        "LZ4 5, shuffle": blosc(cname="lz4", clevel=5, shuffle=blosc.SHUFFLE),
        "LZ4 5, bit shuffle": blosc(cname="lz4", clevel=5, shuffle=blosc.BITSHUFFLE),
        "Blosc2 LZ4 5, shuffle": blosc2(cname="lz4", clevel=5, filters=blosc2.SHUFFLE),
    }


def storage(repeats: int = 3) -> None:
    """Print ms per (velocity, displacement) pair with masks and kB stored, per filter and scene."""
    import time

    import h5py
    import numpy as np

    sys.path.insert(0, str(HERE))
    import bench_groundtruth

    from tsmsim.groundtruth import compute_ground_truth
    from tsmsim.render import make_renderer
    from tsmsim.scene import scene_from_dict
    from tsmsim.simulate import default_ground_truth_times

    scenes = {"pan": scene_from_dict(pan_scene(640, 480)), "4 sprites": bench_groundtruth.scene("sprites", 4),
              "plane + 3 sprites": bench_groundtruth.scene("plane", 4),
              "brick": scene_from_dict(brick_scene(640, 480))}
    fields = ("velocity", "velocity_mask", "displacement", "displacement_mask")
    print("640 x 480, 16 pairs of maps written one map per chunk; ms of wall per pair (fastest of "
          f"{repeats}), kB stored per pair")
    print(f"{'filter':24s} " + " ".join(f"{name:>20s}" for name in scenes))
    truths = {}
    for name, scene in scenes.items():
        times, intervals = default_ground_truth_times(0.0, 0.16)
        truths[name] = compute_ground_truth(make_renderer(scene), times[:16], intervals[:16])
    with tempfile.TemporaryDirectory() as tmp:
        for label, options in _storage_filters().items():
            cells = []
            for name, truth in truths.items():
                best, path = np.inf, Path(tmp, "storage.h5")
                for _ in range(repeats):
                    started = time.perf_counter()
                    with h5py.File(path, "w") as file:
                        for field in fields:
                            values = getattr(truth, field)
                            dataset = file.create_dataset(field, shape=values.shape, dtype=values.dtype,
                                                          chunks=(1,) + values.shape[1:], rdcc_nbytes=0, **options)
                            for k in range(values.shape[0]):
                                dataset[k] = values[k]
                    best = min(best, time.perf_counter() - started)
                cells.append(f"{1e3 * best / 16:8.1f} ms {path.stat().st_size / 16e3:7.0f} kB")
            print(f"{label:24s} " + " ".join(f"{cell:>20s}" for cell in cells), flush=True)


def writer_thread(maps: int = 60) -> None:
    """Print the time of writing ``maps`` maps, of as many numba kernel calls, and of both in two threads."""
    import threading
    import time

    import h5py
    import numba
    import numpy as np

    from tsmsim.io.hdf5 import GT_COMPRESSION

    @numba.njit(nogil=True)
    def work(values):
        total = 0.0
        for i in range(values.size):
            total += np.sqrt(values[i] + 1.0)
        return total

    data = (np.random.default_rng(0).random((480, 640, 2)) * 20).astype(np.float32)
    flat = data.ravel()
    work(flat)

    def writes(path):
        with h5py.File(path, "w") as file:
            dataset = file.create_dataset("v", shape=(maps,) + data.shape, dtype=np.float32,
                                          chunks=(1,) + data.shape, rdcc_nbytes=0, **GT_COMPRESSION)
            for k in range(maps):
                dataset[k] = data

    def kernels():
        for _ in range(maps):
            work(flat)

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp, "writer.h5")
        timings = {}
        for label, fn in (("writes", lambda: writes(path)), ("kernels (nogil)", kernels)):
            started = time.perf_counter()
            fn()
            timings[label] = time.perf_counter() - started
        started = time.perf_counter()
        thread = threading.Thread(target=writes, args=(path,))
        thread.start()
        kernels()
        thread.join()
        both = time.perf_counter() - started
    print(f"{maps} maps of 640 x 480 x 2 float32 written (GT_COMPRESSION): {timings['writes']:.3f} s; "
          f"{maps} nogil numba calls: {timings['kernels (nogil)']:.3f} s; in two threads at once: {both:.3f} s "
          f"(in turn: {sum(timings.values()):.3f} s)")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="only the 1 s rows")
    parser.add_argument("--durations", type=float, nargs="+", help="pan durations in s (default 1 10 60)")
    parser.add_argument("--resolutions", type=_resolution, nargs="+",
                        help="pan resolutions WxH (default 346x260 640x480 1280x720)")
    parser.add_argument("--rows", nargs="+", help="named rows only, e.g. pan-640x480-60s brick-640x480-1s")
    parser.add_argument("--storage", action="store_true", help="compare ground-truth filters instead")
    parser.add_argument("--writer-thread", action="store_true", help="time a writer thread beside numba instead")
    args = parser.parse_args(argv)
    if args.storage or args.writer_thread:
        if args.storage:
            storage()
        if args.writer_thread:
            writer_thread()
        return
    try:
        rows = selected_rows(args)
    except ValueError as err:
        parser.error(str(err))
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    threads = os.environ.get("NUMBA_NUM_THREADS", f"{os.cpu_count()} (NUMBA_NUM_THREADS unset)")
    print(f"{os.cpu_count()} cores, load average {load:.2f} at the start, numba threads {threads}; "
          f"wall and CPU s of simulate_to_file; stages in wall s")
    print(f"{'run':20s} {'wall s':>7s} {'CPU s':>7s} {'RTF':>5s} {'peak MB':>7s} {'events':>11s} {'renders':>7s} "
          f"{'GT maps':>7s} {'file MB':>7s}  stages")
    with tempfile.TemporaryDirectory() as tmp:
        for name in rows:
            r = run_row(name, Path(tmp))
            stages = " ".join(f"{k}={v:.2f}" for k, v in r["stages"].items())
            verdict = ""
            if name in TARGET:
                wall, mb = TARGET[name]
                ok = r["wall"] <= wall and r["peak_mb"] <= mb
                verdict = f"  {'meets' if ok else 'MISSES'} {wall:.0f} s / {mb:.0f} MB"
            print(f"{name:20s} {r['wall']:7.2f} {r['cpu']:7.2f} {r['rtf']:5.2f} {r['peak_mb']:7.0f} "
                  f"{r['events']:11,d} {r['renders']:7d} {r['gt_maps']:7d} {r['size_mb']:7.1f}  {stages}{verdict}",
                  flush=True)


if __name__ == "__main__":
    main()
