"""Fuzzing the loader: a mutated catalogue scene loads or raises SceneError naming its source, nothing else.

Mutations are drawn by hypothesis: replace the value at a dotted key (list
items included) by a nasty value, delete a key, add an unknown key; and, on
the TOML bytes, overwrite, insert or delete bytes, insert TOML tokens and
byte sequences that are not UTF-8. The number of examples follows the
hypothesis profile (``TSMSIM_HYPOTHESIS_PROFILE=thorough`` for >= 1,000 per test).
"""

import copy
import math
import tomllib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tsmsim.scene import Scene, SceneError, available_scenes, catalogue_toml, load_scene, scene_from_dict

CATALOGUE = {name: catalogue_toml(name) for name in available_scenes()}
EXAMPLES = 2 * settings().max_examples  # 50 with the ci profile, 1,000 with thorough

NASTY = st.sampled_from([
    math.nan, math.inf, -math.inf, -1, 0, 1, -1.0, 0.0, 1e300, -1e300, 1e-300, 5e-324, 5e14,
    500_000_000_000_000, 2**63, -(2**63), 10**30, -(10**30), 10**400, True, False,
    "", "x", "brick", "plane", [], [[]], [[[1.0]]], [1, [2, 3]], ["a", "b", "c"], [math.nan] * 3,
    [1e300] * 3, [0.0, 0.0], [1e300, 1e300], [[0.0, 0.0, 0.0]] * 2, {}, {"kind": "uniform"}, {"x": 1},
])
UNKNOWN_KEYS = st.sampled_from(["colour", "widht", "speed", "", "Kind"])
TOKENS = [b"nan", b"inf", b"-inf", b"-1", b"0", b"1e300", b"5e14", b"99999999999999999999", b'"x"', b"[", b"]",
          b"{", b"}", b",", b"=", b"\n", b"#", b".", b"[[foreground]]\n", b"true"]
NOT_UTF8 = [b"\xff", b"\x80", b"\xc3\x28", b"\xe2\x82", b"\xed\xa0\x80", b"\xf4\x90\x80\x80", b"\xfe\xfe"]


def _paths(node, prefix=()):
    """Every dotted key under ``node``, list items included, as tuples of keys and indices."""
    items = node.items() if isinstance(node, dict) else enumerate(node)
    for key, value in items:
        yield (*prefix, key)
        if isinstance(value, (dict, list)):
            yield from _paths(value, (*prefix, key))


def _at(data, path):
    for key in path:
        data = data[key]
    return data


def _dotted(path):
    return "".join(f"[{k}]" if isinstance(k, int) else f".{k}" for k in path).lstrip(".")


@st.composite
def mutated_scene_dicts(draw):
    name = draw(st.sampled_from(sorted(CATALOGUE)))
    data = tomllib.loads(CATALOGUE[name])
    done = []
    for _ in range(draw(st.integers(1, 3))):
        how = draw(st.sampled_from(["replace", "replace", "delete", "add"]))
        if how == "add":
            tables = [()] + [p for p in _paths(data) if isinstance(_at(data, p), dict)]
            where = draw(st.sampled_from(tables))
            key = draw(UNKNOWN_KEYS)
            _at(data, where)[key] = copy.deepcopy(draw(NASTY))
            done.append(f"add {_dotted((*where, key))}")
            continue
        paths = list(_paths(data))
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent = _at(data, path[:-1])
        if how == "replace":
            value = copy.deepcopy(draw(NASTY))
            parent[path[-1]] = value
            done.append(f"{_dotted(path)} = {value!r}")
        else:
            del parent[path[-1]]
            done.append(f"del {_dotted(path)}")
    return name, data, done


@st.composite
def mutated_scene_bytes(draw):
    name = draw(st.sampled_from(sorted(CATALOGUE)))
    raw = bytearray(CATALOGUE[name].encode("utf-8"))
    for _ in range(draw(st.integers(1, 4))):
        how = draw(st.sampled_from(["set", "token", "binary", "delete", "not_utf8"]))
        i = draw(st.integers(0, len(raw)))
        if how == "set" and i < len(raw):
            raw[i] = draw(st.integers(0, 255))
        elif how == "token":
            raw[i:i] = draw(st.sampled_from(TOKENS))
        elif how == "binary":
            raw[i:i] = draw(st.binary(min_size=1, max_size=8))
        elif how == "delete":
            del raw[i:i + draw(st.integers(1, 12))]
        else:
            raw[i:i] = draw(st.sampled_from(NOT_UTF8))
    return name, bytes(raw)


