"""Compare flow methods on scene sets, with and without sensor noise, against a frame-based reference.

:func:`compare_methods` simulates every scene once per sensor (the cases of
:mod:`tsmsim.experiments.cases`), runs each method on the shared events with
:func:`estimator.estimate_flow`, adds the frame TV-L1 reference
(:func:`frame_tvl1_flow`), and scores all of them with
:func:`estimator.evaluate_flow` against the same truth and mask: px per dt,
over the pixels the scene fired in the window with valid truth.
:func:`to_markdown` prints the rows, :func:`summarize` and
:func:`summary_markdown` the medians, the ratios to the reference and the
wins of each label over each other.

A method is a :class:`MethodSpec` ``(label, method, options, dense)``; the
label names it in the tables, the rest goes to
``estimate_flow(events, shape, window, method, dense=dense, **options)``
unchanged, so any loss, variant or solver option the estimator offers can be
compared without this module knowing it. :func:`method_spec` reads one
from a short text (``"surface_matching:<variant>"``, ``"sm=surface_matching,
lambda_tv=2"``) for command lines.
"""

from __future__ import annotations

import ast
import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from estimator import DENSE_METHODS, Window, available_losses, estimate_flow, evaluate_flow
from tsmsim.experiments.cases import DEFAULT_T0, AccuracyCase, NoiseSetting, simulate_cases
from tsmsim.render import make_renderer
from tsmsim.scene import Scene, load_scene

__all__ = [
    "ALL_NOISE",
    "DEFAULT_METHODS",
    "FRAME_TVL1",
    "MethodSpec",
    "Row",
    "Summary",
    "compare_methods",
    "frame_tvl1_flow",
    "method_spec",
    "summarize",
    "summary_markdown",
    "to_markdown",
    "wins",
]

FRAME_TVL1 = "frame_tvl1"
"""Label of the frame reference rows: :func:`frame_tvl1_flow`."""

ALL_NOISE = "all"
"""The ``noise`` of a :class:`Summary` taken over every noise setting."""


class MethodSpec(NamedTuple):
    """One method of a comparison: passed to ``estimate_flow(..., method, dense=dense, **options)``.

    Attributes
    ----------
    label : str
        Its name in the tables, unique in a comparison.
    method : str
        A dense method (:data:`estimator.DENSE_METHODS`) or, with ``dense=False``, any loss.
    options : dict
        Keyword options of the estimator (e.g. ``{"variant": ...}``, ``{"lambda_tv": 2.0}``).
    dense : bool
        Dense flow (True) or one global flow (False).
    """

    label: str
    method: str
    options: dict
    dense: bool = True


DEFAULT_METHODS = (MethodSpec("surface_matching", "surface_matching", {}),
                   MethodSpec("variance", "variance", {}),
                   MethodSpec("reconstruction", "reconstruction", {}))
"""The three methods of the paper's Table 1 at their defaults, dense: surface matching, the variance
(contrast maximisation) and Reconstruction (Bardow et al., joint intensity and flow)."""


def method_spec(text: str) -> MethodSpec:
    """Read a :class:`MethodSpec` from ``[LABEL=]METHOD[:VARIANT][,KEY=VALUE]...``.

    ``METHOD:VARIANT`` is short for ``METHOD,variant=VARIANT``; ``dense=False``
    asks for one global flow; other ``KEY=VALUE`` pairs are options, values read
    as Python literals (numbers, True, None, quoted strings) or else as strings
    (no value may hold a comma). Without ``LABEL=`` the label is the text itself.

    Examples
    --------
    >>> method_spec("surface_matching:sharp")
    MethodSpec(label='surface_matching:sharp', method='surface_matching', options={'variant': 'sharp'}, dense=True)
    >>> method_spec("var_global=variance,sigma=0.5,dense=False")
    MethodSpec(label='var_global', method='variance', options={'sigma': 0.5}, dense=False)
    """
    text = text.strip()
    head, *pairs = text.split(",")
    label, _, head = head.rpartition("=")
    method, _, variant = head.partition(":")
    options: dict[str, Any] = {"variant": variant} if variant else {}
    dense = True
    for pair in pairs:
        key, sep, value = pair.partition("=")
        key = key.strip()
        if not (sep and key.isidentifier()):
            raise ValueError(f"method {text!r}: {pair!r} is not KEY=VALUE (expected "
                             "[LABEL=]METHOD[:VARIANT][,KEY=VALUE]...)")
        try:
            parsed = ast.literal_eval(value.strip())
        except (ValueError, SyntaxError):
            parsed = value.strip()
        if key == "dense":
            if not isinstance(parsed, bool):
                raise ValueError(f"method {text!r}: dense must be True or False, got {value!r}")
            dense = parsed
        else:
            options[key] = parsed
    _check_method(method.strip(), dense, text)
    return MethodSpec(label.strip() or text, method.strip(), options, dense)


