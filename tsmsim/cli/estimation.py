"""Verbs of the estimator: ``estimate``, ``evaluate``, ``demo``."""

from __future__ import annotations

import argparse
from pathlib import Path

from tsmsim.cli._common import add_force_option, add_window_options, event_formats, window_of

__all__ = ["add_commands"]

DEMO_MARKER = ".tsmsim-demo"
"""File that marks a folder as the demo's own, so that a second demo may overwrite it."""

DEMO_T0 = 0.05
"""Reference time of the demo's flow, seconds (the middle of the default scene)."""


def add_commands(sub) -> None:
    """Register ``estimate``, ``evaluate`` and ``demo``."""
    from estimator import DEFAULT_DENSE_VARIANT, DENSE_METHODS, available_surface_variants
    from tsmsim.scene.loader import DEFAULT_SCENE

    methods = list(DENSE_METHODS)
    p = sub.add_parser("estimate", help="estimate dense flow from an event file",
                       description="Dense optical flow at t0 from the events of (t0 - tau, t0 + dt], in px per "
                                   "dt, written as .npz (and optionally a colour PNG; grey: pixels without "
                                   "events).")
    p.add_argument("events", help=f"event file ({event_formats()})")
    add_window_options(p, None)
    p.add_argument("--method", choices=methods, default=methods[0],
                   help=f"{methods[0]} (the paper's, default) or variance (the contrast-maximisation baseline)")
    p.add_argument("--variant", choices=available_surface_variants(), default=None,
                   help=f"time-surface variant of surface_matching (default {DEFAULT_DENSE_VARIANT}; paper: the "
                        "paper's masked surfaces; see docs/method.md)")
    p.add_argument("-o", "--output", required=True, help="flow file to write (.npz)")
    p.add_argument("--png", default=None, help="also write the flow as a colour image (.png; default: none)")
    add_force_option(p)
    p.set_defaults(func=_cmd_estimate)

    p = sub.add_parser("evaluate", help="compare an estimated flow with the ground truth",
                       description="Print the AEE, the outlier percentages and the angular error of FLOW "
                                   "against the ground truth of the event file GROUND_TRUTH, on the pixels "
                                   "with events in (t0 - tau, t0 + dt] and valid ground truth.")
    p.add_argument("flow", help="flow file written by tsmsim estimate (.npz)")
    p.add_argument("ground_truth", help="event file with ground truth or its scene, written by tsmsim simulate "
                                        "(.h5, .hdf5, .npz)")
    p.set_defaults(func=_cmd_evaluate)

    p = sub.add_parser("demo", help="simulate the default scene and estimate its flow with both methods",
                       description="Simulate a scene, write events + ground truth + preview PNG, estimate "
                                   "dense flow with every method and print their errors side by side. The "
                                   "output folder is the demo's own: a later demo overwrites it.")
    p.add_argument("--scene", default=DEFAULT_SCENE,
                   help=f"bundled scene name or TOML file (default {DEFAULT_SCENE})")
    p.add_argument("--output-dir", default="out/demo",
                   help="folder to write; new, empty or an earlier demo's (default out/demo)")
    add_window_options(p, DEMO_T0)
    p.add_argument("--seed", type=int, default=0, help="random seed of the simulation (default 0)")
    p.set_defaults(func=_cmd_demo)


def _check_flow_outputs(args) -> None:
    from tsmsim.io import check_output

    inputs = [args.events]
    check_output(args.output, inputs=inputs, force=args.force, suffixes=(".npz",))
    if args.png:
        if Path(args.png).resolve() == Path(args.output).resolve():
            raise ValueError(f"--png and -o name the same file {args.png}")
        check_output(args.png, inputs=inputs, force=args.force, suffixes=(".png",))


def _write_flow_png(path, flow, mask) -> Path:
    from estimator.vis import flow_image_with_legend
    from tsmsim.vis import save_png

    return save_png(path, flow_image_with_legend(flow, mask=mask))


def _cmd_estimate(args) -> int:
    from tsmsim.evaluation import estimate_file
    from tsmsim.io.flow import write_flow

    window = window_of(args)
    options = {}
    if args.variant is not None:
        if args.method != "surface_matching":
            raise ValueError(f"--variant {args.variant} applies to surface_matching only, not --method {args.method}")
        options["variant"] = args.variant
    _check_flow_outputs(args)
    result = estimate_file(args.events, window, args.method, **options)
    out = write_flow(args.output, result)
    print(f"{args.method}: flow over ({window.t0:g}, {window.t0 + window.dt:g}) s in px per dt; "
          f"{result.data_mask.mean() * 100:.1f} % of pixels with data")
    print(f"wrote {out}")
    if args.png:
        print(f"wrote {_write_flow_png(args.png, result.flow, result.data_mask)}")
    return 0


