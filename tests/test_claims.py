"""The paper's claims (Nagata, Sekikawa and Aoki, Sensors 2021) as properties of simulated windows.

Every case is drawn by :mod:`tsmsim.testing.strategies`: a texture, a motion, the simulator's noise-free
events of the paper's window (tau 50 ms, dt 5 ms, t0 60 ms, 48 x 64 px) and their exact truth. Flows are
in px per dt. Three losses are held to each claim: ``sm_default`` (surface matching, the default
``filled_gaussian`` surfaces), ``sm_paper`` (the paper's masked loss) and ``variance`` (contrast
maximisation). Where a claim does not hold for a method, the test asserts what does hold and the figure
is given here; every bound is a module constant with its measured figures (CI profile, 25 examples,
derandomised; thorough profile, 500). Run with ``-s`` to print the figures of a run.

1. **Exactness on simulator output.** On sharp-edged scenes (step edges, checkerboards, bars, segments,
   dots; no blur; parallel edges at least :data:`MIN_EDGE_SPACING_PX` apart) translating by a whole
   number of px per dt (1 to 3 px), ``S'(x + u) = S(x)`` holds
   at the true flow up to the simulator's interpolation of crossing times between renders (which lie
   at most 0.5 px of motion apart, ``DEFAULT_MAX_DISPLACEMENT``): see :data:`MEDIAN_RESIDUAL_PX`,
   :data:`WITHIN_RENDER_STEP`. The exceptions are pixels whose burst of events straddles a window end
   (the edge arrives at ``t0`` or ``t0 + dt``): a crossing interpolated a fraction of a render step
   late falls past ``t0 + dt`` and the pixel's shifted surface holds an edge 5 to 10 dt older (or,
   filled, ``-tau``). The paper's mask drops those terms; the filled surfaces keep them and the Gaussian
   spreads them, which is why the default's bounds are looser and why its mean loss at the truth can
   exceed its loss behind the truth on an edge at 2 to 3 px per dt (:data:`HIGHER_AWAY_RATE`).
2. **Accuracy.** The per-patch flow (``estimate_patch_flow``, search radius 4) of random translations
   (0.2 to 3 px per dt) of every texture kind is within :data:`ACCURACY_BOUND` of the truth, per method
   and texture class. For edges, bars and gratings only the normal component is scored (the flow along
   the stripes is unobservable), and periodic textures are scored to the nearest alias of the truth
   (:func:`flow_error`). The variance is the more accurate at the median on photos, checkerboards and
   edges, but fails by px on fast dots (the zero flow) and on 4-px checkerboards and bars; the paper's
   masked sum has no per-patch bound at all (its minimum can run to the search box's corner).
3. **Gradient direction.** At wrong flows near a straight edge or a line segment (0.25 to 2 px per dt
   off along the normal, up to 0.5 along the edge), minus the gradient's normal component points to the
   truth at a rate of at least :data:`GRADIENT_RATE` over 3 drawn edges x 24 flows.
4. **Texture robustness.** The default's single-flow landscape (+-4 px per dt, step 0.1) on photos
   (brick and grass always among the draws) and smooth noise has its minimum within
   :data:`LANDSCAPE_BOUND` of the truth and at most :data:`MAX_MINIMA` strict minima; on checkerboards its
   minimum is near the truth but not unique (aliases of the period). The variance's minimum and the
   paper loss's minima are measured and reported (:data:`LANDSCAPE_BOUND`).
5. **Invariances.** A time offset (on a 2**-20 s clock, where the sums are exact), swapped polarities,
   reordered events, a mirror and a quarter turn leave every loss unchanged at generic flows, the
   geometric ones with the flow transformed (:data:`LOSS_RTOL`); the patch flow follows
   exactly where the loss is bit for bit the same (:data:`EXACT_PATCH_FLOW`); elsewhere rounding flips
   near-ties of its grid search.
"""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from estimator import EventArrays, Window, estimate_patch_flow, loss_landscape, make_loss
from estimator.representation import surface_pair
from tsmsim.experiments.landscape import strict_local_minima as strict_minima
from tsmsim.testing import strategies as tst

