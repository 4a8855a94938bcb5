"""The ``tsmsim`` command line: thin, it parses, calls the library and prints.

Verbs: ``scenes``, ``simulate``, ``preview``, ``info``, ``estimate``,
``evaluate``, ``demo``. Every verb has ``--help``.
"""

from __future__ import annotations

import argparse
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

__all__ = ["main"]

GT_BATCH = 16
"""Ground-truth samples computed and written at a time by ``simulate`` (bounds memory)."""


class _Progress:
    """A one-line progress bar on stderr (only redrawn on a terminal)."""

    def __init__(self, t_start: float, t_end: float, label: str, stream=sys.stderr):
        self.t_start, self.t_end, self.label, self.stream = t_start, t_end, label, stream
        self.tty = stream.isatty()
        self._last = 0.0

    def __call__(self, t: float) -> None:
        now = time.perf_counter()
        if not self.tty or now - self._last < 0.1:
            return
        self._last = now
        frac = min(1.0, (t - self.t_start) / (self.t_end - self.t_start))
        bar = "#" * int(30 * frac)
        self.stream.write(f"\r{self.label} [{bar:<30}] {100 * frac:5.1f}%  t={t:.4f} s")
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\r" + " " * 70 + "\r")
            self.stream.flush()


def _positive(kind=float):
    def parse(text: str):
        value = kind(text)
        if not value > 0:
            raise argparse.ArgumentTypeError(f"expected a value > 0, got {text}")
        return value
    return parse


def _non_negative(text: str) -> float:
    value = float(text)
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"expected a value >= 0, got {text}")
    return value


# ----------------------------------------------------------------------------- scenes
def _cmd_scenes(args) -> int:
    from tsmsim.scene import available_scenes, load_scene

    for name in available_scenes():
        scene = load_scene(name)
        print(f"{name:22s} {scene.camera.width}x{scene.camera.height}  {scene.duration:g} s  {scene.description}")
    return 0


# --------------------------------------------------------------------------- simulate
def _add_simulation_options(p: argparse.ArgumentParser) -> None:
    from tsmsim.sensor import DEFAULT_CONTRAST_THRESHOLD, DEFAULT_LOG_EPS, DEFAULT_MAX_DISPLACEMENT
    from tsmsim.simulate import GT_DT, GT_PERIOD

    g = p.add_argument_group("time")
    g.add_argument("--t-start", type=float, default=0.0, help="start time in s (default 0)")
    g.add_argument("--duration", type=_positive(), default=None, help="seconds to simulate (default: the scene's)")
    g = p.add_argument_group("pixel model")
    g.add_argument("--threshold", type=_positive(), default=DEFAULT_CONTRAST_THRESHOLD,
                   help=f"contrast threshold C+ = C- in log units (default {DEFAULT_CONTRAST_THRESHOLD})")
    g.add_argument("--threshold-pos", type=_positive(), default=None, help="C+ (overrides --threshold)")
    g.add_argument("--threshold-neg", type=_positive(), default=None, help="C- (overrides --threshold)")
    g.add_argument("--mismatch", type=_non_negative, default=0.0, help="std-dev of per-pixel thresholds (log units)")
    g.add_argument("--refractory", type=_non_negative, default=0.0, help="refractory period in s")
    g.add_argument("--log-eps", type=_positive(), default=DEFAULT_LOG_EPS, help="epsilon in log(I + eps)")
    g.add_argument("--leak-rate", type=_non_negative, default=0.0, help="leak events per pixel per s")
    g.add_argument("--shot-noise-rate", type=_non_negative, default=0.0, help="shot noise events per pixel per s")
    g.add_argument("--seed", type=int, default=0, help="random seed (mismatch, noise); same seed, same events")
    g = p.add_argument_group("sampling")
    g.add_argument("--lambda", dest="max_displacement", type=_positive(), default=DEFAULT_MAX_DISPLACEMENT,
                   help=f"max px any pixel moves between render times (default {DEFAULT_MAX_DISPLACEMENT})")
    g.add_argument("--max-log-change", type=_positive(), default=None,
                   help="optional brightness rule: max log change between render times")
    g.add_argument("--min-rate", type=_positive(), default=1000.0, help="minimum render rate in Hz (default 1000)")
    g.add_argument("--supersampling", type=_positive(int), default=1, help="render samples per pixel per axis")
    g = p.add_argument_group("ground truth")
    g.add_argument("--gt-period", type=_positive(), default=GT_PERIOD,
                   help=f"seconds between ground-truth samples (default {GT_PERIOD})")
    g.add_argument("--gt-dt", type=_positive(), default=GT_DT,
                   help=f"interval of each displacement map in s (default {GT_DT})")


