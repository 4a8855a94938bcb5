"""Check an output path before any work is done, so a long run never ends in a refused write."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable
from pathlib import Path

from tsmsim.io._errors import OutputError
from tsmsim.io._formats import FORMATS, WRITABLE_SUFFIXES

__all__ = ["check_output"]


def _same_file(output: Path, source: Path) -> bool:
    try:
        return os.path.samefile(output, source)  # hard links, symbolic links, case-insensitive names
    except OSError:  # one of them does not exist (yet)
        return output.resolve() == source.resolve()


def _check_suffix(path: Path, suffixes: str | Iterable[str] | None) -> None:
    suffix = path.suffix.lower()
    if suffixes is None:
        if suffix in WRITABLE_SUFFIXES:
            return
        if suffix in FORMATS:
            raise OutputError(f"cannot write {path}: {suffix} files can be read but not written; "
                              f"write one of {', '.join(WRITABLE_SUFFIXES)}")
        allowed: tuple[str, ...] = WRITABLE_SUFFIXES
    else:
        allowed = (suffixes.lower(),) if isinstance(suffixes, str) else tuple(s.lower() for s in suffixes)
        if suffix in allowed:
            return
    raise OutputError(f"cannot write {path}: unknown suffix {suffix!r}; expected one of {', '.join(allowed)}")


def _check_writable_folder(path: Path) -> None:
    folder = path.parent
    if not folder.is_dir():
        raise OutputError(f"cannot write {path}: folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write {path}: folder {folder} is not writable")
    # root passes os.access on read-only folders and file systems: only trying tells.
    try:
        handle, probe = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".probe", dir=folder)
        os.close(handle)
        os.unlink(probe)
    except OSError as err:
        raise OutputError(f"cannot write {path}: folder {folder} is not writable "
                          f"({err.strerror or type(err).__name__})") from None


def check_output(path: str | os.PathLike, *, inputs: Iterable[str | os.PathLike] = (), force: bool = False,
                 suffixes: str | Iterable[str] | None = None) -> Path:
    """Check that ``path`` may be written, before any work is done.

    The checks, in order: ``path`` is not one of ``inputs`` (the same file
    by any name: hard or symbolic link, relative or absolute path; refused
    even with ``force``); it is not a folder; its suffix is one tsmsim
    writes; it does not exist yet, unless ``force``; its folder exists and a
    file can be created there (tried with a probe file that is removed at
    once, since ``os.access`` says yes to root on a read-only folder).

    Parameters
    ----------
    path : path-like
        The output file.
    inputs : iterable of path-like, optional
        The files the run reads; writing over one of them is refused.
    force : bool, optional
        Allow replacing an existing file (default False).
    suffixes : str or iterable of str, optional
        The suffixes allowed, with their dot, compared case-insensitively
        (``(".npz",)`` for flow files, ``(".png",)`` for pictures). Default:
        the event formats tsmsim writes (``.h5``, ``.hdf5``, ``.npz``,
        ``.txt``); a read-only format such as ``.es`` is named as such.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    OutputError
        One line naming ``path`` and what is wrong; for an existing file it
        reads "... exists; pass --force to overwrite".

    Examples
    --------
    >>> check_output("flow.npz", inputs=["run.h5"], suffixes=(".npz",))  # doctest: +SKIP
    PosixPath('flow.npz')
    """
    path = Path(path)
    for source in inputs:
        if _same_file(path, Path(source)):
            raise OutputError(f"refusing to write {path}: it is the input {os.fspath(source)}; "
                              f"choose another output path")
    if path.is_dir():
        raise OutputError(f"cannot write {path}: it is a folder; expected a file path")
    _check_suffix(path, suffixes)
    if not force and (path.exists() or path.is_symlink()):
        raise OutputError(f"{path} exists; pass --force to overwrite")
    _check_writable_folder(path)
    return path
