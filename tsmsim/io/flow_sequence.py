"""Flow sequences: the estimated flows of many windows of one recording, in one HDF5 file.

Written by ``tsmsim estimate --every`` (or ``--times``), one window at a
time, and read back a window at a time::

    /                   attrs: format="tsmsim-flow-sequence", format_version,
                        height, width, tau, dt (s), method, info_json,
                        tsmsim_version
    /flow               (N, H, W, 2) float32  px per dt over (t0, t0 + dt],
                        [..., 0] along x
    /data_mask          (N, H, W)    bool     True where the events gave the
                        solver data
    /t0                 (N,)         float64  reference time of each window, s,
                        strictly increasing
    /window_info_json   (N,)         utf-8    the solver's facts per window, JSON
    /intensity          (N, H, W)    float32  optional: the method's log intensity at
                        t0 + dt (Reconstruction), NaN for a window without one

Every window has the same ``tau``, ``dt`` and ``method``; ``info_json`` holds
the facts of the whole run (the event file, the solver options). The image
datasets are chunked one window per chunk and Blosc/zstd compressed (as the
event files, :mod:`tsmsim.io.hdf5`), so reading window ``i`` reads and
decompresses that window only. ``flow`` is float32 (half the size of the
float64 of a single ``.npz`` flow file; 1e-7 relative, far below any
estimator's error): a window read back equals the one written after rounding
to float32.

The writer is atomic like every output of tsmsim: the file grows under a
temporary name and is renamed into place by :meth:`FlowSequenceWriter.close`;
an error (or leaving a ``with`` block by an exception) deletes it.
"""

from __future__ import annotations

import itertools
import json
import math
import os
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from types import TracebackType
from typing import Any

import h5py
import numpy as np

from tsmsim import __version__
from tsmsim.io._atomic import AtomicTarget
from tsmsim.io._errors import output_error, require_content
from tsmsim.io.flow import FlowFile, _json_value
from tsmsim.io.hdf5 import COMPRESSION

__all__ = [
    "FLOW_SEQUENCE_FORMAT", "FLOW_SEQUENCE_FORMAT_VERSION", "FLOW_SEQUENCE_SUFFIXES", "FlowSequence",
    "FlowSequenceWriter", "is_flow_sequence", "read_flow_sequence", "write_flow_sequence",
]

FLOW_SEQUENCE_FORMAT = "tsmsim-flow-sequence"
"""Value of the root attribute ``format`` that marks a flow sequence."""

FLOW_SEQUENCE_FORMAT_VERSION = 1
"""Layout version written to the root attribute ``format_version``."""

FLOW_SEQUENCE_SUFFIXES = (".h5", ".hdf5")
"""Suffixes of flow-sequence files (for :func:`tsmsim.io.check_output`)."""

_INFO_CHUNK = 256
"""Windows per chunk of the small per-window datasets (``t0``, ``window_info_json``)."""

_DATASETS = ("flow", "data_mask", "t0", "window_info_json")
_ATTRS = ("height", "width", "tau", "dt", "method", "info_json")
_DATASET_ATTRS = {
    "flow": {"unit": "px per dt", "definition": "flow over (t0, t0 + dt], [..., 0] along x, indexed [n, y, x]"},
    "data_mask": {"definition": "True where the events of (t0 - tau, t0 + dt] gave the solver data"},
    "t0": {"unit": "s", "definition": "reference time of each window, strictly increasing"},
    "window_info_json": {"definition": "the solver's facts for each window, JSON"},
    "intensity": {"unit": "log intensity", "definition": "the method's log intensity at t0 + dt, indexed [n, y, x], "
                  "up to a per-pixel offset; NaN for a window without one"},
}


def _info_json(info: Any, what: str, path: Path) -> str:
    try:
        return json.dumps(info, default=_json_value)
    except (TypeError, ValueError) as err:
        raise ValueError(f"cannot write {path}: {what} must be JSON-serialisable: {err}") from None


