"""The catalogue ships inside the package and a bare name means a catalogue scene, never a file here."""

import tomllib
from importlib import resources
from pathlib import Path

import pytest

from tsmsim.scene import SceneError, available_scenes, catalogue_toml, load_scene
from tsmsim.scene.loader import CATALOGUE_PACKAGE

ROOT = Path(__file__).resolve().parents[1]
IMPOSTOR = ('name = "impostor"\nduration = 0.1\n[camera]\nwidth = 8\nheight = 8\n'
            '[background]\ntexture = { kind = "uniform", width = 8, height = 8 }\n')


def test_the_catalogue_is_the_toml_files_of_the_catalogue_package():
    listed = sorted(e.name[:-5] for e in resources.files(CATALOGUE_PACKAGE).iterdir() if e.name.endswith(".toml"))
    assert listed == available_scenes() and len(listed) >= 8


@pytest.mark.parametrize("name", available_scenes())
def test_every_catalogue_scene_loads_by_name_from_the_package_resources(name, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # nothing depends on the current folder
    text = (resources.files(CATALOGUE_PACKAGE) / f"{name}.toml").read_text(encoding="utf-8")
    scene = load_scene(name)
    assert scene.source == text == catalogue_toml(name)
    assert scene.name == tomllib.loads(text).get("name", name)


def test_a_bare_name_is_a_catalogue_scene_even_beside_a_file_of_that_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "brick").write_text(IMPOSTOR)
    assert load_scene("brick").name == "brick"
    assert load_scene("./brick").name == "impostor"
    assert load_scene(Path("brick")).name == "impostor"


def test_a_name_ending_in_toml_is_a_file(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SceneError, match=r"^brick.toml: no such scene file"):
        load_scene("brick.toml")
    (tmp_path / "brick.toml").write_text(IMPOSTOR)
    assert load_scene("brick.toml").name == "impostor"


def test_an_unknown_catalogue_name_lists_the_catalogue_and_says_how_to_give_a_file():
    with pytest.raises(SceneError) as err:
        load_scene("bricks")
    message = str(err.value)
    assert message.startswith("'bricks': no catalogue scene of that name")
    assert "rectangle" in message and "'./bricks'" in message
    with pytest.raises(SceneError, match="no catalogue scene"):
        catalogue_toml("bricks")


def test_pyproject_ships_the_catalogue_and_lists_every_package():
    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert setuptools["package-dir"] == {CATALOGUE_PACKAGE: "scenes"}
    assert setuptools["package-data"][CATALOGUE_PACKAGE] == ["*.toml"]
    on_disk = {".".join(p.parent.relative_to(ROOT).parts) for top in ("tsmsim", "estimator")
               for p in (ROOT / top).rglob("__init__.py")}
    assert set(setuptools["packages"]) == on_disk | {CATALOGUE_PACKAGE}
    assert "data-files" not in setuptools
