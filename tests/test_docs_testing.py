"""docs/testing.md runs as written: its test file passes, its failure example prints the report shown,
its pytest file with the plugin's fixtures and the strategies passes under pytest, and its table of
laws gives the defaults. (Its ```sh blocks are install lines, not run.)

The blocks run in this process, not in a fresh interpreter as tests/test_readme.py runs the README's:
that way they share the check's cached scenes with tests/test_testing_check.py.
"""

import re
import subprocess
import sys
from pathlib import Path

import pytest

from tsmsim.testing.check import DEFAULT_BOUNDS, PROPERTIES

ROOT = Path(__file__).resolve().parents[1]
TEXT = (ROOT / "docs" / "testing.md").read_text(encoding="utf-8")


def _blocks(language: str) -> list[str]:
    return re.findall(rf"```{language}\n(.*?)```", TEXT, flags=re.S)


def _python_blocks() -> tuple[str, str, str]:
    """The test file (it starts with its name as a comment), the failure example, the pytest file."""
    test_file, example, pytest_file = _blocks("python")
    assert test_file.startswith("# test_my_flow.py\n")
    assert pytest_file.startswith("# test_my_flow_laws.py\n")
    return test_file, example, pytest_file


def _columns(report: str) -> list[list[str]]:
    """The report without its figures: the verdict, each row's law, status and case, the failing scenes."""
    lines = report.strip().splitlines()
    rows = [fields[:4] if fields[1] == "FAIL" else fields[:3]
            for fields in (line.split() for line in lines) if fields[0] in PROPERTIES]
    scenes = [line.split() for line in lines if line.startswith("  ")]
    return [lines[0].split()] + rows + scenes


def _run(code: str, name: str) -> dict:
    namespace = {"__name__": name}
    exec(compile(code, name, "exec"), namespace)
    return namespace


def test_the_test_file_passes():
    test_file, _, _ = _python_blocks()
    tests = {name: f for name, f in _run(test_file, "test_my_flow.py").items() if name.startswith("test_")}
    assert list(tests) == ["test_my_flow_keeps_the_laws"]
    tests["test_my_flow_keeps_the_laws"]()


def test_the_failure_example_prints_the_report_shown(capsys):
    _, example, _ = _python_blocks()
    (shown,) = _blocks("text")
    _run(example, "failure_example")
    assert _columns(capsys.readouterr().out) == _columns(shown)
    assert "FAIL" in shown and "failing scenes:" in shown


def test_the_table_of_laws_gives_the_default_bounds():
    rows = re.findall(r"^\| `(\w+)` \| .* \| (>=|<=) ([\d.]+) \|$", TEXT, flags=re.M)
    assert [name for name, _, _ in rows] == list(PROPERTIES)
    for name, compare, bound in rows:
        assert float(bound) == DEFAULT_BOUNDS[name], name
        assert compare == (">=" if name == "coverage" else "<="), name


@pytest.mark.thorough
def test_the_pytest_file_passes_with_the_plugins_fixtures(tmp_path):
    # A fresh pytest in a folder of its own: the plugin comes from the entry point, not from this suite.
    _, _, pytest_file = _python_blocks()
    (tmp_path / "test_my_flow_laws.py").write_text(pytest_file, encoding="utf-8")
    run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--tsmsim-profile", "ci",
                          "test_my_flow_laws.py"], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "3 passed" in run.stdout
