"""Datasets: sweeps of scenes, textures, motions, sensors and seeds, simulated in parallel and resumable.

A sweep file (TOML, documented in ``docs/batch.md``) names the runs of a
dataset, either as the product of value lists (``mode = "product"``, the
``[sweep.axes]`` table) or as an explicit list (``mode = "list"``,
``[[sweep.runs]]``). A run is a scene (a catalogue name, or a TOML file
relative to the sweep file) with optional overrides of its camera, of its
layers' textures and motions, and of its duration, simulated with one sensor
and one seed. The overrides are applied to the scene's TOML table before it
is loaded, so the scene loader validates them like any scene key; every run
of a sweep is validated, scene included, before anything is simulated.

Each run is named by its parameters: a readable stem and the first
:data:`HASH_LENGTH` hex digits of the SHA-256 of their canonical JSON
(``brick-realistic-seed2-3fa0c1d2e4.h5``), and its file depends only on them,
never on the worker, the executor or the order (the simulator is
deterministic in its seed). :func:`run_sweep` writes every run into
``DIR/<name>.h5`` atomically (:func:`tsmsim.simulate.simulate_to_file`) on
:func:`tsmsim.executor.run_tasks` (local processes, or a Dask cluster), and
rewrites ``DIR/manifest.json`` (:data:`MANIFEST`) atomically after each
finished run: every file with its parameters, event count, time span, renders,
wall seconds and SHA-256.

Resuming is running again: a run whose file exists, whose manifest record has
the same parameters and scene text, and whose file has the recorded SHA-256
is skipped; any other run is simulated again (its file is missing, truncated,
changed, or was renamed into place by a worker killed before the manifest
recorded it), and the temporary files that killed writers of this host left
beside it are deleted first. So a batch killed at any point (the whole
process group with SIGKILL included) finishes, when run again, with the same
bytes as an uninterrupted one.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import os
import re
import time
import tomllib
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any

from tsmsim import __version__
from tsmsim.executor import default_workers, run_tasks
from tsmsim.io import AtomicTarget, write_atomically
from tsmsim.scene import Scene, catalogue_toml, scene_from_dict
from tsmsim.scene.loader import CATALOGUE_PACKAGE
from tsmsim.sensor import SensorConfig
from tsmsim.simulate import GT_DT, GT_PERIOD, simulate_to_file

__all__ = [
    "HASH_LENGTH", "MANIFEST", "MANIFEST_FORMAT", "MODES", "OUTPUT_SUFFIX", "RUN_KEYS", "SENSOR_PRESETS",
    "SWEEP_KEYS", "BatchSummary", "Run", "Sweep", "SweepError", "finished_runs", "load_sweep", "read_manifest",
    "run_sweep", "sweep_from_dict",
]

MODES = ("product", "list")
"""How a sweep lists its runs: every combination of ``[sweep.axes]``, or the tables of ``[[sweep.runs]]``."""

RUN_KEYS = ("scene", "texture", "motion", "camera", "sensor", "seed")
"""What a run sets, in the order a product varies them (the last fastest); only ``scene`` is required."""

SWEEP_KEYS = ("name", "mode", "duration", "gt_period", "gt_dt", "supersampling", "axes", "runs")
"""The keys of ``[sweep]``."""

SENSOR_PRESETS = {"ideal": SensorConfig, "realistic": SensorConfig.realistic}
"""Sensor presets by name, those of ``tsmsim simulate --sensor``: no imperfection, or
:meth:`SensorConfig.realistic`."""

CAMERA_KEYS = ("width", "height", "focal", "cx", "cy")
"""The keys of a camera override (those of a scene's ``[camera]``)."""

HASH_LENGTH = 10
"""Hex digits of the parameters' SHA-256 in a run's name (40 bits)."""

OUTPUT_SUFFIX = ".h5"
"""The suffix of every run's file: HDF5 with events, ground truth, scene and metadata."""

MANIFEST = "manifest.json"
"""The manifest's file name in the output folder."""

MANIFEST_FORMAT = "tsmsim-batch-manifest"
"""The manifest's ``format`` field; its ``version`` is :data:`MANIFEST_VERSION`."""

MANIFEST_VERSION = 1

_LAYER_KEY = re.compile(r"background|foreground\[(0|[1-9][0-9]*)\]")


class SweepError(ValueError):
    """A sweep description is invalid; the message names the file and the dotted key."""


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 200 else f"{text[:200]}... ({len(text)} characters)"


def _fail(source: str, key: str, expected: str, got: Any) -> None:
    raise SweepError(f"{source}: {key}: expected {expected}, got {_show(got)}")


def _table(source: str, key: str, value: Any, known: tuple[str, ...]) -> dict:
    """``value`` if it is a table whose keys are all among ``known``."""
    if not isinstance(value, dict):
        _fail(source, key, "a table", value)
    unknown = sorted(set(value) - set(known))
    if unknown:
        where = f"{key}.{unknown[0]}" if key else unknown[0]
        raise SweepError(f"{source}: {where}: unknown key (known keys here: {', '.join(known)})")
    return value


def _number(source: str, key: str, value: Any, *, integer: bool = False, low: float = 0.0,
            low_open: bool = True) -> Any:
    kind = "an integer" if integer else "a number"
    types = int if integer else (int, float)
    if isinstance(value, bool) or not isinstance(value, types) or not math.isfinite(value):
        _fail(source, key, f"{kind}, finite", value)
    if value <= low if low_open else value < low:
        _fail(source, key, f"{kind} {'>' if low_open else '>='} {low:g}", value)
    return value


def _canonical(value: Any) -> str:
    """The canonical JSON of ``value``: sorted keys, no spaces; what a run's name hashes."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)


def _sha256_file(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


@dataclass(frozen=True)
class Run:
    """One run of a sweep: what :func:`run_sweep` simulates into ``<name>.h5``.

    Attributes
    ----------
    name : str
        ``<scene>-<sensor>-seed<seed>-<hash>``: the hash is of :attr:`params`' canonical JSON.
    params : dict
        The run's parameters as the sweep gives them, JSON types only: ``scene``
        (as written), ``texture``, ``motion``, ``camera`` (overrides, ``{}``
        for none), ``sensor`` (a preset name or a table), ``seed``, and the
        sweep's ``duration`` (None: the scene's), ``gt_period``, ``gt_dt`` (s)
        and ``supersampling``.
    origin : str
        Where the sweep sets it, for messages (``"sweep.runs[3]"``).
    scene_name : str
        The scene's name.
    scene_sha256 : str
        SHA-256 of the scene file's text, before the overrides: a changed scene
        file makes its runs run again.
    scene_data : dict
        The scene's table after the overrides, as :func:`tsmsim.scene.scene_from_dict` takes it.
    scene_text : str or None
        The scene file's text, stored in the output when no override applies
        (else the output stores ``scene_data`` as JSON).
    scene_source : str
        The scene's origin, for the loader's messages.
    base_dir : str
        The folder that the scene's relative ``file`` textures are relative to.
    sensor : SensorConfig
        The resolved sensor.
    """

    name: str
    params: dict
    origin: str
    scene_name: str
    scene_sha256: str
    scene_data: dict
    scene_text: str | None
    scene_source: str
    base_dir: str
    sensor: SensorConfig

    @property
    def file(self) -> str:
        """The output's file name, ``<name>.h5``."""
        return self.name + OUTPUT_SUFFIX

    @property
    def seed(self) -> int:
        """The seed of threshold mismatch and noise."""
        return self.params["seed"]

    def scene(self) -> Scene:
        """The scene, built (and validated) from :attr:`scene_data`."""
        return scene_from_dict(self.scene_data, source=self.scene_source, base_dir=Path(self.base_dir),
                               text=self.scene_text)


