"""The measured-results report: every method and variant on a scene set, noise-free and noisy, as Markdown.

:func:`build_report` runs :func:`tsmsim.experiments.comparison.compare_methods`
(the function behind ``benchmarks/bench_compare.py``) on a scene set under
each noise setting, with every method of :data:`REPORT_METHODS` as its own
rows and the frame TV-L1 reference, draws the loss landscapes of a few
translating scenes (:mod:`tsmsim.experiments.landscape`) and a montage of
the flow fields of each catalogue scene (:func:`flow_montage`), derives its
statements from the rows (:func:`statements`), and writes into one folder
(:func:`report_paths`):

- ``results.md``: the whole document (:func:`results_markdown`): how it was
  made, the summary, the per-scene table of the default against the paper's
  surfaces, the variance and frame TV-L1, where the default loses to the
  variance, the generated statements, the figures;
- ``comparison.md``: every case, every method, every metric (:func:`~tsmsim.experiments.comparison.to_markdown`);
- ``report.json``: the rows, the landscapes' minima and the statements, for tooling and tests;
- ``images/landscape_<scene>.png`` and ``.npz``, ``images/flow_<scene>.png``.

Everything but the wall times is a function of the inputs and the seed:
the times are only in the ``ms`` column of ``comparison.md``, the
``milliseconds`` of ``report.json`` and the last section of ``results.md``
(:data:`TIMES_HEADING`), so two runs give the same ``results.md`` up to
that heading. The roles of :data:`ROLES` (the dense solver's default
surface matching, the paper's masked surfaces, the losses' default surfaces,
the bilinear variance) are found among the methods by what they run
(:func:`method_roles`), not by their labels; the landscapes are those of the
losses' default surfaces, with the paper's masked loss's minima beside them.

Units: AEE and outliers' thresholds in px per dt, angular errors in degrees,
times in ms (seconds for whole runs).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import platform
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from estimator import (DEFAULT_DENSE_VARIANT, DEFAULT_SURFACE_VARIANT, SURFACE_VARIANTS, Window, loss_landscape,
                       make_loss)
from estimator.splat import DEFAULT_SPLAT
from tsmsim.executor import default_workers, run_tasks
from tsmsim.experiments.cases import DEFAULT_T0, AccuracyCase, noise_setting, simulate_case
from tsmsim.experiments.comparison import (
    ALL_NOISE,
    FRAME_TVL1,
    MethodSpec,
    Row,
    compare_methods,
    method_spec,
    summarize,
    to_markdown,
    wins,
)
from tsmsim.experiments.landscape import (
    DEFAULT_GRID_STEP,
    DEFAULT_RADIUS,
    compute_landscapes,
    strict_local_minima,
    write_landscape,
)
from tsmsim.experiments.scene_sets import CATALOGUE_ORDER, scene_set as named_scene_set
from tsmsim.io import write_atomically
from tsmsim.scene import Scene, load_scene, scene_from_stored, texture_manifest

__all__ = [
    "IMAGES",
    "REPORT_FILES",
    "REPORT_LANDSCAPE_SCENES",
    "REPORT_METHODS",
    "REPORT_NOISE",
    "REPORT_SCENE_SET",
    "ROLES",
    "TIMES_HEADING",
    "LandscapeSummary",
    "Report",
    "Statement",
    "build_report",
    "default_flow_scenes",
    "flow_montage",
    "method_roles",
    "report_paths",
    "report_scenes",
    "results_markdown",
    "statements",
]

REPORT_SCENE_SET = "catalogue_and_own"
"""The default scene set: the catalogue plus the project's own held-out scenes."""

REPORT_NOISE = ("none", "realistic")
"""The default noise settings: noise-free and :meth:`tsmsim.sensor.SensorConfig.realistic`."""

REPORT_METHODS = tuple(method_spec(text) for text in (
    *(f"surface_matching:{v}" for v in (DEFAULT_DENSE_VARIANT, *(v for v in SURFACE_VARIANTS
                                                                    if v != DEFAULT_DENSE_VARIANT))),
    "variance", "variance,splat=gaussian", "reconstruction"))
"""The default methods, dense: every surface-matching variant (the dense solver's default first), the variance
with its default bilinear splat and with the Gaussian splat, and the Reconstruction baseline (Bardow et al.;
some 25 s of CPU per 346 x 260 case on a 2-core machine); labelled by their :func:`method_spec` text."""

REPORT_LANDSCAPE_SCENES = ("rectangle", "checkerboard", "brick", "grass")
"""The translating scenes whose landscapes the report draws: the paper's sequences."""

ROLES = ("default", "paper", "loss_default", "variance", "reconstruction")
"""The methods the per-scene table and the statements single out (:func:`method_roles`)."""

REPORT_FILES = ("results.md", "comparison.md", "report.json")
"""The report's files in its folder, besides the images."""

IMAGES = "images"
"""The report's subfolder of figures."""

TIMES_HEADING = "## Run times (they vary from run to run)"
"""The last section of ``results.md``: the only one that differs between two runs."""

_MIN_PANEL_WIDTH = 240  # px: smaller frames are enlarged by a whole factor in a flow montage
_TITLE_HEIGHT = 18  # px above each panel of a flow montage
_GAP = 6  # px between its panels
_FONT_SCALE = 0.4


@dataclass(frozen=True)
class LandscapeSummary:
    """What the report keeps of one scene's landscapes (:func:`tsmsim.experiments.landscape.compute_landscapes`).

    Attributes
    ----------
    scene : str
        Scene name.
    truth : tuple of float
        Its one true flow ``(u, v)``, px per dt.
    local_minima : dict of str to int
        Strict local minima of each grid, by label: ``"variance"``, ``"surface_matching:<default variant>"``
        and ``"surface_matching:paper"`` (the paper's masked surfaces).
    argmin : dict of str to tuple of float
        Each grid's lowest flow ``(u, v)``, px per dt.
    png, npz : str
        The figure and the grids, relative to the report's folder.
    seconds : float
        Wall time of the landscapes, s.
    """

    scene: str
    truth: tuple[float, float]
    local_minima: dict[str, int]
    argmin: dict[str, tuple[float, float]]
    png: str
    npz: str
    seconds: float


