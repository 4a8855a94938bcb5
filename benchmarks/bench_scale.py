"""How ``tsmsim simulate`` scales: wall time, peak memory and the split by stage.

Run: ``.venv/bin/python benchmarks/bench_scale.py`` (all rows, several
minutes) or ``--quick`` (the 1 s rows only). Each row runs in a fresh
process (so its peak RSS is its own) and simulates into an HDF5 file with
ground truth at the default 100 Hz (``GT_PERIOD``), as ``tsmsim simulate``
does, then prints the run's wall time, peak RSS, real-time factor (simulated
seconds per wall second), events and renders, and the wall seconds of each
stage (:data:`tsmsim.simulate.STAGES`).

Scenes:

- ``pan``: the scale issue's run, a low-contrast checkerboard panning at
  (20, 5) px/s (``benchmarks/scenes/pan_640x480_60s.toml``), at 1, 10 and
  60 s and at 346 x 260, 640 x 480 and 1280 x 720;
- ``brick``: the catalogue's brick photo at 640 x 480 moving (400, 200) px/s,
  1 s: the textured, fast case.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
PAN = HERE / "scenes" / "pan_640x480_60s.toml"

_CHILD = r"""
import json, resource, sys
from tsmsim.scene import scene_from_dict
from tsmsim.simulate import simulate_to_file
spec = json.loads(sys.argv[1])
scene = scene_from_dict(spec["scene"])
summary = simulate_to_file(scene, spec["output"], t_end=spec["duration"])
peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps({"events": summary.n_events, "renders": summary.n_renders, "wall": summary.total_seconds,
                  "rtf": summary.real_time_factor, "peak_mb": peak_mb, "stages": summary.stage_seconds,
                  "gt_maps": summary.n_velocity_maps + summary.n_displacement_maps}))
"""


def pan_scene(width: int, height: int) -> dict:
    import tomllib

    scene = tomllib.loads(PAN.read_text())
    scene["camera"] = {"width": width, "height": height}
    return scene


def brick_scene(width: int, height: int) -> dict:
    return {"name": "brick_fast", "duration": 1.0, "camera": {"width": width, "height": height},
            "background": {"border": "reflect", "texture": {"kind": "photo", "name": "brick"},
                           "motion": {"kind": "affine", "velocity": [400.0, 200.0]}}}


def run_row(label: str, scene: dict, duration: float, folder: Path) -> dict:
    spec = {"scene": scene, "duration": duration, "output": str(folder / f"{label}.h5")}
    done = subprocess.run([sys.executable, "-c", _CHILD, json.dumps(spec)], capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(f"{label} failed:\n{done.stderr}")
    row = json.loads(done.stdout.splitlines()[-1])
    row["size_mb"] = Path(spec["output"]).stat().st_size / 1e6
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="only the 1 s rows")
    args = parser.parse_args()
    rows = [("pan 346x260", pan_scene(346, 260), 1.0), ("pan 640x480", pan_scene(640, 480), 1.0),
            ("pan 1280x720", pan_scene(1280, 720), 1.0), ("brick 640x480 fast", brick_scene(640, 480), 1.0)]
    if not args.quick:
        rows += [("pan 640x480", pan_scene(640, 480), 10.0), ("pan 640x480", pan_scene(640, 480), 60.0),
                 ("pan 346x260", pan_scene(346, 260), 10.0), ("pan 1280x720", pan_scene(1280, 720), 10.0)]
    print(f"{'run':22s} {'sim s':>6s} {'wall s':>7s} {'RTF':>6s} {'peak MB':>8s} {'events':>11s} {'renders':>8s} "
          f"{'GT maps':>8s} {'file MB':>8s}  stages (wall s)")
    with tempfile.TemporaryDirectory() as tmp:
        for label, scene, duration in rows:
            r = run_row(label.replace(" ", "_"), scene, duration, Path(tmp))
            stages = " ".join(f"{k}={v:.2f}" for k, v in r["stages"].items())
            print(f"{label:22s} {duration:6.0f} {r['wall']:7.2f} {r['rtf']:6.2f} {r['peak_mb']:8.0f} "
                  f"{r['events']:11,d} {r['renders']:8d} {r['gt_maps']:8d} {r['size_mb']:8.1f}  {stages}", flush=True)
            Path(tmp, f"{label.replace(' ', '_')}.h5").unlink()


if __name__ == "__main__":
    main()
