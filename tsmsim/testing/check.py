"""``check_estimator``: the property suite that any event-based flow estimator can be run against.

An estimator is any callable ``estimate(events, window)`` that maps the events
of one window (a :class:`tsmsim.events.Events`, exactly those of
``(window.start, window.end]``) and the :class:`estimator.Window` to a flow
in **px per** ``window.dt``:

* dense: an ``(H, W, 2)`` array, ``H, W = events.height, events.width``,
  ``[..., 0]`` along x; NaN at a pixel means "no estimate here" (counted by
  the ``coverage`` law, left out of the others);
* global: one flow ``(u, v)``, shape ``(2,)``, for the whole image.

:func:`check_estimator` runs it on :data:`CHECK_CASES`, small noise-free
simulated scenes in the order simplest first, each translating at one known
flow, and judges the answers by the laws of :data:`PROPERTIES`. Each law has
a figure and a bound (:data:`DEFAULT_BOUNDS`); figures are taken over the
pixels with an event in the window whose ground truth is valid (the
project's mask: :func:`estimator.event_mask` and the truth's validity). The
:class:`CheckReport` names, for each law that fails, the first (so the
simplest) case on which it fails, its figure and bound, and how many cases
fail.

The default bounds were set from measurements of both of the project's
methods (dense and global surface matching and variance) and of six broken
estimators (the truth 10 % short, the sign flipped, x and y swapped, px/s
instead of px per dt, the zero field, one pixel off), so that the methods
pass with a margin and every broken estimator fails; :data:`DEFAULT_BOUNDS`
gives each bound's margins. docs/testing.md shows how to use it.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from estimator import Window, event_mask
from estimator.metrics import average_endpoint_error
from tsmsim.events import Events
from tsmsim.groundtruth import event_flow_truth
from tsmsim.render import make_renderer
from tsmsim.scene import scene_from_dict
from tsmsim.simulate import simulate_chunks

__all__ = [
    "CHECK_CASES",
    "CHECK_SHAPE",
    "CHECK_T0",
    "DEFAULT_BOUNDS",
    "PROPERTIES",
    "TIME_OFFSET",
    "CheckCase",
    "CheckReport",
    "EstimatorCallError",
    "EstimatorCheckError",
    "PropertyResult",
    "check_estimator",
]

CHECK_SHAPE = (48, 64)
"""Default image shape ``(H, W)`` of the cases, px: small, so a dense check takes seconds. Both sides
are multiples of 8, so that the blocks of a coarse-to-fine pyramid map onto blocks under the mirror
and the rotation."""

CHECK_T0 = 0.1
"""Default reference time of the check's window, s: with the paper's ``tau`` = 50 ms the window starts
at 50 ms, and the simulation at 40 ms (:data:`SIMULATION_LEAD` before the window)."""

SIMULATION_LEAD = 0.0103
"""The simulation starts this many seconds before the window, so each pixel's threshold levels are
set by what it saw before the window rather than at its start. Not a round number: a pixel whose
intensity returns exactly to a level fires exactly at a render time, and render times step evenly
from the start; with a round lead some fall on the window's bounds, where adding
:data:`TIME_OFFSET` rounds such an event across ``(start, end]`` (measured: 0.08 px per dt of
change in dense surface matching from two such events)."""

TIME_OFFSET = 1000.0
"""Seconds added to every timestamp (and to the window) by the ``time_offset`` law."""

TIMESTAMP_RESOLUTION = 1e-6
"""The ``event_order`` law rounds timestamps to this many seconds (a sensor's microsecond clock),
so that many events share a timestamp, then shuffles the events that do."""

ORDER_SEED = 0
"""Seed of the ``event_order`` law's shuffle."""

RECTANGLE_SIZE = (14, 10)
"""Width and height of the ``"rectangle"`` pattern, px; it is 0.8 over a uniform ground of 0.2 (linear
intensity)."""

CHECKER_SQUARE = 12
"""Side of the squares of the ``"checkerboard"`` pattern, px."""

MIN_SIDE = 32
"""Smallest image side of the check, px: the fastest default case sweeps its rectangle over 29 px of
the window (32 px over the doubled window of the dt law), centred in the frame."""

DT_LAW_MAX_SPEED = 1.5
"""The ``dt_law`` runs on the cases up to this speed, px per dt: with dt doubled their flow, up to
3 px per (2 dt), stays inside the +/-3 px per dt that the paper's solvers search (the patch solver's
box, and the dense variance solver's global start). Faster cases would test the search range,
not the unit."""


@dataclass(frozen=True)
class CheckCase:
    """One scene of the check: a pattern translating at one flow.

    Attributes
    ----------
    name : str
        The name reports give.
    pattern : str
        ``"rectangle"`` (a bright :data:`RECTANGLE_SIZE` rectangle over a dark ground, its sweep over
        the window centred in the frame), ``"checkerboard"`` (a sharp checkerboard plane, squares of
        :data:`CHECKER_SQUARE` px) or a scikit-image photograph's name (a plane of that photo, see
        docs/scenes.md).
    flow : (float, float)
        The translation ``(u, v)`` in px per dt, whatever the window's dt.
    """

    name: str
    pattern: str
    flow: tuple[float, float]

    @property
    def description(self) -> str:
        """One line: the pattern and its flow."""
        what = {"rectangle": "bright rectangle", "checkerboard": "sharp checkerboard plane"}
        return f"{what.get(self.pattern, f'photo {self.pattern!r} plane')} moving ({self.flow[0]:g}, " \
               f"{self.flow[1]:g}) px per dt"


CHECK_CASES = (
    CheckCase("rectangle_x", "rectangle", (1.0, 0.0)),
    CheckCase("rectangle_y", "rectangle", (0.0, -1.5)),
    CheckCase("rectangle_diagonal", "rectangle", (2.4, -1.2)),
    CheckCase("checkerboard", "checkerboard", (-0.8, 0.5)),
    CheckCase("photo_slow", "camera", (0.3, -0.15)),
    CheckCase("photo_fast", "gravel", (-2.0, 1.2)),
)
"""The cases, simplest first: sharp edges before textures, axis-aligned before oblique motion. Speeds
run from 0.34 to 2.7 px per dt in four directions; the diagonal, checkerboard and fast photo cases
move with ``|u| != |v|`` and ``u``, ``v`` of opposite signs, so a sign flip of one component or a
swap of x and y changes their flow."""

PROPERTIES = {
    "coverage": "fraction of the evaluated pixels with a finite estimate, per case (>= bound)",
    "accuracy": "average endpoint error against the truth, px per dt, per case (<= bound)",
    "scale": "|g - 1|, g the least-squares gain of the estimate along the truth over all cases' "
             "pixels together (<= bound)",
    "direction": "median angle between estimate and truth, degrees, per case (<= bound)",
    "dt_law": "mean |F(2 dt) / 2 - F(dt)|, px per dt: the same events with dt doubled give twice "
              "the flow, per case up to DT_LAW_MAX_SPEED (<= bound)",
    "polarity": "mean |F(-p) - F|, px per dt: swapping the polarities changes nothing (<= bound)",
    "event_order": "mean |F(shuffled) - F|, px per dt, on timestamps rounded to 1 us: the order of "
                   "simultaneous events changes nothing (<= bound)",
    "time_offset": "mean |F(t + 1000 s) - F|, px per dt: shifting all times changes nothing (<= bound)",
    "mirror": "mean |F(mirrored) - mirrored F|, px per dt: x -> W-1-x maps (u, v) to (-u, v) (<= bound)",
    "rotation": "mean |F(rotated) - rotated F|, px per dt: a quarter turn (x, y) -> (H-1-y, x) maps "
                "(u, v) to (-v, u) (<= bound)",
}
"""The laws, in the order they are checked and reported, each with the figure it measures."""

DEFAULT_BOUNDS = {
    "coverage": 0.5,
    "accuracy": 0.6,
    "scale": 0.05,
    "direction": 45.0,
    "dt_law": 0.75,
    "polarity": 0.05,
    "event_order": 0.05,
    "time_offset": 0.05,
    "mirror": 0.5,
    "rotation": 0.5,
}
"""The bound of each law of :data:`PROPERTIES` (its unit is the figure's), with its margins as measured
on the default cases and window, "the methods" being dense and global surface matching and variance
with their defaults (the worst of the four is given):

* ``coverage`` 0.5: the methods cover every evaluated pixel (1.0).
* ``accuracy`` 0.6 px per dt: the methods' worst case is 0.43 (dense variance on ``rectangle_y``;
  dense surface matching 0.34, the global ones 0.19), 1.4 times below. One pixel off is 0.98 or
  more on every case, the sign flipped twice the speed, the zero field the speed (it passes only
  ``photo_slow``, 0.34 px per dt).
* ``scale`` 0.05: the methods' gains are 0.974 to 1.029 (0.029 off, 1.7 times below); the 10 %
  short estimate of dense surface matching is 0.074 off (1.5 times above), px/s about 200.
* ``direction`` 45 deg: the methods' worst median is 16.7 deg (dense variance on ``rectangle_x``),
  2.7 times below; a sign flip gives 172 to 180, an x/y swap 90 to 152, the zero field 180 (a zero
  vector has no direction and counts as 180).
* ``dt_law`` 0.75 px per dt: the methods' worst case is 0.25 (dense surface matching on
  ``checkerboard``), 3 times below; px/s returned as px per dt is off by 38 or more. A constant
  offset ``e`` gives ``|e| / 2`` here (0.5 for one pixel off), which this law lets pass: it is a
  unit law, and the accuracy law catches offsets.
* ``polarity``, ``event_order``, ``time_offset`` 0.05 px per dt: the methods give at most 3e-4.
* ``mirror``, ``rotation`` 0.5 px per dt: the methods' worst case is 0.30 (dense variance mirrored
  on ``rectangle_y``; the discrete solvers are not exactly symmetric), 1.7 times below; an x/y swap
  gives 0.69 or more, one pixel off 2 (mirror) and 1.41 (rotation).
"""


class EstimatorCheckError(AssertionError):
    """An estimator failed :func:`check_estimator`; the message is the table of the failures."""


class EstimatorCallError(RuntimeError):
    """The estimator raised; the message names the case and the law, and the estimator's error is the cause."""


@dataclass(frozen=True)
class PropertyResult:
    """The figure of one law on one case.

    Attributes
    ----------
    property : str
        A key of :data:`PROPERTIES`.
    case : str
        The case's name (:data:`CHECK_CASES`), or ``"all cases"`` for a law measured on all together.
    figure : float
        The law's figure (unit as in :data:`PROPERTIES`); NaN where nothing could be measured, which fails.
    bound : float
        The bound it is held to.
    passed : bool
        Whether the figure keeps the bound (``>=`` for coverage, ``<=`` for the others).
    detail : str
        What else was measured (pixels, per-case gains, ...).
    """

    property: str
    case: str
    figure: float
    bound: float
    passed: bool
    detail: str = ""


@dataclass(frozen=True)
class CheckReport:
    """What :func:`check_estimator` found.

    Attributes
    ----------
    results : tuple of PropertyResult
        Every law on every case, in the order of :data:`PROPERTIES`, then of the cases.
    kind : str
        ``"dense"`` or ``"global"``: what the estimator returned.
    cases : tuple of CheckCase
        The cases, simplest first.
    """

    results: tuple[PropertyResult, ...]
    kind: str
    cases: tuple[CheckCase, ...] = CHECK_CASES

    @property
    def passed(self) -> bool:
        """True when every law held on every case."""
        return all(r.passed for r in self.results)

    @property
    def failures(self) -> tuple[PropertyResult, ...]:
        """For each law that failed, its first (simplest) failing case."""
        first: dict[str, PropertyResult] = {}
        for result in self.results:
            if not result.passed:
                first.setdefault(result.property, result)
        return tuple(first.values())

    def failing_cases(self, name: str) -> tuple[str, ...]:
        """Names of the cases on which the law ``name`` failed, simplest first."""
        return tuple(r.case for r in self.results if r.property == name and not r.passed)

    def figures(self, name: str) -> dict[str, float]:
        """The figure of the law ``name`` on each case, by case name."""
        return {r.case: r.figure for r in self.results if r.property == name}

    def _row(self, result: PropertyResult) -> str:
        compare = ">=" if result.property == "coverage" else "<="
        failing = len(self.failing_cases(result.property))
        total = sum(r.property == result.property for r in self.results)
        status = "ok" if not failing else f"FAIL {failing}/{total}"
        return (f"{result.property:<12} {status:<9} {result.case:<19} {result.figure:>10.4g} "
                f"{compare} {result.bound:<8.4g} {result.detail}")

    def _table(self, rows: list[PropertyResult]) -> str:
        """The rows under a header, then a line on each case they fail on (the minimal failing scenes)."""
        head = f"{'property':<12} {'status':<9} {'case':<19} {'figure':>10}    {'bound':<8} detail"
        failing = {r.case for r in rows if not r.passed}
        scenes = [f"  {c.name}: {c.description}" for c in self.cases if c.name in failing]
        return "\n".join([head] + [self._row(r) for r in rows] + (["failing scenes:"] + scenes if scenes else []))

    def __str__(self) -> str:
        """One row per law: its first failing case, or its worst case where it held."""
        rows = []
        for name in dict.fromkeys(r.property for r in self.results):
            mine = [r for r in self.results if r.property == name]
            failing = [r for r in mine if not r.passed]
            rows.append(failing[0] if failing else max(mine, key=_worst_first(name)))
        verdict = (f"passed all {len(rows)} properties" if self.passed
                   else f"FAILED {len(self.failures)} of {len(rows)} properties")
        return f"check_estimator ({self.kind} estimator): {verdict}\n{self._table(rows)}"

    def raise_on_failure(self) -> None:
        """Raise :class:`EstimatorCheckError` with the table of the failures, if any law failed."""
        if not self.passed:
            raise EstimatorCheckError(f"the estimator ({self.kind}) failed {len(self.failures)} "
                                      f"properties:\n{self._table(list(self.failures))}")


def _worst_first(name: str) -> Callable[[PropertyResult], float]:
    sign = -1.0 if name == "coverage" else 1.0
    return lambda r: math.inf if math.isnan(r.figure) else sign * r.figure


# -- the cases --------------------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class _Simulated:
    """A case simulated for one window: events up to ``t0 + 2 dt`` (for the dt law), truth and mask."""

    case: CheckCase
    events: Events
    truth: np.ndarray
    mask: np.ndarray


def _scene_dict(case: CheckCase, window: Window, shape: tuple[int, int]) -> dict:
    h, w = shape
    velocity = np.array(case.flow, dtype=float) / window.dt
    scene: dict[str, Any] = {"name": case.name, "duration": window.t0 + 2 * window.dt + SIMULATION_LEAD,
                             "camera": {"height": h, "width": w}}
    if case.pattern == "rectangle":
        width, height = RECTANGLE_SIZE
        middle = window.t0 + (window.dt - window.tau) / 2  # the rectangle's sweep is centred on the frame
        origin = np.array([(w - 1 - width) / 2, (h - 1 - height) / 2]) - velocity * middle
        scene["background"] = {"texture": {"kind": "uniform", "width": 8, "height": 8, "value": 0.2}}
        scene["foreground"] = [{"origin": origin.tolist(),
                                "texture": {"kind": "uniform", "width": width, "height": height, "value": 0.8},
                                "motion": {"kind": "affine", "velocity": velocity.tolist()}}]
        return scene
    if case.pattern == "checkerboard":
        side = 12 * CHECKER_SQUARE
        texture = {"kind": "checkerboard", "width": side, "height": side, "square": CHECKER_SQUARE}
    else:
        texture = {"kind": "photo", "name": case.pattern}
    scene["background"] = {"texture": texture, "border": "repeat",
                           "motion": {"kind": "affine", "velocity": velocity.tolist()}}
    return scene


@functools.lru_cache(maxsize=64)
def _simulate(case: CheckCase, window: Window, shape: tuple[int, int]) -> _Simulated:
    """The noise-free events of ``case`` from :data:`SIMULATION_LEAD` before the window to ``t0 + 2 dt``.

    The truth is the case's flow: the pattern is the only thing that moves, and it translates, so
    every pixel that fired moved with it; the truth is exact by construction, independent of
    :func:`tsmsim.groundtruth.event_flow_truth`.
    The mask is the project's: pixels with an event in the window whose truth is valid (the point
    stays in the frame over ``dt``).
    """
    scene = scene_from_dict(_scene_dict(case, window, shape), source=f"check_estimator:{case.name}")
    chunks = simulate_chunks(scene, t_start=window.start - SIMULATION_LEAD, t_end=window.t0 + 2 * window.dt, seed=0)
    events = Events.concatenate(list(chunks), width=shape[1], height=shape[0])
    latest = events.latest_times(window.start, window.end)
    _, valid = event_flow_truth(make_renderer(scene), window.t0, window.tau, window.dt, latest)
    mask = valid & event_mask(events, shape, t_start=window.start, t_end=window.end)
    truth = np.broadcast_to(np.array(case.flow, dtype=np.float64), (*shape, 2))
    return _Simulated(case, events, truth, mask)


# -- calling the estimator --------------------------------------------------------------------------------------------


def _events(events: Events, x, y, t, p, shape: tuple[int, int] | None = None) -> Events:
    """New events on ``events``' sensor (or one of ``shape`` (H, W)) from arrays."""
    h, w = events.shape if shape is None else shape
    return Events(x, y, t, p, width=w, height=h)


@dataclass
class _Caller:
    """Calls the estimator, checks the shape of its answers, and gives every answer as a field.

    ``kind`` is ``"dense"``, ``"global"`` or ``"auto"``; the first answer turns ``"auto"`` into the kind
    of its shape, and every later answer must have that shape.
    """

    estimate: Callable[[Events, Window], Any]
    kind: str

    def __call__(self, events: Events, window: Window, case: str, asked_for: str) -> np.ndarray:
        inside = events.between(window.start, window.end)
        own_copy = _events(inside, inside.x.copy(), inside.y.copy(), inside.t.copy(), inside.p.copy())
        try:
            answer = self.estimate(own_copy, window)
        except Exception as error:
            raise EstimatorCallError(f"the estimator raised {type(error).__name__} on case {case!r} "
                                     f"({asked_for}): {error}") from error
        flow = np.asarray(answer, dtype=np.float64)
        h, w = events.shape
        shapes = {"dense": (h, w, 2), "global": (2,)}
        if self.kind == "auto":
            self.kind = next((k for k, shape in shapes.items() if flow.shape == shape), "auto")
        if self.kind == "auto" or flow.shape != shapes[self.kind]:
            expected = " or ".join(f"{shape} ({k})" for k, shape in shapes.items() if self.kind in ("auto", k))
            raise ValueError(f"the estimator returned a flow of shape {flow.shape} on case {case!r} ({asked_for}); "
                             f"expected {expected} in px per dt for a {w} x {h} px image")
        return np.broadcast_to(flow, (h, w, 2)) if self.kind == "global" else flow


# -- the transformations of the invariance laws -----------------------------------------------------------------------


def _mirrored(events: Events) -> Events:
    return _events(events, events.width - 1 - events.x.astype(np.int64), events.y, events.t, events.p)


def _mirrored_field(flow: np.ndarray) -> np.ndarray:
    return flow[:, ::-1] * np.array([-1.0, 1.0])


def _rotated(events: Events) -> Events:
    """The quarter turn x towards y (clockwise on screen): ``(x, y) -> (H - 1 - y, x)`` in a W x H image."""
    return _events(events, events.height - 1 - events.y.astype(np.int64), events.x, events.t, events.p,
                   shape=(events.width, events.height))


def _rotated_field(flow: np.ndarray) -> np.ndarray:
    turned = np.rot90(flow, -1, axes=(0, 1))
    return np.stack([-turned[..., 1], turned[..., 0]], axis=-1)


def _rounded(events: Events) -> Events:
    t = np.round(events.t / TIMESTAMP_RESOLUTION) * TIMESTAMP_RESOLUTION
    return _events(events, events.x, events.y, t, events.p)


def _shuffled_ties(events: Events) -> Events:
    """The events in time order with those that share a timestamp in a random order."""
    order = np.lexsort((np.random.default_rng(ORDER_SEED).permutation(len(events)), events.t))
    return _events(events, events.x[order], events.y[order], events.t[order], events.p[order])


def _mean_distance(flow: np.ndarray, other: np.ndarray, mask: np.ndarray) -> tuple[float, int]:
    """Mean of ``|flow - other|`` over ``mask`` where both are finite (NaN over no pixel), and the pixel count."""
    distance = np.linalg.norm(flow - other, axis=-1)[mask]
    distance = distance[np.isfinite(distance)]
    return (float(distance.mean()) if distance.size else math.nan), int(distance.size)


# -- the laws ---------------------------------------------------------------------------------------------------------


@dataclass
class _Run:
    """One case under check: its simulation and the estimator's answer on its own events (asked once)."""

    sim: _Simulated
    window: Window
    call: _Caller

    @property
    def name(self) -> str:
        return self.sim.case.name

    def ask(self, events: Events, window: Window, law: str) -> np.ndarray:
        return self.call(events, window, self.name, f"law {law!r}")

    @functools.cached_property
    def base(self) -> np.ndarray:
        """(H, W, 2) px per dt: the estimate on the case's own events and window."""
        return self.call(self.sim.events, self.window, self.name, "its own events")

    def finite_mask(self) -> np.ndarray:
        return self.sim.mask & np.isfinite(self.base).all(axis=-1)


def _coverage(run: _Run) -> tuple[float, str]:
    n = int(run.sim.mask.sum())
    covered = int(run.finite_mask().sum())
    return (covered / n if n else math.nan), f"{covered} of {n} px"


def _accuracy(run: _Run) -> tuple[float, str]:
    mask = run.finite_mask()
    return average_endpoint_error(run.base, run.sim.truth, mask), f"{int(mask.sum())} px"


def _planar_angles(flow: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Angles in degrees between 2-D flows (..., 2); a zero estimate counts as 180 (no direction)."""
    cross = flow[:, 0] * truth[:, 1] - flow[:, 1] * truth[:, 0]
    dot = np.einsum("ij,ij->i", flow, truth)
    angles = np.degrees(np.abs(np.arctan2(cross, dot)))
    return np.where(np.linalg.norm(flow, axis=-1) > 0, angles, 180.0)


def _direction(run: _Run) -> tuple[float, str]:
    mask = run.finite_mask()
    angles = _planar_angles(run.base[mask], run.sim.truth[mask])
    return (float(np.median(angles)) if angles.size else math.nan), f"{angles.size} px"


def _dt_law(run: _Run) -> tuple[float, str] | None:
    if np.hypot(*run.sim.case.flow) > DT_LAW_MAX_SPEED:
        return None
    w = run.window
    doubled = run.ask(run.sim.events, Window(w.t0, w.tau, 2 * w.dt), "dt_law")
    figure, n = _mean_distance(doubled / 2, run.base, run.sim.mask)
    return figure, f"{n} px"


def _polarity(run: _Run) -> tuple[float, str]:
    ev = run.sim.events
    swapped = run.ask(_events(ev, ev.x, ev.y, ev.t, -ev.p.astype(np.int8)), run.window, "polarity")
    figure, n = _mean_distance(swapped, run.base, run.sim.mask)
    return figure, f"{n} px"


def _event_order(run: _Run) -> tuple[float, str]:
    rounded = _rounded(run.sim.events)
    ties = len(rounded) - np.unique(rounded.t).size
    reference = run.ask(rounded, run.window, "event_order")
    shuffled = run.ask(_shuffled_ties(rounded), run.window, "event_order")
    figure, n = _mean_distance(shuffled, reference, run.sim.mask)
    return figure, f"{n} px, {ties} events share a timestamp"


def _time_offset(run: _Run) -> tuple[float, str]:
    ev, w = run.sim.events, run.window
    shifted = run.ask(_events(ev, ev.x, ev.y, ev.t + TIME_OFFSET, ev.p), Window(w.t0 + TIME_OFFSET, w.tau, w.dt),
                      "time_offset")
    figure, n = _mean_distance(shifted, run.base, run.sim.mask)
    return figure, f"{n} px"


def _mirror(run: _Run) -> tuple[float, str]:
    mirrored = run.ask(_mirrored(run.sim.events), run.window, "mirror")
    figure, n = _mean_distance(mirrored, _mirrored_field(run.base), run.sim.mask[:, ::-1])
    return figure, f"{n} px"


def _rotation(run: _Run) -> tuple[float, str]:
    rotated = run.ask(_rotated(run.sim.events), run.window, "rotation")
    figure, n = _mean_distance(rotated, _rotated_field(run.base), np.rot90(run.sim.mask, -1))
    return figure, f"{n} px"


def _scale(runs: list[_Run]) -> tuple[float, str]:
    """One least-squares gain over the pixels of all cases: a scale or unit bug scales every case alike,
    and pooling keeps one case's inaccuracy (the accuracy law's business) from reading as a scale error."""
    along, norm, gains = 0.0, 0.0, []
    for run in runs:
        mask = run.finite_mask()
        a = float(np.sum(run.base[mask] * run.sim.truth[mask]))
        b = float(np.sum(run.sim.truth[mask] ** 2))
        along, norm = along + a, norm + b
        gains.append(f"{run.name} {a / b:.3g}" if b else f"{run.name} -")
    gain = along / norm if norm else math.nan
    return abs(gain - 1.0), f"gain {gain:.4g}; per case: " + ", ".join(gains)


_PER_CASE_LAWS: dict[str, Callable[[_Run], tuple[float, str] | None]] = {
    "coverage": _coverage, "accuracy": _accuracy, "direction": _direction, "dt_law": _dt_law,
    "polarity": _polarity, "event_order": _event_order, "time_offset": _time_offset, "mirror": _mirror,
    "rotation": _rotation,
}
_POOLED_LAWS: dict[str, Callable[[list[_Run]], tuple[float, str]]] = {"scale": _scale}


def _held(name: str, figure: float, bound: float) -> bool:
    if math.isnan(figure):
        return False
    return figure >= bound if name == "coverage" else figure <= bound


# -- the check --------------------------------------------------------------------------------------------------------


def _chosen(properties: Iterable[str] | None) -> list[str]:
    if properties is None:
        return list(PROPERTIES)
    properties = [properties] if isinstance(properties, str) else list(properties)
    unknown = [p for p in properties if p not in PROPERTIES]
    if unknown:
        raise ValueError(f"unknown properties {unknown}; expected some of {list(PROPERTIES)}")
    return [p for p in PROPERTIES if p in properties]


def _bounds(bounds: Mapping[str, float] | None) -> dict[str, float]:
    merged = dict(DEFAULT_BOUNDS)
    for name, value in (bounds or {}).items():
        if name not in PROPERTIES:
            raise ValueError(f"unknown property {name!r} in bounds; expected some of {list(PROPERTIES)}")
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
            raise ValueError(f"bound of {name!r} must be a finite number >= 0, got {value!r}")
        merged[name] = float(value)
    return merged


def _check_window(window: Window, laws: list[str]) -> Window:
    if not isinstance(window, Window):
        raise TypeError(f"window must be an estimator.Window, got {type(window).__name__}")
    if window.start < SIMULATION_LEAD - 1e-9:
        raise ValueError(f"window must start at least {SIMULATION_LEAD} s after 0 (the simulation starts "
                         f"that long before it), got start t0 - tau = {window.start!r} s")
    if "dt_law" in laws and not 2 * window.dt < window.tau:
        raise ValueError(f"the dt law doubles dt, which must stay shorter than tau: got dt={window.dt!r} s, "
                         f"tau={window.tau!r} s; leave 'dt_law' out of properties or shorten dt")
    return window


def _check_shape(shape: tuple[int, int]) -> tuple[int, int]:
    sides = tuple(shape)
    if len(sides) != 2 or not all(isinstance(s, (int, np.integer)) and s >= MIN_SIDE for s in sides):
        raise ValueError(f"shape must be (H, W), two integers >= {MIN_SIDE} px, got {shape!r}")
    return int(sides[0]), int(sides[1])


def check_estimator(
    estimate: Callable[[Events, Window], Any], *, kind: str = "auto", properties: Iterable[str] | None = None,
    bounds: Mapping[str, float] | None = None, window: Window = Window(CHECK_T0),
    shape: tuple[int, int] = CHECK_SHAPE, cases: tuple[CheckCase, ...] = CHECK_CASES,
) -> CheckReport:
    """Run the laws of :data:`PROPERTIES` against an event-based flow estimator.

    Parameters
    ----------
    estimate : callable
        ``estimate(events, window) -> flow``: ``events`` a :class:`tsmsim.events.Events` holding exactly
        the events of ``(window.start, window.end]`` (time-sorted, polarity +/-1), ``window`` an
        :class:`estimator.Window` (seconds); ``flow`` in px per ``window.dt``, either ``(H, W, 2)``
        (dense, ``H, W = events.height, events.width``, ``[..., 0]`` along x, NaN where there is no
        estimate) or ``(2,)`` (one global flow ``(u, v)``). Some laws pass other images: the rotation
        law a ``W x H`` one.
    kind : {"auto", "dense", "global"}
        What the estimator returns; ``"auto"``: the first answer's shape decides, and later answers
        must keep it.
    properties : iterable of str, optional
        The laws to check, keys of :data:`PROPERTIES` (default all); they run in that order.
    bounds : mapping of str to float, optional
        Bounds replacing those of :data:`DEFAULT_BOUNDS`, by law.
    window : estimator.Window
        The window of every case (default ``t0`` = :data:`CHECK_T0` with the paper's ``tau`` = 50 ms,
        ``dt`` = 5 ms). The cases' flows are in px per ``dt``, so their speeds in px/s follow ``dt``;
        ``window.start`` must be at least :data:`SIMULATION_LEAD`, and the dt law needs ``2 dt < tau``.
    shape : (H, W)
        Image shape of the cases, px, each side at least :data:`MIN_SIDE` (default :data:`CHECK_SHAPE`).
    cases : tuple of CheckCase
        The scenes, simplest first (default :data:`CHECK_CASES`). Each is simulated noise-free once
        per window and shape, and cached.

    Returns
    -------
    CheckReport
        Every law's figure on every case; ``report.raise_on_failure()`` turns failures into an
        :class:`EstimatorCheckError` whose message is the table of failures.

    Raises
    ------
    EstimatorCallError
        If the estimator raises (chained, naming the case and law).
    ValueError
        If the estimator returns a flow of another shape (naming the shape, the case and what was
        expected); for an unknown property or ``kind``, a bad bound, or a window or shape the cases
        cannot use.

    Examples
    --------
    >>> from estimator import estimate_flow
    >>> report = check_estimator(lambda events, window: estimate_flow(events, events.shape, window).flow)
    >>> report.passed
    True
    """
    if kind not in ("auto", "dense", "global"):
        raise ValueError(f"kind must be 'auto', 'dense' or 'global', got {kind!r}")
    if not cases:
        raise ValueError("cases must hold at least one CheckCase")
    laws = _chosen(properties)
    limits = _bounds(bounds)
    window = _check_window(window, laws)
    call = _Caller(estimate, kind)
    shape = _check_shape(shape)
    runs = [_Run(_simulate(case, window, shape), window, call) for case in cases]
    results = []
    for name in laws:
        if name in _POOLED_LAWS:
            figure, detail = _POOLED_LAWS[name](runs)
            results.append(PropertyResult(name, "all cases", figure, limits[name],
                                          _held(name, figure, limits[name]), detail))
            continue
        for run in runs:
            measured = _PER_CASE_LAWS[name](run)
            if measured is None:
                continue
            figure, detail = measured
            results.append(PropertyResult(name, run.name, figure, limits[name],
                                          _held(name, figure, limits[name]), detail))
    return CheckReport(tuple(results), call.kind, tuple(cases))
