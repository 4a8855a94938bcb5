"""Load scenes from TOML files (or equivalent dicts) with full validation.

Every key is checked: an unknown key, a wrong type or an out-of-range value
raises :class:`SceneError` naming the file, the dotted key and what was
expected. The format is documented in ``docs/scenes.md``; a minimal scene::

    name = "rectangle"
    duration = 0.1                      # seconds

    [camera]
    width = 346
    height = 260

    [background]
    texture = { kind = "uniform", width = 64, height = 64, value = 0.2 }

    [[foreground]]
    origin = [150, 110]
    texture = { kind = "uniform", width = 60, height = 40, value = 0.8 }
    motion = { kind = "affine", velocity = [400.0, -200.0] }   # px/s
"""

from __future__ import annotations

import json
import math
import sys
import tomllib
from pathlib import Path
from typing import Any

from tsmsim.scene import motion as mo
from tsmsim.scene import texture as tx
from tsmsim.scene.scene import BORDER_MODES, Camera, Layer, Scene

__all__ = ["SCENES_DIR", "SceneError", "available_scenes", "load_scene", "scene_from_dict"]

def _scenes_dir() -> Path:
    checkout = Path(__file__).resolve().parents[2] / "scenes"
    return checkout if checkout.is_dir() else Path(sys.prefix) / "share" / "tsmsim" / "scenes"


SCENES_DIR = _scenes_dir()
"""The bundled scene catalogue: ``scenes/`` at the project root, or where a
non-editable install puts it (``<prefix>/share/tsmsim/scenes``)."""

DEFAULT_SCENE = "rectangle"
"""The scene the demo and the CLI use when none is named."""


class SceneError(ValueError):
    """A scene description is invalid; the message names the file and the key."""


class _Table:
    """One TOML table being read: typed getters that remember which keys were used."""

    def __init__(self, data: Any, key: str, source: str):
        self.key, self.source = key, source
        if not isinstance(data, dict):
            self.fail(key, "a table", data)
        self.data, self.used = data, set()

    def fail(self, key: str, expected: str, got: Any) -> None:
        raise SceneError(f"{self.source}: {key}: expected {expected}, got {got!r}")

    def _path(self, name: str) -> str:
        return f"{self.key}.{name}" if self.key else name

    def has(self, name: str) -> bool:
        return name in self.data

    def get(self, name: str, default: Any = ...) -> Any:
        self.used.add(name)
        if name not in self.data:
            if default is ...:
                raise SceneError(f"{self.source}: {self._path(name)}: required key is missing")
            return default
        return self.data[name]

    def number(self, name: str, default: Any = ..., *, low: float | None = None,
               low_open: bool = False, high: float | None = None, integer: bool = False) -> Any:
        value = self.get(name, default)
        if value is None:
            return None
        kind = "an integer" if integer else "a number"
        ok_type = isinstance(value, int) if integer else isinstance(value, (int, float))
        if isinstance(value, bool) or not ok_type or not math.isfinite(value):
            self.fail(self._path(name), kind, value)
        if low is not None and (value <= low if low_open else value < low):
            self.fail(self._path(name), f"{kind} {'>' if low_open else '>='} {low}", value)
        if high is not None and value > high:
            self.fail(self._path(name), f"{kind} <= {high}", value)
        return value

    def vector(self, name: str, size: int, default: Any = ...) -> Any:
        value = self.get(name, default)
        if value is None or value is default:
            return value
        if (not isinstance(value, list) or len(value) != size
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                           for v in value)):
            self.fail(self._path(name), f"a list of {size} numbers", value)
        return [float(v) for v in value]

    def string(self, name: str, default: Any = ..., choices: tuple[str, ...] | None = None) -> Any:
        value = self.get(name, default)
        if not isinstance(value, str):
            self.fail(self._path(name), "a string", value)
        if choices is not None and value not in choices:
            self.fail(self._path(name), f"one of {', '.join(choices)}", value)
        return value

    def table(self, name: str, default: Any = ...) -> "_Table | None":
        value = self.get(name, default)
        return None if value is None else _Table(value, self._path(name), self.source)

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            known = ", ".join(sorted(self.used))
            raise SceneError(
                f"{self.source}: {self._path(unknown[0])}: unknown key (known keys here: {known})"
            )


