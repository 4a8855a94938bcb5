"""HDF5 event files in the DSEC layout, with ground truth and the scene.

The events follow DSEC's ``events.h5`` layout, so DSEC loaders read them;
tsmsim adds what makes a file self-describing and exact::

    /                   attrs: format="tsmsim-events", format_version, width,
                        height, tsmsim_version, metadata_json (optional)
    /events/x           (N,) uint16   pixel column
    /events/y           (N,) uint16   pixel row
    /events/t           (N,) int64    floor(t_seconds * 1e6) - t_offset, us
    /events/p           (N,) uint8    1 = ON (+1 in memory), 0 = OFF (-1)
    /events/t_seconds   (N,) float64  exact timestamps, s (tsmsim only)
    /ms_to_idx          (K,) uint64   index of the first event with t >= i*1000
    /t_offset           ()   int64    us, floor of the first event's time
    /flow/...           ground truth (times, velocity, velocity_mask,
                        intervals, displacement, displacement_mask)
    /scene/toml         ()   utf-8 string, the scene that made the events

DSEC stores ``events/t`` as uint32, which overflows after 71.6 minutes;
tsmsim stores int64 and says so in the dataset's attributes. ``events/t`` is
rounded down to the microsecond, so the exact float64 seconds are kept in
``events/t_seconds`` and the reader prefers them; a genuine DSEC file (no
``t_seconds``) is read as ``(t + t_offset) / 1e6``.

Event datasets are chunked, resizable and Blosc/zstd compressed
(:data:`EVENT_COMPRESSION`); the writer streams them through one fixed-size buffer
of :data:`EVENT_CHUNK` events. The ground-truth image stacks are stored one
map per chunk with Blosc/LZ4 and byte shuffle (:data:`GT_COMPRESSION`), which
any reader with the Blosc filter (``hdf5plugin``) decodes as before.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import hdf5plugin
import numpy as np

from tsmsim import __version__
from tsmsim.events import Events
from tsmsim.groundtruth import GroundTruth
from tsmsim.io._errors import require_content

__all__ = [
    "COMPRESSION", "DSEC_SENSOR_SIZE", "EVENT_CHUNK", "EVENT_COMPRESSION", "EVENTS_ONLY", "FORMAT_VERSION",
    "GT_COMPRESSION", "Sink",
    "GroundTruthFrames", "event_summary", "open_ground_truth_frames", "read_event_arrays", "read_ground_truth_arrays",
    "read_metadata_json", "read_scene_toml",
]

FORMAT_NAME = "tsmsim-events"
FORMAT_VERSION = 1
"""Layout version written to the root attribute ``format_version``."""

EVENTS_ONLY = False
"""HDF5 files also hold ground truth, the scene and metadata."""

EVENT_CHUNK = 1 << 16
"""Events per HDF5 chunk, and the capacity of the writer's buffer."""

DSEC_SENSOR_SIZE = (640, 480)
"""(width, height) assumed for files without ``width``/``height`` attributes (DSEC's cameras)."""

US_PER_S = 1e6
US_PER_MS = 1000
_INT64_LIMIT_S = 2.0**63 / US_PER_S

COMPRESSION = hdf5plugin.Blosc(cname="zstd", clevel=5, shuffle=hdf5plugin.Blosc.SHUFFLE)
"""Blosc/zstd level 5, byte shuffle: the filter event files used before :data:`EVENT_COMPRESSION`
(kept for the flow sequences of :mod:`tsmsim.io.flow_sequence`)."""

EVENT_COMPRESSION = hdf5plugin.Blosc(cname="zstd", clevel=1, shuffle=hdf5plugin.Blosc.SHUFFLE)
"""Filter of the event columns and ``ms_to_idx``: Blosc/zstd level 1, byte shuffle. On the
textured brick scene moving fast (1.76 million events) level 5 took 211 ns an event and level 1
41 ns, for files 5 % larger (ratio 2.68 instead of 2.81); on a slow pan's 0.46 million
events 11 ms instead of 24 ms, files still over 100 times smaller than the raw columns."""

