"""The errors and warnings of the file formats, and the checks every reader shares."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["OutputError", "TruncatedFileWarning", "require_content", "output_error"]


class OutputError(ValueError):
    """An output file cannot be written where it was asked for.

    Raised before any work by :func:`tsmsim.io.check_output`, and by the
    writers when the operating system refuses a file (no permission, a
    read-only file system, a full disk). The message is one line that names
    the path; no temporary file is left behind.
    """


class TruncatedFileWarning(UserWarning):
    """A recording ends early: the events before the cut were read, the rest is lost.

    Emitted by :func:`tsmsim.io.read_events` when a real sensor's file ends
    in the middle of a record (a copy or a recording that was interrupted).
    """


def require_content(path: Path, holds: str) -> None:
    """Raise ``ValueError`` naming ``path`` if it is a zero-byte file.

    Parameters
    ----------
    path : pathlib.Path
        The input file. A missing file is left to the reader, which raises
        ``FileNotFoundError``.
    holds : str
        What even an empty file of this format contains, for the message
        ("a superblock", "a header line", ...).
    """
    try:
        size = path.stat().st_size
    except OSError:
        return
    if size == 0 and path.is_file():
        raise ValueError(f"{path} is empty (0 bytes); a {path.suffix} file holds at least {holds}")


def output_error(path: str | os.PathLike, err: OSError) -> OutputError:
    """One line naming ``path`` and what the operating system said, for an ``OSError`` while writing it."""
    if err.errno:  # h5py's messages name the temporary file and libhdf5's internals: say what the OS said
        reason = os.strerror(err.errno)
    else:
        reason = " ".join((err.strerror or str(err) or type(err).__name__).split())
    return OutputError(f"cannot write {os.fspath(path)}: {reason}")
