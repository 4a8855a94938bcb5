"""Verbs of the paper's figures and tables: ``landscape`` (Figures 5 and 6) and ``study`` (Table 2)."""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from tsmsim.cli._common import add_force_option, add_window_options, finite, positive, window_of

__all__ = ["add_commands"]


def add_commands(sub) -> None:
    """Register ``landscape`` and ``study``."""
    from estimator import DEFAULT_SURFACE_VARIANT, available_surface_variants
    from tsmsim.experiments.cases import DEFAULT_T0, NOISE_SETTINGS
    from tsmsim.experiments.landscape import (DEFAULT_ARROW_SPACING, DEFAULT_GRID_STEP, DEFAULT_RADIUS,
                                              DEFAULT_WRONG_OFFSET)
    from tsmsim.experiments.scene_sets import SCENE_SETS
    from tsmsim.experiments.study import STUDY_DTS, STUDY_T0, STUDY_TAUS, TRANSLATING

    p = sub.add_parser("landscape", help="draw the variance and surface-matching landscapes of one global flow",
                       description="The paper's Figures 5 and 6: simulate a translating scene, evaluate the "
                                   "variance and the surface-matching loss over a grid of global flows (px per "
                                   "dt), and draw both side by side, normalised, with the true flow, the grid "
                                   "minimum and arrows along minus the exact gradient; insets show the image of "
                                   "warped events at the true and at a wrong flow, and the ON time surfaces S, S' "
                                   "and S' shifted by the truth. Writes a PNG and the raw grids as .npz.")
    p.add_argument("scene", help="translating scene: a bundled name (rectangle, checkerboard, brick, grass, ...) "
                                 "or a TOML file")
    add_window_options(p, DEFAULT_T0)
    p.add_argument("--variant", choices=available_surface_variants(), default=DEFAULT_SURFACE_VARIANT,
                   help=f"time-surface variant of the surface-matching loss (default {DEFAULT_SURFACE_VARIANT}; "
                        "paper: the paper's masked surfaces; see docs/method.md)")
    p.add_argument("--radius", type=positive(), default=DEFAULT_RADIUS,
                   help=f"half-width of the flow grid in px per dt, centred on zero (default {DEFAULT_RADIUS:g})")
    p.add_argument("--grid-step", type=positive(), default=DEFAULT_GRID_STEP,
                   help=f"spacing of the flow grid in px per dt (default {DEFAULT_GRID_STEP:g})")
    p.add_argument("--arrow-spacing", type=positive(), default=DEFAULT_ARROW_SPACING,
                   help=f"spacing of the gradient arrows in px per dt (default {DEFAULT_ARROW_SPACING:g})")
    p.add_argument("--wrong-flow", type=finite, nargs=2, default=None, metavar=("U", "V"),
                   help="flow of the 'wrong' insets in px per dt (default: the true flow + "
                        f"({DEFAULT_WRONG_OFFSET[0]:g}, {DEFAULT_WRONG_OFFSET[1]:g}))")
    p.add_argument("--seed", type=int, default=0, help="random seed of the simulation (default 0)")
    p.add_argument("-o", "--output", default=".",
                   help="folder for landscape_SCENE.png and .npz, or the .png (or .npz) path, the other "
                        "written beside it (default: the current folder)")
    add_force_option(p)
    p.set_defaults(func=_cmd_landscape)

    p = sub.add_parser("study", help="the tau x dt study of the paper's Table 2 on a scene set",
                       description="Estimate flow on every scene at every tau x dt, all at one t0, and write "
                                   "the mean AEE (px per dt and px/s) as CSV, Markdown and PNG, stating cell by "
                                   "cell whether the paper's trend (error growing with tau and with dt) holds.")
    p.add_argument("--scenes", nargs="+", default=[TRANSLATING], metavar="SCENE",
                   help=f"scene sets ({TRANSLATING}: the catalogue's translating scenes; {', '.join(SCENE_SETS)}), "
                        f"bundled names or TOML files (default {TRANSLATING})")
    p.add_argument("--method", default="surface_matching", metavar="SPEC",
                   help="method as [LABEL=]METHOD[:VARIANT][,KEY=VALUE]... (default surface_matching, dense, "
                        "at its defaults)")
    p.add_argument("--noise", choices=list(NOISE_SETTINGS), default="none",
                   help="noise setting of the simulations (default none)")
    p.add_argument("--taus", type=positive(), nargs="+", default=[t * 1e3 for t in STUDY_TAUS], metavar="MS",
                   help=f"windows tau in ms (default {' '.join(f'{t * 1e3:g}' for t in STUDY_TAUS)})")
    p.add_argument("--dts", type=positive(), nargs="+", default=[d * 1e3 for d in STUDY_DTS], metavar="MS",
                   help=f"shifts dt in ms (default {' '.join(f'{d * 1e3:g}' for d in STUDY_DTS)})")
    p.add_argument("--t0", type=finite, default=STUDY_T0,
                   help=f"reference time of every cell in s (default {STUDY_T0})")
    p.add_argument("--seed", type=int, default=0, help="random seed of every simulation (default 0)")
    p.add_argument("-o", "--output", default=".",
                   help="folder for study.csv, study.md and study.png, or one of those paths (.csv, .md or "
                        ".png), the others written beside it with the same stem (default: the current folder)")
    add_force_option(p)
    p.set_defaults(func=_cmd_study)


