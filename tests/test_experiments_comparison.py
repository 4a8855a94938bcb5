"""Laws of the comparison harness (tsmsim.experiments.comparison, tsmsim.experiments.cases) on tiny scenes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from estimator import Window
from tsmsim.experiments import cases as cases_module
from tsmsim.experiments.cases import (
    DEFAULT_T0,
    NOISE_SETTINGS,
    noise_setting,
    signal_sensor,
    simulate_case,
    simulate_cases,
)
from tsmsim.experiments.comparison import (
    ALL_NOISE,
    FRAME_TVL1,
    MethodSpec,
    Row,
    compare_methods,
    frame_tvl1_flow,
    method_spec,
    summarize,
    summary_markdown,
    to_markdown,
    wins,
)
from tsmsim.scene import scene_from_dict
from tsmsim.sensor import SensorConfig

WINDOW = Window(DEFAULT_T0)
VELOCITY = (1.0, 0.5)  # px per dt
METHODS = [("sm", "surface_matching", {}, True), MethodSpec("var_global", "variance", {}, dense=False)]
NOISE = ("none", "realistic", "realistic+baf")


def tiny(name: str, background: dict, foreground: list | None = None):
    return scene_from_dict({"name": name, "duration": 0.06, "camera": {"width": 64, "height": 48},
                            "background": background, "foreground": foreground or []})


MOTION = {"kind": "affine", "velocity": [VELOCITY[0] / WINDOW.dt, VELOCITY[1] / WINDOW.dt]}
RECTANGLE = tiny("tiny_rectangle", {"texture": {"kind": "uniform", "width": 80, "height": 60, "value": 0.2}},
                 [{"origin": [20.0, 16.0], "texture": {"kind": "uniform", "width": 20, "height": 14, "value": 0.8},
                   "motion": MOTION}])
PHOTO = tiny("tiny_photo", {"texture": {"kind": "photo", "name": "camera"}, "motion": MOTION})


@pytest.fixture(scope="module")
def run():
    """Rows of both tiny scenes, and the sensors each scene was simulated with."""
    simulated = []
    original = cases_module.simulate_events

    def counting(scene, sensor, **kwargs):
        simulated.append((scene.name, sensor))
        return original(scene, sensor, **kwargs)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(cases_module, "simulate_events", counting)
        rows = compare_methods([RECTANGLE, PHOTO], METHODS, noise=NOISE, window=WINDOW)
    return rows, simulated


def test_rows_cover_scene_then_noise_then_methods_then_the_reference(run):
    rows, _ = run
    expected = [(s, n, label) for s in ("tiny_rectangle", "tiny_photo") for n in NOISE
                for label in ("sm", "var_global", FRAME_TVL1)]
    assert [(r.scene, r.noise, r.label) for r in rows] == expected


def test_each_sensor_is_simulated_once_per_scene(run):
    _, simulated = run
    realistic = SensorConfig.realistic()
    for scene in ("tiny_rectangle", "tiny_photo"):
        sensors = [sensor for name, sensor in simulated if name == scene]
        # noise-free (its own signal run), realistic (shared with realistic+baf), realistic's signal run
        assert sorted(sensors, key=repr) == sorted([SensorConfig(), realistic, signal_sensor(realistic)], key=repr)


def test_every_label_of_a_case_is_scored_on_the_same_pixels(run):
    rows, _ = run
    for scene in ("tiny_rectangle", "tiny_photo"):
        for noise in NOISE:
            assert len({r.n_pixels for r in rows if (r.scene, r.noise) == (scene, noise)}) == 1
        realistic = [r for r in rows if r.scene == scene and r.noise == "realistic"]
        filtered = [r for r in rows if r.scene == scene and r.noise == "realistic+baf"]
        assert realistic[0].n_pixels == filtered[0].n_pixels > 400  # the filter changes events, not the truth


def test_noise_adds_no_scored_pixel_on_sharp_edges(run):
    # On the rectangle every edge jumps through many thresholds: mismatch changes no fired pixel, and
    # the noise events, though they fire pixels all over the sensor, are not scored.
    rows, _ = run
    pixels = {r.noise: r.n_pixels for r in rows if r.scene == "tiny_rectangle"}
    assert pixels["none"] == pixels["realistic"]
    assert pixels["none"] < 0.3 * 64 * 48


def test_frame_reference_runs_once_per_scene(run):
    rows, _ = run
    for scene in ("tiny_rectangle", "tiny_photo"):
        reference = [r for r in rows if r.scene == scene and r.label == FRAME_TVL1]
        assert len({r.milliseconds for r in reference}) == 1


def test_global_variance_recovers_the_rectangle_translation(run):
    rows, _ = run
    (row,) = [r for r in rows if (r.scene, r.noise, r.label) == ("tiny_rectangle", "none", "var_global")]
    assert row.aee < 0.1


def test_frame_tvl1_recovers_a_translation_in_px_per_dt():
    flow = frame_tvl1_flow(PHOTO, WINDOW)
    assert flow.shape == (48, 64, 2)
    np.testing.assert_allclose(np.median(flow[8:-8, 8:-8].reshape(-1, 2), axis=0), VELOCITY, atol=0.05)


def test_the_same_seed_gives_the_same_scores(run):
    rows, _ = run
    again = compare_methods([RECTANGLE], METHODS[:1], noise=("realistic",), window=WINDOW, frame_reference=False)
    (first,) = [r for r in rows if (r.scene, r.noise, r.label) == ("tiny_rectangle", "realistic", "sm")]
    assert (again[0].aee, again[0].outlier_pct_0_5px, again[0].n_pixels) == (
        first.aee, first.outlier_pct_0_5px, first.n_pixels)


def test_markdown_holds_one_line_per_row_and_the_summary_every_label(run):
    rows, _ = run
    table = to_markdown(rows).splitlines()
    assert len(table) == len(rows) + 2 and table[0].startswith("| scene | noise | label | AEE px | >0.5px %")
    summary = summary_markdown(rows)
    for label in ("sm", "var_global", FRAME_TVL1):
        assert f"| {label} | {ALL_NOISE} |" in summary
    assert summary.count("Wins (row beats column)") == len(NOISE) + 1


def hand_rows():
    def row(scene, noise, label, aee):
        return Row(scene, noise, label, aee, 0.0, 0.0, 0.0, 100, 1.0)
    values = {"x": (0.1, 0.3, math.nan), "y": (0.2, 0.3, 0.1), FRAME_TVL1: (0.05, 0.6, 0.1)}
    rows = [row(scene, "n1", label, aee[i]) for i, scene in enumerate("abc") for label, aee in values.items()]
    return rows + [row("a", "n2", "x", 0.5), row("a", "n2", "y", 0.4), row("a", "n2", FRAME_TVL1, 0.5)]


def test_wins_count_strictly_lower_errors_of_cases_both_scored():
    rows = hand_rows()
    assert wins(rows, "x", "y", noise="n1") == 1  # a; b is a tie, c has no finite AEE for x
    assert wins(rows, "y", "x", noise="n1") == 0
    assert wins(rows, "y", "x") == 1 and wins(rows, "y", "x", noise="n2") == 1
    with pytest.raises(ValueError, match="label 'z' is not in the rows"):
        wins(rows, "x", "z")


def test_summary_takes_medians_over_cases_and_ratios_to_the_reference():
    by_key = {(s.label, s.noise): s for s in summarize(hand_rows())}
    x = by_key["x", "n1"]
    assert (x.n_cases, x.median_aee, x.median_ratio_to_reference) == (2, pytest.approx(0.2), pytest.approx(1.25))
    y = by_key["y", ALL_NOISE]
    assert (y.n_cases, y.median_aee) == (4, pytest.approx(0.25))
    assert y.median_ratio_to_reference == pytest.approx(np.median([4.0, 0.5, 1.0, 0.8]))


def test_method_specs_read_labels_variants_options_and_the_solver():
    assert method_spec("surface_matching") == MethodSpec("surface_matching", "surface_matching", {}, True)
    assert method_spec(" variance:splat ") == MethodSpec("variance:splat", "variance", {"variant": "splat"}, True)
    assert method_spec("v=variance,sigma=0.5,rho='l1',dense=False") == MethodSpec(
        "v", "variance", {"sigma": 0.5, "rho": "l1"}, False)
    assert method_spec("sm=surface_matching,variant=sharp").options == {"variant": "sharp"}


@pytest.mark.parametrize(("text", "message"), [
    ("surface_matching,lambda_tv", r"'lambda_tv' is not KEY=VALUE"),
    ("variance,dense=maybe", "dense must be True or False"),
    ("flow", r"unknown method 'flow' for dense=True; expected one of "
             r"\['surface_matching', 'variance', 'reconstruction'\]"),
])
def test_bad_method_specs_are_named(text, message):
    with pytest.raises(ValueError, match=message):
        method_spec(text)


def test_bad_comparisons_fail_before_simulating(monkeypatch):
    monkeypatch.setattr(cases_module, "simulate_events", lambda *a, **k: pytest.fail("simulated"))
    with pytest.raises(ValueError, match="label 'sm' is used twice"):
        compare_methods([RECTANGLE], [METHODS[0], METHODS[0]])
    with pytest.raises(ValueError, match=f"label '{FRAME_TVL1}'"):
        compare_methods([RECTANGLE], [(FRAME_TVL1, "variance", {}, True)])
    with pytest.raises(TypeError, match="cases must be scene names or Scene objects, got int"):
        compare_methods([3])
    with pytest.raises(ValueError, match="unknown noise setting 'loud'; expected one of none, realistic"):
        compare_methods([RECTANGLE], noise=("loud",))


def test_noisy_case_is_scored_on_its_signal_run():
    realistic, filtered = simulate_cases(RECTANGLE, ("realistic", "realistic+baf"), WINDOW)
    signal = simulate_case(RECTANGLE, WINDOW, sensor=signal_sensor(SensorConfig.realistic()))
    assert (realistic.noise, filtered.noise, signal.noise) == ("realistic", "realistic+baf", "custom")
    np.testing.assert_array_equal(realistic.mask, signal.mask)
    np.testing.assert_array_equal(realistic.truth, filtered.truth)
    assert len(signal.events) < len(realistic.events) and len(filtered.events) < len(realistic.events)
    assert np.isin(filtered.events.t, realistic.events.t).all()
    assert noise_setting("none") is NOISE_SETTINGS["none"] and simulate_case(RECTANGLE, WINDOW).noise == "none"