class FlowSequenceWriter:
    """Write the flows of a recording's windows into one HDF5 file, one window at a time, atomically.

    Memory stays bounded by one window: each :meth:`append` extends the
    resizable datasets by one chunk. Used as a context manager, the file is
    completed on a normal exit and deleted on an exception.

    Parameters
    ----------
    path : path-like
        Output file, ``.h5`` or ``.hdf5``. Its folder must exist.
    height, width : int
        Image size in pixels, ``>= 1``.
    tau, dt : float
        The window of every flow in seconds, ``0 < dt < tau``.
    method : str
        The estimator's name.
    info : dict, optional
        Facts of the whole run, JSON-serialisable (stored as ``info_json``).

    Raises
    ------
    ValueError
        Another suffix, a size below 1, a window outside ``0 < dt < tau``,
        an empty method or an ``info`` JSON cannot store.
    OutputError
        ``path`` is a folder, its folder does not exist, or the operating
        system refuses the file (nothing is left behind).
    """

    def __init__(self, path: str | os.PathLike, *, height: int, width: int, tau: float, dt: float, method: str,
                 info: dict | None = None) -> None:
        path = Path(path)
        if path.suffix.lower() not in FLOW_SEQUENCE_SUFFIXES:
            raise ValueError(f"cannot write {path}: a flow sequence is {', '.join(FLOW_SEQUENCE_SUFFIXES)}, "
                             f"got {path.suffix!r}")
        for name, value in (("height", height), ("width", width)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1 px, got {value!r}")
        if not (isinstance(tau, (int, float)) and isinstance(dt, (int, float)) and math.isfinite(tau)
                and math.isfinite(dt) and 0 < dt < tau):
            raise ValueError(f"the window must have 0 < dt < tau in s, got dt={dt!r}, tau={tau!r}")
        if not isinstance(method, str) or not method:
            raise ValueError(f"method must be the estimator's name (a non-empty str), got {method!r}")
        info_json = _info_json({} if info is None else info, "info", path)
        self.height, self.width = int(height), int(width)
        self.tau, self.dt, self.method = float(tau), float(dt), method
        self._target = AtomicTarget(path)
        try:
            self._file = h5py.File(self._target.temp, "w")
            self._create_layout(info_json)
        except OSError as err:
            self._close_file()
            self._target.discard()
            raise output_error(path, err) from None
        except BaseException:
            self._close_file()
            self._target.discard()
            raise
        self._n = 0
        self._last_t0 = -math.inf
        self._open = True

    def _create_layout(self, info_json: str) -> None:
        attrs = self._file.attrs
        attrs.update(format=FLOW_SEQUENCE_FORMAT, format_version=FLOW_SEQUENCE_FORMAT_VERSION,
                     height=self.height, width=self.width, tau=self.tau, dt=self.dt, method=self.method,
                     info_json=info_json, tsmsim_version=__version__)
        h, w = self.height, self.width
        layouts = {
            "flow": dict(shape=(0, h, w, 2), dtype=np.float32, chunks=(1, h, w, 2), **COMPRESSION),
            "data_mask": dict(shape=(0, h, w), dtype=bool, chunks=(1, h, w), **COMPRESSION),
            "t0": dict(shape=(0,), dtype=np.float64, chunks=(_INFO_CHUNK,)),
            "window_info_json": dict(shape=(0,), dtype=h5py.string_dtype(), chunks=(_INFO_CHUNK,)),
        }
        for name, layout in layouts.items():
            dataset = self._file.create_dataset(name, maxshape=(None,) + layout["shape"][1:], **layout)
            dataset.attrs.update(_DATASET_ATTRS[name])

    def _create_intensity(self) -> None:
        """The optional intensity dataset, made at the first window that has one; the windows before read NaN."""
        h, w = self.height, self.width
        dataset = self._file.create_dataset("intensity", shape=(self._n, h, w), maxshape=(None, h, w),
                                            dtype=np.float32, chunks=(1, h, w), fillvalue=np.nan, **COMPRESSION)
        dataset.attrs.update(_DATASET_ATTRS["intensity"])

    def _close_file(self) -> None:
        file = getattr(self, "_file", None)
        if file is not None and file.id.valid:
            file.close()

    @property
    def path(self) -> Path:
        """The final path the file is renamed to on :meth:`close`."""
        return self._target.final

    def __len__(self) -> int:
        """Windows appended so far."""
        return self._n

    def append(self, flow: FlowFile) -> None:
        """Append the flow of the next window.

        Parameters
        ----------
        flow : FlowFile
            Of this writer's image size, ``tau``, ``dt`` and ``method``, with
            ``t0`` later than the last window's.

        Raises
        ------
        ValueError
            The writer is closed, or a size, window or method other than the
            writer's, a ``t0`` not after the last one, or an ``info`` JSON
            cannot store (the message names the value).
        OutputError
            The operating system refused the write: the temporary file is
            deleted and the writer closed.
        """
        self._require_open()
        if not isinstance(flow, FlowFile):
            raise TypeError(f"append takes a FlowFile, got {type(flow).__name__}")
        if flow.flow.shape[:2] != (self.height, self.width):
            raise ValueError(f"the flow at t0={flow.t0!r} s is {flow.flow.shape[:2]} (H, W), "
                             f"the sequence {self.path} is {(self.height, self.width)}")
        mine, theirs = (self.tau, self.dt, self.method), (flow.tau, flow.dt, flow.method)
        if theirs != mine:
            raise ValueError(f"the flow at t0={flow.t0!r} s has (tau, dt, method) = {theirs!r}, "
                             f"the sequence {self.path} has {mine!r}")
        if not flow.t0 > self._last_t0:
            raise ValueError(f"windows must come in time order: t0={flow.t0!r} s is not after the last "
                             f"window's t0={self._last_t0!r} s in {self.path}")
        info_json = _info_json(flow.info, f"the info of the window at t0={flow.t0!r} s", self.path)
        with np.errstate(over="ignore"):  # beyond float32 becomes inf, as the .npz velocity does
            values = flow.flow.astype(np.float32)
        try:
            rows = [("flow", values), ("data_mask", flow.data_mask), ("t0", flow.t0), ("window_info_json", info_json)]
            if flow.intensity is not None and "intensity" not in self._file:
                self._create_intensity()
            if "intensity" in self._file:  # earlier or later windows without one keep the fill value, NaN
                rows.append(("intensity", flow.intensity))
            for name, value in rows:
                dataset = self._file[name]
                dataset.resize(self._n + 1, axis=0)
                if value is not None:
                    dataset[self._n] = value
        except OSError as err:
            self._open = False
            self._close_file()
            self._target.discard()
            raise output_error(self.path, err) from None
        self._n += 1
        self._last_t0 = flow.t0

    def _require_open(self) -> None:
        if not self._open:
            raise ValueError(f"the writer for {self.path} is already closed")

    def close(self) -> Path:
        """Complete the file and rename it to :attr:`path`; return that path.

        If completing fails, the temporary file is deleted and the error
        raised (an :class:`OutputError` when the operating system refuses).
        """
        self._require_open()
        self._open = False
        try:
            self._file.close()
        except OSError as err:
            self._target.discard()
            raise output_error(self.path, err) from None
        except BaseException:
            self._target.discard()
            raise
        return self._target.commit()  # deletes the temporary file when the OS refuses

    def abort(self) -> None:
        """Give up: delete the temporary file, leave :attr:`path` untouched."""
        self._require_open()
        self._open = False
        try:
            self._close_file()
        finally:
            self._target.discard()

    def __enter__(self) -> "FlowSequenceWriter":
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 traceback: TracebackType | None) -> None:
        if not self._open:
            return
        if exc_type is None:
            self.close()
        else:
            self.abort()


