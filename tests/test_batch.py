"""``tsmsim batch``: sweeps validated like scenes, runs named and written by their parameters alone, resumed
after any kill, the same bytes in this process, on local workers and on a Dask cluster."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import distributed
import pytest

from tsmsim.batch import (
    MANIFEST,
    SweepError,
    finished_runs,
    load_sweep,
    read_manifest,
    run_sweep,
    sweep_from_dict,
)
from tsmsim.cli import main
from tsmsim.io import describe_events, read_events, read_metadata, read_scene_toml
from tsmsim.io._atomic import TEMP_SUFFIX
from tsmsim.scene import SceneError
from tsmsim.sensor import SensorConfig

pytestmark = pytest.mark.usefixtures("one_numba_thread")

TINY = """\
[sweep]
name = "tiny"
duration = 0.03

[sweep.axes]
scene = ["brick", "checkerboard"]
camera = [{ width = 64, height = 48 }]
sensor = ["ideal", "realistic"]
seed = [0, 1]
"""
"""8 runs of 30 ms on a 64 x 48 sensor."""

LONG = """\
[sweep]
name = "long"
duration = 0.1

[sweep.axes]
scene = ["brick", "checkerboard"]
camera = [{ width = 160, height = 120 }]
seed = [0, 1]
"""
"""4 runs of 100 ms on a 160 x 120 sensor (about a second each): long enough to be killed mid-run."""

CLI = [sys.executable, "-c", "from tsmsim.cli import run; run()"]


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def write_sweep(folder: Path, text: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "sweep.toml"
    path.write_text(text, encoding="utf-8")
    return path


def digests(folder: Path) -> dict[str, str]:
    """SHA-256 of every output file in ``folder``, by name."""
    return {path.name: sha256(path) for path in sorted(folder.glob("*.h5"))}


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """The tiny sweep, run once in this process: ``(sweep file, output folder, digests)``."""
    root = tmp_path_factory.mktemp("tiny")
    path = write_sweep(root, TINY)
    summary = run_sweep(load_sweep(path), root / "out", workers=1)
    assert (summary.n_done, summary.n_skipped) == (8, 0)
    return path, root / "out", digests(root / "out")


def sweep(axes=None, runs=None, **settings):
    top = {**settings, **({"axes": axes} if axes is not None else {}), **({"runs": runs} if runs is not None else {})}
    if runs is not None:
        top.setdefault("mode", "list")
    return sweep_from_dict({"sweep": top}, source="s.toml")


# -- the schema ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("data, message", [
    ({"sweeps": {}}, "s.toml: sweeps: unknown key (known keys here: sweep)"),
    ({"sweep": {"axes": {"scene": ["brick"]}, "colour": 1}},
     "s.toml: sweep.colour: unknown key (known keys here: name, mode, duration, gt_period, gt_dt, supersampling, "
     "axes, runs)"),
    ({"sweep": {"axes": {"scene": ["brick"], "seeds": [0]}}},
     "sweep.axes.seeds: unknown key (known keys here: scene, texture, motion, camera, sensor, seed)"),
    ({"sweep": {"mode": "grid", "axes": {"scene": ["brick"]}}},
     "sweep.mode: expected one of product, list, got 'grid'"),
    ({"sweep": {"axes": {"seed": [0]}}}, "sweep.axes.scene: required key is missing"),
    ({"sweep": {"axes": {"scene": []}}}, "sweep.axes.scene: expected a non-empty list of values, got []"),
    ({"sweep": {"axes": {"scene": "brick"}}}, "sweep.axes.scene: expected a non-empty list of values, got 'brick'"),
    ({"sweep": {"axes": {"scene": ["brick"]}, "runs": [{"scene": "brick"}]}},
     'no [[sweep.runs]] with mode = "product"'),
    ({"sweep": {"mode": "list", "runs": [{"scene": "brick", "sede": 1}]}},
     "sweep.runs[0].sede: unknown key (known keys here: scene, texture, motion, camera, sensor, seed)"),
    ({"sweep": {"mode": "list", "runs": [{"seed": 1}]}}, "sweep.runs[0].scene: required key is missing"),
    ({"sweep": {"mode": "list", "runs": [{"scene": "brick"}, {"scene": "brick", "seed": 0}]}},
     "sweep.runs[1]: the same run as sweep.runs[0]"),
    ({"sweep": {"duration": -1, "axes": {"scene": ["brick"]}}}, "sweep.duration: expected a number > 0, got -1"),
    ({"sweep": {"supersampling": 1.5, "axes": {"scene": ["brick"]}}},
     "sweep.supersampling: expected an integer, finite, got 1.5"),
    ({"sweep": {"axes": {"scene": ["brick"], "seed": [-1]}}}, "sweep.axes.seed[0]: expected an integer >= 0, got -1"),
    ({"sweep": {"axes": {"scene": ["no_such_scene"]}}}, "sweep.axes.scene[0]: 'no_such_scene': no catalogue scene"),
    ({"sweep": {"axes": {"scene": ["missing.toml"]}}}, "sweep.axes.scene[0]: no such scene file"),
    ({"sweep": {"axes": {"scene": ["brick"], "sensor": ["noisy"]}}},
     "sweep.axes.sensor[0]: expected a preset (ideal, realistic) or a table of SensorConfig fields, got 'noisy'"),
    ({"sweep": {"axes": {"scene": ["brick"], "sensor": [{"shot_noise": 1.0}]}}},
     "sweep.axes.sensor[0].shot_noise: unknown key (known keys here: preset, contrast_threshold_pos"),
    ({"sweep": {"axes": {"scene": ["brick"], "sensor": [{"leak_rate": -1.0}]}}},
     "sweep.axes.sensor[0]: SensorConfig.leak_rate must be >= 0, got -1.0"),
    ({"sweep": {"axes": {"scene": ["brick"], "camera": [{"width": 64, "depth": 3}]}}},
     "sweep.axes.camera[0].depth: unknown key (known keys here: width, height, focal, cx, cy)"),
    ({"sweep": {"axes": {"scene": ["brick"], "texture": [{"layer0": {"kind": "photo"}}]}}},
     "sweep.axes.texture[0].layer0: expected a layer key: background or \"foreground[N]\""),
    ({"sweep": {"axes": {"scene": ["brick"], "motion": [{"foreground[0]": {"kind": "static"}}]}}},
     "sweep.axes.motion[0].foreground[0]: the scene has no such layer (its layers: background)"),
])
def test_a_bad_sweep_names_the_key_and_what_was_expected(data, message):
    with pytest.raises(SweepError) as err:
        sweep_from_dict(data, source="s.toml")
    assert message in str(err.value)


def test_a_bad_override_is_refused_by_the_scene_loader_naming_the_sweep_key():
    with pytest.raises(SceneError, match=r"s\.toml: catalogue scene 'brick' with sweep\.axes\.texture\[0\]: "
                                         r"background\.texture\.kind: expected one of"):
        sweep(axes={"scene": ["brick"], "texture": [{"background": {"kind": "plaid"}}]})
    with pytest.raises(SceneError, match=r"sweep\.axes\.camera\[0\]: camera\.width: expected an integer >= 1"):
        sweep(axes={"scene": ["brick"], "camera": [{"width": 0}]})


def test_the_product_varies_the_last_axis_fastest_and_a_list_keeps_its_order():
    product = sweep(axes={"seed": [0, 1, 2], "scene": ["brick", "grass"], "sensor": ["ideal", "realistic"]})
    assert len(product.runs) == 12
    assert [(r.params["scene"], r.params["sensor"], r.seed) for r in product.runs[:4]] == [
        ("brick", "ideal", 0), ("brick", "ideal", 1), ("brick", "ideal", 2), ("brick", "realistic", 0)]
    listed = sweep(runs=[{"scene": "grass", "seed": 3}, {"scene": "brick", "sensor": "realistic"}])
    assert [(r.params["scene"], r.params["sensor"], r.seed) for r in listed.runs] == [
        ("grass", "ideal", 3), ("brick", "realistic", 0)]


def test_overrides_reach_the_scene_and_a_sensor_table_sets_fields_over_its_preset():
    (run,) = sweep(axes={"scene": ["objects"], "camera": [{"width": 64, "height": 48}],
                         "texture": [{"background": {"kind": "photo", "name": "gravel"}}],
                         "motion": [{"foreground[1]": {"kind": "affine", "velocity": [10.0, 0.0]}}],
                         "sensor": [{"preset": "realistic", "shot_noise_rate": 5.0}]}, duration=0.02).runs
    scene = run.scene()
    assert scene.shape == (48, 64) and scene.duration == 0.02
    assert scene.background.texture.name == "gravel"  # objects' own background is grass
    assert run.scene_data["foreground"][1]["motion"] == {"kind": "affine", "velocity": [10.0, 0.0]}
    assert run.scene_data["foreground"][0]["motion"]["velocity"] == [300.0, 100.0]  # untouched
    assert run.sensor == SensorConfig(threshold_mismatch=0.03, refractory_period=1e-4, leak_rate=0.1,
                                      shot_noise_rate=5.0)
    assert run.name.startswith("objects-custom-seed0-")


def test_names_come_from_the_parameters_alone(tmp_path):
    first = sweep(axes={"scene": ["brick"], "seed": [4], "sensor": ["realistic"]}, duration=0.05).runs[0]
    again = sweep_from_dict({"sweep": {"axes": {"sensor": ["realistic"], "seed": [4], "scene": ["brick"]},
                                       "duration": 0.05, "name": "other"}}, source=str(tmp_path / "x.toml"),
                            base_dir=tmp_path).runs[0]
    assert again.name == first.name
    assert first.name.startswith("brick-realistic-seed4-") and len(first.name.rsplit("-", 1)[1]) == 10
    others = {sweep(axes={"scene": ["brick"], "seed": [5], "sensor": ["realistic"]}, duration=0.05).runs[0].name,
              sweep(axes={"scene": ["brick"], "seed": [4], "sensor": ["realistic"]}, duration=0.06).runs[0].name,
              sweep(axes={"scene": ["brick"], "seed": [4], "sensor": ["realistic"]}, gt_period=0.02,
                    duration=0.05).runs[0].name}
    assert first.name not in others and len(others) == 3


def test_a_scene_file_is_found_beside_the_sweep_and_an_edit_to_it_runs_again(tmp_path):
    scene = tmp_path / "scenes" / "mine.toml"
    scene.parent.mkdir()
    scene.write_text('duration = 0.02\n[camera]\nwidth = 32\nheight = 24\n[background]\n'
                     'texture = { kind = "checkerboard", width = 64, height = 64, square = 4 }\n'
                     'motion = { kind = "affine", velocity = [100.0, 0.0] }\n', encoding="utf-8")
    path = write_sweep(tmp_path, '[sweep]\n[sweep.axes]\nscene = ["scenes/mine.toml"]\n')
    (run,) = load_sweep(path).runs
    assert run.scene_name == "mine" and run.name.startswith("mine-ideal-seed0-")
    assert run_sweep(load_sweep(path), tmp_path / "out", workers=1).n_done == 1
    assert finished_runs(load_sweep(path), tmp_path / "out") == {run.name}
    scene.write_text(scene.read_text(encoding="utf-8").replace("100.0", "150.0"), encoding="utf-8")
    assert finished_runs(load_sweep(path), tmp_path / "out") == set()


def test_the_example_of_the_docs_parses(capsys, tmp_path):
    example = Path(__file__).parent.parent / "docs" / "examples" / "sweep.toml"
    assert main(["batch", str(example), "-o", str(tmp_path / "out"), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "sweep pans: 32 runs, 0 finished, 32 to run (dry run: nothing simulated)" in out
    assert not (tmp_path / "out").exists()


# -- outputs, manifest, resuming -----------------------------------------------------------------------------


def test_the_same_run_gives_the_same_bytes(tiny, tmp_path):
    path, _, reference = tiny
    (run,) = [r for r in load_sweep(path).runs if r.params["sensor"] == "realistic"][:1]
    single = sweep_from_dict({"sweep": {"name": "tiny", "duration": 0.03, "mode": "list", "runs": [
        {k: v for k, v in run.params.items() if k in ("scene", "camera", "sensor", "seed")}]}})
    assert single.runs[0].name == run.name
    run_sweep(single, tmp_path, workers=1)
    assert sha256(tmp_path / run.file) == reference[run.file]


def test_the_manifest_lists_every_file_with_its_parameters_and_hash(tiny):
    path, out, reference = tiny
    manifest = json.loads((out / MANIFEST).read_text(encoding="utf-8"))
    assert manifest["format"] == "tsmsim-batch-manifest" and manifest["sweep"] == "tiny"
    runs = load_sweep(path).runs
    assert [r["name"] for r in manifest["runs"]] == [run.name for run in runs]
    for run, record in zip(runs, manifest["runs"]):
        file = out / record["file"]
        assert record["file"] == run.file and record["params"] == run.params and record["sha256"] == reference[run.file]
        assert record["bytes"] == file.stat().st_size
        summary = describe_events(file)
        assert record["n_events"] == summary.n_events > 0
        assert (record["t_start"], record["t_end"]) == (0.0, 0.03)
        assert record["n_renders"] > 1 and record["seconds"] > 0 and record["scene"] == run.params["scene"]
        assert record["sensor"]["shot_noise_rate"] == (1.0 if run.params["sensor"] == "realistic" else 0.0)
        assert (summary.width, summary.height) == (64, 48)
        assert read_metadata(file)["seed"] == run.seed
    assert read_scene_toml(out / manifest["runs"][0]["file"]).startswith("{")  # overrides: the table as JSON


def _stray_temporary(path: Path) -> Path:
    """A temporary file of ``path`` left by a writer that died without cleaning up, as a SIGKILL leaves it."""
    code = ("import os, sys; from tsmsim.io import AtomicTarget; t = AtomicTarget(sys.argv[1]); "
            "t.temp.write_bytes(b'half'); print(t.temp); sys.stdout.flush(); os._exit(0)")
    done = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, check=True)
    return Path(done.stdout.strip())


def test_resuming_redoes_only_the_missing_damaged_and_half_written_runs(tiny, tmp_path):
    path, out, reference = tiny
    folder = tmp_path / "out"
    shutil.copytree(out, folder)
    names = sorted(reference)
    deleted, truncated, unrecorded = names[0], names[3], names[5]
    (folder / deleted).unlink()
    data = (folder / truncated).read_bytes()
    (folder / truncated).write_bytes(data[:len(data) // 2])
    stray = _stray_temporary(folder / deleted)
    manifest = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
    manifest["runs"] = [r for r in manifest["runs"] if r["file"] != unrecorded]  # renamed, killed before recorded
    (folder / MANIFEST).write_text(json.dumps(manifest), encoding="utf-8")
    stamps = {name: (folder / name).stat().st_mtime_ns for name in names if name != deleted}
    assert stray.is_file() and stray.name.endswith(TEMP_SUFFIX)

    summary = run_sweep(load_sweep(path), folder, workers=1)
    assert (summary.n_done, summary.n_skipped, summary.n_runs) == (3, 5, 8)
    assert digests(folder) == reference
    assert not stray.exists() and not list(folder.glob(f".*{TEMP_SUFFIX}"))
    redone = {name for name, stamp in stamps.items() if (folder / name).stat().st_mtime_ns != stamp}
    assert redone == {truncated, unrecorded}
    assert {r["sha256"] for r in read_manifest(folder).values()} == set(reference.values())


@pytest.mark.thorough
def test_a_batch_killed_mid_run_finishes_with_the_bytes_of_a_clean_run(tmp_path):
    path = write_sweep(tmp_path, LONG)
    folder = tmp_path / "killed"
    child = subprocess.Popen([*CLI, "batch", str(path), "-o", str(folder), "--workers", "2"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    deadline = time.monotonic() + 120
    try:
        while not read_manifest_quietly(folder) and child.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        os.killpg(child.pid, signal.SIGKILL)  # the CLI and its workers, mid-run: no clean-up runs
        child.wait()
        wait_until_gone(child.pid)
    recorded = set(read_manifest(folder))
    assert 1 <= len(recorded) < 4, child.stderr.read().decode()
    summary = run_sweep(load_sweep(path), folder, workers=1)
    assert summary.n_skipped == len(recorded) and summary.n_done == 4 - len(recorded)
    assert finished_runs(load_sweep(path), folder) == {run.name for run in load_sweep(path).runs}
    for file in folder.glob("*.h5"):
        assert len(read_events(file)) == describe_events(file).n_events > 0
    assert not list(folder.glob(f".*{TEMP_SUFFIX}"))
    run_sweep(load_sweep(path), tmp_path / "clean", workers=1)
    assert digests(folder) == digests(tmp_path / "clean") and len(digests(folder)) == 4


def wait_until_gone(group: int, timeout: float = 30.0) -> None:
    """Wait until every process of ``group`` is reaped: the killed workers' temporaries count as a live writer's
    while their PIDs exist."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            os.killpg(group, 0)
        except ProcessLookupError:
            return
        time.sleep(0.05)
    raise AssertionError(f"process group {group} still exists {timeout:g} s after SIGKILL")


