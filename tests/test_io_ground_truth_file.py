"""Lazy ground truth: one map at a time, exactly the maps a whole load gives, in bounded memory and time."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tracemalloc
from pathlib import Path

import h5py
import numpy as np
import pytest

import tsmsim.io.ground_truth_file as ground_truth_file
from tsmsim import Events, GroundTruth
from tsmsim.io import EventFileWriter, GroundTruthFile, open_ground_truth, read_ground_truth, write_events
from tsmsim.io.hdf5 import COMPRESSION

THOROUGH = os.environ.get("TSMSIM_HYPOTHESIS_PROFILE") == "thorough"
PATTERNS = 4  # distinct maps, repeated along the recording


def pattern(k: int, item: tuple[int, ...], dtype) -> np.ndarray:
    """Map ``k % PATTERNS``: velocity (3, 4) * (j + 1) px/s, valid on the top 1 / (j + 1) of the rows."""
    j = k % PATTERNS
    if dtype == bool:
        frame = np.zeros(item, bool)
        frame[: item[0] // (j + 1)] = True
        return frame
    frame = np.empty(item, dtype)
    frame[..., 0], frame[..., 1] = 3.0 * (j + 1), 4.0 * (j + 1)
    return frame


def long_hdf5_file(path: Path, n_maps: int, rate: float = 100.0, shape=(480, 640)) -> Path:
    """A tsmsim HDF5 file of ``n_maps`` velocity and displacement maps at ``rate`` Hz, built with h5py.

    The layout of :mod:`tsmsim.io.hdf5` (one map per chunk, Blosc/zstd). The
    first maps are compressed by HDF5, the rest are copies of their
    compressed chunks: a full-size file is built in a second.
    """
    h, w = shape
    write_events(path, Events([0, 5, 9], [0, 7, 3], [0.0, 1.0, n_maps / rate], [1, -1, 1], width=w, height=h))
    with h5py.File(path, "a") as file:
        group = file.create_group("flow")
        group["times"] = np.arange(n_maps) / rate
        group["intervals"] = np.stack([np.arange(n_maps) / rate, (np.arange(n_maps) + 1) / rate], axis=1)
        for name, item, dtype in (("velocity", (h, w, 2), np.float32), ("velocity_mask", (h, w), bool),
                                  ("displacement", (h, w, 2), np.float32), ("displacement_mask", (h, w), bool)):
            dataset = group.create_dataset(name, shape=(n_maps, *item), maxshape=(None, *item), dtype=dtype,
                                           chunks=(1, *item), **COMPRESSION)
            origin = (0,) * len(item)
            chunks = []
            for k in range(min(PATTERNS, n_maps)):
                dataset[k] = pattern(k, item, dtype)
                chunks.append(dataset.id.read_direct_chunk((k, *origin)))
            for k in range(PATTERNS, n_maps):
                filter_mask, data = chunks[k % PATTERNS]
                dataset.id.write_direct_chunk((k, *origin), data, filter_mask)
    return path


def expected_valid_fraction(n_maps: int, h: int) -> float:
    rows = [h // (k % PATTERNS + 1) for k in range(n_maps)]
    return sum(rows) / (n_maps * h)


# The peak RSS of this process alone. Linux carries a parent's ru_maxrss into a child it spawns (the
# high-water mark of the parent's memory at exec), so the child reads its own VmHWM where there is one.
PROBE = """
import json, resource, sys, time
def peak_mb():
    try:
        with open("/proc/self/status") as status:
            return next(int(line.split()[1]) for line in status if line.startswith("VmHWM:")) / 1024
    except OSError:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / (2**20 if sys.platform == "darwin" else 2**10)
start = time.perf_counter()
from tsmsim.io import open_ground_truth
with open_ground_truth(sys.argv[1]) as gt:
    summary = gt.summary()
    k = gt.nearest_velocity_index(float(sys.argv[2]))
    velocity, mask = gt.velocity(k)
    displacement, valid = gt.displacement(gt.find_interval(gt.times[k], gt.times[k] + 0.01))