GT_COMPRESSION = hdf5plugin.Blosc(cname="lz4", clevel=5, shuffle=hdf5plugin.Blosc.SHUFFLE)
"""Filter of the ground-truth image stacks (velocity, displacement and their masks): Blosc/LZ4
level 5, byte shuffle. Ground truth at 100 Hz is 540 MB of maps per simulated second at
640 x 480; zstd level 5 compressed them at about 300 MB/s, the largest cost of a slow pan.
LZ4 is 3 to 8 times faster (measured on a uniform pan, 2 and 4 sprite layers, a plane in
perspective: ``docs/scale.md``) and its files are as small on textured ground truth; on
uniform maps (a pan: 23 KB per velocity and displacement pair instead of 2 KB) it stops at
LZ4's ratio of about 250."""

_EVENT_DTYPES = {
    "x": np.uint16, "y": np.uint16, "t": np.int64, "p": np.uint8, "t_seconds": np.float64,
}
_EVENT_ATTRS = {
    "x": {"unit": "px", "definition": "pixel column, 0 <= x < width"},
    "y": {"unit": "px", "definition": "pixel row, 0 <= y < height"},
    "t": {
        "unit": "us",
        "definition": "floor(t_seconds * 1e6) - t_offset, computed in float64: "
                      "rounded down to the microsecond; events/t_seconds is exact",
        "dtype_reason": "int64, not DSEC's uint32, which overflows after 71.6 minutes",
    },
    "p": {"definition": "1 = ON (brightness rose, +1 in memory), 0 = OFF (-1), DSEC's rule"},
    "t_seconds": {"unit": "s", "definition": "exact float64 timestamps; prefer these to events/t"},
}
_GT_ATTRS = {
    "times": {"unit": "s"},
    "velocity": {"unit": "px/s", "definition": "[..., 0] along x, indexed [n, y, x]"},
    "velocity_mask": {"definition": "True where velocity is defined"},
    "intervals": {"unit": "s", "definition": "(t0, t1) per displacement field"},
    "displacement": {"unit": "px", "definition": "motion from t0 to t1, [..., 0] along x"},
    "displacement_mask": {"definition": "True where displacement is valid"},
}
_IMAGE_STACKS = ("velocity", "velocity_mask", "displacement", "displacement_mask")


