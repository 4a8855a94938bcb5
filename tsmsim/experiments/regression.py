"""Regression baselines: record the comparison's metrics once, check every later run against them.

:func:`record` runs :func:`~tsmsim.experiments.comparison.compare_methods` on
what a :class:`RunSpec` names (scenes or scene sets, method specs, noise
settings, the window and the seed) and keeps, per ``(scene, noise, method)``,
the accuracy metrics (AEE, outliers above 0.5 and 3 px, angular error), the
number of pixels scored and the wall time. :func:`write_baseline` stores it
as a small versioned JSON file (:func:`baseline_text`); :func:`check` reads
the spec back from the file, runs exactly that again and :func:`compare`\\ s
the two into a :class:`RegressionReport`.

Verdicts, metric by metric (every metric is an error: lower is better):

* ``worse``: above the baseline by more than its :class:`Tolerance`
  (``max(absolute, relative * |baseline|)``); any such metric fails the check;
* ``better``: below it by more than the tolerance; the check passes and asks
  for the baseline to be re-recorded;
* ``same``: within the tolerance either way;
* ``changed``: the number of pixels scored differs (the simulation or the
  mask changed); not gated, asks for a re-record;
* ``missing``: an estimate in the baseline that the run no longer makes (a
  scene, method or noise setting that is gone); fails the check;
* ``new``: an estimate the run makes that the baseline lacks (a scene added
  to a set); not gated, asks for a re-record;
* ``faster``/``slower``: wall time, shown and never gated.

The file is deterministic: the same code writes the same bytes, except for
the ``milliseconds`` of each row, the wall time, which the comparison never
gates on (keys in a fixed order, metrics rounded to :data:`SIGNIFICANT_DIGITS`
significant digits, times to 0.1 ms). A file of another
:data:`FORMAT_VERSION` is refused.
"""

from __future__ import annotations

import json
import math
import os
import shlex
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from estimator import Window
from tsmsim import __version__
from tsmsim.experiments.cases import DEFAULT_T0, noise_setting
from tsmsim.experiments.comparison import Row, compare_methods, method_spec
from tsmsim.experiments.scene_sets import SCENE_SETS, own_scene_dicts, scene_set
from tsmsim.io import write_atomically
from tsmsim.scene import Scene, load_scene, scene_from_dict

__all__ = [
    "ACCURACY_METRICS",
    "DEFAULT_TOLERANCES",
    "FORMAT_VERSION",
    "SIGNIFICANT_DIGITS",
    "TIME_DISPLAY_TOLERANCE",
    "VERDICTS",
    "Baseline",
    "Entry",
    "ProgressCallback",
    "RegressionReport",
    "RunSpec",
    "Tolerance",
    "baseline_text",
    "check",
    "compare",
    "parse_tolerance",
    "read_baseline",
    "record",
    "record_command",
    "write_baseline",
]

FORMAT_VERSION = 1
"""Version of the baseline file's layout; :func:`read_baseline` refuses any other."""

SIGNIFICANT_DIGITS = 6
"""Significant digits of the metrics in the file: far below every tolerance, and stable bytes."""

ACCURACY_METRICS = ("aee", "outlier_pct_0_5px", "outlier_pct_3px", "angular_error_deg")
"""The gated metrics, fields of :class:`~tsmsim.experiments.comparison.Row`; all errors, lower is better."""

_COUNT = "n_pixels"
_TIME = "milliseconds"
_UNITS = {"aee": "px", "outlier_pct_0_5px": "points", "outlier_pct_3px": "points", "angular_error_deg": "deg"}
_COLUMNS = ("scene", "noise", "method", "metric", "baseline", "now", "change", "verdict")
_NUMERIC = {"baseline", "now", "change"}
_KEY_FIELDS = ("scene", "noise", "method")

VERDICTS = ("worse", "missing", "better", "changed", "new", "faster", "slower", "same")
"""Every verdict of an :class:`Entry`, in the order the report sorts them."""


@dataclass(frozen=True)
class Tolerance:
    """How far a metric may move from its baseline and still be ``same``.

    Attributes
    ----------
    absolute : float
        In the metric's unit (px per dt, percentage points, degrees, ms), ``>= 0``.
    relative : float
        A fraction of the baseline's value (0.05 = 5 %), ``>= 0``.
    """

    absolute: float
    relative: float

    def __post_init__(self) -> None:
        for name in ("absolute", "relative"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"tolerance {name} must be a finite number >= 0, got {value!r}")

    def limit(self, baseline: float) -> float:
        """The largest change allowed from ``baseline``: ``max(absolute, relative * |baseline|)``."""
        return max(self.absolute, self.relative * abs(baseline))


