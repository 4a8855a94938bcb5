"""Reading one window of a file gives the window of the whole file; summaries count what is there."""

import h5py
import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from tsmsim.events import Events
from tsmsim.io import describe_events, read_events, write_events

TICKS = st.integers(0, 40)  # times on a 1 ms grid, so windows hit events exactly on their edges too


@st.composite
def recordings(draw):
    t = np.sort(np.asarray(draw(st.lists(TICKS, min_size=1, max_size=60)), np.float64)) * 1e-3
    n = t.size
    x = np.asarray(draw(st.lists(st.integers(0, 7), min_size=n, max_size=n)))
    p = np.asarray(draw(st.lists(st.sampled_from([-1, 1]), min_size=n, max_size=n)))
    return Events(x, np.zeros(n), t, p, width=8, height=2)


@given(recordings(), TICKS, TICKS, st.sampled_from([".h5", ".npz", ".txt"]))
def test_a_window_read_from_disk_is_the_window_of_the_whole_file(tmp_path_factory, events, a, b, suffix):
    path = write_events(tmp_path_factory.mktemp("w") / f"e{suffix}", events)
    start, end = sorted((a * 1e-3, b * 1e-3))
    assert read_events(path, between=(start, end)) == read_events(path).between(start, end)


@given(recordings())
def test_a_dsec_file_without_exact_seconds_is_windowed_on_its_microseconds(tmp_path_factory, events):
    path = write_events(tmp_path_factory.mktemp("d") / "dsec.h5", events)
    with h5py.File(path, "a") as f:
        del f["events/t_seconds"]  # as DSEC writes it: t in us after t_offset
    whole = read_events(path)
    assert whole.between(0.01, 0.03) == read_events(path, between=(0.01, 0.03))


@given(recordings(), st.sampled_from([".h5", ".npz"]))
def test_the_summary_counts_the_events_and_their_span(tmp_path_factory, events, suffix):
    path = write_events(tmp_path_factory.mktemp("s") / f"e{suffix}", events)
    summary = describe_events(path)
    assert (summary.n_events, summary.n_on) == (len(events), int((events.p > 0).sum()))
    assert (summary.t_first, summary.t_last) == events.time_span
    assert (summary.width, summary.height) == (8, 2)
