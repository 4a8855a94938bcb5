"""The ``report`` verb: the measured-results document (``docs/results.md`` and its tables and figures)."""

from __future__ import annotations

import argparse
import shlex
import time
from pathlib import Path

from tsmsim.cli._common import add_force_option, add_window_options, positive, window_of
from tsmsim.cli.batch import add_executor_options

__all__ = ["add_commands"]

_COMMAND = ("tsmsim", "report")

_EXECUTOR_OPTIONS = ("workers", "scheduler")
"""Options that choose where the report runs, not what it computes: left out of the command it quotes,
so that ``results.md`` is the same whatever they are."""


def add_commands(sub) -> None:
    """Register ``report``."""
    from tsmsim.experiments.cases import DEFAULT_T0, NOISE_SETTINGS
    from tsmsim.experiments.landscape import DEFAULT_GRID_STEP, DEFAULT_RADIUS
    from tsmsim.experiments.report import (IMAGES, REPORT_FILES, REPORT_LANDSCAPE_SCENES, REPORT_METHODS,
                                           REPORT_NOISE, REPORT_SCENE_SET)
    from tsmsim.experiments.scene_sets import SCENE_SETS

    p = sub.add_parser("report", help="write the measured results: every method on a scene set, with and without "
                                      "noise, with landscapes and flow figures",
                       description="Run every method and variant on every scene of a set under each noise "
                                   "setting, with frame TV-L1 as an upper reference "
                                   "(tsmsim.experiments.comparison.compare_methods), draw the loss landscapes "
                                   "and the flow fields, and write " + ", ".join(REPORT_FILES) + f" and {IMAGES}/ "
                                   "into the output folder; every table and statement of results.md is "
                                   "computed from the run. Only the report's own files there are checked "
                                   "and replaced.")
    p.add_argument("-o", "--output", default="docs", help="the report's folder (default docs)")
    p.add_argument("--set", default=REPORT_SCENE_SET, choices=list(SCENE_SETS),
                   help=f"scene set (default {REPORT_SCENE_SET}: the catalogue and the project's own scenes)")
    p.add_argument("--scenes", nargs="+", metavar="SCENE",
                   help="only these scenes: names of the set, bundled names or TOML files (default: the whole set)")
    p.add_argument("--noise", nargs="+", choices=list(NOISE_SETTINGS), default=list(REPORT_NOISE),
                   help=f"noise settings (default {' '.join(REPORT_NOISE)})")
    p.add_argument("--methods", nargs="+", metavar="SPEC", default=[m.label for m in REPORT_METHODS],
                   help="methods as [LABEL=]METHOD[:VARIANT][,KEY=VALUE]..., dense unless dense=False (default: "
                        "every surface-matching variant, the variance, the variance with splat=gaussian and "
                        "Reconstruction: "
                        + " ".join(m.label for m in REPORT_METHODS) + ")")
    p.add_argument("--landscape-scenes", nargs="*", metavar="SCENE", default=list(REPORT_LANDSCAPE_SCENES),
                   help="translating scenes whose landscapes to draw, noise-free; none if given without a "
                        f"name (default {' '.join(REPORT_LANDSCAPE_SCENES)})")
    p.add_argument("--flow-scenes", nargs="*", metavar="SCENE",
                   help="scenes of the run whose flow fields to draw; none if given without a name (default: "
                        "its catalogue scenes)")
    p.add_argument("--radius", type=positive(), default=DEFAULT_RADIUS,
                   help=f"half-width of the landscapes' flow grid in px per dt (default {DEFAULT_RADIUS:g})")
    p.add_argument("--grid-step", type=positive(), default=DEFAULT_GRID_STEP,
                   help=f"spacing of the landscapes' flow grid in px per dt (default {DEFAULT_GRID_STEP:g})")
    add_window_options(p, DEFAULT_T0)
    p.add_argument("--seed", type=int, default=0, help="random seed of every simulation (default 0)")
    add_force_option(p)
    add_executor_options(p, default_all_cpus=False)
    p.set_defaults(func=lambda args: _cmd_report(args, p))


def _command_line(args: argparse.Namespace, parser: argparse.ArgumentParser) -> str:
    """The command as the report quotes it: ``-o`` and every option that differs from its default."""
    words = [*_COMMAND]
    for action in parser._actions:
        if not action.option_strings or isinstance(action, argparse._HelpAction):
            continue
        value = getattr(args, action.dest)
        if (value == action.default and action.dest != "output") or action.dest in _EXECUTOR_OPTIONS:
            continue
        flag = action.option_strings[-1] if action.dest != "output" else "-o"
        if isinstance(action, argparse._StoreTrueAction):
            words.append(flag)
        elif isinstance(value, list):
            words += [flag, *map(str, value)]
        else:
            words += [flag, str(value)]
    return shlex.join(words)


def _cmd_report(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from tsmsim.cli.teaching import _progress
    from tsmsim.experiments.comparison import method_spec
    from tsmsim.experiments.report import (IMAGES, REPORT_FILES, build_report, default_flow_scenes, report_paths,
                                           report_scenes)
    from tsmsim.io import check_output
    from tsmsim.scene import load_scene

    window = window_of(args)
    methods = [method_spec(text) for text in args.methods]
    scenes = report_scenes(args.set, args.scenes)
    landscapes = [load_scene(name) for name in args.landscape_scenes]
    names = [scene.name for scene in scenes]
    flows = default_flow_scenes(names) if args.flow_scenes is None else args.flow_scenes
    folder = Path(args.output)
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"-o {args.output}: it is a file; expected a folder")
    for path in report_paths(folder, [s.name for s in landscapes], flows):
        if path.parent.is_dir():
            check_output(path, force=args.force, suffixes=(path.suffix,))
    start = time.perf_counter()
    with _progress("report") as progress:
        report = build_report(folder, scene_set=args.set, scenes=scenes if args.scenes else None,
                              noise=args.noise, methods=methods, landscape_scenes=landscapes, flow_scenes=flows,
                              window=window, seed=args.seed, radius=args.radius, step=args.grid_step,
                              command=_command_line(args, parser), progress=progress, workers=args.workers,
                              scheduler=args.scheduler)
    print(f"{len(report.rows)} rows ({len(report.scenes)} scenes x {len(report.noise)} noise settings x "
          f"{len(report.methods)} methods and frame TV-L1), {len(report.landscapes)} landscapes, "
          f"{len(report.flow_figures)} flow figures in {time.perf_counter() - start:.0f} s")
    for statement in report.statements:
        mark = {True: "holds", False: "does not hold", None: "measured"}[statement.holds]
        print(f"[{mark}] {' '.join(statement.text.replace('`', '').split())}")
    print(f"wrote {', '.join(str(p) for p in report.paths[:len(REPORT_FILES)])} and "
          f"{len(report.paths) - len(REPORT_FILES)} figures and grids in {folder / IMAGES}")
    return 0
