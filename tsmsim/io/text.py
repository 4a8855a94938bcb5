"""Plain-text event files: a header line, then one ``t x y p`` line per event.

::

    # tsmsim-events v1 width=346 height=260 columns: t[s] x y p; p: +1 ON, -1 OFF
    0.0012345678901234567 12 40 +1
    0.0012346 13 40 -1

``t`` is in seconds with 17 significant digits, enough to read back the
same float64 bit for bit; ``x`` and ``y`` are pixel column and row; ``p`` is
+1 or -1. Text files hold events only: no ground truth, scene or metadata.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path
from typing import TextIO

import numpy as np

from tsmsim.events import Events
from tsmsim.io._errors import require_content

__all__ = [
    "EVENTS_ONLY", "FORMAT_VERSION", "Sink",
    "open_ground_truth_frames", "read_event_arrays", "read_ground_truth_arrays", "read_metadata_json",
    "read_scene_toml",
]

FORMAT_VERSION = 1
EVENTS_ONLY = True
"""Text files hold events only."""

HEADER_TEMPLATE = "# tsmsim-events v{version} width={width} height={height} columns: t[s] x y p; p: +1 ON, -1 OFF\n"
_HEADER_PATTERN = re.compile(r"^#\s*tsmsim-events v(?P<version>\d+) width=(?P<width>\d+) height=(?P<height>\d+)\b")
LINE_FORMAT = "%.17g %d %d %+d"
"""One event per line; ``%.17g`` round-trips every float64 exactly."""

_ROW_DTYPE = np.dtype([("t", np.float64), ("x", np.int64), ("y", np.int64), ("p", np.int64)])


class Sink:
    """Streams events into a new text file; used by :class:`tsmsim.io.EventFileWriter`.

    Parameters
    ----------
    path : pathlib.Path
        File to create (the temporary name; the caller renames it).
    width, height : int
        Sensor size in pixels, written in the header line.
    scene_toml, metadata_json : None
        Must be None: text files hold events only (the caller checks).
    """

    def __init__(self, path: Path, width: int, height: int,
                 scene_toml: None = None, metadata_json: None = None) -> None:
        self._handle = open(path, "w", encoding="ascii", newline="\n")
        self._handle.write(HEADER_TEMPLATE.format(version=FORMAT_VERSION, width=width, height=height))

    def append(self, events: Events) -> None:
        """Write validated, time-ordered events as lines."""
        rows = np.rec.fromarrays([events.t, events.x, events.y, events.p], dtype=_ROW_DTYPE)
        np.savetxt(self._handle, rows, fmt=LINE_FORMAT)

    def finish(self) -> None:
        """Close the file."""
        self._handle.close()

    def abort(self) -> None:
        """Close the file (the caller deletes it)."""
        self._handle.close()


def _read_header(handle: TextIO, path: Path) -> re.Match:
    require_content(path, "its header line")
    try:
        header = handle.readline()
    except UnicodeDecodeError:
        header = "<not ASCII text>"
    match = _HEADER_PATTERN.match(header)
    if match is not None and not header.endswith("\n"):
        raise ValueError(f"{path} ends inside its header line ({len(header)} characters): the file is cut")
    if match is None:
        raise ValueError(
            f"{path} does not start with a tsmsim text header: expected a first line like "
            f"{HEADER_TEMPLATE.format(version=FORMAT_VERSION, width='W', height='H').strip()!r}, "
            f"got {header[:80]!r}"
        )
    if int(match["version"]) > FORMAT_VERSION:
        raise ValueError(
            f"{path} has format version {match['version']}; this tsmsim reads versions up to {FORMAT_VERSION}"
        )
    return match


def read_event_arrays(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int, int]:
    """Read ``(x, y, t, p, width, height)`` with ``np.loadtxt``; p as written (+1/-1).

    Raises ``ValueError`` naming the file when the header line is missing or
    a line does not hold the four columns ``t x y p``.
    """
    with open(path, encoding="ascii") as handle:
        match = _read_header(handle, path)
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="loadtxt: input contained no data", category=UserWarning)
            try:
                rows = np.loadtxt(handle, dtype=_ROW_DTYPE, comments="#", ndmin=1)
            except ValueError as err:
                raise ValueError(
                    f"{path}: expected lines of four columns 't x y p' (float seconds, integer pixels, "
                    f"+1/-1) after the header; {err} (rows counted after the header)"
                ) from None
    return rows["x"], rows["y"], rows["t"], rows["p"], int(match["width"]), int(match["height"])


def _events_only(path: Path) -> None:
    with open(path, encoding="ascii") as handle:
        _read_header(handle, path)


def read_ground_truth_arrays(path: Path) -> None:
    """None: text files hold no ground truth (the header is still checked)."""
    _events_only(path)


def open_ground_truth_frames(path: Path) -> None:
    """None: text files hold no ground truth (the header is still checked)."""
    _events_only(path)


def read_scene_toml(path: Path) -> None:
    """None: text files hold no scene (the header is still checked)."""
    _events_only(path)


def read_metadata_json(path: Path) -> None:
    """None: text files hold no metadata (the header is still checked)."""
    _events_only(path)