def write_flow_sequence(path: str | os.PathLike, flows: Iterable[FlowFile], *, info: dict | None = None,
                        on_window: Callable[[FlowFile], None] | None = None) -> Path:
    """Stream ``flows`` into a flow sequence at ``path``, atomically; return the path.

    The image size, ``tau``, ``dt`` and ``method`` are the first flow's; each
    flow is appended as it comes (``flows`` may be a generator, such as
    :func:`tsmsim.evaluation.estimate_sequence`), so memory holds one window.

    Parameters
    ----------
    path : path-like
        Output file, ``.h5`` or ``.hdf5``.
    flows : iterable of FlowFile
        At least one, in increasing ``t0``, all of one size and window.
    info : dict, optional
        Facts of the whole run, stored as ``info_json``.
    on_window : callable, optional
        Called with each flow once it is appended (a progress bar, a PNG
        writer); an exception it raises deletes the file, as any other does.

    Raises
    ------
    ValueError
        No flow, or a flow that does not match the first (see
        :meth:`FlowSequenceWriter.append`); nothing is left at ``path``.
    """
    source = iter(flows)
    try:
        first = next(source)
    except StopIteration:
        raise ValueError(f"cannot write {path}: no window to write") from None
    if not isinstance(first, FlowFile):
        raise TypeError(f"write_flow_sequence takes FlowFiles, got {type(first).__name__}")
    height, width = first.flow.shape[:2]
    with FlowSequenceWriter(path, height=height, width=width, tau=first.tau, dt=first.dt, method=first.method,
                            info=info) as writer:
        for flow in itertools.chain([first], source):
            writer.append(flow)
            if on_window is not None:
                on_window(flow)
    return writer.path


