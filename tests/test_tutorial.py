"""docs/tutorial.md runs as written, in one fresh folder and in order: its shell commands, then each
Python block. (Its ``text`` block is the Quick start's ``make test``, which CI runs itself.)"""

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TEXT = (ROOT / "docs" / "tutorial.md").read_text(encoding="utf-8")


def _blocks() -> list[tuple[str, str]]:
    return re.findall(r"```(sh|python)\n(.*?)```", TEXT, flags=re.S)


def _run_command(line: str, folder: Path) -> subprocess.CompletedProcess:
    command = line.split("#", 1)[0].split()
    assert command[0] == ".venv/bin/tsmsim", line
    return subprocess.run([sys.executable, "-c", "from tsmsim.cli import run; run()", *command[1:]],
                          cwd=folder, capture_output=True, text=True, timeout=600)


@pytest.mark.thorough
def test_the_tutorial_runs_in_order(tmp_path):
    outputs = []
    for language, code in _blocks():
        if language == "sh":
            for line in code.strip().splitlines():
                done = _run_command(line, tmp_path)
                assert done.returncode == 0, f"{line}\n{done.stderr}"
                outputs.append(done.stdout)
        else:
            done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True,
                                  timeout=600)
            assert done.returncode == 0, f"{code}\n{done.stderr}"
            outputs.append(done.stdout)
    assert {"brick.h5", "brick.png", "flow.npz", "flow.png"} <= {p.name for p in tmp_path.iterdir()}
    assert (tmp_path / "landscape" / "landscape_brick.png").stat().st_size > 10_000
    minima, _, evaluation, check = outputs[-4:]
    assert "variance: minimum at (1.0, 0.0)" in minima and "surface_matching: minimum at (1.0, 0.0)" in minima
    assert "AEE" in evaluation
    assert "passed all 10 properties" in check
    failed = ast.literal_eval(check.strip().splitlines()[-1])  # the list of failing laws printed last
    assert {"accuracy", "scale", "dt_law"} <= set(failed)