def _check_loaded(scene):
    assert isinstance(scene, Scene)
    for layer in scene.layers:
        assert np.all(np.isfinite(layer.motion.homography(scene.duration)))


@settings(max_examples=EXAMPLES)
@given(mutated_scene_dicts())
def test_a_mutated_scene_dict_loads_or_raises_scene_error_naming_its_source(case):
    name, data, _ = case
    source = f"fuzz/{name}.toml"
    try:
        scene = scene_from_dict(data, source=source)
    except SceneError as err:
        assert str(err).startswith(f"{source}: ")
    else:
        _check_loaded(scene)


@settings(max_examples=EXAMPLES)
@given(mutated_scene_bytes())
def test_a_mutated_scene_file_loads_or_raises_scene_error_naming_it(tmp_path_factory, case):
    name, raw = case
    path = tmp_path_factory.mktemp("fuzz") / f"{name}.toml"
    path.write_bytes(raw)
    try:
        scene = load_scene(path)
    except SceneError as err:
        assert str(err).startswith(f"{path}: ")
    else:
        _check_loaded(scene)


def _mutated(name, path, value):
    data = tomllib.loads(CATALOGUE[name])
    _at(data, path[:-1])[path[-1]] = value
    return data


@pytest.mark.parametrize(
    "name, path, value, key",
    [  # what fuzzing found, kept so that the derandomised ci profile checks it every time
        ("tilted_plane", ("background", "motion", "camera", "rotations", 0), [1e300] * 3,
         "background.motion.camera.rotations[0]"),
        ("tilted_plane", ("background", "motion", "camera", "rotations", 1), [0.0, "a", 1.0],
         "background.motion.camera.rotations[1]"),
        ("tilted_plane", ("background", "motion", "camera", "positions", 1), [0.0, [1.0], 1.0],
         "background.motion.camera.positions[1]"),
        ("tilted_plane", ("background", "motion", "camera", "positions"), [[0.0, 0.0, 0.0]] * 2,
         "background.motion.camera.positions"),
        ("tilted_plane", ("background", "motion", "camera", "times", 0), -1e300, "background.motion.camera"),
        ("speed_change", ("background", "motion", "translation", "times", 0), -1e300,
         "background.motion.translation"),
        ("speed_change", ("background", "motion", "translation", "times", 1), math.nan,
         "background.motion.translation.times"),
        ("speed_change", ("background", "motion", "translation", "values", 1), [math.nan, 0.0],
         "background.motion.translation.values[1]"),
        ("zoom", ("background", "motion", "camera", "rotation"), [1e300] * 3, "background.motion.camera.rotation"),
        ("tilted_plane", ("background", "motion", "plane_rotation"), [1e300] * 3, "background.motion.plane_rotation"),
        ("rectangle", ("foreground", 0, "texture", "width"), 500_000_000_000_000, "foreground[0].texture.width"),
        ("rectangle", ("foreground", 0, "texture", "height"), 10**400, "foreground[0].texture.height"),
        ("checkerboard", ("background", "texture", "square"), 10**400, "background.texture.square"),
        ("objects", ("foreground", 2, "texture", "scale"), 5e14, "foreground[2].texture.scale"),
        ("objects", ("foreground", 0, "texture", "value"), 1e300, "foreground[0].texture.value"),
        ("rectangle", ("duration",), 10**400, "duration"),
    ],
)
def test_values_fuzzing_found_raise_scene_error_naming_the_key(name, path, value, key):
    with pytest.raises(SceneError) as err:
        scene_from_dict(_mutated(name, path, value), source="fuzz.toml")
    assert str(err.value).startswith(f"fuzz.toml: {key}: ")


def test_a_scene_file_that_is_not_utf8_raises_scene_error_naming_the_byte(tmp_path):
    path = tmp_path / "latin1.toml"
    path.write_bytes(CATALOGUE["rectangle"].encode("utf-8").replace(b"Bright", b"Br\xefght"))
    with pytest.raises(SceneError, match=r"latin1.toml: not UTF-8 text .*byte 0xef at offset \d+"):
        load_scene(path)
