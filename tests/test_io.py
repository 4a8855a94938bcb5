"""Event files: exact round trips, DSEC's layout, streaming, atomic writes, clear errors."""

from __future__ import annotations

import tracemalloc
import zipfile

import h5py
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from tsmsim import Events, GroundTruth
from tsmsim.io import (
    EventFileWriter, read_events, read_ground_truth, read_metadata, read_scene_toml, write_events,
)
from tsmsim.io.hdf5 import EVENT_CHUNK

SUFFIXES = (".h5", ".npz", ".txt")
RICH_SUFFIXES = (".h5", ".hdf5", ".npz")  # formats that also hold ground truth, scene, metadata

# Times: any float64 (so almost always a fraction of a microsecond), and exact
# microsecond counts, where floor(t * 1e6) is most fragile.
times = st.one_of(
    st.floats(-2.0, 2.0, allow_nan=False, allow_infinity=False),
    st.integers(-2_000_000, 2_000_000).map(lambda us: us / 1e6),
)


@st.composite
def event_sets(draw, max_side=300, max_events=40):
    width = draw(st.integers(1, max_side))
    height = draw(st.integers(1, max_side))
    n = draw(st.integers(0, max_events))
    t = np.sort(draw(arrays(np.float64, n, elements=times)))
    x = draw(arrays(np.uint16, n, elements=st.integers(0, width - 1)))
    y = draw(arrays(np.uint16, n, elements=st.integers(0, height - 1)))
    p = draw(arrays(np.int8, n, elements=st.sampled_from([-1, 1])))
    return Events(x, y, t, p, width=width, height=height)


@st.composite
def ground_truths(draw, height, width):
    n = draw(st.integers(0, 2))
    m = draw(st.integers(0, 2))
    flow = st.floats(width=32)  # NaN and infinities too: stored bit for bit
    return GroundTruth(
        draw(arrays(np.float64, n, elements=times)),
        draw(arrays(np.float32, (n, height, width, 2), elements=flow)),
        draw(arrays(bool, (n, height, width))),
        draw(arrays(np.float64, (m, 2), elements=times)),
        draw(arrays(np.float32, (m, height, width, 2), elements=flow)),
        draw(arrays(bool, (m, height, width))),
    )


scene_texts = st.text(alphabet=st.characters(exclude_characters="\x00", exclude_categories=["Cs"]), max_size=200)
metadata_dicts = st.dictionaries(
    st.text(max_size=8),
    st.one_of(st.none(), st.booleans(), st.integers(-(2**60), 2**60), st.text(max_size=8),
              st.floats(allow_nan=False, allow_infinity=False), st.lists(st.integers(0, 9), max_size=3)),
    max_size=4,
)


def assert_same_bits(a: np.ndarray, b: np.ndarray) -> None:
    assert a.dtype == b.dtype and a.shape == b.shape
    assert a.tobytes() == b.tobytes()


def assert_events_identical(read: Events, written: Events) -> None:
    assert (read.width, read.height) == (written.width, written.height)
    for name in ("x", "y", "t", "p"):
        assert_same_bits(getattr(read, name), getattr(written, name))


def assert_ground_truth_identical(read: GroundTruth, written: GroundTruth) -> None:
    for name in ("times", "velocity", "velocity_mask", "intervals", "displacement", "displacement_mask"):
        assert_same_bits(getattr(read, name), getattr(written, name))


def random_events(rng: np.random.Generator, n: int, width: int = 64, height: int = 48,
                  duration: float = 0.5) -> Events:
    return Events(rng.integers(0, width, n), rng.integers(0, height, n), np.sort(rng.uniform(0.0, duration, n)), rng.choice([-1, 1], n), width=width, height=height)


def split(events: Events, cuts) -> list[Events]:
    bounds = [0, *sorted(cuts), len(events)]
    return [Events(events.x[a:b], events.y[a:b], events.t[a:b], events.p[a:b], width=events.width, height=events.height)
            for a, b in zip(bounds[:-1], bounds[1:])]


# --- exact round trips ------------------------------------------------------


@pytest.mark.parametrize("suffix", SUFFIXES)
@given(events=event_sets())
def test_events_round_trip_bit_for_bit(tmp_path_factory, suffix, events):
    path = tmp_path_factory.mktemp("rt") / f"events{suffix}"
    assert write_events(path, events) == path
    assert_events_identical(read_events(path), events)
    assert read_ground_truth(path) is None
    assert read_scene_toml(path) is None
    assert read_metadata(path) == {}


