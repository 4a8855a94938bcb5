"""The numba ground truth against the numpy implementation it replaced, and the renderer interface.

``tests/_groundtruth_reference.py`` keeps the pre-numba implementation as the
oracle. Masks must match it bit for bit; flow values to 1e-6 (px or px/s) or
one float32 step of the stored value (a float64 that rounds the other way
after a last-bit difference of the matrix products, which the reference takes
from BLAS), whichever is larger.
"""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import _groundtruth_reference as reference
from tsmsim import groundtruth as gt
from tsmsim.render import PlanarRenderer, Renderer
from tsmsim.scene import load_scene
from tsmsim.scene import motion as mo
from tsmsim.scene import texture as tx
from tsmsim.scene.scene import Camera, Layer, Scene

HEIGHT, WIDTH = 48, 64
times = st.floats(0.0, 0.3)


def _alpha(draw, h: int, w: int) -> np.ndarray:
    """Alpha of a sprite: a hard-edged block, a soft disc, or random levels with exact 0s and 1s."""
    kind = draw(st.sampled_from(["block", "disc", "levels"]))
    if kind == "block":
        alpha = np.zeros((h, w), np.float32)
        alpha[h // 4:h - h // 4, w // 4:w - w // 4] = 1.0
        return alpha
    if kind == "disc":
        yy, xx = np.mgrid[0:h, 0:w]
        radius = draw(st.floats(0.3, 0.7)) * min(h, w)
        return np.clip(1.5 - np.hypot(xx - (w - 1) / 2, yy - (h - 1) / 2) / radius, 0.0, 1.0).astype(np.float32)
    levels = np.array([0.0, 0.4, 1.0], np.float32)
    return levels[np.random.default_rng(draw(st.integers(0, 99))).integers(0, 3, (h, w))]


@st.composite
def affine_motions(draw, position=((-20.0, 50.0), (-20.0, 40.0))):
    """Translation, rotation and scale at constant rates, or keyframed translation."""
    (x0, x1), (y0, y1) = position
    origin = (draw(st.floats(x0, x1)), draw(st.floats(y0, y1)))
    if draw(st.booleans()):
        return mo.AffineMotion(translation=mo.keyframes([0.0, 0.15, 0.3], draw(st.lists(
            st.tuples(st.floats(-20, 20), st.floats(-20, 20)), min_size=3, max_size=3))), origin=origin)
    return mo.AffineMotion(
        translation=mo.constant([0.0, 0.0], [draw(st.floats(-300, 300)), draw(st.floats(-300, 300))]),
        angle=mo.constant(draw(st.floats(-0.5, 0.5)), draw(st.floats(-3, 3))),
        log_scale=mo.constant(draw(st.floats(-0.3, 0.3)), draw(st.floats(-1, 1))),
        center=(draw(st.floats(0, WIDTH)), draw(st.floats(0, HEIGHT))), origin=origin,
        texture_scale=draw(st.floats(0.5, 2.0)))


@st.composite
def plane_motions(draw, texture_size):
    """A plane in perspective, tilted up to 1.2 rad (its horizon may cross the frame), under a twist
    or keyframed poses."""
    intrinsics = mo.Intrinsics(60.0, 60.0, (WIDTH - 1) / 2, (HEIGHT - 1) / 2)
    if draw(st.booleans()):
        camera = mo.ConstantTwist(linear=tuple(draw(st.floats(-0.3, 0.3)) for _ in range(3)),
                                  angular=tuple(draw(st.floats(-0.3, 0.3)) for _ in range(3)))
    else:
        small = st.floats(-0.1, 0.1)
        camera = mo.KeyframedPoses([0.0, 0.15, 0.3], [[0, 0, 0], [draw(small) for _ in range(3)], [0.05, 0.0, 0.1]],
                                   [[0, 0, 0], [draw(small), draw(small), 0.0], [0.0, 0.05, 0.02]])
    return mo.PlaneMotion(intrinsics, camera, texture_size, depth=draw(st.floats(1.0, 3.0)),
                          plane_rotation=(draw(st.floats(-1.2, 1.2)), draw(st.floats(-0.3, 0.3)), 0.0),
                          texture_scale=draw(st.floats(0.5, 2.0)))


@st.composite
def layers(draw, background: bool):
    """A background (any border, large or tiled texture) or a sprite (opaque or alpha, mostly
    transparent outside), under affine or plane motion."""
    if background:
        h, w = draw(st.sampled_from([(8, 8), (60, 80), (100, 120)]))
        border = draw(st.sampled_from(["reflect", "repeat", "clamp", "transparent"]))
    else:
        h, w = draw(st.integers(4, 40)), draw(st.integers(4, 40))
        border = draw(st.sampled_from(["transparent"] * 3 + ["reflect", "clamp"]))
    texture = tx.noise(w, h, seed=draw(st.integers(0, 9)), scale=2.0)
    if not background and draw(st.booleans()):
        texture = tx.Texture(texture.intensity, _alpha(draw, h, w))
    if draw(st.integers(0, 3)) == 0:
        motion = draw(plane_motions((h, w)))
    else:
        motion = draw(affine_motions(((-30.0, 0.0), (-30.0, 0.0)) if background else ((-20.0, 50.0), (-20.0, 40.0))))
    return Layer(texture, motion, border)


@st.composite
def renderers(draw):
    """Planar scenes of 1 to 4 layers that occlude one another, supersampled 1 to 3 times."""
    foreground = draw(st.lists(layers(background=False), max_size=3))
    scene = Scene(Camera(WIDTH, HEIGHT, focal=60.0), 1.0, draw(layers(background=True)), tuple(foreground))
    return PlanarRenderer(scene, draw(st.integers(1, 3)))


def _step(values: np.ndarray) -> np.ndarray:
    return np.spacing(np.abs(values).astype(np.float32))


def assert_flow_matches(new, ref):
    """Masks bit for bit; values within 1e-6 or one float32 step; float32 outputs."""
    (values, mask), (ref_values, ref_mask) = new, ref
    assert values.dtype == np.float32 and mask.dtype == bool
    np.testing.assert_array_equal(mask, ref_mask)
    assert np.all(np.abs(values - ref_values) <= np.maximum(1e-6, _step(ref_values)))


@given(renderer=renderers(), t=times)
def test_visible_layer_matches_the_reference(renderer, t):
    layer, clear = gt.visible_layer(renderer, t)
    ref_layer, ref_clear = reference.visible_layer(renderer, t)
    assert layer.dtype == ref_layer.dtype
    np.testing.assert_array_equal(layer, ref_layer)
    np.testing.assert_array_equal(clear, ref_clear)


@given(renderer=renderers(), t=times)
def test_velocity_matches_the_reference(renderer, t):
    assert_flow_matches(gt.velocity_at(renderer, t), reference.velocity_at(renderer, t))


@given(renderer=renderers(), t0=times, t1=times, same=st.booleans())
def test_displacement_matches_the_reference(renderer, t0, t1, same):
    t1 = t0 if same else t1  # both orders of t0 and t1, and t1 == t0
    assert_flow_matches(gt.displacement_between(renderer, t0, t1), reference.displacement_between(renderer, t0, t1))


@given(renderer=renderers(), t=st.floats(0.05, 0.25), fired=st.floats(0.0, 1.0), seed=st.integers(0, 99),
       with_latest=st.booleans())
def test_event_flow_truth_matches_the_reference(renderer, t, fired, seed, with_latest):
    tau, dt = 0.03, 0.005
    latest = None
    if with_latest:
        rng = np.random.default_rng(seed)
        latest = np.where(rng.random(renderer.shape) < fired, rng.uniform(t - tau, t + dt, renderer.shape), np.nan)
    # The reference's render interval is fixed (1 ms, the sampler's old floor); the library's default
    # comes from the motion (tsmsim.sensor.longest_step): compare the two at the same interval.
    interval = reference.RENDER_INTERVAL
    assert_flow_matches(gt.event_flow_truth(renderer, t, tau, dt, latest, render_interval=interval),
                        reference.event_flow_truth(renderer, t, tau, dt, latest))


@given(renderer=renderers(), t=times, samples=st.sampled_from([None, 2, 5, 9]))
def test_max_speed_matches_the_reference(renderer, t, samples):
    expected = reference.max_speed(renderer, t, 9 if samples is None else samples)
    assert gt.max_speed(renderer, t, samples) == expected
    if samples is None:
        assert renderer.max_speed(t) == expected


@given(renderer=renderers(), t0=times, t1=times)
def test_compute_ground_truth_matches_the_reference(renderer, t0, t1):
    intervals = [(t0, t1), (t1, t0)]
    new = gt.compute_ground_truth(renderer, [t0, t1, t0], intervals)
    ref = reference.compute_ground_truth(renderer, [t0, t1, t0], intervals)
    assert_flow_matches((new.velocity, new.velocity_mask), (ref.velocity, ref.velocity_mask))
    assert_flow_matches((new.displacement, new.displacement_mask), (ref.displacement, ref.displacement_mask))


@given(renderer=renderers(), t0=times, t1=times)
def test_the_truth_does_not_depend_on_what_was_asked_before(renderer, t0, t1):
    # A planar renderer keeps the matrices and visibility of its latest times: answers must not
    # depend on them.
    first = renderer.displacement(t0, t1), renderer.velocity(t1), renderer.velocity(t0)
    fresh = PlanarRenderer(renderer.scene, renderer.supersampling)
    again = fresh.velocity(t0), fresh.velocity(t1), fresh.displacement(t0, t1)
    for a, b in zip(first, again[::-1]):
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])