def _check_method(method: str, dense: bool, where: str) -> None:
    known = list(DENSE_METHODS) if dense else available_losses()
    if method not in known:
        raise ValueError(f"method {where!r}: unknown method {method!r} for dense={dense}; expected one of {known}")


def _specs(methods: Iterable) -> list[MethodSpec]:
    specs = [MethodSpec(*m) for m in methods]
    labels = [s.label for s in specs]
    for spec in specs:
        _check_method(spec.method, spec.dense, spec.label)
        if spec.label == FRAME_TVL1 or labels.count(spec.label) > 1:
            raise ValueError(f"method label {spec.label!r} is used twice or is the reference's ({FRAME_TVL1!r}); "
                             "expected unique labels")
    return specs


@dataclass(frozen=True)
class Row:
    """One estimate of one case, scored.

    Attributes
    ----------
    scene, noise, label : str
        The scene, the noise setting (:data:`~tsmsim.experiments.cases.NOISE_SETTINGS`) and
        the method's label (:data:`FRAME_TVL1` for the frame reference).
    aee : float
        Average endpoint error, px per dt.
    outlier_pct_0_5px, outlier_pct_3px : float
        Percentages (0-100) of pixels with an error above 0.5 and 3 px per dt (and 5 % of the truth).
    angular_error_deg : float
        Mean angular error, degrees.
    n_pixels : int
        Pixels scored (the case's mask).
    milliseconds : float
        Wall time of the estimate (the frame reference: of its one TV-L1 run, which every
        noise setting shares).
    """

    scene: str
    noise: str
    label: str
    aee: float
    outlier_pct_0_5px: float
    outlier_pct_3px: float
    angular_error_deg: float
    n_pixels: int
    milliseconds: float


def _row(case: AccuracyCase, label: str, flow: np.ndarray, milliseconds: float) -> Row:
    m = evaluate_flow(flow, case.truth, case.mask)
    return Row(case.scene, case.noise, label, m.aee, m.outlier_pct_0_5px, m.outlier_pct_3px, m.angular_error_deg,
               m.n_pixels, milliseconds)


def frame_tvl1_flow(scene: Scene, window: Window) -> np.ndarray:
    """TV-L1 optical flow between the rendered frames at ``window.t0`` and ``window.t0 + window.dt``.

    :func:`skimage.registration.optical_flow_tvl1` with its defaults, on the
    noise-free linear intensity images of :class:`~tsmsim.render.planar.PlanarRenderer`:
    the flow a frame method gets from perfect frames, an upper reference for
    the event methods.

    Returns
    -------
    (H, W, 2) float64
        Displacement from ``t0`` to ``t0 + dt`` in px, i.e. px per dt; ``[..., 0]`` along x.
    """
    from skimage.registration import optical_flow_tvl1  # imported here: only this reference needs it

    renderer = make_renderer(scene)
    first, second = renderer.render(window.t0), renderer.render(window.t0 + window.dt)
    rows, cols = optical_flow_tvl1(first, second)  # second(x + flow(x)) ~ first(x)
    return np.stack([cols, rows], axis=-1).astype(np.float64)


def _scenes(cases: Iterable[str | Scene]) -> list[Scene]:
    scenes = list(cases)
    for scene in scenes:
        if not isinstance(scene, (str, Scene)):
            raise TypeError(f"cases must be scene names or Scene objects, got {type(scene).__name__}")
    return [scene if isinstance(scene, Scene) else load_scene(scene) for scene in scenes]


