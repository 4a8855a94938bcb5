"""The command line: help on every verb, clear errors, no tracebacks for bad input."""

import pytest

from tsmsim.cli import build_parser, main

VERBS = ["scenes", "simulate", "preview", "info", "estimate", "evaluate", "demo"]


@pytest.mark.parametrize("verb", VERBS)
def test_every_verb_has_help(verb, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([verb, "--help"])
    assert exit_.value.code == 0
    assert "usage: tsmsim " + verb in capsys.readouterr().out


def test_parser_lists_all_verbs():
    choices = build_parser()._subparsers._group_actions[0].choices
    assert set(VERBS) <= set(choices)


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
    err = capsys.readouterr().err
    assert "bad.toml: camera.fps: unknown key" in err


def test_negative_threshold_is_rejected_by_the_parser(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["simulate", "rectangle", "-o", str(tmp_path / "x.h5"), "--threshold", "-0.1"])
    assert exit_.value.code == 2
    assert "expected a value > 0, got -0.1" in capsys.readouterr().err


def test_info_and_preview_describe_a_simulated_file(tmp_path, capsys):
    out = tmp_path / "r.h5"
    assert main(["simulate", "rectangle", "-o", str(out), "--duration", "0.02"]) == 0
    assert main(["info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "346 x 260" in text and "velocity maps" in text
    png = tmp_path / "r.png"
    assert main(["preview", str(out), "-o", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_simulating_to_text_writes_events_only(tmp_path, capsys):
    from tsmsim.io import read_events

    out = tmp_path / "r.txt"
    assert main(["simulate", "rectangle", "-o", str(out), "--duration", "0.01"]) == 0
    assert "text files hold events only" in capsys.readouterr().out
    assert len(read_events(out)) > 100