@given(renderer=renderers(), t0=times, t1=times, blocks=st.sampled_from([2, 3, 7, HEIGHT]))
def test_the_maps_do_not_depend_on_the_row_blocks(renderer, t0, t1, blocks):
    """Law: rows are independent, so splitting them into any number of blocks (spread over numba's
    threads; one block on one thread) gives the maps of one block bit for bit."""
    from tsmsim.render import flow_kernels as fk

    h, w = renderer.shape
    tables = gt._kernel_layers(renderer)
    frames = gt._frame(renderer, t0), gt._frame(renderer, t1)
    rate = np.stack([layer.motion.homography_derivative(t0) @ inv
                     for layer, inv in zip(renderer.scene.layers, frames[0].inverse)])
    inv0, warp = gt._warps(renderer, t0, t1)

    def maps(n):
        seen = []  # (layer, clear, hull) at t0 and t1, as the kernels fill them
        for frame in frames:
            layer, clear, hull = np.full((h, w), -7, np.int64), np.zeros((h, w), bool), np.empty((h, 3), np.int64)
            fk._visibility_blocks(layer, clear, hull, *tables, frame.inverse, renderer.supersampling, n)
            seen.append((layer, clear, hull))
        vel, vmask = np.empty((h, w, 2), np.float32), np.empty((h, w), bool)
        fk._velocity_blocks(vel, vmask, *seen[0], frames[0].inverse, rate, n)
        disp, dmask = np.empty((h, w, 2), np.float32), np.empty((h, w), bool)
        fk._displacement_blocks(disp, dmask, *seen[0], *seen[1], inv0, warp, n)
        filled = [array for vis in seen for array in (*fk.fill_visibility(*vis), vis[2])]
        return [*filled, vel, vmask, disp, dmask]

    for one, split in zip(maps(1), maps(blocks)):
        np.testing.assert_array_equal(one, split)


