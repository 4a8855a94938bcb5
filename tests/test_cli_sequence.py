"""Flow over a whole recording: ``estimate --every/--times`` and ``evaluate`` of a sequence."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from estimator import Window
from tsmsim.cli import main
from tsmsim.evaluation import estimate_file, estimate_sequence, evaluate_flow_file
from tsmsim.io import read_dsec_png, read_events, read_flow_sequence

SMALL_SCENE = """
name = "small_rectangle"
description = "A bright rectangle moving by (1, -0.5) px per 5 ms over a dark 64 x 48 frame"
duration = 0.12

[camera]
width = 64
height = 48

[background]
texture = { kind = "uniform", width = 80, height = 60, value = 0.2 }

[[foreground]]
name = "rectangle"
origin = [20.0, 15.0]
texture = { kind = "uniform", width = 20, height = 14, value = 0.8 }
motion = { kind = "affine", velocity = [200.0, -100.0] }
"""


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("sequence")
    scene = folder / "small.toml"
    scene.write_text(SMALL_SCENE)
    out = folder / "small.h5"
    assert main(["simulate", str(scene), "-o", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def sequence_file(recording, tmp_path_factory) -> Path:
    """The recording's flow every 10 ms, with DSEC PNGs beside it."""
    folder = tmp_path_factory.mktemp("flows")
    out = folder / "flows.h5"
    assert main(["estimate", str(recording), "--every", "0.01", "-o", str(out), "--png-dir",
                 str(folder / "png")]) == 0
    return out


def test_every_gives_one_window_per_step_that_fits_in_the_recording(sequence_file, recording):
    sequence = read_flow_sequence(sequence_file)
    # the recording covers (0, 0.12] s: t0 runs from 0 + tau to 0.12 - dt
    np.testing.assert_array_equal(sequence.t0, [0.05, 0.06, 0.07, 0.08, 0.09, 0.10, 0.11])
    assert (sequence.tau, sequence.dt, sequence.method) == (0.05, 0.005, "surface_matching")
    assert sequence.info["events"] == str(recording.resolve())
    single = estimate_file(recording, Window(0.08), "surface_matching")
    window = sequence.window(3)
    np.testing.assert_array_equal(window.flow, single.flow.astype(np.float32))  # the window of --t0 0.08
    np.testing.assert_array_equal(window.data_mask, single.data_mask)


def test_the_png_folder_holds_each_window_in_dsecs_convention(sequence_file):
    sequence = read_flow_sequence(sequence_file)
    pngs = sorted((sequence_file.parent / "png").iterdir())
    assert [p.name for p in pngs] == [f"{k:06d}.png" for k in range(len(sequence))]
    for png, window in zip(pngs, sequence):
        flow, valid = read_dsec_png(png)
        assert np.abs(flow - window.flow).max() <= 0.5 / 128 + 1e-9
        np.testing.assert_array_equal(valid, window.data_mask)


def test_one_and_two_workers_give_the_same_flows_bit_for_bit(recording, tmp_path, capsys):
    flows = {}
    for workers in (1, 2):
        out = tmp_path / f"w{workers}.h5"
        assert main(["estimate", str(recording), "--every", "0.02", "--start", "0.06", "--end", "0.1",
                     "-o", str(out), "--workers", str(workers), "--method", "variance"]) == 0
        flows[workers] = read_flow_sequence(out)
    one, two = flows[1], flows[2]
    np.testing.assert_array_equal(one.t0, [0.06, 0.08, 0.1])
    assert one.flow.tobytes() == two.flow.tobytes() and one.data_mask.tobytes() == two.data_mask.tobytes()
    assert "3 windows, t0 = 0.06 .. 0.1 s" in capsys.readouterr().out


def test_a_dask_cluster_gives_the_same_flows(recording):
    import distributed

    times = [0.06, 0.09]
    local = list(estimate_sequence(recording, times))
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:  # in this process: no start-up cost
        remote = list(estimate_sequence(recording, times, scheduler=cluster.scheduler_address))
    assert [f.t0 for f in remote] == times
    assert all(np.array_equal(a.flow, b.flow) for a, b in zip(local, remote))


