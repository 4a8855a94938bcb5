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
import zlib
from pathlib import Path
from typing import BinaryIO

import numpy as np

from tsmsim.events import Events
from tsmsim.groundtruth import GroundTruth
from tsmsim.io._errors import require_content

__all__ = [
    "EVENTS_ONLY", "FORMAT_VERSION", "Sink",
    "GroundTruthFrames", "open_ground_truth_frames", "read_event_arrays", "read_ground_truth_arrays",
    "read_metadata_json", "read_scene_toml",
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
    require_content(path, "a zip archive's directory")
    try:
        archive = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise
    except (OSError, EOFError, ValueError, zipfile.BadZipFile) as err:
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


_NPY_HEADER_READERS = {(1, 0): np.lib.format.read_array_header_1_0, (2, 0): np.lib.format.read_array_header_2_0}


class GroundTruthFrames:
    """The ground truth of an ``.npz`` file, streamed from the zip one block of maps at a time.

    Used by :class:`tsmsim.io.GroundTruthFile`, which validates the layout.
    Each ``gt_*`` member is a ``.npy`` array, deflate-compressed as a whole:
    its header gives shape and dtype, and map ``k`` starts ``k`` map sizes
    after it in the decompressed stream. :meth:`blocks` decompresses a
    member once from start to end; :meth:`read` decompresses up to the maps
    it returns (a deflate stream cannot be entered in the middle), so late
    maps cost more than early ones.
    """

    def __init__(self, archive: zipfile.ZipFile, path: Path) -> None:
        self._zip = archive
        self._path = path
        self._members: dict[str, tuple[zipfile.ZipInfo, int]] = {}
        self.layout: dict[str, tuple[tuple[int, ...], np.dtype]] = {}
        expected = "ground truth arrays " + ", ".join(GT_PREFIX + name for name in _GT_FIELDS)
        for name in _GT_FIELDS:
            try:
                info = archive.getinfo(f"{self.key(name)}.npy")
            except KeyError:
                raise ValueError(f"{path} has no array '{self.key(name)}': expected {expected}") from None
            with self._open_member(info) as member:
                self.layout[name] = self._header(member, name)
                self._members[name] = (info, member.tell())

    @staticmethod
    def key(name: str) -> str:
        """The npz key of the field ``name``, for messages."""
        return GT_PREFIX + name

    def _open_member(self, info: zipfile.ZipInfo):
        try:
            return self._zip.open(info)
        except (OSError, zipfile.BadZipFile, NotImplementedError) as err:
            raise ValueError(f"{self._path}: member {info.filename!r} cannot be read: {err}") from None

    def _header(self, member, name: str) -> tuple[tuple[int, ...], np.dtype]:
        where = f"{self._path}: array '{self.key(name)}'"
        try:
            version = np.lib.format.read_magic(member)
            shape, fortran_order, dtype = _NPY_HEADER_READERS[version](member)
        except KeyError:
            raise ValueError(f"{where} is .npy version {version}; expected 1.0 or 2.0") from None
        except (ValueError, OSError, EOFError, zipfile.BadZipFile, zlib.error) as err:
            raise ValueError(f"{where} is not a readable .npy array: {err}") from None
        if dtype.hasobject:
            raise ValueError(f"{where} holds Python objects ({dtype}); expected numbers or bools")
        if fortran_order and len(shape) > 1:
            raise ValueError(f"{where} is stored in Fortran order; expected C order (as numpy writes by default)")
        return tuple(shape), dtype

    def _seek(self, member, name: str, offset: int) -> None:
        try:
            member.seek(offset)  # forward through the deflate stream, in bounded steps
        except (OSError, EOFError, zipfile.BadZipFile, zlib.error) as err:
            raise ValueError(f"{self._path}: array '{self.key(name)}' is damaged: {err}") from None

    def _rows(self, member, name: str, count: int) -> np.ndarray:
        shape, dtype = self.layout[name]
        buffer = bytearray(count * int(np.prod(shape[1:], dtype=np.int64)) * dtype.itemsize)
        view, done = memoryview(buffer), 0
        try:
            while done < len(buffer):
                got = member.readinto(view[done:])
                if not got:
                    raise EOFError(f"{len(buffer) - done} bytes missing")
                done += got
        except (OSError, EOFError, zipfile.BadZipFile, zlib.error) as err:
            raise ValueError(f"{self._path}: array '{self.key(name)}' is damaged or cut short: {err}") from None
        return np.frombuffer(buffer, dtype).reshape((count,) + shape[1:])

    def read(self, name: str, start: int, stop: int) -> np.ndarray:
        """Rows ``start`` to ``stop`` (exclusive) of the array ``name``."""
        shape, dtype = self.layout[name]
        info, offset = self._members[name]
        row_bytes = int(np.prod(shape[1:], dtype=np.int64)) * dtype.itemsize
        with self._open_member(info) as member:
            self._seek(member, name, offset + start * row_bytes)
            return self._rows(member, name, stop - start)

    def blocks(self, name: str, size: int):
        """The array ``name`` in consecutive blocks of ``size`` rows, decompressed once."""
        info, offset = self._members[name]
        n = self.layout[name][0][0]
        with self._open_member(info) as member:
            self._seek(member, name, offset)
            for start in range(0, n, size):
                yield self._rows(member, name, min(size, n - start))

    def close(self) -> None:
        self._zip.close()


def open_ground_truth_frames(path: Path) -> GroundTruthFrames | None:
    """The file's ground truth for streaming map by map (the file stays open), or None without one."""
    require_content(path, "a zip archive's directory")
    try:
        archive = zipfile.ZipFile(path)
    except FileNotFoundError:
        raise
    except (OSError, zipfile.BadZipFile) as err:
        raise ValueError(f"{path} is not a readable .npz file: {err}") from None
    try:
        names = archive.namelist()
        if "format_version.npy" in names:
            with archive.open("format_version.npy") as member:
                version = int(np.lib.format.read_array(member, allow_pickle=False))
            if version > FORMAT_VERSION:
                raise ValueError(f"{path} has format_version {version}; this tsmsim reads versions up to "
                                 f"{FORMAT_VERSION}")
        if not any(name.startswith(GT_PREFIX) for name in names):
            archive.close()
            return None
        return GroundTruthFrames(archive, path)
    except BaseException:
        archive.close()
        raise


def read_scene_toml(path: Path) -> str | None:
    """The ``scene_toml`` text, or None without one."""
    with _open(path) as archive:
        return str(archive["scene_toml"]) if "scene_toml" in archive.files else None


def read_metadata_json(path: Path) -> str | None:
    """The ``metadata_json`` text, or None without one."""
    with _open(path) as archive:
        return str(archive["metadata_json"]) if "metadata_json" in archive.files else None