@pytest.mark.parametrize("name", ["rectangle", "objects", "tilted_plane", "rotation"])
@pytest.mark.parametrize("supersampling", [1, 2])
def test_catalogue_scenes_match_the_reference(name, supersampling):
    renderer = PlanarRenderer(load_scene(name), supersampling)
    assert_flow_matches(gt.velocity_at(renderer, 0.04), reference.velocity_at(renderer, 0.04))
    assert_flow_matches(gt.displacement_between(renderer, 0.04, 0.045),
                        reference.displacement_between(renderer, 0.04, 0.045))


def _constant_rate_scene(rates) -> Scene:
    background = Layer(tx.uniform(8, 8), mo.AffineMotion(translation=mo.constant([0.0, 0.0], rates[:2])), "reflect")
    sprite = Layer(tx.uniform(10, 10), mo.AffineMotion(
        translation=mo.constant([10.0, 10.0], rates[2:4]), angle=mo.constant(0.0, rates[4]),
        log_scale=mo.constant(0.0, rates[5]), center=(20.0, 15.0)))
    return Scene(Camera(WIDTH, HEIGHT), 1.0, background, (sprite,))


@given(rates=st.tuples(*[st.floats(-200, 200)] * 4, st.floats(-5, 5), st.floats(-2, 2)), t0=times,
       length=st.floats(0.0, 0.2))