@dataclass(frozen=True)
class Statement:
    """One sentence of the report, computed from the rows and landscapes.

    Attributes
    ----------
    key : str
        A stable name (``"default_beats_variance[none]"``, ...).
    text : str
        The sentence, Markdown.
    holds : bool or None
        For a claim, whether it holds on this run; None for a measured fact.
    values : dict
        The numbers the sentence states.
    """

    key: str
    text: str
    holds: bool | None
    values: dict


@dataclass(frozen=True, eq=False)
class Report:
    """A built report: its inputs, rows, landscapes, statements and files.

    Attributes
    ----------
    rows : list of Row
        Of :func:`~tsmsim.experiments.comparison.compare_methods`, the :data:`FRAME_TVL1` rows included.
    methods : tuple of MethodSpec
        The methods compared.
    roles : dict of str to str
        Label of each role of :data:`ROLES` found among them (:func:`method_roles`).
    scene_set : str or None
        The scene set run whole, or None for scenes chosen by name.
    scenes : tuple of str
        The scenes run, in order.
    noise : tuple of str
        The noise settings.
    window : estimator.Window
        The estimation window, seconds.
    seed : int
        Seed of every simulation.
    command : str or None
        The command that made it, as the document quotes it.
    landscapes : tuple of LandscapeSummary
    flow_figures : tuple of str
        The flow montages, relative to the folder.
    statements : tuple of Statement
    seconds : float
        Wall time of the whole build, s.
    paths : tuple of pathlib.Path
        Every file written.
    """

    rows: list[Row]
    methods: tuple[MethodSpec, ...]
    roles: dict[str, str]
    scene_set: str | None
    scenes: tuple[str, ...]
    noise: tuple[str, ...]
    window: Window
    seed: int
    command: str | None
    landscapes: tuple[LandscapeSummary, ...]
    flow_figures: tuple[str, ...]
    statements: tuple[Statement, ...]
    seconds: float
    paths: tuple[Path, ...]


def method_roles(methods: Iterable) -> dict[str, str]:
    """The label of each role of :data:`ROLES` among ``methods`` (the first that plays it; absent roles left out).

    ``"default"``: dense surface matching at the dense solver's default variant
    (:data:`estimator.DEFAULT_DENSE_VARIANT`) and no other option; ``"paper"``: the same with
    ``variant="paper"``; ``"loss_default"``: the same with the losses' default
    (:data:`estimator.DEFAULT_SURFACE_VARIANT`); ``"variance"``: the dense variance with no option but
    the default splat; ``"reconstruction"``: the Reconstruction baseline with no option. One method can
    play several roles (today the default is the paper's).
    """
    roles: dict[str, str] = {}
    for spec in (MethodSpec(*m) for m in methods):
        played = set()
        if spec.dense and spec.method == "surface_matching" and set(spec.options) <= {"variant"}:
            variant = spec.options.get("variant", DEFAULT_DENSE_VARIANT)
            played = {role for role, name in (("default", DEFAULT_DENSE_VARIANT), ("paper", "paper"),
                                              ("loss_default", DEFAULT_SURFACE_VARIANT)) if variant == name}
        elif spec.dense and spec.method == "variance" and spec.options in ({}, {"splat": DEFAULT_SPLAT}):
            played = {"variance"}
        elif spec.dense and spec.method == "reconstruction" and not spec.options:
            played = {"reconstruction"}
        for role in played:
            roles.setdefault(role, spec.label)
    return {role: roles[role] for role in ROLES if role in roles}


def report_scenes(scene_set: str = REPORT_SCENE_SET, scenes: Iterable[str | Scene] | None = None) -> list[Scene]:
    """The scenes of a report: all of ``scene_set``, or ``scenes``.

    Each of ``scenes`` is a scene object, a catalogue name or TOML file (:func:`tsmsim.scene.load_scene`),
    or else a name of the set (the set is built only then); the first of each scene name is kept.
    """
    if scenes is None:
        return named_scene_set(scene_set)
    members: dict[str, Scene] = {}
    found: dict[str, Scene] = {}
    for item in scenes:
        if isinstance(item, Scene):
            scene = item
        else:
            try:
                scene = load_scene(item)
            except ValueError as err:
                members = members or {s.name: s for s in named_scene_set(scene_set)}
                if item not in members:
                    raise ValueError(f"scene {item!r} is not in the set {scene_set!r} ({', '.join(members)}), "
                                     f"and {err}") from None
                scene = members[item]
        found.setdefault(scene.name, scene)
    return list(found.values())


def default_flow_scenes(scenes: Iterable[str]) -> list[str]:
    """The scenes among ``scenes`` (names) whose flow fields a report draws by default: the catalogue's."""
    return [name for name in scenes if name in CATALOGUE_ORDER]


def report_paths(output_dir: str | os.PathLike, landscape_scenes: Iterable[str] = (),
                 flow_scenes: Iterable[str] = ()) -> list[Path]:
    """Every file :func:`build_report` writes into ``output_dir`` for these scene names (check them first)."""
    folder = Path(output_dir)
    images = folder / IMAGES
    return [*(folder / name for name in REPORT_FILES),
            *(images / f"landscape_{name}{suffix}" for name in landscape_scenes for suffix in (".png", ".npz")),
            *(images / f"flow_{name}.png" for name in flow_scenes)]