@pytest.mark.parametrize("suffix", RICH_SUFFIXES)
@given(data=st.data(), scene=scene_texts, metadata=metadata_dicts)
def test_ground_truth_scene_and_metadata_round_trip_bit_for_bit(tmp_path_factory, suffix, data, scene, metadata):
    events = data.draw(event_sets(max_side=6))
    ground_truth = data.draw(ground_truths(events.height, events.width))
    path = tmp_path_factory.mktemp("rich") / f"run{suffix}"
    write_events(path, events, ground_truth, scene_toml=scene, metadata=metadata)
    assert_events_identical(read_events(path), events)
    assert_ground_truth_identical(read_ground_truth(path), ground_truth)
    assert read_scene_toml(path) == scene
    assert read_metadata(path) == metadata


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_empty_event_set_round_trips(tmp_path, suffix):
    events = Events.empty(width=7, height=5)
    path = write_events(tmp_path / f"empty{suffix}", events)
    assert_events_identical(read_events(path), events)


def test_npz_is_plain_numpy(tmp_path):
    events = random_events(np.random.default_rng(1), 100)
    path = write_events(tmp_path / "plain.npz", events, scene_toml="a = 1\n")
    with np.load(path, allow_pickle=False) as archive:
        assert_same_bits(archive["t"], events.t)
        assert_same_bits(archive["p"], events.p)
        assert (int(archive["width"]), int(archive["height"])) == (events.width, events.height)
        assert str(archive["scene_toml"]) == "a = 1\n"
    with zipfile.ZipFile(path) as archive:
        assert {info.compress_type for info in archive.infolist()} == {zipfile.ZIP_DEFLATED}


# --- the DSEC layout --------------------------------------------------------


