"""Laws of the tau x dt study (tsmsim.experiments.study): all nine cells, both units, the trend judged cell by cell."""

from __future__ import annotations

import csv
import io

import cv2
import numpy as np
import pytest

from tsmsim.experiments.study import (
    MEAN,
    STUDY_DTS,
    STUDY_TAUS,
    UNITS,
    Study,
    StudyRow,
    run_study,
    study_csv,
    study_markdown,
    translating_scenes,
    trend_checks,
    write_study,
)
from tsmsim.scene import scene_from_dict


pytestmark = pytest.mark.usefixtures("one_numba_thread")


def _tiny_rectangle(name: str, duration: float = 0.1) -> dict:
    """A 48 x 36 px frame with a bright 14 x 10 px rectangle moving (1, 0.5) px per 5 ms."""
    return {"name": name, "duration": duration, "camera": {"width": 48, "height": 36},
            "background": {"texture": {"kind": "uniform", "width": 60, "height": 50, "value": 0.2}},
            "foreground": [{"origin": [8.0, 8.0], "texture": {"kind": "uniform", "width": 14, "height": 10,
                                                              "value": 0.8},
                            "motion": {"kind": "affine", "velocity": [200.0, 100.0]}}]}


@pytest.fixture(scope="module")
def study() -> Study:
    return run_study([scene_from_dict(_tiny_rectangle("tiny_a"))])


def _study_of(values: np.ndarray) -> Study:
    """A study whose one scene has AEE ``values[i, j]`` px per dt at ``(STUDY_TAUS[i], STUDY_DTS[j])``."""
    rows = [StudyRow("s", tau, dt, float(values[i, j]), 100, 1.0)
            for i, tau in enumerate(STUDY_TAUS) for j, dt in enumerate(STUDY_DTS)]
    rows += [StudyRow(MEAN, r.tau, r.dt, r.aee, r.n_pixels, r.milliseconds) for r in rows]
    return Study(tuple(rows), tuple(trend_checks(rows, STUDY_TAUS, STUDY_DTS)), STUDY_TAUS, STUDY_DTS, 0.08,
                 "m", "none", 0)


def test_the_table_has_all_nine_cells_for_the_scene_and_the_mean(study):
    cells = {(tau, dt) for tau in STUDY_TAUS for dt in STUDY_DTS}
    lines = list(csv.DictReader(io.StringIO(study_csv(study))))
    for scene in ("tiny_a", MEAN):
        mine = [line for line in lines if line["scene"] == scene]
        assert {(float(r["tau_ms"]) / 1e3, float(r["dt_ms"]) / 1e3) for r in mine} == cells
        assert len(mine) == 9
        assert all(np.isfinite(float(r["aee_px_per_dt"])) for r in mine)
    markdown = study_markdown(study)
    for unit in UNITS:
        assert f"| AEE {unit} | dt 2.5 ms | dt 5 ms | dt 7.5 ms |" in markdown
    assert all(f"| tau {tau} ms |" in markdown for tau in (25, 50, 75))


def test_the_speed_is_the_error_per_dt_divided_by_dt(study):
    for row in study.rows:
        assert row.aee_px_per_s == pytest.approx(row.aee / row.dt)
        assert row.value(UNITS[0]) == row.aee and row.value(UNITS[1]) == row.aee_px_per_s


def test_every_cell_but_the_first_has_a_verdict_in_both_units(study):
    for unit in UNITS:
        verdicts = [study.verdict(MEAN, unit, tau, dt) for tau in STUDY_TAUS for dt in STUDY_DTS]
        assert verdicts[0] == "-" and set(verdicts[1:]) <= {"holds", "fails"}
    assert len([c for c in study.checks if c.scene == MEAN]) == 2 * 12  # 6 along tau, 6 along dt, per unit


def test_an_error_growing_along_both_axes_holds_everywhere():
    growing = _study_of(np.add.outer([0.1, 0.2, 0.3], [0.0, 0.01, 0.02]))
    assert growing.trend_holds(MEAN, UNITS[0]) and not growing.failures(MEAN, UNITS[0])


def test_a_cell_below_its_smaller_tau_neighbour_fails_and_is_named():
    values = np.add.outer([0.1, 0.2, 0.3], [0.0, 0.01, 0.02])
    values[2, 1] = 0.15  # tau 75 ms, dt 5 ms: below tau 50 ms (0.21) and below dt 2.5 ms (0.3)
    study = _study_of(values)
    failures = study.failures(MEAN, UNITS[0])
    assert {(c.tau, c.dt, c.axis) for c in failures} == {(0.075, 0.005, "tau"), (0.075, 0.005, "dt")}
    assert study.verdict(MEAN, UNITS[0], 0.075, 0.005) == "fails"
    assert study.verdict(MEAN, UNITS[0], 0.075, 0.0075) == "holds"  # 0.32 >= 0.15 and >= 0.22
    assert "tau 75 ms, dt 5 ms: 0.15 < 0.21 px per dt at tau 50 ms" in study_markdown(study)


def test_a_constant_speed_error_holds_in_px_per_dt_and_fails_in_px_per_s_only_along_dt():
    study = _study_of(np.outer([1.0, 1.0, 1.0], STUDY_DTS) * 20.0)  # 20 px/s in every cell
    assert study.trend_holds(MEAN, UNITS[0]) and study.trend_holds(MEAN, UNITS[1])  # ties hold
    shrinking = _study_of(np.outer([1.0, 1.0, 1.0], [0.1, 0.15, 0.2]))  # px per dt grows less than dt
    assert shrinking.trend_holds(MEAN, UNITS[0])
    assert {c.axis for c in shrinking.failures(MEAN, UNITS[1])} == {"dt"}


def test_the_files_are_written_and_the_figure_is_not_blank(study, tmp_path):
    paths = write_study(study, tmp_path / "s.csv", tmp_path / "s.md", tmp_path / "s.png")
    assert [p.name for p in paths] == ["s.csv", "s.md", "s.png"]
    assert paths[0].read_text(encoding="utf-8") == study_csv(study)
    image = cv2.imread(str(paths[2]))
    assert image is not None and image.std() > 20 and len(np.unique(image[..., 1])) > 50


def test_the_translating_scenes_are_the_catalogues_constant_translations():
    names = [scene.name for scene in translating_scenes()]
    assert names == ["rectangle", "checkerboard", "checkerboard_blurred", "brick", "grass", "gravel"]


def test_a_scene_too_short_for_the_largest_window_is_refused_before_any_work():
    with pytest.raises(ValueError, match="largest window"):
        run_study([scene_from_dict(_tiny_rectangle("short", duration=0.06))])