def flow_montage(panels: Sequence[Sequence[tuple[str, np.ndarray | None]]], masks: Sequence[np.ndarray], *,
                 max_magnitude: float) -> np.ndarray:
    """Flow fields in a grid of titled panels, with one colour wheel and "grey: no data" at the right.

    Parameters
    ----------
    panels : sequence of sequences of (str, (H, W, 2) array or None)
        Rows of ``(title, flow)``, flows in px per dt; a None flow leaves its panel white.
    masks : sequence of (H, W) bool
        The pixels with data of each row; the others are grey (:data:`estimator.vis.NO_DATA_COLOR`).
    max_magnitude : float
        Magnitude at the wheel's rim, px per dt, the same for every panel (longer flows are darker).

    Returns
    -------
    (H', W', 3) uint8
        RGB (:func:`estimator.vis.flow_image_with_legend` of the panels together, titles above each);
        frames narrower than 240 px are enlarged by a whole factor (nearest pixel) to make room for the titles.
    """
    import cv2

    from estimator.vis import flow_image_with_legend

    zoom = max(1, math.ceil(_MIN_PANEL_WIDTH / np.asarray(masks[0]).shape[1]))
    masks = [np.asarray(m).repeat(zoom, 0).repeat(zoom, 1) for m in masks]
    panels = [[(title, None if f is None else np.asarray(f).repeat(zoom, 0).repeat(zoom, 1)) for title, f in row]
              for row in panels]
    h, w = masks[0].shape
    n_rows, n_cols = len(panels), max(len(row) for row in panels)
    cell_h, cell_w = _TITLE_HEIGHT + h + _GAP, w + _GAP
    flow = np.full((n_rows * cell_h - _GAP, n_cols * cell_w - _GAP, 2), np.nan)
    mask = np.zeros(flow.shape[:2], bool)
    inside = np.zeros(flow.shape[:2], bool)
    for r, (row, row_mask) in enumerate(zip(panels, masks)):
        for c, (_, field) in enumerate(row):
            top, left = r * cell_h + _TITLE_HEIGHT, c * cell_w
            if field is not None:
                flow[top:top + h, left:left + w] = field
                mask[top:top + h, left:left + w] = row_mask
                inside[top:top + h, left:left + w] = True
    image = flow_image_with_legend(flow, mask, max_magnitude=max_magnitude)
    image[:inside.shape[0], :inside.shape[1]][~inside] = 255
    for r, row in enumerate(panels):
        for c, (title, _) in enumerate(row):
            cv2.putText(image, title, (c * cell_w + 2, r * cell_h + _TITLE_HEIGHT - 5), cv2.FONT_HERSHEY_SIMPLEX,
                        _FONT_SCALE, (0, 0, 0), 1, cv2.LINE_AA)
    return image


class _FlowKeeper:
    """Keeps the flows of the montages' scenes and labels as :func:`compare_methods` scores them."""

    def __init__(self, scenes: Iterable[str], labels: Sequence[str]):
        self.scenes, self.labels = set(scenes), list(labels)
        self.flows: dict[tuple[str, str], dict[str, tuple[np.ndarray, float]]] = {}
        self.truths: dict[tuple[str, str], tuple[np.ndarray, np.ndarray]] = {}

    def __call__(self, case: AccuracyCase, row: Row, flow: np.ndarray) -> None:
        if case.scene in self.scenes and row.label in self.labels:
            key = (case.scene, case.noise)
            self.truths[key] = (case.truth.astype(np.float32), case.mask)
            self.flows.setdefault(key, {})[row.label] = (flow.astype(np.float32), row.aee)

    def update(self, other: _FlowKeeper) -> None:
        """Add the flows and truths ``other`` kept (of other scenes)."""
        self.flows.update(other.flows)
        self.truths.update(other.truths)

    def montage(self, scene: str, noise: Sequence[str]) -> np.ndarray:
        panels, masks, largest = [], [], 0.0
        for setting in noise:
            truth, mask = self.truths[(scene, setting)]
            flows = self.flows[(scene, setting)]
            panels.append([(f"true flow, noise {setting}", truth),
                           *((f"{label}: AEE {flows[label][1]:.4f}", flows[label][0]) for label in self.labels)])
            masks.append(mask)
            if mask.any():
                largest = max(largest, float(np.hypot(truth[mask, 0], truth[mask, 1]).max()))
        return flow_montage(panels, masks, max_magnitude=largest if largest > 0 else 1.0)


def _portable(scene: Scene) -> tuple[str, list[dict], str, str]:
    """What a worker rebuilds ``scene`` from: its source text, file textures, name and description."""
    if scene.source is None:
        raise ValueError(f"scene {scene.name!r} has no source text (it was built in Python, not from TOML or a "
                         "dict), so it cannot be sent to a worker; expected workers=1 and no scheduler for it")
    return scene.source, texture_manifest(scene), scene.name, scene.description


def _rebuilt(state: tuple[str, list[dict], str, str]) -> Scene:
    text, textures, name, description = state
    scene = scene_from_stored(text, source=f"scene {name!r}", textures=textures)
    return dataclasses.replace(scene, name=name, description=description)


class _SceneTask:
    """A task of the report about one scene; it pickles the scene as :func:`_portable` (scenes hold closures,
    which pickle refuses), so that a worker process computes on the very same scene."""

    scene: Scene
    numba_threads: int | None

    def __getstate__(self) -> dict:
        return {**self.__dict__, "scene": _portable(self.scene)}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state, scene=_rebuilt(state["scene"]))

    def set_numba_threads(self) -> None:
        """Run numba on :attr:`numba_threads` in this worker (None: leave it as it is)."""
        if self.numba_threads is not None:
            import numba

            numba.set_num_threads(max(1, min(self.numba_threads, numba.config.NUMBA_NUM_THREADS)))


@dataclass(frozen=True, eq=False)
class _LandscapeTask(_SceneTask):
    """Both landscapes of a scene and the paper's masked grid: ``(Landscapes, grids by label, seconds)``."""

    scene: Scene
    window: Window
    seed: int
    radius: float
    step: float
    numba_threads: int | None

    def run(self) -> tuple[Any, dict[str, np.ndarray], float]:
        self.set_numba_threads()
        start = time.perf_counter()
        case = simulate_case(self.scene, self.window, seed=self.seed)
        result = compute_landscapes(case, variant=DEFAULT_SURFACE_VARIANT, radius=self.radius, step=self.step)
        grids = {"variance": result.grids["variance"],
                 f"surface_matching:{DEFAULT_SURFACE_VARIANT}": result.grids["surface_matching"]}
        if DEFAULT_SURFACE_VARIANT != "paper":
            paper = make_loss("surface_matching", case.events, case.events.shape, self.window, variant="paper")
            grids["surface_matching:paper"] = loss_landscape(paper, result.u, result.v)
        return result, grids, time.perf_counter() - start