def compare_methods(cases: Iterable[str | Scene], methods: Iterable = DEFAULT_METHODS, *,
                    noise: tuple[str | NoiseSetting, ...] = ("none", "realistic"),
                    window: Window = Window(DEFAULT_T0), seed: int = 0, frame_reference: bool = True,
                    progress: Callable[[Row], None] | None = None,
                    on_flow: Callable[[AccuracyCase, Row, np.ndarray], None] | None = None) -> list[Row]:
    """Score each method on each scene under each noise setting, and the frame TV-L1 reference.

    Parameters
    ----------
    cases : iterable of str or Scene
        The scenes: catalogue names, TOML files, or scene objects (e.g. a set of
        :mod:`tsmsim.experiments.scene_sets`); each must last until ``window.end``.
    methods : iterable of MethodSpec or (label, method, options, dense)
        The methods (default :data:`DEFAULT_METHODS`); labels must be unique.
    noise : tuple of str or NoiseSetting
        Noise settings (keys of :data:`~tsmsim.experiments.cases.NOISE_SETTINGS`).
    window : estimator.Window
        The estimation window, seconds (default ``t0`` = 50 ms, tau = 50 ms, dt = 5 ms).
    seed : int
        Seed of every simulation.
    frame_reference : bool
        Add the :data:`FRAME_TVL1` rows (one TV-L1 run per scene, scored in every noise setting).
    progress : callable, optional
        Called with each row as soon as it is scored.
    on_flow : callable, optional
        Called as ``on_flow(case, row, flow)`` with each row's case and flow ``(H, W, 2)`` px per dt
        (the reference's too), before ``progress``; e.g. to draw the fields (:mod:`tsmsim.experiments.report`).

    Returns
    -------
    list of Row
        Scene by scene, noise setting by noise setting, the methods in order then the reference.

    Notes
    -----
    Each scene is simulated once per sensor (settings that share one, as
    ``"realistic"`` and ``"realistic+baf"``, share its run) and every method of
    the case gets the same events, truth and mask; only one scene's events are
    held at a time.
    """
    specs = _specs(methods)
    rows = []

    def add(case: AccuracyCase, label: str, flow: np.ndarray, milliseconds: float) -> None:
        row = _row(case, label, flow, milliseconds)
        rows.append(row)
        if on_flow is not None:
            on_flow(case, row, flow)
        if progress is not None:
            progress(row)

    for scene in _scenes(cases):
        reference = None
        for case in simulate_cases(scene, noise, window, seed=seed):
            for spec in specs:
                start = time.perf_counter()
                estimate = estimate_flow(case.events, case.events.shape, window, spec.method, dense=spec.dense,
                                         **spec.options)
                add(case, spec.label, estimate.flow, 1e3 * (time.perf_counter() - start))
            if frame_reference:
                if reference is None:
                    start = time.perf_counter()
                    flow = frame_tvl1_flow(scene, window)
                    reference = flow, 1e3 * (time.perf_counter() - start)
                add(case, FRAME_TVL1, *reference)
    return rows


def _labels(rows: list[Row]) -> list[str]:
    return list(dict.fromkeys(r.label for r in rows))


def _noises(rows: list[Row]) -> list[str]:
    return list(dict.fromkeys(r.noise for r in rows))


def _aee_by_case(rows: list[Row], label: str, noise: str | None) -> dict[tuple[str, str], float]:
    """``(scene, noise) -> AEE`` of ``label``'s finite rows (all noise settings if ``noise`` is None)."""
    return {(r.scene, r.noise): r.aee for r in rows
            if r.label == label and (noise is None or r.noise == noise) and math.isfinite(r.aee)}


def wins(rows: list[Row], label: str, other: str, *, noise: str | None = None) -> int:
    """Cases ``(scene, noise)`` where ``label``'s AEE is strictly below ``other``'s.

    Parameters
    ----------
    rows : list of Row
        Rows of :func:`compare_methods`.
    label, other : str
        Two labels of the rows.
    noise : str, optional
        Count only this noise setting's cases (default: all).

    Returns
    -------
    int
        Among the cases where both have a finite AEE.
    """
    known = _labels(rows)
    for name in (label, other):
        if name not in known:
            raise ValueError(f"label {name!r} is not in the rows; expected one of {known}")
    mine, theirs = _aee_by_case(rows, label, noise), _aee_by_case(rows, other, noise)
    return sum(mine[case] < theirs[case] for case in mine.keys() & theirs.keys())