def test_speed_bound_bounds_constant_rate_affine_scenes_over_the_interval(rates, t0, length):
    renderer = PlanarRenderer(_constant_rate_scene(rates))
    bound = renderer.speed_bound(t0, t0 + length)
    inside = max(renderer.max_speed(t) for t in np.linspace(t0, t0 + length, 21))
    assert inside <= bound * (1 + 1e-9) + 1e-9
    assert bound == max(renderer.max_speed(t) for t in (t0, t0 + length / 2, t0 + length))


def test_speed_bound_needs_an_ordered_finite_interval():
    renderer = PlanarRenderer(load_scene("rectangle"))
    for t0, t1 in ((0.2, 0.1), (0.0, np.nan), (np.inf, np.inf)):
        with pytest.raises(ValueError, match="t0 <= t1"):
            renderer.speed_bound(t0, t1)


def test_a_singular_homography_is_named():
    shrinking = mo.AffineMotion(log_scale=mo.constant(0.0, -1e6))  # scale exp(-1e6 t): nothing by t = 1 s
    renderer = PlanarRenderer(Scene(Camera(WIDTH, HEIGHT), 2.0, Layer(tx.uniform(8, 8), shrinking, "reflect")))
    for ask in (lambda: gt.velocity_at(renderer, 1.0), lambda: gt.displacement_between(renderer, 0.0, 1.0),
                lambda: gt.visible_layer(renderer, 1.0)):
        with pytest.raises(ValueError, match="singular"):
            ask()


class _Sliding:
    """A non-planar renderer: everything slides right at 50 px/s; the last column is never valid."""

    shape = (6, 8)

    def render(self, t):
        return np.full(self.shape, 0.5, np.float32)

    def velocity(self, t):
        vel = np.zeros(self.shape + (2,), np.float32)
        vel[..., 0] = 50.0
        mask = np.ones(self.shape, bool)
        mask[:, -1] = False
        return vel, mask

    def displacement(self, t0, t1):
        vel, mask = self.velocity(t0)
        return vel * np.float32(t1 - t0), mask

    def max_speed(self, t):
        return 50.0

    def speed_bound(self, t0, t1):
        return 50.0


def test_the_planar_renderer_is_a_renderer():
    assert isinstance(PlanarRenderer(load_scene("rectangle")), Renderer)
    assert isinstance(_Sliding(), Renderer)
    assert not isinstance(object(), Renderer)


def test_ground_truth_takes_any_renderer():
    renderer = _Sliding()
    truth = gt.compute_ground_truth(renderer, [0.0, 0.1], [(0.0, 0.02)])
    assert truth.velocity.shape == (2, 6, 8, 2) and np.all(truth.velocity[..., 0] == 50.0)
    np.testing.assert_allclose(truth.displacement[0, ..., 0], 1.0)
    assert not truth.displacement_mask[0, :, -1].any() and truth.displacement_mask[0, :, :-1].all()
    assert gt.max_speed(renderer, 0.3) == 50.0
    np.testing.assert_array_equal(gt.velocity_at(renderer, 0.0)[1], renderer.velocity(0.0)[1])
    np.testing.assert_array_equal(gt.displacement_between(renderer, 0.0, 0.1)[0], renderer.displacement(0.0, 0.1)[0])


def test_planar_only_functions_say_what_a_renderer_lacks():
    renderer = _Sliding()
    with pytest.raises(TypeError, match="PlanarRenderer.*_Sliding has no scene and no coverage"):
        gt.event_flow_truth(renderer, 0.05, 0.05, 0.005)
    with pytest.raises(TypeError, match="visible_layer needs a PlanarRenderer"):
        gt.visible_layer(renderer, 0.0)
    with pytest.raises(TypeError, match="max_speed with samples"):
        gt.max_speed(renderer, 0.0, samples=5)
