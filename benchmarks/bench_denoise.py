"""The background-activity filter on the simulator's realistic noise: what it keeps and what it does to flow.

Run: ``.venv/bin/python benchmarks/bench_denoise.py [--windows MS ...] [--scenes NAME ...] [--no-flow]``.

1. For a static scene (all its events are noise) and moving scenes of the
   catalogue and the own set, under :meth:`tsmsim.sensor.SensorConfig.realistic`
   from 0 to 55 ms: the percentage of the scene's events the filter keeps and of
   the noise events it removes, for each support window (radius 1 px); noise
   told from signal by a second run without shot noise
   (:mod:`tsmsim.experiments.denoising`).
2. Dense AEE of both methods at their defaults on the same moving scenes, noise-free,
   realistic, and realistic after the filter with its defaults
   (:func:`tsmsim.experiments.comparison.compare_methods`, frame TV-L1 rows included).
"""

from __future__ import annotations

import argparse
import time

from estimator import Window
from estimator.denoise import DEFAULT_BAF_WINDOW_S
from tsmsim.experiments.cases import DEFAULT_T0
from tsmsim.experiments.comparison import compare_methods, summary_markdown, to_markdown
from tsmsim.experiments.denoising import denoise_markdown, denoise_rows
from tsmsim.experiments.scene_sets import catalogue_and_own
from tsmsim.scene import scene_from_dict

SCENES = ("rectangle", "brick", "objects", "own_camera_slow", "own_camera_fast", "own_coins_slow", "own_dots",
          "own_lines", "own_grating_8")
"""Moving scenes measured by default: sharp and textured, slow and fast, sparse and dense."""

STATIC = scene_from_dict({"name": "static_camera", "description": "The 'camera' photograph, not moving",
                          "duration": 0.06, "camera": {"width": 346, "height": 260},
                          "background": {"texture": {"kind": "photo", "name": "camera"}}})
"""A static scene: every event of a run is noise."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--windows", nargs="+", type=float, default=[1, 2, 5, 10, 20], metavar="MS",
                        help="support windows to measure, ms")
    parser.add_argument("--scenes", nargs="+", default=list(SCENES), metavar="NAME",
                        help="moving scenes (catalogue or own)")
    parser.add_argument("--no-flow", action="store_true", help="skip the flow comparison (part 2)")
    args = parser.parse_args()
    by_name = {s.name: s for s in catalogue_and_own()}
    unknown = [n for n in args.scenes if n not in by_name]
    if unknown:
        raise SystemExit(f"--scenes: unknown {', '.join(unknown)} (known: {', '.join(by_name)})")
    scenes = [by_name[n] for n in args.scenes]
    window = Window(DEFAULT_T0)
    start = time.perf_counter()
    rows = []
    for scene in [STATIC, *scenes]:
        rows += denoise_rows(scene, t_end=window.end, windows_s=tuple(w * 1e-3 for w in args.windows))
    print(f"Background-activity filter, radius 1 px, SensorConfig.realistic(), events of 0..{window.end * 1e3:g} ms "
          f"(default window {DEFAULT_BAF_WINDOW_S * 1e3:g} ms):\n")
    print(denoise_markdown(rows))
    if not args.no_flow:
        flow_rows = compare_methods(scenes, noise=("none", "realistic", "realistic+baf"), window=window)
        print("\nDense flow, both methods at their defaults (AEE px per dt; realistic+baf: the filter's defaults):\n")
        print(to_markdown(flow_rows))
        print()
        print(summary_markdown(flow_rows))
    print(f"\nRun time: {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
