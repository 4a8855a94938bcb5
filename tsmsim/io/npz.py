"""``.npz`` event files: plain numpy arrays, readable with ``np.load``.

Keys (each a ``.npy`` member of a deflate-compressed zip, as
``np.savez_compressed`` writes them)::

    x, y            (N,) uint16   pixel column and row
    t               (N,) float64  time in seconds (exact)
    p               (N,) int8     polarity +1 / -1
    width, height   ()   int64    sensor size in pixels
    format_version  ()   int64
    gt_times, gt_velocity, gt_velocity_mask, gt_intervals,
    gt_displacement, gt_displacement_mask     ground truth (optional)
    scene_toml      ()   str      the scene (optional)
    metadata_json   ()   str      JSON metadata (optional)

The writer streams: appended events and ground-truth samples go to
anonymous temporary files beside the output (never into memory), and are
copied into the zip in fixed-size blocks when the writer finishes.
"""

from __future__ import annotations

import dataclasses
import shutil
import tempfile
import zipfile
from pathlib import Path
from typing import BinaryIO

import numpy as np

from tsmsim.events import Events
from tsmsim.groundtruth import GroundTruth

__all__ = [
    "EVENTS_ONLY", "FORMAT_VERSION", "Sink",
    "read_event_arrays", "read_ground_truth_arrays", "read_metadata_json", "read_scene_toml",
]

FORMAT_VERSION = 1
"""Layout version written under the key ``format_version``."""

EVENTS_ONLY = False
"""npz files also hold ground truth, the scene and metadata."""

GT_PREFIX = "gt_"
COPY_BLOCK_BYTES = 1 << 22
"""Bytes copied at a time from the spooled events into the zip."""

_EVENT_DTYPES = {"x": np.dtype("<u2"), "y": np.dtype("<u2"), "t": np.dtype("<f8"), "p": np.dtype("i1")}
_GT_FIELDS = tuple(field.name for field in dataclasses.fields(GroundTruth))


class _Spool:
    """An array grown along its first axis in an anonymous temporary file."""

    def __init__(self, directory: Path, dtype: np.dtype) -> None:
        self.dtype = np.dtype(dtype)
        self.item_shape: tuple[int, ...] | None = None
        self.rows = 0
        self.file: BinaryIO = tempfile.TemporaryFile(dir=directory)

    def write(self, array: np.ndarray) -> None:
        array = np.ascontiguousarray(array, dtype=self.dtype)
        if self.item_shape is None:
            self.item_shape = array.shape[1:]
        self.file.write(array.data)
        self.rows += array.shape[0]

    def copy_into(self, archive: zipfile.ZipFile, key: str, item_shape: tuple[int, ...] = ()) -> None:
        """Write the spooled rows as member ``key.npy`` (``item_shape`` if nothing was written)."""
        shape = (self.rows,) + (self.item_shape if self.item_shape is not None else item_shape)
        header = {"descr": np.lib.format.dtype_to_descr(self.dtype), "fortran_order": False, "shape": shape}
        self.file.seek(0)
        with archive.open(f"{key}.npy", "w", force_zip64=True) as member:
            np.lib.format.write_array_header_1_0(member, header)
            shutil.copyfileobj(self.file, member, COPY_BLOCK_BYTES)

    def close(self) -> None:
        self.file.close()