print(json.dumps(dict(
    summary=[summary.n_velocity, summary.n_displacement, summary.speed_min, summary.speed_max, summary.valid_fraction],
    k=k, shape=list(gt.shape), vx=float(velocity[0, 0, 0]), valid_rows=int(mask[:, 0].sum()),
    dx=float(displacement[0, 0, 0]), seconds=time.perf_counter() - start,
    peak_mb=peak_mb())))
"""


@pytest.mark.thorough
@pytest.mark.skipif(sys.platform == "win32", reason="resource.getrusage is POSIX")
def test_a_long_recording_is_summarised_in_bounded_memory_and_time(tmp_path):
    # 60 s of 640 x 480 at 100 Hz in the thorough profile: 6,000 + 6,000 maps, 16 GB if read whole.
    # In the fast profile 6 s (600 + 600 maps, 1.6 GB): a whole load still breaks the memory bound.
    n_maps = 6000 if THOROUGH else 600
    path = long_hdf5_file(tmp_path / "long.h5", n_maps)
    done = subprocess.run([sys.executable, "-c", PROBE, str(path), str(n_maps / 200)], capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    facts = json.loads(done.stdout)
    assert facts["summary"] == [n_maps, n_maps, 5.0, 20.0, expected_valid_fraction(n_maps, 480)]
    k = n_maps // 2
    assert facts["k"] == k and facts["shape"] == [480, 640]
    assert facts["vx"] == 3.0 * (k % PATTERNS + 1) and facts["valid_rows"] == 480 // (k % PATTERNS + 1)
    assert facts["dx"] == facts["vx"]
    assert facts["peak_mb"] < 300, f"peak RSS {facts['peak_mb']:.0f} MB"
    assert facts["seconds"] < 5 + 0.01 * n_maps, f"took {facts['seconds']:.1f} s"


# --- the same maps as a whole load ------------------------------------------


def random_ground_truth(rng: np.random.Generator, n: int, m: int, height: int, width: int) -> GroundTruth:
    return GroundTruth(np.sort(rng.uniform(0, 1, n)), rng.normal(0, 50, (n, height, width, 2)).astype(np.float32),
                       rng.random((n, height, width)) < 0.6, np.sort(rng.uniform(0, 1, (m, 2)), axis=1),
                       rng.normal(0, 2, (m, height, width, 2)).astype(np.float32), rng.random((m, height, width)) < 0.6)


def write_with_tsmsim(path: Path, gt: GroundTruth, batches: int = 3) -> Path:
    """EventFileWriter, the ground truth in ``batches`` calls (so the stacks grow as a simulation writes them)."""
    n, h, w = gt.velocity_mask.shape
    with EventFileWriter(path, width=w, height=h) as writer:
        intervals = np.array_split(np.arange(gt.intervals.shape[0]), batches)
        for v, d in zip(np.array_split(np.arange(n), batches), intervals):
            writer.write_ground_truth(GroundTruth(gt.times[v], gt.velocity[v], gt.velocity_mask[v], gt.intervals[d],
                                                  gt.displacement[d], gt.displacement_mask[d]))
    return path


def write_with_numpy(path: Path, gt: GroundTruth) -> Path:
    """np.savez: members stored without compression, another writer's layout of the same keys."""
    n, h, w = gt.velocity_mask.shape
    np.savez(path, x=np.zeros(0, np.uint16), y=np.zeros(0, np.uint16), t=np.zeros(0), p=np.zeros(0, np.int8),
             width=np.int64(w), height=np.int64(h),
             **{f"gt_{name}": getattr(gt, name) for name in ("times", "velocity", "velocity_mask", "intervals",
                                                             "displacement", "displacement_mask")})
    return path


@pytest.mark.parametrize("suffix, writer", [(".h5", write_with_tsmsim), (".npz", write_with_tsmsim),
                                            (".npz", write_with_numpy)])
