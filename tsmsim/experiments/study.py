"""The study of the window ``tau`` x shift ``dt`` (Table 2 of Nagata, Sekikawa and Aoki, Sensors 2021).

:func:`run_study` estimates flow with one method (default: dense surface
matching at its defaults) on every scene of a set for every pair of
``tau`` in :data:`STUDY_TAUS` and ``dt`` in :data:`STUDY_DTS`, all at the
same reference time :data:`STUDY_T0`, through
:func:`tsmsim.experiments.comparison.compare_methods`, and scores each
estimate's AEE against the exact truth. The AEE is given in px per dt, the
estimator's unit, and in px/s (divided by dt): an error of a fixed speed is
a displacement that grows with dt, so the first grows with dt by
construction and only the second compares speeds. Each cell of the table is
the mean over the scenes (:data:`MEAN`); each scene has its own cells too.

The paper's trend is that the error grows with ``tau`` and with ``dt``.
Here it **holds at a cell** ``(tau, dt)``, in one unit, when the cell's AEE
is at least that of the cell with the next smaller ``tau`` in the same ``dt``
column and at least that of the cell with the next smaller ``dt`` in the
same ``tau`` row (ties hold); it **fails** when it is below either. The cell
of the smallest ``tau`` and ``dt`` has nothing to compare with (``"-"``).
So on a 3 x 3 table there are 12 comparisons (:class:`TrendCheck`) per unit
and 8 cells with a verdict; the trend holds on the whole table when all 12
hold, i.e. the AEE never decreases along either axis.

The default scene set is :data:`TRANSLATING`: the catalogue's scenes whose
every layer translates at one constant velocity (:func:`translates`), the
paper's sequences (rectangle, checkerboards, brick, grass) and gravel.

:func:`study_csv`, :func:`study_markdown` and :func:`study_figure` give the
tables and the figure; :func:`write_study` writes all three atomically.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from estimator import Window
from tsmsim.experiments.comparison import DEFAULT_METHODS, MethodSpec, Row, compare_methods, method_spec
from tsmsim.experiments.scene_sets import SCENE_SETS, catalogue_scenes, scene_set
from tsmsim.io import write_atomically
from tsmsim.scene import Scene, load_scene

__all__ = [
    "MEAN",
    "STUDY_DTS",
    "STUDY_T0",
    "STUDY_TAUS",
    "TRANSLATING",
    "UNITS",
    "Study",
    "StudyRow",
    "TrendCheck",
    "run_study",
    "study_csv",
    "study_figure",
    "study_markdown",
    "study_scenes",
    "translates",
    "translating_scenes",
    "trend_checks",
    "trend_summary",
    "write_study",
]

STUDY_TAUS = (0.025, 0.05, 0.075)
"""The windows tau of the paper's study, seconds."""

STUDY_DTS = (0.0025, 0.005, 0.0075)
"""The shifts dt of the paper's study, seconds."""

STUDY_T0 = 0.08
"""Reference time of every cell, seconds: the largest window (75 ms + 7.5 ms) lies inside the
catalogue's 0.1 s, starting after the first rendered frame."""

TRANSLATING = "translating"
"""Name of the default scene set: :func:`translating_scenes`."""

MEAN = "mean"
"""The ``scene`` of the rows that average a cell over the scenes."""

UNITS = ("px per dt", "px/s")
"""The two units of the AEE: the estimator's, and a speed (px per dt divided by dt)."""

_SAMPLES = 9  # times at which a scene's motion is checked to be one constant translation


def translates(scene: Scene) -> bool:
    """Whether every layer of ``scene`` translates at one constant image velocity (at least one moving); False for
    a scene with no planar layers (a mesh scene).

    Checked at 9 times over the scene's duration on ``M = H'(t) H(t)^-1`` of each layer's homography
    ``H``: its linear part and last row must vanish and its translation column stay the same.
    """
    if not scene.layers:
        return False  # a mesh scene: no homographies to read
    velocities = []
    for layer in scene.layers:
        first = None
        for t in np.linspace(0.0, scene.duration, _SAMPLES):
            m = layer.motion.homography_derivative(t) @ layer.motion.inverse_homography(t)
            scale = 1.0 + np.abs(m[:2, 2]).max()
            if np.abs(m[:2, :2]).max() > 1e-9 * scale or np.abs(m[2]).max() > 1e-9 * scale:
                return False
            first = m[:2, 2] if first is None else first
            if np.abs(m[:2, 2] - first).max() > 1e-9 * scale:
                return False
        velocities.append(first)
    return bool(np.abs(velocities).max() > 0)


