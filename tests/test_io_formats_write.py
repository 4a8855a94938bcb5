"""Writers of every format: round trips to the format's time resolution, streaming, atomic, losses stated."""

from __future__ import annotations

import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tsmsim import Events
from tsmsim.cli import main
from tsmsim.io import (
    EVENT_FORMATS, EventFileWriter, LossyFormatWarning, event_format, read_events, write_events,
)
from tsmsim.io.faery_writers import MAX_SIDE

REORDERING = {"evt3"}
"""Formats that may reorder events of one timestamp: compared after a stable sort by (t, y, x, p)."""

FAERY = [name for name, f in EVENT_FORMATS.items() if f.time_resolution == "1 us"]


@st.composite
def event_sets(draw, max_side: int = 40, max_t: float = 40.0) -> Events:
    """Small sensors, 0..40 events, times in [0, max_t) s with repeats (also after rounding to us)."""
    width, height = draw(st.integers(1, max_side)), draw(st.integers(1, max_side))
    n = draw(st.integers(0, 40))
    base = draw(st.lists(st.floats(0, max_t, exclude_max=True), min_size=n, max_size=n))
    jitter = draw(st.lists(st.sampled_from([0.0, 1e-7, 4e-7, 1e-6]), min_size=n, max_size=n))
    t = np.sort(np.asarray(base, float) + np.asarray(jitter, float))
    x = draw(st.lists(st.integers(0, width - 1), min_size=n, max_size=n))
    y = draw(st.lists(st.integers(0, height - 1), min_size=n, max_size=n))
    p = draw(st.lists(st.sampled_from([-1, 1]), min_size=n, max_size=n))
    return Events(np.asarray(x, int), np.asarray(y, int), t, np.asarray(p, int), width=width, height=height)


def at_resolution(events: Events, name: str) -> Events:
    """What a file of format ``name`` holds: times rounded to the microsecond for the faery formats."""
    if EVENT_FORMATS[name].time_resolution != "1 us":
        return events
    return Events(events.x, events.y, np.rint(events.t * 1e6) / 1e6, events.p, width=events.width,
                  height=events.height)


def canonical(events: Events) -> Events:
    """Stably sorted by (t, y, x, p), for formats that may reorder events of one timestamp."""
    order = np.lexsort((events.p, events.x, events.y, events.t))
    return Events(events.x[order], events.y[order], events.t[order], events.p[order], width=events.width,
                  height=events.height)


def assert_round_trip(path: Path, events: Events, name: str) -> None:
    expected, back = at_resolution(events, name), read_events(path)
    if name in REORDERING:
        expected, back = canonical(expected), canonical(back)
    assert back == expected


