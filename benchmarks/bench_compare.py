"""Compare flow methods on the catalogue and the project's own scenes, with and without sensor noise.

Run: ``.venv/bin/python benchmarks/bench_compare.py [METHOD ...] [options]``. Each
METHOD is ``[LABEL=]METHOD[:VARIANT][,KEY=VALUE]...`` (see
:func:`tsmsim.experiments.comparison.method_spec`), e.g.
``surface_matching`` ``surface_matching:<variant>`` ``variance,sigma=0.5``
``sm_global=surface_matching,dense=False``; default: both methods at their defaults,
dense. Prints the Markdown table of every case (scene x noise x method, plus
the frame TV-L1 reference), then the summary (median AEE per label and noise
setting and over all, median ratio to frame TV-L1, wins of each label over
each other) and the run time. Progress goes to stderr, one line per row.

Subsets: ``--set catalogue|own|catalogue_and_own`` (default
``catalogue_and_own``), ``--scenes NAME ...`` (names of that set),
``--noise none realistic realistic+baf`` (default ``none realistic``),
``--no-frames`` (no TV-L1 rows), ``--output FILE.md`` (also write the tables).

The project's results are not made here: ``tsmsim report`` (:mod:`tsmsim.experiments.report`) runs the
same :func:`~tsmsim.experiments.comparison.compare_methods` over every method and variant and writes
docs/results.md, docs/comparison.md and their figures; this script prints, for quick looks at subsets.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from estimator import Window
from tsmsim.experiments.cases import DEFAULT_T0, NOISE_SETTINGS
from tsmsim.experiments.comparison import (
    DEFAULT_METHODS,
    compare_methods,
    method_spec,
    summary_markdown,
    to_markdown,
)
from tsmsim.experiments.scene_sets import SCENE_SETS, scene_set


def _method(text: str):
    try:
        return method_spec(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def _arguments(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("methods", nargs="*", type=_method, metavar="METHOD",
                        help="[LABEL=]METHOD[:VARIANT][,KEY=VALUE]... (default: surface_matching variance)")
    parser.add_argument("--set", default="catalogue_and_own", choices=sorted(SCENE_SETS), help="scene set")
    parser.add_argument("--scenes", nargs="+", metavar="NAME", help="only these scenes of the set")
    parser.add_argument("--noise", nargs="+", default=["none", "realistic"], choices=list(NOISE_SETTINGS),
                        help="noise settings")
    parser.add_argument("--no-frames", action="store_true", help="leave out the frame TV-L1 reference")
    parser.add_argument("--t0", type=float, default=DEFAULT_T0, help="reference time, s (tau 50 ms, dt 5 ms)")
    parser.add_argument("--seed", type=int, default=0, help="simulation seed")
    parser.add_argument("--output", type=Path, help="also write the tables to this Markdown file")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    args = _arguments(argv)
    scenes = scene_set(args.set)
    if args.scenes:
        by_name = {s.name: s for s in scenes}
        unknown = [n for n in args.scenes if n not in by_name]
        if unknown:
            raise SystemExit(f"--scenes: {', '.join(unknown)} not in the set {args.set!r} "
                             f"(it has: {', '.join(by_name)})")
        scenes = [by_name[n] for n in args.scenes]
    window = Window(args.t0)
    start = time.perf_counter()
    rows = compare_methods(
        scenes, args.methods or DEFAULT_METHODS, noise=tuple(args.noise), window=window, seed=args.seed,
        frame_reference=not args.no_frames,
        progress=lambda r: print(f"{r.scene} {r.noise} {r.label}: AEE {r.aee:.4f} px, {r.milliseconds:.0f} ms",
                                 file=sys.stderr, flush=True))
    seconds = time.perf_counter() - start
    text = (f"t0 = {window.t0:g} s, tau = {window.tau * 1e3:g} ms, dt = {window.dt * 1e3:g} ms, seed {args.seed}; "
            f"AEE and outliers in px per dt; {len(scenes)} scenes, noise {', '.join(args.noise)}\n\n"
            f"{to_markdown(rows)}\n\n{summary_markdown(rows)}\n\nRun time: {seconds:.0f} s\n")
    print(text)
    if args.output:
        partial = args.output.with_name(args.output.name + ".partial")
        partial.write_text(text, encoding="utf-8")
        partial.replace(args.output)


if __name__ == "__main__":
    main()
