"""Verbs of the estimator: ``estimate``, ``evaluate``, ``demo``.

``estimate`` computes one window (``--t0``, an ``.npz`` flow file) or a flow
sequence over the recording (``--every`` or ``--times``, an HDF5 file and
optionally DSEC flow PNGs); ``evaluate`` scores either against the ground truth.
"""

from __future__ import annotations

import argparse
import contextlib
import re
import sys
import time
from pathlib import Path

from tsmsim.cli._common import add_force_option, add_window_options, event_formats, finite, positive, window_of

__all__ = ["add_commands"]

DEMO_MARKER = ".tsmsim-demo"
"""File that marks a folder as the demo's own, so that a second demo may overwrite it."""

DEMO_T0 = 0.05
"""Reference time of the demo's flow, seconds (the middle of the default scene)."""


PNG_NAME = re.compile(r"\d{6}\.png")
"""Names of the flow PNGs of ``--png-dir``: the window's position in the sequence, from 000000.png."""


class _T0InGroup:
    """Where :func:`add_window_options` adds its options for ``estimate``: ``--t0`` into the group of
    ``--t0 | --every | --times`` (one of them is required), ``--tau`` and ``--dt`` into the parser."""

    def __init__(self, parser: argparse.ArgumentParser, group) -> None:
        self._parser, self._group = parser, group

    def add_argument(self, *names, **options):
        if "--t0" not in names:
            return self._parser.add_argument(*names, **options)
        options.pop("required", None)
        options["help"] = ("reference time in s of one window, written as .npz (default: none; give one of "
                           "--t0, --every, --times)")
        return self._group.add_argument(*names, **options)


