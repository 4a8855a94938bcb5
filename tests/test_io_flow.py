"""Flow files: exact round trips, atomic writes, and every damaged file refused in one line naming it."""

from __future__ import annotations

import json
import os
import zipfile

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from tsmsim.io import OutputError
from tsmsim.io.flow import FLOW_FORMAT, FlowFile, read_flow, write_flow


def a_flow(height: int = 6, width: int = 8, **changes) -> FlowFile:
    rng = np.random.default_rng(0)
    fields = dict(flow=rng.normal(0.0, 2.0, (height, width, 2)), data_mask=rng.random((height, width)) < 0.7,
                  t0=0.0123456789, tau=0.05, dt=0.005, method="surface_matching",
                  info={"level_shapes": [[6, 8], [3, 4]], "total_s": 0.25, "converged": True})
    fields.update(changes)
    return FlowFile(**fields)


def flow_arrays(result: FlowFile) -> dict[str, np.ndarray]:
    """The keys of a flow file as write_flow stores them, to damage one at a time."""
    return dict(format=np.str_(FLOW_FORMAT), format_version=np.int64(1), flow=result.flow,
                data_mask=result.data_mask, t0=np.float64(result.t0), tau=np.float64(result.tau),
                dt=np.float64(result.dt), method=np.str_(result.method), info_json=np.str_(json.dumps(result.info)))


def assert_one_line_naming(err: pytest.ExceptionInfo, path) -> None:
    message = str(err.value)
    assert str(path) in message and "\n" not in message, message


# --- round trips ------------------------------------------------------------


@given(data=st.data())
def test_flow_round_trips_bit_for_bit(tmp_path_factory, data):
    height, width = data.draw(st.integers(1, 12)), data.draw(st.integers(1, 12))
    flow = data.draw(arrays(np.float64, (height, width, 2), elements=st.floats(width=64)))  # NaN, inf too
    mask = data.draw(arrays(bool, (height, width)))
    t0 = data.draw(st.floats(-1e3, 1e3))
    tau = data.draw(st.floats(1e-6, 1.0))
    dt = data.draw(st.floats(1e-9, 1.0).filter(lambda v: v < tau))
    info = data.draw(st.dictionaries(st.text(max_size=6), st.one_of(st.integers(-(2**53), 2**53), st.text(max_size=6),
                                                                    st.lists(st.booleans(), max_size=3)), max_size=3))
    written = FlowFile(flow, mask, t0, tau, dt, data.draw(st.sampled_from(["surface_matching", "variance"])), info)
    path = write_flow(tmp_path_factory.mktemp("flow") / "f.npz", written)
    read = read_flow(path)
    assert read == written
    assert read.flow.dtype == np.float64 and read.flow.tobytes() == written.flow.tobytes()
    assert read.data_mask.dtype == bool and read.data_mask.tobytes() == written.data_mask.tobytes()
    assert (read.t0, read.tau, read.dt) == (t0, tau, dt)


def test_info_comes_back_as_json_gives_it(tmp_path):
    written = a_flow(info={"level_shapes": [(6, 8), (3, 4)], "iterations": np.int64(40), "seconds": np.float32(0.5),
                           "weights": np.array([1.0, 2.0])})
    read = read_flow(write_flow(tmp_path / "f.npz", written))
    assert read.info == {"level_shapes": [[6, 8], [3, 4]], "iterations": 40, "seconds": 0.5, "weights": [1.0, 2.0]}
    assert type(read.info["iterations"]) is int


def test_velocity_is_flow_over_dt_and_is_stored_for_numpy_users(tmp_path):
    written = a_flow()
    np.testing.assert_array_equal(written.velocity, written.flow / written.dt)
    with np.load(write_flow(tmp_path / "f.npz", written)) as archive:
        np.testing.assert_array_equal(archive["velocity"], (written.flow / written.dt).astype(np.float32))
        assert str(archive["format"]) == FLOW_FORMAT


def test_a_file_of_the_first_tsmsim_estimate_still_reads(tmp_path):
    # What tsmsim estimate wrote before flow files moved to the library: float32 flow, no format_version.
    old = a_flow()
    path = tmp_path / "old.npz"
    np.savez_compressed(path, format=FLOW_FORMAT, flow=old.flow.astype(np.float32),
                        velocity=old.velocity.astype(np.float32), data_mask=old.data_mask, t0=old.t0, tau=old.tau,
                        dt=old.dt, method=old.method, info_json=json.dumps(old.info))
    read = read_flow(path)
    np.testing.assert_array_equal(read.flow, old.flow.astype(np.float32).astype(np.float64))
    assert (read.t0, read.method, read.info) == (old.t0, old.method, old.info)


# --- writing ----------------------------------------------------------------


