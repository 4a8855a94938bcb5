"""Write a file under a temporary name and rename it into place when complete.

A reader never sees a half-written file: the data go to a hidden sibling of
the final path (same directory, so the rename stays on one file system and is
atomic), which is flushed to disk and renamed over the final path only once
the writer has finished. On error the temporary file is removed and the final
path keeps whatever it held before.
"""

from __future__ import annotations

import os
import secrets
from pathlib import Path

__all__ = ["AtomicTarget"]

TEMP_SUFFIX = ".partial"
"""Ending of the temporary name, so that globs on the final suffix skip it."""


class AtomicTarget:
    """The final path of an output file and the temporary name it is written under.

    Parameters
    ----------
    final : path-like
        Where the complete file must end up. Its directory must exist.

    Attributes
    ----------
    final : pathlib.Path
        The destination.
    temp : pathlib.Path
        ``<dir>/.<name>.<random>.partial``: write here, then :meth:`commit`.
    """

    def __init__(self, final: str | os.PathLike) -> None:
        self.final = Path(final)
        if not self.final.parent.is_dir():
            raise FileNotFoundError(f"cannot write {self.final}: directory {self.final.parent} does not exist")
        self.temp = self.final.with_name(f".{self.final.name}.{secrets.token_hex(4)}{TEMP_SUFFIX}")

    def commit(self) -> Path:
        """Flush the temporary file to disk and rename it to the final path.

        Any file already at the final path is replaced in one step. The
        temporary file must be closed by its writer first.
        """
        with open(self.temp, "rb") as handle:
            os.fsync(handle.fileno())
        os.replace(self.temp, self.final)
        return self.final

    def discard(self) -> None:
        """Remove the temporary file if it exists; the final path is untouched."""
        self.temp.unlink(missing_ok=True)