def add_commands(sub) -> None:
    """Register ``estimate``, ``evaluate`` and ``demo``."""
    from estimator import DEFAULT_DENSE_VARIANT, DENSE_METHODS, available_surface_variants
    from tsmsim.executor import default_workers
    from tsmsim.scene.loader import DEFAULT_SCENE

    methods = list(DENSE_METHODS)
    p = sub.add_parser("estimate", help="estimate dense flow from an event file",
                       description="Dense optical flow at t0 from the events of (t0 - tau, t0 + dt], in px per "
                                   "dt: one window (--t0) written as .npz (and optionally a colour PNG; grey: "
                                   "pixels without events), or a window every --every seconds or at each of "
                                   "--times over the recording, written as an HDF5 flow sequence (and "
                                   "optionally DSEC flow PNGs). See docs/sequences.md.")
    p.add_argument("events", help=f"event file ({event_formats()})")
    when = p.add_mutually_exclusive_group(required=True)
    add_window_options(_T0InGroup(p, when), None)
    when.add_argument("--every", type=positive(), default=None, metavar="SECONDS",
                      help="a flow sequence: one window every SECONDS over the recording, written as .h5 "
                           "(default: none); times whose window does not fit in the recording are skipped")
    when.add_argument("--times", default=None, metavar="FILE",
                      help="a flow sequence at the reference times of FILE, a text file of times in s, one per "
                           "line, increasing ('#' comments and blank lines skipped); every window must fit in "
                           "the recording (default: none)")
    p.add_argument("--method", choices=methods, default=methods[0],
                   help=f"{methods[0]} (the paper's, default), variance (the contrast-maximisation baseline) or "
                        "reconstruction (Bardow et al.'s joint intensity and flow; its log intensity is saved "
                        "in the flow file and drawn beside the flow by --png)")
    p.add_argument("--slices", type=positive(int), default=None, metavar="K",
                   help="reconstruction only: time slices of length dt in its window, which then spans "
                        "K * dt ending at t0 + dt (default: (tau + dt) / dt, the other methods' events)")
    p.add_argument("--variant", choices=available_surface_variants(), default=None,
                   help=f"time-surface variant of surface_matching (default {DEFAULT_DENSE_VARIANT}; paper: the "
                        "paper's masked surfaces; see docs/method.md)")
    p.add_argument("-o", "--output", required=True,
                   help="flow file to write: .npz for --t0, a .h5/.hdf5 flow sequence for --every/--times")
    p.add_argument("--png", default=None,
                   help="with --t0: also write the flow as a colour image (.png; default: none)")
    g = p.add_argument_group("flow sequences (--every, --times)")
    g.add_argument("--start", type=finite, default=None,
                   help="first reference time of --every in s (default: the earliest whose window fits, "
                        "the recording's start + tau)")
    g.add_argument("--end", type=finite, default=None,
                   help="last reference time of --every in s (default: the latest whose window fits, "
                        "the recording's end - dt)")
    g.add_argument("--png-dir", default=None, metavar="DIR",
                   help="also write each window's flow as DIR/NNNNNN.png (the window's position), a 16-bit "
                        "PNG in DSEC's convention: px per dt, valid = pixels with events (default: none)")
    g.add_argument("--workers", type=positive(int), default=1,
                   help="local worker processes, each estimating whole windows (default 1: this process, "
                        "whose numba threads use every CPU; with N > 1 each worker gets CPUs // N threads; "
                        f"this machine has {default_workers()} CPUs)")
    g.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the windows on the Dask scheduler at ADDRESS (tcp://host:8786; needs "
                        "'tsmsim[dask]', and the event file at the same path on its workers) instead of "
                        "local processes (default: local)")
    add_force_option(p)
    p.set_defaults(func=_cmd_estimate)

    p = sub.add_parser("evaluate", help="compare an estimated flow with the ground truth",
                       description="Print the AEE, the outlier percentages and the angular error of FLOW "
                                   "against the ground truth of the event file GROUND_TRUTH, on the pixels "
                                   "with events in (t0 - tau, t0 + dt] and valid ground truth.")
    p.add_argument("flow", help="flow file written by tsmsim estimate: .npz (one window), or .h5/.hdf5 "
                                "(a flow sequence: a table of the windows and their means)")
    p.add_argument("ground_truth", help="event file with ground truth or its scene, written by tsmsim simulate "
                                        "(.h5, .hdf5, .npz)")
    p.set_defaults(func=_cmd_evaluate)

    p = sub.add_parser("demo", help="simulate the default scene and estimate its flow with every method",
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


def _write_flow_png(path, flow, mask, intensity=None) -> Path:
    from estimator.vis import flow_image_with_legend
    from tsmsim.vis import save_png

    from estimator.vis import flow_and_intensity_image

    if intensity is not None:
        return save_png(path, flow_and_intensity_image(flow, intensity, mask=mask))
    return save_png(path, flow_image_with_legend(flow, mask=mask))


def _estimate_reconstruction(events_path, window, options):
    """One window of ``--method reconstruction``: reads the events of all its slices, keeps its intensity."""
    from estimator import estimate_flow
    from estimator.solvers import EVENT_START, dense_params
    from tsmsim.evaluation import read_window
    from tsmsim.io import read_events
    from tsmsim.io.flow import FlowFile

    events = read_window(events_path, window)  # refuses a window without events
    start = EVENT_START["reconstruction"](window, dense_params("reconstruction", **options))
    if start < window.start:
        events = read_events(events_path, between=(start, window.end))
    result = estimate_flow(events, events.shape, window, "reconstruction", **options)
    return FlowFile(result.flow, result.data_mask, window.t0, window.tau, window.dt, "reconstruction",
                    result.info, result.intensity)


_SEQUENCE_ONLY = (("--start", "start", None), ("--end", "end", None), ("--png-dir", "png_dir", None),
                  ("--workers", "workers", 1), ("--scheduler", "scheduler", None))
"""Options of flow sequences, and their values when not given."""


def _cmd_estimate(args) -> int:
    from tsmsim.evaluation import estimate_file
    from tsmsim.io.flow import write_flow

    options = {}
    if args.variant is not None:
        if args.method != "surface_matching":
            raise ValueError(f"--variant {args.variant} applies to surface_matching only, not --method {args.method}")
        options["variant"] = args.variant
    if args.slices is not None:
        if args.method != "reconstruction":
            raise ValueError(f"--slices {args.slices} applies to reconstruction only, not --method {args.method}")
        if args.slices < 2:
            raise ValueError(f"--slices must be at least 2, got {args.slices}")
        options["n_slices"] = args.slices
    if args.t0 is None:
        if args.slices is not None:  # a sequence's windows read the events of (t0 - tau, t0 + dt] only
            raise ValueError(f"--slices {args.slices} applies to one window (--t0), not to flow sequences")
        return _estimate_sequence(args, options)
    for flag, name, unset in _SEQUENCE_ONLY:
        if getattr(args, name) != unset:
            raise ValueError(f"{flag} {getattr(args, name)} applies to flow sequences (--every, --times), "
                             f"not to one window at --t0 {args.t0:g}")
    window = window_of(args)
    _check_flow_outputs(args)
    if args.method == "reconstruction":
        result = _estimate_reconstruction(args.events, window, options)
    else:
        result = estimate_file(args.events, window, args.method, **options)
    out = write_flow(args.output, result)
    print(f"{args.method}: flow over ({window.t0:g}, {window.t0 + window.dt:g}) s in px per dt; "
          f"{result.data_mask.mean() * 100:.1f} % of pixels with data")
    print(f"wrote {out}")
    if args.png:
        print(f"wrote {_write_flow_png(args.png, result.flow, result.data_mask, result.intensity)}")
    return 0


def _read_times_file(path: str) -> list[float]:
    """The reference times of ``--times FILE``: one number of seconds per line; '#' comments, blank lines skipped."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        reason = getattr(err, "strerror", None) or err
        raise ValueError(f"cannot read --times {path}: {reason}") from None
    times = []
    for number, line in enumerate(text.splitlines(), start=1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        try:
            times.append(float(line))
        except ValueError:
            raise ValueError(f"--times {path} line {number}: expected one time in s, got {line!r}") from None
    if not times:
        raise ValueError(f"--times {path} lists no time (expected one time in s per line)")
    return times


def _png_folder(args) -> tuple[Path, set[Path]] | None:
    """Check ``--png-dir`` before any work; return it and the flow PNGs it already holds."""
    if args.png_dir is None:
        return None
    folder = Path(args.png_dir)
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"--png-dir {folder} is a file, expected a folder")
    if not folder.parent.is_dir():
        raise ValueError(f"--png-dir {folder}: folder {folder.parent} does not exist")
    held = {p for p in folder.iterdir() if PNG_NAME.fullmatch(p.name)} if folder.is_dir() else set()
    if held and not args.force:
        raise ValueError(f"--png-dir {folder} already holds {len(held)} flow PNGs such as {min(held).name}; "
                         "use --force to replace them")
    return folder, held


def _sequence_times(args):
    from tsmsim.evaluation import check_times, times_every

    if args.times is not None:
        for flag, value in (("--start", args.start), ("--end", args.end)):
            if value is not None:
                raise ValueError(f"{flag} {value:g} applies to --every; --times lists its times itself")
        return check_times(args.events, _read_times_file(args.times), tau=args.tau, dt=args.dt)
    chosen = times_every(args.events, args.every, tau=args.tau, dt=args.dt, start=args.start, end=args.end)
    if chosen.skipped:
        span = chosen.span
        print(f"skipped {chosen.skipped} of {chosen.skipped + chosen.times.size} times: their window "
              f"(t0 - tau, t0 + dt] does not fit in the recording's {span[0]:.6g} .. {span[1]:.6g} s")
    return chosen


def _estimate_sequence(args, options: dict) -> int:
    from tqdm import tqdm

    from tsmsim.evaluation import estimate_sequence
    from tsmsim.io import check_output, write_flow_sequence
    from tsmsim.io.flow import write_dsec_png
    from tsmsim.io.flow_sequence import FLOW_SEQUENCE_SUFFIXES

    if args.png:
        raise ValueError(f"--png {args.png} writes one picture of one window (--t0); a flow sequence writes "
                         "its pictures with --png-dir")
    inputs = [args.events] + ([args.times] if args.times else [])
    check_output(args.output, inputs=inputs, force=args.force, suffixes=FLOW_SEQUENCE_SUFFIXES)
    pngs = _png_folder(args)
    chosen = _sequence_times(args)
    times = chosen.times
    made_folder = pngs is not None and not pngs[0].exists()
    if made_folder:
        pngs[0].mkdir()
    written: list[Path] = []
    empty = 0
    data = 0.0

    def on_window(flow) -> None:
        nonlocal empty, data
        empty += flow.info.get("solver") == "none"  # estimate_window's mark of a window without events
        data += float(flow.data_mask.mean())
        if pngs is not None:
            written.append(write_dsec_png(pngs[0] / f"{len(written):06d}.png", flow.flow, flow.data_mask))
        bar.update()

    info = {"events": str(Path(args.events).resolve()), "options": options,
            "times": f"every {args.every:g} s" if args.every is not None else f"listed in {args.times}"}
    flows = estimate_sequence(args.events, times, tau=args.tau, dt=args.dt, method=args.method, options=options,
                              workers=args.workers, scheduler=args.scheduler)
    started = time.perf_counter()
    try:
        with tqdm(total=times.size, desc="estimating", unit="window", disable=None, leave=False,
                  dynamic_ncols=True, file=sys.stderr) as bar:
            out = write_flow_sequence(args.output, flows, info=info, on_window=on_window)
    except BaseException:
        for png in written:  # the sequence is gone: so are its pictures
            png.unlink(missing_ok=True)
        if made_folder:
            with contextlib.suppress(OSError):  # something else was put there meanwhile: leave it
                pngs[0].rmdir()
        raise
    seconds = time.perf_counter() - started
    print(f"{args.method}: {times.size} windows, t0 = {times[0]:.6g} .. {times[-1]:.6g} s, flow over "
          f"(t0, t0 + dt] in px per dt; {data / times.size * 100:.1f} % of pixels with data on average; "
          f"{seconds:.2f} s ({times.size / seconds:.2f} windows/s)")
    if empty:
        print(f"{empty} windows held no events: zero flow, no pixel with data")
    print(f"wrote {out}")
    if pngs is not None:
        folder, held = pngs
        for stale in held - set(written):  # an earlier, longer run's: they would not match this sequence
            stale.unlink(missing_ok=True)
        print(f"wrote {len(written)} DSEC flow PNGs (px per dt) in {folder}/")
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
    from tsmsim.io.flow_sequence import FLOW_SEQUENCE_SUFFIXES

    if Path(args.flow).suffix.lower() in FLOW_SEQUENCE_SUFFIXES:
        return _evaluate_sequence(args)
    flow = read_flow(args.flow)
    evaluation = evaluate_flow_file(flow, args.ground_truth)
    print(f"ground truth over ({flow.t0:g}, {flow.t0 + flow.dt:g}) s: {evaluation.source}")
    print("mask: pixels with events in (t0 - tau, t0 + dt] and valid ground truth; " + METRICS_NOTE)
    print(_metrics_header())
    print(_metrics_row(flow.method, evaluation.metrics))
    return 0


def _evaluate_sequence(args) -> int:
    from tsmsim.evaluation import evaluate_sequence
    from tsmsim.io import read_flow_sequence

    sequence = read_flow_sequence(args.flow)
    evaluation = evaluate_sequence(sequence, args.ground_truth)
    print(f"{sequence.method}: {len(sequence)} windows, tau={sequence.tau * 1e3:g} ms, dt={sequence.dt * 1e3:g} ms; "
          f"ground truth: {'; '.join(evaluation.sources)}")
    print("mask: pixels with events in (t0 - tau, t0 + dt] and valid ground truth; " + METRICS_NOTE)
    print(_metrics_header().replace("method", "t0 [s]", 1))
    for t0, metrics in zip(evaluation.t0, evaluation.windows):
        print(_metrics_row(f"{t0:.6f}", metrics))
    print(_metrics_row("mean", evaluation.mean))
    print(_metrics_row("pixel-weighted", evaluation.pixel_mean))
    unscored = len(sequence) - evaluation.n_scored
    print(f"mean: of the {evaluation.n_scored} scored windows' values, each window weighing the same; "
          "pixel-weighted: each scored pixel weighing the same; pixels: the total"
          + (f"; {unscored} windows without a pixel to score (nan) are left out" if unscored else ""))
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
        if method == "reconstruction":
            result = _estimate_reconstruction(events_path, window, {})
        else:
            result = estimate_file(events_path, window, method)
        write_flow(out / f"{name}_{method}.npz", result)
        _write_flow_png(out / f"{name}_{method}.png", result.flow, result.data_mask, result.intensity)
        print(_metrics_row(method, evaluate_flow_file(result, events_path).metrics))
    print(METRICS_NOTE)
    print(f"flows and pictures in {out}/")
    return 0