def translating_scenes() -> list[Scene]:
    """The catalogue's scenes that :func:`translates` (in the catalogue's order)."""
    return [scene for scene in catalogue_scenes() if translates(scene)]


def study_scenes(names: Iterable[str | Scene] = (TRANSLATING,)) -> list[Scene]:
    """The scenes ``names`` stand for: :data:`TRANSLATING`, a set of :data:`~tsmsim.experiments.scene_sets.SCENE_SETS`,
    a catalogue name or a TOML file, or a scene itself; the first of each scene name is kept."""
    found: dict[str, Scene] = {}
    for name in names:
        if isinstance(name, Scene):
            scenes = [name]
        elif name == TRANSLATING:
            scenes = translating_scenes()
        elif name in SCENE_SETS:
            scenes = scene_set(name)
        else:
            scenes = [load_scene(name)]
        for scene in scenes:
            found.setdefault(scene.name, scene)
    return list(found.values())


@dataclass(frozen=True)
class StudyRow:
    """The AEE of one scene (or the mean of the scenes, :data:`MEAN`) at one ``(tau, dt)``.

    Attributes
    ----------
    scene : str
        Scene name, or :data:`MEAN`.
    tau, dt : float
        The window and the shift, seconds.
    aee : float
        Average endpoint error, px per dt (the mean over the scenes for :data:`MEAN`).
    n_pixels : int
        Pixels scored (summed over the scenes for :data:`MEAN`).
    milliseconds : float
        Wall time of the estimate (the mean over the scenes for :data:`MEAN`).
    """

    scene: str
    tau: float
    dt: float
    aee: float
    n_pixels: int
    milliseconds: float

    @property
    def aee_px_per_s(self) -> float:
        """The AEE as a speed, px/s: ``aee / dt``."""
        return self.aee / self.dt

    def value(self, unit: str) -> float:
        """The AEE in ``unit``, one of :data:`UNITS`."""
        return self.aee if unit == UNITS[0] else self.aee_px_per_s


@dataclass(frozen=True)
class TrendCheck:
    """One comparison of the trend: a cell against its neighbour with the next smaller ``tau`` or ``dt``.

    Attributes
    ----------
    scene, unit : str
        The scene (or :data:`MEAN`) and the unit (:data:`UNITS`).
    tau, dt : float
        The cell, seconds.
    axis : {"tau", "dt"}
        Along which the neighbour is smaller.
    smaller : float
        The neighbour's ``tau`` or ``dt``, seconds.
    value, smaller_value : float
        The AEE of the cell and of the neighbour, in ``unit``.
    """

    scene: str
    unit: str
    tau: float
    dt: float
    axis: str
    smaller: float
    value: float
    smaller_value: float

    @property
    def holds(self) -> bool:
        """The cell's AEE is at least its neighbour's."""
        return bool(self.value >= self.smaller_value)

    def __str__(self) -> str:
        where = f"tau {self.tau * 1e3:g} ms, dt {self.dt * 1e3:g} ms"
        return (f"{where}: {self.value:.4g} {'>=' if self.holds else '<'} {self.smaller_value:.4g} {self.unit} "
                f"at {self.axis} {self.smaller * 1e3:g} ms")


def trend_checks(rows: Sequence[StudyRow], taus: Sequence[float], dts: Sequence[float]) -> list[TrendCheck]:
    """Every comparison of the trend (see the module notes), per scene of ``rows`` and per unit.

    ``rows`` must hold every ``(tau, dt)`` of ``taus`` x ``dts`` for each of their scenes;
    ``taus`` and ``dts`` are sorted here.
    """
    taus, dts = sorted(taus), sorted(dts)
    table = {(r.scene, r.tau, r.dt): r for r in rows}
    checks = []
    for scene in dict.fromkeys(r.scene for r in rows):
        for unit in UNITS:
            for i, tau in enumerate(taus):
                for j, dt in enumerate(dts):
                    value = table[scene, tau, dt].value(unit)
                    if i:
                        checks.append(TrendCheck(scene, unit, tau, dt, "tau", taus[i - 1], value,
                                                 table[scene, taus[i - 1], dt].value(unit)))
                    if j:
                        checks.append(TrendCheck(scene, unit, tau, dt, "dt", dts[j - 1], value,
                                                 table[scene, tau, dts[j - 1]].value(unit)))
    return checks


