"""``tsmsim report``: it writes its own files and no others, quotes its command, refuses in one line."""

from __future__ import annotations

import argparse

import pytest

from tsmsim.cli import build_parser, main

TINY_TOML = """\
name = "tiny_rectangle"
duration = 0.06
[camera]
width = 48
height = 36
[background]
texture = { kind = "uniform", width = 60, height = 50, value = 0.2 }
[[foreground]]
origin = [8.0, 8.0]
texture = { kind = "uniform", width = 14, height = 10, value = 0.8 }
motion = { kind = "affine", velocity = [200.0, -100.0] }
"""
"""A 48 x 36 px frame with a bright rectangle moving (1, -0.5) px per 5 ms."""

SMALL = ["--noise", "none", "--methods", "surface_matching", "--landscape-scenes"]


pytestmark = pytest.mark.usefixtures("one_numba_thread")


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    path = tmp_path_factory.mktemp("scenes") / "tiny.toml"
    path.write_text(TINY_TOML, encoding="utf-8")
    return path


def test_every_option_help_states_its_default(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["report", "--help"])
    assert exit_.value.code == 0 and "usage: tsmsim report" in capsys.readouterr().out
    verb = build_parser()._subparsers._group_actions[0].choices["report"]
    for action in verb._actions:
        if action.option_strings and not isinstance(action, (argparse._HelpAction, argparse._StoreTrueAction)):
            assert "default" in (action.help or ""), action.option_strings


def test_it_writes_its_files_quotes_its_command_and_refuses_to_overwrite(tmp_path, scene, capsys):
    out = tmp_path / "docs"
    out.mkdir()
    (out / "findings.md").write_text("hand-written\n", encoding="utf-8")
    args = ["report", "-o", str(out), "--scenes", str(scene), *SMALL, "--flow-scenes", "tiny_rectangle"]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "wrote" in printed and "[measured]" in printed
    names = {p.name for p in out.iterdir()} | {p.name for p in (out / "images").iterdir()}
    assert names == {"findings.md", "images", "results.md", "comparison.md", "report.json", "flow_tiny_rectangle.png"}
    results = (out / "results.md").read_text(encoding="utf-8")
    assert (f"`tsmsim report -o {out} --scenes {scene} --noise none --methods surface_matching --landscape-scenes "
            "--flow-scenes tiny_rectangle`") in results
    before = (out / "results.md").stat().st_mtime_ns

    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "exists; pass --force to overwrite" in err
    assert (out / "results.md").stat().st_mtime_ns == before

    for name in ("results.md", "comparison.md", "report.json"):
        (out / name).unlink()  # one left-over figure is enough to refuse
    assert main(args) == 2 and "flow_tiny_rectangle.png exists" in capsys.readouterr().err

    assert main([*args, "--force", "--workers", "2"]) == 0  # where it runs is not part of the quoted command
    assert (out / "findings.md").read_text(encoding="utf-8") == "hand-written\n"
    assert "--flow-scenes tiny_rectangle --force`" in (out / "results.md").read_text(encoding="utf-8")


@pytest.mark.parametrize("extra, message", [
    (["--flow-scenes", "brick"], "flow scenes brick are not among the report's scenes"),
    (["--landscape-scenes", "no_such_scene"], "no catalogue scene of that name"),
    (["--methods", "no_such_method"], "unknown method"),
])
def test_bad_input_ends_in_one_line_and_writes_nothing(tmp_path, scene, capsys, extra, message):
    out = tmp_path / "out"
    assert main(["report", "-o", str(out), "--scenes", str(scene), *SMALL, *extra]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not out.exists() or not any(out.rglob("*.md"))
