"""The command line: no lost files, one clear line for every bad input, help with units."""

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tsmsim.cli import build_parser, main
from tsmsim.io import FORMATS

VERBS = ["scenes", "simulate", "preview", "info", "estimate", "evaluate", "demo"]
REAL = Path(__file__).parent / "data" / "real"


def run_cli(*args, check_traceback=True, **kwargs) -> subprocess.CompletedProcess:
    """The installed command line in a fresh interpreter (the console script's own entry)."""
    done = subprocess.run([sys.executable, "-c", "from tsmsim.cli import run; run()", *map(str, args)],
                          capture_output=True, text=True, timeout=300, **kwargs)
    if check_traceback:
        assert "Traceback" not in done.stderr, done.stderr
    return done


@pytest.fixture(scope="module")
def rectangle_file(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("sim") / "rect.h5"
    assert main(["simulate", "rectangle", "-o", str(out), "--duration", "0.06"]) == 0
    return out


def _sub_parsers() -> dict[str, argparse.ArgumentParser]:
    return build_parser()._subparsers._group_actions[0].choices


@pytest.mark.parametrize("verb", VERBS)
def test_every_verb_has_help(verb, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([verb, "--help"])
    assert exit_.value.code == 0
    assert "usage: tsmsim " + verb in capsys.readouterr().out


def test_parser_lists_all_verbs():
    assert set(VERBS) <= set(_sub_parsers())


@pytest.mark.parametrize("verb", VERBS)
def test_every_option_help_states_its_default_or_that_it_is_required(verb):
    for action in _sub_parsers()[verb]._actions:
        if not action.option_strings or isinstance(action, (argparse._HelpAction, argparse._StoreTrueAction)):
            continue
        text = action.help or ""
        assert "default" in text or action.required, f"{verb} {action.option_strings[0]}: {text!r}"


@pytest.mark.parametrize("verb", ["info", "preview", "estimate"])
def test_event_file_arguments_list_every_readable_format(verb):
    text = _sub_parsers()[verb].format_help()
    assert all(suffix in text for suffix in FORMATS), text


def test_scenes_lists_the_catalogue(capsys):
    assert main(["scenes"]) == 0
    out = capsys.readouterr().out
    assert "rectangle" in out and "brick" in out


def test_unknown_scene_is_an_error_message_not_a_traceback(tmp_path, capsys):
    assert main(["simulate", "no_such_scene", "-o", str(tmp_path / "x.h5")]) == 2
    err = capsys.readouterr().err
    assert "no_such_scene" in err and "Traceback" not in err
    assert not list(tmp_path.iterdir())


def test_bad_scene_key_names_the_file_and_key(tmp_path, capsys):
    scene = tmp_path / "bad.toml"
    scene.write_text('duration = 0.1\n[camera]\nwidth = 10\nheight = 10\nfps = 3\n'
                     '[background]\ntexture = { kind = "uniform", width = 4, height = 4 }\n')
    assert main(["simulate", str(scene), "-o", str(tmp_path / "x.h5")]) == 2
    assert "bad.toml: camera.fps: unknown key" in capsys.readouterr().err


def test_negative_threshold_is_rejected_by_the_parser(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["simulate", "rectangle", "-o", str(tmp_path / "x.h5"), "--threshold", "-0.1"])
    assert exit_.value.code == 2
    assert "expected a finite value > 0, got -0.1" in capsys.readouterr().err


def test_info_and_preview_describe_a_simulated_file(rectangle_file, tmp_path, capsys):
    assert main(["info", str(rectangle_file)]) == 0
    text = capsys.readouterr().out
    assert "346 x 260" in text and "velocity maps" in text and "name 'rectangle'" in text
    png = tmp_path / "r.png"
    assert main(["preview", str(rectangle_file), "-o", str(png), "--t0", "0.02", "--dt", "0.005"]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# ------------------------------------------------------------------ no lost files
@pytest.mark.parametrize("flag", ["-o", "--png"])
def test_estimate_never_overwrites_its_input(rectangle_file, tmp_path, flag, capsys):
    before = rectangle_file.read_bytes()
    other = {"-o": ["--png", str(tmp_path / "f.png")], "--png": ["-o", str(tmp_path / "f.npz")]}[flag]
    args = ["estimate", str(rectangle_file), "--t0", "0.03", flag, str(rectangle_file), *other, "--force"]
    assert main(args) == 2
    assert str(rectangle_file) in capsys.readouterr().err
    assert rectangle_file.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_an_existing_output_needs_force(rectangle_file, tmp_path, capsys):
    flow = tmp_path / "flow.npz"
    flow.write_bytes(b"keep me")
    assert main(["estimate", str(rectangle_file), "--t0", "0.03", "-o", str(flow)]) == 2
    err = capsys.readouterr().err
    assert str(flow) in err and "--force" in err
    assert flow.read_bytes() == b"keep me"
    assert main(["estimate", str(rectangle_file), "--t0", "0.03", "-o", str(flow), "--force"]) == 0
    assert flow.read_bytes()[:2] == b"PK"


def test_simulate_refuses_an_existing_output_before_simulating(tmp_path, monkeypatch, capsys):
    import tsmsim.simulate

    def must_not_run(*args, **kwargs):
        raise AssertionError("simulated although the output was refused")

    monkeypatch.setattr(tsmsim.simulate, "simulate_to_file", must_not_run)
    existing = tmp_path / "x.h5"
    existing.write_bytes(b"old")
    assert main(["simulate", "rectangle", "-o", str(existing)]) == 2
    assert main(["simulate", "rectangle", "-o", str(tmp_path)]) == 2  # a folder
    err = capsys.readouterr().err
    assert f"{existing}" in err and f"{tmp_path}" in err and "Traceback" not in err
    assert existing.read_bytes() == b"old"


@pytest.mark.thorough
def test_demo_owns_its_folder_and_runs_twice(tmp_path, capsys):
    out = tmp_path / "demo"
    args = ["demo", "--output-dir", str(out)]
    assert main(args) == 0
    first = {p.name: p.read_bytes() for p in out.iterdir()}
    assert main(args) == 0
    second = {p.name: p.read_bytes() for p in out.iterdir()}
    assert first.keys() == second.keys() and first["rectangle_surface_matching.npz"] is not None
    assert first["rectangle.h5"] == second["rectangle.h5"]  # the same seed gives the same bytes
    text = capsys.readouterr().out
    assert "surface_matching" in text and "variance" in text


def test_demo_refuses_a_folder_it_does_not_own(tmp_path, capsys):
    (tmp_path / "thesis.tex").write_text("precious")
    assert main(["demo", "--output-dir", str(tmp_path)]) == 2
    assert "did not write" in capsys.readouterr().err
    assert [p.name for p in tmp_path.iterdir()] == ["thesis.tex"]


def test_demo_checks_its_window_before_simulating(tmp_path, capsys):
    assert main(["demo", "--output-dir", str(tmp_path / "d"), "--tau", "0.005", "--dt", "0.01"]) == 2
    assert "dt" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()
    assert main(["demo", "--output-dir", str(tmp_path / "d"), "--t0", "5"]) == 2
    assert "duration" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()


# ----------------------------------------------------------------- OS errors, one line
def test_an_unwritable_folder_is_one_line(tmp_path):
    done = run_cli("simulate", "rectangle", "-o", "/proc/tsmsim-cannot-write-here.h5")
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert "/proc/tsmsim-cannot-write-here.h5" in done.stderr


def test_a_scene_path_that_is_a_folder_is_one_line(tmp_path):
    done = run_cli("simulate", str(tmp_path), "-o", tmp_path / "x.h5")
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert str(tmp_path) in done.stderr


def test_a_closed_stdout_is_one_line_not_a_traceback(rectangle_file):
    reader = subprocess.Popen([sys.executable, "-c", "from tsmsim.cli import run; run()", "info",
                               str(rectangle_file)], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    reader.stdout.close()  # the reader goes away before the first line, like `| head` does
    err = reader.stderr.read().decode()
    assert reader.wait(timeout=120) != 0
    assert "Traceback" not in err and err.count("\n") == 1 and "broken pipe" in err


def test_sigterm_leaves_no_partial_file(tmp_path):
    out = tmp_path / "long.h5"
    child = subprocess.Popen([sys.executable, "-c", "from tsmsim.cli import run; run()", "simulate", "brick",
                              "-o", str(out), "--duration", "30", "--gt-period", "1"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while not list(tmp_path.glob(".*.partial")) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert list(tmp_path.glob(".*.partial")), "the run never started writing"
    child.send_signal(signal.SIGTERM)
    assert child.wait(timeout=60) == 128 + signal.SIGTERM
    assert list(tmp_path.iterdir()) == []


def test_a_zero_byte_file_is_one_line(tmp_path):
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    done = run_cli("info", empty)
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and str(empty) in done.stderr


# ---------------------------------------------------------------- windows and masks
def test_a_window_after_the_recording_is_an_error_with_its_span(rectangle_file, tmp_path, capsys):
    assert main(["estimate", str(rectangle_file), "--t0", "5", "-o", str(tmp_path / "f.npz")]) == 2
    err = capsys.readouterr().err
    assert "holds no events" in err and "spans 0.0" in err
    assert not list(tmp_path.iterdir())


def test_a_window_on_the_wrong_clock_names_the_recordings_span(tmp_path, capsys):
    assert main(["estimate", str(REAL / "evt2.raw"), "--t0", "0.05", "-o", str(tmp_path / "f.npz")]) == 2
    assert "spans 913." in capsys.readouterr().err


def test_evaluate_refuses_a_window_without_events(rectangle_file, tmp_path, capsys):
    from tsmsim.io.flow import FlowFile, write_flow

    flow = write_flow(tmp_path / "late.npz", FlowFile(np.zeros((260, 346, 2)), np.zeros((260, 346), bool),
                                                      5.0, 0.05, 0.005, "surface_matching", {}))
    assert main(["evaluate", str(flow), str(rectangle_file)]) == 2
    assert "holds no events" in capsys.readouterr().err


def test_evaluate_refuses_an_empty_mask(tmp_path, capsys):
    from tsmsim.events import Events
    from tsmsim.groundtruth import GroundTruth
    from tsmsim.io import write_events
    from tsmsim.io.flow import FlowFile, write_flow

    events = Events([1, 2], [1, 1], [0.01, 0.02], [1, -1], width=4, height=3)
    nowhere = GroundTruth([0.015], np.zeros((1, 3, 4, 2)), np.zeros((1, 3, 4), bool),
                          np.empty((0, 2)), np.zeros((0, 3, 4, 2)), np.zeros((0, 3, 4), bool))
    events_path = write_events(tmp_path / "e.npz", events, ground_truth=nowhere)
    flow = write_flow(tmp_path / "f.npz", FlowFile(np.zeros((3, 4, 2)), np.ones((3, 4), bool), 0.015, 0.01,
                                                   0.005, "variance", {}))
    assert main(["evaluate", str(flow), str(events_path)]) == 2
    assert "no pixel to score" in capsys.readouterr().err


def test_evaluate_prints_the_metrics_of_a_good_flow(rectangle_file, tmp_path, capsys):
    flow = tmp_path / "f.npz"
    assert main(["estimate", str(rectangle_file), "--t0", "0.05", "-o", str(flow), "--png",
                 str(tmp_path / "f.png")]) == 0
    assert main(["evaluate", str(flow), str(rectangle_file)]) == 0
    row = capsys.readouterr().out.strip().splitlines()[-1].split()
    assert row[0] == "surface_matching" and float(row[1]) < 0.2 and int(row[-1]) > 1000


# --------------------------------------------------------------------- info, lazily
def test_info_names_the_scene_not_a_layer(tmp_path, capsys):
    scene = tmp_path / "layered.toml"
    scene.write_text('duration = 0.02\n[camera]\nwidth = 32\nheight = 24\n'
                     '[background]\ntexture = { kind = "uniform", width = 8, height = 8 }\n'
                     '[[foreground]]\nname = "the square"\norigin = [10, 10]\n'
                     'texture = { kind = "uniform", width = 6, height = 6, value = 0.9 }\n'
                     'motion = { kind = "affine", velocity = [100.0, 0.0] }\n')
    out = tmp_path / "layered.h5"
    assert main(["simulate", str(scene), "-o", str(out)]) == 0
    capsys.readouterr()
    assert main(["info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "the square" not in text and "no name" in text


def _large_ground_truth_file(path: Path, n_maps: int, shape=(480, 640)) -> Path:
    """A tsmsim HDF5 file with ``n_maps`` velocity and displacement maps, built directly with h5py."""
    import h5py

    from tsmsim.events import Events
    from tsmsim.io import write_events

    write_events(path, Events([0, 5], [0, 7], [0.0, 0.01 * n_maps], [1, -1], width=shape[1], height=shape[0]))
    h, w = shape
    with h5py.File(path, "a") as f:
        g = f.create_group("flow")
        g["times"] = np.arange(n_maps) * 0.01
        g["intervals"] = np.stack([np.arange(n_maps) * 0.01, np.arange(n_maps) * 0.01 + 0.005], axis=1)
        for name, item, dtype in (("velocity", (h, w, 2), np.float32), ("displacement", (h, w, 2), np.float32),
                                  ("velocity_mask", (h, w), bool), ("displacement_mask", (h, w), bool)):
            d = g.create_dataset(name, shape=(n_maps, *item), dtype=dtype, chunks=(1, *item), compression="lzf")
            frame = np.ones(item, dtype)
            for k in range(n_maps):  # a constant frame compresses to almost nothing
                d[k] = frame * (k % 7) if dtype != bool else frame
    return path


@pytest.mark.thorough
def test_info_and_preview_read_the_ground_truth_one_map_at_a_time(tmp_path):
    # 600 maps of 640 x 480 (6 s at 100 Hz): 2.9 GB if read whole; 60 s in the thorough profile.
    n_maps = 6000 if os.environ.get("TSMSIM_HYPOTHESIS_PROFILE") == "thorough" else 600
    path = _large_ground_truth_file(tmp_path / "long.h5", n_maps)
    # VmHWM, not ru_maxrss: a child started from a large process inherits its parent's ru_maxrss.
    probe = ("import re, sys\nfrom tsmsim.cli import main\n"
             "status = main(['info', sys.argv[1]]) or main(['preview', sys.argv[1], '-o', sys.argv[2]])\n"
             "hwm = re.search(r'VmHWM:\\s+(\\d+) kB', open('/proc/self/status').read())\n"
             "print('peak', int(hwm.group(1)) // 1024, file=sys.stderr)\n"
             "sys.exit(status)\n")
    png = tmp_path / "long.png"
    done = subprocess.run([sys.executable, "-c", probe, str(path), str(png)], capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr
    assert f"{n_maps} velocity maps" in done.stdout and "speed 0.0 .. 8.5 px/s" in done.stdout
    peak_mb = int(done.stderr.split("peak")[-1])
    assert peak_mb < 300, f"info and preview peaked at {peak_mb} MB"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# ------------------------------------------------------------ scenes with file textures
def test_a_file_texture_is_found_again_from_any_folder(tmp_path, monkeypatch, capsys):
    import cv2

    scenes, runs, elsewhere = (tmp_path / name for name in ("scenes", "runs", "elsewhere"))
    for folder in (scenes, runs, elsewhere):
        folder.mkdir()
    texture = (np.indices((40, 40)).sum(axis=0) % 16 < 8).astype(np.uint8) * 200 + 20
    assert cv2.imwrite(str(scenes / "stripes.png"), texture)
    (scenes / "own.toml").write_text(
        'duration = 0.04\n[camera]\nwidth = 64\nheight = 48\n'
        '[background]\ntexture = { kind = "uniform", width = 8, height = 8, value = 0.3 }\n'
        '[[foreground]]\norigin = [12, 8]\ntexture = { kind = "file", path = "stripes.png" }\n'
        'motion = { kind = "affine", velocity = [200.0, 100.0] }\n')
    events = runs / "own.h5"
    monkeypatch.chdir(scenes)
    assert main(["simulate", "own.toml", "-o", str(events)]) == 0
    monkeypatch.chdir(elsewhere)  # neither the scene's folder nor the event file's
    assert main(["preview", str(events), "-o", "own.png"]) == 0
    assert main(["estimate", str(events), "--t0", "0.02", "--tau", "0.015", "-o", "flow.npz"]) == 0
    assert main(["evaluate", "flow.npz", str(events)]) == 0
    assert "from the stored scene" in capsys.readouterr().out
    (scenes / "stripes.png").rename(runs / "stripes.png")  # moved beside the event file: found there
    assert main(["evaluate", "flow.npz", str(events)]) == 0
    cv2.imwrite(str(runs / "stripes.png"), 255 - texture)  # edited: the hash no longer matches
    capsys.readouterr()
    assert main(["evaluate", "flow.npz", str(events)]) == 2
    err = capsys.readouterr().err
    assert "stripes.png" in err and "sha256" in err.lower()


def test_the_realistic_sensor_preset_is_the_library_preset_and_flags_win(tmp_path):
    from tsmsim.cli.simulation import add_simulation_options, sensor_and_sampling
    from tsmsim.sensor import SensorConfig

    parser = argparse.ArgumentParser()
    add_simulation_options(parser)
    assert sensor_and_sampling(parser.parse_args([]))[0] == SensorConfig()
    assert sensor_and_sampling(parser.parse_args(["--sensor", "realistic"]))[0] == SensorConfig.realistic()
    mixed = sensor_and_sampling(parser.parse_args(["--sensor", "realistic", "--shot-noise-rate", "0"]))[0]
    assert mixed.shot_noise_rate == 0.0 and mixed.threshold_mismatch == SensorConfig.realistic().threshold_mismatch
    out = tmp_path / "noisy.h5"
    assert main(["simulate", "rectangle", "-o", str(out), "--duration", "0.01", "--sensor", "realistic"]) == 0
    from tsmsim.io import read_metadata

    assert read_metadata(out)["sensor"]["shot_noise_rate"] == 1.0


def test_estimate_takes_a_surface_variant_for_surface_matching_only(rectangle_file, tmp_path, capsys):
    from estimator import DEFAULT_DENSE_VARIANT
    from tsmsim.io.flow import read_flow

    paper, default = tmp_path / "paper.npz", tmp_path / "default.npz"
    assert main(["estimate", str(rectangle_file), "--t0", "0.05", "--variant", "paper", "-o", str(paper)]) == 0
    assert main(["estimate", str(rectangle_file), "--t0", "0.05", "-o", str(default)]) == 0
    assert read_flow(paper).info["variant"] == "paper"
    assert read_flow(default).info["variant"] == DEFAULT_DENSE_VARIANT != "paper"
    assert main(["estimate", str(rectangle_file), "--t0", "0.05", "--method", "variance", "--variant", "paper",
                 "-o", str(tmp_path / "v.npz")]) == 2
    assert "surface_matching only" in capsys.readouterr().err
