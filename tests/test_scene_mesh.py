"""Mesh scenes from TOML and Python: validation naming the key, the catalogue's mesh scenes, stored scenes."""

import hashlib
import re

import numpy as np
import pytest

from tsmsim.render import make_renderer
from tsmsim.scene import SceneError, load_scene, scene_from_dict, scene_from_stored, texture_manifest
from tsmsim.scene import texture as tx
from tsmsim.scene.mesh import MeshObject, MeshScene, MeshShape
from tsmsim.scene.motion import ConstantTwist, KeyframedPoses
from tsmsim.scene.scene import Camera, Scene

OBJ = """v -0.5 -0.5 0
v 0.5 -0.5 0
v 0.5 0.5 0
v -0.5 0.5 0
f 1 2 3
f 1 3 4
"""


def _scene(**top):
    data = {"name": "m", "duration": 0.05, "camera": {"width": 48, "height": 36, "focal": 40.0},
            "objects": [{"shape": {"kind": "box", "size": [0.2, 0.2, 0.2]},
                         "texture": {"kind": "noise", "width": 16, "height": 16},
                         "pose": {"kind": "twist", "position": [0.0, 0.0, 1.0], "angular": [0.0, 1.0, 0.0]}}]}
    data.update(top)
    return data


def test_a_scene_with_objects_is_a_mesh_scene_and_a_scene():
    scene = scene_from_dict(_scene())
    assert isinstance(scene, MeshScene) and isinstance(scene, Scene)
    assert scene.layers == () and len(scene.objects) == 1 and scene.shape == (36, 48)
    assert scene.objects[0].texel_size == pytest.approx(0.2 / 16)  # default: one texture across the largest side


@pytest.mark.parametrize("change, key", [
    ({"objects": []}, "objects"),
    ({"objects": [{"shape": {"kind": "cone"}, "texture": {"kind": "uniform", "width": 2, "height": 2}}]},
     "objects[0].shape.kind"),
    ({"objects": [{"shape": {"kind": "box", "size": [0.2, -1.0, 0.2]},
                   "texture": {"kind": "uniform", "width": 2, "height": 2}}]}, "objects[0].shape.size[1]"),
    ({"objects": [{"shape": {"kind": "sphere", "radius": 0.1}, "colour": 1,
                   "texture": {"kind": "uniform", "width": 2, "height": 2}}]}, "objects[0].colour"),
    ({"objects": [{"shape": {"kind": "plane", "size": [1.0, 1.0]}, "border": "transparent",
                   "texture": {"kind": "uniform", "width": 2, "height": 2}}]}, "objects[0].border"),
    ({"background": {"texture": {"kind": "uniform", "width": 2, "height": 2}}}, "background"),
    ({"backdrop": -0.1}, "backdrop"),
    ({"near": 0.0}, "near"),
])
def test_bad_mesh_scenes_name_the_key(change, key):
    with pytest.raises(SceneError, match=re.escape(f"{key}: ")):
        scene_from_dict(_scene(**change))


def test_a_camera_inside_a_box_is_refused():
    data = _scene()
    data["objects"][0]["pose"] = {"kind": "static", "position": [0.0, 0.0, 0.05]}
    with pytest.raises(SceneError, match=r"objects\[0\].pose: the camera is inside the box"):
        scene_from_dict(data)


def test_too_fast_motion_is_refused():
    data = _scene()
    data["camera"]["trajectory"] = {"kind": "twist", "linear": [50000.0, 0.0, 0.0]}
    with pytest.raises(SceneError, match="MAX_IMAGE_SPEED"):
        scene_from_dict(data)


def test_keyframed_object_pose_and_camera_trajectory():
    data = _scene()
    data["objects"][0]["pose"] = {"kind": "keyframes", "times": [0.0, 0.05], "positions": [[0, 0, 1], [0.1, 0, 1]],
                                  "rotations": [[0, 0, 0], [0, 0.2, 0]]}
    data["camera"]["trajectory"] = {"kind": "static", "position": [0.0, 0.0, -0.2]}
    scene = scene_from_dict(data)
    assert isinstance(scene.objects[0].trajectory, KeyframedPoses)
    assert np.allclose(scene.trajectory.pose(0.03)[1], [0.0, 0.0, -0.2])


def test_python_objects_validate_too():
    with pytest.raises(ValueError, match="needs at least one MeshObject"):
        MeshScene(Camera(8, 8), 0.1, objects=())
    with pytest.raises(ValueError, match="sphere needs a finite radius"):
        MeshShape("sphere", radius=-1.0)
    with pytest.raises(ValueError, match="border"):
        MeshObject(MeshShape("box", (1.0, 1.0, 1.0)), tx.uniform(2, 2), border="transparent")


def test_catalogue_mesh_scenes_load_and_render():
    for name in ("boxes_depth", "rotating_object"):
        scene = load_scene(name)
        assert isinstance(scene, MeshScene) and scene.duration >= 0.055  # the report's window ends at 55 ms
        image = make_renderer(scene).render(0.05)
        assert image.shape == (260, 346) and np.isfinite(image).all() and image.std() > 0.05


def test_stored_mesh_scene_with_a_mesh_file_round_trips(tmp_path):
    (tmp_path / "quad.obj").write_text(OBJ)
    text = f"""name = "filed"
duration = 0.05
[camera]
width = 32
height = 24
focal = 30.0
[[objects]]
shape = {{ kind = "file", path = "quad.obj", scale = 2.0 }}
texture = {{ kind = "checkerboard", width = 32, height = 32, square = 4 }}
pose = {{ kind = "static", position = [0.0, 0.0, 1.5] }}
"""
    (tmp_path / "filed.toml").write_text(text)
    scene = load_scene(tmp_path / "filed.toml")
    manifest = texture_manifest(scene)
    assert manifest == [{"key": "objects[0].shape", "path": "quad.obj", "absolute": str((tmp_path / "quad.obj").resolve()),
                         "sha256": hashlib.sha256(OBJ.encode()).hexdigest()}]
    again = scene_from_stored(scene.source, source="run.h5:scene", textures=manifest, near=tmp_path)
    assert again.objects[0].shape.file.sha256 == manifest[0]["sha256"]
    depth = make_renderer(again).depth(0.0)
    assert depth[12, 16] == pytest.approx(1.5, rel=1e-4)  # the 2 m quad, scaled from 1 m, fills the view
    (tmp_path / "quad.obj").write_text(OBJ + "v 0 0 0\n")
    with pytest.raises(SceneError, match=r"objects\[0\].shape.path: mesh file 'quad.obj' with sha256"):
        scene_from_stored(scene.source, source="run.h5:scene", textures=manifest, near=tmp_path)
