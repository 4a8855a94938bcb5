"""Limits that keep a run finite: sizes, speeds, overflow and a camera that meets its plane are refused at load."""

import re
import tomllib

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tsmsim.render.planar import PlanarRenderer
from tsmsim.scene import Camera, SceneError, catalogue_toml, load_scene, scene_from_dict
from tsmsim.scene import motion as mo
from tsmsim.scene import texture as tx
from tsmsim.scene.loader import MAX_IMAGE_SPEED
from tsmsim.scene.scene import MAX_CAMERA_SIDE
from tsmsim.sensor.sampling import DEFAULT_MAX_DISPLACEMENT, SamplingConfig


def _scene(name, path, value):
    data = tomllib.loads(catalogue_toml(name))
    node = data
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return data


def _refusal(data):
    with pytest.raises(SceneError) as err:
        scene_from_dict(data, source="limits.toml")
    return str(err.value)


@pytest.mark.parametrize("side", ["width", "height"])
def test_a_camera_side_above_max_camera_side_is_refused_naming_key_and_limit(side):
    message = _refusal(_scene("rectangle", ("camera", side), MAX_CAMERA_SIDE + 1))
    assert message.startswith(f"limits.toml: camera.{side}: ")
    assert f"<= {MAX_CAMERA_SIDE} (MAX_CAMERA_SIDE)" in message and str(MAX_CAMERA_SIDE + 1) in message


def test_a_camera_of_max_camera_side_is_accepted():
    data = _scene("rectangle", ("camera", "width"), MAX_CAMERA_SIDE)
    assert scene_from_dict(data).camera.width == MAX_CAMERA_SIDE


@pytest.mark.parametrize("width, height, key", [(0, 5, "camera.width"), (5, 0, "camera.height"),
                                                (5, 1.5, "camera.height"), (MAX_CAMERA_SIDE + 1, 5, "camera.width"),
                                                (True, 5, "camera.width")])
def test_camera_size_errors_name_camera_width_or_height(width, height, key):
    with pytest.raises(ValueError, match=rf"^{re.escape(key)} must be an integer in 1 \.\. {MAX_CAMERA_SIDE} px"):
        Camera(width, height)


@pytest.mark.parametrize("side, other", [("width", "height"), ("height", "width")])
@pytest.mark.parametrize("value", [500_000_000_000_000, 2**63, 10**400])
def test_a_texture_beyond_max_texture_pixels_is_refused_before_anything_is_allocated(side, other, value):
    message = _refusal(_scene("rectangle", ("foreground", 0, "texture", side), value))
    assert message.startswith(f"limits.toml: foreground[0].texture.{side}: ")
    assert "MAX_TEXTURE_PIXELS" in message or "a finite integer" in message