def test_every_map_read_alone_is_the_map_of_a_whole_load(tmp_path, suffix, writer):
    gt = random_ground_truth(np.random.default_rng(1), 23, 17, 12, 20)
    path = writer(tmp_path / f"gt{suffix}", gt)
    whole = read_ground_truth(path)
    with open_ground_truth(path) as lazy:
        assert isinstance(lazy, GroundTruthFile) and lazy.shape == (12, 20)
        assert lazy.times.tobytes() == whole.times.tobytes()
        assert lazy.intervals.tobytes() == whole.intervals.tobytes()
        for k in [*range(23), -1]:
            velocity, mask = lazy.velocity(k)
            assert velocity.dtype == np.float32 and velocity.tobytes() == whole.velocity[k].tobytes()
            assert mask.dtype == bool and mask.tobytes() == whole.velocity_mask[k].tobytes()
        for k in range(17):
            displacement, valid = lazy.displacement(k)
            assert displacement.tobytes() == whole.displacement[k].tobytes()
            assert valid.tobytes() == whole.displacement_mask[k].tobytes()
        summary = lazy.summary()
    speed = np.hypot(*np.moveaxis(whole.velocity[whole.velocity_mask].astype(np.float64), -1, 0))
    assert (summary.n_velocity, summary.n_displacement) == (23, 17)
    assert summary.speed_min == pytest.approx(speed.min(), rel=1e-6)  # float32, as the maps
    assert summary.speed_max == pytest.approx(speed.max(), rel=1e-6)
    assert summary.valid_fraction == whole.velocity_mask.mean()


def test_the_npz_stream_holds_one_block_of_maps_at_a_time(tmp_path, monkeypatch):
    gt = random_ground_truth(np.random.default_rng(2), 120, 0, 48, 64)  # 3.3 MB of velocity and masks
    path = write_with_tsmsim(tmp_path / "gt.npz", gt)
    monkeypatch.setattr(ground_truth_file, "BLOCK_BYTES", 1 << 16)  # two maps per block
    with open_ground_truth(path) as lazy:
        lazy.summary()  # once before measuring, so that lazy imports are not counted
        tracemalloc.start()
        try:
            summary = lazy.summary()
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
    assert summary.n_velocity == 120
    assert peak < 600_000, f"the summary held {peak} bytes at once"


def test_an_empty_ground_truth_summarises_to_nan(tmp_path):
    path = write_events(tmp_path / "e.h5", Events.empty(width=4, height=3), GroundTruth.empty(height=3, width=4))
    with open_ground_truth(path) as lazy:
        summary = lazy.summary()
        assert (summary.n_velocity, summary.n_displacement) == (0, 0)
        assert all(math.isnan(v) for v in (summary.speed_min, summary.speed_max, summary.valid_fraction))
        with pytest.raises(ValueError, match="has no velocity maps"):
            lazy.nearest_velocity_index(0.0)


def test_no_valid_pixel_gives_a_nan_speed_range(tmp_path):
    gt = random_ground_truth(np.random.default_rng(3), 3, 0, 4, 5)
    gt = GroundTruth(gt.times, gt.velocity, np.zeros_like(gt.velocity_mask), gt.intervals, gt.displacement,
                     gt.displacement_mask)
    with open_ground_truth(write_events(tmp_path / "e.npz", Events.empty(width=5, height=4), gt)) as lazy:
        summary = lazy.summary()
    assert math.isnan(summary.speed_min) and math.isnan(summary.speed_max) and summary.valid_fraction == 0.0


# --- lookups ----------------------------------------------------------------


def test_nearest_velocity_and_matching_interval(tmp_path):
    gt = GroundTruth([0.0, 0.01, 0.02], np.zeros((3, 2, 2, 2)), np.ones((3, 2, 2), bool),
                     [[0.0, 0.005], [0.01, 0.015], [0.01, 0.015]], np.zeros((3, 2, 2, 2)), np.ones((3, 2, 2), bool))
    with open_ground_truth(write_events(tmp_path / "e.h5", Events.empty(width=2, height=2), gt)) as lazy:
        assert [lazy.nearest_velocity_index(t) for t in (-1.0, 0.004, 0.005, 0.016, 9.0)] == [0, 0, 0, 2, 2]
        assert lazy.find_interval(0.01, 0.015) == 1  # the first of two
        assert lazy.find_interval(0.01 + 1e-10, 0.015) == 1
        assert lazy.find_interval(0.01 + 1e-6, 0.015) is None
        assert lazy.find_interval(0.01 + 1e-6, 0.015, tol=1e-5) == 1
        with pytest.raises(ValueError, match="tol must be"):
            lazy.find_interval(0.0, 0.005, tol=-1.0)
        with pytest.raises(IndexError, match=r"velocity index 3 is out of range: .*e\.h5 has 3 velocity maps"):
            lazy.velocity(3)
        with pytest.raises(TypeError, match="must be an integer"):
            lazy.displacement(1.0)
    with pytest.raises(ValueError, match="is closed"):
        lazy.velocity(0)