METRICS_COLUMNS = (("AEE [px]", "aee", ".4f"), ("outl>0.5 %", "outlier_pct_0_5px", ".2f"),
                   ("outl>3 %", "outlier_pct_3px", ".2f"), ("AE [deg]", "angular_error_deg", ".3f"),
                   ("pixels", "n_pixels", "d"))


def _metrics_header() -> str:
    return f"{'method':18s} " + " ".join(f"{title:>10s}" for title, _, _ in METRICS_COLUMNS)


def _metrics_row(name: str, metrics) -> str:
    return f"{name:18s} " + " ".join(f"{getattr(metrics, key):10{fmt}}" for _, key, fmt in METRICS_COLUMNS)


METRICS_NOTE = "errors in px per dt; outl>X: endpoint error above X px per dt and 5 % of the true flow"


def _cmd_evaluate(args) -> int:
    from tsmsim.evaluation import evaluate_flow_file
    from tsmsim.io.flow import read_flow

    flow = read_flow(args.flow)
    evaluation = evaluate_flow_file(flow, args.ground_truth)
    print(f"ground truth over ({flow.t0:g}, {flow.t0 + flow.dt:g}) s: {evaluation.source}")
    print("mask: pixels with events in (t0 - tau, t0 + dt] and valid ground truth; " + METRICS_NOTE)
    print(_metrics_header())
    print(_metrics_row(flow.method, evaluation.metrics))
    return 0


def _demo_folder(folder: Path) -> None:
    """Make ``folder`` the demo's own: new, empty, or already marked by an earlier demo."""
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"--output-dir {folder} is a file, expected a folder")
    if folder.is_dir() and any(folder.iterdir()) and not (folder / DEMO_MARKER).exists():
        raise ValueError(f"--output-dir {folder} holds files the demo did not write; "
                         "name a new or empty folder (the demo overwrites its own folder only)")
    folder.mkdir(parents=True, exist_ok=True)
    (folder / DEMO_MARKER).write_text("written by tsmsim demo; a later demo overwrites this folder\n")


def _simulation_defaults() -> argparse.Namespace:
    """The defaults of ``tsmsim simulate``'s options, read from its own parser."""
    from tsmsim.cli.simulation import add_simulation_options

    parser = argparse.ArgumentParser()
    add_simulation_options(parser)
    return parser.parse_args([])


def _cmd_demo(args) -> int:
    from estimator import DENSE_METHODS
    from tsmsim.cli.simulation import print_simulation_summary, simulate_scene
    from tsmsim.evaluation import estimate_file, evaluate_flow_file
    from tsmsim.io.flow import write_flow
    from tsmsim.scene import load_scene
    from tsmsim.vis import write_preview

    window = window_of(args)
    scene = load_scene(args.scene)  # checked before anything is written
    if not (0 < window.t0 and window.end <= scene.duration):
        raise ValueError(f"--t0 {window.t0:g} with --dt {window.dt:g} must satisfy 0 < t0 and t0 + dt <= "
                         f"{scene.duration:g} s, the duration of scene {scene.name!r}")
    out = Path(args.output_dir)
    _demo_folder(out)
    name = scene.name
    events_path = out / f"{name}.h5"
    sim_args = _simulation_defaults()
    sim_args.seed = args.seed
    print_simulation_summary(simulate_scene(args.scene, events_path, sim_args, force=True))
    print(f"wrote {write_preview(events_path, out / f'{name}_preview.png', t0=window.t0, dt=window.dt)}")
    print()
    print(f"flow at t0={window.t0:g} s, tau={window.tau * 1e3:g} ms, dt={window.dt * 1e3:g} ms:")
    print(_metrics_header())
    for method in DENSE_METHODS:
        result = estimate_file(events_path, window, method)
        write_flow(out / f"{name}_{method}.npz", result)
        _write_flow_png(out / f"{name}_{method}.png", result.flow, result.data_mask)
        print(_metrics_row(method, evaluate_flow_file(result, events_path).metrics))
    print(METRICS_NOTE)
    print(f"flows and pictures in {out}/")
    return 0
