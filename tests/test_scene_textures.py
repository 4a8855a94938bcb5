"""File textures: nothing printed when one is missing, and scenes stored in output files find them again by hash."""

import hashlib
import json
import shutil

import cv2
import numpy as np
import pytest

from tsmsim.scene import SceneError, load_scene, scene_from_dict, scene_from_stored, texture_manifest
from tsmsim.scene import texture as tx

SCENE = (
    'duration = 0.1\n[camera]\nwidth = 20\nheight = 16\n'
    '[background]\ntexture = { kind = "uniform", width = 30, height = 30, value = 0.2 }\n'
    '[[foreground]]\norigin = [0.0, 0.0]\ntexture = { kind = "file", path = "tex/sprite.png", low = 0.0, high = 1.0 }\n'
)


def _sprite(path, level):
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.full((10, 12), level, np.uint8))
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture
def stored(tmp_path):
    """A scene with a file texture in its own folder: (scene, its manifest, the texture's hash)."""
    digest = _sprite(tmp_path / "made" / "tex" / "sprite.png", 200)
    (tmp_path / "made" / "s.toml").write_text(SCENE)
    scene = load_scene(tmp_path / "made" / "s.toml")
    return scene, texture_manifest(scene), digest


def test_a_missing_texture_file_prints_nothing(tmp_path, capfd):
    (tmp_path / "m.toml").write_text(SCENE)
    with pytest.raises(SceneError, match=r"m.toml: foreground\[0\].texture.path: cannot read texture image .*no such file"):
        load_scene(tmp_path / "m.toml")
    assert capfd.readouterr() == ("", "")


def test_a_texture_file_that_is_not_an_image_prints_nothing(tmp_path, capfd):
    (tmp_path / "tex").mkdir()
    (tmp_path / "tex" / "sprite.png").write_bytes(b"not a png")
    (tmp_path / "m.toml").write_text(SCENE)
    with pytest.raises(SceneError, match="not an image OpenCV can decode"):
        load_scene(tmp_path / "m.toml")
    assert capfd.readouterr() == ("", "")


def test_the_manifest_says_where_each_file_texture_came_from(tmp_path, stored):
    scene, manifest, digest = stored
    assert manifest == [{"key": "foreground[0].texture", "path": "tex/sprite.png",
                         "absolute": str((tmp_path / "made" / "tex" / "sprite.png").resolve()), "sha256": digest}]
    assert json.loads(json.dumps(manifest)) == manifest


def test_a_stored_scene_is_rebuilt_from_another_folder(tmp_path, stored, monkeypatch):
    scene, manifest, _ = stored
    monkeypatch.chdir(tmp_path)  # tex/sprite.png is not here
    rebuilt = scene_from_stored(scene.source, source="run.h5:scene", textures=manifest, near=tmp_path / "elsewhere")
    np.testing.assert_array_equal(rebuilt.foreground[0].texture.intensity, scene.foreground[0].texture.intensity)
    assert texture_manifest(rebuilt) == manifest


def test_a_moved_texture_is_found_beside_the_event_file(tmp_path, stored, monkeypatch):
    scene, manifest, digest = stored
    shutil.move(tmp_path / "made", tmp_path / "moved")
    monkeypatch.chdir(tmp_path)
    rebuilt = scene_from_stored(scene.source, source="run.h5:scene", textures=manifest, near=tmp_path / "moved")
    src = rebuilt.foreground[0].texture.source
    assert src.absolute == (tmp_path / "moved" / "tex" / "sprite.png").resolve() and src.sha256 == digest


def test_a_texture_found_relative_to_the_current_folder_is_the_last_resort(tmp_path, stored, monkeypatch):
    scene, manifest, _ = stored
    shutil.move(tmp_path / "made", tmp_path / "moved")
    monkeypatch.chdir(tmp_path / "moved")
    rebuilt = scene_from_stored(scene.source, source="run.h5:scene", textures=manifest, near=tmp_path)
    assert rebuilt.foreground[0].texture.source.absolute == (tmp_path / "moved" / "tex" / "sprite.png").resolve()