# --- files without ground truth, files of the wrong layout ------------------


def test_files_without_ground_truth_give_none(tmp_path):
    events = Events.empty(width=4, height=3)
    for suffix in (".h5", ".npz", ".txt"):
        assert open_ground_truth(write_events(tmp_path / f"e{suffix}", events)) is None
    assert open_ground_truth(Path(__file__).parent / "data" / "real" / "dvs.es") is None


@pytest.mark.parametrize("key, value, expected", [
    ("velocity", np.zeros((2, 3, 4, 3), np.float32), r"'flow/velocity' must be float px/s of shape \(2, 3, 4, 2\)"),
    ("velocity_mask", np.zeros((2, 3, 4), np.float32), r"'flow/velocity_mask' must be bool of shape \(2, 3, 4\)"),
    ("displacement_mask", np.zeros((1, 3, 5), bool), r"'flow/displacement_mask' must be bool of shape \(1, 3, 4\)"),
    ("velocity", np.zeros((2, 3, 4), np.float32), r"'flow/velocity' must be float px/s of shape \(2, H, W, 2\)"),
    ("times", np.zeros((2, 1)), r"'flow/times' must be float seconds of shape \(N,\)"),
])
def test_a_ground_truth_of_the_wrong_layout_names_the_key(tmp_path, key, value, expected):
    path = tmp_path / "bad.h5"
    gt = random_ground_truth(np.random.default_rng(4), 2, 1, 3, 4)
    write_events(path, Events.empty(width=4, height=3), gt)
    with h5py.File(path, "a") as file:
        del file[f"flow/{key}"]
        file[f"flow/{key}"] = value
    with pytest.raises(ValueError, match=expected) as err:
        open_ground_truth(path)
    assert str(path) in str(err.value)


def test_an_npz_missing_a_ground_truth_key_names_it(tmp_path):
    path = tmp_path / "bad.npz"
    np.savez(path, gt_times=np.zeros(1), gt_velocity=np.zeros((1, 2, 2, 2), np.float32))
    with pytest.raises(ValueError, match=r"bad\.npz has no array 'gt_velocity_mask'"):
        open_ground_truth(path)


def test_an_npz_ground_truth_of_the_wrong_layout_names_the_key(tmp_path):
    path = tmp_path / "bad.npz"
    gt = random_ground_truth(np.random.default_rng(5), 2, 1, 3, 4)
    arrays_ = {f"gt_{name}": getattr(gt, name) for name in ("times", "velocity", "velocity_mask", "intervals",
                                                           "displacement", "displacement_mask")}
    arrays_["gt_times"] = np.float64(0.5)
    np.savez(path, **arrays_)
    with pytest.raises(ValueError, match=r"bad\.npz: 'gt_times' must be float seconds of shape \(N,\)"):
        open_ground_truth(path)


@pytest.mark.parametrize("suffix", [".h5", ".npz"])
def test_a_damaged_map_is_a_value_error_naming_the_file(tmp_path, suffix):
    gt = random_ground_truth(np.random.default_rng(6), 8, 0, 40, 60)
    path = write_with_tsmsim(tmp_path / f"gt{suffix}", gt, batches=1)
    data = bytearray(path.read_bytes())
    middle = len(data) // 2  # inside the compressed velocity maps (most of the file)
    data[middle:middle + 4096] = bytes(4096)
    path.write_bytes(bytes(data))
    with pytest.raises(ValueError) as err:
        with open_ground_truth(path) as lazy:
            lazy.summary()
    assert str(path) in str(err.value)
