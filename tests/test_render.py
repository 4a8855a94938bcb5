"""The planar renderer: exact placement, borders, alpha and supersampling laws."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from tsmsim.render.planar import PlanarRenderer, render
from tsmsim.scene import motion as mo
from tsmsim.scene import texture as tx
from tsmsim.scene.scene import Camera, Layer, Scene


def _scene(layers, width=40, height=30):
    return Scene(Camera(width, height), 1.0, layers[0], tuple(layers[1:]))


def _static(texture, origin=(0.0, 0.0), border="reflect", velocity=(0.0, 0.0), **kw):
    motion = mo.AffineMotion(translation=mo.constant([0.0, 0.0], list(velocity)), origin=origin, **kw)
    return Layer(texture, motion, border)


def test_identity_placement_reproduces_the_texture_exactly():
    tex = tx.noise(40, 30, seed=1)
    np.testing.assert_array_equal(render(_scene([_static(tex)]), 0.0), tex.intensity)


@given(shift=st.tuples(st.integers(-5, 5), st.integers(-5, 5)))
def test_integer_translation_shifts_pixels_exactly(shift):
    tex = tx.noise(60, 50, seed=2)
    layer = _static(tex, origin=(-10.0, -10.0), velocity=shift)
    image = render(_scene([layer]), 1.0)
    sx, sy = shift
    np.testing.assert_array_equal(image, tex.intensity[10 - sy:40 - sy, 10 - sx:50 - sx])


def test_repeat_border_tiles_with_the_texture_period():
    tex = tx.noise(8, 8, seed=3)
    image = render(_scene([_static(tex, border="repeat")]), 0.0)
    np.testing.assert_array_equal(image[:, 8:16], image[:, 0:8])
    np.testing.assert_array_equal(image[8:16], image[0:8])


def test_reflect_border_mirrors_about_the_texture_edge():
    tex = tx.noise(10, 10, seed=4)
    image = render(_scene([_static(tex, border="reflect")]), 0.0)
    np.testing.assert_array_equal(image[:10, 10:20], tex.intensity[:, ::-1])


def test_transparent_sprite_shows_background_outside_and_itself_inside():
    back = _static(tx.uniform(4, 4, 0.25))
    sprite = _static(tx.uniform(10, 6, 0.75), origin=(12.0, 9.0), border="transparent")
    image = render(_scene([back, sprite]), 0.0)
    assert np.all(image[9:15, 12:22] == np.float32(0.75))
    outside = np.ones(image.shape, bool)
    outside[8:16, 11:23] = False  # the sprite and its one-pixel anti-aliased rim
    assert np.all(image[outside] == np.float32(0.25))


def test_alpha_composites_over_the_layer_below():
    back = _static(tx.uniform(4, 4, 0.2))
    glass = tx.Texture(np.full((30, 40), 0.6, np.float32), np.full((30, 40), 0.25, np.float32))
    image = render(_scene([back, _static(glass, border="clamp")]), 0.0)
    np.testing.assert_allclose(image, 0.25 * 0.6 + 0.75 * 0.2, rtol=1e-6)


@given(ss=st.integers(2, 4), angle=st.floats(-0.5, 0.5), t=st.floats(0.0, 1.0))
def test_supersampling_leaves_a_linear_ramp_unchanged(ss, angle, t):
    # Bilinear sampling reproduces an affine intensity exactly, and the mean of an
    # affine function over a pixel's symmetric sample grid is its value at the centre.
    u = np.arange(200, dtype=np.float32)
    ramp = tx.Texture(np.tile(0.1 + 0.004 * u, (200, 1)))
    layer = Layer(ramp, mo.AffineMotion(angle=mo.constant(0.0, angle), center=(20.0, 15.0),
                                        origin=(-80.0, -80.0)), "clamp")
    scene = _scene([layer])
    plain = PlanarRenderer(scene, 1).render(t)
    fine = PlanarRenderer(scene, ss).render(t)
    np.testing.assert_allclose(fine, plain, atol=2e-6)


def test_coverage_marks_full_partial_and_empty_pixels():
    back = _static(tx.uniform(4, 4, 0.2))
    sprite = _static(tx.uniform(10, 6, 0.8), origin=(12.3, 9.0), border="transparent")
    lowest, highest = PlanarRenderer(_scene([back, sprite])).coverage(0.0)
    assert np.all(lowest[0] == 1)
    full = lowest[1] == 1
    assert full[9:15, 13:22].all() and full.sum() == 6 * 9  # x = 12.3 .. 21.3 covers columns 13..21
    rim = (highest[1] > 0) & ~full
    assert rim[9:15, 12].all() and rim[9:15, 22].all()


class _FixedHomography(mo.Motion):
    """A still layer placed by one homography: perspective when its last row is not (0, 0, 1)."""

    def __init__(self, h):
        self._h = np.asarray(h, dtype=np.float64)

    def homography(self, t):
        return self._h

    def homography_derivative(self, t):
        return np.zeros((3, 3))


def _bilinear_reference(layer, shape):
    """Each pixel sampled alone by the renderer's general bilinear sampler: no row shortcuts."""
    from tsmsim.render.planar import _BORDER_CODES, _sample

    hinv = layer.motion.inverse_homography(0.0)
    tex = layer.texture.intensity.astype(np.float32)
    out = np.empty(shape, np.float32)
    for y in range(shape[0]):
        for x in range(shape[1]):
            u, v, z = hinv @ np.array([x, y, 1.0])
            out[y, x] = _sample(tex, tex, False, u / z, v / z, _BORDER_CODES[layer.border])[0]
    return out


@given(border=st.sampled_from(["repeat", "clamp", "reflect"]),
       origin=st.tuples(st.floats(-60, 30), st.floats(-40, 20)),
       angle=st.floats(-0.6, 0.6), log_scale=st.floats(-0.7, 0.7), tilt=st.floats(-2e-3, 2e-3))
def test_rows_past_the_texture_edge_render_as_each_pixel_sampled_alone(border, origin, angle, log_scale, tilt):
    """The renderer's row shortcuts (interior rows, folded rows, the affine case with no division) give
    every pixel the value of the general sampler at that pixel's texture point, for opaque textures
    whose border fills the plane, in affine and in perspective placements."""
    shape = (30, 40)
    tex = tx.noise(24, 18, seed=5)
    affine = mo.AffineMotion(angle=mo.constant(angle), log_scale=mo.constant(log_scale), center=(20.0, 15.0),
                             origin=origin, texture_scale=1.3)
    h = affine.homography(0.0).copy()
    h[2] = [tilt, 0.5 * tilt, 1.0]  # a perspective row; 0 gives the affine case
    for motion in (affine, _FixedHomography(h)):
        layer = Layer(tex, motion, border)
        expected = _bilinear_reference(layer, shape)
        got = render(Scene(Camera(shape[1], shape[0]), 1.0, layer, ()), 0.0)
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-6)