class Sink:
    """Streams events into a new ``.npz`` file; used by :class:`tsmsim.io.EventFileWriter`.

    The caller validates everything; this class only writes.

    Parameters
    ----------
    path : pathlib.Path
        File to create (the temporary name; the caller renames it).
    width, height : int
        Sensor size in pixels.
    scene_toml : str or None
        Scene description stored under ``scene_toml``.
    metadata_json : str or None
        JSON text stored under ``metadata_json``.
    """

    def __init__(self, path: Path, width: int, height: int,
                 scene_toml: str | None, metadata_json: str | None) -> None:
        self._zip = zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, allowZip64=True)
        self._directory = path.parent
        self._shape = (height, width)
        self._spools: dict[str, _Spool] = {}
        self._gt_spools: dict[str, _Spool] = {}
        try:
            self._spools.update((name, _Spool(path.parent, dtype)) for name, dtype in _EVENT_DTYPES.items())
            self._write_scalars(width, height, scene_toml, metadata_json)
        except BaseException:
            self.abort()
            raise

    def _write_scalars(self, width: int, height: int, scene_toml: str | None, metadata_json: str | None) -> None:
        scalars = {"width": np.int64(width), "height": np.int64(height), "format_version": np.int64(FORMAT_VERSION)}
        if scene_toml is not None:
            scalars["scene_toml"] = np.str_(scene_toml)
        if metadata_json is not None:
            scalars["metadata_json"] = np.str_(metadata_json)
        for key, value in scalars.items():
            self._write_member(key, np.asarray(value))

    def _write_member(self, key: str, array: np.ndarray) -> None:
        with self._zip.open(f"{key}.npy", "w", force_zip64=True) as member:
            np.lib.format.write_array(member, array, allow_pickle=False)

    def append(self, events: Events) -> None:
        """Add validated, time-ordered events after those already written."""
        for name, spool in self._spools.items():
            spool.write(getattr(events, name))

    def write_ground_truth(self, ground_truth: GroundTruth) -> None:
        """Append ground-truth samples, stored under the ``gt_*`` keys."""
        for name in _GT_FIELDS:
            values = getattr(ground_truth, name)
            if name not in self._gt_spools:
                self._gt_spools[name] = _Spool(self._directory, values.dtype)
            self._gt_spools[name].write(values)

    def finish(self) -> None:
        """Copy the spooled events and ground truth into the zip as ``.npy`` members and close it."""
        for name, spool in self._spools.items():
            spool.copy_into(self._zip, name)
        for name, spool in self._gt_spools.items():
            spool.copy_into(self._zip, GT_PREFIX + name)
        self.abort()

    def abort(self) -> None:
        """Close the zip and drop the spools (the caller deletes the file)."""
        self._zip.close()
        for spool in (*self._spools.values(), *self._gt_spools.values()):
            spool.close()


def _open(path: Path) -> np.lib.npyio.NpzFile:
    try:
        archive = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile) as err:
        raise ValueError(f"{path} is not a readable .npz file: {err}") from None
    if not isinstance(archive, np.lib.npyio.NpzFile):
        raise ValueError(f"{path} holds a single array, not an .npz archive of event arrays")
    version = int(archive["format_version"]) if "format_version" in archive.files else FORMAT_VERSION
    if version > FORMAT_VERSION:
        archive.close()
        raise ValueError(f"{path} has format_version {version}; this tsmsim reads versions up to {FORMAT_VERSION}")
    return archive


def _get(archive: np.lib.npyio.NpzFile, key: str, path: Path, expected: str) -> np.ndarray:
    if key not in archive.files:
        raise ValueError(f"{path} has no array '{key}': expected {expected}")
    return archive[key]


_EVENT_LAYOUT = "event arrays x, y, t, p, width, height"


def read_event_arrays(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int, int]:
    """Read ``(x, y, t, p, width, height)``: t in float64 s, p as stored (+1/-1)."""
    with _open(path) as archive:
        x, y, t, p, width, height = (_get(archive, key, path, _EVENT_LAYOUT)
                                     for key in ("x", "y", "t", "p", "width", "height"))
    return x, y, t, p, int(width), int(height)


def read_ground_truth_arrays(path: Path) -> dict[str, np.ndarray] | None:
    """The ``gt_*`` arrays keyed by :class:`GroundTruth` field, or None without them."""
    with _open(path) as archive:
        if not any(key.startswith(GT_PREFIX) for key in archive.files):
            return None
        expected = "ground truth arrays " + ", ".join(GT_PREFIX + name for name in _GT_FIELDS)
        return {name: _get(archive, GT_PREFIX + name, path, expected) for name in _GT_FIELDS}


def read_scene_toml(path: Path) -> str | None:
    """The ``scene_toml`` text, or None without one."""
    with _open(path) as archive:
        return str(archive["scene_toml"]) if "scene_toml" in archive.files else None


def read_metadata_json(path: Path) -> str | None:
    """The ``metadata_json`` text, or None without one."""
    with _open(path) as archive:
        return str(archive["metadata_json"]) if "metadata_json" in archive.files else None