def test_an_info_json_cannot_store_is_refused_before_any_file(tmp_path):
    with pytest.raises(ValueError, match="info must be JSON-serialisable"):
        write_flow(tmp_path / "f.npz", a_flow(info={"solver": object()}))
    assert list(tmp_path.iterdir()) == []


def test_write_flow_refuses_another_suffix(tmp_path):
    with pytest.raises(ValueError, match=r"f\.png.*\.npz"):
        write_flow(tmp_path / "f.png", a_flow())
    assert list(tmp_path.iterdir()) == []


def test_a_failed_commit_keeps_the_old_file_and_leaves_no_temporary(tmp_path, monkeypatch):
    import errno

    import tsmsim.io._atomic

    path = write_flow(tmp_path / "f.npz", a_flow(method="variance"))

    def disk_full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(tsmsim.io._atomic.os, "fsync", disk_full)
    with pytest.raises(OutputError, match="No space left on device") as err:
        write_flow(path, a_flow())
    assert_one_line_naming(err, path)
    assert list(tmp_path.iterdir()) == [path]
    assert read_flow(path).method == "variance"


# --- reading damaged files --------------------------------------------------


def test_a_zero_byte_flow_file_is_empty_not_an_eof_traceback(tmp_path):
    path = tmp_path / "empty.npz"
    path.write_bytes(b"")
    with pytest.raises(ValueError, match=r"is empty \(0 bytes\)") as err:
        read_flow(path)
    assert_one_line_naming(err, path)


def test_a_file_that_is_not_a_zip_is_refused(tmp_path):
    path = tmp_path / "text.npz"
    path.write_text("flow: none\n")
    with pytest.raises(ValueError, match="not a flow file") as err:
        read_flow(path)
    assert_one_line_naming(err, path)


def test_a_cut_flow_file_is_refused(tmp_path):
    path = write_flow(tmp_path / "cut.npz", a_flow(40, 50))
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(ValueError) as err:
        read_flow(path)
    assert_one_line_naming(err, path)


def test_an_event_file_is_not_a_flow_file(tmp_path):
    from tsmsim import Events
    from tsmsim.io import write_events

    path = write_events(tmp_path / "events.npz", Events.empty(width=3, height=2))
    with pytest.raises(ValueError, match="not a tsmsim flow file") as err:
        read_flow(path)
    assert_one_line_naming(err, path)


@pytest.mark.parametrize("key", ["flow", "data_mask", "t0", "tau", "dt", "method", "info_json"])
def test_a_missing_key_is_named(tmp_path, key):
    arrays_ = flow_arrays(a_flow())
    del arrays_[key]
    path = tmp_path / "f.npz"
    np.savez(path, **arrays_)
    with pytest.raises(ValueError, match=rf"no key '{key}'") as err:
        read_flow(path)
    assert_one_line_naming(err, path)


@pytest.mark.parametrize("key, value, expected", [
    ("flow", np.zeros((6, 8, 3)), r"flow must be a float array of shape \(H, W, 2\)"),
    ("flow", np.zeros((6, 8, 2), np.int32), "'flow' must be float"),
    ("data_mask", np.zeros((6, 8)), "data_mask must be a bool array"),
    ("data_mask", np.zeros((8, 6), bool), r"data_mask must be a bool array of shape \(6, 8\)"),
    ("t0", np.zeros(2), "'t0' must be a number"),
    ("dt", np.float64(0.06), "0 < dt < tau"),
    ("tau", np.float64(np.nan), "tau must be a finite number"),
    ("method", np.int64(3), "'method' must be a string"),
    ("method", np.str_(""), "method must be the estimator's name"),
    ("info_json", np.str_("{not json"), "'info_json' is not valid JSON"),
    ("info_json", np.str_("[1, 2]"), "info must be a dict"),
    ("format_version", np.int64(2), "format_version 2"),
])
def test_a_key_of_the_wrong_shape_dtype_or_value_is_named(tmp_path, key, value, expected):
    arrays_ = flow_arrays(a_flow())
    arrays_[key] = value
    path = tmp_path / "f.npz"
    np.savez(path, **arrays_)
    with pytest.raises(ValueError, match=expected) as err:
        read_flow(path)
    assert_one_line_naming(err, path)


def test_a_damaged_member_is_named(tmp_path):
    path = write_flow(tmp_path / "f.npz", a_flow(60, 80))
    with zipfile.ZipFile(path) as archive:
        info = archive.getinfo("flow.npy")
    data = bytearray(path.read_bytes())
    start = info.header_offset + 30 + len(info.filename) + len(info.extra) + 64  # inside the deflate stream
    data[start:start + 256] = bytes(256)
    path.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="'flow'") as err:
        read_flow(path)
    assert_one_line_naming(err, path)


def test_a_missing_flow_file_is_file_not_found(tmp_path):
    with pytest.raises(FileNotFoundError):
        read_flow(tmp_path / "nowhere.npz")
