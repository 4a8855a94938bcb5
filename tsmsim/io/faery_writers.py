"""Writers of the real sensors' formats, through the ``faery`` package's encoders.

AEDAT4 (``.aedat4``), Prophesee EVT 3.0 and EVT 2.0 (``.raw``), DAT
(``.dat``), Event Stream (``.es``) and CSV (``.csv``). Each
:class:`FaerySink` keeps one faery encoder open and feeds it chunk by chunk,
so memory stays bounded; :class:`tsmsim.io.EventFileWriter` gives it a
temporary path and renames the file into place when it is complete.

What these formats cannot hold, and what happens then:

* time: every one stores integer microseconds. Times are rounded to the
  nearest microsecond (at most 0.5 us off); the writer counts the times that
  changed and :class:`LossyFormatWarning` says how many, in one line, when the
  file is closed. Negative times are refused.
* sensor size: a format's address fields bound it (:data:`MAX_SIDE`); a
  larger sensor is refused before anything is written.
* time span: DAT stores 32-bit times after the first event (71.6 min), and
  faery 0.7's EVT 3.0 decoder loses the 16.78 s wrap of the 24-bit counter
  when the stream jumps over a wrap by more than one 4096 us step; both are
  refused with the time of the event that does not fit.
* polarity: all store ON/OFF as one bit, +1/-1 map to ON/OFF, nothing lost.

EVT and DAT files store times relative to the first event and its time in a
``% t0`` header line (faery reads it back); tools that ignore that line see
times from 0. Event Stream stores absolute times (``zero_t0=False``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from tsmsim.events import Events

__all__ = ["FAERY_KINDS", "FaerySink", "LossyFormatWarning", "MAX_SIDE", "faery_events"]


class LossyFormatWarning(UserWarning):
    """A file's format could not hold everything exactly (times rounded to its resolution).

    Emitted once per file by :meth:`tsmsim.io.EventFileWriter.close`; the
    message is one line naming the file, the format and what changed.
    """


@dataclasses.dataclass(frozen=True)
class _Kind:
    title: str
    max_side: int
    """Largest width or height the format's address fields hold, in pixels."""


FAERY_KINDS: dict[str, _Kind] = {
    "aedat4": _Kind("AEDAT4", 32767),
    "evt3": _Kind("EVT 3.0", 2048),
    "evt2": _Kind("EVT 2.0", 2048),
    "dat": _Kind("DAT 2", 16384),
    "es": _Kind("Event Stream", 65535),
    "csv": _Kind("CSV", 65536),
}
"""The formats written through faery, by name."""

MAX_SIDE = {name: kind.max_side for name, kind in FAERY_KINDS.items()}
"""Largest sensor side per format, in pixels (EVT 3.0: faery accepts 4096 but 11-bit addresses hold 2048)."""

_DAT_SPAN_US = 2**32 - 1
"""DAT times are 32-bit microseconds after the first event."""
_EVT3_WRAP_BITS, _EVT3_STEP_BITS = 24, 12
"""EVT 3.0 counts time in 24 bits; its TIME_HIGH word steps by 2**12 us."""


def faery_events(events: Events, t_us: np.ndarray) -> np.ndarray:
    """``events`` as faery's structured array (t uint64 us, x, y uint16, on bool), times ``t_us``."""
    from faery.events_stream import EVENTS_DTYPE

    packet = np.empty(len(events), dtype=EVENTS_DTYPE)
    packet["t"], packet["x"], packet["y"], packet["on"] = t_us, events.x, events.y, events.p > 0
    return packet


def _open_encoder(kind: str, path: Path, dimensions: tuple[int, int]):
    from faery.extension import aedat, csv, dat, es, evt

    if kind == "aedat4":
        attribute = aedat.DescriptionAttribute
        info = aedat.DescriptionNode(name="info", path="/mainloop/Recorder/outInfo/0/info/", attributes={
            "sizeX": attribute(attribute_type="int", value=dimensions[0]),
            "sizeY": attribute(attribute_type="int", value=dimensions[1]),
            "source": attribute(attribute_type="string", value="tsmsim"),
        }, nodes=[])
        track = aedat.DescriptionNode(name="0", path="/mainloop/Recorder/outInfo/0/", attributes={
            "compression": attribute(attribute_type="string", value=aedat.LZ4_DEFAULT[0].upper()),
            "originalOutputName": attribute(attribute_type="string", value="events"),
            "typeIdentifier": attribute(attribute_type="string", value="EVTS"),
        }, nodes=[info])
        out_info = aedat.DescriptionNode(name="outInfo", path="/mainloop/Recorder/outInfo/", attributes={},
                                         nodes=[track])
        return aedat.Encoder(path=path, description=[out_info], compression=aedat.LZ4_DEFAULT)
    if kind in ("evt2", "evt3"):
        return evt.Encoder(path=path, version=kind, zero_t0=True, dimensions=dimensions, enforce_monotonic=True)
    if kind == "dat":
        return dat.Encoder(path=path, version="dat2", event_type="cd", zero_t0=True, dimensions=dimensions)
    if kind == "es":
        return es.Encoder(path=path, event_type="dvs", zero_t0=False, dimensions=dimensions)
    if kind == "csv":
        return csv.Encoder(path=path, separator=ord(","), header=True, dimensions=dimensions, enforce_monotonic=True)
    raise ValueError(f"unknown faery format {kind!r}; expected one of {', '.join(FAERY_KINDS)}")