def dsec_ms_to_idx(t_us: np.ndarray) -> np.ndarray:
    """Index of the first event with t >= i*1000, i = 0..t_last//1000: by counting, not searching."""
    if t_us.size == 0:
        return np.empty(0, np.uint64)
    per_ms = np.bincount(t_us // 1000)
    return np.concatenate([[0], np.cumsum(per_ms)[:-1]]).astype(np.uint64)


@given(events=event_sets(), data=st.data())
def test_hdf5_integer_times_and_ms_to_idx_follow_dsec(tmp_path_factory, events, data):
    cuts = data.draw(st.lists(st.integers(0, len(events)), max_size=4))
    path = tmp_path_factory.mktemp("dsec") / "events.h5"
    with EventFileWriter(path, width=events.width, height=events.height) as writer:
        for chunk in split(events, cuts):
            writer.append(chunk)
    with h5py.File(path, "r") as file:
        t_us, t_offset, ms_to_idx = file["events/t"][()], file["t_offset"][()], file["ms_to_idx"][()]
        p = file["events/p"][()]
        assert "floor" in file["events/t"].attrs["definition"]
    expected_offset = int(np.floor(events.t[0] * 1e6)) if len(events) else 0
    assert t_offset == expected_offset and t_offset.dtype == np.int64
    assert_same_bits(t_us, np.floor(events.t * 1e6).astype(np.int64) - expected_offset)
    assert_same_bits(ms_to_idx, dsec_ms_to_idx(t_us))
    assert_same_bits(p, (events.p == 1).astype(np.uint8))


def test_ms_to_idx_is_built_across_many_buffer_flushes(tmp_path):
    events = random_events(np.random.default_rng(2), 3 * EVENT_CHUNK + 123, duration=2.0)
    cuts = np.random.default_rng(3).integers(0, len(events), 40)
    with EventFileWriter(tmp_path / "long.h5", width=events.width, height=events.height) as writer:
        for chunk in split(events, cuts):
            writer.append(chunk)
    with h5py.File(writer.path, "r") as file:
        t_us, ms_to_idx = file["events/t"][()], file["ms_to_idx"][()]
    assert ms_to_idx.size == 2000
    assert_same_bits(ms_to_idx, dsec_ms_to_idx(t_us))


def test_genuine_dsec_file_reads_as_t_plus_offset(tmp_path):
    rng = np.random.default_rng(4)
    n = 500
    t_us = np.sort(rng.integers(0, 2**32 - 1, n, dtype=np.uint64)).astype(np.uint32)
    t_offset = 1_566_000_000_123_456  # DSEC-sized offset, microseconds
    x, y, p = rng.integers(0, 640, n), rng.integers(0, 480, n), rng.integers(0, 2, n)
    path = tmp_path / "events.h5"
    with h5py.File(path, "w") as file:
        file["events/x"] = x.astype(np.uint16)
        file["events/y"] = y.astype(np.uint16)
        file["events/t"] = t_us
        file["events/p"] = p.astype(np.uint8)
        file["t_offset"] = np.int64(t_offset)
        file["ms_to_idx"] = dsec_ms_to_idx(t_us.astype(np.int64))
    events = read_events(path)
    assert_same_bits(events.t, (t_us.astype(np.int64) + t_offset) / 1e6)
    assert_same_bits(events.p, np.where(p == 1, 1, -1).astype(np.int8))
    assert_same_bits(events.x, x.astype(np.uint16))
    assert (events.width, events.height) == (640, 480)
    assert read_ground_truth(path) is None and read_scene_toml(path) is None and read_metadata(path) == {}


# --- streaming --------------------------------------------------------------


@pytest.mark.parametrize("suffix", SUFFIXES)
@given(events=event_sets(), data=st.data())
def test_streaming_in_chunks_equals_writing_at_once(tmp_path_factory, suffix, events, data):
    cuts = data.draw(st.lists(st.integers(0, len(events)), max_size=8))
    folder = tmp_path_factory.mktemp("stream")
    at_once = write_events(folder / f"once{suffix}", events)
    with EventFileWriter(folder / f"chunks{suffix}", width=events.width, height=events.height) as writer:
        for chunk in split(events, cuts):
            writer.append(chunk)
    assert writer.n_events == len(events)
    assert_events_identical(read_events(writer.path), read_events(at_once))


def test_streamed_hdf5_datasets_equal_those_written_at_once(tmp_path):
    events = random_events(np.random.default_rng(5), 2 * EVENT_CHUNK + 7)
    at_once = write_events(tmp_path / "once.h5", events)
    with EventFileWriter(tmp_path / "chunks.h5", width=events.width, height=events.height) as writer:
        for chunk in split(events, np.random.default_rng(6).integers(0, len(events), 100)):
            writer.append(chunk)
    with h5py.File(at_once, "r") as once, h5py.File(writer.path, "r") as chunked:
        for key in ("events/x", "events/y", "events/t", "events/p", "events/t_seconds", "ms_to_idx", "t_offset"):
            assert_same_bits(chunked[key][()], once[key][()])


@pytest.mark.parametrize("suffix", (".h5", ".npz"))
def test_streaming_memory_stays_bounded(tmp_path, suffix):
    rng = np.random.default_rng(7)
    n_chunks, chunk_size = 60, 20_000  # 1.2 M events, 15.6 MB of event arrays
    tracemalloc.start()
    try:
        with EventFileWriter(tmp_path / f"big{suffix}", width=346, height=260) as writer:
            baseline = tracemalloc.get_traced_memory()[0]
            for i in range(n_chunks):
                chunk = random_events(rng, chunk_size, 346, 260, duration=0.01)
                writer.append(Events(chunk.x, chunk.y, chunk.t + 0.01 * i, chunk.p, width=346, height=260))
            del chunk
            held = tracemalloc.get_traced_memory()[0] - baseline
    finally:
        tracemalloc.stop()
    assert writer.n_events == n_chunks * chunk_size
    assert held < 2_000_000  # the whole stream is 15.6 MB: the writer keeps at most one buffer
    assert len(read_events(writer.path)) == n_chunks * chunk_size


# --- atomic writes ----------------------------------------------------------


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_exception_in_with_block_leaves_no_file(tmp_path, suffix):
    events = random_events(np.random.default_rng(8), 50)
    with pytest.raises(RuntimeError, match="simulated failure"):
        with EventFileWriter(tmp_path / f"broken{suffix}", width=events.width, height=events.height) as writer:
            writer.append(events)
            raise RuntimeError("simulated failure")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_failed_rewrite_keeps_previous_file(tmp_path, suffix):
    rng = np.random.default_rng(9)
    first = random_events(rng, 30)
    path = write_events(tmp_path / f"keep{suffix}", first)
    with pytest.raises(ValueError, match="time order"):
        with EventFileWriter(path, width=first.width, height=first.height) as writer:
            writer.append(first.between(0.25, 1.0))
            writer.append(first.between(0.0, 0.25))
    assert list(tmp_path.iterdir()) == [path]
    assert_events_identical(read_events(path), first)


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_second_write_replaces_file_atomically(tmp_path, suffix):
    rng = np.random.default_rng(10)
    first, second = random_events(rng, 30), random_events(rng, 40)
    path = write_events(tmp_path / f"again{suffix}", first)
    with EventFileWriter(path, width=second.width, height=second.height) as writer:
        writer.append(second)
        assert_events_identical(read_events(path), first)  # untouched until close
        assert len(list(tmp_path.iterdir())) == 2  # the final file and the hidden temporary one
    assert list(tmp_path.iterdir()) == [path]
    assert_events_identical(read_events(path), second)


# --- bad input --------------------------------------------------------------


def test_hdf5_without_events_names_missing_dataset(tmp_path):
    path = tmp_path / "other.h5"
    with h5py.File(path, "w") as file:
        file["images/0"] = np.zeros((2, 2))
    with pytest.raises(ValueError, match=r"other\.h5.*'events/x'"):
        read_events(path)


def test_hdf5_without_t_offset_or_seconds_is_rejected(tmp_path):
    path = tmp_path / "half.h5"
    with h5py.File(path, "w") as file:
        for name, dtype in (("x", np.uint16), ("y", np.uint16), ("t", np.uint32), ("p", np.uint8)):
            file[f"events/{name}"] = np.zeros(3, dtype)
    with pytest.raises(ValueError, match=r"half\.h5.*'t_offset'"):
        read_events(path)


def test_non_hdf5_bytes_are_rejected(tmp_path):
    path = tmp_path / "fake.h5"
    path.write_text("not hdf5")
    with pytest.raises(ValueError, match=r"fake\.h5 is not a readable HDF5 file"):
        read_events(path)


def test_npz_without_x_names_missing_key(tmp_path):
    path = tmp_path / "other.npz"
    np.savez(path, t=np.zeros(3), y=np.zeros(3))
    with pytest.raises(ValueError, match=r"other\.npz.*'x'"):
        read_events(path)


def test_text_without_header_is_rejected(tmp_path):
    path = tmp_path / "bare.txt"
    path.write_text("0.1 1 2 1\n")
    with pytest.raises(ValueError, match=r"bare\.txt does not start with a tsmsim text header"):
        read_events(path)


@pytest.mark.parametrize("line", ["0.1 1 2", "0.1 1 2 1 9", "0.1 1 2.5 1"])
def test_text_with_wrong_columns_is_rejected(tmp_path, line):
    path = tmp_path / "cols.txt"
    write_events(path, Events.empty(width=4, height=4))
    with open(path, "a") as handle:
        handle.write(line + "\n")
    with pytest.raises(ValueError, match=r"cols\.txt: expected lines of four columns 't x y p'"):
        read_events(path)


@pytest.mark.parametrize("line, what", [("0.1 4 0 +1", r"events\.x must lie in 0\.\.3 .* got 4 at index 0"),
                                        ("0.1 0 0 0", r"events\.p must be \+1 or -1, got 0 at index 0")])
def test_text_with_out_of_range_values_is_rejected(tmp_path, line, what):
    path = tmp_path / "range.txt"
    write_events(path, Events.empty(width=4, height=4))
    with open(path, "a") as handle:
        handle.write(line + "\n")
    with pytest.raises(ValueError, match=rf"range\.txt: {what}"):
        read_events(path)


def test_unknown_suffix_names_it_and_lists_known(tmp_path):
    with pytest.raises(ValueError, match=r"'\.bin'.*\.h5, \.hdf5, \.npz, \.txt, \.es, \.raw, \.dat, \.aedat4, \.csv"):
        write_events(tmp_path / "events.bin", Events.empty(width=2, height=2))
    with pytest.raises(ValueError, match=r"'\.bin'"):
        read_events(tmp_path / "events.bin")


def test_text_refuses_ground_truth_scene_and_metadata(tmp_path):
    events = Events.empty(width=3, height=2)
    with pytest.raises(ValueError, match="events only, not ground truth"):
        write_events(tmp_path / "e.txt", events, ground_truth=GroundTruth.empty(height=2, width=3))
    with pytest.raises(ValueError, match="events only, not a scene"):
        write_events(tmp_path / "e.txt", events, scene_toml="a = 1")
    with pytest.raises(ValueError, match="events only, not metadata"):
        write_events(tmp_path / "e.txt", events, metadata={"seed": 1})
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_appending_events_of_another_sensor_raises(tmp_path, suffix):
    with pytest.raises(ValueError, match="chunk is for a 5x4 sensor"):
        with EventFileWriter(tmp_path / f"off{suffix}", width=4, height=4) as writer:
            writer.append(Events.empty(width=5, height=4))
    assert list(tmp_path.iterdir()) == []


def test_ground_truth_of_another_size_is_refused(tmp_path):
    with pytest.raises(ValueError, match=r"velocity images are \(3, 4\) \(H, W\).*\(5, 4\)"):
        write_events(tmp_path / "gt.h5", Events.empty(width=4, height=5), ground_truth=GroundTruth.empty(height=3, width=4))


def test_metadata_that_json_would_change_is_refused(tmp_path):
    with pytest.raises(ValueError, match="JSON round trip"):
        write_events(tmp_path / "m.h5", Events.empty(width=2, height=2), metadata={"shape": (2, 3)})
    with pytest.raises(ValueError, match="JSON-serialisable"):
        write_events(tmp_path / "m.h5", Events.empty(width=2, height=2), metadata={"noise": float("nan")})


def _concatenated(parts: list[GroundTruth]) -> GroundTruth:
    fields = ("times", "velocity", "velocity_mask", "intervals", "displacement", "displacement_mask")
    return GroundTruth(*(np.concatenate([getattr(g, f) for g in parts]) for f in fields))


@pytest.mark.parametrize("suffix", [".h5", ".npz"])
@given(data=st.data())
def test_ground_truth_written_in_batches_reads_back_as_one(tmp_path_factory, suffix, data):
    height, width = data.draw(st.integers(1, 6)), data.draw(st.integers(1, 6))
    parts = data.draw(st.lists(ground_truths(height, width), min_size=1, max_size=3))
    path = tmp_path_factory.mktemp("gt") / f"batches{suffix}"
    with EventFileWriter(path, width=width, height=height) as writer:
        for part in parts:
            writer.write_ground_truth(part)
    assert_ground_truth_identical(read_ground_truth(path), _concatenated(parts))


def test_hdf5_filters_are_the_documented_ones(tmp_path):
    """Event columns with EVENT_COMPRESSION; ground-truth stacks one map per chunk with GT_COMPRESSION."""
    import hdf5plugin

    from tsmsim.io.hdf5 import EVENT_COMPRESSION, GT_COMPRESSION

    def blosc(dataset):
        (filter_id, options), = dataset._filters.items()
        found = hdf5plugin.from_filter_options(int(filter_id), options)
        return found.cname, found.clevel, found.shuffle

    events = Events(np.array([1, 2], np.uint16), np.array([0, 2], np.uint16), np.array([0.1, 0.2]),
                    np.array([1, -1], np.int8), width=5, height=3)
    gt = GroundTruth([0.0, 0.01], np.ones((2, 3, 5, 2), np.float32), np.ones((2, 3, 5), bool), [(0.0, 0.005)],
                     np.ones((1, 3, 5, 2), np.float32), np.ones((1, 3, 5), bool))
    path = tmp_path / "filters.h5"
    with EventFileWriter(path, width=5, height=3) as writer:
        writer.append(events)
        writer.write_ground_truth(gt)
    expected_events = (EVENT_COMPRESSION.cname, EVENT_COMPRESSION.clevel, EVENT_COMPRESSION.shuffle)
    expected_gt = (GT_COMPRESSION.cname, GT_COMPRESSION.clevel, GT_COMPRESSION.shuffle)
    assert expected_events == ("zstd", 1, hdf5plugin.Blosc.SHUFFLE)
    assert expected_gt == ("lz4", 5, hdf5plugin.Blosc.SHUFFLE)
    with h5py.File(path, "r") as file:
        for name in ("x", "y", "t", "p", "t_seconds"):
            assert blosc(file[f"events/{name}"]) == expected_events
        for name, chunks in (("velocity", (1, 3, 5, 2)), ("velocity_mask", (1, 3, 5)),
                             ("displacement", (1, 3, 5, 2)), ("displacement_mask", (1, 3, 5))):
            assert blosc(file[f"flow/{name}"]) == expected_gt and file[f"flow/{name}"].chunks == chunks
    assert_ground_truth_identical(read_ground_truth(path), gt)


def test_scene_text_that_is_not_utf8_is_refused_before_writing(tmp_path):
    events = Events.empty(width=4, height=3)
    with pytest.raises(ValueError, match="valid UTF-8"):
        write_events(tmp_path / "bad.h5", events, scene_toml="name = '\ud800'")
    assert not list(tmp_path.iterdir())
