"""Flow sequences: windows streamed in time order, read back one at a time, and no file left by a failed run."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from tsmsim.io import FlowFile, FlowSequenceWriter, OutputError, read_flow_sequence, write_flow_sequence
from tsmsim.io.flow_sequence import FLOW_SEQUENCE_FORMAT, is_flow_sequence

TAU, DT = 0.05, 0.005


def a_window(k: int, height: int = 5, width: int = 7, **changes) -> FlowFile:
    rng = np.random.default_rng(k)
    fields = dict(flow=rng.normal(0.0, 2.0, (height, width, 2)).astype(np.float32).astype(np.float64),
                  data_mask=rng.random((height, width)) < 0.6, t0=0.05 + 0.01 * k, tau=TAU, dt=DT,
                  method="variance", info={"n_events": 100 + k, "level_shapes": [[height, width]]})
    fields.update(changes)
    return FlowFile(**fields)


def test_windows_stream_in_and_read_back_one_at_a_time(tmp_path):
    windows = [a_window(k) for k in range(4)]
    path = tmp_path / "flows.h5"
    with FlowSequenceWriter(path, height=5, width=7, tau=TAU, dt=DT, method="variance",
                            info={"events": "run.h5"}) as writer:
        for k, window in enumerate(windows):
            writer.append(window)
            assert len(writer) == k + 1 and not path.exists()  # the file appears on close only
    sequence = read_flow_sequence(path)
    assert len(sequence) == 4 and sequence.shape == (5, 7)
    assert (sequence.tau, sequence.dt, sequence.method, sequence.info) == (TAU, DT, "variance", {"events": "run.h5"})
    np.testing.assert_array_equal(sequence.t0, [w.t0 for w in windows])
    for k, window in enumerate(windows):
        assert sequence.window(k) == window  # float32-exact flows come back bit for bit, info too
    assert sequence[-1] == windows[-1] and list(sequence) == windows
    assert sequence.flow.shape == (4, 5, 7, 2) and sequence.flow.dtype == np.float32
    np.testing.assert_array_equal(sequence.data_mask, [w.data_mask for w in windows])


def test_flows_are_stored_as_float32(tmp_path):
    exact = np.full((2, 3, 2), 0.1)
    path = write_flow_sequence(tmp_path / "f.h5", [a_window(0, 2, 3, flow=exact)])
    assert read_flow_sequence(path).window(0).flow[0, 0, 0] == np.float32(0.1)


def test_the_layout_is_chunked_per_window_and_compressed(tmp_path):
    path = write_flow_sequence(tmp_path / "f.h5", [a_window(k, 6, 8) for k in range(3)], info={"a": 1})
    with h5py.File(path, "r") as file:
        assert file.attrs["format"] == FLOW_SEQUENCE_FORMAT
        assert file["flow"].chunks == (1, 6, 8, 2) and file["data_mask"].chunks == (1, 6, 8)
        assert file["flow"].maxshape[0] is None
        assert all(file[name].id.get_create_plist().get_nfilters() >= 1 for name in ("flow", "data_mask"))
        assert file["flow"].attrs["unit"] == "px per dt" and file["t0"].attrs["unit"] == "s"
    assert is_flow_sequence(path) and not is_flow_sequence(tmp_path / "missing.h5")


def test_reading_window_i_reads_that_window_only(tmp_path, monkeypatch):
    path = write_flow_sequence(tmp_path / "f.h5", [a_window(k) for k in range(5)])
    sequence = read_flow_sequence(path)
    reads = []
    original = h5py.Dataset.__getitem__

    def spy(self, key):
        reads.append((self.name, key))
        return original(self, key)

    monkeypatch.setattr(h5py.Dataset, "__getitem__", spy)
    sequence.window(3)
    assert sorted(reads) == [("/data_mask", 3), ("/flow", 3), ("/window_info_json", 3)]


def test_an_error_mid_way_leaves_no_file(tmp_path):
    path = tmp_path / "f.h5"

    def failing():
        yield a_window(0)
        yield a_window(1)
        raise RuntimeError("window 2 failed")

    with pytest.raises(RuntimeError, match="window 2 failed"):
        write_flow_sequence(path, failing())
    assert not list(tmp_path.iterdir())
    path.write_bytes(b"earlier")
    with pytest.raises(ValueError, match="not after the last window's t0=0.06"):
        write_flow_sequence(path, [a_window(0), a_window(1), a_window(1)])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.h5"] and path.read_bytes() == b"earlier"


def test_a_callback_error_deletes_the_file(tmp_path):
    def on_window(flow):
        if flow.t0 > 0.055:
            raise ValueError("picture failed")

    with pytest.raises(ValueError, match="picture failed"):
        write_flow_sequence(tmp_path / "f.h5", [a_window(0), a_window(1)], on_window=on_window)
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("change, message", [
    (dict(tau=0.06), r"\(tau, dt, method\) = \(0.06, 0.005, 'variance'\)"),
    (dict(method="surface_matching"), "'surface_matching'"),
    (dict(height=4), r"is \(4, 7\) \(H, W\), the sequence .* is \(5, 7\)"),
    (dict(t0=0.05), "t0=0.05 s is not after the last window's t0=0.05 s"),
])
def test_a_window_that_does_not_match_the_sequence_is_refused_naming_it(tmp_path, change, message):
    with FlowSequenceWriter(tmp_path / "f.h5", height=5, width=7, tau=TAU, dt=DT, method="variance") as writer:
        writer.append(a_window(0))
        with pytest.raises(ValueError, match=message):
            writer.append(a_window(1, **change))
        writer.abort()
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("kwargs, message", [
    (dict(height=0), "height must be an integer >= 1 px, got 0"),
    (dict(dt=0.05), "0 < dt < tau in s, got dt=0.05, tau=0.05"),
    (dict(method=""), "non-empty str"),
    (dict(info={"x": object()}), "info must be JSON-serialisable"),
])
def test_a_bad_writer_is_refused_before_any_file(tmp_path, kwargs, message):
    options = dict(height=5, width=7, tau=TAU, dt=DT, method="variance") | kwargs
    with pytest.raises(ValueError, match=message):
        FlowSequenceWriter(tmp_path / "f.h5", **options)
    with pytest.raises(ValueError, match=r"a flow sequence is \.h5, \.hdf5, got '\.npz'"):
        FlowSequenceWriter(tmp_path / "f.npz", height=5, width=7, tau=TAU, dt=DT, method="variance")
    with pytest.raises(OutputError, match="does not exist"):
        FlowSequenceWriter(tmp_path / "no" / "f.h5", height=5, width=7, tau=TAU, dt=DT, method="variance")
    with pytest.raises(ValueError, match="no window to write"):
        write_flow_sequence(tmp_path / "f.h5", [])
    assert not list(tmp_path.iterdir())


def test_files_that_are_not_flow_sequences_are_refused_naming_them(tmp_path):
    from tsmsim.events import Events
    from tsmsim.io import write_events

    events = write_events(tmp_path / "events.h5", Events([1], [1], [0.01], [1], width=4, height=3))
    with pytest.raises(ValueError, match=f"{events}: not a tsmsim flow sequence"):
        read_flow_sequence(events)
    empty = tmp_path / "empty.h5"
    empty.write_bytes(b"")
    with pytest.raises(ValueError, match="empty"):
        read_flow_sequence(empty)
    path = write_flow_sequence(tmp_path / "f.h5", [a_window(0)])
    with h5py.File(path, "r+") as file:
        del file["t0"]
    with pytest.raises(ValueError, match="not a complete flow sequence: no 't0'"):
        read_flow_sequence(path)
    newer = write_flow_sequence(tmp_path / "g.h5", [a_window(0)])
    with h5py.File(newer, "r+") as file:
        file.attrs["format_version"] = 99
    with pytest.raises(ValueError, match="format_version 99"):
        read_flow_sequence(newer)
    with pytest.raises(IndexError, match="window index 1 is outside the 1 windows"):
        read_flow_sequence(write_flow_sequence(tmp_path / "h.h5", [a_window(0)]))[1]


def test_intensities_come_back_per_window_and_a_window_without_one_reads_none(tmp_path):
    rng = np.random.default_rng(3)
    logs = [rng.normal(0.0, 0.3, (5, 7)).astype(np.float32) for _ in range(3)]
    windows = [a_window(0), a_window(1, intensity=logs[0]), a_window(2), a_window(3, intensity=logs[1])]
    path = write_flow_sequence(tmp_path / "i.h5", windows)
    sequence = read_flow_sequence(path)
    got = [sequence.window(k).intensity for k in range(4)]
    assert got[0] is None and got[2] is None  # before the first intensity, and between two
    np.testing.assert_array_equal(got[1], logs[0])
    np.testing.assert_array_equal(got[3], logs[1])
    with h5py.File(path) as file:
        assert file["intensity"].shape == (4, 5, 7) and file["intensity"].dtype == np.float32
    plain = write_flow_sequence(tmp_path / "p.h5", [a_window(0), a_window(1)])
    with h5py.File(plain) as file:
        assert "intensity" not in file  # the optional dataset only where a method gave one