def _keyframe_table(t: _Table, name: str, size: int) -> tuple[list[float], list]:
    kf = t.table(name)
    times = kf.get("times")
    values = kf.get("values")
    kf.finish()
    if (not isinstance(times, list) or len(times) < 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in times)):
        kf.fail(kf._path("times"), "a list of at least 2 times in seconds", times)
    if any(b <= a for a, b in zip(times, times[1:])):
        kf.fail(kf._path("times"), "strictly increasing times", times)
    if not isinstance(values, list) or len(values) != len(times):
        kf.fail(kf._path("values"), f"a list of {len(times)} values (one per time)", values)
    for v in values:
        flat = v if isinstance(v, list) else [v]
        if len(flat) != size or not all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in flat):
            kf.fail(kf._path("values"), f"values of {size} number(s) each", values)
    return [float(x) for x in times], values


TEXTURE_KINDS = ("uniform", "checkerboard", "bars", "grating", "noise", "photo", "file")


def _texture(t: _Table, base_dir: Path | None) -> tx.Texture:
    kind = t.string("kind", choices=TEXTURE_KINDS)
    tone = {}
    if kind != "uniform":
        tone = {"low": t.number("low", tx.DEFAULT_LOW, low=0.0),
                "high": t.number("high", tx.DEFAULT_HIGH, low=0.0)}
        if tone["high"] < tone["low"]:
            t.fail(t._path("high"), f"a number >= low ({tone['low']})", tone["high"])
    if kind in ("photo", "file"):
        blur = t.number("blur", 0.0, low=0.0)
        if kind == "photo":
            name = t.string("name", choices=tx.BUNDLED_IMAGES)
            t.finish()
            return tx.photo(name, blur=blur, **tone)
        path = Path(t.string("path"))
        if not path.is_absolute() and base_dir is not None:
            path = base_dir / path
        t.finish()
        try:
            return tx.from_file(path, blur=blur, **tone)
        except ValueError as err:
            raise SceneError(f"{t.source}: {t._path('path')}: {err}") from None
    size = {"width": t.number("width", integer=True, low=1), "height": t.number("height", integer=True, low=1)}
    if kind == "uniform":
        tex = tx.uniform(**size, value=t.number("value", tx.DEFAULT_HIGH, low=0.0))
    elif kind == "checkerboard":
        tex = tx.checkerboard(**size, square=t.number("square", 16, integer=True, low=1),
                              blur=t.number("blur", 0.0, low=0.0), **tone)
    elif kind == "bars":
        tex = tx.bars(**size, period=t.number("period", 16.0, low=0.0, low_open=True),
                      duty=t.number("duty", 0.5, low=0.0, low_open=True, high=0.999),
                      angle=t.number("angle", 0.0), blur=t.number("blur", 0.0, low=0.0), **tone)
    elif kind == "grating":
        tex = tx.grating(**size, period=t.number("period", 32.0, low=0.0, low_open=True),
                         angle=t.number("angle", 0.0), **tone)
    else:
        tex = tx.noise(**size, seed=t.number("seed", 0, integer=True, low=0),
                       scale=t.number("scale", 4.0, low=0.0), **tone)
    t.finish()
    return tex


MOTION_KINDS = ("static", "affine", "plane")


def _affine(t: _Table, center: list[float], origin: list[float], scale: float) -> mo.AffineMotion:
    if t.has("velocity") and t.has("translation"):
        t.fail(t._path("velocity"), "either velocity or translation keyframes, not both", "both")
    if t.has("translation"):
        translation = mo.keyframes(*_keyframe_table(t, "translation", 2))
    else:
        translation = mo.constant([0.0, 0.0], t.vector("velocity", 2, [0.0, 0.0]))
    if t.has("angle"):
        angle = mo.keyframes(*_keyframe_table(t, "angle", 1))
    else:
        angle = mo.constant(0.0, t.number("angular_velocity", 0.0))
    if t.has("scale"):
        times, values = _keyframe_table(t, "scale", 1)
        flat = [v[0] if isinstance(v, list) else v for v in values]
        if any(v <= 0 for v in flat):
            t.fail(t._path("scale.values"), "scale factors > 0", flat)
        log_scale = mo.keyframes(times, [math.log(v) for v in flat])
    else:
        log_scale = mo.constant(0.0, t.number("scale_rate", 0.0))
    center = t.vector("center", 2, center)
    t.finish()
    return mo.AffineMotion(translation, angle, log_scale, tuple(center), tuple(origin), scale)


