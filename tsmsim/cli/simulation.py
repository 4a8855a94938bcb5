"""Verbs of the simulator: ``scenes``, ``simulate``, ``preview``, ``info``."""

from __future__ import annotations

import argparse
import sys
import json
import tomllib
from pathlib import Path

from tsmsim.cli._common import (
    add_force_option, event_formats, finite, non_negative, positive, progress_bar,
)
from tsmsim.sensor import (
    DEFAULT_CONTRAST_THRESHOLD, DEFAULT_LOG_EPS, SamplingConfig, SensorConfig,
)
from tsmsim.simulate import GT_DT, GT_PERIOD

__all__ = ["add_commands", "add_simulation_options", "sensor_and_sampling"]

SENSOR_PRESETS = ("ideal", "realistic")
"""``--sensor``: no imperfections, or :meth:`SensorConfig.realistic`."""

PREVIEW_FRAME = 0.005
"""Default length in seconds of the event frame a preview draws."""


def add_commands(sub) -> None:
    """Register ``scenes``, ``simulate``, ``preview`` and ``info``."""
    p = sub.add_parser("scenes", help="list the bundled scenes", description="List the bundled scene catalogue.")
    p.set_defaults(func=_cmd_scenes)

    p = sub.add_parser(
        "simulate", help="simulate a scene into an event file",
        description="Simulate a scene (a TOML file, or a bundled name: see `tsmsim scenes`) into events and "
                    "ground truth, streamed to OUTPUT. Formats by suffix: .h5/.hdf5 and .npz hold events, "
                    "ground truth, the scene and metadata; .txt holds events only.")
    p.add_argument("scene", help="scene TOML file (a path), or a bundled scene name such as rectangle")
    p.add_argument("-o", "--output", required=True, help=f"output event file ({event_formats(writable=True)})")
    add_force_option(p)
    add_simulation_options(p)
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser(
        "preview", help="write a preview PNG of an event file",
        description="One PNG: the event frame of (t0, t0 + dt], the ground-truth flow colours at the "
                    "ground-truth time nearest t0 (grey: no ground truth), and the scene rendered at five "
                    "times when the file stores it.")
    p.add_argument("file", help=f"event file ({event_formats()})")
    p.add_argument("-o", "--output", required=True, help="PNG to write")
    p.add_argument("--t0", type=finite, default=None,
                   help="start of the event frame in s (default: the middle of the recording)")
    p.add_argument("--dt", type=positive(), default=PREVIEW_FRAME,
                   help=f"length of the event frame in s (default {PREVIEW_FRAME})")
    add_force_option(p)
    p.set_defaults(func=_cmd_preview)

    p = sub.add_parser("info", help="describe an event file",
                       description="Print what an event file holds: sensor, events, ground truth, scene, "
                                   "metadata. Ground truth is read one map at a time.")
    p.add_argument("file", help=f"event file ({event_formats()})")
    p.set_defaults(func=_cmd_info)