@dataclass(frozen=True, eq=False)
class _RowsTask(_SceneTask):
    """Every method's rows of a scene under every noise setting, and the flows of the montages' labels."""

    scene: Scene
    methods: tuple[MethodSpec, ...]
    noise: tuple[str, ...]
    window: Window
    seed: int
    drawn: tuple[str, ...]
    labels: tuple[str, ...]
    numba_threads: int | None

    def run(self) -> tuple[list[Row], _FlowKeeper]:
        self.set_numba_threads()
        keeper = _FlowKeeper(self.drawn, self.labels)
        rows = compare_methods([self.scene], self.methods, noise=self.noise, window=self.window, seed=self.seed,
                               on_flow=keeper)
        return rows, keeper


def _run_task(task: _LandscapeTask | _RowsTask) -> Any:
    return task.run()


def _landscape_summary(scene: str, result: Any, grids: dict[str, np.ndarray], seconds: float,
                       folder: Path) -> LandscapeSummary:
    """Write the landscapes of ``scene`` to ``folder/images``; what the report keeps of them."""
    png, npz = report_paths(folder, [scene])[len(REPORT_FILES):]
    write_landscape(result, png, npz)
    argmin = {}
    for label, grid in grids.items():
        j, i = np.unravel_index(np.argmin(grid), grid.shape)
        argmin[label] = (float(result.u[i]), float(result.v[j]))
    return LandscapeSummary(scene, (float(result.truth[0]), float(result.truth[1])),
                            {label: strict_local_minima(grid) for label, grid in grids.items()}, argmin,
                            png.relative_to(folder).as_posix(), npz.relative_to(folder).as_posix(), seconds)


def build_report(output_dir: str | os.PathLike, *, scene_set: str = REPORT_SCENE_SET,
                 scenes: Iterable[str | Scene] | None = None, noise: Iterable[str] = REPORT_NOISE,
                 methods: Iterable = REPORT_METHODS, landscape_scenes: Iterable[str | Scene] = REPORT_LANDSCAPE_SCENES,
                 flow_scenes: Iterable[str] | None = None, window: Window = Window(DEFAULT_T0), seed: int = 0,
                 radius: float = DEFAULT_RADIUS, step: float = DEFAULT_GRID_STEP, command: str | None = None,
                 progress: Callable[[int, int, str], None] | None = None, workers: int | None = 1,
                 scheduler: str | None = None) -> Report:
    """Run the comparison and the landscapes, and write the report into ``output_dir`` (replacing its files).

    Parameters
    ----------
    output_dir : path-like
        The report's folder, created if missing (with ``images/``); check :func:`report_paths` first
        with :func:`tsmsim.io.check_output`.
    scene_set : str
        A key of :data:`~tsmsim.experiments.scene_sets.SCENE_SETS` (default :data:`REPORT_SCENE_SET`).
    scenes : iterable of str or Scene, optional
        Run these instead of the whole set (:func:`report_scenes`).
    noise : iterable of str
        Noise settings (keys of :data:`~tsmsim.experiments.cases.NOISE_SETTINGS`; default :data:`REPORT_NOISE`).
    methods : iterable of MethodSpec
        The methods, each its own rows (default :data:`REPORT_METHODS`).
    landscape_scenes : iterable of str or Scene
        Translating scenes whose landscapes to draw (default :data:`REPORT_LANDSCAPE_SCENES`), noise-free.
    flow_scenes : iterable of str, optional
        Scenes of the run whose flow fields to draw (default: its catalogue scenes).
    window : estimator.Window
        The estimation window, seconds (default ``t0`` = 50 ms, tau = 50 ms, dt = 5 ms).
    seed : int
        Seed of every simulation.
    radius, step : float
        The landscapes' flow grid, px per dt (:func:`tsmsim.experiments.landscape.flow_grid`).
    command : str, optional
        The command to quote as the way to remake the report.
    progress : callable, optional
        Called as ``progress(done, total, what)`` after each estimate and landscape (with several
        workers, a scene's estimates together when the scene is done).
    workers : int or None
        Local worker processes (None: one per CPU); 1 (the default) runs in this process. The
        independent tasks, each landscape scene and each scene's methods under every noise
        setting, run on :func:`tsmsim.executor.run_tasks`; with ``N > 1`` each worker runs numba
        on ``CPUs // N`` threads. Every table, figure and statement is the same whatever
        ``workers`` and ``scheduler`` are; only the wall times differ.
    scheduler : str or None
        Address of a Dask distributed scheduler to run the tasks on instead.

    Returns
    -------
    Report

    Raises
    ------
    ValueError
        An unknown scene, noise setting or method, a flow scene not in the run, a scene built in Python
        (without source text) with several workers or a scheduler, a landscape scene that does not
        translate as one flow; raised before any work, except the last (the landscapes run first).
    """
    start = time.perf_counter()
    folder = Path(output_dir)
    specs = tuple(MethodSpec(*m) for m in methods)
    roles = method_roles(specs)
    noise = tuple(noise_setting(n).name for n in noise)
    run = report_scenes(scene_set, scenes)
    names = [scene.name for scene in run]
    drawn = default_flow_scenes(names) if flow_scenes is None else list(dict.fromkeys(flow_scenes))
    missing = [name for name in drawn if name not in names]
    if missing:
        raise ValueError(f"flow scenes {', '.join(missing)} are not among the report's scenes ({', '.join(names)})")
    translating = [s if isinstance(s, Scene) else load_scene(s) for s in landscape_scenes]
    threads = None
    if scheduler is not None or workers != 1:
        for scene in [*translating, *run]:
            _portable(scene)  # refuse a scene that cannot reach a worker before any work
        if scheduler is None:
            threads = max(1, default_workers() // (default_workers() if workers is None else workers))
    total = len(run) * len(noise) * (len(specs) + 1) + len(translating)
    done = 0

    def advance(what: str) -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, total, what)

    (folder / IMAGES).mkdir(parents=True, exist_ok=True)
    labels = tuple(_role_labels(roles))
    tasks = [*(_LandscapeTask(scene, window, seed, radius, step, threads) for scene in translating),
             *(_RowsTask(scene, specs, noise, window, seed, tuple(drawn), labels, threads) for scene in run)]
    summaries: dict[int, LandscapeSummary] = {}
    scene_rows: dict[int, list[Row]] = {}
    keeper = _FlowKeeper(drawn, labels)
    # As they finish, for the progress; the report is put together in the tasks' order.
    for index, result in run_tasks(_run_task, tasks, workers=workers, scheduler=scheduler, ordered=False):
        if isinstance(tasks[index], _LandscapeTask):
            summaries[index] = _landscape_summary(tasks[index].scene.name, *result, folder)
            advance(f"landscape {tasks[index].scene.name}")
        else:
            scene_rows[index], kept = result
            keeper.update(kept)
            for row in scene_rows[index]:
                advance(f"{row.scene} {row.noise} {row.label}")
    landscapes = [summaries[i] for i in sorted(summaries)]
    rows = [row for i in sorted(scene_rows) for row in scene_rows[i]]
    from tsmsim.vis import save_png

    flow_paths = report_paths(folder, flow_scenes=drawn)[len(REPORT_FILES):]
    paths = [save_png(path, keeper.montage(name, noise)) for name, path in zip(drawn, flow_paths)]
    report = Report(rows, specs, roles, scene_set if scenes is None else None, tuple(names), noise, window, seed,
                    command, tuple(landscapes), tuple(p.relative_to(folder).as_posix() for p in paths),
                    statements(rows, specs, landscapes), time.perf_counter() - start, ())
    results, comparison, raw = report_paths(folder)
    written = [write_atomically(comparison, _comparison_markdown(report).encode("utf-8")),
               write_atomically(raw, _report_json(report).encode("utf-8")),
               write_atomically(results, results_markdown(report).encode("utf-8"))]
    landscape_paths = [folder / name for s in landscapes for name in (s.png, s.npz)]
    return dataclasses.replace(report, paths=(*written, *landscape_paths, *paths))