@dataclass(frozen=True)
class Study:
    """The rows, the trend and what was run.

    Attributes
    ----------
    rows : tuple of StudyRow
        Scene by scene, then :data:`MEAN`; within each, tau by tau and dt by dt (ascending).
    checks : tuple of TrendCheck
        :func:`trend_checks` of the rows.
    taus, dts : tuple of float
        The grid, seconds, ascending.
    t0 : float
        Reference time of every cell, seconds.
    method : str
        The method's label.
    noise : str
        The noise setting.
    seed : int
        Seed of every simulation.
    """

    rows: tuple[StudyRow, ...]
    checks: tuple[TrendCheck, ...]
    taus: tuple[float, ...]
    dts: tuple[float, ...]
    t0: float
    method: str
    noise: str
    seed: int

    @property
    def scenes(self) -> list[str]:
        """The scenes, in order, without :data:`MEAN`."""
        return [s for s in dict.fromkeys(r.scene for r in self.rows) if s != MEAN]

    def row(self, scene: str, tau: float, dt: float) -> StudyRow:
        """The row of ``scene`` (or :data:`MEAN`) at ``(tau, dt)``."""
        return next(r for r in self.rows if (r.scene, r.tau, r.dt) == (scene, tau, dt))

    def cell_checks(self, scene: str, unit: str, tau: float, dt: float) -> list[TrendCheck]:
        """The comparisons of one cell (none for the smallest tau and dt)."""
        return [c for c in self.checks if (c.scene, c.unit, c.tau, c.dt) == (scene, unit, tau, dt)]

    def verdict(self, scene: str, unit: str, tau: float, dt: float) -> str:
        """``"holds"``, ``"fails"`` or ``"-"`` (nothing to compare) for one cell."""
        checks = self.cell_checks(scene, unit, tau, dt)
        return "-" if not checks else "holds" if all(c.holds for c in checks) else "fails"

    def failures(self, scene: str = MEAN, unit: str = UNITS[1]) -> list[TrendCheck]:
        """The comparisons of ``scene`` in ``unit`` that fail."""
        return [c for c in self.checks if c.scene == scene and c.unit == unit and not c.holds]

    def trend_holds(self, scene: str = MEAN, unit: str = UNITS[1]) -> bool:
        """Whether every comparison of ``scene`` in ``unit`` holds."""
        return not self.failures(scene, unit)


def _check_windows(scenes: list[Scene], taus: Sequence[float], dts: Sequence[float], t0: float) -> None:
    start, end = t0 - max(taus), t0 + max(dts)
    for scene in scenes:
        if not (0 <= start and end <= scene.duration):
            raise ValueError(f"scene {scene.name!r} lasts {scene.duration:g} s: the study's largest window "
                             f"({start:g}, {end:g}] s (t0 {t0:g} s) must lie inside it")


def _mean_rows(rows: list[StudyRow], taus: Sequence[float], dts: Sequence[float]) -> list[StudyRow]:
    out = []
    for tau in taus:
        for dt in dts:
            cell = [r for r in rows if (r.tau, r.dt) == (tau, dt)]
            out.append(StudyRow(MEAN, tau, dt, float(np.mean([r.aee for r in cell])),
                                int(sum(r.n_pixels for r in cell)), float(np.mean([r.milliseconds for r in cell]))))
    return out


