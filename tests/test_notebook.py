"""The loss-behaviour notebook (docs/notebook.py) runs headless, and its views are right on small scenes."""

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure

from tsmsim.experiments import notebook_views as nv

ROOT = Path(__file__).resolve().parents[1]
SHAPE = (60, 80)
"""``(H, W)`` px of the scenes here, and (as ``"80x60"``) of the headless notebook run."""
HEADLESS_LIMIT = 60.0
"""Seconds the whole notebook may take, run as a script on the small scene."""


@pytest.fixture(scope="module")
def easy():
    """Smooth noise moving (1.0, 0.5) px per dt, noise-free: both descents from zero find it.

    (Not the checkerboard: on its periodic squares the variance's descent from zero runs to another
    period's flow.)
    """
    return nv.simulate_plane("noise", float(np.hypot(1.0, 0.5)), float(np.degrees(np.arctan2(0.5, 1.0))),
                             tau=0.05, dt=0.005, threshold=0.2, shot_noise_rate=0.0, threshold_mismatch=0.0,
                             shape=SHAPE)


@pytest.mark.thorough
def test_the_notebook_runs_every_cell_headless_on_a_small_scene_within_a_minute(tmp_path):
    """``marimo export html`` runs every cell as a browser session would and renders every output;
    it fails (status 1) if any cell raises. Ten images: six surfaces, two warped images, two figures.
    A copy runs, so that marimo's session cache (``__marimo__/`` beside the notebook) stays out of docs/."""
    env = {**os.environ, nv.SIZE_VARIABLE: f"{SHAPE[1]}x{SHAPE[0]}"}
    notebook = tmp_path / "notebook.py"
    shutil.copyfile(ROOT / "docs" / "notebook.py", notebook)
    page = tmp_path / "notebook.html"
    start = time.perf_counter()
    run = subprocess.run([sys.executable, "-m", "marimo", "export", "html", str(notebook), "-o", str(page)],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=HEADLESS_LIMIT)
    elapsed = time.perf_counter() - start
    assert run.returncode == 0, (run.stdout + run.stderr)[-3000:]
    assert elapsed < HEADLESS_LIMIT
    assert page.read_text(encoding="utf-8").count("data:image/png") == 10


def test_the_scene_size_comes_from_the_environment_as_width_by_height():
    assert nv.scene_size({}) == (nv.DEFAULT_SIZE[1], nv.DEFAULT_SIZE[0]) == (180, 240)
    assert nv.scene_size({nv.SIZE_VARIABLE: "80x60"}) == (60, 80)
    for bad in ("80", "80x", "ax60", "4x4", "-80x60"):
        with pytest.raises(ValueError, match=nv.SIZE_VARIABLE):
            nv.scene_size({nv.SIZE_VARIABLE: bad})


@pytest.mark.parametrize("name", nv.TEXTURE_NAMES)
def test_every_texture_simulates_a_window_with_events_of_both_polarities(name):
    plane = nv.simulate_plane(name, 1.5, 45.0, tau=0.02, dt=0.004, threshold=0.3, shot_noise_rate=0.0,
                              threshold_mismatch=0.0, shape=(24, 32))
    inside = plane.window.contains(plane.events.t)
    assert inside.sum() > 50 and set(np.unique(plane.events.p[inside])) == {-1, 1}
    np.testing.assert_allclose(plane.true_flow, [1.5 / np.sqrt(2), 1.5 / np.sqrt(2)])


def test_an_unknown_texture_is_named_in_the_error():
    with pytest.raises(ValueError, match="marble"):
        nv.texture("marble", SHAPE)


def test_the_descent_from_zero_ends_nearer_the_truth_for_both_losses(easy):
    for name in ("surface_matching", "variance"):
        path = nv.descent_path(nv.make_notebook_loss(name, easy, "filled_gaussian"))
        assert np.array_equal(path.flows[0], [0.0, 0.0])
        assert np.all(np.diff(path.values) < 0), name  # every accepted step lowers the loss
        start, end = (np.linalg.norm(f - easy.true_flow) for f in (path.flows[0], path.flows[-1]))
        assert end < 0.25 * start, (name, path.flows[-1])