# -- statements ------------------------------------------------------------------------------------------------


def _aee(rows: list[Row], label: str, noise: str | None = None) -> dict[tuple[str, str], float]:
    return {(r.scene, r.noise): r.aee for r in rows
            if r.label == label and noise in (None, r.noise) and math.isfinite(r.aee)}


def _noises(rows: list[Row]) -> list[str]:
    return list(dict.fromkeys(r.noise for r in rows))


def _scenes_of(rows: list[Row]) -> list[str]:
    return list(dict.fromkeys(r.scene for r in rows))


def _code(label: str) -> str:
    return f"`{label}`"


def _versus(rows: list[Row], label: str, other: str, noise: str | None) -> dict[str, int]:
    """Wins, losses and shared cases of ``label`` against ``other``."""
    mine, theirs = _aee(rows, label, noise), _aee(rows, other, noise)
    return {"wins": wins(rows, label, other, noise=noise), "losses": wins(rows, other, label, noise=noise),
            "cases": len(mine.keys() & theirs.keys())}


def _beats_variance(rows: list[Row], default: str, variance: str) -> list[Statement]:
    out = []
    for noise in [*_noises(rows), ALL_NOISE]:
        selected = None if noise == ALL_NOISE else noise
        v = _versus(rows, default, variance, selected)
        where = "all noise settings" if selected is None else f"noise `{noise}`"
        out.append(Statement(
            f"default_beats_variance[{noise}]",
            f"Dense surface matching ({_code(default)}) beats the variance ({_code(variance)}) in most cases "
            f"({where}): it is better in {v['wins']} of {v['cases']} and worse in {v['losses']}.",
            2 * v["wins"] > v["cases"], v))
    return out


def _variance_scenes(rows: list[Row], default: str, variance: str) -> Statement:
    noises = _noises(rows)
    mine, theirs = _aee(rows, default), _aee(rows, variance)
    scenes = [s for s in _scenes_of(rows)
              if all((s, n) in mine and (s, n) in theirs and theirs[(s, n)] < mine[(s, n)] for n in noises)]
    listed = ", ".join(scenes) if scenes else "none"
    return Statement("variance_wins_every_noise",
                     f"The variance beats the default under every noise setting on {len(scenes)} of "
                     f"{len(_scenes_of(rows))} scenes: {listed}.", None, {"scenes": scenes})


def _reconstruction_scenes(rows: list[Row], default: str, reconstruction: str) -> Statement:
    mine, theirs = _aee(rows, default), _aee(rows, reconstruction)
    cases = sorted(c for c in mine.keys() & theirs.keys())
    better = [c for c in cases if theirs[c] < mine[c]]
    listed = ", ".join(f"{s} ({n})" for s, n in better) or "none"
    return Statement("reconstruction_beats_default",
                     f"Reconstruction (Bardow et al.) beats the default in {len(better)} of {len(cases)} cases: "
                     f"{listed}.", None, {"cases": [list(c) for c in better]})


