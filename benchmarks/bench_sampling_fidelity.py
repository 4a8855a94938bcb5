"""Sampling fidelity: per-pixel event counts against a fixed 20 kHz reference.

The pixel model takes the log intensity as linear between two render times,
so the render times decide how many crossings a pixel sees. For each textured
catalogue scene (every scene with a layer whose texture is not uniform) and
a few fast scenes built here (so that a setting is not tuned to the
catalogue alone), this simulates the scene with the given
:class:`~tsmsim.sensor.SamplingConfig` and with a reference rendered at a
fixed rate (20 kHz unless ``--reference-rate``), and prints per scene: render
times, events, their ratio to the reference's, the Pearson correlation of the
per-pixel event counts (both polarities, ``np.bincount(y * W + x)``) and the
wall time of the simulation (events only, no ground truth). Default sensor
(C = 0.2, no noise), so each run is deterministic.

``--sweep`` runs ``lambda`` in (0.5, 0.35, 0.25, 0.2, 0.15, 0.1) with no rate
floor, each with ``max_log_change`` in (None, 0.1, 0.05) (other lists with
``--lambdas`` and ``--max-log-changes``), and prints one row per setting:
mean and worst correlation over the scenes, mean event ratio, total renders
and total time, then each scene's correlation under each setting. The
references are computed once per run. The sweep simulates the first 0.02 s
of each scene unless ``--duration`` says otherwise, to run in about ten
minutes; the correlation falls with the duration (brick at (400, 200) px/s,
default sampling: 0.990 over 0.02 s, 0.961 over 0.1 s), so confirm a
choice over the full 0.1 s.

Run (one numba thread: the figures are then comparable on a shared machine)::

    NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/bench_sampling_fidelity.py \\
        [--lambda 0.5] [--max-log-change none] [--min-rate none] [--duration S] [--scenes a,b]
        [--sweep [--lambdas 0.5,0.1] [--max-log-changes none,0.05]]
"""

from __future__ import annotations

import argparse
import itertools
import os
import sys
import time
import tomllib
from dataclasses import dataclass

import numpy as np

from tsmsim.scene import load_scene, scene_from_dict
from tsmsim.scene.loader import available_scenes, catalogue_toml
from tsmsim.scene.scene import Scene
from tsmsim.sensor import DEFAULT_MAX_DISPLACEMENT, SamplingConfig, SensorConfig
from tsmsim.simulate import simulate_chunks

REFERENCE_RATE = 20_000.0  # Hz
SWEEP_LAMBDAS = (0.5, 0.35, 0.25, 0.2, 0.15, 0.1)  # px
SWEEP_MAX_LOG_CHANGES = (None, 0.1, 0.05)  # log units
SWEEP_DURATION = 0.02  # s of each scene in the sweep: with max_log_change it renders up to ~10 kHz
CAMERA = {"width": 346, "height": 260}  # the catalogue's sensor


@dataclass(frozen=True)
class Run:
    """One simulation: render times used, per-pixel event counts (H * W), wall seconds."""

    renders: int
    counts: np.ndarray
    seconds: float

    @property
    def events(self) -> int:
        return int(self.counts.sum())


def _plane(name: str, texture: dict, velocity: tuple[float, float], border: str | None = None) -> Scene:
    background = {"texture": texture, "motion": {"kind": "affine", "velocity": list(velocity)}}
    if border is not None:
        background["border"] = border
    return scene_from_dict({"name": name, "duration": 0.1, "camera": CAMERA, "background": background},
                           source=f"<{name}>")


def extra_scenes() -> dict[str, Scene]:
    """Fast scenes beyond the catalogue: diagonal motion, so bilinear rendering is not linear in time."""
    return {
        "+brick_400_200": _plane("brick_400_200", {"kind": "photo", "name": "brick"}, (400.0, 200.0)),
        "+camera_pan": _plane("camera_pan", {"kind": "photo", "name": "camera"}, (-600.0, 300.0)),
        "+grating_5px": _plane("grating_5px", {"kind": "grating", "width": 1024, "height": 1024, "period": 5.0,
                                               "angle": 0.6}, (350.0, 250.0), border="repeat"),
        "+noise_fine": _plane("noise_fine", {"kind": "noise", "width": 1024, "height": 1024, "seed": 3,
                                             "scale": 1.0}, (500.0, -400.0), border="repeat"),
    }