@dataclass(frozen=True)
class Sweep:
    """A validated sweep: its name, mode, file and runs (names unique), in the sweep's order."""

    name: str
    mode: str
    source: str
    runs: tuple[Run, ...]


def load_sweep(path: str | os.PathLike) -> Sweep:
    """Load and validate a sweep file; scene paths in it are relative to its folder.

    Raises
    ------
    SweepError
        A missing or unreadable file, text that is not UTF-8 TOML, an invalid
        key or value (see :func:`sweep_from_dict`).
    tsmsim.scene.SceneError
        A run's scene, overrides applied, is invalid.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise SweepError(f"{path}: no such sweep file") from None
    except (OSError, ValueError) as err:
        raise SweepError(f"{path}: cannot read the sweep file: {getattr(err, 'strerror', None) or err}") from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as err:
        raise SweepError(f"{path}: not UTF-8 text (TOML files are UTF-8): byte {raw[err.start]:#04x} "
                         f"at offset {err.start}") from None
    except tomllib.TOMLDecodeError as err:
        raise SweepError(f"{path}: not valid TOML: {err}") from None
    return sweep_from_dict(data, source=str(path), base_dir=path.parent)


def sweep_from_dict(data: dict, source: str = "<dict>", base_dir: str | os.PathLike | None = None) -> Sweep:
    """Build a :class:`Sweep` from a dict with the sweep file's layout (see ``docs/batch.md``).

    Parameters
    ----------
    data : dict
        The sweep, as :func:`tomllib.loads` gives it: one table ``sweep``.
    source : str
        What it came from, for messages; its stem is the sweep's default name.
    base_dir : path-like, optional
        The folder that scene paths are relative to (default: the current folder).

    Raises
    ------
    SweepError
        An unknown key (named, with the known ones), a wrong type or value,
        a layer the scene does not have, two runs with the same parameters.
    tsmsim.scene.SceneError
        A run's scene, overrides applied, is invalid (the message names the
        scene and the sweep keys of its overrides).
    """
    base = Path(base_dir) if base_dir is not None else Path()
    _table(source, "", data, ("sweep",))
    if "sweep" not in data:
        raise SweepError(f"{source}: sweep: required table is missing")
    top = _table(source, "sweep", data["sweep"], SWEEP_KEYS)
    name = top.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        _fail(source, "sweep.name", "a non-empty string", name)
    mode = top.get("mode", "product")
    if mode not in MODES:
        _fail(source, "sweep.mode", f"one of {', '.join(MODES)}", mode)
    duration = top.get("duration")
    if duration is not None:
        duration = float(_number(source, "sweep.duration", duration))
    settings = {
        "duration": duration,
        "gt_period": float(_number(source, "sweep.gt_period", top.get("gt_period", GT_PERIOD))),
        "gt_dt": float(_number(source, "sweep.gt_dt", top.get("gt_dt", GT_DT))),
        "supersampling": _number(source, "sweep.supersampling", top.get("supersampling", 1), integer=True),
    }
    choices = _product(source, top) if mode == "product" else _listed(source, top)
    scenes = _SceneCache(source, base)
    runs: dict[str, Run] = {}
    for origin, choice in choices:
        run = _run(source, origin, choice, settings, scenes)
        if run.name in runs:
            raise SweepError(f"{source}: {origin}: the same run as {runs[run.name].origin} ({run.name}); "
                             "expected runs that differ")
        runs[run.name] = run
    return Sweep(name, mode, source, tuple(runs.values()))


def _product(source: str, top: dict) -> list[tuple[str, dict[str, tuple[Any, str]]]]:
    """Every combination of the axes: ``(origin, {key: (value, dotted key of the value)})``."""
    if "runs" in top:
        _fail(source, "sweep.runs", 'no [[sweep.runs]] with mode = "product" (give the values in [sweep.axes], '
              'or set mode = "list")', top["runs"])
    if "axes" not in top:
        raise SweepError(f"{source}: sweep.axes: required table is missing (mode = \"product\")")
    axes = _table(source, "sweep.axes", top["axes"], RUN_KEYS)
    if "scene" not in axes:
        raise SweepError(f"{source}: sweep.axes.scene: required key is missing (a list of scenes)")
    lists = []
    for key in (k for k in RUN_KEYS if k in axes):
        values = axes[key]
        if not isinstance(values, list) or not values:
            _fail(source, f"sweep.axes.{key}", "a non-empty list of values", values)
        lists.append([(key, value, f"sweep.axes.{key}[{i}]") for i, value in enumerate(values)])
    combos = []
    for combo in itertools.product(*lists):
        origin = "sweep.axes (" + ", ".join(where.removeprefix("sweep.axes.") for _, _, where in combo) + ")"
        combos.append((origin, {key: (value, where) for key, value, where in combo}))
    return combos


def _listed(source: str, top: dict) -> list[tuple[str, dict[str, tuple[Any, str]]]]:
    if "axes" in top:
        _fail(source, "sweep.axes", 'no [sweep.axes] with mode = "list" (give the runs as [[sweep.runs]], '
              'or set mode = "product")', top["axes"])
    runs = top.get("runs")
    if not isinstance(runs, list) or not runs:
        _fail(source, "sweep.runs", 'a non-empty array of tables ([[sweep.runs]]) with mode = "list"', runs)
    combos = []
    for i, table in enumerate(runs):
        origin = f"sweep.runs[{i}]"
        _table(source, origin, table, RUN_KEYS)
        if "scene" not in table:
            raise SweepError(f"{source}: {origin}.scene: required key is missing")
        combos.append((origin, {key: (value, f"{origin}.{key}") for key, value in table.items()}))
    return combos


def _sensor(source: str, where: str, value: Any) -> tuple[SensorConfig, str]:
    """The sensor of a preset name or a table ``{preset = ..., <SensorConfig field> = ...}``, and its label."""
    presets = ", ".join(SENSOR_PRESETS)
    if isinstance(value, str):
        if value not in SENSOR_PRESETS:
            _fail(source, where, f"a preset ({presets}) or a table of SensorConfig fields", value)
        return SENSOR_PRESETS[value](), value
    names = tuple(f.name for f in fields(SensorConfig))
    table = dict(_table(source, where, value, ("preset", *names)))
    preset = table.pop("preset", "ideal")
    if preset not in SENSOR_PRESETS:
        _fail(source, f"{where}.preset", f"one of {presets}", preset)
    try:
        return replace(SENSOR_PRESETS[preset](), **table), "custom"
    except (TypeError, ValueError) as err:
        raise SweepError(f"{source}: {where}: {err}") from None


def _layers(source: str, where: str, value: Any, what: str) -> dict:
    """A texture or motion override: a table of layer keys (``background``, ``"foreground[0]"``) to tables."""
    if not isinstance(value, dict):
        _fail(source, where, f'a table of layer keys to {what} tables, e.g. {{ background = {{ kind = ... }} }}',
              value)
    for layer, table in value.items():
        if not _LAYER_KEY.fullmatch(layer):
            _fail(source, f"{where}.{layer}" if layer else where, 'a layer key: background or "foreground[N]"',
                  layer)
        if not isinstance(table, dict):
            _fail(source, f"{where}.{layer}", f"a {what} table, as a scene file writes it", table)
    return value


class _SceneCache:
    """Scene texts by name or path (read once), and scenes validated once per set of overrides."""

    def __init__(self, source: str, base: Path):
        self.source, self.base = source, base
        self.texts: dict[str, tuple[str, Path, str]] = {}
        self.checked: dict[str, str] = {}

    def text(self, value: Any, where: str) -> tuple[str, Path, str]:
        """``(text, folder of its file textures, source for messages)`` of a scene name or path."""
        if not isinstance(value, str) or not value:
            _fail(self.source, where, "a catalogue scene name, or a scene file path relative to the sweep file",
                  value)
        if value not in self.texts:
            # load_scene's rule: no separator and no .toml suffix is a catalogue name.
            if not re.search(r"[/\\]", value) and not value.lower().endswith(".toml"):
                try:
                    text = catalogue_toml(value)
                except ValueError as err:
                    raise SweepError(f"{self.source}: {where}: {err}") from None
                folder = Path(str(resources.files(CATALOGUE_PACKAGE)))
                self.texts[value] = (text, folder, f"catalogue scene {value!r}")
            else:
                path = self.base / value
                try:
                    text = path.read_bytes().decode("utf-8")
                except FileNotFoundError:
                    raise SweepError(f"{self.source}: {where}: no such scene file {str(path)!r} (paths are "
                                     "relative to the sweep file's folder)") from None
                except (OSError, ValueError) as err:
                    raise SweepError(f"{self.source}: {where}: cannot read scene file {str(path)!r}: "
                                     f"{getattr(err, 'strerror', None) or err}") from None
                self.texts[value] = (text, path.parent, str(path))
        return self.texts[value]

    def scene(self, run: Run, key: str) -> str:
        """The name of ``run``'s scene, built once per ``key`` (its scene and overrides) to validate it."""
        if key not in self.checked:
            self.checked[key] = run.scene().name
        return self.checked[key]