def _open(path: Path) -> h5py.File:
    require_content(path, "an HDF5 superblock")
    try:
        return h5py.File(path, "r")
    except FileNotFoundError:
        raise
    except OSError as err:
        raise ValueError(f"{path} is not a readable HDF5 file: {err}") from None


def is_flow_sequence(path: str | os.PathLike) -> bool:
    """Whether ``path`` is an HDF5 file marked as a flow sequence (False for any other file, or none)."""
    try:
        with h5py.File(path, "r") as file:
            return file.attrs.get("format") == FLOW_SEQUENCE_FORMAT
    except (OSError, ValueError):
        return False


class FlowSequence:
    """A flow sequence on disk: its times and window in memory, its flows read a window at a time.

    Made by :func:`read_flow_sequence`, which checks the layout. The file is
    opened for each read, so the object holds no open handle and can be
    passed to other processes.

    Attributes
    ----------
    path : pathlib.Path
        The file.
    t0 : (N,) float64
        Reference time of each window in s, strictly increasing.
    tau, dt : float
        The window of every flow in s; ``dt`` is the unit of the flow.
    method : str
        The estimator.
    info : dict
        Facts of the whole run (the event file, the solver options).
    shape : (int, int)
        ``(H, W)`` of every flow.
    """

    def __init__(self, path: Path, t0: np.ndarray, tau: float, dt: float, method: str, info: dict,
                 shape: tuple[int, int]) -> None:
        self.path, self.t0, self.tau, self.dt, self.method, self.info, self.shape = \
            path, t0, tau, dt, method, info, shape

    def __len__(self) -> int:
        return int(self.t0.size)

    def _read(self, name: str, key: Any) -> np.ndarray:
        with _open(self.path) as file:
            try:
                return file[name][key]
            except OSError as err:  # a damaged chunk, or a filter that is not installed
                raise ValueError(f"{self.path}: dataset '{name}' cannot be read: {err}") from None

    def window(self, index: int) -> FlowFile:
        """The flow of window ``index`` (negative counts from the end), reading that window only.

        Returns
        -------
        FlowFile
            ``flow`` as stored (float32 values, as float64), ``data_mask``,
            this window's ``t0`` and info, and its ``intensity`` where the
            sequence stores one for it (else None).

        Raises
        ------
        IndexError
            ``index`` outside ``-N .. N - 1``.
        """
        n = len(self)
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not -n <= index < n:
            raise IndexError(f"window index {index!r} is outside the {n} windows of {self.path}")
        index = int(index) % n
        with _open(self.path) as file:
            try:
                flow, mask, info_json = (file[name][index] for name in ("flow", "data_mask", "window_info_json"))
                intensity = file["intensity"][index] if "intensity" in file else None
            except OSError as err:
                raise ValueError(f"{self.path}: window {index} cannot be read: {err}") from None
        if intensity is not None and np.isnan(intensity).all():
            intensity = None
        try:
            info = json.loads(info_json)
        except json.JSONDecodeError as err:
            raise ValueError(f"{self.path}: window_info_json[{index}] is not valid JSON: {err}") from None
        try:
            return FlowFile(flow, mask, float(self.t0[index]), self.tau, self.dt, self.method, info, intensity)
        except ValueError as err:
            raise ValueError(f"{self.path}: window {index}: {err}") from None

    def __getitem__(self, index: int) -> FlowFile:
        return self.window(index)

    def __iter__(self) -> Iterator[FlowFile]:
        """The windows in time order, one read at a time."""
        for index in range(len(self)):
            yield self.window(index)

    @property
    def flow(self) -> np.ndarray:
        """Every window's flow, (N, H, W, 2) float32 px per dt: reads the whole dataset."""
        return self._read("flow", ())

    @property
    def data_mask(self) -> np.ndarray:
        """Every window's data mask, (N, H, W) bool: reads the whole dataset."""
        return self._read("data_mask", ())