def write_quietly(path: Path, events: Events, name: str) -> list[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        write_events(path, events, format=name)
    return [str(w.message) for w in caught if issubclass(w.category, LossyFormatWarning)]


@pytest.mark.parametrize("name", list(EVENT_FORMATS))
@settings(max_examples=25, deadline=None)
@given(events=event_sets())
def test_every_format_reads_back_the_same_events_to_its_time_resolution(name, events):
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / f"round{EVENT_FORMATS[name].suffix}"
        try:
            write_quietly(path, events, name)
        except ValueError as err:  # the one documented refusal: a gap over an EVT 3.0 counter wrap
            assert name == "evt3" and "16.78 s time counter" in str(err), err
            assert not path.exists()
            return
        assert_round_trip(path, events, name)


@pytest.mark.parametrize("name", FAERY)
def test_chunks_streamed_one_by_one_give_the_file_of_one_write(tmp_path, name):
    rng = np.random.default_rng(1)
    n = 3000
    events = Events(rng.integers(0, 64, n), rng.integers(0, 48, n), np.sort(rng.uniform(0, 2, n)),
                    rng.choice([-1, 1], n), width=64, height=48)
    suffix = EVENT_FORMATS[name].suffix
    with pytest.warns(LossyFormatWarning):
        with EventFileWriter(tmp_path / f"chunks{suffix}", width=64, height=48, format=name) as writer:
            for start in range(0, n, 700):
                writer.append(events._take(slice(start, start + 700)))
                assert not (tmp_path / f"chunks{suffix}").exists()  # nothing visible before close
    assert_round_trip(tmp_path / f"chunks{suffix}", events, name)


@pytest.mark.parametrize("name", FAERY)
def test_rounding_is_stated_in_one_line_and_whole_microseconds_are_not_a_loss(tmp_path, name):
    suffix = EVENT_FORMATS[name].suffix
    exact = Events.from_microseconds([1, 2], [0, 1], np.array([10, 25]), [1, -1], width=4, height=4)
    assert write_quietly(tmp_path / f"exact{suffix}", exact, name) == []
    rounded = Events([1, 2], [0, 1], [10.4e-6, 25e-6], [1, -1], width=4, height=4)
    (message,) = write_quietly(tmp_path / f"rounded{suffix}", rounded, name)
    assert "\n" not in message and str(tmp_path / f"rounded{suffix}") in message
    assert "integer microseconds: 1 of 2 event times were rounded to the nearest us (by at most 400 ns)" in message


@pytest.mark.parametrize("name", FAERY)
def test_a_sensor_larger_than_the_format_holds_is_refused_before_writing(tmp_path, name):
    side = MAX_SIDE[name] + 1
    if side > 65536:
        return  # CSV holds every sensor tsmsim has
    with pytest.raises(ValueError, match=rf"at most {side - 1} px a side, got {side}x1"):
        EventFileWriter(tmp_path / f"big{EVENT_FORMATS[name].suffix}", width=side, height=1, format=name)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("name", FAERY)
def test_a_failed_write_leaves_nothing_and_negative_times_are_refused(tmp_path, name):
    path = tmp_path / f"neg{EVENT_FORMATS[name].suffix}"
    with pytest.raises(ValueError, match=r"files hold times >= 0 only, got t=-0.5 s"):
        write_events(path, Events([0], [0], [-0.5], [1], width=2, height=2), format=name)
    assert list(tmp_path.iterdir()) == []


def test_dat_refuses_times_beyond_its_32_bit_span(tmp_path):
    events = Events.from_microseconds([0, 1], [0, 0], np.array([0, 2**32]), [1, 1], width=2, height=2)
    with pytest.raises(ValueError, match=r"2\*\*32 us \(71.6 min\) after its first event"):
        write_events(tmp_path / "long.dat", events)
    ok = Events.from_microseconds([0, 1], [0, 0], np.array([5, 5 + 2**32 - 1]), [1, 1], width=2, height=2)
    write_events(tmp_path / "ok.dat", ok)
    assert read_events(tmp_path / "ok.dat") == ok


def test_evt3_refuses_a_gap_over_a_counter_wrap_and_evt2_holds_it(tmp_path):
    events = Events.from_microseconds([0, 1, 2], [0, 0, 0], np.array([0, 2**23, 2**24 + 10]), [1, 1, 1],
                                      width=3, height=2)
    with pytest.raises(ValueError, match=r"gap of 8388618 us before t=16.77722.* write EVT 2.0"):
        write_events(tmp_path / "gap.raw", events)
    write_events(tmp_path / "gap.raw", events, format="evt2")
    assert read_events(tmp_path / "gap.raw") == events


def test_the_suffix_picks_the_format_and_raw_is_evt3():
    assert {event_format(f"x{s}").name for s in (".aedat4", ".raw", ".dat", ".es", ".csv", ".hdf5")} == {
        "aedat4", "evt3", "dat", "es", "csv", "h5"}
    with pytest.raises(ValueError, match=r"unknown event format 'evt4'; expected one of h5, npz"):
        event_format("x.raw", "evt4")


def test_simulate_writes_aedat4_and_states_the_loss_in_one_line(tmp_path, capsys):
    out = tmp_path / "run.aedat4"
    assert main(["simulate", "rectangle", "-o", str(out), "--duration", "0.02"]) == 0
    notes = [line for line in capsys.readouterr().err.splitlines() if "AEDAT4 stores integer microseconds" in line]
    assert len(notes) == 1 and notes[0].startswith("tsmsim simulate: note: ")
    events = read_events(out)
    assert len(events) > 0 and np.array_equal(np.rint(events.t * 1e6) / 1e6, events.t)