def _override_layer(data: dict, layer: str, part: str, table: dict, source: str, where: str) -> None:
    match = _LAYER_KEY.fullmatch(layer)
    foreground = data.get("foreground", [])
    count = len(foreground) if isinstance(foreground, list) else 0
    if match[1] is None:
        target = data.get("background")
    elif int(match[1]) < count:
        target = foreground[int(match[1])]
    else:
        target = None
    if not isinstance(target, dict):
        known = ", ".join(["background", *(f"foreground[{i}]" for i in range(count))])
        raise SweepError(f"{source}: {where}.{layer}: the scene has no such layer (its layers: {known})")
    target[part] = copy.deepcopy(table)


def _run(source: str, origin: str, choice: dict[str, tuple[Any, str]], settings: dict,
         scenes: _SceneCache) -> Run:
    scene_value, scene_where = choice["scene"]
    text, folder, scene_source = scenes.text(scene_value, scene_where)
    seed, seed_where = choice.get("seed", (0, ""))
    if seed_where:
        _number(source, seed_where, seed, integer=True, low=0, low_open=False)
    sensor_value, sensor_where = choice.get("sensor", ("ideal", ""))
    sensor, sensor_label = _sensor(source, sensor_where or f"{origin}.sensor", sensor_value)
    texture, texture_where = choice.get("texture", ({}, ""))
    motion, motion_where = choice.get("motion", ({}, ""))
    camera, camera_where = choice.get("camera", ({}, ""))
    texture = _layers(source, texture_where, texture, "texture") if texture_where else texture
    motion = _layers(source, motion_where, motion, "motion") if motion_where else motion
    if camera_where:
        _table(source, camera_where, camera, CAMERA_KEYS)

    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SweepError(f"{source}: {scene_where}: {scene_source} is not valid TOML: {err}") from None
    overrides = [where for where, value in ((texture_where, texture), (motion_where, motion),
                                            (camera_where, camera)) if value]
    if isinstance(data.get("camera"), dict) and camera:
        data["camera"].update(camera)
    elif camera:
        data["camera"] = dict(camera)
    for part, layers, where in (("texture", texture, texture_where), ("motion", motion, motion_where)):
        for layer, table in layers.items():
            _override_layer(data, layer, part, table, source, where)
    if settings["duration"] is not None:
        data["duration"] = settings["duration"]
        overrides.append("sweep.duration")
    if "name" not in data:
        data["name"] = Path(scene_value).stem  # as load_scene names a file without one
    described = f"{source}: {scene_source}" + (f" with {', '.join(overrides)}" if overrides else "")

    params = {"scene": scene_value, "texture": texture, "motion": motion, "camera": camera,
              "sensor": sensor_value, "seed": seed, **settings}
    try:
        digest = hashlib.sha256(_canonical(params).encode("ascii")).hexdigest()[:HASH_LENGTH]
    except (TypeError, ValueError) as err:  # a TOML date or time in an override table
        raise SweepError(f"{source}: {origin}: expected values JSON can hold (numbers, strings, lists, "
                         f"tables): {err}") from None
    stem = re.sub(r"[^A-Za-z0-9_.]+", "_", Path(scene_value).stem).strip("_.") or "scene"
    run = Run(f"{stem}-{sensor_label}-seed{seed}-{digest}", params, origin, "",
              hashlib.sha256(text.encode("utf-8")).hexdigest(), data, None if overrides else text, described,
              str(folder), sensor)
    key = _canonical([scene_value, run.scene_sha256, run.base_dir, texture, motion, camera, settings["duration"]])
    return replace(run, scene_name=scenes.scene(run, key))


