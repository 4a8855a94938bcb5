"""Laws of the regression baselines (tsmsim.experiments.regression): what fails, what passes, what asks to re-record."""

from __future__ import annotations

import dataclasses
import json
import math
import re
import warnings
from pathlib import Path

import pytest

from tsmsim.experiments.regression import (
    ACCURACY_METRICS,
    DEFAULT_TOLERANCES,
    FORMAT_VERSION,
    Baseline,
    RunSpec,
    Tolerance,
    baseline_text,
    check,
    compare,
    parse_tolerance,
    read_baseline,
    record,
    record_command,
    write_baseline,
)

CATALOGUE_BASELINE = Path(__file__).parent / "baselines" / "catalogue.json"

TINY_TOML = """\
name = "tiny_rectangle"
duration = 0.06
[camera]
width = 64
height = 48
[background]
texture = { kind = "uniform", width = 80, height = 60, value = 0.2 }
[[foreground]]
origin = [20.0, 16.0]
texture = { kind = "uniform", width = 20, height = 14, value = 0.8 }
motion = { kind = "affine", velocity = [200.0, 100.0] }
"""


def tiny_scene(folder: Path) -> str:
    """A 64 x 48 px rectangle moving (1, 0.5) px per dt, as a TOML file: a scene that runs in well under a second."""
    path = folder / "tiny_rectangle.toml"
    path.write_text(TINY_TOML, encoding="utf-8")
    return str(path)


@pytest.fixture(scope="module")
def spec(tmp_path_factory) -> RunSpec:
    return RunSpec((tiny_scene(tmp_path_factory.mktemp("scene")),), ("surface_matching", "var=variance"), ("none",))


@pytest.fixture(scope="module")
def recorded(spec) -> tuple[Baseline, Baseline]:
    """The tiny spec recorded twice."""
    return record(spec), record(spec)


def _without_times(baseline: Baseline) -> Baseline:
    return dataclasses.replace(baseline, rows=tuple(dataclasses.replace(r, milliseconds=0.0) for r in baseline.rows))


def _shifted(baseline: Baseline, metric: str, by: float, row: int = 0) -> Baseline:
    """``baseline`` with ``metric`` of one row moved by ``by``."""
    rows = list(baseline.rows)
    rows[row] = dataclasses.replace(rows[row], **{metric: getattr(rows[row], metric) + by})
    return dataclasses.replace(baseline, rows=tuple(rows))


def test_recording_twice_gives_the_same_bytes_but_for_the_wall_times(recorded):
    first, second = recorded
    assert [r.label for r in first.rows] == ["surface_matching", "var"]
    assert baseline_text(_without_times(first)) == baseline_text(_without_times(second))
    differing = [(a, b) for a, b in zip(baseline_text(first).splitlines(), baseline_text(second).splitlines())
                 if a != b]
    assert all('"milliseconds"' in a and '"milliseconds"' in b for a, b in differing)


def test_a_written_baseline_reads_back_to_the_same_bytes(recorded, tmp_path):
    path = write_baseline(tmp_path / "b.json", recorded[0])
    again = read_baseline(path)
    assert again.spec == recorded[0].spec
    assert baseline_text(again) == path.read_text(encoding="utf-8")
    assert not list(tmp_path.glob(".*partial"))


def test_the_same_rows_pass_without_a_request_to_rerecord(recorded):
    report = compare(recorded[0], recorded[1].rows)
    assert report.passed and not report.needs_rerecord
    assert {e.verdict for e in report.entries if e.metric != "milliseconds"} == {"same"}
    assert str(report).splitlines()[-1] == "passed"


@pytest.mark.parametrize("metric", ACCURACY_METRICS)
def test_a_baseline_better_than_the_run_beyond_its_tolerance_fails_with_the_table(recorded, metric):
    baseline, run = recorded
    limit = DEFAULT_TOLERANCES[metric].limit(getattr(baseline.rows[1], metric))
    report = compare(_shifted(baseline, metric, -2 * limit - 1e-3, row=1), run.rows, source="b.json")
    assert not report.passed
    assert [(e.method, e.metric) for e in report.worse] == [("var", metric)]
    text = report.to_markdown()
    assert re.search(rf"\| tiny_rectangle \| none \| var \| {metric} \| .* \| worse \|", text)
    assert "FAILED: 1 metric worse" in text and "tsmsim regress record b.json" in text


def test_a_baseline_worse_than_the_run_passes_and_asks_to_rerecord(recorded):
    baseline, run = recorded
    report = compare(_shifted(baseline, "aee", 0.5), run.rows, source="b.json")
    assert report.passed and report.needs_rerecord
    assert [(e.method, e.metric, e.verdict) for e in report.better] == [("surface_matching", "aee", "better")]
    assert report.better[0].change == pytest.approx(-0.5, abs=1e-5)
    assert "| better |" in str(report)
    assert str(report).splitlines()[-1].startswith("passed; results improved or changed: please re-record")


def test_a_change_within_the_tolerance_is_the_same(recorded):
    baseline, run = recorded
    limit = DEFAULT_TOLERANCES["aee"].limit(baseline.rows[0].aee)
    for by in (-0.9 * limit, 0.9 * limit):
        report = compare(_shifted(baseline, "aee", by), run.rows)
        assert report.passed and not report.needs_rerecord


def test_a_wider_tolerance_lets_a_worse_metric_pass(recorded):
    baseline, run = recorded
    shifted = _shifted(baseline, "aee", -0.05)
    assert not compare(shifted, run.rows).passed
    assert compare(shifted, run.rows, tolerances=dict([parse_tolerance("aee=0.1")])).passed


