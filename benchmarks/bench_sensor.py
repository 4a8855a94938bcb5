"""Throughput of the pixel model on a translating brick texture.

346 x 260 frames (DAVIS346 size) of ``skimage.data.brick()`` normalised to
[0, 1], translated by 0.5 px per frame with ``cv2.warpAffine``, pre-rendered
so that rendering is not timed. C+ = C- = 0.2, no noise, 1 ms between frames.
Reports events per second and frames per second of ``PixelModel.step`` after
JIT warm-up, best and median of several repeats, both in wall-clock time and
in the CPU time of the calling thread (the kernels are serial, so CPU time is
the figure that other processes on a shared machine disturb least), then the
share of each stage.

Run: ``.venv/bin/python benchmarks/bench_sensor.py [--frames N] [--repeats R]``
"""

from __future__ import annotations

import argparse
import os
import time

import cv2
import numpy as np
import skimage.data

from tsmsim.sensor import pixel_model
from tsmsim.sensor.pixel_model import PixelModel, SensorConfig

HEIGHT, WIDTH = 260, 346
SHIFT_PER_FRAME = 0.5  # px
FRAME_INTERVAL = 1e-3  # s
CONFIG = SensorConfig(contrast_threshold_pos=0.2, contrast_threshold_neg=0.2)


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


def run_once(frames: list[np.ndarray]) -> tuple[float, float, int]:
    """Wall and thread-CPU seconds spent in ``step`` over all frames, and the number of events."""
    model = PixelModel(height=HEIGHT, width=WIDTH, config=CONFIG)
    model.reset(frames[0], 0.0)
    n_events = 0
    wall, cpu = time.perf_counter(), time.thread_time()
    for k in range(1, len(frames)):
        n_events += len(model.step(frames[k], k * FRAME_INTERVAL))
    return time.perf_counter() - wall, time.thread_time() - cpu, n_events


def stage_times(frames: list[np.ndarray]) -> dict[str, float]:
    """Thread-CPU seconds per frame of each stage of ``step``, timed separately."""
    model = PixelModel(height=HEIGHT, width=WIDTH, config=CONFIG)
    model.reset(frames[0], 0.0)
    totals = dict.fromkeys(("log + checks", "pixel kernel", "sort by time"), 0.0)
    for k in range(1, len(frames)):
        t_prev, t = model.time, k * FRAME_INTERVAL
        c0 = time.thread_time()
        model._load_log(model._log_next, frames[k], "image", from_log=False)
        c1 = time.thread_time()
        n = model._run_kernel(t)
        c2 = time.thread_time()
        pixel_model._sort_by_time(*(b[:n] for b in model._buffers), t_prev, t)
        c3 = time.thread_time()
        for name, seconds in zip(totals, (c1 - c0, c2 - c1, c3 - c2)):
            totals[name] += seconds
    return {name: total / (len(frames) - 1) for name, total in totals.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=400, help="frames per repeat (default 400)")
    parser.add_argument("--repeats", type=int, default=9, help="timed repeats (default 9)")
    args = parser.parse_args()

    frames = brick_frames(args.frames + 1)
    run_once(frames[:5])  # JIT compile or load from the numba cache
    results = [run_once(frames) for _ in range(args.repeats)]
    n_events = results[0][2]
    if any(n != n_events for _, _, n in results):
        raise RuntimeError("event count changed between repeats: the model is not deterministic")
    stages = stage_times(frames)

    print(f"pixel model, {WIDTH}x{HEIGHT} brick texture translating {SHIFT_PER_FRAME} px/frame, "
          f"C=0.2, no noise, serial kernels")
    print(f"{args.frames} frames per repeat, {n_events} events ({n_events / args.frames:.0f} per frame), "
          f"{args.repeats} repeats, load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    print()
    print(f"{'clock':<7}{'':<8}{'ms per frame':>14}{'frames/s':>11}{'Mevents/s':>11}")
    for clock, column in (("wall", 0), ("cpu", 1)):
        seconds = np.array([r[column] for r in results])
        for label, s in (("best", seconds.min()), ("median", np.median(seconds))):
            print(f"{clock:<7}{label:<8}{1e3 * s / args.frames:>14.3f}{args.frames / s:>11.0f}"
                  f"{n_events / s / 1e6:>11.1f}")
    print()
    total = sum(stages.values())
    print(f"{'stage (cpu)':<16}{'ms per frame':>14}{'share':>8}")
    for name, s in stages.items():
        print(f"{name:<16}{1e3 * s:>14.3f}{100 * s / total:>7.0f}%")


if __name__ == "__main__":
    main()