def _against_reference(rows: list[Row], default: str, reference: str) -> list[Statement]:
    summary = {(s.label, s.noise): s for s in summarize(rows, reference)}
    ratios = {n: summary[(default, n)].median_ratio_to_reference for n in [*_noises(rows), ALL_NOISE]}
    per_noise = ", ".join(f"{n}: {r:.2f}" for n, r in ratios.items() if n != ALL_NOISE)
    within = Statement("default_within_2x_reference",
                       f"At the median over the cases the default's error is {ratios[ALL_NOISE]:.2f} times frame "
                       f"TV-L1's ({per_noise}); the goal was within 2 times.", ratios[ALL_NOISE] <= 2,
                       {"median_ratio": ratios})
    mine, theirs = _aee(rows, default), _aee(rows, reference)
    better = [c for c in mine if c in theirs and mine[c] < theirs[c]]
    beaten = Statement("default_beats_reference",
                       f"The default beats frame TV-L1 in {len(better)} of {len(mine.keys() & theirs.keys())} "
                       f"cases: {', '.join(f'{s} ({n})' for s, n in better) or 'none'}.", None,
                       {"cases": [list(c) for c in better]})
    return [within, beaten]


def _lowest_median(rows: list[Row], methods: Sequence[MethodSpec], default: str) -> Statement | None:
    variants = [s.label for s in methods if s.method == "surface_matching" and s.dense]
    if len(variants) < 2:
        return None
    medians = {s.label: s.median_aee for s in summarize(rows) if s.noise == ALL_NOISE and s.label in variants}
    best = min(medians, key=lambda label: (medians[label], variants.index(label)))
    others = ", ".join(f"{_code(label)} {medians[label]:.4f}" for label in variants if label != default)
    return Statement("default_lowest_median",
                     f"The default has the lowest median AEE of the {len(variants)} surface-matching variants over "
                     f"all cases: {medians[default]:.4f} px per dt (the others: {others}).", best == default,
                     {"median_aee": medians, "lowest": best})


def _versus_variant(rows: list[Row], default: str, role: str, other: str) -> Statement:
    v = _versus(rows, default, other, None)
    what = {"paper": "the paper's masked surfaces", "loss_default": "the losses' default surfaces"}[role]
    return Statement(f"default_beats[{role}]",
                     f"The default ({_code(default)}) beats {what} ({_code(other)}) in {v['wins']} of "
                     f"{v['cases']} cases and is worse in {v['losses']}.", None, v)


def _noise_effect(rows: list[Row], labels: Sequence[str]) -> Statement | None:
    noises = _noises(rows)
    if "none" not in noises or len(noises) < 2:
        return None
    medians = {(s.label, s.noise): s.median_aee for s in summarize(rows)}
    noisy = [n for n in noises if n != "none"]
    parts = [f"{_code(label)} " + ", ".join(f"{medians[(label, 'none')]:.4f} to {medians[(label, n)]:.4f} ({n})"
                                            for n in noisy) for label in labels]
    return Statement("noise_effect", "Noise moves the median AEE (noise-free to noisy, px per dt): "
                     + "; ".join(parts) + ".", None,
                     {label: {n: medians[(label, n)] for n in noises} for label in labels})


def _role_labels(roles: dict[str, str]) -> list[str]:
    """The labels of the roles, in the order of :data:`ROLES`, each once."""
    return list(dict.fromkeys(roles[role] for role in ROLES if role in roles))


def _landscape_statements(landscapes: Sequence[LandscapeSummary]) -> list[Statement]:
    if not landscapes:
        return []
    default = f"surface_matching:{DEFAULT_SURFACE_VARIANT}"

    def counts(label: str) -> str:
        return ", ".join(f"{s.scene} {s.local_minima[label]}" for s in landscapes)

    n = len(landscapes)
    one = sum(s.local_minima[default] == 1 for s in landscapes)
    out = [Statement("landscape_unimodal[loss_default]",
                     f"With the losses' default surfaces ({_code(default)}) the landscape of one global flow has "
                     f"exactly one strict local minimum on {one} of {n} scenes ({counts(default)}; the variance: "
                     f"{counts('variance')}).", one == n,
                     {s.scene: s.local_minima for s in landscapes})]
    if "surface_matching:paper" in landscapes[0].local_minima:
        fewer = sum(s.local_minima["surface_matching:paper"] <= s.local_minima["variance"] for s in landscapes)
        out.append(Statement("landscape_no_more_minima[paper]",
                             f"The paper's masked loss has at most as many strict local minima as the variance on "
                             f"{fewer} of {n} scenes ({counts('surface_matching:paper')}).", fewer == n,
                             {"at_most": fewer, "scenes": n}))
    distances = {s.scene: {label: float(np.hypot(*np.subtract(flow, s.truth))) for label, flow in s.argmin.items()}
                 for s in landscapes}
    worst = {label: max(d[label] for d in distances.values()) for label in landscapes[0].argmin}
    out.append(Statement("landscape_minimum_near_truth",
                         "The grid minimum lies at most this far from the true flow (px per dt, over the "
                         "landscape scenes): " + ", ".join(f"{_code(k)} {v:.2f}" for k, v in worst.items()) + ".",
                         None, {"distance": distances}))
    return out


def statements(rows: list[Row], methods: Iterable, landscapes: Sequence[LandscapeSummary] = (),
               reference: str = FRAME_TVL1) -> tuple[Statement, ...]:
    """The report's statements, computed from its rows and landscapes; those whose methods are absent left out.

    Parameters
    ----------
    rows : list of Row
        Of :func:`~tsmsim.experiments.comparison.compare_methods`.
    methods : iterable of MethodSpec
        Its methods (the roles of :data:`ROLES` are found among them).
    landscapes : sequence of LandscapeSummary
        The report's landscapes.
    reference : str
        Label of the reference rows.

    Returns
    -------
    tuple of Statement
        Claims (``holds`` True or False) and measured facts (``holds`` None).
    """
    specs = [MethodSpec(*m) for m in methods]
    roles = method_roles(specs)
    default, variance = roles.get("default"), roles.get("variance")
    has_reference = any(r.label == reference for r in rows)
    out: list[Statement | None] = []
    if default and variance:
        out += [*_beats_variance(rows, default, variance), _variance_scenes(rows, default, variance)]
    if default and roles.get("reconstruction"):
        out.append(_reconstruction_scenes(rows, default, roles["reconstruction"]))
    if default and has_reference:
        out += _against_reference(rows, default, reference)
    if default:
        out.append(_lowest_median(rows, specs, default))
    for role in ("paper", "loss_default"):
        if default and roles.get(role, default) != default:
            out.append(_versus_variant(rows, default, role, roles[role]))
    out.append(_noise_effect(rows, _role_labels(roles)))
    out += _landscape_statements(landscapes)
    return tuple(s for s in out if s is not None)