def _configs(args):
    from tsmsim.sensor import SamplingConfig, SensorConfig

    sensor = SensorConfig(
        contrast_threshold_pos=args.threshold_pos or args.threshold,
        contrast_threshold_neg=args.threshold_neg or args.threshold,
        threshold_mismatch=args.mismatch, refractory_period=args.refractory, log_eps=args.log_eps,
        leak_rate=args.leak_rate, shot_noise_rate=args.shot_noise_rate,
    )
    sampling = SamplingConfig(max_displacement=args.max_displacement, max_log_change=args.max_log_change,
                              min_rate=args.min_rate)
    return sensor, sampling


def run_simulation(scene_name: str, output: Path, args, quiet: bool = False) -> dict:
    """Simulate ``scene_name`` into ``output`` (streamed), return a summary dict."""
    from tsmsim.groundtruth import compute_ground_truth
    from tsmsim.io import FORMATS, EventFileWriter
    from tsmsim.render.planar import PlanarRenderer
    from tsmsim.scene import load_scene
    from tsmsim.simulate import default_ground_truth_times, simulate_chunks

    scene = load_scene(scene_name)
    sensor, sampling = _configs(args)
    t0 = args.t_start
    t1 = t0 + (args.duration if args.duration is not None else scene.duration - t0)
    metadata = {
        "scene": scene.name, "seed": args.seed, "t_start": t0, "t_end": t1,
        "supersampling": args.supersampling,
        "sensor": {k: getattr(sensor, k) for k in sensor.__dataclass_fields__},
        "sampling": {k: getattr(sampling, k) for k in sampling.__dataclass_fields__},
    }
    # Text files hold events only: the scene, metadata and ground truth need .h5 or .npz.
    file_format = FORMATS.get(Path(output).suffix.lower())  # unknown: the writer says so
    events_only = bool(file_format and file_format.EVENTS_ONLY)
    progress = _Progress(t0, t1, "simulating") if not quiet else None
    render_times: list[float] = []
    started = time.perf_counter()
    with EventFileWriter(output, width=scene.camera.width, height=scene.camera.height,
                         scene_toml=None if events_only else scene.source,
                         metadata=None if events_only else metadata) as writer:
        for chunk in simulate_chunks(scene, sensor, sampling, args.seed, args.supersampling, t0, t1,
                                     progress=progress, render_times=render_times):
            writer.append(chunk)
        if progress:
            progress.close()
        elapsed = time.perf_counter() - started
        times, intervals = default_ground_truth_times(t0, t1, args.gt_period, args.gt_dt)
        if events_only:
            times, intervals = times[:0], intervals[:0]
        renderer = PlanarRenderer(scene, args.supersampling)
        for start in range(0, max(len(times), len(intervals)), GT_BATCH):  # bounded memory
            batch = slice(start, start + GT_BATCH)
            writer.write_ground_truth(compute_ground_truth(renderer, times[batch], intervals[batch]))
        n_events = writer.n_events
    return {"scene": scene.name, "output": str(output), "events": n_events, "frames": len(render_times),
            "seconds": elapsed, "t_start": t0, "t_end": t1, "gt_times": len(times), "gt_intervals": len(intervals)}


def _print_simulation_summary(s: dict) -> None:
    rate = s["events"] / s["seconds"] if s["seconds"] > 0 else float("nan")
    print(f"scene {s['scene']}: {s['events']:,} events over {s['t_end'] - s['t_start']:.3f} s "
          f"from {s['frames']} renders in {s['seconds']:.2f} s ({rate / 1e6:.2f} M events/s)")
    if s["gt_times"] or s["gt_intervals"]:
        print(f"ground truth: {s['gt_times']} velocity maps, {s['gt_intervals']} displacement maps")
    else:
        print("ground truth: none (text files hold events only; write .h5 or .npz for ground truth)")
    print(f"wrote {s['output']}")


def _cmd_simulate(args) -> int:
    summary = run_simulation(args.scene, Path(args.output), args)
    _print_simulation_summary(summary)
    return 0


# ---------------------------------------------------------------------------- preview
def _scene_of_file(path: Path):
    from tsmsim.io import read_scene_toml
    from tsmsim.scene import scene_from_dict

    text = read_scene_toml(path)
    if text is None:
        return None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        import json

        data = json.loads(text)
    return scene_from_dict(data, source=f"{path}:scene", text=text)