# -- the manifest ----------------------------------------------------------------------------------------------


def read_manifest(output_dir: str | os.PathLike) -> dict[str, dict]:
    """The records of ``output_dir/manifest.json`` by run name; empty if there is no manifest.

    Raises
    ------
    ValueError
        The file is not a manifest :func:`run_sweep` wrote (it is never
        replaced then: move it away to run a batch into that folder).
    """
    path = Path(output_dir) / MANIFEST
    try:
        data = json.loads(path.read_bytes())
    except FileNotFoundError:
        return {}
    except ValueError as err:
        raise ValueError(f"{path}: not a tsmsim batch manifest ({err}); expected the JSON that tsmsim batch "
                         "writes (move the file away to run a batch into this folder)") from None
    if (not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT
            or data.get("version") != MANIFEST_VERSION or not isinstance(data.get("runs"), list)
            or not all(isinstance(r, dict) and isinstance(r.get("name"), str) for r in data["runs"])):
        raise ValueError(f"{path}: not a tsmsim batch manifest; expected format {MANIFEST_FORMAT!r} version "
                         f"{MANIFEST_VERSION} with a list of runs (move the file away to run a batch into this "
                         "folder)")
    return {record["name"]: record for record in data["runs"]}


def _write_manifest(folder: Path, sweep: Sweep, records: dict[str, dict]) -> Path:
    """Write the records atomically: the sweep's runs in its order, then those of earlier sweeps by name."""
    order = {run.name: i for i, run in enumerate(sweep.runs)}
    ranked = sorted(records.values(), key=lambda r: (order.get(r["name"], len(order)), r["name"]))
    data = {"format": MANIFEST_FORMAT, "version": MANIFEST_VERSION, "sweep": sweep.name, "runs": ranked}
    return write_atomically(folder / MANIFEST, (json.dumps(data, indent=1) + "\n").encode("utf-8"))


