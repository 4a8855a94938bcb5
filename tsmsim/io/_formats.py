"""Which module reads and writes which event-file format, by name and by suffix."""

from __future__ import annotations

import dataclasses
import functools
import os
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

from tsmsim.io import hdf5, npz, recordings, text
from tsmsim.io.faery_writers import FAERY_KINDS, FaerySink

__all__ = ["EVENT_FORMATS", "EventFormat", "FORMATS", "WRITABLE_SUFFIXES", "event_format", "format_of"]


@dataclasses.dataclass(frozen=True)
class EventFormat:
    """One event-file format: its name, suffix, reader module, sink and what it holds.

    Attributes
    ----------
    name : str
        What ``--format`` takes (``"h5"``, ``"evt3"``, ...).
    title : str
        The format's own name, for messages and docs.
    suffix : str
        The suffix of its files (several formats may share one: ``.raw``).
    module : module
        Reads it (``read_event_arrays``, ...).
    sink : callable
        ``sink(temp_path, width, height, scene_toml, metadata_json)``, the
        streaming writer :class:`tsmsim.io.EventFileWriter` drives.
    time_resolution : str
        How finely it stores times.
    loses : str
        What a file of it cannot hold, in one line ("" if nothing).
    """

    name: str
    title: str
    suffix: str
    module: ModuleType
    sink: Callable
    time_resolution: str
    loses: str

    @property
    def events_only(self) -> bool:
        """True when the format holds no ground truth, scene or metadata."""
        return bool(self.module.EVENTS_ONLY)


def _faery(name: str, suffix: str, loses: str) -> EventFormat:
    return EventFormat(name, FAERY_KINDS[name].title, suffix, recordings, functools.partial(FaerySink, kind=name),
                       "1 us", f"times rounded to the nearest us; {loses}; no ground truth, scene or metadata")


EVENT_FORMATS: dict[str, EventFormat] = {f.name: f for f in (
    EventFormat("h5", "HDF5 (DSEC layout)", ".h5", hdf5, hdf5.Sink, "float64 s (exact)", ""),
    EventFormat("npz", "numpy .npz", ".npz", npz, npz.Sink, "float64 s (exact)", ""),
    EventFormat("txt", "tsmsim text", ".txt", text, text.Sink, "float64 s (exact, 17 digits)",
                "no ground truth, scene or metadata"),
    _faery("aedat4", ".aedat4", "sensor sides <= 32767 px"),
    _faery("evt3", ".raw", "sensor sides <= 2048 px; a gap over a 16.78 s counter wrap is refused; times "
                           "stored after a '% t0' header line"),
    _faery("evt2", ".raw", "sensor sides <= 2048 px; times stored after a '% t0' header line"),
    _faery("dat", ".dat", "sensor sides <= 16384 px; at most 2**32 us (71.6 min) after the first event; times "
                          "stored after a '% T0' header line"),
    _faery("es", ".es", "sensor sides <= 65535 px"),
    _faery("csv", ".csv", "faery's text layout: a t,x@W,y@H,on header, t in us, on as 0/1"),
)}
"""Every event format tsmsim writes, by name; the first of a suffix is the one that suffix picks."""

FORMATS: dict[str, ModuleType] = {".h5": hdf5, ".hdf5": hdf5, ".npz": npz, ".txt": text,
                                  **{suffix: recordings for suffix in recordings.SUFFIXES}}
"""File suffix -> the module that reads it."""

_BY_SUFFIX: dict[str, EventFormat] = {".hdf5": EVENT_FORMATS["h5"]}
for _format in EVENT_FORMATS.values():
    _BY_SUFFIX.setdefault(_format.suffix, _format)

WRITABLE_SUFFIXES = tuple(suffix for suffix in FORMATS if suffix in _BY_SUFFIX)
"""The event-file suffixes tsmsim writes (all it reads)."""


def format_of(path: str | os.PathLike) -> ModuleType:
    """The reader module of ``path``'s suffix (case-insensitive); ``ValueError`` naming it if unknown."""
    suffix = Path(path).suffix.lower()
    try:
        return FORMATS[suffix]
    except KeyError:
        raise ValueError(
            f"unknown event file suffix {suffix!r} in {os.fspath(path)!r}; known suffixes: {', '.join(FORMATS)}"
        ) from None


def event_format(path: str | os.PathLike, name: str | None = None) -> EventFormat:
    """The format to write ``path`` in: ``name`` if given (any suffix), else the one its suffix picks.

    ``.raw`` picks EVT 3.0 (``name="evt2"`` for EVT 2.0), ``.dat`` DAT 2.
    Raises ``ValueError`` naming the unknown suffix or name.
    """
    if name is not None:
        try:
            return EVENT_FORMATS[name.lower()]
        except KeyError:
            raise ValueError(f"unknown event format {name!r}; expected one of {', '.join(EVENT_FORMATS)}") from None
    format_of(path)
    return _BY_SUFFIX[Path(path).suffix.lower()]
