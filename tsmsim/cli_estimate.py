"""Estimation verbs of the ``tsmsim`` command line: ``estimate``, ``evaluate``, ``demo``.

They sit on top of :mod:`estimator` (which knows nothing of tsmsim) and the
simulator; the library does the work, these functions parse and print.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from estimator.defaults import DEFAULT_DT, DEFAULT_TAU

__all__ = ["FlowFile", "add_commands", "estimate_file", "evaluate_flow_file", "read_flow", "write_flow"]

FLOW_FORMAT = "tsmsim-flow"


@dataclass(frozen=True)
class FlowFile:
    """An estimated flow: ``flow`` (H, W, 2) in px per ``dt`` over ``(t0, t0 + dt)``."""

    flow: np.ndarray
    data_mask: np.ndarray
    t0: float
    tau: float
    dt: float
    method: str
    info: dict

    @property
    def velocity(self) -> np.ndarray:
        """The flow in px/s."""
        from estimator.units import to_velocity

        return to_velocity(self.flow, self.dt)


def write_flow(path: str | Path, result: FlowFile) -> Path:
    """Write a :class:`FlowFile` as ``.npz`` (atomically)."""
    from tsmsim.io._atomic import AtomicTarget

    target = AtomicTarget(path)
    try:
        with open(target.temp, "wb") as handle:
            np.savez_compressed(
                handle, format=FLOW_FORMAT, flow=result.flow.astype(np.float32), velocity=result.velocity.astype(np.float32),
                data_mask=result.data_mask, t0=result.t0, tau=result.tau, dt=result.dt, method=result.method,
                info_json=json.dumps(result.info, default=str),
            )
        return target.commit()
    except BaseException:
        target.discard()
        raise


def read_flow(path: str | Path) -> FlowFile:
    """Read a flow written by :func:`write_flow` (``tsmsim estimate``)."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            if "format" not in data or str(data["format"]) != FLOW_FORMAT:
                raise ValueError(f"{path}: not a tsmsim flow file (expected the key 'format' = {FLOW_FORMAT!r})")
            return FlowFile(data["flow"].astype(np.float64), data["data_mask"], float(data["t0"]),
                            float(data["tau"]), float(data["dt"]), str(data["method"]),
                            json.loads(str(data["info_json"])))
    except (OSError, KeyError) as err:
        raise ValueError(f"{path}: cannot read a flow file: {err}") from None


def estimate_file(events_path: str | Path, t0: float, tau: float, dt: float, method: str) -> FlowFile:
    """Dense flow of the events in ``events_path`` around ``t0`` with ``method``."""
    from estimator.solvers import dense_flow
    from tsmsim.io import read_events

    events = read_events(events_path)
    # Only the window (t0 - tau, t0 + dt] matters; slicing first keeps the solver's input
    # small (between() is half-open, so its end is nudged past t0 + dt).
    window = events.between(t0 - tau, t0 + dt)
    result = dense_flow(method, window, events.shape, t0, tau, dt)
    return FlowFile(result.flow, result.data_mask, t0, tau, dt, method, result.info)


def ground_truth_displacement(gt, t0: float, dt: float) -> tuple[np.ndarray, np.ndarray, str]:
    """The true flow over ``(t0, t0 + dt)`` in px: a stored displacement map if one
    matches the interval, else the velocity at ``t0`` times ``dt``."""
    if gt.intervals.size:
        match = np.flatnonzero(np.all(np.abs(gt.intervals - [t0, t0 + dt]) < 1e-9, axis=1))
        if match.size:
            k = int(match[0])
            return gt.displacement[k].astype(np.float64), gt.displacement_mask[k], "displacement map"
    if gt.times.size:
        k = int(np.argmin(np.abs(gt.times - t0)))
        if abs(gt.times[k] - t0) < 1e-9:
            return gt.velocity[k].astype(np.float64) * dt, gt.velocity_mask[k], "velocity x dt"
    raise ValueError(
        f"the ground truth has no displacement map for ({t0}, {t0 + dt}) and no velocity at t0={t0}; "
        f"simulate with --gt-period/--gt-dt so that t0 is a ground-truth time"
    )