def add_simulation_options(p: argparse.ArgumentParser) -> None:
    """The options of ``simulate`` (``demo`` reads their defaults)."""
    sampling = SamplingConfig()
    g = p.add_argument_group("time")
    g.add_argument("--t-start", type=finite, default=0.0, help="start time in s (default 0)")
    g.add_argument("--duration", type=positive(), default=None, help="seconds to simulate (default: the scene's)")
    g = p.add_argument_group("pixel model")
    g.add_argument("--threshold", type=positive(), default=DEFAULT_CONTRAST_THRESHOLD,
                   help=f"contrast threshold C+ = C- in log units (default {DEFAULT_CONTRAST_THRESHOLD})")
    g.add_argument("--threshold-pos", type=positive(), default=None,
                   help="C+ in log units (default: --threshold)")
    g.add_argument("--threshold-neg", type=positive(), default=None,
                   help="C- in log units (default: --threshold)")
    realistic = SensorConfig.realistic()
    g.add_argument("--sensor", choices=SENSOR_PRESETS, default="ideal",
                   help="preset of the four imperfections below (default ideal: none of them; realistic: "
                        f"mismatch {realistic.threshold_mismatch}, refractory {realistic.refractory_period} s, "
                        f"leak {realistic.leak_rate} Hz, shot noise {realistic.shot_noise_rate} Hz, "
                        "SensorConfig.realistic()); a flag given explicitly wins over the preset")
    g.add_argument("--mismatch", type=non_negative, default=None,
                   help="standard deviation of the per-pixel thresholds, log units (default: the preset's, 0 "
                        "for ideal)")
    g.add_argument("--refractory", type=non_negative, default=None,
                   help="refractory period in s (default: the preset's, 0 for ideal)")
    g.add_argument("--log-eps", type=positive(), default=DEFAULT_LOG_EPS,
                   help=f"epsilon in log(I + eps), intensity units 0..1 (default {DEFAULT_LOG_EPS})")
    g.add_argument("--leak-rate", type=non_negative, default=None,
                   help="leak events per pixel per s, Hz (default: the preset's, 0 for ideal)")
    g.add_argument("--shot-noise-rate", type=non_negative, default=None,
                   help="shot-noise events per pixel per s, Hz (default: the preset's, 0 for ideal)")
    g.add_argument("--seed", type=int, default=0,
                   help="random seed of threshold mismatch and noise (default 0); same seed, same bytes")
    g = p.add_argument_group("sampling")
    g.add_argument("--lambda", dest="max_displacement", type=positive(), default=sampling.max_displacement,
                   help=f"largest displacement of any pixel between render times, px "
                        f"(default {sampling.max_displacement:g})")
    g.add_argument("--max-log-change", type=positive(), default=sampling.max_log_change,
                   help="brightness rule: largest log-intensity change between render times, log units "
                        f"(default {'off' if sampling.max_log_change is None else f'{sampling.max_log_change:g}'})")
    g.add_argument("--min-rate", type=positive(), default=sampling.min_rate,
                   help="fewest render times per second, Hz (default: none, the motion and brightness rules "
                        "set the rate)")
    g.add_argument("--supersampling", type=positive(int), default=1,
                   help="render samples per pixel along each axis (default 1)")
    g = p.add_argument_group("ground truth")
    g.add_argument("--gt-period", type=positive(), default=GT_PERIOD,
                   help=f"seconds between ground-truth samples (default {GT_PERIOD}: "
                        f"{1 / GT_PERIOD:g} per simulated second). Each sample, a velocity and a displacement "
                        "map, costs about 30 ms at 346 x 260 and up to 0.7 s at 640 x 480 on 2 cores, often "
                        "more than the events: raise the period for long or large runs")
    g.add_argument("--gt-dt", type=positive(), default=GT_DT,
                   help=f"interval of each displacement map in s (default {GT_DT})")


def sensor_and_sampling(args: argparse.Namespace):
    """The :class:`SensorConfig` and :class:`SamplingConfig` of the parsed options."""
    preset = SensorConfig.realistic() if args.sensor == "realistic" else SensorConfig()

    def chosen(value, name):
        return getattr(preset, name) if value is None else value

    sensor = SensorConfig(
        contrast_threshold_pos=args.threshold_pos or args.threshold,
        contrast_threshold_neg=args.threshold_neg or args.threshold,
        threshold_mismatch=chosen(args.mismatch, "threshold_mismatch"),
        refractory_period=chosen(args.refractory, "refractory_period"), log_eps=args.log_eps,
        leak_rate=chosen(args.leak_rate, "leak_rate"), shot_noise_rate=chosen(args.shot_noise_rate, "shot_noise_rate"),
    )
    sampling = SamplingConfig(max_displacement=args.max_displacement, max_log_change=args.max_log_change,
                              min_rate=args.min_rate)
    return sensor, sampling


def _cmd_scenes(args) -> int:
    from tsmsim.scene import available_scenes, load_scene

    for name in available_scenes():
        scene = load_scene(name)
        print(f"{name:22s} {scene.camera.width}x{scene.camera.height}  {scene.duration:g} s  {scene.description}")
    return 0


def simulate_scene(scene_name: str, output: Path, args: argparse.Namespace, *, force: bool):
    """Load, check the output, simulate with a progress bar; return the summary."""
    from tsmsim.io import check_output
    from tsmsim.scene import load_scene
    from tsmsim.simulate import simulate_to_file

    scene = load_scene(scene_name)
    scene_file = Path(scene_name)
    check_output(output, inputs=[scene_file] if scene_file.is_file() else [], force=force)
    sensor, sampling = sensor_and_sampling(args)
    t_start = args.t_start
    t_end = t_start + (args.duration if args.duration is not None else scene.duration - t_start)
    import warnings

    from tsmsim.io import LossyFormatWarning

    with warnings.catch_warnings(record=True) as caught, progress_bar(t_start, t_end, "simulating") as update:
        warnings.simplefilter("always", LossyFormatWarning)
        summary = simulate_to_file(scene, output, sensor=sensor, sampling=sampling, seed=args.seed,
                                   supersampling=args.supersampling, t_start=t_start, t_end=t_end,
                                   gt_period=args.gt_period, gt_dt=args.gt_dt, progress=update)
    for warning in caught:  # what the file's format could not hold: one line, never silent
        if issubclass(warning.category, LossyFormatWarning):
            print(f"tsmsim simulate: note: {warning.message}", file=sys.stderr)
        else:
            warnings.showwarning(warning.message, warning.category, warning.filename, warning.lineno)
    return summary


