"""Read-only formats of real sensors, decoded by the ``faery`` package.

Event Stream (``.es``), Prophesee EVT 2.0/2.1/3.0 (``.raw``), DAT (``.dat``)
and AEDAT4 (``.aedat4``). faery yields microsecond timestamps; they become
float64 seconds here (exactly: integers below 2**53 us are exact in float64).
EVT and DAT headers may lack the sensor size; then :data:`FALLBACK_SIZE` is
used unless the events fall outside it, in which case the size is grown to
the smallest that holds them. faery reads the EVT version from the header
(``% evt 2.0``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

EVENTS_ONLY = True
READ_ONLY = True

FALLBACK_SIZE = (640, 480)
"""(width, height) assumed for EVT/DAT files whose header gives no size."""

SUFFIXES = (".es", ".raw", ".dat", ".aedat4")


def read_event_arrays(path: Path):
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
    if chunks:
        data = np.concatenate(chunks)
    else:
        data = np.zeros(0, dtype=[("t", "<u8"), ("x", "<u2"), ("y", "<u2"), ("on", "?")])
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
    return None


def read_scene_toml(path: Path):
    return None


def read_metadata_json(path: Path):
    return None