DEFAULT_TOLERANCES = {
    "aee": Tolerance(0.01, 0.05),
    "outlier_pct_0_5px": Tolerance(0.5, 0.05),
    "outlier_pct_3px": Tolerance(0.5, 0.05),
    "angular_error_deg": Tolerance(0.2, 0.05),
}
"""Default tolerance of each gated metric: AEE 0.01 px per dt or 5 %, outliers 0.5 percentage
points or 5 %, angular error 0.2 deg or 5 %, whichever is larger. Far above the run-to-run and
thread-count variation (see docs/regression.md) and below the smallest change worth a look."""

TIME_DISPLAY_TOLERANCE = Tolerance(5.0, 0.25)
"""Wall time within 5 ms or 25 % of the baseline's is ``same``, else ``faster``/``slower``: display only."""


@dataclass(frozen=True)
class RunSpec:
    """What a baseline runs: stored in its header, run again by :func:`check`.

    Attributes
    ----------
    scenes : tuple of str
        Scene-set names (:data:`~tsmsim.experiments.scene_sets.SCENE_SETS`, expanded afresh at
        every run, so a scene added to a set shows as ``new``), catalogue or own scene names, or
        TOML files.
    methods : tuple of str
        Method specs, ``[LABEL=]METHOD[:VARIANT][,KEY=VALUE]...``
        (:func:`~tsmsim.experiments.comparison.method_spec`).
    noise : tuple of str
        Noise settings (:data:`~tsmsim.experiments.cases.NOISE_SETTINGS`).
    window : estimator.Window
        The estimation window, seconds.
    seed : int
        Seed of every simulation.
    """

    scenes: tuple[str, ...] = ("catalogue",)
    methods: tuple[str, ...] = ("surface_matching", "variance")
    noise: tuple[str, ...] = ("none",)
    window: Window = Window(DEFAULT_T0)
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("scenes", "methods", "noise"):
            values = getattr(self, name)
            if isinstance(values, str) or not all(isinstance(v, str) and v.strip() for v in values) or not values:
                raise ValueError(f"run {name} must be a non-empty list of non-empty strings, got {values!r}")
            object.__setattr__(self, name, tuple(values))
        if not isinstance(self.window, Window):
            raise TypeError(f"run window must be an estimator.Window, got {type(self.window).__name__}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise ValueError(f"run seed must be an integer, got {self.seed!r}")


@dataclass(frozen=True)
class Baseline:
    """The recorded rows of a :class:`RunSpec`.

    Attributes
    ----------
    spec : RunSpec
        What was run.
    rows : tuple of Row
        One per ``(scene, noise, method label)``, in the order of the run; ``label`` is the method.
    tsmsim_version : str
        The version that recorded it (informative; not checked).
    """

    spec: RunSpec
    rows: tuple[Row, ...]
    tsmsim_version: str = __version__


def _scenes(names: Iterable[str], notes: list[str] | None) -> list[Scene]:
    """The scenes ``names`` stand for, first of each name kept; unloadable ones noted (or raised if no notes)."""
    found: dict[str, Scene] = {}
    own = {data["name"]: data for data in own_scene_dicts()}  # cheap: building all own scenes takes seconds
    for name in names:
        try:
            if name in SCENE_SETS:
                scenes = scene_set(name)
            elif name in own:
                scenes = [scene_from_dict(own[name], source=f"own_scenes:{name}")]
            else:
                scenes = [load_scene(name)]
        except ValueError as err:
            if notes is None:
                raise
            notes.append(f"scene {name!r} cannot be loaded: {err}")
            continue
        for scene in scenes:
            found.setdefault(scene.name, scene)
    return list(found.values())


def _valid(values: Iterable[str], parse: Callable, what: str, notes: list[str] | None) -> list:
    """``parse(v)`` of each value; those it refuses noted (or raised if no notes)."""
    out = []
    for value in values:
        try:
            out.append(parse(value))
        except ValueError as err:
            if notes is None:
                raise
            notes.append(f"{what} {value!r} cannot be run: {err}")
    return out


ProgressCallback = Callable[[int, int, Row], None]
"""``progress(done, total, row)``: called after each estimate, ``done`` of ``total``."""


def _run(spec: RunSpec, notes: list[str] | None, progress: ProgressCallback | None) -> list[Row]:
    methods = _valid(spec.methods, method_spec, "method", notes)
    noise = [setting.name for setting in _valid(spec.noise, noise_setting, "noise setting", notes)]
    scenes = _scenes(spec.scenes, notes)
    total = len(scenes) * len(methods) * len(noise)
    if total == 0:
        return []
    done = []

    def step(row: Row) -> None:
        done.append(row)
        progress(len(done), total, row)

    return compare_methods(scenes, methods, noise=tuple(noise), window=spec.window, seed=spec.seed,
                           frame_reference=False, progress=None if progress is None else step)


def record(spec: RunSpec = RunSpec(), *, progress: ProgressCallback | None = None) -> Baseline:
    """Run ``spec`` and keep its rows as a baseline.

    Parameters
    ----------
    spec : RunSpec
        Scenes, methods, noise settings, window and seed (default: the catalogue, both dense
        methods at their defaults, noise-free, ``t0`` = 50 ms, tau = 50 ms, dt = 5 ms, seed 0).
    progress : callable, optional
        ``progress(done, total, row)`` after each estimate.

    Returns
    -------
    Baseline

    Raises
    ------
    ValueError
        A scene that cannot be loaded, a method spec or noise setting that is unknown, or two
        methods with the same label.
    """
    return Baseline(spec, tuple(_run(spec, None, progress)))


def _rounded(value: float) -> float | None:
    """``value`` to :data:`SIGNIFICANT_DIGITS` significant digits; None for NaN (JSON has none)."""
    return None if math.isnan(value) else float(f"{value:.{SIGNIFICANT_DIGITS}g}")


def _row_json(row: Row) -> dict:
    return {"scene": row.scene, "noise": row.noise, "method": row.label,
            **{name: _rounded(getattr(row, name)) for name in ACCURACY_METRICS},
            _COUNT: int(row.n_pixels), _TIME: round(row.milliseconds, 1)}


def baseline_text(baseline: Baseline) -> str:
    """The JSON text of ``baseline``: the same bytes for the same metrics (see the module notes)."""
    spec = baseline.spec
    data = {
        "format_version": FORMAT_VERSION,
        "tsmsim_version": baseline.tsmsim_version,
        "spec": {"scenes": list(spec.scenes), "methods": list(spec.methods), "noise": list(spec.noise),
                 "window": {"t0": spec.window.t0, "tau": spec.window.tau, "dt": spec.window.dt},
                 "seed": spec.seed},
        "rows": [_row_json(row) for row in baseline.rows],
    }
    return json.dumps(data, indent=1, allow_nan=False) + "\n"  # key order fixed here, so the bytes are too


def write_baseline(path: str | os.PathLike, baseline: Baseline) -> Path:
    """Write :func:`baseline_text` to ``path`` atomically, replacing any file there.

    Check the path with :func:`tsmsim.io.check_output` before the run that makes the baseline.

    Returns
    -------
    pathlib.Path
        The path written.

    Raises
    ------
    OutputError
        The folder does not exist or the operating system refuses the file (nothing is left behind).
    """
    return write_atomically(path, baseline_text(baseline).encode("utf-8"))


_KINDS = {str: "a string", int: "an integer", list: "a list", dict: "an object", (int, float): "a number"}


def _field(data: dict, key: str, kind: type | tuple, where: str):
    """``data[key]``, which must be of ``kind`` (a key of :data:`_KINDS`; JSON's true and false are not numbers)."""
    if not isinstance(data, dict) or key not in data:
        raise ValueError(f"{where}: no key {key!r}")
    value = data[key]
    if not isinstance(value, kind) or isinstance(value, bool):
        raise ValueError(f"{where}: {key!r} must be {_KINDS[kind]}, got {value!r}")
    return value


def _metric(data: dict, key: str, where: str) -> float:
    """A number of the file; null (how JSON stores NaN here) reads as NaN."""
    if isinstance(data, dict) and key in data and data[key] is None:
        return math.nan
    return float(_field(data, key, (int, float), where))


def _row_from(data: dict, where: str) -> Row:
    keys = [_field(data, key, str, where) for key in _KEY_FIELDS]
    return Row(*keys, *(_metric(data, name, where) for name in ACCURACY_METRICS),
               _field(data, _COUNT, int, where), _metric(data, _TIME, where))


def _spec_from(data: dict, where: str) -> RunSpec:
    window = _field(data, "window", dict, where)
    try:
        return RunSpec(tuple(_field(data, "scenes", list, where)), tuple(_field(data, "methods", list, where)),
                       tuple(_field(data, "noise", list, where)),
                       Window(*(_field(window, key, (int, float), f"{where} window") for key in ("t0", "tau", "dt"))),
                       _field(data, "seed", int, where))
    except (ValueError, TypeError) as err:
        raise ValueError(f"{where}: {err}") from None


def read_baseline(path: str | os.PathLike) -> Baseline:
    """Read a baseline file written by :func:`write_baseline`.

    Raises
    ------
    FileNotFoundError
        No such file.
    ValueError
        Not JSON, another :data:`FORMAT_VERSION`, a missing or mistyped key, or two rows for
        one ``(scene, noise, method)``; the message names the file and the key.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"{path}: not a baseline file (not JSON text: {err})") from None
    if not isinstance(data, dict) or "format_version" not in data:
        raise ValueError(f"{path}: not a baseline file (no 'format_version')")
    version = data["format_version"]
    if version != FORMAT_VERSION:
        raise ValueError(f"{path}: baseline format version {version!r}; this tsmsim ({__version__}) reads version "
                         f"{FORMAT_VERSION} only; re-record it (tsmsim regress record {path} --force)")
    where = str(path)
    spec = _spec_from(_field(data, "spec", dict, where), f"{where} spec")
    rows = tuple(_row_from(row, f"{where} row {i}") for i, row in enumerate(_field(data, "rows", list, where)))
    keys = [_key(row) for row in rows]
    for key in keys:
        if keys.count(key) > 1:
            raise ValueError(f"{where}: two rows for scene {key[0]!r}, noise {key[1]!r}, method {key[2]!r}")
    return Baseline(spec, rows, _field(data, "tsmsim_version", str, where))


def _key(row: Row) -> tuple[str, str, str]:
    return row.scene, row.noise, row.label


@dataclass(frozen=True)
class Entry:
    """One metric of one estimate, now against the baseline.

    Attributes
    ----------
    scene, noise, method : str
        The estimate.
    metric : str
        A field of :class:`~tsmsim.experiments.comparison.Row` (``aee``, ..., ``n_pixels``,
        ``milliseconds``).
    baseline, now : float or None
        The values (NaN where undefined); None where the estimate is ``missing`` or ``new``.
    verdict : str
        One of :data:`VERDICTS` (see the module notes).
    """

    scene: str
    noise: str
    method: str
    metric: str
    baseline: float | None
    now: float | None
    verdict: str

    @property
    def change(self) -> float | None:
        """``now - baseline``, or None where either is absent."""
        if self.baseline is None or self.now is None:
            return None
        return self.now - self.baseline


def _accuracy_verdict(base: float, now: float, tolerance: Tolerance) -> str:
    if math.isnan(base) or math.isnan(now):
        return "same" if math.isnan(base) and math.isnan(now) else ("better" if math.isnan(base) else "worse")
    change, limit = now - base, tolerance.limit(base)
    return "worse" if change > limit else "better" if change < -limit else "same"


def _time_verdict(base: float, now: float) -> str:
    if math.isnan(base) or math.isnan(now) or abs(now - base) <= TIME_DISPLAY_TOLERANCE.limit(base):
        return "same"
    return "slower" if now > base else "faster"


def _entries(base: Row, now: Row, tolerances: Mapping[str, Tolerance]) -> list[Entry]:
    out = [Entry(*_key(base), name, getattr(base, name), getattr(now, name),
                 _accuracy_verdict(getattr(base, name), getattr(now, name), tolerances[name]))
           for name in ACCURACY_METRICS]
    out.append(Entry(*_key(base), _COUNT, base.n_pixels, now.n_pixels,
                     "same" if base.n_pixels == now.n_pixels else "changed"))
    out.append(Entry(*_key(base), _TIME, base.milliseconds, now.milliseconds,
                     _time_verdict(base.milliseconds, now.milliseconds)))
    return out


def _tolerances(overrides: Mapping[str, Tolerance] | None) -> dict[str, Tolerance]:
    merged = dict(DEFAULT_TOLERANCES)
    for name, tolerance in (overrides or {}).items():
        if name not in DEFAULT_TOLERANCES:
            raise ValueError(f"no tolerance for {name!r}; the gated metrics are {', '.join(ACCURACY_METRICS)}")
        if not isinstance(tolerance, Tolerance):
            raise TypeError(f"tolerance of {name} must be a Tolerance, got {type(tolerance).__name__}")
        merged[name] = tolerance
    return merged


@dataclass(frozen=True)
class RegressionReport:
    """What changed between a baseline and a run of its spec.

    Attributes
    ----------
    entries : tuple of Entry
        Every metric of every estimate in either (an estimate only in one: one ``aee`` entry,
        ``missing`` or ``new``).
    spec : RunSpec
        The baseline's spec, for the re-record command.
    source : str
        The baseline file, as the report names it.
    tolerances : dict
        The tolerance of each gated metric.
    notes : tuple of str
        Scenes, methods or noise settings of the spec that could not be run.
    """

    entries: tuple[Entry, ...]
    spec: RunSpec
    source: str = "BASELINE.json"
    tolerances: dict = field(default_factory=lambda: dict(DEFAULT_TOLERANCES))
    notes: tuple[str, ...] = ()

    def _with(self, verdict: str) -> list[Entry]:
        return [e for e in self.entries if e.verdict == verdict]

    @property
    def worse(self) -> list[Entry]:
        """Metrics worse than their tolerance allows."""
        return self._with("worse")

    @property
    def better(self) -> list[Entry]:
        """Metrics better than their tolerance."""
        return self._with("better")

    @property
    def missing(self) -> list[Entry]:
        """Estimates of the baseline that the run did not make."""
        return self._with("missing")

    @property
    def new(self) -> list[Entry]:
        """Estimates of the run that the baseline lacks."""
        return self._with("new")

    @property
    def changed(self) -> list[Entry]:
        """Estimates whose number of scored pixels differs."""
        return self._with("changed")

    @property
    def passed(self) -> bool:
        """No metric worse than its tolerance and no estimate missing."""
        return not (self.worse or self.missing)

    @property
    def needs_rerecord(self) -> bool:
        """Something is better, new or changed: the baseline no longer says what the code does."""
        return bool(self.better or self.new or self.changed)

    def rerecord_command(self) -> str:
        """The command that records this baseline's spec again over :attr:`source`."""
        return record_command(self.source, self.spec)

    def to_markdown(self, all_rows: bool = False) -> str:
        """The table of changed metrics, worst first, and the summary; a verdict line ends it.

        Columns: scene, noise, method, metric, baseline, now, change (absolute and relative),
        verdict. With ``all_rows`` every metric of every estimate is listed in the run's order,
        times included; otherwise the summary gives the times' totals only.
        """
        if all_rows:
            shown = list(self.entries)
        else:  # worst first; stable, so in the run's order within a verdict
            shown = sorted((e for e in self.entries if e.metric != _TIME and e.verdict != "same"),
                           key=lambda e: VERDICTS.index(e.verdict))
        lines = [[e.scene, e.noise, e.method, e.metric, _number(e.baseline, e.metric), _number(e.now, e.metric),
                  _change(e), e.verdict] for e in shown]
        parts = [_table(lines) if lines else "no metric moved beyond its tolerance"]
        parts += [f"note: {note}" for note in self.notes]
        parts += [self._summary(), *self._times(), self._verdict()]
        return "\n".join(parts)

    def __str__(self) -> str:
        return self.to_markdown()

    def _summary(self) -> str:
        n = len({(e.scene, e.noise, e.method) for e in self.entries})
        counts = ", ".join(f"{len(self._with(v))} {v}" for v in ("worse", "better", "changed", "missing", "new"))
        limits = "; ".join(f"{name} {t.absolute:g} {_UNITS[name]} or {t.relative:.0%}"
                           for name, t in self.tolerances.items())
        return f"{n} estimates against {self.source}: {counts} (tolerances: {limits})"

    def _times(self) -> list[str]:
        out = []
        for method in dict.fromkeys(e.method for e in self.entries if e.metric == _TIME):
            pairs = [(e.baseline, e.now) for e in self.entries if e.metric == _TIME and e.method == method]
            base, now = (sum(p[i] for p in pairs) / 1e3 for i in (0, 1))
            out.append(f"time of {method}: {now:.1f} s now, {base:.1f} s in the baseline "
                       f"({_relative(now - base, base)}; shown, never gated)")
        return out

    def _verdict(self) -> str:
        command = self.rerecord_command()
        if not self.passed:
            return (f"FAILED: {_plural(len(self.worse), 'metric')} worse than the tolerance, "
                    f"{_plural(len(self.missing), 'estimate')} missing; if the change is intended, re-record the "
                    f"baseline in the same change and say so: {command}")
        if self.needs_rerecord:
            return f"passed; results improved or changed: please re-record the baseline: {command}"
        return "passed"


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


def _table(lines: list[list[str]]) -> str:
    """A Markdown table of :data:`_COLUMNS`, the numbers right-aligned."""
    rule = ["---:" if name in _NUMERIC else "---" for name in _COLUMNS]
    return "\n".join("| " + " | ".join(cells) + " |" for cells in [list(_COLUMNS), rule, *lines])


def _number(value: float | None, metric: str) -> str:
    if value is None:
        return "-"
    return f"{value:.1f}" if metric == _TIME else f"{value:.6g}"


def _relative(change: float, base: float) -> str:
    return f"{change / base:+.1%}" if base else "n/a"


def _change(entry: Entry) -> str:
    change = entry.change
    if change is None or math.isnan(change):
        return "-"
    if entry.metric == _COUNT:
        return f"{change:+.0f}"
    text = f"{change:+.1f}" if entry.metric == _TIME else f"{change:+.4g}"
    return f"{text} ({_relative(change, entry.baseline)})"


def compare(baseline: Baseline, rows: Iterable[Row], *, tolerances: Mapping[str, Tolerance] | None = None,
            source: str = "BASELINE.json", notes: Iterable[str] = ()) -> RegressionReport:
    """Compare the rows of a run with the baseline's, metric by metric.

    Parameters
    ----------
    baseline : Baseline
        The recorded rows.
    rows : iterable of Row
        The rows of a run (``label`` is the method).
    tolerances : mapping of str to Tolerance, optional
        Overrides of :data:`DEFAULT_TOLERANCES`, by metric.
    source : str
        How the report names the baseline (its file).
    notes : iterable of str
        Lines for the report (what could not be run).

    Returns
    -------
    RegressionReport
        Entries in the baseline's order, then the run's new estimates.
    """
    merged = _tolerances(tolerances)
    now = {_key(row): row for row in rows}
    entries: list[Entry] = []
    for base in baseline.rows:
        if _key(base) in now:
            entries += _entries(base, now.pop(_key(base)), merged)
        else:
            entries.append(Entry(*_key(base), "aee", base.aee, None, "missing"))
    entries += [Entry(*key, "aee", None, row.aee, "new") for key, row in now.items()]
    return RegressionReport(tuple(entries), baseline.spec, source, merged, tuple(notes))


def check(baseline: Baseline, *, tolerances: Mapping[str, Tolerance] | None = None, source: str = "BASELINE.json",
          progress: ProgressCallback | None = None) -> RegressionReport:
    """Run the baseline's spec again and :func:`compare` the rows.

    Scenes, methods or noise settings of the spec that can no longer be run are noted in the
    report and their estimates come out ``missing``. Parameters are those of :func:`compare`
    and :func:`record`.
    """
    notes: list[str] = []
    rows = _run(baseline.spec, notes, progress)
    return compare(baseline, rows, tolerances=tolerances, source=source, notes=notes)


def parse_tolerance(text: str) -> tuple[str, Tolerance]:
    """Read ``METRIC=ABSOLUTE[,RELATIVE]`` (relative as a fraction, ``0.05`` = 5 %; default the metric's).

    Examples
    --------
    >>> parse_tolerance("aee=0.02,0.1")
    ('aee', Tolerance(absolute=0.02, relative=0.1))
    """
    name, sep, values = text.partition("=")
    name = name.strip()
    if not sep or name not in DEFAULT_TOLERANCES:
        raise ValueError(f"tolerance {text!r}: expected METRIC=ABSOLUTE[,RELATIVE] with METRIC one of "
                         f"{', '.join(ACCURACY_METRICS)}")
    absolute, _, relative = values.partition(",")
    try:
        return name, Tolerance(float(absolute), float(relative) if relative else DEFAULT_TOLERANCES[name].relative)
    except ValueError as err:
        raise ValueError(f"tolerance {text!r}: {err}") from None


def record_command(path: str | os.PathLike, spec: RunSpec) -> str:
    """The ``tsmsim regress record`` command line that records ``spec`` over ``path``."""
    default, window = RunSpec(), spec.window
    words = ["tsmsim", "regress", "record", os.fspath(path), "--scenes", *spec.scenes, "--methods", *spec.methods,
             "--noise", *spec.noise]
    for name in ("t0", "tau", "dt"):
        if getattr(window, name) != getattr(default.window, name):
            words += [f"--{name}", repr(getattr(window, name))]
    if spec.seed != default.seed:
        words += ["--seed", str(spec.seed)]
    return shlex.join([*words, "--force"])