def flow_truth(events_path: str | Path, t0: float, tau: float, dt: float) -> tuple[np.ndarray, np.ndarray, str]:
    """The true flow over ``(t0, t0 + dt)`` in px for the events of ``events_path``.

    With the scene stored in the file: :func:`tsmsim.groundtruth.event_flow_truth`
    (the motion of what fired each pixel's events in the window). Without it:
    the stored displacement map or velocity (see :func:`ground_truth_displacement`).
    """
    from tsmsim.cli import _scene_of_file
    from tsmsim.groundtruth import event_flow_truth
    from tsmsim.io import read_events, read_ground_truth
    from tsmsim.render.planar import PlanarRenderer

    scene = _scene_of_file(Path(events_path))
    if scene is not None:
        latest = read_events(events_path).latest_times(t0 - tau, t0 + dt)
        truth, valid = event_flow_truth(PlanarRenderer(scene), t0, tau, dt, latest)
        return truth.astype(np.float64), valid, "motion of the layers that fired the events (from the stored scene)"
    gt = read_ground_truth(events_path)
    if gt is None:
        raise ValueError(f"{events_path}: holds neither a scene nor ground truth")
    return ground_truth_displacement(gt, t0, dt)


def evaluate_flow_file(flow: FlowFile, events_path: str | Path):
    """Metrics of ``flow`` against the ground truth of the events in ``events_path``.

    The mask is the default of the issue: pixels with at least one event in
    the window ``(t0 - tau, t0 + dt]`` and valid ground truth.
    """
    from estimator.metrics import evaluate_flow, event_mask
    from tsmsim.io import read_events

    truth, valid, source = flow_truth(events_path, flow.t0, flow.tau, flow.dt)
    events = read_events(events_path)
    mask = valid & event_mask(events, events.shape, flow.t0 - flow.tau, flow.t0 + flow.dt)
    return evaluate_flow(flow.flow, truth, mask), source


def _metrics_row(name: str, m) -> str:
    return f"{name:18s} {m.aee:9.4f} {m.outlier_pct:9.2f} {m.angular_error_deg:9.3f} {m.n_pixels:9d}"


METRICS_HEADER = f"{'method':18s} {'AEE [px]':>9s} {'outl. %':>9s} {'AE [deg]':>9s} {'pixels':>9s}"


