"""Write a file under a temporary name and rename it into place when complete.

A reader never sees a half-written file: the data go to a hidden sibling of
the final path (same directory, so the rename stays on one file system and is
atomic), which is flushed to disk and renamed over the final path only once
the writer has finished. On error the temporary file is removed and the final
path keeps whatever it held before.

A process that is killed cannot clean up after itself, so the temporary name
says who wrote it, ``.<name>.<host>-<pid>.<random>.partial``:

* every temporary file of a live writer is kept in a registry, and
  :func:`cleanup_on_signals` makes SIGTERM and SIGINT delete them all before
  the process exits;
* when a new :class:`AtomicTarget` is made for a final path, the temporary
  files of that same path left by processes of this host that no longer run
  (killed with SIGKILL, or by a power cut) are deleted. Those of live
  processes are never touched, so two concurrent writers of one path do not
  break each other (the last to commit wins).
"""

from __future__ import annotations

import hashlib
import os
import re
import secrets
import signal
import socket
import sys
from pathlib import Path
from types import FrameType

from tsmsim.io._errors import OutputError, output_error

__all__ = ["TEMP_SUFFIX", "AtomicTarget", "cleanup_on_signals", "remove_live_partials", "write_atomically"]

TEMP_SUFFIX = ".partial"
"""Ending of the temporary name, so that globs on the final suffix skip it."""

_HOST = hashlib.sha1(socket.gethostname().encode("utf-8", "surrogateescape")).hexdigest()[:8]
"""Tag of this machine in temporary names: a PID means something only on the host that issued it."""

_LIVE: dict[Path, int] = {}
"""Temporary files not yet committed or discarded -> the PID that made them (a forked child inherits the
registry, and must not delete its parent's files)."""

_CLEANUP_SIGNALS = (signal.SIGTERM, signal.SIGINT)


def _temp_pattern(final: Path) -> re.Pattern:
    return re.compile(rf"\.{re.escape(final.name)}\.{_HOST}-(?P<pid>\d+)\.[0-9a-f]{{8}}{re.escape(TEMP_SUFFIX)}")


def _is_running(pid: int) -> bool:
    """Whether a process with this PID exists on this host (one we may not signal counts)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _remove_stale_partials(final: Path) -> None:
    """Delete the temporary files of ``final`` whose writer (on this host) no longer runs."""
    if os.name != "posix":  # os.kill(pid, 0) only probes on POSIX
        return
    pattern = _temp_pattern(final)
    try:
        entries = list(os.scandir(final.parent))
    except OSError:
        return
    for entry in entries:
        match = pattern.fullmatch(entry.name)
        if match is None:
            continue
        pid = int(match["pid"])
        if pid > 0 and pid != os.getpid() and not _is_running(pid):
            try:
                os.unlink(entry.path)
            except OSError:  # gone already, or not ours to delete: leave it
                pass


class AtomicTarget:
    """The final path of an output file and the temporary name it is written under.

    Making one deletes the leftovers of earlier writers of ``final`` that
    were killed (see the module's notes) and registers :attr:`temp`, so that
    :func:`cleanup_on_signals` can delete it.

    Parameters
    ----------
    final : path-like
        Where the complete file must end up. Its folder must exist.

    Attributes
    ----------
    final : pathlib.Path
        The destination.
    temp : pathlib.Path
        ``<dir>/.<name>.<host>-<pid>.<random>.partial``: write here, then
        :meth:`commit`.

    Raises
    ------
    OutputError
        If ``final`` is a folder or its folder does not exist.
    """

    def __init__(self, final: str | os.PathLike) -> None:
        self.final = Path(final)
        if self.final.is_dir():
            raise OutputError(f"cannot write {self.final}: it is a folder; expected a file path")
        if not self.final.parent.is_dir():
            raise OutputError(f"cannot write {self.final}: folder {self.final.parent} does not exist")
        _remove_stale_partials(self.final)
        self.temp = self.final.with_name(
            f".{self.final.name}.{_HOST}-{os.getpid()}.{secrets.token_hex(4)}{TEMP_SUFFIX}"
        )
        _LIVE[self.temp] = os.getpid()

    def commit(self) -> Path:
        """Flush the temporary file to disk and rename it to the final path.

        Any file already at the final path is replaced in one step. The
        temporary file must be closed by its writer first.

        Raises
        ------
        OutputError
            If the operating system refuses (a full disk, a read-only file
            system, ``final`` turned into a folder); the temporary file is
            deleted and ``final`` keeps what it held.
        """
        try:
            with open(self.temp, "rb") as handle:
                os.fsync(handle.fileno())
            os.replace(self.temp, self.final)
        except OSError as err:
            self.discard()
            raise output_error(self.final, err) from None
        _LIVE.pop(self.temp, None)
        return self.final

    def discard(self) -> None:
        """Remove the temporary file if it exists; the final path is untouched."""
        try:
            self.temp.unlink(missing_ok=True)
        finally:
            _LIVE.pop(self.temp, None)


def remove_live_partials() -> None:
    """Delete every temporary file this process made and has not yet committed or discarded."""
    me = os.getpid()
    for temp, owner in list(_LIVE.items()):
        if owner != me:  # made by the process this one was forked from
            continue
        try:
            temp.unlink(missing_ok=True)
        except OSError:
            pass
        _LIVE.pop(temp, None)


def _exit_on_signal(signum: int, frame: FrameType | None) -> None:
    remove_live_partials()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError, AttributeError):  # closed, a broken pipe, or no stream at all
            pass
    os._exit(128 + signum)


def cleanup_on_signals() -> None:
    """Make SIGTERM and SIGINT delete every temporary file, then exit with status 128 + signal number.

    Call it once at the start of a program that writes files (the ``tsmsim``
    command line does), from the main thread. On SIGTERM (``kill``,
    ``timeout``) or SIGINT (Ctrl-C) the temporary files of all writers still
    open are deleted, standard output and error are flushed, and the process
    ends at once with ``os._exit(128 + signum)`` (143 for SIGTERM, 130 for
    SIGINT); the final paths keep what they held before. A forked child
    inherits the handlers and deletes only the temporary files it made.

    The process ends without unwinding: no ``finally`` block, ``__exit__``
    or ``atexit`` function runs. Raising ``SystemExit`` from the handler
    instead is not reliable: the handler runs wherever the main thread
    happens to be, and an exception raised inside a weakref callback or a
    ``__del__`` method is printed and dropped, after which the program went
    on (measured: a simulation kept running with its temporary file gone);
    and an exit that unwinds waits for worker threads.

    Raises
    ------
    ValueError
        If called from a thread other than the main thread (Python's rule
        for signal handlers).
    """
    for signum in _CLEANUP_SIGNALS:
        signal.signal(signum, _exit_on_signal)


def write_atomically(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` through an :class:`AtomicTarget`: the file appears complete or not at all.

    Returns
    -------
    pathlib.Path
        The path written.

    Raises
    ------
    OutputError
        The folder does not exist or the operating system refuses the file (nothing is left behind).
    """
    target = AtomicTarget(path)
    try:
        target.temp.write_bytes(data)
    except OSError as err:
        target.discard()
        raise OutputError(f"cannot write {os.fspath(path)}: {err.strerror or err}") from None
    except BaseException:
        target.discard()
        raise
    return target.commit()