def test_times_lists_the_reference_times_in_a_text_file(recording, tmp_path):
    times = tmp_path / "times.txt"
    times.write_text("# t0 in s\n0.06\n\n0.075  # between two ground-truth maps\n0.1\n")
    out = tmp_path / "f.hdf5"
    assert main(["estimate", str(recording), "--times", str(times), "-o", str(out)]) == 0
    np.testing.assert_array_equal(read_flow_sequence(out).t0, [0.06, 0.075, 0.1])


def test_times_before_the_start_are_skipped_with_one_line(recording, tmp_path, capsys):
    out = tmp_path / "f.h5"
    assert main(["estimate", str(recording), "--every", "0.02", "--start", "0", "--end", "0.06",
                 "-o", str(out)]) == 0
    stdout = capsys.readouterr().out
    assert "skipped 3 of 4 times: their window (t0 - tau, t0 + dt] does not fit in the recording's 0 .. 0.12 s" \
           in stdout
    np.testing.assert_array_equal(read_flow_sequence(out).t0, [0.06])


def test_a_window_without_events_gives_zero_flow_and_no_data(tmp_path):
    from tsmsim.events import Events
    from tsmsim.io import write_events

    events = Events([1, 2, 1, 2], [1, 1, 2, 2], [0.01, 0.02, 0.3, 0.31], [1, -1, 1, -1], width=4, height=3)
    path = write_events(tmp_path / "gap.h5", events)
    (flow,) = estimate_sequence(path, [0.15])
    assert not flow.data_mask.any() and not flow.flow.any() and flow.info == {"solver": "none", "n_events": 0}


def test_a_window_task_reads_its_own_events_only(recording, monkeypatch):
    import h5py

    from tsmsim.evaluation import WindowTask, estimate_window, read_window

    window = Window(0.06, 0.01, 0.005)
    in_window, in_file = len(read_events(recording, between=(window.start, window.end))), len(read_events(recording))
    read = []
    original = h5py.Dataset.__getitem__

    def counting(self, key):
        values = original(self, key)
        if self.name.startswith("/events/"):
            read.append(np.size(values))
        return values

    monkeypatch.setattr(h5py.Dataset, "__getitem__", counting)
    for read_one in (lambda: estimate_window(WindowTask(str(recording), window, "surface_matching")),
                     lambda: read_window(recording, window)):  # what --t0 and evaluate read
        read.clear()
        read_one()
        # x, y, p and the times of the window, plus one time per bisection step: never the whole file
        assert 4 * in_window <= sum(read) <= 4 * in_window + 100 < in_file


def test_evaluate_prints_every_window_and_both_means(sequence_file, recording, capsys):
    assert main(["evaluate", str(sequence_file), str(recording)]) == 0
    lines = capsys.readouterr().out.splitlines()
    sequence = read_flow_sequence(sequence_file)
    rows = {line.split()[0]: line.split()[1:] for line in lines[3:]}
    independent = [evaluate_flow_file(window, recording).metrics for window in sequence]
    for t0, metrics in zip(sequence.t0, independent):
        aee, small, large, angle, pixels = rows[f"{t0:.6f}"]
        assert float(aee) == pytest.approx(metrics.aee, abs=5e-5) and int(pixels) == metrics.n_pixels
        assert float(angle) == pytest.approx(metrics.angular_error_deg, abs=5e-4)
    weights = np.array([m.n_pixels for m in independent], dtype=float)
    aees = np.array([m.aee for m in independent])
    assert float(rows["mean"][0]) == pytest.approx(aees.mean(), abs=5e-5)
    assert float(rows["pixel-weighted"][0]) == pytest.approx((aees * weights).sum() / weights.sum(), abs=5e-5)
    assert int(rows["mean"][-1]) == int(weights.sum())
    assert "each window weighing the same" in lines[-1] and "each scored pixel weighing the same" in lines[-1]


