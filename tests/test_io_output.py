"""Output safety: an output path is checked before any work, and a refused write is one line, with no leftovers."""

from __future__ import annotations

import errno
import os
import sys
import tempfile

import numpy as np
import pytest

import tsmsim.io._atomic
from tsmsim import Events, GroundTruth
from tsmsim.io import EventFileWriter, OutputError, check_output, read_events, write_events
from tsmsim.io.flow import FLOW_SUFFIXES, FlowFile, write_flow

SUFFIXES = (".h5", ".npz", ".txt")
on_linux = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs Linux's /proc")


def some_events() -> Events:
    return Events([1, 2, 3], [0, 1, 2], [0.1, 0.2, 0.3], [1, -1, 1], width=4, height=3)


def one_line_naming(err: pytest.ExceptionInfo, path) -> str:
    message = str(err.value)
    assert os.fspath(path) in message and "\n" not in message, message
    return message


# --- check_output -----------------------------------------------------------


def test_a_new_file_in_a_writable_folder_passes_and_leaves_nothing(tmp_path):
    assert check_output(tmp_path / "run.h5") == tmp_path / "run.h5"
    assert check_output(str(tmp_path / "flow.NPZ"), suffixes=FLOW_SUFFIXES) == tmp_path / "flow.NPZ"
    assert list(tmp_path.iterdir()) == []  # the probe file is gone


@pytest.mark.parametrize("force", [False, True])
def test_the_output_is_never_one_of_the_inputs(tmp_path, monkeypatch, force):
    source = write_events(tmp_path / "run.h5", some_events())
    (tmp_path / "sub").mkdir()
    os.link(source, tmp_path / "hard.h5")
    os.symlink(source, tmp_path / "soft.h5")
    monkeypatch.chdir(tmp_path / "sub")
    for same in (source, "../run.h5", tmp_path / "sub" / ".." / "run.h5", tmp_path / "hard.h5", tmp_path / "soft.h5"):
        with pytest.raises(OutputError, match="is the input") as err:
            check_output(same, inputs=[tmp_path / "other.toml", source], force=force)
        one_line_naming(err, same)


def test_an_existing_output_needs_force(tmp_path):
    path = write_events(tmp_path / "run.h5", some_events())
    with pytest.raises(OutputError, match=r"exists; pass --force to overwrite") as err:
        check_output(path)
    one_line_naming(err, path)
    assert check_output(path, force=True) == path
    os.symlink(tmp_path / "nowhere.h5", tmp_path / "dangling.h5")
    with pytest.raises(OutputError, match="exists"):
        check_output(tmp_path / "dangling.h5")  # a link is replaced by the rename, so it counts


def test_a_folder_is_not_an_output_file(tmp_path):
    folder = tmp_path / "out.h5"
    folder.mkdir()
    for force in (False, True):
        with pytest.raises(OutputError, match="is a folder") as err:
            check_output(folder, force=force)
        one_line_naming(err, folder)


def test_the_folder_must_exist(tmp_path):
    path = tmp_path / "missing" / "run.h5"
    with pytest.raises(OutputError, match=rf"folder {tmp_path / 'missing'} does not exist") as err:
        check_output(path)
    one_line_naming(err, path)


def test_a_folder_where_no_file_can_be_created_is_refused(tmp_path, monkeypatch):
    # root passes os.access on any folder; the probe file tells the truth. Simulate a read-only file system.
    def read_only(*args, **kwargs):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS))

    monkeypatch.setattr(tempfile, "mkstemp", read_only)
    with pytest.raises(OutputError, match="is not writable .Read-only file system.") as err:
        check_output(tmp_path / "run.h5")
    one_line_naming(err, tmp_path / "run.h5")


@on_linux
def test_a_folder_of_the_kernel_is_refused_even_as_root():
    with pytest.raises(OutputError, match="folder /proc is not writable") as err:
        check_output("/proc/tsmsim-test.h5")
    one_line_naming(err, "/proc/tsmsim-test.h5")