def _is_textured(data: dict) -> bool:
    layers = [data["background"], *data.get("foreground", [])]
    return any(layer["texture"]["kind"] != "uniform" for layer in layers)


def textured_catalogue() -> dict[str, Scene]:
    """The catalogue scenes with at least one non-uniform texture, by name."""
    return {name: load_scene(name) for name in available_scenes() if _is_textured(tomllib.loads(catalogue_toml(name)))}


def simulate_counts(scene: Scene, sampling: SamplingConfig, duration: float | None) -> Run:
    """Simulate ``scene`` (its first ``duration`` s, or all of it) and count events per pixel."""
    height, width = scene.shape
    times: list[float] = []
    counts = np.zeros(height * width, np.int64)
    t_end = scene.duration if duration is None else min(duration, scene.duration)
    start = time.perf_counter()
    for chunk in simulate_chunks(scene, SensorConfig(), sampling, t_end=t_end, render_times=times):
        counts += np.bincount(chunk.y.astype(np.int64) * width + chunk.x, minlength=height * width)
    return Run(len(times), counts, time.perf_counter() - start)


def correlation(a: np.ndarray, b: np.ndarray) -> float:
    """Pearson correlation of two count maps; nan if either is constant."""
    a, b = a.astype(np.float64), b.astype(np.float64)
    if a.std() == 0 or b.std() == 0:
        return float("nan")
    return float(np.corrcoef(a, b)[0, 1])


def _optional(text: str) -> float | None:
    return None if text.lower() == "none" else float(text)


def _describe(config: SamplingConfig) -> str:
    return (f"lambda={config.max_displacement:g} px, max_log_change={config.max_log_change}, "
            f"min_rate={config.min_rate}, max_rate={config.max_rate:g} Hz")


def references(scenes: dict[str, Scene], rate: float, duration: float | None) -> dict[str, Run]:
    reference = SamplingConfig(max_displacement=1e9, min_rate=rate, max_rate=rate)
    runs = {}
    for name, scene in scenes.items():
        runs[name] = simulate_counts(scene, reference, duration)
        print(f"  reference {name}: {runs[name].renders} renders, {runs[name].events} events, "
              f"{runs[name].seconds:.1f} s", file=sys.stderr, flush=True)
    return runs


def report_scenes(scenes: dict[str, Scene], config: SamplingConfig, refs: dict[str, Run],
                  duration: float | None) -> None:
    print(f"setting: {_describe(config)}")
    print(f"{'scene':<22}{'renders':>8}{'ref':>7}{'events':>10}{'ref':>10}{'ratio':>8}{'corr':>8}"
          f"{'time s':>8}{'ref s':>7}")
    for name, scene in scenes.items():
        run, ref = simulate_counts(scene, config, duration), refs[name]
        print(f"{name:<22}{run.renders:>8}{ref.renders:>7}{run.events:>10}{ref.events:>10}"
              f"{run.events / ref.events:>8.4f}{correlation(run.counts, ref.counts):>8.4f}"
              f"{run.seconds:>8.2f}{ref.seconds:>7.1f}", flush=True)