def read_manifest_quietly(folder: Path) -> dict:
    """The manifest's records, or none while the folder or the file is not there yet."""
    return read_manifest(folder) if folder.is_dir() else {}


@pytest.mark.thorough
def test_a_dask_cluster_writes_the_same_bytes(tiny, tmp_path, capsys):
    path, _, reference = tiny
    # With Dask's defaults (its sampling profiler on): the HDF5 writer places its chunks itself.
    with distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None) as cluster:
        assert main(["batch", str(path), "-o", str(tmp_path / "dask"), "--scheduler",
                     cluster.scheduler_address]) == 0
    assert "batch tiny: 8 runs done, 0 skipped" in capsys.readouterr().out
    assert digests(tmp_path / "dask") == reference


# -- the command line ----------------------------------------------------------------------------------------


def test_the_cli_lists_skips_and_summarises_in_one_line(tiny, capsys):
    path, out, _ = tiny
    assert main(["batch", str(path), "-o", str(out), "--dry-run"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 9 and all("finished" in line for line in lines[:8])
    assert lines[-1] == "sweep tiny: 8 runs, 8 finished, 0 to run (dry run: nothing simulated)"
    assert main(["batch", str(path), "-o", str(out), "--workers", "1"]) == 0
    (line,) = capsys.readouterr().out.splitlines()
    assert line.startswith("batch tiny: 0 runs done, 8 skipped (finished before) of 8; 0 events")


@pytest.mark.parametrize("setup, message", [
    ("file", "it is a file; expected a folder"),
    ("manifest", "manifest.json: not a tsmsim batch manifest"),
    ("sweep", "sweep.toml: not valid TOML"),
])
def test_bad_input_ends_in_one_line(tmp_path, capsys, setup, message):
    path = write_sweep(tmp_path, TINY if setup != "sweep" else "[sweep\n")
    out = tmp_path / "out"
    if setup == "file":
        out.write_text("", encoding="utf-8")
    elif setup == "manifest":
        out.mkdir()
        (out / MANIFEST).write_text('{"runs": 3}', encoding="utf-8")
    assert main(["batch", str(path), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