def test_the_landscapes_are_lowest_near_the_truth_and_the_figure_has_both(easy):
    grid = nv.landscape_grid()
    assert grid.shape == (25,) and grid[0] == -3.0 and grid[-1] == 3.0 and 0.0 in grid
    panels = []
    for name in ("surface_matching", "variance"):
        loss = nv.make_notebook_loss(name, easy, "filled_gaussian")
        values = nv.landscape(loss, grid)
        assert values.shape == (grid.size, grid.size) and np.ptp(values) > 0
        j, i = np.unravel_index(np.argmin(values), values.shape)
        assert np.hypot(grid[i] - 1.0, grid[j] - 0.5) <= 0.25, name
        panels.append((name, values, nv.descent_path(loss)))
    figure = nv.landscapes_figure(grid, panels, easy.true_flow, np.zeros(2))
    assert isinstance(figure, Figure) and len(figure.axes) == 2


@pytest.mark.parametrize("variant", ["filled", "filled_gaussian"])
def test_the_residual_image_is_what_the_surface_matching_loss_sums(easy, variant):
    """On filled surfaces every term counts: the smoothed L1 of the residual image is the loss, at any flow."""
    loss = nv.make_notebook_loss("surface_matching", easy, variant)
    for flow in ([0.0, 0.0], easy.true_flow, [-1.3, 2.6]):
        views = nv.surface_views(easy, variant, flow)
        assert views.surface.values.shape == views.residual.shape == (2, *SHAPE)
        eps = 1e-5  # s: the smoothed L1's (estimator.losses.robust)
        np.testing.assert_allclose(np.sum(np.sqrt(views.residual**2 + eps**2) - eps), loss(np.asarray(flow))[0],
                                   rtol=1e-9)


def test_the_residual_is_smaller_at_the_truth_than_at_zero_on_smoothed_surfaces(easy):
    at_truth = nv.surface_views(easy, "filled_gaussian", easy.true_flow)
    at_zero = nv.surface_views(easy, "filled_gaussian", np.zeros(2))
    assert np.abs(at_truth.residual).mean() < 0.5 * np.abs(at_zero.residual).mean()
    images = nv.surface_images(at_truth)
    assert len(images) == 6
    for caption, rgb in images:
        assert caption and rgb.shape == (*SHAPE, 3) and rgb.dtype == np.uint8 and np.ptp(rgb) > 0


def test_masked_surfaces_show_grey_where_undefined():
    slow_bars = nv.simulate_plane("bars", 0.2, 0.0, tau=0.015, dt=0.005, threshold=0.2, shot_noise_rate=0.0,
                                  threshold_mismatch=0.0, shape=SHAPE)
    views = nv.surface_views(slow_bars, "paper", np.zeros(2))
    undefined = np.isnan(views.surface.values[0])
    assert undefined.any()
    rgb = nv.surface_images(views)[0][1]
    assert np.all(rgb[undefined] == rgb[undefined][0]) and np.ptp(rgb[~undefined]) > 0


def test_the_image_of_warped_events_is_sharper_at_the_truth(easy):
    at_zero, at_truth = nv.warped_images(easy, easy.true_flow)
    assert at_zero.shape == at_truth.shape == SHAPE
    assert at_truth.var() > 1.5 * at_zero.var()
    captions = nv.warped_image_captions((at_zero, at_truth), easy.true_flow)
    assert [rgb.shape for _, rgb in captions] == [(*SHAPE, 3)] * 2


def test_the_variance_landscape_thins_a_large_window_to_its_event_budget(easy, monkeypatch):
    monkeypatch.setattr(nv, "VARIANCE_EVENT_BUDGET", 1000)
    assert nv.make_notebook_loss("variance", easy).n_events <= 1000


def test_the_event_cloud_draws_the_window(easy):
    figure = nv.event_cloud_figure(easy)
    assert isinstance(figure, Figure) and len(figure.axes) == 1
    assert figure.axes[0].collections[0].get_offsets().shape[0] > 100


def test_coloured_maps_nan_to_grey_and_clips_to_the_range():
    rgb = nv.coloured(np.array([[np.nan, -5.0, 0.5, 5.0]]), "gray", 0.0, 1.0)
    assert rgb.shape == (1, 4, 3) and rgb.dtype == np.uint8
    assert len(set(rgb[0, 0])) == 1 and rgb[0, 1].tolist() == [0, 0, 0] and rgb[0, 3].tolist() == [255] * 3
