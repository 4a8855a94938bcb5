"""Read-only formats of real sensors, decoded by the ``faery`` package.

Event Stream (``.es``), Prophesee EVT 2.0/3.0 (``.raw``), DAT (``.dat``)
and AEDAT4 (``.aedat4``). faery yields microsecond timestamps; they become
float64 seconds here (exactly: integers below 2**53 us are exact in float64).
EVT and DAT headers may lack the sensor size; then :data:`FALLBACK_SIZE` is
used unless the events fall outside it, in which case the size is grown to
the smallest that holds them. faery reads the EVT version from the header
(``% evt 2.0``) and takes EVT 3.0 when the header names none.

What faery does with damaged files (faery 0.7, found by truncating real
recordings at many offsets), and what this module adds:

* a zero-byte file: faery reads a ``.raw`` as a valid recording of no
  events and fails on the others with "failed to fill whole buffer"; here
  every zero-byte file is a ``ValueError`` that says it is empty;
* a file cut inside its header: ``.es`` fails with "failed to fill whole
  buffer", ``.raw`` reads as no events; here both are a ``ValueError``;
* a file cut inside an event record (an Event Stream record of 5 bytes, an
  EVT 2.0 word of 4 bytes, an EVT 3.0 word of 2): faery silently drops the
  incomplete record and returns the events before it; here the same events
  are returned with a :class:`~tsmsim.io.TruncatedFileWarning` that says how
  many were read. A cut exactly between two records cannot be told from a
  shorter recording;
* EVT 2.1: faery 0.7 aborts with a Rust panic (pyo3's ``PanicException``,
  which is not an ``Exception``); here it is refused as unsupported before
  faery sees it. Other panics (a malformed AEDAT4 file) become a
  ``ValueError`` too, after faery has printed the panic on stderr.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from tsmsim.io._errors import TruncatedFileWarning, require_content

EVENTS_ONLY = True
READ_ONLY = True

FALLBACK_SIZE = (640, 480)
"""(width, height) assumed for EVT/DAT files whose header gives no size."""

SUFFIXES = (".es", ".raw", ".dat", ".aedat4")

_HOLDS = {
    ".es": "an Event Stream header ('Event Stream', version, event type, sensor size)",
    ".raw": "an EVT header (text lines starting with '%')",
    ".dat": "a DAT header",
    ".aedat4": "an AEDAT4 header",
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


_CUT_FINDERS = {".es": _es_cut, ".raw": _evt_cut}


def read_event_arrays(path: Path):
    """Read ``(x, y, t, p, width, height)`` through faery: t in float64 s, p as +1/-1 int8.

    Raises ``ValueError`` naming the file if it is empty, cut inside its
    header or not decodable; warns with :class:`~tsmsim.io.TruncatedFileWarning`
    if it ends inside an event record.
    """
    suffix = path.suffix.lower()
    require_content(path, _HOLDS[suffix])
    find_cut = _CUT_FINDERS.get(suffix)
    cut = find_cut(path, path.stat().st_size) if find_cut is not None else None
    try:
        import faery
    except ImportError:  # pragma: no cover - faery is a dependency
        raise ValueError(f"{path}: reading {path.suffix} files needs the 'faery' package (pip install faery)") from None
    try:
        stream = faery.events_stream_from_file(path, dimensions_fallback=FALLBACK_SIZE)
        width, height = (int(v) for v in stream.dimensions())
        chunks = list(stream)
    except Exception as err:  # faery raises its own exception types from Rust
        raise ValueError(f"{path}: cannot decode as a {path.suffix} event file: {err}") from None
    except BaseException as err:
        if type(err).__name__ != "PanicException":  # a Rust panic (pyo3) is not an Exception
            raise
        raise ValueError(f"{path}: cannot decode as a {path.suffix} event file: faery failed ({err})") from None
    if chunks:
        data = np.concatenate(chunks)
    else:
        data = np.zeros(0, dtype=[("t", "<u8"), ("x", "<u2"), ("y", "<u2"), ("on", "?")])
    if cut is not None:
        warnings.warn(f"{path} ends early, {cut}: read the {data.size} events before it; "
                      f"the rest of the recording is missing (the file is probably truncated)",
                      TruncatedFileWarning, stacklevel=3)
    x, y = data["x"].astype(np.uint16), data["y"].astype(np.uint16)
    if data.size:
        width, height = max(width, int(x.max()) + 1), max(height, int(y.max()) + 1)
    t = data["t"].astype(np.float64) / 1e6
    p = np.where(data["on"], 1, -1).astype(np.int8)
    order = np.argsort(t, kind="stable")
    if not np.all(order == np.arange(order.size)):
        x, y, t, p = x[order], y[order], t[order], p[order]
    return x, y, t, p, width, height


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
