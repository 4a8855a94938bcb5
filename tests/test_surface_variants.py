"""Laws of the time-surface variants: what undefined pixels hold, smoothing, the loss's terms,
one minimum in the single-flow landscape, and where the gradient points at an edge."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from _surface_scenes import WINDOW, catalogue_scene, plane, simulate_window, sprite
from estimator import make_loss
from estimator.representation import (
    BLUR_TRUNCATE, DEFAULT_SURFACE_VARIANT, SURFACE_VARIANTS, EventArrays, SurfaceVariant, available_surface_variants,
    gaussian_weights, surface_pair, surface_variant, time_surfaces,
)
from estimator.solvers.patch import loss_landscape

TAU = WINDOW.tau
SMOOTHED = ["filled_gaussian", "filled_normalised_convolution"]
"""The filled and smoothed variants: the candidates for a default."""
CANDIDATE = "filled_gaussian"
"""The variant the gradient-direction bound is asserted for (the measured lead of the issue)."""


def _events(x, y, t, p):
    return EventArrays(np.asarray(x, np.int64), np.asarray(y, np.int64), np.asarray(t, float), np.asarray(p, np.int8))


# -- the registry and the conventions --------------------------------------------------------------------------------


def test_named_variants_are_valid_and_the_default_is_the_papers_rule():
    assert DEFAULT_SURFACE_VARIANT in SURFACE_VARIANTS
    assert SURFACE_VARIANTS["paper"] == SurfaceVariant("masked", "none", 0.0, False)
    assert available_surface_variants() == sorted(SURFACE_VARIANTS)
    assert surface_variant("filled_gaussian") is SURFACE_VARIANTS["filled_gaussian"]
    custom = SurfaceVariant("oldest", "gaussian", 0.7)
    assert surface_variant(custom) is custom
    assert custom.radius == int(np.ceil(BLUR_TRUNCATE * 0.7)) and custom.extends_border


@pytest.mark.parametrize(
    ("fields", "named"),
    [
        (dict(undefined="zero"), "'zero'"), (dict(smoothing="box", sigma=1.0), "'box'"),
        (dict(smoothing="none", sigma=1.0), "sigma=1.0"), (dict(undefined="oldest", smoothing="gaussian"), "sigma"),
        (dict(smoothing="gaussian", sigma=1.5), "undefined='oldest'"),
        (dict(smoothing="normalised_convolution", sigma=np.nan), "sigma"), (dict(normalise_time=1), "normalise_time"),
    ],
)
def test_bad_variants_are_refused_naming_the_value(fields, named):
    with pytest.raises(ValueError, match=named):
        SurfaceVariant(**fields)


def test_unknown_variant_name_lists_the_known_ones():
    with pytest.raises(ValueError, match="'blurred'.*filled_gaussian"):
        surface_variant("blurred")
    with pytest.raises(ValueError, match="'blurred'"):
        make_loss("surface_matching", _events([1], [1], [WINDOW.t0], [1]), (4, 4), WINDOW, variant="blurred")


def test_filled_surface_holds_the_oldest_time_where_no_event_and_the_latest_elsewhere():
    events = _events([1, 1, 2], [0, 0, 1], [0.06, 0.08, 0.09], [1, 1, -1])
    paper = time_surfaces(events, (2, 3), t_ref=0.1, tau=TAU, variant="paper")
    filled = time_surfaces(events, (2, 3), t_ref=0.1, tau=TAU, variant="filled")
    assert filled.variant == SURFACE_VARIANTS["filled"] and filled.defined.all()
    np.testing.assert_array_equal(filled.values[paper.defined], paper.values[paper.defined])
    np.testing.assert_array_equal(filled.values[~paper.defined], -TAU)
    assert paper.values[0, 0, 1] == pytest.approx(0.08 - 0.1)


def test_gaussian_surface_is_the_blurred_age_and_exactly_the_oldest_time_out_of_reach():
    variant = SURFACE_VARIANTS["filled_gaussian"]
    events = _events([20], [15], [0.09], [1])
    surface = time_surfaces(events, (31, 41), t_ref=0.1, tau=TAU, variant=variant).values[0]
    taps = gaussian_weights(variant.sigma)
    age = 0.09 - 0.1 + TAU
    centre = taps[taps.size // 2]
    assert surface[15, 20] == pytest.approx(-TAU + age * centre * centre, rel=1e-12)
    reach = variant.radius
    far = np.ones_like(surface, bool)
    far[15 - reach:15 + reach + 1, 20 - reach:20 + reach + 1] = False
    assert np.all(surface[far] == -TAU)
    np.testing.assert_allclose(surface, surface[::-1, ::-1], rtol=1e-12)  # symmetric taps about the event


def test_gaussian_surface_reads_beyond_the_border_as_the_nearest_pixel():
    # A surface that is constant along x stays constant after the blur, up to the border.
    events = _events(np.tile(np.arange(12), 3), np.repeat([2, 3, 4], 12), np.full(36, 0.095), np.ones(36))
    surface = time_surfaces(events, (9, 12), t_ref=0.1, tau=TAU, variant="filled_gaussian").values[0]
    np.testing.assert_allclose(surface, surface[:, :1] * np.ones((1, 12)), rtol=1e-12)


@pytest.mark.parametrize("name", ["normalised_convolution", "filled_normalised_convolution"])
def test_normalised_convolution_of_one_time_is_that_time_where_the_kernel_reaches(name):
    variant = SURFACE_VARIANTS[name]
    events = _events([5, 6, 9], [5, 5, 6], [0.093, 0.093, 0.093], [1, 1, 1])
    surface = time_surfaces(events, (24, 30), t_ref=0.1, tau=TAU, variant=variant).values[0]
    reach = variant.radius
    near = np.zeros_like(surface, bool)  # the separable kernel reaches a square of side 2 reach + 1
    for x, y in ((5, 5), (6, 5), (9, 6)):
        near[max(y - reach, 0):y + reach + 1, max(x - reach, 0):x + reach + 1] = True
    np.testing.assert_allclose(surface[near], 0.093 - 0.1, rtol=1e-9)
    if variant.undefined == "masked":
        assert np.isnan(surface[~near]).all()
    else:
        assert np.all(surface[~near] == -TAU)


def test_time_normalisation_divides_by_tau():
    events = _events([0, 3], [1, 2], [0.07, 0.099], [1, -1])
    seconds = time_surfaces(events, (4, 5), t_ref=0.1, tau=TAU, variant="filled_gaussian").values
    in_tau = time_surfaces(events, (4, 5), t_ref=0.1, tau=TAU,
                           variant=SurfaceVariant("oldest", "gaussian", 1.5, normalise_time=True)).values
    np.testing.assert_allclose(in_tau, seconds / TAU, rtol=1e-12)
    assert in_tau.min() >= -1.0 and in_tau.max() <= 0.0


def test_surface_pair_is_the_two_surfaces_of_the_window():
    rng = np.random.default_rng(2)
    n = 300
    times = rng.uniform(WINDOW.start - 0.01, WINDOW.end + 0.01, n)
    events = _events(rng.integers(0, 9, n), rng.integers(0, 7, n), times, rng.choice([-1, 1], n))
    for name in SURFACE_VARIANTS:
        surface, shifted = surface_pair(events, (7, 9), WINDOW, name)
        alone = time_surfaces(events, (7, 9), t_ref=WINDOW.t0, tau=TAU, variant=name)
        np.testing.assert_allclose(surface.values, alone.values, rtol=1e-12, atol=1e-15)
        later = time_surfaces(events, (7, 9), t_ref=WINDOW.end, tau=TAU, variant=name)
        np.testing.assert_allclose(shifted.values, later.values, rtol=1e-9, atol=1e-15)
        assert (surface.t_ref, shifted.t_ref, shifted.variant) == (WINDOW.t0, WINDOW.end, surface_variant(name))


# -- the loss's terms ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", [n for n, v in SURFACE_VARIANTS.items() if v.extends_border])
@given(seed=st.integers(0, 2**32 - 1), whole=st.tuples(st.integers(-9, 9), st.integers(-9, 9)),
       other=st.floats(-3, 3))
def test_filled_loss_is_continuous_where_the_masked_loss_drops_terms(name, seed, whole, other):
    # Crossing an integer offset moves every term to the next cell; with the border replicated
    # no term leaves, so the loss does not jump (it is Lipschitz in u), even far beyond the image.
    rng = np.random.default_rng(seed)
    n = 150
    events = _events(rng.integers(0, 8, n), rng.integers(0, 7, n), rng.uniform(WINDOW.start, WINDOW.end, n),
                     rng.choice([-1, 1], n))
    loss = make_loss("surface_matching", events, (7, 8), WINDOW, variant=name, normalise=True)
    eps = 1e-9
    for axis in (0, 1):
        below, above = np.array([other, other]), np.array([other, other])
        below[axis], above[axis] = whole[axis] - eps, whole[axis] + eps
        assert abs(loss(above)[0] - loss(below)[0]) <= 1e-6 * (1 + abs(loss(above)[0]))


# -- one minimum in the single-flow landscape ------------------------------------------------------------------------

GRID = np.round(np.arange(-40, 41) * 0.1, 10)
"""Single flows of the landscapes: +-4 px per dt, step 0.1."""

SHARP_BOUND = 0.1
SMOOTH_BOUND = 0.25
"""px per dt: how far the landscape minimum may lie from the truth on sharp and on smooth scenes
(on smooth ones, or the variance landscape's own error plus 0.1 where that is larger)."""

LANDSCAPE_SCENES = {
    "checkerboard": (catalogue_scene("checkerboard"), (1.0, 0.0), "sharp"),
    "brick": (catalogue_scene("brick"), (1.0, 0.0), "smooth"),
    "grass": (catalogue_scene("grass"), (1.0, 0.0), "smooth"),
    "gravel": (catalogue_scene("gravel"), (1.0, 0.0), "smooth"),
    "slow-brick": (plane({"kind": "photo", "name": "brick"}, (0.3, -0.2)), (0.3, -0.2), "smooth"),
    "camera": (plane({"kind": "photo", "name": "camera"}, (1.7, 0.8)), (1.7, 0.8), "smooth"),
    "coins": (plane({"kind": "photo", "name": "coins"}, (-1.2, 0.6)), (-1.2, 0.6), "smooth"),
    "noise": (plane({"kind": "noise", "width": 256, "height": 256, "seed": 3, "scale": 2.0}, (0.6, -1.4)),
              (0.6, -1.4), "smooth"),
    "tilted-checker": (sprite({"kind": "checkerboard", "width": 200, "height": 200, "square": 11}, (200, 200),
                              (-0.9, -1.6), (48, 36), (72, 96), angle=0.45), (-0.9, -1.6), "sharp"),
}
"""The catalogue's textured scenes (at 96 x 72) and five of this file's own: a slow photo (where the
masked sum put its minimum 5 to 6.5 px off), two more photos, smooth noise, a sharp checkerboard
turned by 0.45 rad. Truths in px per dt."""


def _strict_minima(landscape: np.ndarray) -> np.ndarray:
    """Grid points lower than each of their (up to 8) neighbours, as (row, col) pairs."""
    padded = np.pad(landscape, 1, constant_values=np.inf)
    h, w = landscape.shape
    lower = np.ones(landscape.shape, bool)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dy or dx:
                lower &= landscape < padded[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
    return np.argwhere(lower)


def _grid_error(landscape: np.ndarray, truth) -> float:
    row, col = np.unravel_index(np.argmin(landscape), landscape.shape)
    return float(np.hypot(GRID[col] - truth[0], GRID[row] - truth[1]))


@pytest.fixture(scope="module")
def landscape_events():
    return {name: simulate_window(scene) for name, (scene, _, _) in LANDSCAPE_SCENES.items()}


@pytest.mark.parametrize("variant", SMOOTHED)
@pytest.mark.parametrize("scene", sorted(LANDSCAPE_SCENES))
def test_single_flow_landscape_has_one_minimum_near_the_truth(landscape_events, scene, variant):
    events, shape = landscape_events[scene]
    _, truth, kind = LANDSCAPE_SCENES[scene]
    landscape = loss_landscape(make_loss("surface_matching", events, shape, WINDOW, variant=variant), GRID, GRID)
    minima = _strict_minima(landscape)
    assert len(minima) == 1, f"{len(minima)} strict minima at {[(GRID[c], GRID[r]) for r, c in minima[:6]]}"
    error = _grid_error(landscape, truth)
    if kind == "sharp":
        assert error <= SHARP_BOUND
    elif error > SMOOTH_BOUND:  # the variance landscape is the reference for what the texture allows
        variance = loss_landscape(make_loss("variance", events, shape, WINDOW), GRID, GRID)
        assert error <= _grid_error(variance, truth) + 0.1


def test_masked_sum_has_many_minima_on_a_photo(landscape_events):
    # The failure the filled variants fix, pinned so that the landscape test above is known to see it.
    events, shape = landscape_events["slow-brick"]
    landscape = loss_landscape(make_loss("surface_matching", events, shape, WINDOW, variant="paper"), GRID, GRID)
    assert len(_strict_minima(landscape)) > 10


# -- where the gradient points at an edge ----------------------------------------------------------------------------

EDGE_FRAME = (64, 64)
EDGE_CASES = 12
FLOWS_PER_CASE = 24
DIRECTION_RATE = 0.99


def _edge_scene(kind: str, theta: float, flow, rng) -> dict:
    """A line segment (3 x 28 px) or the straight edge of a large square, its normal at ``theta``, near the centre."""
    normal = np.array([np.cos(theta), np.sin(theta)])
    centre = np.array(EDGE_FRAME[::-1], float) / 2 + rng.uniform(-3, 3, 2)
    if kind == "segment":
        size = (3, 28)
    else:
        size = (200, 200)
        centre = centre - normal * 100
    return sprite({"kind": "uniform", "width": size[0], "height": size[1], "value": 0.8}, size, flow, centre,
                  EDGE_FRAME, angle=theta)


@pytest.fixture(scope="module")
def gradient_directions():
    """For each loss, the fraction of wrong flows at which minus the gradient's normal component points to the truth.

    Wrong flows: the truth plus ``d`` along the edge normal, ``0.25 <= |d| <= 2`` px per dt, plus up to
    0.5 px per dt along the edge, on 6 segments and 6 edges at random angles and motions.
    """
    rng = np.random.default_rng(11)
    names = [f"surface_matching:{v}" for v in SURFACE_VARIANTS] + ["variance"]
    right = dict.fromkeys(names, 0)
    total = 0
    for case in range(EDGE_CASES):
        theta = rng.uniform(0, np.pi)
        normal = np.array([np.cos(theta), np.sin(theta)])
        along = np.array([-normal[1], normal[0]])
        flow = rng.uniform(0.5, 2.0) * normal + rng.uniform(-0.5, 0.5) * along
        events, shape = simulate_window(_edge_scene(("segment", "edge")[case % 2], theta, flow, rng), seed=case)
        losses = {f"surface_matching:{v}": make_loss("surface_matching", events, shape, WINDOW, variant=v)
                  for v in SURFACE_VARIANTS}
        losses["variance"] = make_loss("variance", events, shape, WINDOW)
        for _ in range(FLOWS_PER_CASE):
            d = rng.uniform(0.25, 2.0) * rng.choice([-1.0, 1.0])
            wrong = flow + d * normal + rng.uniform(-0.5, 0.5) * along
            total += 1
            for name, loss in losses.items():
                right[name] += int(float(loss(wrong)[1] @ normal) * d > 0)
    return {name: count / total for name, count in right.items()}


def test_gradient_points_back_across_an_edge(gradient_directions, record_property):
    for name, rate in gradient_directions.items():
        record_property(name, rate)
    print("fraction of wrong flows where -gradient points to the truth across the edge:", gradient_directions)
    assert gradient_directions[f"surface_matching:{CANDIDATE}"] >= DIRECTION_RATE