class Sink:
    """Streams events into a new HDF5 file; used by :class:`tsmsim.io.EventFileWriter`.

    The caller validates everything; this class only writes. Events pass
    through one preallocated buffer of :data:`EVENT_CHUNK` events, flushed to
    the resizable datasets whenever it fills, so memory stays bounded however
    many events are appended.

    Parameters
    ----------
    path : pathlib.Path
        File to create (the temporary name; the caller renames it).
    width, height : int
        Sensor size in pixels.
    scene_toml : str or None
        Scene description stored in ``scene/toml``.
    metadata_json : str or None
        JSON text stored in the root attribute ``metadata_json``.
    """

    def __init__(self, path: Path, width: int, height: int,
                 scene_toml: str | None, metadata_json: str | None) -> None:
        self._file = h5py.File(path, "w")
        try:
            self._create_layout(width, height, scene_toml, metadata_json)
        except BaseException:
            self._file.close()
            raise
        self._buffer = {name: np.empty(EVENT_CHUNK, dtype) for name, dtype in
                        (("x", np.uint16), ("y", np.uint16), ("t", np.float64), ("p", np.int8))}
        self._buffered = 0
        self._written = 0
        self._t_offset_us: int | None = None
        self._next_ms = 0
        self._gt: dict[str, h5py.Dataset] | None = None  # flow/ datasets, once the first ground truth came

    def _create_layout(self, width: int, height: int, scene_toml: str | None, metadata_json: str | None) -> None:
        attrs = self._file.attrs
        attrs["format"] = FORMAT_NAME
        attrs["format_version"] = FORMAT_VERSION
        attrs["tsmsim_version"] = __version__
        attrs["width"] = width
        attrs["height"] = height
        if metadata_json is not None:
            attrs["metadata_json"] = metadata_json
        events = self._file.create_group("events")
        for name, dtype in _EVENT_DTYPES.items():
            dataset = events.create_dataset(
                name, shape=(0,), maxshape=(None,), dtype=dtype, chunks=(EVENT_CHUNK,), **EVENT_COMPRESSION
            )
            dataset.attrs.update(_EVENT_ATTRS[name])
        ms_to_idx = self._file.create_dataset(
            "ms_to_idx", shape=(0,), maxshape=(None,), dtype=np.uint64, chunks=(EVENT_CHUNK,), **EVENT_COMPRESSION
        )
        ms_to_idx.attrs["definition"] = (
            "ms_to_idx[i] = index of the first event with events/t >= i*1000, "
            "one entry per millisecond up to the last event"
        )
        if scene_toml is not None:
            self._file.create_dataset("scene/toml", data=scene_toml, dtype=h5py.string_dtype("utf-8"))

    @property
    def buffered(self) -> int:
        """Events held in memory, waiting for the next flush (at most :data:`EVENT_CHUNK`)."""
        return self._buffered

    def append(self, events: Events) -> None:
        """Add validated, time-ordered events after those already written."""
        if len(events) and max(abs(events.t[0]), abs(events.t[-1])) >= _INT64_LIMIT_S:
            raise ValueError(
                f"event times must be within +/-{_INT64_LIMIT_S:.3g} s to fit int64 microseconds, "
                f"got {events.t[0]!r}..{events.t[-1]!r}"
            )
        start = 0
        while start < len(events):
            take = min(EVENT_CHUNK - self._buffered, len(events) - start)
            stop = self._buffered + take
            for name in self._buffer:
                self._buffer[name][self._buffered:stop] = getattr(events, name)[start:start + take]
            self._buffered = stop
            start += take
            if self._buffered == EVENT_CHUNK:
                self._flush()

    def _flush(self) -> None:
        if self._buffered == 0:
            return
        n = self._buffered
        t_seconds = self._buffer["t"][:n]
        t_us_absolute = np.floor(t_seconds * US_PER_S).astype(np.int64)
        if self._t_offset_us is None:
            self._t_offset_us = int(t_us_absolute[0])
        t_us = t_us_absolute - self._t_offset_us
        columns = {
            "x": self._buffer["x"][:n], "y": self._buffer["y"][:n], "t": t_us,
            "p": (self._buffer["p"][:n] > 0).astype(np.uint8), "t_seconds": t_seconds,
        }
        first, end = self._written, self._written + n
        events = self._file["events"]
        for name, values in columns.items():
            dataset = events[name]
            dataset.resize((end,))
            dataset[first:end] = values
            _place_chunks(dataset)
        self._extend_ms_to_idx(t_us, first)
        self._written = end
        self._buffered = 0

    def _extend_ms_to_idx(self, t_us: np.ndarray, first: int) -> None:
        # Every earlier event has t < next_ms * 1000, so the first event at or
        # after each new millisecond boundary up to this flush's last event
        # lies in this flush.
        last_ms = int(t_us[-1]) // US_PER_MS
        if last_ms < self._next_ms:
            return
        boundaries = np.arange(self._next_ms, last_ms + 1, dtype=np.int64) * US_PER_MS
        indices = (first + np.searchsorted(t_us, boundaries, side="left")).astype(np.uint64)
        dataset = self._file["ms_to_idx"]
        dataset.resize((last_ms + 1,))
        dataset[self._next_ms:] = indices
        _place_chunks(dataset)
        self._next_ms = last_ms + 1

    def write_ground_truth(self, ground_truth: GroundTruth) -> None:
        """Append ground-truth samples to group ``flow/`` (image stacks chunked per frame, compressed).

        The image stacks have no chunk cache (``rdcc_nbytes=0``): every map
        is compressed and written when it is appended, in the order of the
        calls, so where it lands in the file depends on that order alone
        and nothing is left to flush (flushing cached chunks after every
        map cost as much as compressing them). ``times`` and ``intervals``
        are small and flushed after each call (:func:`_place_chunks`).
        """
        if self._gt is None:
            group = self._file.require_group("flow")
            self._gt = {}
            for name, attrs in _GT_ATTRS.items():
                values = getattr(ground_truth, name)
                options = (dict(chunks=(1,) + values.shape[1:], rdcc_nbytes=0, **GT_COMPRESSION)
                           if name in _IMAGE_STACKS else {})
                dataset = group.create_dataset(name, shape=(0,) + values.shape[1:], dtype=values.dtype,
                                               maxshape=(None,) + values.shape[1:], **options)
                dataset.attrs.update(attrs)
                self._gt[name] = dataset
        for name, dataset in self._gt.items():
            values = getattr(ground_truth, name)
            if not values.shape[0]:
                continue
            start = dataset.shape[0]
            dataset.resize((start + values.shape[0],) + values.shape[1:])
            dataset[start:] = values
            if name not in _IMAGE_STACKS:
                _place_chunks(dataset)

    def finish(self) -> None:
        """Write the buffered events and ``t_offset``, and close the file."""
        self._flush()
        t_offset = self._file.create_dataset("t_offset", data=np.int64(self._t_offset_us or 0))
        t_offset.attrs["unit"] = "us"
        self._file.close()

    def abort(self) -> None:
        """Close the file without completing it (the caller deletes it)."""
        self._file.close()