def test_a_modified_texture_is_refused_by_its_hash_and_an_intact_copy_wins(tmp_path, stored, monkeypatch):
    scene, manifest, digest = stored
    monkeypatch.chdir(tmp_path)
    shutil.copytree(tmp_path / "made" / "tex", tmp_path / "copy" / "tex")
    changed = _sprite(tmp_path / "made" / "tex" / "sprite.png", 90)
    with pytest.raises(SceneError) as err:
        scene_from_stored(scene.source, source="run.h5:scene", textures=manifest, near=None)
    message = str(err.value)
    assert message.startswith(f"run.h5:scene: foreground[0].texture.path: texture 'tex/sprite.png' with sha256 "
                              f"{digest} not found; tried: ")
    assert f"its sha256 is {changed}, expected {digest}" in message
    rebuilt = scene_from_stored(scene.source, source="run.h5:scene", textures=manifest, near=tmp_path / "copy")
    assert rebuilt.foreground[0].texture.source.absolute == (tmp_path / "copy" / "tex" / "sprite.png").resolve()
    np.testing.assert_array_equal(rebuilt.foreground[0].texture.intensity, scene.foreground[0].texture.intensity)


def test_a_missing_texture_message_lists_every_path_tried_and_the_hash(tmp_path, stored, monkeypatch):
    scene, manifest, digest = stored
    shutil.rmtree(tmp_path / "made")
    (tmp_path / "cwd").mkdir()
    monkeypatch.chdir(tmp_path / "cwd")
    with pytest.raises(SceneError) as err:
        scene_from_stored(scene.source, source="run.h5:scene", textures=manifest, near=tmp_path / "events")
    message = str(err.value)
    assert f"with sha256 {digest} not found" in message
    for tried in (manifest[0]["absolute"], tmp_path / "events" / "tex" / "sprite.png",
                  tmp_path / "cwd" / "tex" / "sprite.png"):
        assert f"'{tried}': no such file" in message


def test_without_a_manifest_a_stored_scene_looks_in_the_current_then_the_near_folder(tmp_path, stored, monkeypatch):
    scene, _, _ = stored
    monkeypatch.chdir(tmp_path / "made")
    rebuilt = scene_from_stored(scene.source, source="old.h5:scene", textures=None, near=None)
    assert rebuilt.foreground[0].texture.source.absolute == (tmp_path / "made" / "tex" / "sprite.png").resolve()
    monkeypatch.chdir(tmp_path)
    rebuilt = scene_from_stored(scene.source, source="old.h5:scene", textures=None, near=tmp_path / "made")
    assert rebuilt.foreground[0].texture.source.absolute == (tmp_path / "made" / "tex" / "sprite.png").resolve()
    with pytest.raises(SceneError) as err:
        scene_from_stored(scene.source, source="old.h5:scene", textures=None, near=tmp_path / "events")
    message = str(err.value)
    assert message.startswith("old.h5:scene: foreground[0].texture.path: texture 'tex/sprite.png' not found; tried: ")
    assert f"'{tmp_path / 'tex' / 'sprite.png'}': no such file" in message
    assert f"'{tmp_path / 'events' / 'tex' / 'sprite.png'}': no such file" in message


def test_a_scene_stored_as_json_is_rebuilt():
    data = {"duration": 0.1, "camera": {"width": 16, "height": 12},
            "background": {"texture": {"kind": "checkerboard", "width": 32, "height": 32, "square": 4}}}
    scene = scene_from_dict(data)
    rebuilt = scene_from_stored(scene.source, source="run.npz:scene")
    np.testing.assert_array_equal(rebuilt.background.texture.intensity, scene.background.texture.intensity)


@pytest.mark.parametrize(
    "textures, words",
    [
        ([], ["foreground[0].texture", "no entry"]),
        ([{"key": "foreground[0].texture", "path": "other.png", "absolute": "/x", "sha256": "0"}],
         ["foreground[0].texture.path", "'other.png'", "'tex/sprite.png'"]),
        ([{"key": "foreground[0].texture"}], ["texture manifest[0]", "key, path, absolute, sha256"]),
        ("nope", ["texture manifest", "a list"]),
    ],
)
def test_a_manifest_that_does_not_match_the_scene_is_refused(stored, textures, words):
    scene, _, _ = stored
    with pytest.raises(SceneError) as err:
        scene_from_stored(scene.source, source="run.h5:scene", textures=textures)
    assert str(err.value).startswith("run.h5:scene: ")
    for word in words:
        assert word in str(err.value)


def test_stored_text_that_is_neither_toml_nor_json_is_refused():
    with pytest.raises(SceneError, match=r"^run.h5:scene: neither valid TOML .* nor JSON"):
        scene_from_stored("duration = = 1", source="run.h5:scene")


def test_from_file_refuses_another_content_than_the_expected_hash(tmp_path):
    digest = _sprite(tmp_path / "a.png", 10)
    assert tx.from_file(tmp_path / "a.png", sha256=digest).source.sha256 == digest
    with pytest.raises(ValueError, match=f"its sha256 is {digest}, expected 00"):
        tx.from_file(tmp_path / "a.png", sha256="00")
