"""Both catalogue mesh scenes through the CLI from the catalogue: simulate, estimate, evaluate (renders for real)."""

import numpy as np
import pytest

from tsmsim.cli import main
from tsmsim.stored import stored_scene
from tsmsim.scene.mesh import MeshScene


@pytest.mark.parametrize("name", ["boxes_depth", "rotating_object"])
def test_mesh_scene_simulates_estimates_and_evaluates(name, tmp_path, capsys):
    events, flow = tmp_path / f"{name}.h5", tmp_path / f"{name}.npz"
    assert main(["simulate", name, "-o", str(events), "--duration", "0.025"]) == 0
    assert isinstance(stored_scene(events), MeshScene)  # the file describes itself: the mesh scene comes back
    assert main(["estimate", str(events), "--t0", "0.015", "--tau", "0.01", "--dt", "0.005", "-o", str(flow)]) == 0
    capsys.readouterr()
    assert main(["evaluate", str(flow), str(events)]) == 0
    out = capsys.readouterr().out
    row = next(line for line in out.splitlines() if line.startswith("surface_matching"))
    aee, pixels = float(row.split()[1]), int(row.split()[-1])
    assert pixels > 1000 and np.isfinite(aee) and aee < 1.0  # measured ~0.1-0.2 px per dt


@pytest.mark.thorough
@pytest.mark.parametrize("method", ["surface_matching", "variance", "reconstruction"])
def test_every_method_runs_on_boxes_depth(method, tmp_path, capsys):
    events, flow = tmp_path / "b.h5", tmp_path / "b.npz"
    assert main(["simulate", "boxes_depth", "-o", str(events), "--duration", "0.06"]) == 0
    assert main(["estimate", str(events), "--t0", "0.05", "--method", method, "-o", str(flow)]) == 0
    assert main(["evaluate", str(flow), str(events)]) == 0
