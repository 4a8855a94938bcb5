"""Verbs of the regression baselines: ``regress record`` and ``regress check``."""

from __future__ import annotations

import argparse
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from tsmsim.cli._common import add_force_option, add_window_options, window_of

__all__ = ["EXIT_FAILED", "add_commands"]

EXIT_FAILED = 1
"""Exit status of a check that found a metric worse than its tolerance, or an estimate missing."""


def add_commands(sub) -> None:
    """Register ``regress`` with its verbs ``record`` and ``check``."""
    from tsmsim.experiments.cases import DEFAULT_T0, NOISE_SETTINGS
    from tsmsim.experiments.regression import DEFAULT_TOLERANCES, RunSpec
    from tsmsim.experiments.scene_sets import SCENE_SETS

    default = RunSpec()
    p = sub.add_parser("regress", help="record the metrics of a run as a baseline, or check a run against one",
                       description="Regression baselines of the flow methods' accuracy (see docs/regression.md).")
    verbs = p.add_subparsers(dest="verb", required=True, metavar="VERB")

    r = verbs.add_parser("record", help="run scenes x methods x noise settings and store their metrics",
                         description="Run every method on every scene under every noise setting and write "
                                     "the AEE, outliers, angular error, pixels scored and wall time of each "
                                     "estimate to a versioned JSON baseline (the same bytes for the same "
                                     "results, wall times aside).")
    r.add_argument("baseline", help="baseline file to write (.json)")
    r.add_argument("--scenes", nargs="+", default=list(default.scenes), metavar="SCENE",
                   help=f"scene sets ({', '.join(SCENE_SETS)}; expanded afresh by every check), scene names "
                        f"or TOML files (default {' '.join(default.scenes)})")
    r.add_argument("--methods", nargs="+", default=list(default.methods), metavar="SPEC",
                   help="methods as [LABEL=]METHOD[:VARIANT][,KEY=VALUE]... "
                        f"(default {' '.join(default.methods)}, dense, at their defaults)")
    r.add_argument("--noise", nargs="+", default=list(default.noise), choices=list(NOISE_SETTINGS), metavar="NOISE",
                   help=f"noise settings, of {', '.join(NOISE_SETTINGS)} (default {' '.join(default.noise)})")
    add_window_options(r, DEFAULT_T0)
    r.add_argument("--seed", type=int, default=default.seed, help=f"seed of every simulation (default {default.seed})")
    add_force_option(r)
    r.set_defaults(func=_cmd_record)

    c = verbs.add_parser("check", help="run a baseline's spec again and compare, metric by metric",
                         description="Run exactly what the baseline's header names and print what got better "
                                     "or worse, and by how much. Exit status 1 if a metric is worse than its "
                                     "tolerance or an estimate is missing; wall times are shown, never gated.")
    c.add_argument("baseline", help="baseline file written by tsmsim regress record (.json)")
    defaults = "; ".join(f"{name} {t.absolute:g},{t.relative:g}" for name, t in DEFAULT_TOLERANCES.items())
    c.add_argument("--tolerance", action="append", default=[], metavar="METRIC=ABS[,REL]",
                   help="allowed change of a metric, absolute in its unit and relative to the baseline "
                        f"(a fraction), whichever is larger; repeatable (default {defaults})")
    c.add_argument("--all", action="store_true", help="list every metric, times included (default: changed ones)")
    c.set_defaults(func=_cmd_check)


@contextmanager
def _progress(label: str) -> Iterator[Callable]:
    """A tqdm bar over estimates, on stderr and only on a terminal; yields ``progress(done, total, row)``."""
    from tqdm import tqdm

    with tqdm(desc=label, unit="estimate", disable=None, leave=False, dynamic_ncols=True) as bar:
        def update(done: int, total: int, row) -> None:
            bar.total = total
            bar.set_postfix_str(f"{row.scene} {row.noise} {row.label}", refresh=False)
            bar.update(done - bar.n)

        yield update


def _cmd_record(args: argparse.Namespace) -> int:
    import time

    from tsmsim.experiments.regression import RunSpec, record, write_baseline
    from tsmsim.io import check_output

    spec = RunSpec(tuple(args.scenes), tuple(args.methods), tuple(args.noise), window_of(args), args.seed)
    check_output(args.baseline, force=args.force, suffixes=(".json",))
    start = time.perf_counter()
    with _progress("record") as progress:
        baseline = record(spec, progress=progress)
    seconds = time.perf_counter() - start
    scenes = len({row.scene for row in baseline.rows})
    print(f"recorded {len(baseline.rows)} estimates ({scenes} scenes x {len(spec.methods)} methods x noise "
          f"{' '.join(spec.noise)}) in {seconds:.1f} s")
    print(f"wrote {write_baseline(args.baseline, baseline)}")
    return 0


def _cmd_check(args: argparse.Namespace) -> int:
    from tsmsim.experiments.regression import check, parse_tolerance, read_baseline

    tolerances = dict(parse_tolerance(text) for text in args.tolerance)
    baseline = read_baseline(args.baseline)
    with _progress("check") as progress:
        report = check(baseline, tolerances=tolerances, source=args.baseline, progress=progress)
    print(report.to_markdown(all_rows=args.all))
    return 0 if report.passed else EXIT_FAILED
