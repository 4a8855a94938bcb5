"""tsmsim.experiments.report on two tiny scenes: its files, its tables against its rows, its statements, its repeatability."""

from __future__ import annotations

import dataclasses
import json
import re

import cv2
import numpy as np
import pytest

from estimator import DEFAULT_DENSE_VARIANT, DEFAULT_SURFACE_VARIANT
from tsmsim.experiments.comparison import FRAME_TVL1, method_spec
from tsmsim.experiments.report import (
    REPORT_METHODS,
    TIMES_HEADING,
    build_report,
    flow_montage,
    method_roles,
    report_paths,
)
from tsmsim.scene import scene_from_dict

VELOCITY = (1.0, 0.5)  # px per dt, dt = 5 ms
MOTION = {"kind": "affine", "velocity": [VELOCITY[0] / 0.005, VELOCITY[1] / 0.005]}
METHODS = [method_spec("surface_matching"), method_spec("variance")]


def tiny(name: str, background: dict, foreground: list | None = None):
    return scene_from_dict({"name": name, "duration": 0.06, "camera": {"width": 64, "height": 48},
                            "background": background, "foreground": foreground or []})


RECTANGLE = tiny("tiny_rectangle", {"texture": {"kind": "uniform", "width": 80, "height": 60, "value": 0.2}},
                 [{"origin": [20.0, 16.0], "texture": {"kind": "uniform", "width": 20, "height": 14, "value": 0.8},
                   "motion": MOTION}])
PHOTO = tiny("tiny_photo", {"texture": {"kind": "photo", "name": "camera"}, "motion": MOTION})
SCENES = ("tiny_rectangle", "tiny_photo")


pytestmark = pytest.mark.usefixtures("one_numba_thread")


def _build(folder, workers=1):
    return build_report(folder, scenes=[RECTANGLE, PHOTO], noise=("none",), methods=METHODS,
                        landscape_scenes=[RECTANGLE], flow_scenes=SCENES, radius=1.0, step=0.5, command="pytest",
                        workers=workers)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """The same small report built twice, in two folders: in this process, and on 2 worker processes."""
    first, second = tmp_path_factory.mktemp("first"), tmp_path_factory.mktemp("second")
    return (first, _build(first)), (second, _build(second, workers=2))


def _table_rows(markdown: str, heading: str) -> list[list[str]]:
    """The cells of the first table after ``heading``, without its header and rule."""
    section = markdown.split(heading, 1)[1]
    lines = [line for line in section.split("\n\n| ", 1)[1].split("\n\n", 1)[0].splitlines()]
    return [[cell.strip() for cell in line.strip().strip("|").split("|")] for line in lines[2:]]


def test_every_file_is_written(built):
    (folder, report), _ = built
    expected = report_paths(folder, ["tiny_rectangle"], SCENES)
    assert sorted(report.paths) == sorted(expected)
    assert all(path.is_file() and path.stat().st_size > 0 for path in expected)
    results = (folder / "results.md").read_text(encoding="utf-8")
    for relative in ("images/landscape_tiny_rectangle.png", "images/flow_tiny_rectangle.png",
                     "images/flow_tiny_photo.png"):
        assert f"]({relative})" in results


@pytest.mark.parametrize("name", ["landscape_tiny_rectangle.png", "flow_tiny_rectangle.png", "flow_tiny_photo.png"])
def test_the_figures_are_not_blank(built, name):
    (folder, _), _ = built
    image = cv2.imread(str(folder / "images" / name))
    colours = image.reshape(-1, 3).astype(np.int64) @ np.array([1, 256, 65536])
    assert image is not None and image.std() > 20 and len(np.unique(colours)) > 50


def test_the_tables_are_the_rows(built):
    (folder, _), _ = built
    raw = json.loads((folder / "report.json").read_text(encoding="utf-8"))
    results = (folder / "results.md").read_text(encoding="utf-8")
    aee = {(r["scene"], r["label"]): r["aee"] for r in raw["rows"]}
    per_scene = _table_rows(results, "## Per scene")
    assert [row[0] for row in per_scene] == list(SCENES)
    for scene, noise, default, variance, reference, *ratios in per_scene:
        assert noise == "none"
        assert float(default) == pytest.approx(aee[(scene, "surface_matching")], abs=5e-5)
        assert float(variance) == pytest.approx(aee[(scene, "variance")], abs=5e-5)
        assert float(reference) == pytest.approx(aee[(scene, FRAME_TVL1)], abs=5e-5)
        assert float(ratios[0]) == pytest.approx(aee[(scene, "surface_matching")] / aee[(scene, "variance")],
                                                 abs=5e-3)
    summary = {(row[0].strip("`"), row[1]): row for row in _table_rows(results, "## Summary")}
    median = np.median([aee[(s, "variance")] for s in SCENES])
    assert float(summary[("variance", "all")][3]) == pytest.approx(median, abs=5e-5)
    comparison = (folder / "comparison.md").read_text(encoding="utf-8")
    assert f"| tiny_photo | none | variance | {aee[('tiny_photo', 'variance')]:.4f} |" in comparison


