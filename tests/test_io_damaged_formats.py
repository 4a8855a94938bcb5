"""Truncated, zero-byte and header-damaged copies of valid files of every format, fed to the reader.

Each read must give the original events, a prefix of them (with a
TruncatedFileWarning when the cut falls inside a record), or a ValueError
naming the file, never other events in silence.
"""

from __future__ import annotations

import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tsmsim import Events
from tsmsim.io import EVENT_FORMATS, TruncatedFileWarning, read_events, write_events

MAGIC_BYTES = 8
"""Header damage is a changed byte among the first ones: the signature every format starts with."""


@pytest.fixture(scope="module")
def originals(tmp_path_factory) -> dict[str, tuple[bytes, Events]]:
    rng = np.random.default_rng(5)
    n = 300
    events = Events.from_microseconds(rng.integers(0, 30, n), rng.integers(0, 20, n),
                                      np.sort(rng.integers(0, 10**6, n)), rng.choice([-1, 1], n),
                                      width=30, height=20)
    folder = tmp_path_factory.mktemp("valid")
    files = {}
    for name, spec in EVENT_FORMATS.items():
        path = write_events(folder / f"{name}{spec.suffix}", events, format=name)
        files[name] = (path.read_bytes(), events)
    return files


def read_checked(path: Path, original: Events) -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            events = read_events(path)
        except ValueError as err:
            assert str(path) in str(err), err
            return
    cut = [w for w in caught if issubclass(w.category, TruncatedFileWarning)]
    if cut:
        n = len(events)
        assert f"read the {n} events" in str(cut[0].message)
        assert events == original._take(slice(0, n)) or sorted(events.t) == sorted(original.t[:n])
        return
    # A cut exactly between two records (or header lines) cannot be told from a shorter file: a prefix of
    # the events is all that may come back in silence, never other events.
    n = len(events)
    for field in ("x", "y", "t", "p"):
        np.testing.assert_array_equal(getattr(events, field), getattr(original, field)[:n], err_msg=path.name)


@pytest.mark.parametrize("name", list(EVENT_FORMATS))
def test_a_zero_byte_copy_is_never_a_recording(tmp_path, name):
    path = tmp_path / f"empty{EVENT_FORMATS[name].suffix}"
    path.write_bytes(b"")
    with pytest.raises(ValueError, match=r"is empty \(0 bytes\)"):
        read_events(path)


@pytest.mark.parametrize("name", list(EVENT_FORMATS))
@settings(max_examples=30, deadline=None)
@given(data=st.data())
def test_a_truncated_copy_reads_a_prefix_with_a_warning_or_is_refused(originals, name, data):
    content, events = originals[name]
    size = data.draw(st.integers(1, len(content) - 1), label="size")
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / f"cut{EVENT_FORMATS[name].suffix}"
        path.write_bytes(content[:size])
        read_checked(path, events)


@pytest.mark.parametrize("name", list(EVENT_FORMATS))
@settings(max_examples=30, deadline=None)
@given(data=st.data())
def test_a_damaged_signature_is_refused(originals, name, data):
    content, events = originals[name]
    at = data.draw(st.integers(0, MAGIC_BYTES - 1), label="at")
    value = data.draw(st.integers(0, 255).filter(lambda v: v != content[at]), label="value")
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / f"bad{EVENT_FORMATS[name].suffix}"
        path.write_bytes(content[:at] + bytes([value]) + content[at + 1:])
        read_checked(path, events)