def test_suffixes_are_those_tsmsim_writes(tmp_path):
    with pytest.raises(OutputError, match=r"unknown suffix '\.bin'; expected one of \.h5, \.hdf5, \.npz, \.txt, "
                       r"\.es, \.raw, \.dat, \.aedat4, \.csv"):
        check_output(tmp_path / "run.bin")
    with pytest.raises(OutputError, match=r"unknown suffix '\.h5'; expected one of \.npz") as err:
        check_output(tmp_path / "flow.h5", suffixes=FLOW_SUFFIXES)
    one_line_naming(err, tmp_path / "flow.h5")
    assert check_output(tmp_path / "picture.PNG", suffixes=(".png",)) == tmp_path / "picture.PNG"
    assert check_output(tmp_path / "picture.png", suffixes=".png") == tmp_path / "picture.png"
    with pytest.raises(OutputError, match=r"expected one of \.png$"):
        check_output(tmp_path / "picture.p", suffixes=".png")  # a str is one suffix, not its letters


# --- writers turn OS errors into one line -----------------------------------


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_writing_to_a_folder_or_a_missing_folder_is_one_line(tmp_path, suffix):
    folder = tmp_path / f"out{suffix}"
    folder.mkdir()
    with pytest.raises(OutputError, match="is a folder") as err:
        write_events(folder, some_events())
    one_line_naming(err, folder)
    with pytest.raises(OutputError, match="does not exist") as err:
        EventFileWriter(tmp_path / "missing" / f"run{suffix}", width=4, height=3)
    assert sorted(p.name for p in tmp_path.iterdir()) == [folder.name]


@on_linux
@pytest.mark.parametrize("suffix", SUFFIXES)
def test_a_file_the_os_refuses_to_create_is_one_line_naming_the_final_path(suffix):
    path = f"/proc/tsmsim-test{suffix}"
    with pytest.raises(OutputError, match="cannot write /proc/tsmsim-test") as err:
        write_events(path, some_events())
    message = one_line_naming(err, path)
    assert ".partial" not in message and "synchronously" not in message  # not the temporary name, not libhdf5


def _disk_full(*args, **kwargs):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_a_full_disk_at_commit_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch, suffix):
    path = write_events(tmp_path / f"run{suffix}", some_events())
    monkeypatch.setattr(tsmsim.io._atomic.os, "fsync", _disk_full)
    with pytest.raises(OutputError, match="No space left on device") as err:
        write_events(path, Events.empty(width=4, height=3))
    one_line_naming(err, path)
    assert list(tmp_path.iterdir()) == [path]
    assert len(read_events(path)) == 3


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_a_full_disk_while_appending_closes_the_writer_and_leaves_nothing(tmp_path, suffix):
    writer = EventFileWriter(tmp_path / f"run{suffix}", width=4, height=3)
    writer._sink.append = _disk_full  # the OS refuses the next block of data
    with pytest.raises(OutputError, match="No space left on device") as err:
        writer.append(some_events())
    one_line_naming(err, tmp_path / f"run{suffix}")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match="already closed"):
        writer.close()


def test_a_full_disk_while_writing_ground_truth_leaves_nothing(tmp_path):
    writer = EventFileWriter(tmp_path / "run.h5", width=4, height=3)
    writer._sink.write_ground_truth = _disk_full
    with pytest.raises(OutputError, match="No space left on device"):
        writer.write_ground_truth(GroundTruth.empty(height=3, width=4))
    assert list(tmp_path.iterdir()) == []


@on_linux
def test_write_flow_refused_by_the_os_is_one_line():
    flow = FlowFile(np.zeros((2, 3, 2)), np.ones((2, 3), bool), 0.0, 0.05, 0.005, "variance", {})
    with pytest.raises(OutputError, match="cannot write /proc/tsmsim-flow.npz") as err:
        write_flow("/proc/tsmsim-flow.npz", flow)
    one_line_naming(err, "/proc/tsmsim-flow.npz")


def test_output_error_is_a_value_error():
    assert issubclass(OutputError, ValueError)