def test_the_statements_follow_from_the_rows(built):
    (folder, report), _ = built
    raw = json.loads((folder / "report.json").read_text(encoding="utf-8"))
    aee = {(r["scene"], r["label"]): r["aee"] for r in raw["rows"]}
    better = sum(aee[(s, "surface_matching")] < aee[(s, "variance")] for s in SCENES)
    worse = sum(aee[(s, "surface_matching")] > aee[(s, "variance")] for s in SCENES)
    statement = {s["key"]: s for s in raw["statements"]}["default_beats_variance[none]"]
    assert statement["values"] == {"wins": better, "losses": worse, "cases": 2}
    assert statement["holds"] is (better == 2)
    results = (folder / "results.md").read_text(encoding="utf-8")
    assert f"better in {better} of 2 and worse in {worse}." in results
    assert f"- noise none: better in {better} of 2, worse in {worse}" in results
    (landscape,) = raw["landscapes"]
    minima = landscape["local_minima"][f"surface_matching:{DEFAULT_SURFACE_VARIANT}"]
    unimodal = {s.key: s for s in report.statements}["landscape_unimodal[loss_default]"]
    assert unimodal.holds is (minima == 1) and f"on {int(minima == 1)} of 1 scenes" in unimodal.text
    heading = "The claims that hold" if unimodal.holds else "The claims that do not hold"
    assert unimodal.text in results.split(f"**{heading}:**", 1)[1].split("**", 1)[0]


def test_two_runs_differ_only_in_their_times(built):
    """results.md is the same bytes above the times section; comparison.md up to its last column (ms); the
    figures the same bytes: serial and on 2 workers alike."""
    (first, _), (second, _) = built

    def read(folder, name):
        return (folder / name).read_text(encoding="utf-8")

    assert read(first, "results.md").split(TIMES_HEADING)[0] == read(second, "results.md").split(TIMES_HEADING)[0]
    assert TIMES_HEADING in read(first, "results.md")

    def without_times(text):
        return re.sub(r"\| [0-9.]+ \|$", "|", text, flags=re.M)

    assert without_times(read(first, "comparison.md")) == without_times(read(second, "comparison.md"))
    for name in ("landscape_tiny_rectangle.png", "flow_tiny_rectangle.png", "flow_tiny_photo.png"):
        assert (first / "images" / name).read_bytes() == (second / "images" / name).read_bytes(), name


def test_the_roles_are_found_by_what_the_methods_run():
    roles = method_roles(REPORT_METHODS)
    assert roles == {"default": f"surface_matching:{DEFAULT_DENSE_VARIANT}", "paper": "surface_matching:paper",
                     "loss_default": f"surface_matching:{DEFAULT_SURFACE_VARIANT}", "variance": "variance",
                     "reconstruction": "reconstruction"}
    assert REPORT_METHODS[0].label == roles["default"]
    mine = method_roles([method_spec("mine=surface_matching"), method_spec("v=variance,splat=gaussian")])
    assert mine["default"] == "mine" and "variance" not in mine  # the Gaussian splat plays no role
    labels = [m.label for m in REPORT_METHODS]
    assert len(labels) == len(set(labels)) and "variance,splat=gaussian" in labels


def test_a_flow_montage_keeps_grey_for_no_data_and_white_between_panels():
    flow = np.zeros((10, 300, 2))
    flow[..., 0] = 1.0
    mask = np.zeros((10, 300), bool)
    mask[:, :150] = True
    image = flow_montage([[("a", flow), ("b", None)]], [mask], max_magnitude=1.0)
    panel = image[18:28]
    assert (panel[:, 200] == 128).all() and not (panel[:, 10] == 128).all()  # grey where no data, coloured with
    assert (panel[:, 300:306] == 255).all() and (panel[:, 306:606] == 255).all()  # the gap, the empty panel


def test_a_scene_without_source_text_is_refused_before_any_work_with_workers(tmp_path):
    scene = dataclasses.replace(RECTANGLE, source=None)
    with pytest.raises(ValueError, match="'tiny_rectangle' has no source text .* expected workers=1"):
        build_report(tmp_path, scenes=[scene], methods=METHODS, landscape_scenes=[], workers=2)
    assert not any(tmp_path.iterdir())


def test_a_flow_scene_outside_the_run_is_refused_before_any_work(tmp_path):
    with pytest.raises(ValueError, match="flow scenes elsewhere are not among"):
        build_report(tmp_path, scenes=[RECTANGLE], methods=METHODS, flow_scenes=["elsewhere"])
    assert not any(tmp_path.iterdir())