# ------------------------------------------------------------------ refused input, no file left
@pytest.mark.parametrize("every", ["0", "-0.01", "nan"])
def test_a_step_that_is_not_positive_is_refused_naming_it(recording, tmp_path, every, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["estimate", str(recording), "--every", every, "-o", str(tmp_path / "f.h5")])
    assert exit_.value.code == 2
    assert f"argument --every: expected a finite value > 0, got {every}" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("content, message", [
    ("0.06\n0.2\n", "t0=0.2 s (time 2 of 2) has its window (0.15, 0.205] s outside"),
    ("0.01\n", "t0=0.01 s (time 1 of 1)"),
    ("0.06\nlater\n", "line 2: expected one time in s, got 'later'"),
    ("0.08\n0.06\n", "reference times must increase, got t0=0.08 s then t0=0.06 s"),
    ("# nothing\n", "lists no time"),
])
def test_bad_times_are_refused_naming_the_value(recording, tmp_path, content, message, capsys):
    times = tmp_path / "times.txt"
    times.write_text(content)
    assert main(["estimate", str(recording), "--times", str(times), "-o", str(tmp_path / "f.h5")]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["times.txt"]


def test_times_outside_name_the_range_t0_must_lie_in(recording, tmp_path, capsys):
    times = tmp_path / "times.txt"
    times.write_text("0.2\n")
    assert main(["estimate", str(recording), "--times", str(times), "-o", str(tmp_path / "f.h5")]) == 2
    assert "the recording spans 0 .. 0.12 s, so with tau=0.05 s and dt=0.005 s t0 must lie in 0.05 .. 0.115 s" \
           in capsys.readouterr().err


def test_an_unreadable_times_file_is_one_line_naming_it(recording, tmp_path, capsys):
    missing = tmp_path / "missing.txt"
    assert main(["estimate", str(recording), "--times", str(missing), "-o", str(tmp_path / "f.h5")]) == 2
    assert f"cannot read --times {missing}: No such file or directory" in capsys.readouterr().err


def test_a_grid_outside_the_recording_is_refused(recording, tmp_path, capsys):
    assert main(["estimate", str(recording), "--every", "0.01", "--start", "0.5", "--end", "0.6",
                 "-o", str(tmp_path / "f.h5")]) == 2
    assert "no window fits" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("args, message", [
    (["--every", "0.01", "-o", "f.npz"], "unknown suffix '.npz'; expected one of .h5, .hdf5"),
    (["--every", "0.01", "-o", "f.h5", "--png", "f.png"], "--png f.png writes one picture of one window"),
    (["--t0", "0.06", "-o", "f.npz", "--png-dir", "png"], "--png-dir png applies to flow sequences"),
    (["--t0", "0.06", "-o", "f.npz", "--workers", "2"], "--workers 2 applies to flow sequences"),
    (["--times", "t.txt", "-o", "f.h5", "--start", "0.06"], "--start 0.06 applies to --every"),
])
def test_options_of_the_other_mode_are_refused(recording, tmp_path, monkeypatch, args, message, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "t.txt").write_text("0.06\n")
    assert main(["estimate", str(recording), *args]) == 2
    assert message in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.txt"]


def test_t0_and_every_are_exclusive(recording, tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["estimate", str(recording), "--t0", "0.06", "--every", "0.01", "-o", str(tmp_path / "f.h5")])
    assert "not allowed with argument" in capsys.readouterr().err


def test_a_failure_mid_way_leaves_neither_the_sequence_nor_its_pictures(recording, tmp_path, monkeypatch, capsys):
    import tsmsim.io.flow

    written = []
    original = tsmsim.io.flow.write_dsec_png

    def fail_on_the_third(path, flow, valid):
        if len(written) == 2:
            raise ValueError("disk full (simulated)")
        written.append(original(path, flow, valid))
        return written[-1]

    monkeypatch.setattr(tsmsim.io.flow, "write_dsec_png", fail_on_the_third)
    assert main(["estimate", str(recording), "--every", "0.01", "-o", str(tmp_path / "f.h5"),
                 "--png-dir", str(tmp_path / "png")]) == 2
    assert "disk full (simulated)" in capsys.readouterr().err
    assert len(written) == 2 and not list(tmp_path.iterdir())


def test_a_png_folder_of_an_earlier_run_needs_force(sequence_file, recording, tmp_path, capsys):
    folder = tmp_path / "png"
    folder.mkdir()
    for k in range(9):  # an earlier, longer run
        (folder / f"{k:06d}.png").write_bytes(b"old")
    args = ["estimate", str(recording), "--every", "0.02", "-o", str(tmp_path / "f.h5"), "--png-dir", str(folder)]
    assert main(args) == 2
    assert "already holds 9 flow PNGs such as 000000.png; use --force" in capsys.readouterr().err
    assert main(args + ["--force"]) == 0
    assert sorted(p.name for p in folder.iterdir()) == [f"{k:06d}.png" for k in range(4)]
    assert (folder / "000000.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
