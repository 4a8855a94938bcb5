"""check_estimator's laws: the project's methods keep them, and each of six broken estimators fails by
the laws meant to catch it; the report names the simplest failing scene, and a misbehaving estimator
is named with its case."""

from __future__ import annotations

import hashlib

import numba
import numpy as np
import pytest

from estimator import estimate_flow
from tsmsim.testing.check import (
    DEFAULT_BOUNDS, PROPERTIES, EstimatorCallError, EstimatorCheckError, check_estimator,
)

ACCURACY_LAWS = ("coverage", "accuracy", "scale", "direction")
"""The laws that ask the estimator once per case (the others ask it again on changed events)."""


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """Run this module on one numba thread: its frames are small, and the machine is shared."""
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(before)


_SURFACE_MATCHING_ANSWERS: dict[tuple, np.ndarray] = {}


def _key(events, window) -> tuple:
    digest = hashlib.sha1()
    for column in (events.x, events.y, events.t, events.p):
        digest.update(np.ascontiguousarray(column).tobytes())
    return digest.hexdigest(), events.shape, window


def surface_matching(events, window):
    """The project's dense surface matching, px per dt, remembered by events and window so that the
    broken estimators built on it cost one check in all."""
    key = _key(events, window)
    if key not in _SURFACE_MATCHING_ANSWERS:
        _SURFACE_MATCHING_ANSWERS[key] = estimate_flow(events, events.shape, window, "surface_matching").flow
    return _SURFACE_MATCHING_ANSWERS[key]


def variance(events, window):
    return estimate_flow(events, events.shape, window, "variance").flow


def global_flow(method):
    def estimate(events, window):
        return np.asarray(estimate_flow(events, events.shape, window, method, dense=False).info["global_flow"])
    return estimate


@pytest.mark.parametrize("estimate", [surface_matching, variance], ids=["surface_matching", "variance"])
def test_dense_methods_keep_every_law(estimate):
    report = check_estimator(estimate)
    assert report.passed, str(report)
    assert report.kind == "dense"
    assert {r.property for r in report.results} == set(PROPERTIES)


@pytest.mark.parametrize("method", ["surface_matching", "variance"])
def test_one_global_flow_keeps_every_law(method):
    report = check_estimator(global_flow(method))
    assert report.passed, str(report)
    assert report.kind == "global"


def _zero(events, window):
    return np.zeros((events.height, events.width, 2))


BROKEN = {
    "ten_percent_short": (lambda events, window: 0.9 * surface_matching(events, window), {"scale"}),
    "sign_flipped": (lambda events, window: -surface_matching(events, window),
                     {"accuracy", "scale", "direction"}),
    "x_and_y_swapped": (lambda events, window: surface_matching(events, window)[..., ::-1],
                        {"accuracy", "scale", "direction", "mirror", "rotation"}),
    "px_per_second": (lambda events, window: surface_matching(events, window) / window.dt,
                      {"accuracy", "scale", "dt_law"}),
    "zero_field": (_zero, {"accuracy", "scale", "direction"}),
    "one_pixel_off": (lambda events, window: surface_matching(events, window) + np.array([1.0, 0.0]),
                      {"accuracy", "scale", "direction", "mirror", "rotation"}),
}
"""Broken estimators and the laws each must fail (see DEFAULT_BOUNDS for why exactly these)."""


@pytest.mark.parametrize("name", list(BROKEN))
def test_each_broken_estimator_fails_by_the_laws_meant_for_it(name):
    estimate, expected = BROKEN[name]
    report = check_estimator(estimate)
    assert {r.property for r in report.failures} == expected, str(report)
    with pytest.raises(EstimatorCheckError) as raised:
        report.raise_on_failure()
    for law in expected:
        assert law in str(raised.value)


def test_the_report_names_the_simplest_failing_scene_and_how_many_fail():
    report = check_estimator(_zero, properties=["accuracy"])
    (failure,) = report.failures
    assert (failure.case, failure.figure, failure.bound) == ("rectangle_x", pytest.approx(1.0),
                                                             DEFAULT_BOUNDS["accuracy"])
    assert report.failing_cases("accuracy") == ("rectangle_x", "rectangle_y", "rectangle_diagonal",
                                                "checkerboard", "photo_fast")
    with pytest.raises(EstimatorCheckError, match=r"(?s)accuracy +FAIL 5/6 +rectangle_x .*"
                       r"rectangle_x: bright rectangle moving \(1, 0\) px per dt"):
        report.raise_on_failure()


def test_a_global_estimator_with_x_and_y_swapped_is_caught():
    estimate = global_flow("surface_matching")
    report = check_estimator(lambda events, window: estimate(events, window)[::-1], properties=ACCURACY_LAWS)
    assert report.kind == "global"
    assert {r.property for r in report.failures} == {"accuracy", "scale", "direction"}


def test_pixels_without_an_estimate_fail_coverage_and_leave_nothing_to_judge():
    report = check_estimator(lambda events, window: np.full((events.height, events.width, 2), np.nan),
                             properties=["coverage", "accuracy"])
    assert {r.property for r in report.failures} == {"coverage", "accuracy"}
    assert set(report.figures("coverage").values()) == {0.0}


def test_bounds_can_be_loosened():
    report = check_estimator(_zero, properties=["accuracy"], bounds={"accuracy": 3.0})
    assert report.passed, str(report)


def test_an_answer_of_another_shape_is_refused_naming_it():
    with pytest.raises(ValueError, match=r"shape \(64, 48, 2\) on case 'rectangle_x'.*\(48, 64, 2\) \(dense\) "
                                         r"or \(2,\) \(global\)"):
        check_estimator(lambda events, window: np.zeros((events.width, events.height, 2)))
    with pytest.raises(ValueError, match=r"shape \(48, 64, 2\).*expected \(2,\) \(global\)"):
        check_estimator(_zero, kind="global")


def test_an_error_in_the_estimator_names_the_case_and_law():
    def fails_on_the_rotated_image(events, window):
        if events.shape == (64, 48):
            raise ZeroDivisionError("no turning")
        return _zero(events, window)

    with pytest.raises(EstimatorCallError, match="ZeroDivisionError on case 'rectangle_x' \\(law 'rotation'\\)") as err:
        check_estimator(fails_on_the_rotated_image, properties=["rotation"])
    assert isinstance(err.value.__cause__, ZeroDivisionError)


def test_unknown_laws_are_listed():
    with pytest.raises(ValueError, match=r"unknown properties \['speed'\]; expected some of \['coverage'"):
        check_estimator(_zero, properties=["accuracy", "speed"])
    with pytest.raises(ValueError, match="unknown property 'speed' in bounds"):
        check_estimator(_zero, bounds={"speed": 1.0})
