"""Scenes: the catalogue loads, the loader rejects bad input by name, code and TOML agree."""

import copy
import tomllib

import numpy as np
import pytest

from tsmsim.render import make_renderer
from tsmsim.render.planar import render
from tsmsim.scene import SceneError, available_scenes, catalogue_toml, load_scene, scene_from_dict
from tsmsim.scene import motion as mo
from tsmsim.scene import texture as tx
from tsmsim.scene.scene import Camera, Layer, Scene

REQUIRED_SCENES = {"rectangle", "checkerboard", "brick", "grass", "rotation", "zoom", "objects", "speed_change"}

BASE = {
    "duration": 0.1,
    "camera": {"width": 64, "height": 48},
    "background": {"texture": {"kind": "uniform", "width": 8, "height": 8, "value": 0.2}},
    "foreground": [{
        "origin": [10.0, 10.0],
        "texture": {"kind": "uniform", "width": 20, "height": 10, "value": 0.8},
        "motion": {"kind": "affine", "velocity": [400.0, -200.0]},
    }],
}


def test_catalogue_holds_the_scenes_the_paper_needs():
    assert REQUIRED_SCENES <= set(available_scenes())


@pytest.mark.parametrize("name", available_scenes())
def test_every_bundled_scene_renders_finite_positive_intensities(name):
    scene = load_scene(name)
    image = make_renderer(scene).render(scene.duration / 2)
    assert image.shape == scene.shape
    assert np.all(np.isfinite(image)) and image.min() > 0 and image.max() <= 1


def test_scene_built_in_code_renders_like_its_toml():
    camera = Camera(64, 48)
    background = Layer(tx.uniform(8, 8, 0.2), mo.AffineMotion(center=(31.5, 23.5), origin=(28.0, 20.0)), "reflect")
    rect = Layer(tx.uniform(20, 10, 0.8),
                 mo.AffineMotion(translation=mo.constant([0.0, 0.0], [400.0, -200.0]), origin=(10.0, 10.0)))
    in_code = Scene(camera, 0.1, background, (rect,))
    loaded = scene_from_dict(copy.deepcopy(BASE))
    for t in (0.0, 0.013, 0.05):
        np.testing.assert_array_equal(render(in_code, t), render(loaded, t))


def test_paper_rectangle_moves_two_right_one_up_per_five_ms():
    scene = load_scene("rectangle")
    rect = scene.foreground[0].motion
    corner = np.array([0.0, 0.0, 1.0])
    p0 = rect.homography(0.0) @ corner
    p1 = rect.homography(0.005) @ corner
    np.testing.assert_allclose(p1[:2] / p1[2] - p0[:2] / p0[2], [2.0, -1.0], atol=1e-12)


def test_keyframed_translation_passes_through_its_keyframes():
    data = tomllib.loads(catalogue_toml("speed_change"))
    scene = load_scene("speed_change")
    kf = data["background"]["motion"]["translation"]
    m = scene.background.motion
    base = m.homography(0.0)[:2, 2]
    for t, value in zip(kf["times"], kf["values"]):
        np.testing.assert_allclose(m.homography(t)[:2, 2] - base, value, atol=1e-9)


def test_speed_change_scene_really_changes_speed_within_a_window():
    m = load_scene("speed_change").background.motion
    speeds = [np.hypot(*m.homography_derivative(t)[:2, 2]) for t in (0.0, 0.05, 0.1)]
    assert speeds[2] > 2 * speeds[0]


def _with(path, value):
    data = copy.deepcopy(BASE)
    node = data
    for key in path[:-1]:
        node = node[key]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return data