def write_preview(events_path: Path, output: Path, t: float | None = None, window: float = 0.005) -> Path:
    """Write the preview PNG of an event file: events, ground-truth flow colours, intensities."""
    from tsmsim.io import read_events, read_ground_truth
    from tsmsim.vis import intensity_strip, preview_image, save_png

    events = read_events(events_path)
    gt = read_ground_truth(events_path)
    if len(events) == 0 and t is None:
        t = 0.0
    t_start = float(events.t[0] + (events.t[-1] - events.t[0]) / 2) if t is None else t
    velocity = mask = None
    if gt is not None and gt.times.size:
        k = int(np.argmin(np.abs(gt.times - t_start)))
        velocity, mask = gt.velocity[k], gt.velocity_mask[k]
    scene = _scene_of_file(events_path)
    strip = None
    if scene is not None:
        strip = intensity_strip(scene, np.linspace(0.0, scene.duration, 5))
    image = preview_image(events, t_start, t_start + window, velocity, mask, strip)
    return save_png(output, image)


def _cmd_preview(args) -> int:
    out = write_preview(Path(args.file), Path(args.output), args.t, args.window)
    print(f"wrote {out}")
    return 0


# ------------------------------------------------------------------------------- info
def _cmd_info(args) -> int:
    from tsmsim.io import read_events, read_ground_truth, read_metadata, read_scene_toml

    path = Path(args.file)
    events = read_events(path)
    print(f"file      {path}")
    print(f"sensor    {events.width} x {events.height}")
    print(f"events    {len(events):,}", end="")
    if len(events):
        on = int((events.p > 0).sum())
        span = events.t[-1] - events.t[0]
        print(f"  ({on:,} ON, {len(events) - on:,} OFF)")
        print(f"time      {events.t[0]:.6f} .. {events.t[-1]:.6f} s  ({span * 1e3:.3f} ms, "
              f"{len(events) / span / 1e6 if span > 0 else float('nan'):.3f} M events/s)")
    else:
        print()
    gt = read_ground_truth(path)
    if gt is not None:
        print(f"flow      {gt.times.size} velocity maps (px/s), {gt.intervals.shape[0]} displacement maps (px)")
        if gt.times.size:
            speed = np.hypot(*np.moveaxis(gt.velocity[gt.velocity_mask], -1, 0))
            print(f"          speed {speed.min():.1f} .. {speed.max():.1f} px/s, "
                  f"{100 * gt.velocity_mask.mean():.1f} % of pixels valid")
    scene = read_scene_toml(path)
    if scene is not None:
        first = next((line for line in scene.splitlines() if line.startswith("name")), "")
        print(f"scene     stored ({len(scene)} characters) {first}")
    meta = read_metadata(path)
    if meta:
        print(f"metadata  {', '.join(f'{k}={v}' for k, v in meta.items() if not isinstance(v, dict))}")
    return 0


# ------------------------------------------------------------------------------ parser
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tsmsim", description="Event-camera simulator with exact ground-truth flow, and flow estimation.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("scenes", help="list the bundled scenes", description="List the bundled scenes.")
    p.set_defaults(func=_cmd_scenes)

    p = sub.add_parser("simulate", help="simulate a scene into an event file",
                       description="Simulate a scene (a TOML file or a bundled name) into events and ground "
                                   "truth, streamed to OUT (.h5, .npz or .txt by suffix).")
    p.add_argument("scene", help="scene TOML file, or a bundled scene name (see `tsmsim scenes`)")
    p.add_argument("-o", "--output", required=True, help="output file (.h5, .npz, .txt)")
    _add_simulation_options(p)
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("preview", help="write a preview PNG of an event file",
                       description="Event frame, ground-truth flow colours and an intensity strip as one PNG.")
    p.add_argument("file", help="event file (.h5 or .npz written by tsmsim simulate)")
    p.add_argument("-o", "--output", required=True, help="PNG to write")
    p.add_argument("--t", type=float, default=None, help="start of the event window in s (default: middle)")
    p.add_argument("--window", type=_positive(), default=0.005, help="event window in s (default 0.005)")
    p.set_defaults(func=_cmd_preview)

    p = sub.add_parser("info", help="describe an event file", description="Print what an event file holds.")
    p.add_argument("file", help="event file (.h5, .npz, .txt)")
    p.set_defaults(func=_cmd_info)

    _add_estimation_commands(sub)
    return parser


def _add_estimation_commands(sub) -> None:
    """Estimation verbs live in :mod:`tsmsim.cli_estimate` (they need the estimator)."""
    from tsmsim import cli_estimate

    cli_estimate.add_commands(sub)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as err:
        print(f"tsmsim {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
