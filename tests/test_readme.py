"""The README's Use section runs as written: its shell commands and its Python example."""

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _use_section_blocks(language: str) -> list[str]:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("## Use", 1)[1].split("\n## ", 1)[0]
    return re.findall(rf"```{language}\n(.*?)```", section, flags=re.S)


def test_the_use_commands_run_as_written(tmp_path):
    (commands,) = _use_section_blocks("sh")
    for line in commands.strip().splitlines():
        command = line.split("#", 1)[0].split()
        assert command[0] == ".venv/bin/tsmsim", line
        done = subprocess.run([sys.executable, "-c", "from tsmsim.cli import run; run()", *command[1:]],
                              cwd=tmp_path, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, f"{line}\n{done.stderr}"
    assert {"brick.h5", "brick.png", "flow.npz", "flow.png"} <= {p.name for p in tmp_path.iterdir()}
    assert "AEE" in done.stdout


def test_the_python_example_runs_as_written():
    (example,) = _use_section_blocks("python")
    done = subprocess.run([sys.executable, "-c", example], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("(260, 346, 2)")