def read_flow_sequence(path: str | os.PathLike) -> FlowSequence:
    """Open a flow sequence written by :class:`FlowSequenceWriter` (``tsmsim estimate --every``).

    Reads the layout and the times; the flows stay on disk until asked for
    (:meth:`FlowSequence.window`, or :attr:`FlowSequence.flow` for all).

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    ValueError
        One line naming ``path``: not an HDF5 file, not a flow sequence, a
        newer ``format_version``, or an attribute or dataset missing or of
        the wrong shape or dtype (the key is named).
    """
    path = Path(path)
    with _open(path) as file:
        attrs = file.attrs
        if attrs.get("format") != FLOW_SEQUENCE_FORMAT:
            raise ValueError(f"{path}: not a tsmsim flow sequence "
                             f"(expected the root attribute 'format' = {FLOW_SEQUENCE_FORMAT!r})")
        version = int(attrs.get("format_version", 1))
        if version > FLOW_SEQUENCE_FORMAT_VERSION:
            raise ValueError(f"{path} has format_version {version}; this tsmsim reads versions up to "
                             f"{FLOW_SEQUENCE_FORMAT_VERSION}")
        missing = [key for key in _ATTRS if key not in attrs] + [key for key in _DATASETS
                                                                  if not isinstance(file.get(key), h5py.Dataset)]
        if missing:
            raise ValueError(f"{path}: not a complete flow sequence: no '{missing[0]}' "
                             f"(expected attributes {', '.join(_ATTRS)} and datasets {', '.join(_DATASETS)})")
        shape = (int(attrs["height"]), int(attrs["width"]))
        t0 = file["t0"][()]
        n = t0.shape[0] if t0.ndim == 1 else -1
        expected = {"flow": (n, *shape, 2), "data_mask": (n, *shape), "t0": (n,), "window_info_json": (n,)}
        kinds = {"flow": "f", "data_mask": "b", "t0": "f", "window_info_json": "O"}
        if "intensity" in file:  # optional
            expected["intensity"], kinds["intensity"] = (n, *shape), "f"
        for name, want in expected.items():
            got = file[name]
            if not isinstance(got, h5py.Dataset) or got.shape != want or got.dtype.kind != kinds[name]:
                raise ValueError(f"{path}: dataset '{name}' must be {kinds[name]!r}-kind of shape {want}, "
                                 f"got {got.dtype} of shape {got.shape}")
        tau, dt = float(attrs["tau"]), float(attrs["dt"])
        method, info_json = str(attrs["method"]), str(attrs["info_json"])
    if n > 1 and not np.all(np.diff(t0) > 0):
        k = int(np.flatnonzero(np.diff(t0) <= 0)[0])
        raise ValueError(f"{path}: t0 must increase, got t0[{k}]={t0[k]!r} then t0[{k + 1}]={t0[k + 1]!r} s")
    try:
        info = json.loads(info_json)
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: attribute 'info_json' is not valid JSON: {err}") from None
    return FlowSequence(path, t0, tau, dt, method, info, shape)