def run_study(
    scenes: Iterable[str | Scene] = (TRANSLATING,), method: MethodSpec | str = DEFAULT_METHODS[0], *,
    taus: Sequence[float] = STUDY_TAUS, dts: Sequence[float] = STUDY_DTS, t0: float = STUDY_T0,
    noise: str = "none", seed: int = 0, progress: Callable[[int, int, str], None] | None = None,
) -> Study:
    """Estimate and score every scene at every ``(tau, dt)``, and check the trend.

    Parameters
    ----------
    scenes : iterable of str or Scene
        Resolved by :func:`study_scenes` (default :data:`TRANSLATING`); every scene must hold the
        largest window ``(t0 - max(taus), t0 + max(dts)]``.
    method : MethodSpec or str
        The method (a :class:`~tsmsim.experiments.comparison.MethodSpec` or its text,
        :func:`~tsmsim.experiments.comparison.method_spec`); default dense surface matching.
    taus, dts : sequence of float
        The grid, seconds, each with distinct values (default the paper's, :data:`STUDY_TAUS`,
        :data:`STUDY_DTS`); every ``dt < tau``.
    t0 : float
        Reference time of every cell, seconds (default :data:`STUDY_T0`).
    noise : str
        Noise setting (a key of :data:`~tsmsim.experiments.cases.NOISE_SETTINGS`; default noise-free).
    seed : int
        Seed of every simulation.
    progress : callable, optional
        Called as ``progress(done, total, label)`` after each estimate.

    Returns
    -------
    Study
    """
    spec = method_spec(method) if isinstance(method, str) else MethodSpec(*method)
    taus, dts = tuple(sorted(float(t) for t in taus)), tuple(sorted(float(d) for d in dts))
    if len(set(taus)) != len(taus) or len(set(dts)) != len(dts) or not taus or not dts:
        raise ValueError(f"taus {taus} and dts {dts} s must be non-empty and without repeats")
    windows = {(tau, dt): Window(t0, tau, dt) for tau in taus for dt in dts}  # validates 0 < dt < tau
    chosen = study_scenes(scenes)
    if not chosen:
        raise ValueError("the study needs at least one scene")
    _check_windows(chosen, taus, dts, t0)
    total, rows = len(windows) * len(chosen), []

    def scored(row: Row, tau: float, dt: float) -> None:
        rows.append(StudyRow(row.scene, tau, dt, row.aee, row.n_pixels, row.milliseconds))
        if progress is not None:
            progress(len(rows), total, f"{row.scene} tau {tau * 1e3:g} ms dt {dt * 1e3:g} ms")

    for (tau, dt), window in windows.items():
        compare_methods(chosen, [spec], noise=(noise,), window=window, seed=seed, frame_reference=False,
                        progress=lambda row, tau=tau, dt=dt: scored(row, tau, dt))
    order = {scene.name: k for k, scene in enumerate(chosen)}
    rows.sort(key=lambda r: (order[r.scene], r.tau, r.dt))
    rows += _mean_rows(rows, taus, dts)
    return Study(tuple(rows), tuple(trend_checks(rows, taus, dts)), taus, dts, float(t0), spec.label, noise, seed)


CSV_COLUMNS = ("scene", "tau_ms", "dt_ms", "aee_px_per_dt", "aee_px_per_s", "trend_px_per_dt", "trend_px_per_s",
               "n_pixels", "milliseconds")
"""Columns of :func:`study_csv`; ``trend_*`` is the cell's :meth:`Study.verdict` in that unit."""