def _place_chunks(dataset: h5py.Dataset) -> None:
    """Write the dataset's cached chunks now, so that where they land in the file depends on the
    order of the writes alone. Left to the chunk cache, they are written when the last h5py object of
    the dataset is freed, which a profiler holding a frame (Dask's does) can delay: the same content
    would then give other bytes."""
    dataset.flush()


def _open(path: Path) -> h5py.File:
    require_content(path, "an HDF5 superblock")
    try:
        return h5py.File(path, "r")
    except FileNotFoundError:
        raise
    except OSError as err:
        raise ValueError(f"{path} is not a readable HDF5 file: {err}") from None


def _check_version(file: h5py.File, path: Path) -> None:
    version = file.attrs.get("format_version")
    if version is not None and int(version) > FORMAT_VERSION:
        raise ValueError(
            f"{path} has format_version {int(version)}; this tsmsim reads versions up to {FORMAT_VERSION}"
        )


def _dataset(file: h5py.File, key: str, path: Path, expected: str) -> h5py.Dataset:
    node = file.get(key)
    if not isinstance(node, h5py.Dataset):
        raise ValueError(f"{path} has no dataset '{key}': expected {expected}")
    return node


_EVENT_LAYOUT = "the DSEC event layout events/x, events/y, events/t, events/p, t_offset"


def _seconds_at(file: h5py.File, path: Path):
    """``(dataset, to_seconds)``: the event times and how to turn a slice of them into float64 s."""
    events = file["events"]
    if "t_seconds" in events:
        return _dataset(file, "events/t_seconds", path, "float64 seconds"), lambda values: values
    t_offset = int(_dataset(file, "t_offset", path, _EVENT_LAYOUT)[()])
    return (_dataset(file, "events/t", path, _EVENT_LAYOUT),
            lambda values: (values.astype(np.int64) + t_offset) / US_PER_S)


def _first_after(times: h5py.Dataset, to_seconds, t: float) -> int:
    """Index of the first event later than ``t`` s (times sorted): a bisection reading one value per step."""
    low, high = 0, times.shape[0]
    while low < high:
        middle = (low + high) // 2
        if to_seconds(times[middle:middle + 1])[0] <= t:
            low = middle + 1
        else:
            high = middle
    return low


def read_event_arrays(path: Path, between: tuple[float, float] | None = None
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int, int]:
    """Read ``(x, y, t, p, width, height)``: t in float64 s, p as +1/-1 int8.

    With ``between = (t_start, t_end)`` only the events of ``(t_start, t_end]``
    are read from disk (found by bisection on the sorted times), so a window
    of a long recording costs what the window holds.

    Raises ``ValueError`` naming the file and the missing dataset when the
    layout is not DSEC's, or when ``events/p`` holds values other than 0/1.
    """
    with _open(path) as file:
        _check_version(file, path)
        columns = [_dataset(file, f"events/{name}", path, _EVENT_LAYOUT) for name in "xytp"]
        lengths = {name: d.shape for name, d in zip("xytp", columns)}
        if len(set(lengths.values())) != 1:
            raise ValueError(f"{path}: events/x, y, t, p must have one common length, got shapes {lengths}")
        times, to_seconds = _seconds_at(file, path)
        if between is None:
            rows = slice(None)
        else:
            rows = slice(*(_first_after(times, to_seconds, bound) for bound in between))
        x, y, p = (columns[k][rows] for k in (0, 1, 3))
        t = to_seconds(times[rows])
        has_size = "width" in file.attrs and "height" in file.attrs
        width, height = (int(file.attrs["width"]), int(file.attrs["height"])) if has_size else DSEC_SENSOR_SIZE
    if p.size and not np.all((p == 0) | (p == 1)):
        bad = p[(p != 0) & (p != 1)][0]
        raise ValueError(f"{path}: events/p must be 1 (ON) or 0 (OFF), got {bad}")
    if not has_size and x.size and (x.max() >= width or y.max() >= height):
        raise ValueError(
            f"{path} has no width/height attributes and its events exceed DSEC's {width}x{height} sensor "
            f"(max x={x.max()}, max y={y.max()})"
        )
    polarity = p.astype(np.int8) * 2 - 1
    return x, y, t, polarity, width, height


