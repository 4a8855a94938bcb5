"""Which module reads and writes which event-file suffix."""

from __future__ import annotations

import os
from pathlib import Path
from types import ModuleType

from tsmsim.io import hdf5, npz, recordings, text

__all__ = ["FORMATS", "WRITABLE_SUFFIXES", "format_of"]

FORMATS: dict[str, ModuleType] = {
    ".h5": hdf5, ".hdf5": hdf5, ".npz": npz, ".txt": text,
    **{suffix: recordings for suffix in recordings.SUFFIXES},
}
"""File suffix -> format module (the real-sensor formats of :mod:`tsmsim.io.recordings` are read-only)."""

WRITABLE_SUFFIXES = tuple(suffix for suffix, module in FORMATS.items() if not getattr(module, "READ_ONLY", False))
"""The event-file suffixes tsmsim writes: ``.h5``, ``.hdf5``, ``.npz``, ``.txt``."""


def format_of(path: str | os.PathLike) -> ModuleType:
    """The format module of ``path``'s suffix (case-insensitive); ``ValueError`` naming it if unknown."""
    suffix = Path(path).suffix.lower()
    try:
        return FORMATS[suffix]
    except KeyError:
        raise ValueError(
            f"unknown event file suffix {suffix!r} in {os.fspath(path)!r}; known suffixes: {', '.join(FORMATS)}"
        ) from None