class FaerySink:
    """Streams events into a new file of one faery format; used by :class:`tsmsim.io.EventFileWriter`.

    Parameters
    ----------
    path : pathlib.Path
        File to create (the temporary name; the caller renames it).
    width, height : int
        Sensor size in pixels; at most ``MAX_SIDE[kind]`` each.
    scene_toml, metadata_json : None
        Must be None: these formats hold events only (the caller checks).
    kind : str
        One of :data:`FAERY_KINDS`.

    Raises
    ------
    ValueError
        A sensor larger than the format holds; in :meth:`append`, a negative
        time or one the format cannot place (see the module docstring).
    """

    def __init__(self, path: Path, width: int, height: int, scene_toml: None = None,
                 metadata_json: None = None, *, kind: str) -> None:
        spec = FAERY_KINDS[kind]
        if max(width, height) > spec.max_side:
            raise ValueError(f"a {spec.title} file holds sensors of at most {spec.max_side} px a side, "
                             f"got {width}x{height}; use .h5 or .aedat4")
        self.kind, self.title, self.height = kind, spec.title, height
        self._t0: int | None = None
        self._last = 0
        self.n_events = self.n_rounded = 0
        self.max_rounding_s = 0.0
        self._encoder = _open_encoder(kind, path, (width, height))
        self._encoder.__enter__()

    def append(self, events: Events) -> None:
        """Round times to microseconds, check that the format can hold them, write."""
        if events.t[0] < 0:
            raise ValueError(f"{self.title} files hold times >= 0 only, got t={float(events.t[0])!r} s")
        t_us = np.rint(events.t * 1e6).astype(np.uint64)
        error = np.abs(t_us / 1e6 - events.t)
        self.n_rounded += int(np.count_nonzero(error))
        self.max_rounding_s = max(self.max_rounding_s, float(error.max()))
        if self._t0 is None:
            self._t0 = int(t_us[0])
        self._check_span(t_us - np.uint64(self._t0), events)
        packet = faery_events(events, t_us)
        if self.kind == "es":
            packet["y"] = self.height - 1 - packet["y"]  # Event Stream counts rows from the bottom
        if self.kind == "aedat4":
            self._encoder.write(0, packet)
        elif self.kind in ("evt2", "evt3"):
            self._encoder.write({"events": packet})
        elif self.kind == "dat":
            self._encoder.write(packet.astype([("t", "=u8"), ("x", "=u2"), ("y", "=u2"), ("payload", "u1")]))
        else:
            self._encoder.write(packet)
        self.n_events += len(events)
        self._last = int(t_us[-1]) - self._t0

    def _check_span(self, relative_us: np.ndarray, events: Events) -> None:
        """Refuse times after the first event that this format (as faery writes it) cannot place."""
        if self.kind == "dat" and int(relative_us[-1]) > _DAT_SPAN_US:
            k = int(np.argmax(relative_us > _DAT_SPAN_US))
            raise ValueError(f"a DAT file holds 2**32 us (71.6 min) after its first event; the event at "
                             f"t={float(events.t[k])!r} s is {int(relative_us[k])} us after it: split the recording")
        if self.kind == "evt3":
            steps = np.concatenate(([self._last], relative_us.astype(np.int64)))
            wraps = (steps >> _EVT3_WRAP_BITS)[1:] != (steps >> _EVT3_WRAP_BITS)[:-1]
            jumps = np.diff(steps >> _EVT3_STEP_BITS) > 1
            bad = np.flatnonzero(wraps & jumps)
            if bad.size:
                k = int(bad[0])
                raise ValueError(
                    f"EVT 3.0 (faery 0.7) cannot hold the gap of {int(steps[k + 1] - steps[k])} us before "
                    f"t={float(events.t[k])!r} s: it spans a wrap of the 16.78 s time counter by more than 4096 us; "
                    f"write EVT 2.0 (--format evt2) instead")

    def loss(self, path: Path) -> str | None:
        """One line saying what rounding changed in ``path``, or None if nothing changed."""
        if not self.n_rounded:
            return None
        return (f"{path}: {self.title} stores integer microseconds: {self.n_rounded} of {self.n_events} event "
                f"times were rounded to the nearest us (by at most {self.max_rounding_s * 1e9:.0f} ns)")

    def finish(self) -> None:
        """Flush and close the encoder."""
        self._encoder.__exit__(None, None, None)

    def abort(self) -> None:
        """Close the encoder (the caller deletes the file)."""
        self._encoder.__exit__(None, None, None)