SUMMARY_BLOCK = 1 << 20
"""Events read at a time by :func:`event_summary`."""


def event_summary(path: Path) -> tuple[int, int, float | None, float | None, int, int]:
    """``(n_events, n_on, t_first, t_last, width, height)`` read block by block (bounded memory)."""
    with _open(path) as file:
        _check_version(file, path)
        polarity = _dataset(file, "events/p", path, _EVENT_LAYOUT)
        times, to_seconds = _seconds_at(file, path)
        n = int(times.shape[0])
        n_on = sum(int(np.count_nonzero(polarity[k:k + SUMMARY_BLOCK])) for k in range(0, n, SUMMARY_BLOCK))
        first = float(to_seconds(times[:1])[0]) if n else None
        last = float(to_seconds(times[n - 1:n])[0]) if n else None
        has_size = "width" in file.attrs and "height" in file.attrs
        width, height = (int(file.attrs["width"]), int(file.attrs["height"])) if has_size else DSEC_SENSOR_SIZE
    return n, n_on, first, last, width, height


def read_ground_truth_arrays(path: Path) -> dict[str, np.ndarray] | None:
    """The arrays of group ``flow/`` keyed by :class:`GroundTruth` field, or None without one."""
    with _open(path) as file:
        _check_version(file, path)
        if "flow" not in file:
            return None
        expected = "flow/ with " + ", ".join(_GT_ATTRS)
        return {name: _dataset(file, f"flow/{name}", path, expected)[()] for name in _GT_ATTRS}


class GroundTruthFrames:
    """The ground truth of an open tsmsim HDF5 file, read one slice of maps at a time.

    Used by :class:`tsmsim.io.GroundTruthFile`, which validates the layout
    and reads ``flow/times`` and ``flow/intervals`` whole; every image stack
    is sliced along its first axis (stored one map per chunk, so a slice
    decompresses only the maps it needs).
    """

    def __init__(self, file: h5py.File, path: Path) -> None:
        self._file = file
        self._path = path
        expected = "flow/ with " + ", ".join(_GT_ATTRS)
        self._datasets = {name: _dataset(file, f"flow/{name}", path, expected) for name in _GT_ATTRS}
        self.layout = {name: (dataset.shape, dataset.dtype) for name, dataset in self._datasets.items()}

    @staticmethod
    def key(name: str) -> str:
        """Where the field ``name`` lives in the file, for messages."""
        return f"flow/{name}"

    def read(self, name: str, start: int, stop: int) -> np.ndarray:
        """Rows ``start`` to ``stop`` (exclusive) of the dataset ``flow/<name>``."""
        try:
            return self._datasets[name][start:stop]
        except OSError as err:  # a damaged chunk, a filter that is not installed
            raise ValueError(f"{self._path}: '{self.key(name)}' cannot be read: {err}") from None

    def blocks(self, name: str, size: int):
        """The image stack ``name`` in consecutive slices of ``size`` maps."""
        n = self.layout[name][0][0]
        for start in range(0, n, size):
            yield self.read(name, start, min(start + size, n))

    def close(self) -> None:
        self._file.close()


def open_ground_truth_frames(path: Path) -> GroundTruthFrames | None:
    """The file's ground truth for reading map by map (the file stays open), or None without one."""
    file = _open(path)
    try:
        _check_version(file, path)
        if "flow" not in file:
            file.close()
            return None
        return GroundTruthFrames(file, path)
    except BaseException:
        file.close()
        raise


def read_scene_toml(path: Path) -> str | None:
    """The text of ``scene/toml``, or None without one."""
    with _open(path) as file:
        _check_version(file, path)
        if "scene" not in file:
            return None
        return _dataset(file, "scene/toml", path, "a utf-8 string").asstr()[()]


def read_metadata_json(path: Path) -> str | None:
    """The root attribute ``metadata_json``, or None without one."""
    with _open(path) as file:
        _check_version(file, path)
        value = file.attrs.get("metadata_json")
    return None if value is None else str(value)