def print_simulation_summary(s) -> None:
    rate = s.n_events / s.seconds if s.seconds > 0 else float("nan")
    print(f"scene {s.scene}: {s.n_events:,} events over {s.t_end - s.t_start:.3f} s "
          f"from {s.n_renders} renders in {s.seconds:.2f} s ({rate / 1e6:.2f} M events/s)")
    if s.n_velocity_maps or s.n_displacement_maps:
        print(f"ground truth: {s.n_velocity_maps} velocity maps, {s.n_displacement_maps} displacement maps")
    else:
        from tsmsim.io import event_format

        print(f"ground truth: none ({event_format(s.path).title} files hold events only; "
              "write .h5 or .npz for ground truth)")
    stages = ", ".join(f"{name.replace('_', ' ')} {seconds:.2f} s" for name, seconds in s.stage_seconds.items())
    print(f"real-time factor {s.real_time_factor:.3g} ({s.t_end - s.t_start:.3f} simulated s in "
          f"{s.total_seconds:.2f} wall s: {stages})")
    print(f"wrote {s.path}")


def _cmd_simulate(args) -> int:
    print_simulation_summary(simulate_scene(args.scene, Path(args.output), args, force=args.force))
    return 0


def _cmd_preview(args) -> int:
    from tsmsim.io import check_output
    from tsmsim.vis import write_preview

    check_output(args.output, inputs=[args.file], force=args.force, suffixes=(".png",))
    print(f"wrote {write_preview(args.file, args.output, t0=args.t0, dt=args.dt)}")
    return 0


def _stored_scene_name(text: str) -> str | None:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        try:
            data = json.loads(text)
        except json.JSONDecodeError:
            return None
    name = data.get("name") if isinstance(data, dict) else None
    return name if isinstance(name, str) else None


def _cmd_info(args) -> int:
    from tsmsim.io import describe_events, open_ground_truth, read_metadata, read_scene_toml
    from tsmsim.io.flow_sequence import is_flow_sequence, read_flow_sequence

    path = Path(args.file)
    if is_flow_sequence(path):
        flows = read_flow_sequence(path)
        print(f"file      {path}")
        print(f"flows     {flows.t0.size} windows of {flows.shape[1]} x {flows.shape[0]} px, method {flows.method}")
        if flows.t0.size:
            print(f"time      t0 = {flows.t0[0]:.6f} .. {flows.t0[-1]:.6f} s, tau {flows.tau * 1e3:g} ms, "
                  f"dt {flows.dt * 1e3:g} ms (flow in px per dt)")
        return 0
    events = describe_events(path)
    print(f"file      {path}")
    print(f"sensor    {events.width} x {events.height}")
    print(f"events    {events.n_events:,}", end="")
    if events.n_events:
        span = events.t_last - events.t_first
        print(f"  ({events.n_on:,} ON, {events.n_events - events.n_on:,} OFF)")
        print(f"time      {events.t_first:.6f} .. {events.t_last:.6f} s  ({span * 1e3:.3f} ms, "
              f"{events.n_events / span / 1e6 if span > 0 else float('nan'):.3f} M events/s)")
    else:
        print()
    gt = open_ground_truth(path)
    if gt is not None:
        with gt:
            summary = gt.summary()
        print(f"flow      {summary.n_velocity} velocity maps (px/s), {summary.n_displacement} displacement maps (px)")
        if summary.n_velocity:
            print(f"          speed {summary.speed_min:.1f} .. {summary.speed_max:.1f} px/s, "
                  f"{100 * summary.valid_fraction:.1f} % of pixels valid")
    scene = read_scene_toml(path)
    if scene is not None:
        name = _stored_scene_name(scene)
        print(f"scene     stored ({len(scene):,} characters), " + (f"name {name!r}" if name else "no name"))
    meta = read_metadata(path)
    if meta:
        print(f"metadata  {', '.join(f'{k}={v}' for k, v in meta.items() if not isinstance(v, (dict, list)))}")
    return 0