def _camera_trajectory(t: _Table) -> mo.CameraTrajectory:
    kind = t.string("kind", choices=("twist", "keyframes"))
    if kind == "twist":
        traj = mo.ConstantTwist(
            linear=tuple(t.vector("linear", 3, [0.0, 0.0, 0.0])),
            angular=tuple(t.vector("angular", 3, [0.0, 0.0, 0.0])),
            position=tuple(t.vector("position", 3, [0.0, 0.0, 0.0])),
            rotation=tuple(t.vector("rotation", 3, [0.0, 0.0, 0.0])),
        )
        t.finish()
        return traj
    times = t.get("times")
    positions, rotations = t.get("positions"), t.get("rotations")
    t.finish()
    n = len(times) if isinstance(times, list) else 0
    if n < 2 or any(not isinstance(v, (int, float)) for v in times) or any(b <= a for a, b in zip(times, times[1:])):
        t.fail(t._path("times"), "a list of at least 2 strictly increasing times", times)
    for name, value in (("positions", positions), ("rotations", rotations)):
        if (not isinstance(value, list) or len(value) != n
                or not all(isinstance(v, list) and len(v) == 3 for v in value)):
            t.fail(t._path(name), f"a list of {n} [x, y, z] triples", value)
    return mo.KeyframedPoses(times, positions, rotations)


def _layer(t: _Table, camera: Camera, base_dir: Path | None, background: bool) -> Layer:
    texture = _texture(t.table("texture"), base_dir)
    border = t.string("border", "reflect" if background else "transparent", choices=BORDER_MODES)
    scale = t.number("texture_scale", 1.0, low=0.0, low_open=True)
    th, tw = texture.shape
    k = camera.intrinsics
    centred = [k.cx - scale * (tw - 1) / 2, k.cy - scale * (th - 1) / 2]
    origin = t.vector("origin", 2, centred)
    name = t.string("name", "background" if background else "")
    mt = t.table("motion", {"kind": "static"})
    kind = mt.string("kind", choices=MOTION_KINDS)
    center = [origin[0] + scale * (tw - 1) / 2, origin[1] + scale * (th - 1) / 2]
    if kind == "static":
        mt.finish()
        motion: mo.Motion = mo.AffineMotion(center=tuple(center), origin=tuple(origin), texture_scale=scale)
    elif kind == "affine":
        motion = _affine(mt, center, origin, scale)
    else:
        if t.has("origin"):
            t.fail(t._path("origin"), "no origin for a plane layer (the plane is centred on the optical axis)",
                   t.get("origin"))
        motion = mo.PlaneMotion(
            k, _camera_trajectory(mt.table("camera")), texture.shape,
            depth=mt.number("depth", 1.0, low=0.0, low_open=True),
            plane_rotation=tuple(mt.vector("plane_rotation", 3, [0.0, 0.0, 0.0])),
            texture_scale=scale,
        )
        mt.finish()
    t.finish()
    return Layer(texture, motion, border, name)


def scene_from_dict(data: dict, source: str = "<dict>", base_dir: Path | None = None,
                    text: str | None = None) -> Scene:
    """Build a :class:`Scene` from a dict with the TOML layout (see module doc)."""
    top = _Table(data, "", source)
    ct = top.table("camera")
    camera = Camera(
        ct.number("width", integer=True, low=1), ct.number("height", integer=True, low=1),
        ct.number("focal", None, low=0.0, low_open=True), ct.number("cx", None), ct.number("cy", None),
    )
    ct.finish()
    duration = top.number("duration", low=0.0, low_open=True)
    background = _layer(top.table("background"), camera, base_dir, background=True)
    items = top.get("foreground", [])
    if not isinstance(items, list):
        top.fail("foreground", "an array of tables ([[foreground]])", items)
    foreground = tuple(
        _layer(_Table(item, f"foreground[{i}]", source), camera, base_dir, background=False)
        for i, item in enumerate(items)
    )
    scene = Scene(
        camera, float(duration), background, foreground,
        name=top.string("name", Path(source).stem), description=top.string("description", ""),
        source=text if text is not None else json.dumps(data, sort_keys=True),
    )
    top.finish()
    return scene


def available_scenes() -> list[str]:
    """Names of the bundled scenes in :data:`SCENES_DIR`."""
    return sorted(p.stem for p in SCENES_DIR.glob("*.toml"))


def load_scene(name_or_path: str | Path) -> Scene:
    """Load a scene from a TOML file, or a bundled scene by name (e.g. ``"rectangle"``)."""
    path = Path(name_or_path)
    if not path.exists() and path.suffix == "" and (SCENES_DIR / f"{path}.toml").exists():
        path = SCENES_DIR / f"{path}.toml"
    if not path.exists():
        raise SceneError(
            f"{name_or_path}: no such scene file or bundled scene (bundled: {', '.join(available_scenes())})"
        )
    text = path.read_text(encoding="utf-8")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SceneError(f"{path}: not valid TOML: {err}") from None
    return scene_from_dict(data, source=str(path), base_dir=path.parent, text=text)