def _is_finished(run: Run, folder: Path, record: dict | None) -> bool:
    path = folder / run.file
    return (record is not None and record.get("params") == run.params
            and record.get("scene_sha256") == run.scene_sha256 and path.is_file()
            and record.get("sha256") == _sha256_file(path))


def finished_runs(sweep: Sweep, output_dir: str | os.PathLike) -> set[str]:
    """Names of the runs of ``sweep`` that ``output_dir`` holds finished (what :func:`run_sweep` skips).

    A run is finished when its file exists, its manifest record has the same
    parameters and scene text, and the file's SHA-256 is the recorded one.
    """
    folder = Path(output_dir)
    records = read_manifest(folder) if folder.is_dir() else {}
    return {run.name for run in sweep.runs if _is_finished(run, folder, records.get(run.name))}


# -- running ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Task:
    """What a worker needs: the run, the absolute output path, numba threads (None: leave them)."""

    run: Run
    path: str
    numba_threads: int | None


def _simulate(task: _Task) -> dict:
    """Simulate one run into its file; the measured part of its manifest record."""
    if task.numba_threads is not None:
        import numba

        numba.set_num_threads(max(1, min(task.numba_threads, numba.config.NUMBA_NUM_THREADS)))
    run = task.run
    started = time.perf_counter()
    summary = simulate_to_file(run.scene(), task.path, sensor=run.sensor, seed=run.seed,
                               supersampling=run.params["supersampling"], gt_period=run.params["gt_period"],
                               gt_dt=run.params["gt_dt"])
    seconds = time.perf_counter() - started
    path = Path(task.path)
    return {"n_events": summary.n_events, "t_start": summary.t_start, "t_end": summary.t_end,
            "n_renders": summary.n_renders, "n_velocity_maps": summary.n_velocity_maps,
            "n_displacement_maps": summary.n_displacement_maps, "seconds": seconds,
            "bytes": path.stat().st_size, "sha256": _sha256_file(path)}