@contextmanager
def _progress(label: str) -> Iterator[Callable[[int, int, str], None]]:
    """A tqdm bar over steps, on stderr and only on a terminal; yields ``update(done, total, what)``."""
    from tqdm import tqdm

    with tqdm(desc=label, disable=None, leave=False, dynamic_ncols=True) as bar:
        def update(done: int, total: int, what: str) -> None:
            bar.total = total
            bar.set_postfix_str(what, refresh=False)
            bar.update(done - bar.n)

        yield update


def _outputs(output: str, stem: str, suffixes: tuple[str, ...], force: bool) -> list[Path]:
    """The paths of ``stem + suffix`` in the folder ``output``, or beside the file ``output``; all checked."""
    from tsmsim.io import check_output

    path = Path(output)
    if path.is_dir() or not path.suffix:
        path.mkdir(parents=True, exist_ok=True)
        paths = [path / f"{stem}{suffix}" for suffix in suffixes]
    elif path.suffix.lower() in suffixes:
        paths = [path.with_suffix(suffix) for suffix in suffixes]
    else:
        raise ValueError(f"-o {output}: expected a folder or a file ending in {', '.join(suffixes)}")
    return [check_output(p, force=force, suffixes=(p.suffix,)) for p in paths]


def _cmd_landscape(args: argparse.Namespace) -> int:
    from tsmsim.experiments.cases import simulate_case
    from tsmsim.experiments.landscape import LANDSCAPE_LOSSES, compute_landscapes, write_landscape
    from tsmsim.scene import load_scene

    window = window_of(args)
    scene = load_scene(args.scene)
    png, npz = _outputs(args.output, f"landscape_{scene.name}", (".png", ".npz"), args.force)
    start = time.perf_counter()
    with _progress("landscape") as progress:
        progress(0, 5, "simulating")
        case = simulate_case(scene, window, seed=args.seed)
        result = compute_landscapes(case, variant=args.variant, radius=args.radius, step=args.grid_step,
                                    arrow_spacing=args.arrow_spacing, wrong_flow=args.wrong_flow,
                                    progress=lambda done, total, what: progress(done + 1, total + 1, what))
    n = len(result.u)
    print(f"scene {scene.name}: {len(case.events.t):,} events up to {window.end:g} s; true flow "
          f"({result.truth[0]:.3f}, {result.truth[1]:.3f}) px per dt; {n} x {n} flows in "
          f"{time.perf_counter() - start:.1f} s")
    for name in LANDSCAPE_LOSSES:
        best = result.argmin(name)
        label = name if name == "variance" else f"{name} ({result.variant})"
        print(f"{label}: grid minimum ({best[0]:.2f}, {best[1]:.2f}) px per dt, "
              f"{float(((best - result.truth) ** 2).sum() ** 0.5):.3f} from the truth; "
              f"{result.local_minima[name]} strict local minima")
    for path in write_landscape(result, png, npz):
        print(f"wrote {path}")
    return 0


def _cmd_study(args: argparse.Namespace) -> int:
    from tsmsim.experiments.study import MEAN, UNITS, run_study, trend_summary, write_study

    paths = _outputs(args.output, "study", (".csv", ".md", ".png"), args.force)
    start = time.perf_counter()
    with _progress("study") as progress:
        study = run_study(args.scenes, args.method, taus=[t / 1e3 for t in args.taus],
                          dts=[d / 1e3 for d in args.dts], t0=args.t0, noise=args.noise, seed=args.seed,
                          progress=progress)
    print(f"{len(study.rows) - len(study.taus) * len(study.dts)} estimates ({len(study.scenes)} scenes x "
          f"{len(study.taus)} tau x {len(study.dts)} dt) in {time.perf_counter() - start:.1f} s")
    for unit in UNITS:
        print(f"trend of the mean AEE {trend_summary(study, MEAN, unit)}")
    for path in write_study(study, *paths):
        print(f"wrote {path}")
    return 0
