"""Damaged inputs: a zero-byte file is refused as empty, a cut recording is read up to the cut with a warning."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
import pytest

from tsmsim import Events, GroundTruth
from tsmsim.io import (
    FORMATS, TruncatedFileWarning, open_ground_truth, read_events, read_ground_truth, read_metadata,
    read_scene_toml, write_events,
)

REAL = Path(__file__).parent / "data" / "real"
EVT2_HEADER_BYTES = 166  # the seven '%' lines of evt2.raw


@pytest.fixture(scope="module")
def whole() -> dict[str, Events]:
    return {name: read_events(REAL / name) for name in ("dvs.es", "evt2.raw")}


def cut_copy(folder: Path, name: str, size: int) -> Path:
    path = folder / f"cut{size}{Path(name).suffix}"
    path.write_bytes((REAL / name).read_bytes()[:size])
    return path


def read_quietly(path: Path) -> tuple[Events, list[warnings.WarningMessage]]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        events = read_events(path)
    return events, [w for w in caught if issubclass(w.category, TruncatedFileWarning)]


def assert_prefix(read: Events, full: Events) -> None:
    n = len(read)
    assert (read.width, read.height) == (full.width, full.height)
    for name in ("x", "y", "t", "p"):
        np.testing.assert_array_equal(getattr(read, name), getattr(full, name)[:n])


# --- zero bytes -------------------------------------------------------------


@pytest.mark.parametrize("suffix", list(FORMATS))
def test_a_zero_byte_file_is_empty_not_a_recording_of_no_events(tmp_path, suffix):
    path = tmp_path / f"empty{suffix}"
    path.write_bytes(b"")
    with pytest.raises(ValueError, match=r"is empty \(0 bytes\); a .* file holds at least") as err:
        read_events(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_a_zero_byte_raw_file_says_an_evt_file_has_a_header(tmp_path):
    path = tmp_path / "empty.raw"
    path.write_bytes(b"")
    with pytest.raises(ValueError, match="at least an EVT header"):
        read_events(path)


@pytest.mark.parametrize("suffix", [".h5", ".npz", ".txt"])
def test_every_reader_of_a_zero_byte_file_says_it_is_empty(tmp_path, suffix):
    path = tmp_path / f"empty{suffix}"
    path.write_bytes(b"")
    for read in (read_ground_truth, read_scene_toml, read_metadata, open_ground_truth):
        with pytest.raises(ValueError, match=r"is empty \(0 bytes\)"):
            read(path)


@pytest.mark.parametrize("suffix", [".h5", ".npz"])
def test_a_cut_tsmsim_file_is_refused_naming_it(tmp_path, suffix):
    rng = np.random.default_rng(0)
    n = 5000
    events = Events(rng.integers(0, 64, n), rng.integers(0, 48, n), np.sort(rng.uniform(0, 1, n)),
                    rng.choice([-1, 1], n), width=64, height=48)
    path = write_events(tmp_path / f"run{suffix}", events, GroundTruth.empty(height=48, width=64))
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(ValueError) as err:
        read_events(path)
    assert str(path) in str(err.value)


# --- cut recordings ---------------------------------------------------------


@pytest.mark.parametrize("name, size", [
    ("dvs.es", 101), ("dvs.es", 4001), ("dvs.es", 100_002), ("dvs.es", 2_373_137),
    ("evt2.raw", EVT2_HEADER_BYTES + 1), ("evt2.raw", 4001), ("evt2.raw", 100_001), ("evt2.raw", 2_109_141),
])
def test_a_recording_cut_inside_a_record_warns_and_keeps_the_events_before_the_cut(tmp_path, whole, name, size):
    path = cut_copy(tmp_path, name, size)
    events, caught = read_quietly(path)
    assert len(caught) == 1
    message = str(caught[0].message)
    assert str(path) in message and "ends early" in message and f"read the {len(events)} events" in message
    assert_prefix(events, whole[name])
    assert len(events) < len(whole[name])
    # The bytes of the cut record, dropped, give the same events and no warning: the cut is where it says.
    extra = int(re.search(r"\((\d+) of (?:its|the) \d+ bytes", message)[1])
    before, caught = read_quietly(cut_copy(tmp_path, name, size - extra))
    assert caught == [] and len(before) == len(events)


@pytest.mark.parametrize("name, size", [("dvs.es", 20), ("dvs.es", 170), ("evt2.raw", EVT2_HEADER_BYTES),
                                        ("evt2.raw", EVT2_HEADER_BYTES + 4 * 1000)])
def test_a_recording_cut_between_records_reads_without_warning(tmp_path, whole, name, size):
    events, caught = read_quietly(cut_copy(tmp_path, name, size))
    assert caught == []
    assert_prefix(events, whole[name])


@pytest.mark.parametrize("name", ["dvs.es", "evt2.raw"])
def test_a_whole_recording_reads_without_warning(whole, name):
    assert read_quietly(REAL / name)[1] == []


@pytest.mark.parametrize("name, size, where", [
    ("dvs.es", 5, "Event Stream header"), ("dvs.es", 19, "Event Stream header"), ("evt2.raw", 100, "EVT header"),
])
def test_a_recording_cut_inside_its_header_is_refused(tmp_path, name, size, where):
    path = cut_copy(tmp_path, name, size)
    with pytest.raises(ValueError, match=f"ends inside its {where}") as err:
        read_events(path)
    assert str(path) in str(err.value)


def test_truncation_warning_is_a_user_warning():
    assert issubclass(TruncatedFileWarning, UserWarning)


# --- not decodable at all ---------------------------------------------------


@pytest.mark.parametrize("suffix, content, expected", [
    (".es", b"not an event stream at all", "cannot decode"),
    (".raw", b"% evt 2.1\n% end\n" + bytes(64), "EVT 2.1 recordings are not supported"),
    (".raw", b"% evt 9\n% end\n" + bytes(64), "cannot decode"),
    (".dat", b"\x00" * 7, "cannot decode"),
    (".aedat4", b"#!AER-DAT4.0\r\n" + bytes(10), "cannot decode"),
])
def test_a_file_faery_cannot_decode_is_a_value_error_naming_it(tmp_path, suffix, content, expected):
    path = tmp_path / f"bad{suffix}"
    path.write_bytes(content)
    with pytest.raises(ValueError, match=expected) as err:
        read_events(path)
    assert str(path) in str(err.value)


def test_an_evt3_recording_cut_inside_a_word_warns(tmp_path, whole):
    import faery

    path = tmp_path / "dvs3.raw"
    faery.events_stream_from_file(REAL / "dvs.es").to_file(path, version="evt3")  # 2-byte words
    converted, caught = read_quietly(path)
    assert caught == [] and len(converted) == len(whole["dvs.es"])
    path.write_bytes(path.read_bytes()[:-1])
    events, caught = read_quietly(path)
    assert len(caught) == 1 and "of the 2 bytes of an EVT 3.0 word" in str(caught[0].message)
    assert f"read the {len(events)} events" in str(caught[0].message) and len(events) < len(converted)