def _record(run: Run, measured: dict) -> dict:
    return {"name": run.name, "file": run.file, "params": run.params, "scene": run.scene_name,
            "scene_sha256": run.scene_sha256, "sensor": asdict(run.sensor), **measured,
            "tsmsim_version": __version__}


def _clear_leftovers(path: Path) -> None:
    """Delete the temporary files that killed writers of ``path`` on this host left.

    Making an :class:`~tsmsim.io.AtomicTarget` does exactly that (its documented
    clean-up); the target itself is discarded unused.
    """
    AtomicTarget(path).discard()


@dataclass(frozen=True)
class BatchSummary:
    """What :func:`run_sweep` did.

    Attributes
    ----------
    sweep : str
        The sweep's name.
    manifest : pathlib.Path
        The manifest written.
    n_runs, n_done, n_skipped : int
        Runs of the sweep, simulated now, skipped as finished before.
    n_events : int
        Events of the runs simulated now.
    seconds : float
        Wall time of the whole call, s.
    """

    sweep: str
    manifest: Path
    n_runs: int
    n_done: int
    n_skipped: int
    n_events: int
    seconds: float

    @property
    def runs_per_second(self) -> float:
        """Runs simulated per second of wall time (NaN when none was)."""
        return self.n_done / self.seconds if self.n_done and self.seconds > 0 else float("nan")


