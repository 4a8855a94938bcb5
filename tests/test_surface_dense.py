"""Laws of the dense surface-matching solver across time-surface variants: it cannot run away on a
sparse window, coarse levels do not alias a fine grating, and it commutes with the symmetries of the
events (polarity, order, translation, mirror, rotation, time offset)."""

from __future__ import annotations

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from _surface_scenes import WINDOW, event_pixels, plane, simulate_window, sprite
from estimator import Window
from estimator.representation import SURFACE_VARIANTS, EventArrays
from estimator.solvers.dense_surface_matching import (
    SELECTION_ORDER, DenseParams, coarsest_step, dense_surface_matching_flow,
)

EXAMPLES = max(3, settings().max_examples // 5)
"""Hypothesis examples per symmetry law: each simulates a scene and solves it several times."""
SYMMETRY_FRAME = (96, 96)
"""Square, sides a multiple of the default coarsest step (8 px), so mirrors and rotations map the
pyramid's blocks onto blocks."""
FILLED = [name for name, v in SURFACE_VARIANTS.items() if v.extends_border]


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """Run this module on one numba thread (results do not depend on it; a shared machine runs it faster)."""
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(before)


def _solve(events, shape, variant, window=WINDOW, **options):
    return dense_surface_matching_flow(events, shape, window, DenseParams(variant=variant, **options))


# -- scenes for the symmetry laws ------------------------------------------------------------------------------------


@st.composite
def away_from_borders(draw):
    """A textured sprite moving by 0.5 to 2 px per dt whose events stay 16 px inside the frame.

    Its texture is smooth noise, a checkerboard or oblique bars, 24 to 36 px a side; it sweeps at
    most 22 px over the window, and that sweep is centred within 2 px of the frame centre. The solver's region
    (events grown by the variant's reach and rounded out to 8 px) then lies inside the frame with
    room for a translation by 8 px either way.
    """
    size = (draw(st.integers(24, 36)), draw(st.integers(24, 36)))
    kind = draw(st.sampled_from(["noise", "checkerboard", "bars"]))
    texture = {"kind": kind, "width": size[0], "height": size[1]}
    texture |= {"noise": {"seed": draw(st.integers(0, 99)), "scale": 2.0}, "checkerboard": {"square": 6},
                "bars": {"period": 7.0, "duty": 0.4, "angle": 0.6}}[kind]
    speed, heading = draw(st.floats(0.5, 2.0)), draw(st.floats(0.0, 2 * np.pi))
    flow = (speed * np.cos(heading), speed * np.sin(heading))
    # over the window the sprite sweeps from its place at t0 - tau to t0 + dt: centre that sweep
    centre = (48 + 4.5 * flow[0] + draw(st.integers(-2, 2)), 48 + 4.5 * flow[1] + draw(st.integers(-2, 2)))
    events, shape = simulate_window(sprite(texture, size, flow, centre, SYMMETRY_FRAME))
    inside = WINDOW.contains(events.t)
    assert events.x[inside].min() >= 16 and events.x[inside].max() < 80
    assert events.y[inside].min() >= 16 and events.y[inside].max() < 80
    return events, draw(st.sampled_from(sorted(SURFACE_VARIANTS)))


def _changes(flow, other, mask):
    distance = np.linalg.norm(flow - other, axis=-1)[mask]
    return float(distance.mean()), float(distance.max())


@settings(max_examples=EXAMPLES)
@given(scene=away_from_borders(), seed=st.integers(0, 2**32 - 1))
def test_swapped_polarities_reordered_events_and_whole_step_translations_give_the_same_flow_bit_for_bit(
    scene, seed,
):
    events, variant = scene
    flow = _solve(events, SYMMETRY_FRAME, variant).flow
    swapped = EventArrays(events.x, events.y, events.t, (-events.p).astype(np.int8))
    np.testing.assert_array_equal(_solve(swapped, SYMMETRY_FRAME, variant).flow, flow)
    order = np.random.default_rng(seed).permutation(events.t.size)
    np.testing.assert_array_equal(_solve(EventArrays(*(a[order] for a in events)), SYMMETRY_FRAME, variant).flow, flow)
    step = coarsest_step(DenseParams())
    for dx, dy in ((step, 0), (-step, step), (0, -step)):
        moved = _solve(EventArrays(events.x + dx, events.y + dy, events.t, events.p), SYMMETRY_FRAME, variant)
        # compare where both fields are the solver's own (inside both regions, away from the frame border)
        np.testing.assert_array_equal(moved.flow[24 + dy:72 + dy, 24 + dx:72 + dx], flow[24:72, 24:72])


MIRROR_MEAN, MIRROR_MAX = 0.01, 0.05
"""px per dt: the largest mean and single-pixel change of the flow under a mirror or a rotation."""


@settings(max_examples=EXAMPLES)
@given(scene=away_from_borders())
def test_mirrored_and_rotated_events_give_the_mirrored_and_rotated_flow(scene):
    events, variant = scene
    h, w = SYMMETRY_FRAME
    mask = event_pixels(events, SYMMETRY_FRAME)
    flow = _solve(events, SYMMETRY_FRAME, variant).flow
    mirrored = _solve(EventArrays(w - 1 - events.x, events.y, events.t, events.p), SYMMETRY_FRAME, variant).flow
    back = mirrored[:, ::-1] * [-1.0, 1.0]  # x -> W-1-x, flow_x -> -flow_x
    mean, largest = _changes(flow, back, mask)
    assert mean <= MIRROR_MEAN and largest <= MIRROR_MAX
    # a quarter turn: (x, y) -> (H-1-y, x) on a W x H frame, flow (u, v) -> (-v, u)
    turned = _solve(EventArrays(h - 1 - events.y, events.x, events.t, events.p), (w, h), variant).flow
    back = np.stack([turned[..., 1], -turned[..., 0]], axis=-1).transpose(1, 0, 2)[::-1]
    mean, largest = _changes(flow, back, mask)
    assert mean <= MIRROR_MEAN and largest <= MIRROR_MAX


TICK = 2.0**-20
"""A sensor clock of about 0.95 us: its multiples, and their sums with offsets below 2**31 s, are exact in float64."""
OFFSET_MEAN, OFFSET_MAX = 1e-3, 1e-2
"""px per dt: the change allowed when the offset timestamps are rounded (see the test)."""


@settings(max_examples=EXAMPLES)
@given(scene=away_from_borders(), ticks=st.integers(0, int(2e9 / TICK)), offset=st.floats(0.0, 2e9))
def test_a_time_offset_changes_the_flow_only_through_the_rounding_of_the_timestamps(scene, ticks, offset):
    events, variant = scene
    clocked = EventArrays(events.x, events.y, np.round(events.t / TICK) * TICK, events.p)
    t0 = (np.round(WINDOW.t0 / TICK) + 0.5) * TICK  # half a tick: no event on a window boundary
    window = Window(t0, WINDOW.tau, WINDOW.dt)
    flow = _solve(clocked, SYMMETRY_FRAME, variant, window).flow
    # exact sums: the same flow, bit for bit
    exact = ticks * TICK
    shifted = EventArrays(clocked.x, clocked.y, clocked.t + exact, clocked.p)
    np.testing.assert_array_equal(
        _solve(shifted, SYMMETRY_FRAME, variant, Window(t0 + exact, WINDOW.tau, WINDOW.dt)).flow, flow)
    # any offset: each timestamp is rounded by up to 1.2e-7 s (half an ulp at 2e9 s, 2.4e-5 dt);
    # measured, this moves single pixels by up to 1.5e-3 px per dt on sharp scenes
    rounded = EventArrays(clocked.x, clocked.y, clocked.t + offset, clocked.p)
    moved = _solve(rounded, SYMMETRY_FRAME, variant, Window(t0 + offset, WINDOW.tau, WINDOW.dt)).flow
    mean, largest = _changes(flow, moved, event_pixels(clocked, SYMMETRY_FRAME, window))
    if SURFACE_VARIANTS[variant].smoothing != "none":
        assert mean <= OFFSET_MEAN and largest <= OFFSET_MAX


# -- no runaway on a sparse window -----------------------------------------------------------------------------------

SPARSE_SCENES = {
    "moon-slow": (plane({"kind": "photo", "name": "moon", "blur": 1.5}, (-0.2, -0.2), (96, 128)), (-0.2, -0.2)),
    "moon": (plane({"kind": "photo", "name": "moon", "blur": 1.0}, (0.3, -0.1), (96, 128)), (0.3, -0.1)),
    "camera": (plane({"kind": "photo", "name": "camera", "blur": 3.0, "low": 0.35, "high": 0.65}, (-0.2, -0.2),
                     (96, 128)), (-0.2, -0.2)),
    "coins": (plane({"kind": "photo", "name": "coins", "blur": 3.0, "low": 0.35, "high": 0.65}, (0.3, -0.1),
                    (96, 128)), (0.3, -0.1)),
}
"""Smooth photographs moving slowly, simulated from 0 s: 160 to 500 events in the window. On camera and coins
the solver before this change (masked, no final check) ran to an AEE of 0.55 and 0.71 px per dt."""

SPARSE_FAILS = {("camera", "filled_normalised_convolution"), ("coins", "filled_normalised_convolution"),
                ("moon-slow", "normalised_convolution")}
"""Known to fail the sparse law, strictly: the coarse start or the solution wins the final check with an
objective genuinely below the zero field's and an AEE of 0.52, 0.70 and 0.71 px per dt, against the zero
field's 0.28, 0.32 and 0.28. On so few events (160 to 500) the normalised-convolution surfaces' objective
prefers a wrong flow to the right one; a better minimiser finds it (the equal steps used before this change
failed to, and the moon-slow case passed then)."""


@pytest.fixture(scope="module")
def sparse_events():
    return {name: simulate_window(scene, start=0.0) for name, (scene, _) in SPARSE_SCENES.items()}


@pytest.mark.parametrize("scene, variant", [
    pytest.param(scene, variant, marks=[pytest.mark.xfail(strict=True)] if (scene, variant) in SPARSE_FAILS else [])
    for scene in sorted(SPARSE_SCENES) for variant in SURFACE_VARIANTS
])
def test_sparse_window_is_no_worse_than_the_zero_field(sparse_events, scene, variant):
    events, shape = sparse_events[scene]
    truth = np.array(SPARSE_SCENES[scene][1])
    mask = event_pixels(events, shape)
    assert 100 <= mask.sum() <= 800
    result = _solve(events, shape, variant)
    aee = np.linalg.norm(result.flow[mask] - truth, axis=1).mean()
    assert aee <= np.linalg.norm(truth) + 1e-12, result.info["selected"]


@pytest.mark.parametrize("variant", ["paper", "filled_gaussian"])
def test_final_check_returns_the_candidate_of_least_objective(sparse_events, variant):
    events, shape = sparse_events["camera"]
    result = _solve(events, shape, variant)
    objective = result.info["objective"]
    assert set(objective) == set(result.info["data_energy"]) == set(SELECTION_ORDER)
    assert objective[result.info["selected"]] == min(objective.values())
    assert objective["zero"] == result.info["data_energy"]["zero"]  # no TV
    if result.info["selected"] == "zero":
        np.testing.assert_array_equal(result.flow, 0.0)


# -- slow photographs: the solution beats the zero field ------------------------------------------------------------

SLOW_PHOTOS = {
    "camera": (plane({"kind": "photo", "name": "camera"}, (0.24, 0.18), (96, 128)), (0.24, 0.18)),
    "coins": (plane({"kind": "photo", "name": "coins"}, (-0.18, 0.24), (96, 128)), (-0.18, 0.24)),
}
"""Photos moving 0.3 px per dt, dense windows (2 400 and 4 300 pixels with events), as own_camera_slow and
own_coins_slow at test size. With equal primal and dual steps the solver's solution had a higher objective
than the zero field on coins (1.23 times, filled_gaussian; 1.08, paper) and the zero field was returned."""


@pytest.fixture(scope="module")
def slow_photos():
    return {name: simulate_window(scene) for name, (scene, _) in SLOW_PHOTOS.items()}


SLOW_PHOTO_FAILS = {("coins", "paper")}
"""Known to fail, strictly: the paper's masked surfaces return a field whose objective is 0.63 times the zero
field's but whose AEE, 0.19 px per dt, is over half the speed (0.15). With equal primal and dual steps (before
:data:`~estimator.solvers.dense_surface_matching.DEFAULT_STEP_RATIO`) coins with filled_gaussian and camera with
the paper's surfaces failed too: the zero field was returned, or an AEE of 0.18."""


@pytest.mark.parametrize("photo, variant", [
    pytest.param(photo, variant, marks=[pytest.mark.xfail(strict=True)] if (photo, variant) in SLOW_PHOTO_FAILS else [])
    for photo in sorted(SLOW_PHOTOS) for variant in ("paper", "filled_gaussian")
])
def test_slow_photo_gives_a_field_of_lower_objective_than_the_zero_field(slow_photos, photo, variant):
    events, shape = slow_photos[photo]
    truth = np.array(SLOW_PHOTOS[photo][1])
    result = _solve(events, shape, variant)
    objective = result.info["objective"]
    assert result.info["selected"] != "zero", objective
    assert objective[result.info["selected"]] <= 0.95 * objective["zero"], objective  # measured 0.57 to 0.93
    mask = event_pixels(events, shape)
    aee = np.linalg.norm(result.flow[mask] - truth, axis=1).mean()
    assert aee <= 0.5 * np.linalg.norm(truth), (aee, result.info["selected"])  # measured 0.08 to 0.09 where it holds


# -- no aliasing of a fine grating -----------------------------------------------------------------------------------

GRATING_FRAME = (128, 128)
"""The smallest frame with 4 pyramid levels (its coarsest is 16 x 16)."""
GRATING_BOUND = 0.3
"""px per dt: mean error of the flow across the stripes, for the filled variants without or with a Gaussian."""
ALIASING_BOUND = 1.0
"""px per dt: the same for every filled variant (measured: normalised convolution 0.30 with 2 levels on
the oblique bars). An aliased level sends the flow 3 px per dt and more off."""


@pytest.fixture(scope="module", params=[0.0, 0.4], ids=["upright", "oblique"])
def grating(request):
    angle = request.param
    normal = np.array([np.cos(angle), np.sin(angle)])
    texture = {"kind": "bars", "width": 256, "height": 256, "period": 8.0, "duty": 0.5, "angle": angle}
    events, shape = simulate_window(plane(texture, 2.5 * normal, GRATING_FRAME, border="repeat"))
    mask = event_pixels(events, shape)
    mask[:8], mask[-8:], mask[:, :8], mask[:, -8:] = False, False, False, False
    return events, shape, normal, mask


@pytest.mark.parametrize("n_levels", [1, 2, 3, 4])
@pytest.mark.parametrize("variant", FILLED)
def test_fine_grating_is_not_aliased_at_any_pyramid_depth(grating, variant, n_levels):
    # Bars of 8 px period moving 2.5 px per dt across themselves: at 1/4 scale the period is 2 px, at
    # 1/8 one pixel. Without the anti-aliasing blur the filled variant's 3-level estimate was 3.3 px
    # per dt off (and the masked paper variant's, which is never blurred, 5.2).
    events, shape, normal, mask = grating
    result = _solve(events, shape, variant, n_levels=n_levels)
    assert len(result.info["level_shapes"]) == n_levels
    error = np.abs(result.flow[mask] @ normal - 2.5).mean()
    nc = SURFACE_VARIANTS[variant].smoothing == "normalised_convolution"
    assert error < (ALIASING_BOUND if nc else GRATING_BOUND)


# -- the region ------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("variant", ["paper", "filled_gaussian"])
def test_region_is_the_events_box_grown_by_the_reach_and_rounded_to_the_coarsest_step(variant):
    texture = {"kind": "checkerboard", "width": 20, "height": 16, "square": 5}
    events, shape = simulate_window(sprite(texture, (20, 16), (1.0, -0.5), (50, 40), SYMMETRY_FRAME))
    result = _solve(events, shape, variant)
    (top, bottom), (left, right) = result.info["region"]
    step = coarsest_step(DenseParams())
    reach = SURFACE_VARIANTS[variant].radius + 1
    inside = WINDOW.contains(events.t)
    ys, xs = events.y[inside], events.x[inside]
    assert all(edge % step == 0 for edge in (top, bottom, left, right))
    assert top <= ys.min() - reach and bottom >= ys.max() + 1 + reach
    assert left <= xs.min() - reach and right >= xs.max() + 1 + reach
    assert bottom - top < ys.max() - ys.min() + 1 + 2 * (reach + step)
    assert not result.data_mask[:top].any() and not result.data_mask[:, right:].any()
    # beyond the region the flow continues its border
    np.testing.assert_array_equal(result.flow[:top, left:right], np.broadcast_to(result.flow[top, left:right],
                                                                                 (top, right - left, 2)))


# -- no runaway on a short window (why the dense default is not the paper's variant) ----------------------------------

SHORT_WINDOW = Window(0.08, tau=0.025, dt=0.005)
"""A window of the tau x dt study, outside the paper's tau = 50 ms that chose between the variants."""
RUNAWAY_BOUND = 0.5
"""px per dt: the catalogue scenes move 1 px per dt; measured, the default gives 0.063 and 0.069 here."""


@pytest.fixture(scope="module")
def short_windows():
    from tsmsim.experiments.cases import simulate_case
    from tsmsim.scene import load_scene

    return {name: simulate_case(load_scene(name), SHORT_WINDOW) for name in ("checkerboard_blurred", "brick")}


@pytest.mark.parametrize("scene", ["checkerboard_blurred", "brick"])
def test_the_dense_default_does_not_run_away_on_a_short_window(short_windows, scene):
    from estimator import DEFAULT_DENSE_VARIANT, estimate_flow
    from estimator.metrics import average_endpoint_error

    case = short_windows[scene]
    flows = {variant: estimate_flow(case.events, case.events.shape, case.window, method="surface_matching",
                                    variant=variant).flow for variant in (DEFAULT_DENSE_VARIANT, "paper")}
    errors = {variant: average_endpoint_error(flow, case.truth, case.mask) for variant, flow in flows.items()}
    assert errors[DEFAULT_DENSE_VARIANT] <= RUNAWAY_BOUND, errors
    # the paper's masked sum, the lowest median at tau = 50 ms, runs away here (measured 15.1 and 1.13)
    assert errors["paper"] > 2 * RUNAWAY_BOUND, errors
