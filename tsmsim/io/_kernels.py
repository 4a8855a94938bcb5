"""Numba kernels of the readers, imported only when needed (numba takes a while to import).

The Python functions that call them validate the input; the kernels assume it valid.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["ES_RECORD_BYTES", "es_overrun"]

_JIT = dict(cache=True, nogil=True)

ES_RECORD_BYTES = 5
"""An Event Stream dvs/atis event: a time/polarity byte, then x and y as little-endian uint16."""


@numba.njit(**_JIT)
def es_overrun(data: np.ndarray, start: int, atis: bool) -> int:  # pragma: no cover - compiled
    """Bytes missing from the last record, walking dvs or atis records from ``data[start]`` (0: none).

    A record is one byte (a time overflow; for dvs also a reset) or an event
    of :data:`ES_RECORD_BYTES` bytes, told apart by its first byte, as
    faery's decoder does.
    """
    i = start
    n = data.shape[0]
    while i < n:
        byte = data[i]
        if atis:
            short = (byte & 0xFC) == 0xFC
        else:
            short = byte >= 0xFE
        i += 1 if short else ES_RECORD_BYTES
    return i - n
