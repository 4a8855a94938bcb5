"""Laws of the loss landscapes (tsmsim.experiments.landscape): the marked minimum is the saved grid's, the identity
holds on sharp edges, every surface variant draws, and the pictures are not blank."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from estimator import SURFACE_VARIANTS, Window
from tsmsim.experiments.cases import AccuracyCase, simulate_case
from tsmsim.experiments.landscape import (
    LANDSCAPE_LOSSES,
    NPZ_KEYS,
    compute_landscapes,
    flow_grid,
    global_truth,
    landscape_figure,
    normalised,
    strict_local_minima,
    write_landscape,
)
from tsmsim.scene import scene_from_dict

TRUTH = (2.0, -1.0)  # px per dt: the paper's rectangle

SHARP_RECTANGLE = {
    "name": "tiny_rectangle", "duration": 0.06, "camera": {"width": 64, "height": 48},
    "background": {"texture": {"kind": "uniform", "width": 80, "height": 60, "value": 0.2}},
    "foreground": [{"origin": [16.0, 16.0], "texture": {"kind": "uniform", "width": 24, "height": 16, "value": 0.8},
                    "motion": {"kind": "affine", "velocity": [TRUTH[0] / 0.005, TRUTH[1] / 0.005]}}],
}
"""The paper's rectangle, small: a bright 24 x 16 px rectangle moving (2, -1) px per dt on a dark 64 x 48 frame."""

GRID = {"radius": 3.0, "step": 0.25, "arrow_spacing": 0.5}


pytestmark = pytest.mark.usefixtures("one_numba_thread")


@pytest.fixture(scope="module")
def case() -> AccuracyCase:
    return simulate_case(scene_from_dict(SHARP_RECTANGLE), Window(0.05))


@pytest.fixture(scope="module")
def result(case):
    return compute_landscapes(case, **GRID)


@pytest.fixture(scope="module")
def written(result, tmp_path_factory):
    folder = tmp_path_factory.mktemp("landscape")
    return write_landscape(result, folder / "rect.png", folder / "rect.npz")


def test_the_marked_minimum_is_the_argmin_of_the_saved_grid(result, written):
    _, npz = written
    saved = np.load(npz)
    assert set(NPZ_KEYS) == set(saved.files)
    figure = landscape_figure(result)
    for name, ax in zip(LANDSCAPE_LOSSES, figure.subfigs[0].axes):
        j, i = np.unravel_index(np.argmin(saved[name]), saved[name].shape)
        best = np.array([saved["u"][i], saved["v"][j]])
        np.testing.assert_array_equal(saved[f"argmin_{name}"], best)
        marker = [line for line in ax.lines if line.get_label().startswith("grid minimum")]
        assert len(marker) == 1
        np.testing.assert_array_equal([marker[0].get_xdata()[0], marker[0].get_ydata()[0]], best)


def test_the_saved_grids_are_the_raw_losses_at_the_grid_flows(result, written):
    saved = np.load(written[1])
    np.testing.assert_array_equal(saved["u"], flow_grid(GRID["radius"], GRID["step"]))
    for name in LANDSCAPE_LOSSES:
        np.testing.assert_array_equal(saved[name], result.grids[name])
        assert saved[name].shape == (len(saved["v"]), len(saved["u"]))
    assert str(saved["variant"]) == result.variant and str(saved["scene"]) == "tiny_rectangle"
    np.testing.assert_array_equal(saved["truth"], TRUTH)


def test_the_png_exists_and_its_pixels_vary(written):
    image = cv2.imread(str(written[0]))
    assert image is not None and image.shape[0] > 500 and image.shape[1] > 1000
    assert image.std() > 20 and len(np.unique(image[..., 1])) > 100


def test_on_sharp_edges_both_minima_are_the_truth_and_the_shifted_surface_is_the_first(result, case):
    for name in LANDSCAPE_LOSSES:
        np.testing.assert_array_equal(result.argmin(name), TRUTH)
    unsmoothed = compute_landscapes(case, variant="filled", radius=2.5, step=0.5)
    # Equal up to where the renders fall: crossing times are interpolated between renders every
    # lambda / speed s, which need not divide dt, so a pixel's event and its shifted twin differ by
    # ~1e-5 s. A wrong shift is off by a whole dt (5e-3 s).
    np.testing.assert_allclose(unsmoothed.shifted_back, unsmoothed.surface, rtol=0, atol=5e-5)
    assert unsmoothed.surface.min() < -0.04 and unsmoothed.surface.max() > -0.01  # old and recent events alike


@pytest.mark.parametrize("variant", sorted(SURFACE_VARIANTS))
def test_every_surface_variant_gives_a_finite_landscape(case, variant):
    result = compute_landscapes(case, variant=variant, radius=2.5, step=0.5, arrow_spacing=1.0)
    assert result.variant == variant and np.isfinite(result.grids["surface_matching"]).all()
    np.testing.assert_array_equal(result.argmin("surface_matching"), TRUTH)
    assert result.gradients["surface_matching"].shape == (len(result.arrow_v), len(result.arrow_u), 2)


def test_the_arrows_sit_on_grid_points_and_include_zero_flow(result):
    grid = flow_grid(GRID["radius"], GRID["step"])
    assert set(result.arrow_u) <= set(grid) and 0.0 in result.arrow_u
    np.testing.assert_allclose(np.diff(result.arrow_u), GRID["arrow_spacing"])


def test_the_wrong_flow_defaults_to_the_truth_plus_one_pixel_each_way(result, case):
    np.testing.assert_array_equal(result.wrong_flow, np.add(TRUTH, 1.0))
    chosen = compute_landscapes(case, radius=2.5, step=0.5, wrong_flow=(0.0, 0.0))
    np.testing.assert_array_equal(chosen.wrong_flow, (0.0, 0.0))
    assert chosen.iwe_wrong.std() < chosen.iwe_truth.std()  # a wrong flow blurs the edges


def test_a_truth_outside_the_grid_is_refused(case):
    with pytest.raises(ValueError, match="outside the grid"):
        compute_landscapes(case, radius=1.0, step=0.5)


def test_a_scene_that_is_not_one_flow_is_refused(case):
    truth = case.truth.copy()
    truth[:, : truth.shape[1] // 2] = 0.0
    mixed = AccuracyCase(case.scene, case.events, case.window, truth, np.ones(truth.shape[:2], bool))
    with pytest.raises(ValueError, match="does not move as one flow"):
        global_truth(mixed)


def test_flow_grid_holds_zero_and_every_multiple_of_its_step():
    grid = flow_grid(4.0, 0.1)
    assert len(grid) == 81 and grid[40] == 0.0 and grid[0] == -4.0 and grid[-1] == 4.0
    assert {1.0, -1.0, 2.0} <= set(grid)
    with pytest.raises(ValueError):
        flow_grid(1.0, 2.0)


def test_strict_local_minima_count_the_bowls_and_normalised_spans_zero_to_one():
    u = np.linspace(-2, 2, 41)
    uu, vv = np.meshgrid(u, u)
    one = uu ** 2 + vv ** 2
    two = np.minimum((uu - 1) ** 2 + vv ** 2, (uu + 1) ** 2 + vv ** 2 + 0.1)
    assert strict_local_minima(one) == 1 and strict_local_minima(two) == 2
    assert strict_local_minima(np.zeros((5, 5))) == 0  # a plateau has no strict minimum
    scaled = normalised(5 * one + 3)
    assert scaled.min() == 0.0 and scaled.max() == 1.0