def sweep(scenes: dict[str, Scene], refs: dict[str, Run], lambdas, log_changes, max_rate: float,
          duration: float | None) -> None:
    """One row per setting, then the correlation of every scene under every setting."""
    print(f"{'lambda':>7}{'max_log_change':>16}{'mean corr':>11}{'worst corr':>12}{'worst scene':>22}"
          f"{'mean ratio':>12}{'renders':>9}{'time s':>8}")
    table = {}
    for lam, log_change in itertools.product(lambdas, log_changes):
        config = SamplingConfig(max_displacement=lam, max_log_change=log_change, min_rate=None, max_rate=max_rate)
        runs = {name: simulate_counts(scene, config, duration) for name, scene in scenes.items()}
        corr = {name: correlation(run.counts, refs[name].counts) for name, run in runs.items()}
        ratios = [run.events / refs[name].events for name, run in runs.items()]
        worst = min(corr, key=corr.get)
        print(f"{lam:>7g}{str(log_change):>16}{np.mean(list(corr.values())):>11.4f}{corr[worst]:>12.4f}"
              f"{worst:>22}{np.mean(ratios):>12.4f}{sum(r.renders for r in runs.values()):>9}"
              f"{sum(r.seconds for r in runs.values()):>8.1f}", flush=True)
        table[f"{lam:g}/{log_change if log_change is not None else '-'}"] = corr
    print()
    print("correlation per scene (columns: lambda/max_log_change)")
    width = 2 + max(len(label) for label in table)
    print(f"{'scene':<22}" + "".join(f"{label:>{width}}" for label in table))
    for name in scenes:
        print(f"{name:<22}" + "".join(f"{corr[name]:>{width}.4f}" for corr in table.values()))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lambda", dest="max_displacement", type=float, default=DEFAULT_MAX_DISPLACEMENT,
                        help=f"max displacement between renders, px (default {DEFAULT_MAX_DISPLACEMENT})")
    parser.add_argument("--max-log-change", type=_optional, default=SamplingConfig().max_log_change,
                        help="max log-intensity change between renders, or 'none' (default: the library's)")
    parser.add_argument("--min-rate", type=_optional, default=SamplingConfig().min_rate,
                        help="render-rate floor in Hz, or 'none' for no floor (default: the library's)")
    parser.add_argument("--max-rate", type=float, default=SamplingConfig().max_rate,
                        help="render-rate cap in Hz (default: the library's)")
    parser.add_argument("--reference-rate", type=float, default=REFERENCE_RATE,
                        help=f"fixed render rate of the reference, Hz (default {REFERENCE_RATE:g})")
    parser.add_argument("--duration", type=float, default=None,
                        help=f"simulate the first DURATION s of each scene (default: all of it; "
                             f"{SWEEP_DURATION} s with --sweep)")
    parser.add_argument("--scenes", type=lambda s: s.split(","), default=None,
                        help="comma-separated scene names (default: the textured catalogue scenes and the "
                             "+scenes built here)")
    parser.add_argument("--no-extra", action="store_true", help="leave out the scenes built here")
    parser.add_argument("--sweep", action="store_true", help="sweep lambda and max_log_change (no rate floor)")
    parser.add_argument("--lambdas", type=lambda s: [float(v) for v in s.split(",")], default=SWEEP_LAMBDAS,
                        help="comma-separated lambdas of the sweep, px")
    parser.add_argument("--max-log-changes", type=lambda s: [_optional(v) for v in s.split(",")],
                        default=SWEEP_MAX_LOG_CHANGES, help="comma-separated max_log_change values of the sweep "
                                                            "('none' for the motion rule alone)")
    args = parser.parse_args()

    scenes = textured_catalogue() | ({} if args.no_extra else extra_scenes())
    if args.scenes is not None:
        unknown = sorted(set(args.scenes) - set(scenes))
        if unknown:
            parser.error(f"unknown scene(s) {', '.join(unknown)}; choose from {', '.join(scenes)}")
        scenes = {name: scenes[name] for name in args.scenes}
    duration = SWEEP_DURATION if args.sweep and args.duration is None else args.duration

    print(f"sampling fidelity: {len(scenes)} scenes ({', '.join(scenes)}), "
          f"{'full duration' if duration is None else f'first {duration:g} s'}, "
          f"reference {args.reference_rate:g} Hz, {os.environ.get('NUMBA_NUM_THREADS', 'default')} numba threads, "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    refs = references(scenes, args.reference_rate, duration)
    if args.sweep:
        sweep(scenes, refs, args.lambdas, args.max_log_changes, args.max_rate, duration)
    else:
        config = SamplingConfig(max_displacement=args.max_displacement, max_log_change=args.max_log_change,
                                min_rate=args.min_rate, max_rate=args.max_rate)
        report_scenes(scenes, config, refs, duration)


if __name__ == "__main__":
    main()
