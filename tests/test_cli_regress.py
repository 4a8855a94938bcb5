"""``tsmsim regress``: record writes a baseline once, check exits 0 (passed), 1 (worse) or 2 (refused input)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from test_experiments_regression import tiny_scene
from tsmsim.cli import build_parser, main
from tsmsim.cli.regress import EXIT_FAILED


@pytest.fixture(scope="module")
def baseline(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("regress")
    path = folder / "tiny.json"
    scene = tiny_scene(folder)
    assert main(["regress", "record", str(path), "--scenes", scene, "--methods", "surface_matching", "variance"]) == 0
    return path


def _verbs() -> dict[str, argparse.ArgumentParser]:
    regress = build_parser()._subparsers._group_actions[0].choices["regress"]
    return regress._subparsers._group_actions[0].choices


@pytest.mark.parametrize("verb", ["record", "check"])
def test_every_option_help_states_its_default(verb, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["regress", verb, "--help"])
    assert exit_.value.code == 0 and f"usage: tsmsim regress {verb}" in capsys.readouterr().out
    for action in _verbs()[verb]._actions:
        if action.option_strings and not isinstance(action, (argparse._HelpAction, argparse._StoreTrueAction)):
            assert "default" in (action.help or ""), action.option_strings


def test_record_writes_the_spec_and_check_passes(baseline, capsys):
    data = json.loads(baseline.read_text(encoding="utf-8"))
    assert data["spec"]["methods"] == ["surface_matching", "variance"] and len(data["rows"]) == 2
    capsys.readouterr()
    assert main(["regress", "check", str(baseline)]) == 0
    out = capsys.readouterr().out
    assert "no metric moved beyond its tolerance" in out and out.splitlines()[-1] == "passed"


def test_check_fails_with_the_table_when_a_metric_got_worse(baseline, tmp_path, capsys):
    data = json.loads(baseline.read_text(encoding="utf-8"))
    data["rows"][1]["aee"] = max(0.0, data["rows"][1]["aee"] - 0.5)
    data["rows"][1]["outlier_pct_0_5px"] += 20.0  # the baseline worse than the run: better
    damaged = tmp_path / "damaged.json"
    damaged.write_text(json.dumps(data), encoding="utf-8")
    assert main(["regress", "check", str(damaged)]) == EXIT_FAILED
    out = capsys.readouterr().out
    assert "| tiny_rectangle | none | variance | aee |" in out and "| worse |" in out and "| better |" in out
    assert "FAILED: 1 metric worse" in out
    capsys.readouterr()
    assert main(["regress", "check", str(damaged), "--tolerance", "aee=1"]) == 0
    assert "please re-record the baseline: tsmsim regress record" in capsys.readouterr().out


@pytest.mark.parametrize("args, message", [
    (["regress", "record", "{baseline}", "--scenes", "rectangle"], "exists"),
    (["regress", "record", "{folder}/b.txt", "--scenes", "rectangle"], "unknown suffix"),
    (["regress", "record", "{folder}/b.json", "--methods", "nope"], "unknown method 'nope'"),
    (["regress", "check", "{baseline}", "--tolerance", "milliseconds=1"], "METRIC=ABSOLUTE"),
    (["regress", "check", "{future}"], "format version 99"),
    (["regress", "check", "{folder}/none.json"], "No such file"),
])
def test_refused_input_is_one_line_and_exit_2(baseline, args, message, capsys):
    future = baseline.with_name("future.json")
    future.write_text(json.dumps({**json.loads(baseline.read_text(encoding="utf-8")), "format_version": 99}),
                      encoding="utf-8")
    names = {"baseline": baseline, "folder": baseline.parent, "future": future}
    assert main([a.format(**names) for a in args]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1 and err.startswith("tsmsim regress: error:")
    assert not (baseline.parent / "b.json").exists()