def study_csv(study: Study) -> str:
    """Every row as CSV (:data:`CSV_COLUMNS`): the scenes' cells, then the :data:`MEAN` cells."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for r in study.rows:
        writer.writerow([r.scene, f"{r.tau * 1e3:g}", f"{r.dt * 1e3:g}", f"{r.aee:.6g}", f"{r.aee_px_per_s:.6g}",
                         study.verdict(r.scene, UNITS[0], r.tau, r.dt), study.verdict(r.scene, UNITS[1], r.tau, r.dt),
                         r.n_pixels, f"{r.milliseconds:.1f}"])
    return buffer.getvalue()


def _markdown_table(header: list[str], lines: list[list[str]]) -> str:
    rule = ["---"] + ["---:"] * (len(header) - 1)
    return "\n".join("| " + " | ".join(cells) + " |" for cells in [header, rule, *lines])


def _grid_table(study: Study, unit: str) -> str:
    digits = ".4f" if unit == UNITS[0] else ".2f"
    lines = []
    for tau in study.taus:
        cells = []
        for dt in study.dts:
            verdict = study.verdict(MEAN, unit, tau, dt)
            mark = "" if verdict == "-" else " (holds)" if verdict == "holds" else " (**FAILS**)"
            cells.append(f"{format(study.row(MEAN, tau, dt).value(unit), digits)}{mark}")
        lines.append([f"tau {tau * 1e3:g} ms", *cells])
    return _markdown_table([f"AEE {unit}", *(f"dt {dt * 1e3:g} ms" for dt in study.dts)], lines)


def trend_summary(study: Study, scene: str = MEAN, unit: str = UNITS[1]) -> str:
    """One line: in how many cells of ``scene`` the trend holds in ``unit``, and every failing comparison."""
    cells = [(tau, dt) for tau in study.taus for dt in study.dts]
    judged = [study.verdict(scene, unit, *cell) for cell in cells]
    n_holding, n_judged = judged.count("holds"), len(judged) - judged.count("-")
    failures = study.failures(scene, unit)
    text = f"in {unit}: holds in {n_holding} of {n_judged} cells"
    return text + (f"; fails: {'; '.join(map(str, failures))}" if failures else " (the whole table)")


def study_markdown(study: Study) -> str:
    """The mean tables in both units with each cell's verdict, the failing comparisons, and every scene's AEE."""
    cells = [(tau, dt) for tau in study.taus for dt in study.dts]
    parts = [
        f"# tau x dt study: {study.method}, noise {study.noise}, t0 = {study.t0 * 1e3:g} ms, seed {study.seed}",
        f"AEE over the pixels each scene fired in the window, mean over {len(study.scenes)} scenes "
        f"({', '.join(study.scenes)}). The paper's trend (error growing with tau and with dt) holds at a cell "
        "when its AEE is at least that of the cell with the next smaller tau in its column and of the cell "
        "with the next smaller dt in its row (the first cell has nothing to compare with). In px per dt the "
        "error grows with dt by construction (a fixed speed error is a displacement growing with dt); px/s "
        "compares speeds.",
        _grid_table(study, UNITS[0]),
        _grid_table(study, UNITS[1]),
        "Trend of the mean " + trend_summary(study, MEAN, UNITS[0]) + ".",
        "Trend of the mean " + trend_summary(study, MEAN, UNITS[1]) + ".",
        "AEE per scene, px per dt (columns tau/dt in ms), and the cells where the trend holds:",
        _markdown_table(
            ["scene", *(f"{tau * 1e3:g}/{dt * 1e3:g}" for tau, dt in cells), *(f"trend {unit}" for unit in UNITS)],
            [[scene, *(f"{study.row(scene, *cell).aee:.4f}" for cell in cells),
              *(f"{[study.verdict(scene, unit, *cell) for cell in cells].count('holds')}/{len(cells) - 1}"
                for unit in UNITS)] for scene in study.scenes]),
    ]
    return "\n\n".join(parts) + "\n"


def study_figure(study: Study) -> Any:
    """The mean AEE as two 3 x 3 heat maps (px per dt, px/s), each cell with its value and verdict.

    Returns
    -------
    matplotlib.figure.Figure
        On an Agg canvas (no display needed).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(11, 4.8), layout="constrained")
    FigureCanvasAgg(figure)
    for ax, unit in zip(figure.subplots(1, 2), UNITS):
        values = np.array([[study.row(MEAN, tau, dt).value(unit) for dt in study.dts] for tau in study.taus])
        image = ax.imshow(values, cmap="viridis", origin="lower", aspect="auto")
        middle = (values.min() + values.max()) / 2
        for i, tau in enumerate(study.taus):
            for j, dt in enumerate(study.dts):
                verdict = study.verdict(MEAN, unit, tau, dt)
                ax.text(j, i, f"{values[i, j]:.3g}\n{verdict}", ha="center", va="center", fontsize=11,
                        color="black" if values[i, j] > middle else "white")
        ax.set_xticks(range(len(study.dts)), [f"{dt * 1e3:g}" for dt in study.dts])
        ax.set_yticks(range(len(study.taus)), [f"{tau * 1e3:g}" for tau in study.taus])
        ax.set_xlabel("dt [ms]")
        ax.set_ylabel("tau [ms]")
        ax.set_title(f"mean AEE [{unit}]: trend {'holds' if study.trend_holds(MEAN, unit) else 'fails'}")
        figure.colorbar(image, ax=ax, label=f"AEE [{unit}]")
    figure.suptitle(f"tau x dt study: {study.method}, noise {study.noise}, {len(study.scenes)} scenes")
    return figure


def write_study(study: Study, csv_path: str | os.PathLike, markdown_path: str | os.PathLike,
                png_path: str | os.PathLike) -> tuple[Path, Path, Path]:
    """Write :func:`study_csv`, :func:`study_markdown` and :func:`study_figure` (PNG), each atomically.

    Check the paths first with :func:`tsmsim.io.check_output`; existing files are replaced.

    Returns
    -------
    tuple of pathlib.Path
        The CSV, the Markdown and the PNG written.

    Raises
    ------
    OutputError
        A folder that does not exist, or a write the operating system refuses (nothing left behind).
    """
    png = io.BytesIO()
    study_figure(study).savefig(png, format="png", dpi=100)
    return (write_atomically(Path(csv_path), study_csv(study).encode("utf-8")),
            write_atomically(Path(markdown_path), study_markdown(study).encode("utf-8")),
            write_atomically(Path(png_path), png.getvalue()))
