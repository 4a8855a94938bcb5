"""The README runs as written: the Use section's shell commands and Python example, and the test-kit example."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _section_blocks(heading: str, language: str) -> list[str]:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split(f"## {heading}\n", 1)[1].split("\n## ", 1)[0]
    return re.findall(rf"```{language}\n(.*?)```", section, flags=re.S)


def _use_section_blocks(language: str) -> list[str]:
    return _section_blocks("Use", language)


@pytest.mark.thorough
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


@pytest.mark.thorough
def test_the_python_example_runs_as_written():
    (example,) = _use_section_blocks("python")
    done = subprocess.run([sys.executable, "-c", example], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("(260, 346, 2)")


def test_the_test_kit_example_prints_a_passing_report(capsys):
    # In this process: the check's scenes are cached, shared with tests/test_testing_check.py.
    (example,) = _section_blocks("Test your own estimator", "python")
    exec(compile(example, "README example", "exec"), {"__name__": "readme_example"})
    report = capsys.readouterr().out
    assert report.startswith("check_estimator (dense estimator): passed all 10 properties"), report