def test_the_texture_limit_names_the_largest_side_allowed_for_the_other():
    data = _scene("rectangle", ("foreground", 0, "texture", "width"), tx.MAX_TEXTURE_PIXELS // 50 + 1)
    message = _refusal(data)  # the rectangle's texture is 50 px high
    assert f"<= {tx.MAX_TEXTURE_PIXELS // 50} for height 50" in message
    assert f"MAX_TEXTURE_PIXELS = {tx.MAX_TEXTURE_PIXELS}" in message
    with pytest.raises(ValueError, match="MAX_TEXTURE_PIXELS"):
        tx.checkerboard(tx.MAX_TEXTURE_PIXELS // 50 + 1, 50)


@pytest.mark.parametrize("scene, path", [("checkerboard", ("background", "texture", "blur")),
                                         ("objects", ("foreground", 2, "texture", "scale"))])
def test_a_smoothing_sigma_beyond_max_blur_is_refused(scene, path):
    message = _refusal(_scene(scene, path, tx.MAX_BLUR * 1.01))
    key = "background.texture.blur" if scene == "checkerboard" else "foreground[2].texture.scale"
    assert message.startswith(f"limits.toml: {key}: expected a number <= {tx.MAX_BLUR:g} (MAX_BLUR)")


def test_the_speed_limit_is_the_render_rate_cap_times_the_default_displacement():
    assert MAX_IMAGE_SPEED == SamplingConfig().max_rate * DEFAULT_MAX_DISPLACEMENT


def test_a_speed_just_below_the_limit_loads_and_just_above_is_refused():
    ok = _scene("rectangle", ("foreground", 0, "motion", "velocity"), [0.99 * MAX_IMAGE_SPEED, 0.0])
    assert scene_from_dict(ok).foreground[0].motion.translation.derivative(0.0)[0] == 0.99 * MAX_IMAGE_SPEED
    message = _refusal(_scene("rectangle", ("foreground", 0, "motion", "velocity"), [1.01 * MAX_IMAGE_SPEED, 0.0]))
    assert message.startswith(f"limits.toml: foreground[0].motion.velocity: the image speed reaches "
                              f"{1.01 * MAX_IMAGE_SPEED:g} px/s")
    assert "MAX_IMAGE_SPEED" in message


@pytest.mark.parametrize(
    "scene, path, value, key",
    [
        ("rectangle", ("foreground", 0, "motion", "velocity"), [1e300, 0.0], "foreground[0].motion.velocity"),
        ("rectangle", ("foreground", 0, "motion", "scale_rate"), 1e5, "foreground[0].motion.scale_rate"),
        ("rectangle", ("foreground", 0, "motion", "angular_velocity"), 1e10, "foreground[0].motion.angular_velocity"),
        ("rotation", ("background", "motion", "angular_velocity"), 1e300, "background.motion.angular_velocity"),
        ("objects", ("foreground", 2, "motion", "scale_rate"), 1e4, "foreground[2].motion.scale_rate"),
        ("zoom", ("background", "motion", "camera", "angular"), [0.0, 1e300, 0.0], "background.motion.camera"),
        ("zoom", ("background", "motion", "camera", "angular"), [0.0, 1e4, 0.0], "background.motion.camera"),
        ("zoom", ("background", "motion", "camera", "linear"), [1e9, 0.0, 0.0], "background.motion.camera"),
    ],
)
def test_a_motion_too_fast_to_sample_is_refused_naming_its_key(scene, path, value, key):
    message = _refusal(_scene(scene, path, value))
    assert message.startswith(f"limits.toml: {key}: the image speed reaches ")
    assert f"expected at most {MAX_IMAGE_SPEED:g} px/s" in message


def test_keyframes_extrapolated_to_overflow_are_refused_naming_them():
    message = _refusal(_scene("speed_change", ("duration",), 1e300))
    assert message.startswith("limits.toml: background.motion.translation: the layer's motion overflows at t = ")


def test_a_scale_that_overflows_is_refused_naming_it():
    data = _scene("objects", ("duration",), 1e3)  # exp(1.0 * 1000 s) overflows
    data["foreground"][1]["motion"]["angular_velocity"] = 0.0  # else its speed passes the limit first
    message = _refusal(data)
    assert message.startswith("limits.toml: foreground[2].motion.scale_rate: ")


def test_a_texture_scale_that_makes_the_mapping_singular_is_refused():
    message = _refusal(_scene("rectangle", ("foreground", 0, "texture_scale"), 5e-324))
    assert message.startswith("limits.toml: foreground[0]: the layer's mapping from texture to image is singular")


def test_a_camera_flying_into_the_zoom_plane_is_refused_with_the_time_it_meets_it():
    # The camera moves at 1 m/s towards the plane 2 m away: it meets it at t = 2 s.
    message = _refusal(_scene("zoom", ("duration",), 3.0))
    assert message.startswith("limits.toml: background.motion.camera: the camera meets the plane of layer "
                              "background at t = 2 s")


def test_a_keyframed_camera_passing_through_a_tilted_plane_is_refused_at_the_crossing_time():
    positions = [[0.0, 0.0, 0.0], [0.03, 0.01, 0.02], [0.05, 0.6, 3.0]]
    data = _scene("tilted_plane", ("background", "motion", "camera", "positions"), positions)
    message = _refusal(data)
    found = re.search(r"meets the plane of layer background at t = ([0-9.e+-]+) s", message)
    assert found, message
    t_meet = float(found.group(1))
    cam = data["background"]["motion"]["camera"]
    path = mo.KeyframedPoses(cam["times"], positions, cam["rotations"])
    normal = Rotation.from_rotvec(data["background"]["motion"]["plane_rotation"]).as_matrix()[:, 2]
    point_on_plane = np.array([0.0, 0.0, data["background"]["motion"]["depth"]])

    def distance(t):
        return normal @ (path.pose(t)[1] - point_on_plane)

    assert 0.0 < t_meet < 0.1
    # The message gives 6 significant digits: the camera crosses within 1e-6 s of the time it says.
    assert np.sign(distance(t_meet - 1e-6)) != np.sign(distance(t_meet + 1e-6))


def test_a_camera_that_stays_in_front_of_the_plane_loads():
    data = _scene("zoom", ("duration",), 1.9)
    assert scene_from_dict(data).duration == 1.9


def test_a_grating_period_so_short_that_its_phase_overflows_is_refused():
    data = {"duration": 0.1, "camera": {"width": 16, "height": 12},
            "background": {"texture": {"kind": "grating", "width": 8, "height": 8, "period": 5e-324}}}
    message = _refusal(data)
    assert message.startswith("limits.toml: background.texture: ") and "finite" in message


def test_rendering_where_the_camera_lies_in_the_plane_says_when():
    renderer = PlanarRenderer(load_scene("zoom"))  # the camera reaches the plane, 2 m away at 1 m/s, at t = 2 s
    with pytest.raises(ValueError, match=r"PlaneMotion: the homography is singular at t = 2 s"):
        renderer.render(2.0)
    with pytest.raises(ValueError, match=r"singular at t = 2 s"):
        renderer.coverage(2.0)
    assert np.all(np.isfinite(renderer.render(1.0)))
