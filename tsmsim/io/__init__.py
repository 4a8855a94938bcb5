"""Event files: HDF5 (DSEC layout), ``.npz``, plain text and the real sensors' formats.

The format follows the file's suffix (``format=`` picks another, see
:data:`EVENT_FORMATS`; ``docs/formats.md`` has the table):

=============  ===============================================================
``.h5/.hdf5``  DSEC's ``events.h5`` layout plus exact float64 times, ground
               truth, the scene's TOML and metadata (:mod:`tsmsim.io.hdf5`)
``.npz``       the same content as plain numpy arrays (:mod:`tsmsim.io.npz`)
``.txt``       events only, one ``t x y p`` line each (:mod:`tsmsim.io.text`)
``.aedat4``,   events only, in integer microseconds, read and written
``.raw``,      through faery (:mod:`tsmsim.io.recordings`,
``.dat``,      :mod:`tsmsim.io.faery_writers`): AEDAT4, EVT 3.0 (or EVT 2.0
``.es``,       with ``format="evt2"``), DAT 2, Event Stream, CSV
``.csv``
=============  ===============================================================

Round trips through ``.h5``, ``.npz`` and ``.txt`` are exact, bit for bit;
the others keep times to the microsecond, and a writer that had to round
says how many times it changed with one :class:`LossyFormatWarning`. Files are written under a temporary
name and renamed into place only when complete: a reader never sees a
half-written file, and a failed write leaves whatever the path held before.
:class:`EventFileWriter` streams events in time-ordered chunks with bounded
memory; :func:`write_events` writes a whole :class:`~tsmsim.events.Events`
at once through it.

No lost files, clear errors:

* :func:`check_output` refuses, before any work, an output that is one of
  the inputs, exists (without ``force``), is a folder, has a suffix tsmsim
  does not write, or lies in a folder where no file can be created; the
  writers turn what the operating system refuses later (a full disk) into
  the same one-line :class:`OutputError`, and delete their temporary file;
* :func:`cleanup_on_signals` makes SIGTERM and SIGINT delete the temporary
  files of every writer still open; a temporary file left by a writer that
  was killed outright is deleted by the next writer of the same path;
* a zero-byte input is a ``ValueError`` that says so; a real recording cut
  inside a record is read up to the cut with a :class:`TruncatedFileWarning`.

:func:`open_ground_truth` reads a file's ground truth one map at a time
(:mod:`tsmsim.io.ground_truth_file`), :func:`read_ground_truth` all at once.
Estimated flows have their own files: one window in :mod:`tsmsim.io.flow`
(``.npz``, or a DSEC flow PNG), many windows of a recording in
:mod:`tsmsim.io.flow_sequence` (HDF5).

Examples
--------
>>> with EventFileWriter("run.h5", width=346, height=260) as writer:  # doctest: +SKIP
...     for chunk in simulate_in_chunks():
...         writer.append(chunk)
...     writer.write_ground_truth(ground_truth)
>>> events = read_events("run.h5")  # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import warnings
from collections.abc import Iterator
from pathlib import Path
from types import TracebackType

import numpy as np

from tsmsim.events import MAX_SENSOR_SIDE, Events
from tsmsim.groundtruth import GroundTruth
from tsmsim.io._atomic import AtomicTarget, cleanup_on_signals, write_atomically
from tsmsim.io._errors import OutputError, TruncatedFileWarning, output_error
from tsmsim.io._formats import EVENT_FORMATS, FORMATS, WRITABLE_SUFFIXES, EventFormat, event_format, format_of
from tsmsim.io.faery_writers import LossyFormatWarning
from tsmsim.io import hdf5, recordings
from tsmsim.io._output import check_output
from tsmsim.io.flow import FlowFile, read_dsec_png, read_flow, write_dsec_png, write_flow
from tsmsim.io.flow_sequence import FlowSequence, FlowSequenceWriter, read_flow_sequence, write_flow_sequence
from tsmsim.io.ground_truth_file import GroundTruthFile, GroundTruthSummary, open_ground_truth

__all__ = [
    "EVENT_FORMATS", "FORMATS", "AtomicTarget", "EventFileWriter", "EventFormat", "EventSummary", "FlowFile", "FlowSequence", "FlowSequenceWriter",
    "GroundTruthFile", "GroundTruthSummary", "LossyFormatWarning", "OutputError", "TruncatedFileWarning", "WRITABLE_SUFFIXES", "check_output",
    "cleanup_on_signals", "describe_events", "event_format", "iter_events", "open_ground_truth", "read_dsec_png", "read_events", "read_flow",
    "read_flow_sequence", "read_ground_truth", "read_metadata", "read_scene_toml", "write_atomically", "write_dsec_png",
    "write_events", "write_flow", "write_flow_sequence",
]


def _events_only_error(path: Path, what: str) -> ValueError:
    return ValueError(f"{path}: {path.suffix} event files hold events only, not {what}; use .h5 or .npz to store it")


def _checked_scene_toml(scene_toml: str | None) -> str | None:
    if scene_toml is None:
        return None
    if not isinstance(scene_toml, str):
        raise TypeError(f"scene_toml must be a str (the TOML text), got {type(scene_toml).__name__}")
    try:
        scene_toml.encode("utf-8")
    except UnicodeEncodeError as err:
        raise ValueError(f"scene_toml must be valid UTF-8 text (TOML is), got {err.object[err.start]!r} "
                         f"at {err.start}") from None
    if "\x00" in scene_toml:
        raise ValueError(f"scene_toml must not contain NUL characters (not valid TOML), found at {scene_toml.index(chr(0))}")
    return scene_toml


def _metadata_json(metadata: dict | None) -> str | None:
    """JSON text of ``metadata``; raise unless it reads back as the same dict."""
    if metadata is None:
        return None
    if not isinstance(metadata, dict):
        raise TypeError(f"metadata must be a dict, got {type(metadata).__name__}")
    try:
        encoded = json.dumps(metadata, allow_nan=False)
    except (TypeError, ValueError) as err:
        raise ValueError(f"metadata must be JSON-serialisable (no NaN or infinity): {err}") from None
    if json.loads(encoded) != metadata:
        raise ValueError(
            "metadata must survive a JSON round trip unchanged (string keys; lists, not tuples), "
            f"got {metadata!r}"
        )
    return encoded


class EventFileWriter:
    """Write events chunk by chunk into one file, atomically.

    The format follows the suffix of ``path``, or ``format`` (see
    :data:`EVENT_FORMATS`). Data go
    to a temporary file beside ``path``; :meth:`close` completes it and
    renames it to ``path``, replacing any file there in one step. Used as a
    context manager, an exception inside the ``with`` block deletes the
    temporary file and leaves ``path`` untouched. Memory stays bounded: the
    HDF5 writer keeps one buffer of :data:`tsmsim.io.hdf5.EVENT_CHUNK`
    events, the npz writer spools events to anonymous temporary files, the
    text writer writes lines as they come, the faery formats encode each
    chunk as it comes.

    Parameters
    ----------
    path : path-like
        Output file: ``.h5``, ``.hdf5``, ``.npz``, ``.txt``, ``.aedat4``,
        ``.raw`` (EVT 3.0), ``.dat``, ``.es`` or ``.csv``.
    width, height : int
        Sensor size in pixels, 1 to 65536 each (less for some formats:
        EVT 2048, DAT 16384, AEDAT4 32767, Event Stream 65535).
    scene_toml : str, optional
        The scene's TOML text, stored so the file says what made it.
    metadata : dict, optional
        JSON-serialisable facts about the run (seed, thresholds, ...).
    format : str, optional
        A name of :data:`EVENT_FORMATS` (``"evt2"``, ...) to use instead of
        the one the suffix picks.

    Raises
    ------
    ValueError
        Unknown suffix or format, bad sensor size (or one too large for the
        format), metadata that JSON does not round-trip, or a scene/metadata
        for an events-only format.
    OutputError
        ``path`` is a folder or its
        folder does not exist, or the operating system refuses the file
        (no permission, read-only file system, full disk), here or later in
        :meth:`append`, :meth:`write_ground_truth` or :meth:`close`: one
        line naming ``path``; the temporary file is deleted and the writer
        closed.
    """

    def __init__(self, path: str | os.PathLike, *, width: int, height: int,
                 scene_toml: str | None = None, metadata: dict | None = None, format: str | None = None) -> None:
        self.format = event_format(path, format)
        for name, side in (("width", width), ("height", height)):
            if isinstance(side, bool) or not isinstance(side, (int, np.integer)) or not 0 < side <= MAX_SENSOR_SIDE:
                raise ValueError(f"{name} must be an integer in 1..{MAX_SENSOR_SIDE}, got {side!r}")
        self.width, self.height = int(width), int(height)
        scene_toml = _checked_scene_toml(scene_toml)
        metadata_json = _metadata_json(metadata)
        if self.format.events_only and scene_toml is not None:
            raise _events_only_error(Path(path), "a scene")
        if self.format.events_only and metadata:
            raise _events_only_error(Path(path), "metadata")
        self._target = AtomicTarget(path)
        try:
            self._sink = self.format.sink(self._target.temp, self.width, self.height, scene_toml, metadata_json)
        except OSError as err:
            self._target.discard()
            raise output_error(self._target.final, err) from None
        except BaseException:
            self._target.discard()
            raise
        self._last_t = -math.inf
        self._n_events = 0
        self._open = True

    @property
    def path(self) -> Path:
        """The final path the file is renamed to on :meth:`close`."""
        return self._target.final

    @property
    def n_events(self) -> int:
        """Events appended so far."""
        return self._n_events

    def _require_open(self) -> None:
        if not self._open:
            raise ValueError(f"the writer for {self.path} is already closed")

    def _refused(self, err: OSError) -> OutputError:
        """Close and delete the temporary file after the OS refused a write; the error to raise."""
        self._open = False
        try:
            self._sink.abort()
        except Exception:  # the file is broken already; what counts is the first error
            pass
        self._target.discard()
        return output_error(self.path, err)

    def append(self, events: Events) -> None:
        """Append a chunk of events, later than (or at the time of) the last one.

        Parameters
        ----------
        events : Events
            A chunk for this writer's sensor, sorted by time, with
            ``events.t[0]`` not earlier than the last event appended.

        Raises
        ------
        ValueError
            A different sensor size, coordinates outside the sensor, bad
            polarity, unsorted or non-finite times, or a chunk that starts
            before the last event already appended.
        """
        self._require_open()
        if not isinstance(events, Events):
            raise TypeError(f"append takes an Events, got {type(events).__name__}")
        if events.shape != (self.height, self.width):
            raise ValueError(
                f"chunk is for a {events.width}x{events.height} sensor, the writer for {self.path} "
                f"is for {self.width}x{self.height}"
            )
        try:
            events.validate()
        except ValueError as err:
            raise ValueError(f"cannot append to {self.path}: {err}") from None
        if len(events) == 0:
            return
        if events.t[0] < self._last_t:
            raise ValueError(
                f"chunks must come in time order: this chunk starts at t={events.t[0]!r} s, "
                f"before the last event already appended to {self.path} at t={self._last_t!r} s"
            )
        try:
            self._sink.append(events)
        except OSError as err:
            raise self._refused(err) from None
        self._last_t = float(events.t[-1])
        self._n_events += len(events)

    def write_ground_truth(self, ground_truth: GroundTruth) -> None:
        """Append ground-truth samples (any number of calls, any time before :meth:`close`).

        Each call adds its velocity samples after those already written and
        its displacement intervals after theirs, so a long sequence's ground
        truth can be written in batches with bounded memory.

        Raises
        ------
        ValueError
            A ``.txt`` file, or a ground truth whose images are not
            ``height`` x ``width``.
        """
        self._require_open()
        if not isinstance(ground_truth, GroundTruth):
            raise TypeError(f"write_ground_truth takes a GroundTruth, got {type(ground_truth).__name__}")
        if self.format.events_only:
            raise _events_only_error(self.path, "ground truth")
        for name in ("velocity", "displacement"):
            image_shape = getattr(ground_truth, name).shape[1:3]
            if image_shape != (self.height, self.width):
                raise ValueError(
                    f"ground truth {name} images are {image_shape} (H, W), the sensor of {self.path} "
                    f"is {(self.height, self.width)}"
                )
        try:
            self._sink.write_ground_truth(ground_truth)
        except OSError as err:
            raise self._refused(err) from None

    def close(self) -> Path:
        """Complete the file and rename it to :attr:`path`; return that path.

        If completing fails, the temporary file is deleted and the error
        raised (an :class:`OutputError` when the operating system refuses).

        Warns
        -----
        LossyFormatWarning
            The format rounded some times (one line: how many, by how much).
        """
        self._require_open()
        try:
            self._sink.finish()
        except OSError as err:
            raise self._refused(err) from None
        except BaseException:
            self.abort()
            raise
        self._open = False
        try:
            path = self._target.commit()  # deletes the temporary file when the OS refuses
        except BaseException:
            self._target.discard()
            raise
        loss = self._sink.loss(path) if hasattr(self._sink, "loss") else None
        if loss:
            warnings.warn(loss, LossyFormatWarning, stacklevel=2)
        return path

    def abort(self) -> None:
        """Give up: delete the temporary file, leave :attr:`path` untouched."""
        self._require_open()
        self._open = False
        try:
            self._sink.abort()
        finally:
            self._target.discard()

    def __enter__(self) -> "EventFileWriter":
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 traceback: TracebackType | None) -> None:
        if not self._open:
            return
        if exc_type is None:
            self.close()
        else:
            self.abort()


def write_events(path: str | os.PathLike, events: Events, ground_truth: GroundTruth | None = None,
                 scene_toml: str | None = None, metadata: dict | None = None, format: str | None = None) -> Path:
    """Write events (and optionally ground truth, scene and metadata) to one file, atomically.

    Parameters
    ----------
    path : path-like
        Output file; the suffix picks the format (see :class:`EventFileWriter`).
        Only ``.h5``, ``.hdf5`` and ``.npz`` hold more than events.
    events : Events
        The events, sorted by time.
    ground_truth : GroundTruth, optional
        Flow of the sequence, images of the sensor's size.
    scene_toml : str, optional
        The scene's TOML text.
    metadata : dict, optional
        JSON-serialisable facts about the run.
    format : str, optional
        A name of :data:`EVENT_FORMATS`, instead of the one the suffix picks.

    Returns
    -------
    pathlib.Path
        The path written.

    Raises
    ------
    ValueError
        Unknown suffix, ground truth/scene/metadata for ``.txt``, or invalid
        events (see :meth:`EventFileWriter.append`).
    OutputError
        The path cannot be written (see :class:`EventFileWriter`); nothing
        is left behind.
    """
    if not isinstance(events, Events):
        raise TypeError(f"events must be an Events, got {type(events).__name__}")
    if ground_truth is not None and event_format(path, format).events_only:
        raise _events_only_error(Path(path), "ground truth")
    with EventFileWriter(path, width=events.width, height=events.height, scene_toml=scene_toml,
                         metadata=metadata, format=format) as writer:
        writer.append(events)
        if ground_truth is not None:
            writer.write_ground_truth(ground_truth)
    return writer.path


def read_events(path: str | os.PathLike, *, between: tuple[float, float] | None = None) -> Events:
    """Read the events of a ``.h5``/``.hdf5``, ``.npz`` or ``.txt`` file, or of a
    real sensor's ``.es``, ``.raw`` (EVT), ``.dat``, ``.aedat4`` or ``.csv`` recording.

    HDF5 files are read in the DSEC layout: times from ``events/t_seconds``
    when present (tsmsim files), else ``(events/t + t_offset) / 1e6``; a file
    without ``width``/``height`` attributes is taken to be DSEC's 640x480.

    Parameters
    ----------
    path : path-like
        The file; its suffix picks the format.
    between : (t_start, t_end), optional
        Only the events of ``(t_start, t_end]`` (seconds). HDF5 files then
        read just that slice from disk; other formats are read whole and
        sliced.

    Returns
    -------
    Events
        Validated: coordinates on the sensor, polarity +1/-1, sorted times.

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    ValueError
        Unknown suffix, an empty (0-byte) file, a file cut inside its header,
        or a file of the wrong layout (names the file and the missing key or
        bad value).

    Warns
    -----
    TruncatedFileWarning
        A real recording that ends inside an event record: the events before
        the cut are returned, and the warning says how many.
    """
    path = Path(path)
    if between is not None and not between[0] <= between[1]:
        raise ValueError(f"between must be (t_start, t_end) with t_start <= t_end in s, got {between!r}")
    module = format_of(path)
    if between is not None and module is not hdf5:
        return read_events(path).between(*between)
    arrays = module.read_event_arrays(path) if between is None else module.read_event_arrays(path, between)
    x, y, t, p, width, height = arrays
    try:  # Events checks coordinates, polarity and times, naming the first bad value
        return Events(x, y, t, p, width=width, height=height)
    except (ValueError, TypeError) as err:
        raise ValueError(f"{path}: {err}") from None


STREAM_CHUNK = 1 << 18
"""Events per chunk of :func:`iter_events` (about 4 MiB in memory) where the format does not chunk itself."""


def iter_events(path: str | os.PathLike) -> tuple[int, int, Iterator[Events]]:
    """The events of a file as time-ordered chunks, with bounded memory where the format allows.

    The faery formats are decoded chunk by chunk (see
    :func:`tsmsim.io.recordings.iter_event_arrays`); HDF5 files are read in
    time windows of about :data:`STREAM_CHUNK` events; ``.npz`` and
    ``.txt`` files are read whole, then cut into chunks.

    Returns
    -------
    width, height : int
        The sensor size.
    chunks : iterator of Events
        Validated chunks in time order, each after the one before.

    Raises
    ------
    ValueError
        As :func:`read_events`, naming the file; the faery formats also
        when their times go backwards (streaming cannot sort them).
    """
    path = Path(path)
    module = format_of(path)
    if module is recordings:
        width, height, arrays = recordings.iter_event_arrays(path)

        def checked() -> Iterator[Events]:
            for x, y, t, p in arrays:
                yield Events(x, y, t, p, width=width, height=height)

        return width, height, checked()
    if module is hdf5:
        summary = describe_events(path)
        if not summary.n_events:
            return summary.width, summary.height, iter(())
        n_windows = max(1, math.ceil(summary.n_events / STREAM_CHUNK))
        edges = np.linspace(summary.t_first, summary.t_last, n_windows + 1)
        edges[0] = np.nextafter(summary.t_first, -np.inf)  # windows are (a, b]
        edges[-1] = summary.t_last
        windows = (read_events(path, between=(float(a), float(b))) for a, b in zip(edges[:-1], edges[1:]))
        return summary.width, summary.height, windows
    events = read_events(path)
    return events.width, events.height, (events._take(slice(k, k + STREAM_CHUNK))
                                         for k in range(0, len(events), STREAM_CHUNK))


@dataclasses.dataclass(frozen=True)
class EventSummary:
    """What :func:`describe_events` finds: counts, time span in s (None without events), sensor size."""

    n_events: int
    n_on: int
    t_first: float | None
    t_last: float | None
    width: int
    height: int


def describe_events(path: str | os.PathLike) -> EventSummary:
    """Count the events of a file and give their time span, without holding them all (HDF5).

    HDF5 files are read block by block; the other formats are read whole.
    """
    path = Path(path)
    module = format_of(path)
    if module is hdf5:
        return EventSummary(*hdf5.event_summary(path))
    events = read_events(path)
    span = events.time_span or (None, None)
    return EventSummary(len(events), int(np.count_nonzero(events.p > 0)), *span, events.width, events.height)


def read_ground_truth(path: str | os.PathLike) -> GroundTruth | None:
    """The ground truth stored in a file, or None (always None for ``.txt``)."""
    path = Path(path)
    arrays = format_of(path).read_ground_truth_arrays(path)
    if arrays is None:
        return None
    try:
        return GroundTruth(**{field.name: arrays[field.name] for field in dataclasses.fields(GroundTruth)})
    except ValueError as err:
        raise ValueError(f"{path}: ground truth of the wrong shape: {err}") from None


def read_scene_toml(path: str | os.PathLike) -> str | None:
    """The scene's TOML text stored in a file, or None (always None for ``.txt``)."""
    path = Path(path)
    return format_of(path).read_scene_toml(path)


def read_metadata(path: str | os.PathLike) -> dict:
    """The metadata dict stored in a file; empty when there is none."""
    path = Path(path)
    encoded = format_of(path).read_metadata_json(path)
    if encoded is None:
        return {}
    try:
        metadata = json.loads(encoded)
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: metadata is not valid JSON: {err}") from None
    if not isinstance(metadata, dict):
        raise ValueError(f"{path}: metadata must be a JSON object, got {type(metadata).__name__}")
    return metadata
