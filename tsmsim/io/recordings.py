"""The formats of real sensors, decoded by the ``faery`` package.

Event Stream (``.es``), Prophesee EVT 2.0/3.0 (``.raw``), DAT (``.dat``),
AEDAT4 (``.aedat4``) and faery's CSV (``.csv``, a ``t,x@W,y@H,on`` header
line then ``t_us,x,y,0|1`` lines). They are written through faery too
(:mod:`tsmsim.io.faery_writers`). faery yields microsecond timestamps; they
become float64 seconds here (exactly: integers below 2**53 us are exact in
float64). A file whose header gives no sensor size (EVT and DAT may omit
it) is read as :data:`FALLBACK_SIZE`, grown to the smallest size that holds
its events; faery reads the EVT version from the header (``% evt 2.0``) and
takes EVT 3.0 when the header names none.

Decoded events are checked, since a damaged file without checksums can
decode to plausible events: coordinates must lie inside the size the header
declares, and times must not go backwards in the formats that cannot store
them so (Event Stream, AEDAT4, DAT); EVT and CSV events are sorted by time
(stable), as real EVT recordings are not always in order. A violation is a
``ValueError`` naming the file, the event and the bound.

What faery does with damaged files (faery 0.7, found by truncating real
recordings at many offsets), and what this module adds:

* a zero-byte file: faery reads a ``.raw`` as a valid recording of no
  events and fails on the others with "failed to fill whole buffer"; here
  every zero-byte file is a ``ValueError`` that says it is empty;
* a file cut inside its header: ``.es`` fails with "failed to fill whole
  buffer", ``.raw`` and ``.csv`` read as no events; here all are a
  ``ValueError``;
* a file cut inside an event record (an Event Stream record of 5 bytes, an
  EVT 2.0 word of 4 bytes, an EVT 3.0 word of 2, a DAT record of 8, a CSV
  line, an AEDAT4 packet): faery drops the incomplete record, or fails on
  it; here the events before it are returned with a
  :class:`~tsmsim.io.TruncatedFileWarning` that says how many were read. A
  cut exactly between two records cannot be told from a shorter recording;
* EVT 2.1: faery 0.7 aborts with a Rust panic (pyo3's ``PanicException``,
  which is not an ``Exception``); here it is refused as unsupported before
  faery sees it. Other panics (a malformed AEDAT4 file) become a
  ``ValueError`` too, after faery has printed the panic on stderr.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np

from tsmsim.io._errors import TruncatedFileWarning, require_content

EVENTS_ONLY = True

FALLBACK_SIZE = (640, 480)
"""(width, height) assumed for EVT/DAT files whose header gives no size."""

MAX_CSV_SIDE = 65536
"""The sensor side assumed while decoding a CSV file whose header gives no size."""

SUFFIXES = (".es", ".raw", ".dat", ".aedat4", ".csv")

_HOLDS = {
    ".es": "an Event Stream header ('Event Stream', version, event type, sensor size)",
    ".raw": "an EVT header (text lines starting with '%')",
    ".dat": "a DAT header",
    ".aedat4": "an AEDAT4 header",
    ".csv": "a header line ('t,x@W,y@H,on')",
}
"""What even a recording of no events contains, per suffix (for the message on a zero-byte file)."""

# Event Stream 2.x: 12-byte magic, 3 version bytes, 1 type byte, then (except
# for generic events) width and height as little-endian uint16.
_ES_MAGIC = b"Event Stream"
_ES_TYPES = {1: "dvs", 2: "atis"}
"""Event Stream types faery decodes to polarity events."""
_ES_HEADER_BYTES = len(_ES_MAGIC) + 3 + 1 + 4

_EVT_WORD_BYTES = {"2": 4, "3": 2}
"""Bytes per word after the header, by EVT version as faery names it."""
_EVT_DEFAULT_VERSION = "3"
"""The version faery assumes when the header names none."""
_EVT_VERSION_WORDS = {"2": "2", "2.0": "2", "2.1": "2.1", "3": "3", "3.0": "3",
                      "evt2": "2", "evt2.0": "2", "evt2.1": "2.1", "evt3": "3", "evt3.0": "3"}


def _es_cut(path: Path, size: int) -> str | None:
    """Where an Event Stream file is cut, or None; raise if it ends inside its header."""
    with open(path, "rb") as handle:
        header = handle.read(_ES_HEADER_BYTES)
    if not (header.startswith(_ES_MAGIC) or _ES_MAGIC.startswith(header)):
        return None  # not an Event Stream file: faery names what is wrong
    type_at = len(_ES_MAGIC) + 3
    if len(header) <= type_at or (header[type_at] in _ES_TYPES and len(header) < _ES_HEADER_BYTES):
        raise ValueError(f"{path} ends inside its Event Stream header ({size} bytes)")
    event_type = _ES_TYPES.get(header[type_at])
    if event_type is None:
        return None  # a type faery refuses, and names
    from tsmsim.io._kernels import ES_RECORD_BYTES, es_overrun

    missing = es_overrun(np.asarray(np.memmap(path, np.uint8, mode="r")), _ES_HEADER_BYTES, event_type == "atis")
    if missing == 0:
        return None
    return f"inside an event record ({ES_RECORD_BYTES - missing} of its {ES_RECORD_BYTES} bytes)"


def _evt_header(path: Path) -> tuple[int, str | None, bool]:
    """``(header bytes, version, header cut)`` of an EVT file, read as faery reads them.

    The header is the leading lines that start with ``%`` and are UTF-8;
    the version comes from its ``evt``, ``Version`` or ``format`` line.
    ``header cut`` is True when the file ends inside a header line.
    """
    length, version, cut = 0, None, False
    with open(path, "rb") as handle:
        while handle.peek(1)[:1] == b"%":  # look before reading: the payload may hold no newline for long
            line = handle.readline()
            try:
                words = [w for w in line[1:].decode("utf-8").replace(";", " ").split() if w]
            except UnicodeDecodeError:
                break
            length += len(line)
            cut = not line.endswith(b"\n")
            if len(words) > 1 and words[0] in ("evt", "Version", "format"):
                version = _EVT_VERSION_WORDS.get(words[1].lower(), words[1])
    return length, version, cut


def _evt_cut(path: Path, size: int) -> str | None:
    """Where an EVT file is cut, or None; raise if the header is cut or the version unsupported."""
    header_bytes, version, header_cut = _evt_header(path)
    if header_cut:
        raise ValueError(f"{path} ends inside its EVT header ({size} bytes, in the middle of a '%' line)")
    if version == "2.1":
        raise ValueError(f"{path}: EVT 2.1 recordings are not supported (faery cannot decode them); "
                         f"expected EVT 2.0 or 3.0")
    version = version or _EVT_DEFAULT_VERSION
    word = _EVT_WORD_BYTES.get(version)
    if word is None:
        return None  # an unknown version: faery names it
    extra = (size - header_bytes) % word
    if extra == 0:
        return None
    return f"inside a word ({extra} of the {word} bytes of an EVT {version}.0 word)"


def _dat_cut(path: Path, size: int) -> str | None:
    """Where a DAT file is cut, or None; raise if it ends inside its header."""
    header_bytes, _, header_cut = _evt_header(path)
    if header_cut or header_bytes < size < header_bytes + _DAT_TYPE_BYTES:  # faery writes no type without events
        raise ValueError(f"{path} ends inside its DAT header ({size} bytes)")
    extra = (size - header_bytes - _DAT_TYPE_BYTES) % _DAT_RECORD_BYTES
    if extra == 0 or size == header_bytes:
        return None
    return f"inside an event record ({extra} of its {_DAT_RECORD_BYTES} bytes)"


def _csv_cut(path: Path, size: int) -> str | None:
    """Where a CSV file is cut, or None; raise if it ends inside its header line."""
    with open(path, "rb") as handle:
        header = handle.readline()
        if not header.endswith(b"\n"):
            raise ValueError(f"{path} ends inside its CSV header line ({size} bytes): expected a first line "
                             f"like 't,x@W,y@H,on', got {header[:80]!r}")
        handle.seek(-1, 2)
        if handle.read(1) == b"\n":
            return None
    return "inside its last line"


_CUT_FINDERS = {".es": _es_cut, ".raw": _evt_cut, ".dat": _dat_cut, ".csv": _csv_cut}

_DAT_TYPE_BYTES, _DAT_RECORD_BYTES = 2, 8
"""A DAT header ends with an event-type byte and an event-size byte; a CD event is 8 bytes."""

_ORDERED = (".es", ".aedat4", ".dat")
"""Formats that cannot store a time before the previous one (faery's encoders refuse it)."""

_SIZE_PATTERNS = {
    ".raw": (re.compile(r"^% geometry (\d+)x(\d+)", re.M), re.compile(r"width=(\d+);height=(\d+)")),
    ".dat": (re.compile(r"^% Width (\d+)\s*\n% Height (\d+)", re.M),),
    ".csv": (re.compile(r"^t,x@(\d+),y@(\d+),", re.M),),
}
"""Where the header of a format without a mandatory size states one."""


def _declared_size(path: Path, suffix: str) -> tuple[int, int] | None:
    """``(width, height)`` the header of an EVT, DAT or CSV file declares, or None when it declares none."""
    patterns = _SIZE_PATTERNS[suffix]
    with open(path, "rb") as handle:
        if suffix == ".csv":
            text = handle.readline().decode("utf-8", "replace")
        else:
            text = handle.read(_evt_header(path)[0]).decode("utf-8", "replace")
    for pattern in patterns:
        match = pattern.search(text)
        if match:
            return int(match[1]), int(match[2])
    return None


def _open_stream(path: Path, fallback: tuple[int, int]):
    """faery's decoder of ``path`` and its ``(width, height)``; ``ValueError`` naming the file if faery refuses it."""
    import faery

    try:
        stream = faery.events_stream_from_file(path, dimensions_fallback=fallback)
        return stream, tuple(int(v) for v in stream.dimensions())
    except Exception as err:  # faery raises its own exception types from Rust
        failure = str(err)
    except BaseException as err:
        if type(err).__name__ != "PanicException":  # a Rust panic (pyo3) is not an Exception
            raise
        failure = f"faery failed ({err})"
    raise ValueError(f"{path}: cannot decode as a {path.suffix} event file: {failure}")


def _chunks(path: Path, stream, cut: str | None, cuts: list[str]):
    """faery's event chunks of ``path``; after an error, stop if the file is cut (``cuts`` gets where), else raise."""
    yielded = False
    try:
        for chunk in stream:
            yielded = True
            yield chunk
        if cut is not None:
            cuts.append(cut)
        return
    except Exception as err:
        failure = str(err)
    except BaseException as err:
        if type(err).__name__ != "PanicException":
            raise
        failure = f"faery failed ({err})"
    if yielded and (cut is not None or "failed to fill whole buffer" in failure):
        cuts.append(cut or f"inside a record ({failure})")
        return
    raise ValueError(f"{path}: cannot decode as a {path.suffix} event file: {failure}")


def _warn_cut(path: Path, cut: str, n_read: int) -> None:
    warnings.warn(f"{path} ends early, {cut}: read the {n_read} events before it; "
                  f"the rest of the recording is missing (the file is probably truncated)",
                  TruncatedFileWarning, stacklevel=4)


def _check_inside(path: Path, x: np.ndarray, y: np.ndarray, width: int, height: int, first: int, what: str) -> None:
    outside = np.flatnonzero((x >= width) | (y >= height))
    if outside.size:
        k = int(outside[0])
        raise ValueError(f"{path}: event {first + k} at (x={x[k]}, y={y[k]}) lies outside the {width}x{height} "
                         f"sensor {what}; the file is damaged")


def _check_order(path: Path, t_us: np.ndarray, first: int, why: str) -> None:
    backwards = np.flatnonzero(t_us[1:] < t_us[:-1])
    if backwards.size:
        k = int(backwards[0])
        raise ValueError(f"{path}: event {first + k + 1} at t={int(t_us[k + 1])} us comes before event "
                         f"{first + k} at t={int(t_us[k])} us; {why}")


def _prepare(path: Path):
    """Check what faery does not; ``(suffix, cut, declared size, size to decode with)``."""
    suffix = path.suffix.lower()
    require_content(path, _HOLDS[suffix])
    find_cut = _CUT_FINDERS.get(suffix)
    cut = find_cut(path, path.stat().st_size) if find_cut is not None else None
    declared = _declared_size(path, suffix) if suffix in _SIZE_PATTERNS else None
    fallback = declared or ((MAX_CSV_SIDE, MAX_CSV_SIDE) if suffix == ".csv" else FALLBACK_SIZE)
    return suffix, cut, declared, fallback


def _header_only_dat(path: Path, suffix: str) -> bool:
    """faery writes a DAT of no events as its header alone, and cannot read it back."""
    return suffix == ".dat" and _evt_header(path)[0] == path.stat().st_size


def _arrays(data: np.ndarray):
    x, y = data["x"].astype(np.uint16), data["y"].astype(np.uint16)
    return x, y, data["t"].astype(np.float64) / 1e6, np.where(data["on"], 1, -1).astype(np.int8)


def read_event_arrays(path: Path):
    """Read ``(x, y, t, p, width, height)`` through faery: t in float64 s, p as +1/-1 int8.

    Raises ``ValueError`` naming the file if it is empty, cut inside its
    header, not decodable, or decodes to events outside the sensor its
    header declares or to times that go backwards where the format cannot
    hold them; warns with :class:`~tsmsim.io.TruncatedFileWarning` if it
    ends inside an event record.
    """
    suffix, cut, declared, fallback = _prepare(path)
    cuts: list[str] = []
    if _header_only_dat(path, suffix):
        chunks = []
    else:
        stream, dimensions = _open_stream(path, fallback)
        declared = declared if suffix in _SIZE_PATTERNS else dimensions
        chunks = list(_chunks(path, stream, cut, cuts))
    data = np.concatenate(chunks) if chunks else np.zeros(0, dtype=[("t", "<u8"), ("x", "<u2"), ("y", "<u2"),
                                                                   ("on", "?")])
    if cuts:
        _warn_cut(path, cuts[0], data.size)
    x, y, t, p = _arrays(data)
    width, height = declared or fallback
    if data.size and declared is None:  # the smallest size that holds the events, from the fallback up
        floor = (1, 1) if suffix == ".csv" else FALLBACK_SIZE
        width, height = max(floor[0], int(x.max()) + 1), max(floor[1], int(y.max()) + 1)
    _check_inside(path, x, y, width, height, 0, "its header declares")
    if suffix in _ORDERED:
        _check_order(path, data["t"], 0, f"a {suffix} file stores times in order, so it is damaged")
    order = np.argsort(t, kind="stable")
    if not np.all(order == np.arange(order.size)):
        x, y, t, p = x[order], y[order], t[order], p[order]
    return x, y, t, p, width, height


def iter_event_arrays(path: Path):
    """``(width, height, chunks)``: the events of ``path`` as faery decodes them, chunk by chunk.

    ``chunks`` yields ``(x, y, t, p)`` arrays (as :func:`read_event_arrays`)
    with bounded memory. Checked as :func:`read_event_arrays` checks, except
    that a file whose header gives no size is taken to be
    :data:`FALLBACK_SIZE` (an event outside it is a ``ValueError``) and that
    times must not go backwards in any format (streaming cannot sort them).
    """
    suffix, cut, declared, fallback = _prepare(path)
    if _header_only_dat(path, suffix):
        return (*(declared or fallback), iter(()))
    stream, dimensions = _open_stream(path, fallback)
    width, height = declared or (fallback if suffix in _SIZE_PATTERNS else dimensions)
    what = "its header declares" if declared or suffix not in _SIZE_PATTERNS else \
        "assumed for a file whose header gives none (read it whole with read_events to grow it)"

    def chunks():
        cuts: list[str] = []
        first, last = 0, 0
        for data in _chunks(path, stream, cut, cuts):
            x, y, t, p = _arrays(data)
            _check_inside(path, x, y, width, height, first, what)
            t_us = np.concatenate(([last], data["t"])) if first else data["t"]
            _check_order(path, t_us, first - 1 if first else 0,
                         "streamed events must come in time order (read it whole with read_events to sort it)")
            first, last = first + data.size, int(data["t"][-1]) if data.size else last
            yield x, y, t, p
        if cuts:
            _warn_cut(path, cuts[0], first)

    return width, height, chunks()


def read_ground_truth_arrays(path: Path):
    """None: recordings hold no ground truth."""
    return None


def open_ground_truth_frames(path: Path):
    """None: recordings hold no ground truth."""
    return None


def read_scene_toml(path: Path):
    """None: recordings hold no scene."""
    return None


def read_metadata_json(path: Path):
    """None: recordings hold no metadata."""
    return None
