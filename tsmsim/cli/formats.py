"""``convert`` (event files between formats) and ``export-gt`` (ground-truth flow for evaluation tools)."""

from __future__ import annotations

import argparse
import math
import sys
import warnings
from pathlib import Path

from tsmsim.cli._common import add_force_option, event_formats, positive

__all__ = ["add_commands"]

GT_FORMATS = ("dsec", "flo", "mvsec")
PROGRESS_MIN_EVENTS = 1_000_000
"""Files with fewer events convert without a progress bar."""


def add_commands(sub) -> None:
    """Register ``convert`` and ``export-gt``."""
    from tsmsim.io import EVENT_FORMATS

    p = sub.add_parser(
        "convert", help="convert an event file to another format",
        description="Stream the events of INPUT into OUTPUT, chunk by chunk with bounded memory; the format "
                    "follows OUTPUT's suffix (.raw is EVT 3.0) or --format. Formats in integer microseconds "
                    "round the times, and say so in one line. Only events are converted: a .h5 file's "
                    "ground truth stays behind (export it with export-gt).")
    p.add_argument("input", help=f"event file ({event_formats()})")
    p.add_argument("output", help=f"event file to write ({event_formats(writable=True)})")
    p.add_argument("--format", choices=list(EVENT_FORMATS), default=None,
                   help="write this format whatever the suffix (evt2 for EVT 2.0 .raw files)")
    add_force_option(p)
    p.set_defaults(func=_cmd_convert)

    p = sub.add_parser(
        "export-gt", help="export a file's ground-truth flow for evaluation tools",
        description="Write the ground-truth displacement (px, over each stored interval (t0, t1]) of a .h5 or "
                    ".npz event file as DSEC 16-bit PNGs (value = flow * 128 + 2**15, third channel valid), "
                    "Middlebury .flo files (unknown flow > 1e9) or one MVSEC-style .npz (x_flow_dist, "
                    "y_flow_dist, timestamps; unknown flow 0). DSEC and .flo get a timestamps.txt of "
                    "'t0_us, t1_us' lines, as DSEC's flow timestamps.")
    p.add_argument("file", help="event file with ground truth (.h5, .hdf5, .npz)")
    p.add_argument("--format", choices=GT_FORMATS, required=True, help="dsec, flo or mvsec")
    p.add_argument("--every", type=positive(), default=None,
                   help="keep one interval per this many s (default: every stored interval)")
    p.add_argument("-o", "--output", required=True, help="folder to write (created if missing)")
    add_force_option(p)
    p.set_defaults(func=_cmd_export_gt)


def _cmd_convert(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from tsmsim.io import EventFileWriter, LossyFormatWarning, check_output, event_format, iter_events

    check_output(args.output, inputs=[args.input], force=args.force,
                 suffixes=None if args.format is None else Path(args.output).suffix or None)
    target = event_format(args.output, args.format)
    width, height, chunks = iter_events(args.input)
    total = _event_count(Path(args.input))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", LossyFormatWarning)
        with EventFileWriter(args.output, width=width, height=height, format=target.name) as writer, \
                tqdm(total=total, unit="ev", unit_scale=True, desc="convert", leave=False, file=sys.stderr,
                     disable=None if (total or 0) >= PROGRESS_MIN_EVENTS else True) as bar:
            for chunk in chunks:
                writer.append(chunk)
                bar.update(len(chunk))
    for warning in caught:
        if issubclass(warning.category, LossyFormatWarning):
            print(f"tsmsim convert: note: {warning.message}", file=sys.stderr)
        else:
            warnings.showwarning(warning.message, warning.category, warning.filename, warning.lineno)
    print(f"wrote {writer.path}: {writer.n_events:,} events, {width}x{height}, {target.title}")
    return 0


def _event_count(path: Path) -> int | None:
    """The number of events of an HDF5 file (read from its index), else None: the bar then counts up."""
    from tsmsim.io import FORMATS, describe_events, hdf5

    if FORMATS.get(path.suffix.lower()) is hdf5:
        return describe_events(path).n_events
    return None


def _selected(intervals, every: float | None) -> list[int]:
    """Indices of the intervals to export: all, or the first of each ``every`` s."""
    chosen: list[int] = []
    next_t = -math.inf
    for k, (t0, _) in enumerate(intervals):
        if every is None or t0 >= next_t - 1e-9:
            chosen.append(k)
            next_t = t0 + (every or 0.0)
    return chosen


def _cmd_export_gt(args: argparse.Namespace) -> int:
    import numpy as np

    from tsmsim.io import OutputError, open_ground_truth
    from tsmsim.io.flow import write_dsec_png, write_flo, write_mvsec_npz

    folder = Path(args.output)
    if folder.exists() and not folder.is_dir():
        raise OutputError(f"cannot write {folder}: export-gt writes a folder, and this is a file")
    ground_truth = open_ground_truth(args.file)
    if ground_truth is None:
        raise ValueError(f"{args.file} holds no ground truth (events-only format); simulate to .h5 or .npz")
    with ground_truth:
        chosen = _selected(ground_truth.intervals, args.every)
        if not chosen:
            raise ValueError(f"{args.file} holds no displacement intervals to export")
        names = {"dsec": "{:06d}.png", "flo": "{:06d}.flo"}
        outputs = [folder / "flow_gt.npz"] if args.format == "mvsec" else \
            [folder / names[args.format].format(k) for k in range(len(chosen))] + [folder / "timestamps.txt"]
        existing = [p for p in outputs if p.exists()]
        if existing and not args.force:
            raise OutputError(f"cannot write {existing[0]}: it exists (use --force to overwrite)")
        folder.mkdir(parents=True, exist_ok=True)
        intervals = ground_truth.intervals[chosen]
        if args.format == "mvsec":
            maps = [ground_truth.displacement(k) for k in chosen]
            write_mvsec_npz(outputs[0], intervals[:, 0], np.stack([m[0] for m in maps]),
                            np.stack([m[1] for m in maps]))
        else:
            write = write_dsec_png if args.format == "dsec" else write_flo
            for path, k in zip(outputs, chosen):
                flow, valid = ground_truth.displacement(k)
                write(path, flow, valid)
            lines = "".join(f"{round(t0 * 1e6)}, {round(t1 * 1e6)}\n" for t0, t1 in intervals)
            from tsmsim.io import write_atomically

            write_atomically(outputs[-1], ("# from_timestamp_us, to_timestamp_us\n" + lines).encode())
    print(f"wrote {len(chosen)} ground-truth flows ({args.format}, displacement in px over each interval) "
          f"to {folder}")
    return 0