# -- documents -------------------------------------------------------------------------------------------------


def _table(header: list[str], lines: list[list[str]], n_text: int) -> str:
    rule = ["---"] * n_text + ["---:"] * (len(header) - n_text)
    return "\n".join("| " + " | ".join(cells) + " |" for cells in [header, rule, *lines])


def _ratio(a: float | None, b: float | None) -> str:
    return f"{a / b:.2f}" if a is not None and b is not None and b > 0 else "-"


def _number(value: float | None) -> str:
    return "-" if value is None else f"{value:.4f}"


_NOISE_TEXT = {"none": "noise-free, `SensorConfig()`",
               "realistic": "`SensorConfig.realistic()` (shot noise, leak, threshold mismatch, refractory period)",
               "realistic+baf": "the realistic sensor's events after `estimator.background_activity_filter`"}


def _versions() -> str:
    from importlib.metadata import version

    import tsmsim

    packages = ", ".join(f"{name} {version(name)}" for name in ("numpy", "numba", "scipy", "scikit-image"))
    return f"tsmsim {tsmsim.__version__}, Python {platform.python_version()}, {packages}"


def _made(report: Report) -> str:
    w = report.window
    how = (f"`{report.command}`" if report.command
           else "`tsmsim.experiments.report.build_report` (no command recorded)")
    scenes = f"the set `{report.scene_set}`" if report.scene_set else "chosen by name"
    methods = _table(["label", "method", "options", "role"],
                     [[_code(s.label), s.method + ("" if s.dense else ", one global flow"),
                       ", ".join(f"{k}={v!r}" for k, v in s.options.items()) or "-",
                       ", ".join(role for role, label in report.roles.items() if label == s.label) or "-"]
                      for s in report.methods], 4)
    return "\n".join([
        "## How it was made", "",
        f"- **Command:** {how}; it calls `tsmsim.experiments.report.build_report`, which runs "
        "`tsmsim.experiments.comparison.compare_methods`.",
        f"- **Scenes ({len(report.scenes)}, {scenes}):** {', '.join(report.scenes)}.",
        "- **Noise:** " + "; ".join(f"`{n}`: {_NOISE_TEXT.get(n, 'a named setting')}" for n in report.noise)
        + ". Every scene is simulated once per sensor; the truth and the mask come from the noise-free signal run.",
        f"- **Window:** t0 = {w.t0 * 1e3:g} ms, tau = {w.tau * 1e3:g} ms, dt = {w.dt * 1e3:g} ms; seed "
        f"{report.seed}.",
        "- **Truth:** `tsmsim.groundtruth.event_flow_truth`, scored over the pixels with events in "
        "`(t0 - tau, t0 + dt]` and valid truth.",
        f"- **Reference:** `{FRAME_TVL1}`, scikit-image's `optical_flow_tvl1` on the rendered noise-free frames "
        "at t0 and t0 + dt: an upper reference, the same in every noise setting.",
        f"- **Software:** {_versions()}.",
        "- **Units:** AEE in px per dt; outliers in % of the scored pixels (error above 0.5 or 3 px per dt and "
        "5 % of the truth); angular error in degrees; times in ms.",
        "", "Methods, each dense unless noted, run through `estimator.estimate_flow(events, shape, window, "
        "method, **options)`:", "", methods])


def _summary(report: Report) -> str:
    lines = [[_code(s.label), s.noise, str(s.n_cases), f"{s.median_aee:.4f}", f"{s.median_ratio_to_reference:.2f}"]
             for s in summarize(report.rows)]
    return "\n".join(["## Summary (median over the cases)", "",
                      _table(["label", "noise", "cases", "median AEE px", f"median AEE / {FRAME_TVL1}"], lines, 2)])


def _statements_section(report: Report) -> str:
    groups = [("The claims that hold", True), ("The claims that do not hold", False), ("Measured", None)]
    parts = ["## What holds and what does not", "",
             "Computed from the rows and landscapes of this run. Why it fails where it fails: "
             "[findings.md](findings.md)."]
    for title, holds in groups:
        chosen = [s.text for s in report.statements if s.holds is holds]
        if chosen:
            parts += ["", f"**{title}:**", "", *(f"- {text}" for text in chosen)]
    return "\n".join(parts)


def _per_scene(report: Report) -> str:
    labels = _role_labels(report.roles)
    has_reference = any(r.label == FRAME_TVL1 for r in report.rows)
    columns = labels + ([FRAME_TVL1] if has_reference else [])
    if not columns:
        return ""
    aee = {label: _aee(report.rows, label) for label in columns}
    default, variance = report.roles.get("default"), report.roles.get("variance")
    ratios = [(default, variance)] if default and variance else []
    ratios += [(default, FRAME_TVL1)] if default and has_reference else []
    header = ["scene", "noise", *(_code(c) for c in columns), *(f"{_code(a)} / {_code(b)}" for a, b in ratios)]
    lines = []
    for scene in _scenes_of(report.rows):
        for noise in report.noise:
            case = (scene, noise)
            lines.append([scene, noise, *(_number(aee[c].get(case)) for c in columns),
                          *(_ratio(aee[a].get(case), aee[b].get(case)) for a, b in ratios)])
    return "\n".join(["## Per scene: the dense default, the paper's and the losses' surfaces, the variance and "
                      "frame TV-L1", "",
                      "AEE in px per dt; the full table of every method and metric is "
                      "[comparison.md](comparison.md).", "", _table(header, lines, 2)])


