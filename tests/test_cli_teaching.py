"""``tsmsim landscape`` and ``tsmsim study``: they write their figures and tables, refuse bad input in one line."""

from __future__ import annotations

import argparse
import csv

import cv2
import numpy as np
import pytest

from tsmsim.cli import build_parser, main

VERBS = ["landscape", "study"]

TINY_TOML = """\
name = "tiny_rectangle"
duration = 0.1
[camera]
width = 48
height = 36
[background]
texture = { kind = "uniform", width = 60, height = 50, value = 0.2 }
[[foreground]]
origin = [8.0, 8.0]
texture = { kind = "uniform", width = 14, height = 10, value = 0.8 }
motion = { kind = "affine", velocity = [400.0, -200.0] }
"""
"""A 48 x 36 px frame with a bright rectangle moving (2, -1) px per 5 ms, as the paper's."""

TURNING_TOML = TINY_TOML.replace('name = "tiny_rectangle"', 'name = "tiny_turning"').replace(
    "velocity = [400.0, -200.0]", "angular_velocity = 3.0, center = [15.0, 13.0]")

LANDSCAPE_GRID = ["--radius", "2.5", "--grid-step", "0.5", "--arrow-spacing", "1"]


pytestmark = pytest.mark.usefixtures("one_numba_thread")


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    folder = tmp_path_factory.mktemp("scenes")
    (folder / "tiny.toml").write_text(TINY_TOML, encoding="utf-8")
    (folder / "turning.toml").write_text(TURNING_TOML, encoding="utf-8")
    return folder


def _verbs() -> dict[str, argparse.ArgumentParser]:
    return build_parser()._subparsers._group_actions[0].choices


def _not_blank(path) -> None:
    image = cv2.imread(str(path))
    assert image is not None and image.std() > 20 and len(np.unique(image[..., 1])) > 50, path


@pytest.mark.parametrize("verb", VERBS)
def test_every_option_help_states_its_default(verb, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([verb, "--help"])
    assert exit_.value.code == 0 and f"usage: tsmsim {verb}" in capsys.readouterr().out
    for action in _verbs()[verb]._actions:
        if action.option_strings and not isinstance(action, (argparse._HelpAction, argparse._StoreTrueAction)):
            assert "default" in (action.help or ""), action.option_strings


def test_landscape_offers_every_surface_variant():
    from estimator import SURFACE_VARIANTS

    variant = next(a for a in _verbs()["landscape"]._actions if "--variant" in a.option_strings)
    assert set(variant.choices) == set(SURFACE_VARIANTS)


def test_landscape_writes_the_png_and_the_grid_into_a_folder(scenes, tmp_path, capsys):
    out = tmp_path / "figures"
    assert main(["landscape", str(scenes / "tiny.toml"), *LANDSCAPE_GRID, "--variant", "paper", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "true flow (2.000, -1.000) px per dt" in text and "grid minimum (2.00, -1.00)" in text
    _not_blank(out / "landscape_tiny_rectangle.png")
    saved = np.load(out / "landscape_tiny_rectangle.npz")
    assert str(saved["variant"]) == "paper" and saved["surface_matching"].shape == (11, 11)
    j, i = np.unravel_index(np.argmin(saved["variance"]), saved["variance"].shape)
    np.testing.assert_array_equal(saved["argmin_variance"], [saved["u"][i], saved["v"][j]])

    assert main(["landscape", str(scenes / "tiny.toml"), *LANDSCAPE_GRID, "-o", str(out)]) == 2
    assert "exists; pass --force" in capsys.readouterr().err
    assert main(["landscape", str(scenes / "tiny.toml"), *LANDSCAPE_GRID, "-o", str(out), "--force",
                 "--wrong-flow", "0", "0"]) == 0
    assert np.load(out / "landscape_tiny_rectangle.npz")["wrong_flow"].tolist() == [0.0, 0.0]


def test_landscape_to_a_png_path_writes_the_npz_beside_it(scenes, tmp_path):
    assert main(["landscape", str(scenes / "tiny.toml"), *LANDSCAPE_GRID, "-o", str(tmp_path / "rect.png")]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rect.npz", "rect.png"]


@pytest.mark.parametrize("arguments, message", [
    (["turning.toml"], "does not move as one flow"),
    (["tiny.toml", "--radius", "1"], "outside the grid"),
    (["tiny.toml", "-o", "out.txt"], "expected a folder or a file ending in .png, .npz"),
])
def test_landscape_refuses_bad_input_in_one_line(scenes, tmp_path, capsys, arguments, message):
    scene, *rest = arguments
    rest = [str(tmp_path / r) if r.endswith(".txt") else r for r in rest]
    options = rest if "-o" in rest else [*rest, "-o", str(tmp_path)]
    grid = [] if "--radius" in rest else LANDSCAPE_GRID
    assert main(["landscape", str(scenes / scene), *grid, *options]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not list(tmp_path.glob("*.png"))


def test_study_writes_the_csv_the_markdown_and_the_figure(scenes, tmp_path, capsys):
    out = tmp_path / "table.csv"
    assert main(["study", "--scenes", str(scenes / "tiny.toml"), "--taus", "25", "50", "--dts", "2.5", "5",
                 "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "4 estimates (1 scenes x 2 tau x 2 dt)" in text and "trend of the mean AEE in px/s" in text
    rows = list(csv.DictReader(out.open(encoding="utf-8")))
    assert len(rows) == 2 * 4 and {r["scene"] for r in rows} == {"tiny_rectangle", "mean"}
    assert "| AEE px/s | dt 2.5 ms | dt 5 ms |" in (tmp_path / "table.md").read_text(encoding="utf-8")
    _not_blank(tmp_path / "table.png")


def test_study_refuses_a_scene_too_short_before_any_work(tmp_path, capsys):
    short = tmp_path / "short.toml"
    short.write_text(TINY_TOML.replace("duration = 0.1", "duration = 0.06"), encoding="utf-8")
    assert main(["study", "--scenes", str(short), "-o", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "largest window" in err and len(err.strip().splitlines()) == 1