def test_a_different_pixel_count_is_reported_changed_not_failed(recorded):
    baseline, run = recorded
    report = compare(_shifted(baseline, "n_pixels", 3), run.rows)
    assert report.passed and report.needs_rerecord
    assert [(e.metric, e.change) for e in report.changed] == [("n_pixels", -3)]


def test_wall_time_is_shown_but_never_gated(recorded):
    baseline, run = recorded
    report = compare(_shifted(baseline, "milliseconds", -1e6), run.rows)
    assert report.passed and not report.needs_rerecord
    assert "slower" in report.to_markdown(all_rows=True) and "slower" not in report.to_markdown()
    assert "time of surface_matching" in str(report)


def test_a_missing_estimate_fails_and_a_new_one_asks_to_rerecord(recorded):
    baseline, run = recorded
    missing = compare(baseline, run.rows[1:])
    assert not missing.passed and [e.method for e in missing.missing] == ["surface_matching"]
    new = compare(dataclasses.replace(baseline, rows=baseline.rows[1:]), run.rows)
    assert new.passed and new.needs_rerecord and [e.method for e in new.new] == ["surface_matching"]


def test_undefined_metrics_round_trip_and_compare_as_the_same(recorded, tmp_path):
    baseline, run = recorded
    nan = dataclasses.replace(baseline.rows[0], aee=math.nan)
    path = write_baseline(tmp_path / "nan.json", dataclasses.replace(baseline, rows=(nan, *baseline.rows[1:])))
    assert '"aee": null' in path.read_text(encoding="utf-8")
    again = read_baseline(path)
    assert math.isnan(again.rows[0].aee)
    assert compare(again, [nan, *run.rows[1:]]).passed
    assert not compare(baseline, [nan, *run.rows[1:]]).passed  # NaN now, a number before: worse


def test_check_runs_the_spec_again_and_reports_what_cannot_be_run_as_missing(recorded, tmp_path):
    baseline, _ = recorded
    gone = dataclasses.replace(baseline.rows[0], scene="no_such_scene")
    spec = dataclasses.replace(baseline.spec, scenes=(*baseline.spec.scenes, "no_such_scene"))
    report = check(dataclasses.replace(baseline, spec=spec, rows=(*baseline.rows, gone)))
    assert not report.passed
    assert [(e.scene, e.verdict) for e in report.missing] == [("no_such_scene", "missing")]
    assert {e.verdict for e in report.entries if e.scene == "tiny_rectangle" and e.metric != "milliseconds"} == {
        "same"}
    assert any("scene 'no_such_scene' cannot be loaded" in note for note in report.notes)


def test_a_baseline_of_another_format_version_is_refused(recorded, tmp_path):
    data = json.loads(baseline_text(recorded[0]))
    data["format_version"] = FORMAT_VERSION + 1
    path = tmp_path / "future.json"
    path.write_text(json.dumps(data), encoding="utf-8")
    with pytest.raises(ValueError, match=rf"format version {FORMAT_VERSION + 1}.* reads version {FORMAT_VERSION}"):
        read_baseline(path)


@pytest.mark.parametrize("damage, message", [
    (lambda d: d.pop("rows"), "no key 'rows'"),
    (lambda d: d["rows"][0].pop("aee"), "row 0: no key 'aee'"),
    (lambda d: d["rows"][0].update(n_pixels="many"), "'n_pixels' must be an integer"),
    (lambda d: d["rows"].append(dict(d["rows"][0])), "two rows for scene 'tiny_rectangle'"),
    (lambda d: d["spec"].update(methods=[]), "non-empty list"),
    (lambda d: d["rows"][0].update(aee=True), "'aee' must be a number, got True"),
])
def test_a_damaged_baseline_is_refused_naming_the_key(recorded, tmp_path, damage, message):
    data = json.loads(baseline_text(recorded[0]))
    damage(data)
    path = tmp_path / "damaged.json"
    path.write_text(json.dumps(data), encoding="utf-8")
    with pytest.raises(ValueError, match=re.escape(message)):
        read_baseline(path)


@pytest.mark.parametrize("spec, message", [
    (RunSpec(("no_such_scene",)), "no catalogue scene of that name"),
    (RunSpec(methods=("surface_matching", "nope")), "unknown method 'nope'"),
    (RunSpec(noise=("loud",)), "unknown noise setting 'loud'"),
])
def test_record_refuses_what_it_cannot_run_before_any_work(spec, message):
    with pytest.raises(ValueError, match=message):
        record(spec)


@pytest.mark.parametrize("text, expected", [
    ("aee=0.02,0.1", ("aee", Tolerance(0.02, 0.1))),
    ("angular_error_deg=1", ("angular_error_deg", Tolerance(1.0, DEFAULT_TOLERANCES["angular_error_deg"].relative))),
])
def test_tolerances_parse(text, expected):
    assert parse_tolerance(text) == expected


@pytest.mark.parametrize("text", ["milliseconds=5", "aee", "aee=-1", "aee=x", "aee=0.1,inf"])
def test_bad_tolerances_are_refused(text):
    with pytest.raises(ValueError, match="tolerance"):
        parse_tolerance(text)


def test_the_rerecord_command_names_only_what_differs_from_the_defaults():
    assert record_command("b.json", RunSpec()) == (
        "tsmsim regress record b.json --scenes catalogue --methods surface_matching variance --noise none --force")
    assert "--seed 3" in record_command("b.json", RunSpec(seed=3))


@pytest.mark.thorough
def test_the_committed_catalogue_baseline_holds():
    """The CI gate: the catalogue's baseline, run again, has no metric worse than its tolerance."""
    baseline = read_baseline(CATALOGUE_BASELINE)
    report = check(baseline, source="tests/baselines/catalogue.json")
    assert report.passed, str(report)
    if report.needs_rerecord:
        warnings.warn(f"the catalogue baseline is out of date:\n{report}", UserWarning, stacklevel=1)