WINDOW = tst.DEFAULT_WINDOW
"""The paper's window at t0 = 60 ms (tau 50 ms, dt 5 ms)."""
METHODS = {
    "sm_default": ("surface_matching", {}),
    "sm_paper": ("surface_matching", {"variant": "paper"}),
    "variance": ("variance", {}),
}
"""The losses held to each claim: name for ``make_loss`` and its options."""
SEARCH_RADIUS = 4.0
"""px per dt: the patch solver's search box, wider than the fastest drawn motion (3)."""
MIN_PIXELS_WITH_EVENTS = 30
"""Windows with fewer pixels with events (a sprite that left the frame) are not cases."""
MEASURED: dict[str, list[float]] = defaultdict(list)
"""Figures of the run, printed (with ``-s``) when the module ends."""


def examples(divisor: int, least: int) -> int:
    """Examples of an expensive property: the profile's count divided, at least ``least``."""
    return max(least, settings.default.max_examples // divisor)


@pytest.fixture(scope="module", autouse=True)
def print_the_measured_figures():
    yield
    for key in sorted(MEASURED):
        values = np.asarray(MEASURED[key], float)
        print(f"\n{key}: n={values.size} min={values.min():.4g} median={np.median(values):.4g} "
              f"max={values.max():.4g}", end="")


# -- what a drawn texture is -----------------------------------------------------------------------------------------

APERTURE_KINDS = ("step_edge", "ramp_edge", "bars", "grating")
"""Textures with one edge direction: only the flow's normal component is observable."""


def texture_kind(fragment: dict) -> str:
    """The :data:`tsmsim.testing.strategies.TEXTURE_KINDS` entry a fragment was drawn as."""
    if fragment["foreground"]:
        return "line_segments" if fragment["foreground"][0]["texture"]["width"] >= 8 else "dots"
    texture = fragment["background"]["texture"]
    if texture["kind"] == "bars" and texture["period"] > 2 * texture["width"]:  # one bar: one edge
        return "ramp_edge" if texture.get("blur", 0.0) > 0 else "step_edge"
    return texture["kind"]


def is_sharp(fragment: dict) -> bool:
    return fragment["background"]["texture"].get("blur", 0.0) == 0.0


def edge_normal(fragment: dict) -> np.ndarray | None:
    """Unit normal of an edge, bars, a grating or a single segment; None for other textures."""
    kind = texture_kind(fragment)
    if kind in APERTURE_KINDS:
        return unit(fragment["background"]["texture"]["angle"])
    if kind == "line_segments" and len(fragment["foreground"]) == 1:  # long side along x, then turned
        return unit(fragment["foreground"][0]["motion"]["angle"]["values"][0] + math.pi / 2)
    return None


def unit(angle: float) -> np.ndarray:
    return np.array([math.cos(angle), math.sin(angle)])


def flow_error(fragment: dict, flow: np.ndarray, truth: np.ndarray) -> float:
    """Distance (px per dt) from ``flow`` to the nearest flow that moves the texture onto the same picture.

    A checkerboard of square ``s`` is the same picture after a shift by ``(s, s)`` or ``(s, -s)``, bars and
    gratings of period ``P`` after ``P`` along their normal; every such alias of the truth matches the
    events as well as the truth does (the time surfaces of a periodic pattern are periodic), so the error
    is taken to the nearest alias. For edges, bars and gratings only the normal component counts (the
    flow along them is unobservable).
    """
    error = np.asarray(flow, float) - truth
    texture = fragment["background"]["texture"]
    kind = texture_kind(fragment)
    if kind in APERTURE_KINDS:
        normal_error = float(error @ edge_normal(fragment))
        period = texture["period"]
        return abs(normal_error - period * round(normal_error / period))
    if kind == "checkerboard":
        s = texture["square"]
        return min(float(np.hypot(*(error - k * np.array([s, s]) - m * np.array([s, -s]))))
                   for k in range(-2, 3) for m in range(-2, 3))
    return float(np.hypot(*error))


def translation(flow) -> dict:
    return {"kind": "affine", "velocity": [float(flow[0]) / WINDOW.dt, float(flow[1]) / WINDOW.dt]}


def true_flow(motion: dict) -> np.ndarray:
    return np.asarray(motion["velocity"], float) * WINDOW.dt


@st.composite
def translating_textures(draw, fragments=tst.textures(), min_speed=0.2, max_speed=3.0):
    """``(fragment, motion, scene)``: a drawn texture translating at ``min_speed`` to ``max_speed`` px per dt."""
    fragment = draw(fragments)
    motion = draw(tst.motions(("translation",), window=WINDOW, min_speed=min_speed, max_speed=max_speed))
    return fragment, motion, draw(tst.scenes(st.just(fragment), st.just(motion)))


def simulate(scene: dict):
    case = tst.simulate_window(scene, WINDOW)
    assume(case.mask.sum() >= MIN_PIXELS_WITH_EVENTS)
    return case


# -- 1. exactness on simulator output --------------------------------------------------------------------------------

SHARP_KINDS = ("step_edge", "checkerboard", "bars", "line_segments", "dots")
INTEGER_FLOWS = st.tuples(st.integers(-3, 3), st.integers(-3, 3)).filter(lambda uv: 1 <= math.hypot(*uv) <= 3)
"""Whole-pixel flows of 1 to 3 px per dt: the shifted surface is read without bilinear interpolation."""
MIN_EDGE_SPACING_PX = 6.0
"""Least distance between neighbouring parallel edges of a drawn checkerboard or bars (square; the
narrower of bar and gap). An edge's burst of events spans about 1.5 px of motion (its 1-px footprint plus
a render step), so a finer pattern has a burst straddling a window end at almost every pixel: measured
on 4-px bars at (2, 2), 26 % of the paper's terms beyond the render step and a default median of 0.61 px."""
RENDER_STEP_PX = 0.5
"""px of motion between two renders of the simulator (``tsmsim.sensor.sampling.DEFAULT_MAX_DISPLACEMENT``):
crossing times are interpolated within one such step."""

MEDIAN_RESIDUAL_PX = {"paper": 0.25, "filled_gaussian": 0.5}
"""Largest median, over the pixels with events, of ``|S'(x + u) - S(x)|`` at the true flow in px of
motion: ``residual / dt`` times the speed across the edges (``|u . n|`` for an edge or bars, ``|u|``
otherwise). Measured (thorough, 166 draws): paper 0 (median of draws) to 0.17 px; filled_gaussian 0 to
0.46 (a 4-px checkerboard at (0, 3), before :data:`MIN_EDGE_SPACING_PX`: its edge lines straddle the
window ends and the 1.5-px Gaussian reaches every pixel of a square from them); its bound is the render
step."""
WITHIN_RENDER_STEP = {"paper": 0.85, "filled_gaussian": 0.5}
"""Least fraction of those terms within :data:`RENDER_STEP_PX`. Measured: paper 0.88 to 1 (median 1),
filled_gaussian 0.58 to 1 (median 0.98; the blur spreads each straddling pixel's tau-sized mismatch
over its 1.5-px Gaussian); with :data:`MIN_EDGE_SPACING_PX` (thorough, 166 draws): paper 0.91 to 1,
filled_gaussian 0.71 to 1, medians 0 to 0.17 and 0 to 0.09 px, and every wrong flow higher for both."""
HIGHER_AWAY_RATE = {"paper": 0.7, "filled_gaussian": 0.25}
"""Least fraction of 16 wrong flows, 0.25 to 1 px per dt off (along the normal for one-direction
textures), whose mean loss (``normalise=True``) is above the loss at the truth. Measured: paper 0.75 to 1,
median 1; filled_gaussian 0.31 to 1, median 1 (below 1 on step edges at (2, 2), dots at (2, 2), segments
at (1, -1)): a leading-edge pixel that straddles ``t0 + dt`` costs a constant tau, so the loss is flat
behind the truth along the normal and the truth sits 1.5 % above that plateau. The mean loss at the
truth is 0 to 0.17 px on the lead's sprites and up to 0.56 px here (checkerboards at 3 px per dt:
whole edge lines straddle a window end)."""
WRONG_FLOWS_PER_SCENE = 16
EXACTNESS_MIN_PIXELS = 100
"""Fewer pixels with events (a thin segment leaving the frame: 37 terms, 23 % of them at its two ends)
make the fractions above a matter of a few pixels."""


@st.composite
def sharp_scenes_at_whole_pixel_flows(draw):
    fragment = draw(tst.textures(SHARP_KINDS).filter(lambda f: is_sharp(f) and edge_spacing(f) >= MIN_EDGE_SPACING_PX))
    flow = draw(INTEGER_FLOWS)
    return fragment, flow, draw(tst.scenes(st.just(fragment), st.just(translation(flow))))


def edge_spacing(fragment: dict) -> float:
    """px between neighbouring parallel edges of a checkerboard or bars; infinite for other textures."""
    texture = fragment["background"]["texture"]
    if texture_kind(fragment) == "checkerboard":
        return float(texture["square"])
    if texture_kind(fragment) == "bars":
        return texture["period"] * min(texture["duty"], 1 - texture["duty"])
    return math.inf


def residuals_px(case, flow: tuple[int, int], variant: str, speed: float) -> np.ndarray:
    """``|S'(x + u) - S(x)|`` in px of motion at ``speed`` px per dt, over the pixels with events whose
    ``x + u`` is in the image."""
    surface, shifted = surface_pair(case.events, case.shape, WINDOW, variant)
    h, w = case.shape
    u, v = flow
    ys, xs = np.mgrid[0:h, 0:w]
    inside = (xs + u >= 0) & (xs + u < w) & (ys + v >= 0) & (ys + v < h)
    r = shifted.values[:, np.clip(ys + v, 0, h - 1), np.clip(xs + u, 0, w - 1)] - surface.values
    r = r[:, inside & case.mask]
    return np.abs(r[np.isfinite(r)]) / WINDOW.dt * speed


@settings(max_examples=examples(3, 8))
@given(drawn=sharp_scenes_at_whole_pixel_flows(), seed=st.integers(0, 2**16))
def test_time_surfaces_match_at_the_true_flow_and_the_loss_rises_away_from_it(drawn, seed):
    fragment, flow, scene = drawn
    case = simulate(scene)
    assume(case.mask.sum() >= EXACTNESS_MIN_PIXELS)
    truth = np.asarray(flow, float)
    normal = edge_normal(fragment)
    speed = abs(float(truth @ normal)) if normal is not None else math.hypot(*truth)  # across the edges
    assume(speed >= 0.5)  # an edge moving nearly along itself fires too few events to time
    rng = np.random.default_rng(seed)
    offsets = rng.uniform(0.25, 1.0, WRONG_FLOWS_PER_SCENE) * rng.choice([-1.0, 1.0], WRONG_FLOWS_PER_SCENE)
    directions = [normal if normal is not None else unit(a) for a in rng.uniform(0, 2 * np.pi, offsets.size)]
    for variant in ("filled_gaussian", "paper"):
        r = residuals_px(case, flow, variant, speed)
        loss = make_loss("surface_matching", case.events, case.shape, WINDOW, variant=variant, normalise=True)
        at_truth = loss(truth)[0]
        higher = np.mean([loss(truth + d * n)[0] > at_truth for d, n in zip(offsets, directions)])
        MEASURED[f"1 exactness {variant}: median residual px"].append(np.median(r))
        MEASURED[f"1 exactness {variant}: fraction within the render step"].append(np.mean(r <= RENDER_STEP_PX))
        MEASURED[f"1 exactness {variant}: mean loss at truth px"].append(at_truth / WINDOW.dt * speed)
        MEASURED[f"1 exactness {variant}: rate higher away"].append(higher)
        assert np.median(r) <= MEDIAN_RESIDUAL_PX[variant], variant
        assert np.mean(r <= RENDER_STEP_PX) >= WITHIN_RENDER_STEP[variant], variant
        assert higher >= HIGHER_AWAY_RATE[variant], (variant, higher)


# -- 2. accuracy -----------------------------------------------------------------------------------------------------

ACCURACY_CLASSES = {"photo": "photos and noise", "noise": "photos and noise", "checkerboard": "checkerboards",
                    "dots": "sprites", "line_segments": "sprites", "step_edge": "edges and stripes",
                    "ramp_edge": "edges and stripes", "bars": "edges and stripes", "grating": "edges and stripes"}
ACCURACY_BOUND = {
    "photos and noise": {"sm_default": 1.5, "sm_paper": None, "variance": None},
    "checkerboards": {"sm_default": 1.25, "sm_paper": None, "variance": 6.0},
    "fine checkerboards": {"sm_default": None, "sm_paper": None, "variance": 6.0},
    "sprites": {"sm_default": 1.0, "sm_paper": None, "variance": None},
    "edges and stripes": {"sm_default": 1.0, "sm_paper": None, "variance": 4.5},
}
"""Largest error of the patch flow, px per dt (:func:`flow_error`: to the nearest alias of a periodic
texture, the normal component for edges and stripes), per texture class and method; None: no bound holds.
Measured, median / max over the thorough run's 250 draws, scored before aliases were allowed for (which
only lowers errors; CI: 12 draws, all within):

- photos and noise (59): default 0.065 / 0.39, paper 0.18 / 4.8, variance 0.038 / 2.2 (camera, brick);
  a second run (102 draws): default 0.045 / 0.47, paper 5.3 / 6.1 (the corner of the search box),
  variance 0.096 / 3.0 (the zero flow at 3 px per dt); a third (76): default 0.067 / 1.44, variance
  0.099 / 4.8 (a photo at (0, -3)), so the variance has no bound there;
- checkerboards (29): default 0.14 / 1.04 (4-px squares), paper 0.13 / 6.7, variance 0.027 / 5.8
  (4-px squares: an alias of the 8-px period inside the search box); a later run (77): default 0.27 /
  3.0 (4-px squares blurred by 1.5 px at (0, 2): 1.52), variance 0.022 / 3.5. So squares below
  :data:`MIN_EDGE_SPACING_PX` are "fine checkerboards", where the default has no bound;
- sprites, dots and segments over flat ground (77): default 0.025 / 0.26 (0.52 and 0.72 in later runs), paper
  3.2 / 6.5 (its masked sum rewards flows that push the sparse terms off each other), variance 0.026 / 2.2
  and 3.0 in a second run (the zero flow on dots at (-3, 0)), so no bound;
- edges and stripes, normal component (85): default 0.050 / 0.68 (0.82 on a ramp edge at (0.875, 0) in a
  later run), paper 0.057 / 6.2, variance 0.019 / 3.9 (bars of 4-px period).

Over flat ground the default locks to whole-pixel flows (docs/findings.md, "pixel locking": the jump between
fired pixels and the ``-tau`` fill is interpolated bilinearly), so its bound there is one pixel.

The paper's masked sum has no per-patch bound on these full frames: on every class its minimum can run to
the search box's corner (its sum falls as flows push terms off the image), so only its figures are
reported. The variance is the more accurate at the median on photos, checkerboards and edges, and fails by
px on aliased and sparse scenes, where the default holds within a px."""


def accuracy_class(fragment: dict) -> str:
    kind = ACCURACY_CLASSES[texture_kind(fragment)]
    if kind == "checkerboards" and edge_spacing(fragment) < MIN_EDGE_SPACING_PX:
        return "fine checkerboards"
    return kind


@settings(max_examples=examples(2, 10))
@given(drawn=translating_textures())
def test_patch_flow_recovers_random_translations(drawn):
    fragment, motion, scene = drawn
    case = simulate(scene)
    truth = true_flow(motion)
    kind = texture_kind(fragment)
    errors = {}
    for method, (name, options) in METHODS.items():
        loss = make_loss(name, case.events, case.shape, WINDOW, **options)
        errors[method] = flow_error(fragment, estimate_patch_flow(loss, search_radius=SEARCH_RADIUS).flow, truth)
        MEASURED[f"2 accuracy {accuracy_class(fragment)} {method}: error px"].append(errors[method])
    for method, error in errors.items():
        bound = ACCURACY_BOUND[accuracy_class(fragment)][method]
        assert bound is None or error <= bound, (method, kind, truth, errors)


# -- 3. gradient direction at edges ----------------------------------------------------------------------------------

EDGES_PER_EXAMPLE = 3
WRONG_FLOWS_PER_EDGE = 24
GRADIENT_RATE = {"sm_default": 0.8, "sm_paper": 0.5, "variance": 0.5}
"""Least fraction of the wrong flows of :data:`EDGES_PER_EXAMPLE` edges where minus the gradient's
normal component points to the truth. Measured per edge (thorough, 166 edges: 116 step edges, 50
segments): default 0.79 to 1 (median 1; 0.875 over a group of 3); paper and variance 0 to 1 (median 1):
on a few edges every wrong flow's gradient points away (or is zero) for them, so two such edges in one
example would fail their bound. The grouped rates are in docs/findings.md."""


def one_edge(fragment: dict) -> bool:
    kind = texture_kind(fragment)
    single_segment = kind == "line_segments" and len(fragment["foreground"]) == 1
    return (kind == "step_edge" and is_sharp(fragment)) or single_segment


EDGES = translating_textures(tst.textures(("step_edge", "line_segments")).filter(one_edge), 0.5, 2.0)


@settings(max_examples=examples(12, 2))
@given(edges=st.lists(EDGES, min_size=EDGES_PER_EXAMPLE, max_size=EDGES_PER_EXAMPLE), seed=st.integers(0, 2**16))
def test_minus_the_gradient_points_back_across_edges_and_segments(edges, seed):
    rng = np.random.default_rng(seed)
    right = dict.fromkeys(METHODS, 0)
    for fragment, motion, scene in edges:
        case = simulate(scene)
        truth, normal = true_flow(motion), edge_normal(fragment)
        along = np.array([-normal[1], normal[0]])
        offsets = rng.uniform(0.25, 2.0, WRONG_FLOWS_PER_EDGE) * rng.choice([-1.0, 1.0], WRONG_FLOWS_PER_EDGE)
        wrong = [truth + d * normal + rng.uniform(-0.5, 0.5) * along for d in offsets]
        for method, (name, options) in METHODS.items():
            loss = make_loss(name, case.events, case.shape, WINDOW, **options)
            right[method] += sum(float(loss(f)[1] @ normal) * d > 0 for d, f in zip(offsets, wrong))
    total = EDGES_PER_EXAMPLE * WRONG_FLOWS_PER_EDGE
    for method in METHODS:
        MEASURED[f"3 gradient {method}: rate"].append(right[method] / total)
    for method in METHODS:
        assert right[method] / total >= GRADIENT_RATE[method], (method, right[method] / total)


# -- 4. texture robustness of the landscape --------------------------------------------------------------------------

GRID = np.round(np.arange(-40, 41) * 0.1, 10)
"""Single flows of the surface-matching landscapes: +-4 px per dt, step 0.1 (81 x 81)."""
VARIANCE_GRID = np.round(np.arange(-20, 21) * 0.2, 10)
"""The variance's landscape: +-4, step 0.2 (a variance evaluation costs some 40 times a surface-matching one)."""
LANDSCAPE_BOUND = {"photos and noise": 0.6, "checkerboards": 0.75}
"""Largest distance (px per dt) of the default's landscape minimum from the truth (from the nearest alias
of the period on checkerboards, :func:`flow_error`). Measured (thorough, 83 draws): photos and noise
0.026 to 0.30 (66 draws; brick at (0.33, 2.76)), 0.5 on brick at (0, 3) in a second run (33 of 48 rows
see new texture enter over the window); checkerboards 0.001 to 0.60 (17). The variance's minimum: photos
and noise up to 2.8 px off, checkerboards up to 3.9; the paper loss's: up to 6.1 and 7.2."""
MAX_MINIMA = 2
"""Most strict local minima of the default's landscape on photos and noise. Measured: 1 on 63 of 66
thorough draws, 2 on 3 (grass, brick, noise). Not asserted on checkerboards, where the default has 1 to
29 (aliases of the period and flows at the box's edge), the variance 1 to 29 and the paper loss 31 to 78
on every texture."""


def photo(name: str) -> dict:
    return {"background": {"texture": {"kind": "photo", "name": name}}, "foreground": []}


LANDSCAPE_TEXTURES = st.one_of(st.sampled_from([photo("brick"), photo("grass")]),
                               tst.textures(("checkerboard", "noise", "photo")))


def minimum_error(fragment: dict, landscape: np.ndarray, grid: np.ndarray, truth: np.ndarray) -> float:
    row, col = np.unravel_index(np.argmin(landscape), landscape.shape)
    return flow_error(fragment, np.array([grid[col], grid[row]]), truth)


@settings(max_examples=examples(6, 4))
@given(drawn=translating_textures(LANDSCAPE_TEXTURES))
def test_landscape_minimum_is_near_the_truth_on_textures(drawn):
    fragment, motion, scene = drawn
    case = simulate(scene)
    truth = true_flow(motion)
    kind = ACCURACY_CLASSES[texture_kind(fragment)]
    found = {}
    for method, (name, options) in METHODS.items():
        grid = VARIANCE_GRID if name == "variance" else GRID
        landscape = loss_landscape(make_loss(name, case.events, case.shape, WINDOW, **options), grid, grid)
        found[method] = (minimum_error(fragment, landscape, grid, truth), strict_minima(landscape))
        MEASURED[f"4 landscape {kind} {method}: minimum's error px"].append(found[method][0])
        MEASURED[f"4 landscape {kind} {method}: strict minima"].append(found[method][1])
    error, minima = found["sm_default"]
    assert error <= LANDSCAPE_BOUND[kind], (kind, truth, found)
    if kind == "photos and noise":
        assert minima <= MAX_MINIMA, (truth, found)


# -- 5. invariances --------------------------------------------------------------------------------------------------

CLOCK = 2.0**20
"""Ticks per second of the clock the event times are rounded to (about 1 us, a real sensor's), so that a
time offset of whole 2**-10 s is added exactly."""
LOSS_RTOL = {"time offset": 1e-5, "polarity swap": 1e-11, "event order": 1e-11, "mirror": 1e-11,
             "quarter turn": 1e-11}
"""Largest relative change of a loss value or gradient. Measured (thorough, 100 draws x 6 flows): time
offset 4.4e-9 (default), 0 (paper), 9.1e-7 (variance: ``t0`` = 60 ms is not on the binary clock, so
``t0 + offset`` rounds by up to 2e-10 s at 1e6 s); the others 2.1e-13 or less."""
EXACT_PATCH_FLOW = {("sm_default", "event order"), ("sm_paper", "event order"), ("sm_paper", "time offset"),
                    ("variance", "polarity swap")}
"""Where the transformed loss is bit for bit the same and the patch flow must be too (measured: 0). Elsewhere
the loss changes by rounding, and rounding flips near-ties of the solver's grid search: measured changes of
the patch flow up to 0.5 px per dt (default: time offset, polarity swap, mirror, quarter turn), 0.22 / 3.4
(variance: mirror / quarter turn) and 8 (paper: its masked sum jumps at the whole-pixel flows of the grid,
and ``floor(u)`` is not mirror-symmetric there). Reported, not asserted."""
GENERIC_FLOWS = 6


def arrays(events) -> EventArrays:
    return EventArrays(np.asarray(events.x, np.int64), np.asarray(events.y, np.int64),
                       np.round(np.asarray(events.t, float) * CLOCK) / CLOCK, np.asarray(events.p, np.int8))


def transformed(events: EventArrays, shape, ticks: int, order: np.ndarray) -> dict:
    """``label: (events, shape, window, how a flow maps)`` for each symmetry."""
    x, y, t, p = events
    h, w = shape
    same = lambda f: np.asarray(f)  # noqa: E731
    return {
        "time offset": (EventArrays(x, y, t + ticks / 2**10, p), shape,
                        Window(WINDOW.t0 + ticks / 2**10, WINDOW.tau, WINDOW.dt), same),
        "polarity swap": (EventArrays(x, y, t, -p), shape, WINDOW, same),
        "event order": (EventArrays(x[order], y[order], t[order], p[order]), shape, WINDOW, same),
        "mirror": (EventArrays(w - 1 - x, y, t, p), shape, WINDOW, lambda f: np.array([-f[0], f[1]])),
        "quarter turn": (EventArrays(y, w - 1 - x, t, p), (w, h), WINDOW, lambda f: np.array([f[1], -f[0]])),
    }


@settings(max_examples=examples(5, 5))
@given(case=tst.simulated_windows(), ticks=st.integers(1, 2**30), seed=st.integers(0, 2**16))
def test_losses_and_patch_flow_commute_with_the_symmetries_of_the_events(case, ticks, seed):
    assume(case.mask.sum() >= MIN_PIXELS_WITH_EVENTS)
    events = arrays(case.events)
    rng = np.random.default_rng(seed)
    flows = rng.uniform(-3, 3, (GENERIC_FLOWS, 2))  # not whole pixels: the bilinear cell is symmetric
    for method, (name, options) in METHODS.items():
        loss = make_loss(name, events, case.shape, WINDOW, **options)
        reference = [loss(f) for f in flows]
        patch = estimate_patch_flow(loss, search_radius=SEARCH_RADIUS).flow
        for label, (moved, shape, window, mapped) in transformed(events, case.shape, ticks,
                                                                 rng.permutation(events.t.size)).items():
            other = make_loss(name, moved, shape, window, **options)
            for f, (value, grad) in zip(flows, reference):
                value2, grad2 = other(mapped(f))
                rtol = LOSS_RTOL[label]
                np.testing.assert_allclose(value2, value, rtol=rtol, err_msg=f"{method} {label}")
                np.testing.assert_allclose(grad2, mapped(grad), rtol=rtol, atol=rtol * np.abs(grad).max(),
                                           err_msg=f"{method} {label}")
            change = float(np.abs(estimate_patch_flow(other, search_radius=SEARCH_RADIUS).flow - mapped(patch)).max())
            MEASURED[f"5 invariance {label} {method}: patch flow change px"].append(change)
            if (method, label) in EXACT_PATCH_FLOW:
                assert change == 0.0, (method, label, change)