def _flow_png(path: Path, flow: np.ndarray) -> Path:
    """The flow's colours with the colour wheel beside them (its rim = the largest magnitude)."""
    from estimator.vis import color_wheel_legend, flow_to_color
    from tsmsim.vis import save_png

    colours = flow_to_color(flow)
    h = colours.shape[0]
    legend = np.full((h, h // 3, 3), 255, np.uint8)
    wheel = color_wheel_legend(max(1, h // 3 - 8))
    legend[4:4 + wheel.shape[0], 4:4 + wheel.shape[1]] = wheel
    return save_png(path, np.hstack([colours, legend]))


def _cmd_estimate(args) -> int:
    result = estimate_file(args.events, args.t0, args.tau, args.dt, args.method)
    out = write_flow(args.output, result)
    print(f"{args.method}: flow over ({args.t0:g}, {args.t0 + args.dt:g}) s in px per dt; "
          f"{result.data_mask.mean() * 100:.1f} % of pixels with data")
    print(f"wrote {out}")
    if args.png:
        print(f"wrote {_flow_png(Path(args.png), result.flow)}")
    return 0


def _cmd_evaluate(args) -> int:
    flow = read_flow(args.flow)
    metrics, source = evaluate_flow_file(flow, args.ground_truth)
    print(f"ground truth over ({flow.t0:g}, {flow.t0 + flow.dt:g}) s: {source}")
    print("mask: pixels with events in (t0 - tau, t0 + dt] and valid ground truth")
    print(METRICS_HEADER)
    print(_metrics_row(flow.method, metrics))
    return 0


def _cmd_demo(args) -> int:
    from estimator.solvers import DENSE_METHODS
    from tsmsim.cli import _print_simulation_summary, run_simulation, write_preview

    out = Path(args.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    name = Path(args.scene).stem
    events_path = out / f"{name}.h5"
    sim_args = _simulation_defaults()
    sim_args.seed = args.seed
    summary = run_simulation(args.scene, events_path, sim_args)
    _print_simulation_summary(summary)
    print(f"wrote {write_preview(events_path, out / f'{name}_preview.png', args.t0, args.dt)}")
    print()
    print(f"flow at t0={args.t0:g} s, tau={args.tau * 1e3:g} ms, dt={args.dt * 1e3:g} ms (px per dt):")
    print(METRICS_HEADER)
    for method in DENSE_METHODS:
        result = estimate_file(events_path, args.t0, args.tau, args.dt, method)
        write_flow(out / f"{name}_{method}.npz", result)
        _flow_png(out / f"{name}_{method}.png", result.flow)
        metrics, _ = evaluate_flow_file(result, events_path)
        print(_metrics_row(method, metrics))
    print(f"flows and pictures in {out}/")
    return 0


def _simulation_defaults() -> argparse.Namespace:
    """Defaults of ``tsmsim simulate``'s options, read from its own parser."""
    from tsmsim.cli import _add_simulation_options

    parser = argparse.ArgumentParser()
    _add_simulation_options(parser)
    return parser.parse_args([])


def _window_options(p: argparse.ArgumentParser, t0_default: float | None) -> None:
    from tsmsim.cli import _positive

    if t0_default is None:
        p.add_argument("--t0", type=float, required=True, help="reference time in s")
    else:
        p.add_argument("--t0", type=float, default=t0_default, help=f"reference time in s (default {t0_default})")
    p.add_argument("--tau", type=_positive(), default=DEFAULT_TAU,
                   help=f"time-surface window in s (default {DEFAULT_TAU})")
    p.add_argument("--dt", type=_positive(), default=DEFAULT_DT,
                   help=f"shift of the second surface in s (default {DEFAULT_DT})")


def add_commands(sub) -> None:
    """Register ``estimate``, ``evaluate`` and ``demo`` on the CLI's subparsers."""
    from estimator.solvers import DENSE_METHODS
    from tsmsim.scene.loader import DEFAULT_SCENE

    p = sub.add_parser("estimate", help="estimate dense flow from an event file",
                       description="Dense optical flow at t0 from the events in (t0 - tau, t0 + dt], "
                                   "in px per dt, written as .npz (and optionally a colour PNG).")
    p.add_argument("events", help="event file (.h5, .npz, .txt)")
    _window_options(p, None)
    p.add_argument("--method", choices=list(DENSE_METHODS), default="surface_matching",
                   help="surface_matching (the paper) or variance (contrast maximisation baseline)")
    p.add_argument("-o", "--output", required=True, help="flow file to write (.npz)")
    p.add_argument("--png", default=None, help="also write the flow as a colour image")
    p.set_defaults(func=_cmd_estimate)

    p = sub.add_parser("evaluate", help="compare an estimated flow with the ground truth",
                       description="Print AEE, outlier percentage and angular error of FLOW against the "
                                   "ground truth stored in the event file GT.")
    p.add_argument("flow", help="flow file written by tsmsim estimate")
    p.add_argument("ground_truth", help="event file with ground truth (written by tsmsim simulate)")
    p.set_defaults(func=_cmd_evaluate)

    p = sub.add_parser("demo", help="simulate the default scene and estimate its flow with both methods",
                       description="Simulate a scene, write events + ground truth + preview PNG, estimate "
                                   "dense flow with both methods and print their errors side by side.")
    p.add_argument("--scene", default=DEFAULT_SCENE, help=f"bundled scene or TOML file (default {DEFAULT_SCENE})")
    p.add_argument("--output-dir", default="out/demo", help="where to write (default out/demo)")
    _window_options(p, 0.05)
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.set_defaults(func=_cmd_demo)