@pytest.mark.parametrize(
    "path, value, words",
    [
        (("colour",), "red", ["colour", "unknown key"]),
        (("duration",), -1.0, ["duration", "> 0"]),
        (("duration",), "long", ["duration", "a number"]),
        (("duration",), KeyError, ["duration", "missing"]),
        (("camera", "width"), 0, ["camera.width", ">= 1"]),
        (("camera", "width"), 3.5, ["camera.width", "an integer"]),
        (("background", "border"), "wrap", ["background.border", "one of"]),
        (("background", "texture", "kind"), "plasma", ["background.texture.kind", "one of"]),
        (("foreground", 0, "motion", "velocity"), [1.0], ["foreground[0].motion.velocity", "2 numbers"]),
        (("foreground", 0, "motion", "speed"), 3.0, ["foreground[0].motion.speed", "unknown key"]),
        (("foreground", 0, "texture", "value"), -0.5, ["foreground[0].texture.value", ">= 0"]),
        (("foreground", 0, "motion"),
         {"kind": "affine", "translation": {"times": [0.0, 0.0], "values": [[0, 0], [1, 1]]}},
         ["foreground[0].motion.translation.times", "increasing"]),
        (("foreground", 0, "motion", "translation"), {"times": [0.0, 1.0], "values": [[0, 0], [1, 1]]},
         ["foreground[0].motion.velocity", "not both"]),
    ],
)
def test_bad_scene_raises_an_error_naming_file_key_and_expectation(path, value, words):
    with pytest.raises(SceneError) as err:
        scene_from_dict(_with(path, value), source="bad.toml")
    message = str(err.value)
    assert message.startswith("bad.toml: ")
    for word in words:
        assert word in message


def test_loading_a_missing_or_invalid_file_names_it(tmp_path):
    with pytest.raises(SceneError, match="no such scene"):
        load_scene(tmp_path / "nope.toml")
    bad = tmp_path / "broken.toml"
    bad.write_text("duration = = 1\n")
    with pytest.raises(SceneError, match="broken.toml: not valid TOML"):
        load_scene(bad)
    typo = tmp_path / "typo.toml"
    typo.write_text(catalogue_toml("rectangle").replace("[camera]", "[camera]\nwidht = 3"))
    with pytest.raises(SceneError, match=r"typo.toml: camera.widht: unknown key"):
        load_scene(typo)


def test_photo_texture_rejects_unknown_names_listing_the_known_ones():
    with pytest.raises(ValueError, match="brick"):
        tx.photo("bricks")


def test_constant_twist_pose_is_the_matrix_exponential():
    from hypothesis import given
    from hypothesis import strategies as st
    from scipy.linalg import expm

    @given(st.lists(st.floats(-2, 2), min_size=6, max_size=6), st.floats(0.0, 1.0),
           st.sampled_from([1.0, 1e-5, 0.0]))
    def check(xi, t, scale):
        v, w = np.array(xi[:3]), np.array(xi[3:]) * scale
        twist = np.zeros((4, 4))
        twist[:3, :3] = [[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]
        twist[:3, 3] = v
        rot, pos = mo.ConstantTwist(linear=tuple(v), angular=tuple(w)).pose(t)
        expected = expm(t * twist)
        np.testing.assert_allclose(rot, expected[:3, :3], atol=1e-12)
        np.testing.assert_allclose(pos, expected[:3, 3], atol=1e-12)

    check()


def test_image_file_texture_with_alpha_loads_relative_to_the_scene(tmp_path):
    import cv2

    rgba = np.zeros((10, 12, 4), np.uint8)
    rgba[..., :3] = 200
    rgba[2:8, 3:9, 3] = 255  # opaque square inside a transparent frame
    cv2.imwrite(str(tmp_path / "sprite.png"), rgba)
    (tmp_path / "s.toml").write_text(
        'duration = 0.1\n[camera]\nwidth = 20\nheight = 16\n'
        '[background]\ntexture = { kind = "uniform", width = 30, height = 30, value = 0.2 }\n'
        '[[foreground]]\norigin = [0.0, 0.0]\ntexture = { kind = "file", path = "sprite.png", low = 0.0, high = 1.0 }\n')
    scene = load_scene(tmp_path / "s.toml")
    assert scene.foreground[0].texture.alpha is not None
    image = render(scene, 0.0)
    np.testing.assert_allclose(image[3:7, 4:8], 200 / 255, rtol=1e-6)  # the opaque square
    np.testing.assert_allclose(image[12:, 14:], 0.2, rtol=1e-6)  # outside the sprite
    np.testing.assert_allclose(image[0, 0], 0.2, rtol=1e-6)  # transparent part of the sprite
    missing = tmp_path / "m.toml"
    missing.write_text((tmp_path / "s.toml").read_text().replace("sprite.png", "nope.png"))
    with pytest.raises(SceneError, match=r"m.toml: foreground\[0\].texture.path: cannot read"):
        load_scene(missing)