@dataclass(frozen=True)
class Summary:
    """One label over the cases of one noise setting (or all: :data:`ALL_NOISE`).

    Attributes
    ----------
    label, noise : str
        The label and the noise setting.
    n_cases : int
        Cases ``(scene, noise)`` with a finite AEE.
    median_aee : float
        Median AEE over them, px per dt.
    median_ratio_to_reference : float
        Median over the cases of ``AEE / AEE of the reference`` (NaN without reference rows,
        cases where the reference's AEE is 0 left out).
    median_milliseconds : float
        Median wall time of one estimate.
    """

    label: str
    noise: str
    n_cases: int
    median_aee: float
    median_ratio_to_reference: float
    median_milliseconds: float


def _median(values: list[float]) -> float:
    return float(np.median(values)) if values else float("nan")


def summarize(rows: list[Row], reference: str = FRAME_TVL1) -> list[Summary]:
    """Per label, per noise setting and over all of them (:data:`ALL_NOISE`): medians and ratios.

    Parameters
    ----------
    rows : list of Row
        Rows of :func:`compare_methods`.
    reference : str
        The label the ratios are taken to (default the frame TV-L1 rows).

    Returns
    -------
    list of Summary
        Labels in the order of the rows, each with its noise settings then :data:`ALL_NOISE`.
    """
    out = []
    for label in _labels(rows):
        for noise in [*_noises(rows), ALL_NOISE]:
            selected = None if noise == ALL_NOISE else noise
            aee = _aee_by_case(rows, label, selected)
            ref = _aee_by_case(rows, reference, selected)
            ratios = [aee[c] / ref[c] for c in aee if c in ref and ref[c] > 0]
            ms = [r.milliseconds for r in rows if r.label == label and noise in (ALL_NOISE, r.noise)]
            out.append(Summary(label, noise, len(aee), _median(list(aee.values())), _median(ratios), _median(ms)))
    return out


def _table(header: list[str], lines: list[list[str]], n_text: int) -> str:
    """A Markdown table: the first ``n_text`` columns left-aligned, the numbers right-aligned."""
    rule = ["---"] * n_text + ["---:"] * (len(header) - n_text)
    return "\n".join("| " + " | ".join(cells) + " |" for cells in [header, rule, *lines])


def to_markdown(rows: list[Row]) -> str:
    """The rows as a Markdown table: AEE and outliers in px per dt, angular error in degrees."""
    header = ["scene", "noise", "label", "AEE px", ">0.5px %", ">3px %", "AE deg", "pixels", "ms"]
    return _table(header, [[r.scene, r.noise, r.label, f"{r.aee:.4f}", f"{r.outlier_pct_0_5px:.2f}",
                            f"{r.outlier_pct_3px:.2f}", f"{r.angular_error_deg:.2f}", str(r.n_pixels),
                            f"{r.milliseconds:.1f}"] for r in rows], 3)


def summary_markdown(rows: list[Row], reference: str = FRAME_TVL1) -> str:
    """Markdown of :func:`summarize`, then for each noise setting and all of them a table of :func:`wins`.

    In a table of wins, the cell of row ``a`` and column ``b`` is ``wins(rows, a, b)``:
    the cases where ``a``'s AEE is below ``b``'s.
    """
    summary = _table(["label", "noise", "cases", "median AEE px", f"median AEE / {reference}", "median ms"],
                     [[s.label, s.noise, str(s.n_cases), f"{s.median_aee:.4f}",
                       f"{s.median_ratio_to_reference:.2f}", f"{s.median_milliseconds:.1f}"]
                      for s in summarize(rows, reference)], 2)
    labels = _labels(rows)
    parts = [summary]
    for noise in [*_noises(rows), ALL_NOISE]:
        selected = None if noise == ALL_NOISE else noise
        n = len({(r.scene, r.noise) for r in rows if selected in (None, r.noise)})
        lines = [[a, *("" if a == b else str(wins(rows, a, b, noise=selected)) for b in labels)] for a in labels]
        parts.append(f"Wins (row beats column), noise {noise}, {n} cases:\n\n"
                     + _table(["wins", *labels], lines, 1))
    return "\n\n".join(parts)
