"""Throughput of the pixel model on a translating brick texture.

346 x 260 frames (DAVIS346 size) of ``skimage.data.brick()`` normalised to
[0, 1], translated by 0.5 px per frame with ``cv2.warpAffine``, pre-rendered
so that rendering is not timed. C+ = C- = 0.2, no noise, 1 ms between frames.
Reports events per second and frames per second of ``PixelModel.step`` after
JIT warm-up (best and median of several repeats), and the share of each stage.

Run: ``.venv/bin/python benchmarks/bench_sensor.py [--frames N] [--repeats R] [--threads T]``
"""

from __future__ import annotations

import argparse
import time

import cv2
import numba
import numpy as np
import skimage.data

from tsmsim.sensor import pixel_model
from tsmsim.sensor.pixel_model import PixelModel, SensorConfig

HEIGHT, WIDTH = 260, 346
SHIFT_PER_FRAME = 0.5  # px
FRAME_INTERVAL = 1e-3  # s


def brick_frames(n_frames: int) -> list[np.ndarray]:
    """``n_frames`` float32 (260, 346) frames of the brick texture shifted 0.5 px per frame."""
    texture = skimage.data.brick().astype(np.float32)
    texture = (texture - texture.min()) / (texture.max() - texture.min())
    frames = []
    for k in range(n_frames):
        affine = np.float32([[1, 0, -SHIFT_PER_FRAME * k], [0, 1, 0]])
        frames.append(cv2.warpAffine(
            texture, affine, (WIDTH, HEIGHT), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT,
        ))
    return frames


def run_once(frames: list[np.ndarray]) -> tuple[float, int]:
    """Seconds spent in ``step`` over all frames, and the number of events."""
    model = PixelModel(HEIGHT, WIDTH, SensorConfig())
    model.reset(frames[0], 0.0)
    n_events = 0
    start = time.perf_counter()
    for k in range(1, len(frames)):
        n_events += len(model.step(frames[k], k * FRAME_INTERVAL))
    return time.perf_counter() - start, n_events


def stage_times(frames: list[np.ndarray]) -> dict[str, float]:
    """Seconds per frame of each stage of ``step``, timed separately."""
    model = PixelModel(HEIGHT, WIDTH, SensorConfig())
    model.reset(frames[0], 0.0)
    totals = dict.fromkeys(("log + checks", "pixel kernel", "sort by time"), 0.0)
    for k in range(1, len(frames)):
        t_prev, t = model.time, k * FRAME_INTERVAL
        c0 = time.perf_counter()
        model._load_log(model._log_next, frames[k], "image", from_log=False)
        c1 = time.perf_counter()
        n = model._run_kernel(t)
        c2 = time.perf_counter()
        pixel_model._sort_by_time(*(b[:n] for b in model._buffers), t_prev, t)
        c3 = time.perf_counter()
        for name, seconds in zip(totals, (c1 - c0, c2 - c1, c3 - c2)):
            totals[name] += seconds
    return {name: total / (len(frames) - 1) for name, total in totals.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=400, help="frames per repeat (default 400)")
    parser.add_argument("--repeats", type=int, default=7, help="timed repeats (default 7)")
    parser.add_argument("--threads", type=int, default=None, help="numba threads (default: all)")
    args = parser.parse_args()
    if args.threads is not None:
        numba.set_num_threads(args.threads)

    frames = brick_frames(args.frames + 1)
    run_once(frames[:5])  # JIT compile / load from cache
    results = [run_once(frames) for _ in range(args.repeats)]
    n_events = results[0][1]
    if any(n != n_events for _, n in results):
        raise RuntimeError("event count changed between repeats: the model is not deterministic")
    seconds = np.array([s for s, _ in results])
    stages = stage_times(frames)

    print(f"pixel model, {WIDTH}x{HEIGHT} brick texture translating {SHIFT_PER_FRAME} px/frame, "
          f"C=0.2, no noise, numba threads={numba.get_num_threads()}")
    print(f"{args.frames} frames per repeat, {n_events} events ({n_events / args.frames:.0f} per frame), "
          f"{args.repeats} repeats")
    print()
    print(f"{'':<8}{'time per frame (ms)':>22}{'frames/s':>12}{'Mevents/s':>12}")
    for label, s in (("best", seconds.min()), ("median", np.median(seconds))):
        print(f"{label:<8}{1e3 * s / args.frames:>22.3f}{args.frames / s:>12.0f}{n_events / s / 1e6:>12.1f}")
    print()
    total = sum(stages.values())
    print(f"{'stage':<16}{'ms per frame':>14}{'share':>8}")
    for name, s in stages.items():
        print(f"{name:<16}{1e3 * s:>14.3f}{100 * s / total:>7.0f}%")


if __name__ == "__main__":
    main()
