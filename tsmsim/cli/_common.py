"""Option parsers, flag groups and the progress bar shared by the verbs."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from estimator import DEFAULT_DT, DEFAULT_TAU

__all__ = [
    "add_force_option", "add_window_options", "event_formats", "non_negative", "positive", "progress_bar",
    "window_of",
]


def positive(kind: type = float) -> Callable[[str], float]:
    """An argparse type: a number of ``kind`` that is ``> 0``."""

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a {kind.__name__} > 0, got {text!r}") from None
        if not (value > 0 and math.isfinite(value)):
            raise argparse.ArgumentTypeError(f"expected a finite value > 0, got {text}")
        return value

    return parse


def non_negative(text: str) -> float:
    """An argparse type: a finite float ``>= 0``."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}") from None
    if not (value >= 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"expected a value >= 0, got {text}")
    return value


def finite(text: str) -> float:
    """An argparse type: a finite float."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text}")
    return value


def event_formats(writable: bool = False) -> str:
    """The event-file suffixes tsmsim reads (or writes), for help texts."""
    from tsmsim.io import FORMATS, WRITABLE_SUFFIXES

    return ", ".join(WRITABLE_SUFFIXES if writable else FORMATS)


def add_window_options(p: argparse.ArgumentParser, t0_default: float | None) -> None:
    """``--t0``, ``--tau``, ``--dt``: the estimator's window ``(t0 - tau, t0 + dt]`` in seconds."""
    if t0_default is None:
        p.add_argument("--t0", type=finite, required=True, help="reference time in s (required)")
    else:
        p.add_argument("--t0", type=finite, default=t0_default, help=f"reference time in s (default {t0_default})")
    p.add_argument("--tau", type=positive(), default=DEFAULT_TAU,
                   help=f"time-surface window in s (default {DEFAULT_TAU}, the paper's 50 ms)")
    p.add_argument("--dt", type=positive(), default=DEFAULT_DT,
                   help=f"shift of the second surface in s, the unit of the flow (default {DEFAULT_DT}); "
                        "the events of (t0 - tau, t0 + dt] are used")


def window_of(args: argparse.Namespace):
    """The validated :class:`estimator.Window` of ``--t0/--tau/--dt``."""
    from estimator import Window

    return Window(args.t0, args.tau, args.dt)


def add_force_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--force", action="store_true",
                   help="overwrite existing output files (never the input files; default: refuse)")


@contextmanager
def progress_bar(t_start: float, t_end: float, label: str) -> Iterator[Callable[[float], None]]:
    """A tqdm bar over simulated time, on stderr and only on a terminal; yields ``update(t)``."""
    from tqdm import tqdm

    total_ms = max(1, round((t_end - t_start) * 1e3))
    with tqdm(total=total_ms, desc=label, unit="ms", disable=None, leave=False, dynamic_ncols=True) as bar:
        def update(t: float) -> None:
            bar.update(max(0, min(total_ms, round((t - t_start) * 1e3)) - bar.n))

        yield update