def _losses(report: Report) -> str:
    default, variance = report.roles.get("default"), report.roles.get("variance")
    if not (default and variance):
        return ""
    mine, theirs = _aee(report.rows, default), _aee(report.rows, variance)
    lost = sorted((c for c in mine if c in theirs and mine[c] > theirs[c]),
                  key=lambda c: (-mine[c] / theirs[c] if theirs[c] > 0 else -math.inf, c))
    counts = []
    for noise in [*report.noise, ALL_NOISE]:
        v = _versus(report.rows, default, variance, None if noise == ALL_NOISE else noise)
        counts.append(f"- noise {noise}: better in {v['wins']} of {v['cases']}, worse in {v['losses']}")
    lines = [[s, n, f"{mine[(s, n)]:.4f}", f"{theirs[(s, n)]:.4f}", f"{mine[(s, n)] - theirs[(s, n)]:+.4f}",
              _ratio(mine[(s, n)], theirs[(s, n)])] for s, n in lost]
    table = _table(["scene", "noise", f"{_code(default)} AEE", f"{_code(variance)} AEE", "difference", "ratio"],
                   lines, 2) if lines else "None."
    return "\n".join(["## The default against the variance", "", *counts, "",
                      "Where the default loses, the largest ratio first:", "", table])


def _wins_section(report: Report) -> str:
    labels = list(dict.fromkeys(r.label for r in report.rows))
    parts = ["## Wins of every method over every other", "",
             "The cell of row a and column b counts the cases where a's AEE is below b's."]
    for noise in [*report.noise, ALL_NOISE]:
        selected = None if noise == ALL_NOISE else noise
        lines = [[_code(a), *("" if a == b else str(wins(report.rows, a, b, noise=selected)) for b in labels)]
                 for a in labels]
        parts += ["", f"Noise {noise}:", "", _table(["wins", *(_code(b) for b in labels)], lines, 1)]
    return "\n".join(parts)


def _figures(report: Report) -> str:
    parts = []
    if report.landscapes:
        default = f"surface_matching:{DEFAULT_SURFACE_VARIANT}"
        labels = list(report.landscapes[0].local_minima)
        lines = [[s.scene, f"({s.truth[0]:.2f}, {s.truth[1]:.2f})",
                  *(f"{s.local_minima[k]} at ({s.argmin[k][0]:.2f}, {s.argmin[k][1]:.2f})" for k in labels)]
                 for s in report.landscapes]
        parts += ["## Loss landscapes of one global flow", "",
                  f"Noise-free, the grid of `tsmsim landscape`; the figures draw the variance and {_code(default)}. "
                  "Strict local minima and the grid minimum, px per dt:", "",
                  _table(["scene", "true flow", *(_code(k) for k in labels)], lines, 1), "",
                  *(f"![landscapes of {s.scene}]({s.png})\n" for s in report.landscapes)]
    if report.flow_figures:
        parts += ["## Flow fields", "",
                  "The true flow and the estimates of the roles (columns), one row per noise setting; colour wheel "
                  "at the true flow's largest magnitude, grey where the scene fired no event.", "",
                  *(f"![flow fields of {Path(path).stem[5:]}]({path})\n" for path in report.flow_figures)]
    return "\n".join(parts).rstrip()


def _times(report: Report) -> str:
    lines = [[_code(s.label), s.noise, f"{s.median_milliseconds:.1f}"] for s in summarize(report.rows)]
    landscapes = "; ".join(f"{s.scene} {s.seconds:.1f} s" for s in report.landscapes) or "none"
    return "\n".join([TIMES_HEADING, "", f"The whole report: {report.seconds:.0f} s. Landscapes: {landscapes}. "
                      "Median wall time of one estimate, ms (the reference: its one TV-L1 run per scene):", "",
                      _table(["label", "noise", "median ms"], lines, 2)])


def results_markdown(report: Report) -> str:
    """The document ``results.md``: everything above :data:`TIMES_HEADING` is a function of the inputs."""
    sections = [
        "# Measured results\n\n"
        "Generated by `tsmsim report` (`tsmsim.experiments.report`): every table, figure and statement here is "
        "computed by the run, so edit nothing by hand; rerun the command below. Explanations of the failures "
        "are in [findings.md](findings.md), throughput figures in [throughput.md](throughput.md), the full table "
        "in [comparison.md](comparison.md) and the raw rows in [report.json](report.json).",
        _made(report), _summary(report), _statements_section(report), _per_scene(report), _losses(report),
        _wins_section(report), _figures(report), _times(report)]
    return "\n\n".join(s for s in sections if s) + "\n"


def _comparison_markdown(report: Report) -> str:
    w = report.window
    return (f"# Every case, every method\n\nWritten by `tsmsim report` (see [results.md](results.md)). "
            f"t0 = {w.t0 * 1e3:g} ms, tau = {w.tau * 1e3:g} ms, dt = {w.dt * 1e3:g} ms, seed {report.seed}; "
            f"{len(report.scenes)} scenes, noise {', '.join(report.noise)}; AEE and outliers' thresholds in px per "
            "dt, angular error in degrees, wall time in ms (it varies from run to run).\n\n"
            f"{to_markdown(report.rows)}\n")


def _plain(value: Any) -> Any:
    """``value`` as JSON: non-finite floats as None, tuples as lists."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, (np.integer, np.floating)):
        return _plain(value.item())
    return value


def _report_json(report: Report) -> str:
    w = report.window
    data = {"command": report.command, "scene_set": report.scene_set, "scenes": report.scenes,
            "noise": report.noise, "window": {"t0": w.t0, "tau": w.tau, "dt": w.dt}, "seed": report.seed,
            "methods": [s._asdict() for s in report.methods], "roles": report.roles,
            "rows": [dataclasses.asdict(r) for r in report.rows],
            "landscapes": [dataclasses.asdict(s) for s in report.landscapes],
            "flow_figures": report.flow_figures, "statements": [dataclasses.asdict(s) for s in report.statements],
            "seconds": report.seconds}
    return json.dumps(_plain(data), indent=1) + "\n"