def run_sweep(sweep: Sweep, output_dir: str | os.PathLike, *, workers: int | None = None,
              scheduler: str | None = None, progress: Callable[[int, int], None] | None = None) -> BatchSummary:
    """Simulate every unfinished run of ``sweep`` into ``output_dir``; keep its manifest.

    Parameters
    ----------
    sweep : Sweep
        What to run (:func:`load_sweep`).
    output_dir : path-like
        The dataset's folder, created if missing. With ``scheduler``, the Dask
        workers must see it at the same absolute path (a shared file system).
    workers : int or None
        Local worker processes (None: one per CPU, :func:`tsmsim.executor.default_workers`);
        1 runs in this process. With ``N > 1`` each worker runs numba on
        ``CPUs // N`` threads, so the machine is not oversubscribed.
    scheduler : str or None
        Address of a Dask distributed scheduler to run on instead (tsmsim must
        be installed on its workers).
    progress : callable, optional
        Called as ``progress(done, total)`` in runs: once before the first run
        (``done`` = the runs skipped), then after each finished run.

    Returns
    -------
    BatchSummary

    Raises
    ------
    ValueError
        ``output_dir`` is a file, or holds a ``manifest.json`` that is not a batch manifest.
    tsmsim.io.OutputError, Exception
        A run that failed (a full disk, ...), raised as it comes back, after the
        runs still in flight are cancelled; the manifest keeps every run finished before.
    """
    start = time.perf_counter()
    folder = Path(output_dir)
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"{folder}: it is a file; expected a folder for the batch's outputs")
    folder.mkdir(parents=True, exist_ok=True)
    records = read_manifest(folder)
    finished = {run.name for run in sweep.runs if _is_finished(run, folder, records.get(run.name))}
    todo = [run for run in sweep.runs if run.name not in finished]
    for run in todo:
        records.pop(run.name, None)
        _clear_leftovers(folder / run.file)
    records = {name: r for name, r in records.items()  # earlier sweeps' records, while their files exist
               if isinstance(r.get("file"), str) and (folder / r["file"]).is_file()}
    manifest = _write_manifest(folder, sweep, records)
    if progress is not None:
        progress(len(finished), len(sweep.runs))
    threads = None
    if scheduler is None and workers != 1:
        n_workers = default_workers() if workers is None else workers
        threads = max(1, default_workers() // max(1, n_workers))
    tasks = (_Task(run, str((folder / run.file).resolve()), threads) for run in todo)
    n_events = 0
    for done, (index, measured) in enumerate(
            run_tasks(_simulate, tasks, workers=workers, scheduler=scheduler, ordered=False), start=1):
        records[todo[index].name] = _record(todo[index], measured)
        manifest = _write_manifest(folder, sweep, records)
        n_events += measured["n_events"]
        if progress is not None:
            progress(len(finished) + done, len(sweep.runs))
    return BatchSummary(sweep.name, manifest, len(sweep.runs), len(todo), len(finished), n_events,
                        time.perf_counter() - start)
