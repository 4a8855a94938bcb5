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

Besides each value, the loader checks what the values make together, so that
a scene it returns can be simulated in finite time and memory with finite
ground truth: the camera is at most :data:`~tsmsim.scene.scene.MAX_CAMERA_SIDE`
px a side, a texture holds at most
:data:`~tsmsim.scene.texture.MAX_TEXTURE_PIXELS` texels, and at
:data:`MOTION_CHECK_TIMES` times over the scene's duration every layer's
homography is finite and invertible (a camera never meets the plane it looks
at) and no image point moves faster than :data:`MAX_IMAGE_SPEED`.

The catalogue (``scenes/`` of the project) is installed as the package
:data:`CATALOGUE_PACKAGE` and read with :mod:`importlib.resources`.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tomllib
from collections.abc import Callable
from dataclasses import replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import brentq
from scipy.spatial.transform import Rotation

from tsmsim.scene import mesh as msh
from tsmsim.scene import motion as mo
from tsmsim.scene import texture as tx
from tsmsim.scene.scene import BORDER_MODES, MAX_CAMERA_SIDE, Camera, Layer, Scene
from tsmsim.sensor.sampling import DEFAULT_MAX_DISPLACEMENT, SamplingConfig

__all__ = [
    "CATALOGUE_PACKAGE",
    "DEFAULT_SCENE",
    "MAX_IMAGE_SPEED",
    "MOTION_CHECK_TIMES",
    "SceneError",
    "available_scenes",
    "catalogue_toml",
    "load_scene",
    "scene_from_dict",
    "scene_from_stored",
    "texture_manifest",
]

CATALOGUE_PACKAGE = "tsmsim.catalogue"
"""The package holding the scene catalogue: the project's ``scenes/`` folder,
mapped into the installed package by ``pyproject.toml`` (``package-dir``)."""

DEFAULT_SCENE = "rectangle"
"""The scene the demo and the CLI use when none is named."""

_DEFAULT_SAMPLING = SamplingConfig()
MAX_IMAGE_SPEED = _DEFAULT_SAMPLING.max_rate * DEFAULT_MAX_DISPLACEMENT
"""Largest image speed a scene may reach anywhere in the frame, px/s (5e5).

Above it the default sampling's render-rate cap (``SamplingConfig.max_rate``,
1e6 Hz) wins over its rule of at most ``DEFAULT_MAX_DISPLACEMENT`` (0.5 px)
of motion between renders, so the pixel model's linear-in-time assumption
would no longer hold."""

MOTION_CHECK_TIMES = 129
"""Evenly spaced times in ``[0, duration]`` (ends included) at which the
loader checks each layer's motion."""

_SPEED_GRID = 9
"""Image points per axis (corners included) at which speeds are checked, as
:func:`tsmsim.groundtruth.max_speed` does while simulating."""


class SceneError(ValueError):
    """A scene description is invalid; the message names the file and the key."""


def _show(value: Any) -> str:
    """``repr(value)``, shortened for long values."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 10**20:
        return f"an integer of {value.bit_length()} bits (about {'-' if value < 0 else ''}2**{value.bit_length() - 1})"
    text = repr(value)
    return text if len(text) <= 200 else f"{text[:200]}... ({len(text)} characters)"


def _real(value: Any) -> float | None:
    """``value`` as a finite float, or None if it is not a finite real number (bools are not)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    try:
        number = float(value)
    except OverflowError:  # an int beyond float range
        return None
    return number if math.isfinite(number) else None


class _Table:
    """One TOML table being read: typed getters that remember which keys were used."""

    def __init__(self, data: Any, key: str, source: str):
        self.key, self.source = key, source
        if not isinstance(data, dict) or not all(isinstance(k, str) for k in data):
            self.fail(key, "a table (with string keys)", data)
        self.data, self.used = data, set()

    def fail(self, key: str, expected: str, got: Any) -> None:
        raise SceneError(f"{self.source}: {key}: expected {expected}, got {_show(got)}")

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

    def number(self, name: str, default: Any = ..., *, low: float | None = None, low_open: bool = False,
               high: float | None = None, high_name: str = "", integer: bool = False) -> Any:
        value = self.get(name, default)
        if value is None:
            return None
        noun = "integer" if integer else "number"
        kind = f"an {noun}" if integer else f"a {noun}"
        if isinstance(value, bool) or not isinstance(value, int if integer else (int, float)):
            self.fail(self._path(name), kind, value)
        if _real(value) is None:  # NaN, an infinity, or an integer beyond float range
            self.fail(self._path(name), f"a finite {noun}", value)
        if low is not None and (value <= low if low_open else value < low):
            self.fail(self._path(name), f"{kind} {'>' if low_open else '>='} {low}", value)
        if high is not None and value > high:
            self.fail(self._path(name), f"{kind} <= {high:.6g}{f' ({high_name})' if high_name else ''}", value)
        return value

    def vector(self, name: str, size: int, default: Any = ...) -> Any:
        value = self.get(name, default)
        if value is default:
            return value
        if not isinstance(value, list) or len(value) != size or any(_real(v) is None for v in value):
            self.fail(self._path(name), f"a list of {size} numbers, all finite", value)
        return [float(v) for v in value]

    def string(self, name: str, default: Any = ..., choices: tuple[str, ...] | None = None) -> Any:
        value = self.get(name, default)
        if not isinstance(value, str):
            self.fail(self._path(name), "a string", value)
        if choices is not None and value not in choices:
            self.fail(self._path(name), f"one of {', '.join(choices)}", value)
        return value

    def table(self, name: str, default: Any = ...) -> _Table:
        return _Table(self.get(name, default), self._path(name), self.source)

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            known = ", ".join(sorted(self.used))
            raise SceneError(
                f"{self.source}: {self._path(unknown[0])}: unknown key (known keys here: {known})"
            )


def _rotation_vector(t: _Table, key: str, value: list[float]) -> list[float]:
    """``value`` if it is a rotation vector scipy can turn into a rotation (its norm does not overflow)."""
    with np.errstate(all="ignore"):
        usable = np.all(np.isfinite(Rotation.from_rotvec(value).as_quat()))
    if not usable:
        t.fail(key, "a rotation vector in radians whose angle (norm) is below 1e154", value)
    return value


def _times(t: _Table, name: str, value: Any) -> list[float]:
    """Keyframe times: at least two finite, strictly increasing seconds."""
    if (not isinstance(value, list) or len(value) < 2 or any(_real(v) is None for v in value)
            or any(b <= a for a, b in zip(value, value[1:]))):
        t.fail(t._path(name), "a list of at least 2 finite, strictly increasing times in seconds", value)
    return [float(v) for v in value]


def _rows(t: _Table, name: str, value: Any, n: int, size: int, scalar: bool = False) -> list[list[float]]:
    """Keyframe values: ``n`` lists of ``size`` finite numbers (or bare numbers if ``scalar``)."""
    shape = f"[{', '.join('xyz'[:size])}]" if size > 1 else "number"
    if not isinstance(value, list) or len(value) != n:
        t.fail(t._path(name), f"a list of {n} values {shape} (one per time)", value)
    rows = []
    for i, row in enumerate(value):
        row = [row] if scalar and not isinstance(row, list) else row
        if not isinstance(row, list) or len(row) != size or any(_real(v) is None for v in row):
            t.fail(f"{t._path(name)}[{i}]", f"a {shape} of finite numbers" if size > 1 else "a finite number", row)
        rows.append([float(v) for v in row])
    return rows


def _fitted(t: _Table, key: str, times: list[float], build: Callable[[], Any]) -> Any:
    """``build()``, a spline through keyframes at ``times``; SceneError under ``key`` if none fits."""
    try:
        with np.errstate(all="ignore"):  # reported below, not warned about
            return build()
    except ValueError as err:  # e.g. times so unevenly spaced that the spline's slopes overflow
        raise SceneError(f"{t.source}: {key}: expected keyframes a finite spline fits, got times {_show(times)} "
                         f"({err})") from None


def _keyframe_table(t: _Table, name: str, size: int, log: bool = False) -> mo.Trajectory:
    """The trajectory of the keyframe table ``name``, through the logs of its values if ``log``."""
    kf = t.table(name)
    times = _times(kf, "times", kf.get("times"))
    values = _rows(kf, "values", kf.get("values"), len(times), size, scalar=size == 1)
    kf.finish()
    if log:
        for i, (v,) in enumerate(values):
            if v <= 0:
                kf.fail(kf._path(f"values[{i}]"), "a scale factor > 0", v)
        values = [[math.log(v)] for (v,) in values]
    return _fitted(t, kf.key, times, lambda: mo.keyframes(times, values))


# A texture finder: (dotted key of the texture, its path as written) -> (candidate
# files in order, the SHA-256 the accepted one must have or None).
_Finder = Callable[[str, str], tuple[list[Path], str | None]]


def _beside(base_dir: Path | None) -> _Finder:
    """Find file textures relative to ``base_dir`` (the scene file's folder), else the current folder."""
    def find(key: str, written: str) -> tuple[list[Path], None]:
        return [base_dir / written if base_dir is not None else Path(written)], None
    return find


TEXTURE_KINDS = ("uniform", "checkerboard", "bars", "grating", "noise", "photo", "file")


def _file_texture(t: _Table, find: _Finder, blur: float, tone: dict) -> tx.Texture:
    written = t.string("path")
    t.finish()
    candidates, sha256 = find(t.key, written)
    tried = []
    for candidate in dict.fromkeys(candidates):
        try:
            tex = tx.from_file(candidate, blur=blur, sha256=sha256, **tone)
        except ValueError as err:  # missing, unreadable, another content or not an image: try the next
            tried.append(str(err))
            continue
        return replace(tex, source=replace(tex.source, path=written))
    if len(tried) == 1 and sha256 is None:
        raise SceneError(f"{t.source}: {t._path('path')}: {tried[0]}")
    wanted = f" with sha256 {sha256}" if sha256 is not None else ""
    raise SceneError(f"{t.source}: {t._path('path')}: texture {written!r}{wanted} not found; tried: {'; '.join(tried)}")


def _texture(t: _Table, find: _Finder) -> tx.Texture:
    kind = t.string("kind", choices=TEXTURE_KINDS)
    intensity = {"low": 0.0, "high": tx.MAX_INTENSITY, "high_name": "MAX_INTENSITY"}
    tone = {}
    if kind != "uniform":
        tone = {"low": t.number("low", tx.DEFAULT_LOW, **intensity),
                "high": t.number("high", tx.DEFAULT_HIGH, **intensity)}
        if tone["high"] < tone["low"]:
            t.fail(t._path("high"), f"a number >= low ({tone['low']})", tone["high"])
    smoothing = {"low": 0.0, "high": tx.MAX_BLUR, "high_name": "MAX_BLUR"}
    if kind in ("photo", "file"):
        blur = t.number("blur", 0.0, **smoothing)
        if kind == "file":
            return _file_texture(t, find, blur, tone)
        name = t.string("name", choices=tx.BUNDLED_IMAGES)
        t.finish()
        return tx.photo(name, blur=blur, **tone)
    size = {"width": t.number("width", integer=True, low=1), "height": t.number("height", integer=True, low=1)}
    if size["width"] * size["height"] > tx.MAX_TEXTURE_PIXELS:
        side, other = ("width", "height") if size["width"] >= size["height"] else ("height", "width")
        t.fail(t._path(side), f"an integer <= {tx.MAX_TEXTURE_PIXELS // size[other]} for {other} {size[other]} "
               f"(width x height <= MAX_TEXTURE_PIXELS = {tx.MAX_TEXTURE_PIXELS} texels)", size[side])
    if kind == "uniform":
        make, params = tx.uniform, {"value": t.number("value", tx.DEFAULT_HIGH, **intensity)}
    elif kind == "checkerboard":
        make, params = tx.checkerboard, {"square": t.number("square", 16, integer=True, low=1),
                                         "blur": t.number("blur", 0.0, **smoothing), **tone}
    elif kind == "bars":
        make, params = tx.bars, {"period": t.number("period", 16.0, low=0.0, low_open=True),
                                 "duty": t.number("duty", 0.5, low=0.0, low_open=True, high=0.999),
                                 "angle": t.number("angle", 0.0), "blur": t.number("blur", 0.0, **smoothing), **tone}
    elif kind == "grating":
        make, params = tx.grating, {"period": t.number("period", 32.0, low=0.0, low_open=True),
                                    "angle": t.number("angle", 0.0), **tone}
    else:
        make, params = tx.noise, {"seed": t.number("seed", 0, integer=True, low=0),
                                  "scale": t.number("scale", 4.0, **smoothing), **tone}
    t.finish()
    try:
        with np.errstate(all="ignore"):  # an overflow is reported below, not warned about
            return make(**size, **params)
    except ValueError as err:  # what only the pattern can tell, e.g. a period so short that its phase overflows
        raise SceneError(f"{t.source}: {t.key}: {err}") from None


MOTION_KINDS = ("static", "affine", "plane")


def _affine(t: _Table, center: list[float], origin: list[float], scale: float) -> tuple[mo.AffineMotion, dict]:
    """The motion, and the key that sets each of its trajectories (for messages)."""
    if t.has("velocity") and t.has("translation"):
        t.fail(t._path("velocity"), "either velocity or translation keyframes, not both", "both")
    keys = {"translation": "translation" if t.has("translation") else "velocity",
            "angle": "angle" if t.has("angle") else "angular_velocity",
            "log_scale": "scale" if t.has("scale") else "scale_rate"}
    if t.has("translation"):
        translation = _keyframe_table(t, "translation", 2)
    else:
        translation = mo.constant([0.0, 0.0], t.vector("velocity", 2, [0.0, 0.0]))
    if t.has("angle"):
        angle = _keyframe_table(t, "angle", 1)
    else:
        angle = mo.constant(0.0, t.number("angular_velocity", 0.0))
    if t.has("scale"):
        log_scale = _keyframe_table(t, "scale", 1, log=True)
    else:
        log_scale = mo.constant(0.0, t.number("scale_rate", 0.0))
    center = t.vector("center", 2, center)
    t.finish()
    return mo.AffineMotion(translation, angle, log_scale, tuple(center), tuple(origin), scale), keys


def _camera_trajectory(t: _Table) -> mo.CameraTrajectory:
    kind = t.string("kind", choices=("twist", "keyframes"))
    if kind == "twist":
        traj = mo.ConstantTwist(
            linear=tuple(t.vector("linear", 3, [0.0, 0.0, 0.0])),
            angular=tuple(t.vector("angular", 3, [0.0, 0.0, 0.0])),
            position=tuple(t.vector("position", 3, [0.0, 0.0, 0.0])),
            rotation=tuple(_rotation_vector(t, t._path("rotation"), t.vector("rotation", 3, [0.0, 0.0, 0.0]))),
        )
        t.finish()
        return traj
    times = _times(t, "times", t.get("times"))
    positions = _rows(t, "positions", t.get("positions"), len(times), 3)
    rotations = [_rotation_vector(t, f"{t._path('rotations')}[{i}]", row)
                 for i, row in enumerate(_rows(t, "rotations", t.get("rotations"), len(times), 3))]
    t.finish()
    return _fitted(t, t.key, times, lambda: mo.KeyframedPoses(times, positions, rotations))


def _frame_points(shape: tuple[int, int]) -> np.ndarray:
    """``_SPEED_GRID`` x ``_SPEED_GRID`` homogeneous image points spanning the frame, corners included."""
    h, w = shape
    xs, ys = np.meshgrid(np.linspace(0, w - 1, _SPEED_GRID), np.linspace(0, h - 1, _SPEED_GRID))
    return np.stack([xs.ravel(), ys.ravel(), np.ones(xs.size)], axis=1)


def _plane_crossing(motion: mo.PlaneMotion, times: np.ndarray) -> float | None:
    """The first time (s) at which the camera lies in the plane, or None if it stays on one side."""
    side = np.sign([motion.camera_distance(t) for t in times])
    hits = np.flatnonzero(side[:-1] * side[1:] <= 0)  # NaN compares False: an overflow is caught later
    if hits.size == 0:
        return None
    i = hits[0]
    if side[i] == 0 or side[i + 1] == 0:
        return float(times[i] if side[i] == 0 else times[i + 1])
    return float(brentq(motion.camera_distance, times[i], times[i + 1], xtol=np.finfo(float).tiny))


def _affine_culprit(motion: mo.AffineMotion, keys: dict, t: float, points: np.ndarray,
                    overflow: bool) -> str | None:
    """The key of the trajectory that overflows at ``t``, else (unless ``overflow``: None) of the
    one that moves the image ``points`` (n, 3) fastest; ``keys`` maps each trajectory to its key."""
    trajectories = {"translation": motion.translation, "angle": motion.angle, "log_scale": motion.log_scale}
    values = {name: (traj.value(t), traj.derivative(t)) for name, traj in trajectories.items()}
    for name, (value, rate) in values.items():
        if not (np.all(np.isfinite(value)) and np.all(np.isfinite(rate))
                and (name != "log_scale" or np.isfinite(np.exp(value[0])))):
            return keys[name]
    if overflow:  # finite trajectories, but not their product with texture_scale or origin
        return None
    reach = np.max(np.hypot(*(points[:, :2] - np.asarray(motion.center) - values["translation"][0]).T))
    speeds = {"translation": np.hypot(*values["translation"][1]), "angle": abs(values["angle"][1][0]) * reach,
              "log_scale": abs(values["log_scale"][1][0]) * reach}
    return keys[max(speeds, key=lambda name: np.nan_to_num(speeds[name], nan=np.inf))]


def _check_motion(source: str, layer_key: str, label: str, layer: Layer, keys: dict,
                  duration: float, shape: tuple[int, int]) -> None:
    """Refuse a layer whose motion overflows, turns singular or is too fast over ``[0, duration]``.

    ``keys`` maps the trajectories of an affine motion to the keys that set
    them (see :func:`_affine`), for naming the culprit; empty for others.
    """
    motion = layer.motion
    plane = isinstance(motion, mo.PlaneMotion)
    times = np.linspace(0.0, duration, MOTION_CHECK_TIMES)
    over = f"over the scene's duration (0 .. {duration:g} s)"
    points = _frame_points(shape)

    def culprit(t: float, overflow: bool) -> str:
        if plane:
            return f"{layer_key}.motion.camera"
        key = _affine_culprit(motion, keys, t, points, overflow) if keys else None
        return f"{layer_key}.motion.{key}" if key else layer_key

    with np.errstate(all="ignore"):
        if plane and (crossing := _plane_crossing(motion, times)) is not None:
            raise SceneError(
                f"{source}: {layer_key}.motion.camera: the camera meets the plane of layer {label} at "
                f"t = {crossing:.6g} s (it passes through the plane, where the view of it is singular); "
                f"expected the camera to stay on one side of the plane {over}")
        for t in times:
            h, dh = motion.homography(t), motion.homography_derivative(t)
            if not (np.all(np.isfinite(h)) and np.all(np.isfinite(dh))):
                raise SceneError(
                    f"{source}: {culprit(t, True)}: the layer's motion overflows at t = {t:.6g} s (its homography "
                    f"is not finite; texture_scale = {motion.texture_scale:g}); expected finite motion {over}")
            try:
                hinv = motion.inverse_homography(t)
            except ValueError:
                scale = (f"depth = {motion.depth:g} m" if plane
                         else f"motion scale factor = {np.exp(motion.log_scale.value(t)[0]):.6g}")
                raise SceneError(
                    f"{source}: {layer_key}: the layer's mapping from texture to image is singular at "
                    f"t = {t:.6g} s (texture_scale = {motion.texture_scale:g}, {scale}); expected an "
                    f"invertible mapping {over}") from None
            q = points @ (dh @ hinv).T  # d/dt of the image point, at scale 1
            velocity = q[:, :2] - points[:, :2] * q[:, 2:3]
            front = points @ hinv[2] > 0
            speed = float(np.max(np.hypot(velocity[front, 0], velocity[front, 1]), initial=0.0))
            if not speed <= MAX_IMAGE_SPEED:  # NaN too
                raise SceneError(
                    f"{source}: {culprit(t, False)}: the image speed reaches {speed:.6g} px/s at t = {t:.6g} s; "
                    f"expected at most {MAX_IMAGE_SPEED:g} px/s {over} (MAX_IMAGE_SPEED: the default "
                    f"render-rate cap {_DEFAULT_SAMPLING.max_rate:g} Hz times {DEFAULT_MAX_DISPLACEMENT} px "
                    f"per render)")


def _layer(t: _Table, camera: Camera, duration: float, find: _Finder, background: bool) -> Layer:
    texture = _texture(t.table("texture"), find)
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
    keys: dict = {}
    if kind == "static":
        mt.finish()
        motion: mo.Motion = mo.AffineMotion(center=tuple(center), origin=tuple(origin), texture_scale=scale)
    elif kind == "affine":
        motion, keys = _affine(mt, center, origin, scale)
    else:
        if t.has("origin"):
            t.fail(t._path("origin"), "no origin for a plane layer (the plane is centred on the optical axis)",
                   t.get("origin"))
        motion = mo.PlaneMotion(
            k, _camera_trajectory(mt.table("camera")), texture.shape,
            depth=mt.number("depth", 1.0, low=0.0, low_open=True),
            plane_rotation=tuple(_rotation_vector(mt, mt._path("plane_rotation"),
                                                  mt.vector("plane_rotation", 3, [0.0, 0.0, 0.0]))),
            texture_scale=scale,
        )
        mt.finish()
    t.finish()
    layer = Layer(texture, motion, border, name)
    label = t.key if name in ("", t.key) else f"{t.key} ({name!r})"
    _check_motion(t.source, t.key, label, layer, keys, duration, camera.shape)
    return layer


def _pose_trajectory(t: _Table) -> mo.CameraTrajectory:
    """A pose over time: ``static`` (position, rotation), ``twist`` or ``keyframes`` (as a plane's camera)."""
    if t.has("kind") and t.data["kind"] == "static":
        t.get("kind")
        traj = mo.ConstantTwist(
            position=tuple(t.vector("position", 3, [0.0, 0.0, 0.0])),
            rotation=tuple(_rotation_vector(t, t._path("rotation"), t.vector("rotation", 3, [0.0, 0.0, 0.0]))))
        t.finish()
        return traj
    if t.has("kind") and t.data["kind"] not in ("twist", "keyframes"):
        t.fail(t._path("kind"), "one of static, twist, keyframes", t.data["kind"])
    return _camera_trajectory(t)


def _mesh_file(t: _Table, find: _Finder) -> msh.MeshFile:
    """A mesh file's path, found (relative to the scene file) and hashed; read by trimesh only to render."""
    written = t.string("path")
    candidates, sha256 = find(t.key, written)
    tried = []
    for candidate in dict.fromkeys(candidates):
        try:
            raw = Path(candidate).read_bytes()
        except (OSError, ValueError) as err:
            tried.append(f"{candidate}: {getattr(err, 'strerror', None) or err}")
            continue
        digest = hashlib.sha256(raw).hexdigest()
        if sha256 is not None and digest != sha256:
            tried.append(f"{candidate}: another content (sha256 {digest})")
            continue
        return msh.MeshFile(written, Path(candidate).resolve(), digest)
    wanted = f" with sha256 {sha256}" if sha256 is not None else ""
    raise SceneError(f"{t.source}: {t._path('path')}: mesh file {written!r}{wanted} not found; tried: "
                     f"{'; '.join(tried)}")


def _mesh_shape(t: _Table, find: _Finder) -> msh.MeshShape:
    kind = t.string("kind", choices=msh.SHAPE_KINDS)
    positive = {"low": 0.0, "low_open": True}
    if kind in ("box", "plane"):
        size = t.vector("size", 3 if kind == "box" else 2)
        for i, v in enumerate(size):
            if not v > 0:
                t.fail(f"{t._path('size')}[{i}]", "a side length > 0 m", v)
        shape = msh.MeshShape(kind, tuple(size))
    elif kind == "sphere":
        shape = msh.MeshShape("sphere", radius=float(t.number("radius", **positive)),
                              subdivisions=t.number("subdivisions", 3, integer=True, low=0, high=6))
    else:
        scale = float(t.number("scale", 1.0, **positive))
        shape = msh.MeshShape("file", file=_mesh_file(t, find), scale=scale)
    t.finish()
    return shape


def _mesh_object(t: _Table, find: _Finder) -> msh.MeshObject:
    shape = _mesh_shape(t.table("shape"), find)
    texture = _texture(t.table("texture"), find)
    texel = t.number("texel_size", None, low=0.0, low_open=True)
    border = t.string("border", "repeat", choices=msh.MESH_BORDERS)
    trajectory = _pose_trajectory(t.table("pose", {"kind": "static"}))
    name = t.string("name", "")
    t.finish()
    return msh.MeshObject(shape, texture, trajectory, None if texel is None else float(texel), border, name)


def _check_mesh_motion(scene: msh.MeshScene) -> None:
    """Refuse poses that overflow, a camera inside a solid object, or corners moving too fast (see module doc)."""
    src = scene.name
    times = np.linspace(0.0, scene.duration, MOTION_CHECK_TIMES)
    over = f"over the scene's duration (0 .. {scene.duration:g} s)"
    k = scene.camera.intrinsics
    h, w = scene.shape
    keys = ["camera.trajectory", *(f"objects[{i}].pose" for i in range(len(scene.objects)))]
    with np.errstate(all="ignore"):
        for t in times:
            cam, dcam = msh.pose_matrix(scene.trajectory, t), msh.pose_rate(scene.trajectory, t)
            if not (np.all(np.isfinite(cam)) and np.all(np.isfinite(dcam))):
                raise SceneError(f"{src}: {keys[0]}: the pose is not finite at t = {t:.6g} s; expected finite "
                                 f"motion {over}")
            cinv = np.linalg.inv(cam)
            for key, obj in zip(keys[1:], scene.objects):
                pose, rate = msh.pose_matrix(obj.trajectory, t), msh.pose_rate(obj.trajectory, t)
                if not (np.all(np.isfinite(pose)) and np.all(np.isfinite(rate))):
                    raise SceneError(f"{src}: {key}: the pose is not finite at t = {t:.6g} s; expected finite "
                                     f"motion {over}")
                local = np.linalg.solve(pose, cam[:, 3])[:3]  # the camera centre in the object's frame
                shape = obj.shape
                inside = ((shape.kind == "box" and np.all(np.abs(local) < 0.5 * np.asarray(shape.size)))
                          or (shape.kind == "sphere" and np.linalg.norm(local) < shape.radius))
                if inside:
                    raise SceneError(f"{src}: {key}: the camera is inside the {shape.kind} {obj.name!r} at "
                                     f"t = {t:.6g} s; expected it outside every solid object {over}")
                if shape.kind in ("box", "plane"):
                    half = 0.5 * np.array([*shape.size, 0.0][:3])
                    corners = np.array([[sx, sy, sz, 1.0] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
                    corners[:, :3] *= half
                    x = corners @ (cinv @ pose).T
                    dx = corners @ (-cinv @ dcam @ cinv @ pose + cinv @ rate).T
                    z = x[:, 2]
                    u, v = k.fx * x[:, 0] / z + k.cx, k.fy * x[:, 1] / z + k.cy
                    seen = (z > scene.near) & (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)
                    speed = np.hypot(k.fx * (dx[:, 0] - x[:, 0] / z * dx[:, 2]) / z,
                                     k.fy * (dx[:, 1] - x[:, 1] / z * dx[:, 2]) / z)[seen]
                    fastest = float(speed.max(initial=0.0))
                    if not fastest <= MAX_IMAGE_SPEED:
                        raise SceneError(
                            f"{src}: {key}: a corner of {obj.name or shape.kind!r} moves at {fastest:.6g} px/s in "
                            f"the image at t = {t:.6g} s; expected at most {MAX_IMAGE_SPEED:g} px/s {over} "
                            f"(MAX_IMAGE_SPEED)")


def _build_mesh(top: _Table, source: str, find: _Finder, text: str | None, data: Any) -> msh.MeshScene:
    """A :class:`~tsmsim.scene.mesh.MeshScene` from a table with ``[[objects]]`` (see docs/meshes.md)."""
    for key in ("background", "foreground"):
        if top.has(key):
            top.fail(key, "no layers in a mesh scene (it has [[objects]])", top.get(key))
    ct = top.table("camera")
    size = {"integer": True, "low": 1, "high": MAX_CAMERA_SIDE, "high_name": "MAX_CAMERA_SIDE"}
    camera = Camera(
        ct.number("width", **size), ct.number("height", **size),
        ct.number("focal", None, low=0.0, low_open=True), ct.number("cx", None), ct.number("cy", None),
    )
    trajectory = _pose_trajectory(ct.table("trajectory", {"kind": "static"}))
    ct.finish()
    duration = float(top.number("duration", low=0.0, low_open=True))
    items = top.get("objects")
    if not isinstance(items, list) or not items:
        top.fail("objects", "a non-empty array of tables ([[objects]])", items)
    objects = tuple(_mesh_object(_Table(item, f"objects[{i}]", source), find) for i, item in enumerate(items))
    backdrop = float(top.number("backdrop", 0.1, low=0.0, high=tx.MAX_INTENSITY, high_name="MAX_INTENSITY"))
    near = float(top.number("near", 0.05, low=0.0, low_open=True))
    far = float(top.number("far", 100.0, low=near, low_open=True))
    scene = msh.MeshScene(
        camera, duration, objects=objects, trajectory=trajectory, backdrop=backdrop, near=near, far=far,
        name=top.string("name", Path(source).stem), description=top.string("description", ""),
        source=text if text is not None else json.dumps(data, sort_keys=True),
    )
    top.finish()
    _check_mesh_motion(replace(scene, name=source))
    return scene


def _build(data: Any, source: str, find: _Finder, text: str | None) -> Scene:
    top = _Table(data, "", source)
    if top.has("objects"):
        return _build_mesh(top, source, find, text, data)
    ct = top.table("camera")
    size = {"integer": True, "low": 1, "high": MAX_CAMERA_SIDE, "high_name": "MAX_CAMERA_SIDE"}
    camera = Camera(
        ct.number("width", **size), ct.number("height", **size),
        ct.number("focal", None, low=0.0, low_open=True), ct.number("cx", None), ct.number("cy", None),
    )
    ct.finish()
    duration = float(top.number("duration", low=0.0, low_open=True))
    background = _layer(top.table("background"), camera, duration, find, background=True)
    items = top.get("foreground", [])
    if not isinstance(items, list):
        top.fail("foreground", "an array of tables ([[foreground]])", items)
    foreground = tuple(
        _layer(_Table(item, f"foreground[{i}]", source), camera, duration, find, background=False)
        for i, item in enumerate(items)
    )
    scene = Scene(
        camera, duration, background, foreground,
        name=top.string("name", Path(source).stem), description=top.string("description", ""),
        source=text if text is not None else json.dumps(data, sort_keys=True),
    )
    top.finish()
    return scene


def scene_from_dict(data: dict, source: str = "<dict>", base_dir: Path | None = None,
                    text: str | None = None) -> Scene:
    """Build a :class:`Scene` from a dict with the TOML layout (see module doc).

    Parameters
    ----------
    data : dict
        The scene, as :func:`tomllib.loads` gives it.
    source : str
        What the scene came from, for messages (a file name).
    base_dir : pathlib.Path, optional
        Folder that relative ``file`` texture paths are relative to (default:
        the current folder).
    text : str, optional
        The scene's text, kept as :attr:`Scene.source` (default: ``data`` as JSON).

    Raises
    ------
    SceneError
        Any invalid key or value, or a motion the limits refuse (see module doc).
    """
    return _build(data, source, _beside(base_dir), text)


def _parse(raw: bytes, source: str) -> tuple[dict, str]:
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise SceneError(f"{source}: not UTF-8 text (TOML files are UTF-8): byte {raw[err.start]:#04x} "
                         f"at offset {err.start}") from None
    try:
        return tomllib.loads(text), text
    except tomllib.TOMLDecodeError as err:
        raise SceneError(f"{source}: not valid TOML: {err}") from None


def _catalogue() -> Any:
    return resources.files(CATALOGUE_PACKAGE)


def available_scenes() -> list[str]:
    """Names of the catalogue's scenes (the ``*.toml`` files of :data:`CATALOGUE_PACKAGE`), sorted."""
    return sorted(entry.name[:-5] for entry in _catalogue().iterdir() if entry.name.endswith(".toml"))


def _catalogue_entry(name: str) -> Any:
    if name not in available_scenes():
        raise SceneError(
            f"{name!r}: no catalogue scene of that name (catalogue: {', '.join(available_scenes())}); "
            f"give a file as a path, e.g. './{name}' or '{name}.toml'")
    return _catalogue() / f"{name}.toml"


def catalogue_toml(name: str) -> str:
    """The TOML text of the catalogue scene ``name`` (one of :func:`available_scenes`).

    Raises
    ------
    SceneError
        No catalogue scene has that name.
    """
    return _catalogue_entry(name).read_text(encoding="utf-8")


def _is_catalogue_name(name: str) -> bool:
    separators = {"/", os.sep} | ({os.altsep} if os.altsep else set())
    return not any(s in name for s in separators) and not name.lower().endswith(".toml")


def load_scene(name_or_path: str | os.PathLike) -> Scene:
    """Load a scene from a TOML file, or a catalogue scene by name.

    A ``str`` with no path separator and no ``.toml`` suffix (``"brick"``)
    is a catalogue name (see :func:`available_scenes`), even if the current
    folder holds a file of that name. Anything else is a file: a ``str`` with
    a separator or the ``.toml`` suffix (``"./brick"``, ``"mine.toml"``), or
    a path-like object (``Path("brick")``). Relative ``file`` texture paths
    are relative to the scene file's folder.

    Raises
    ------
    SceneError
        Unknown catalogue name, missing or unreadable file, text that is not
        UTF-8 TOML, or an invalid scene (see :func:`scene_from_dict`).
    """
    if isinstance(name_or_path, str) and _is_catalogue_name(name_or_path):
        entry = _catalogue_entry(name_or_path)
        source, base_dir, read = str(entry), Path(str(entry)).parent, entry.read_bytes
    else:
        path = Path(name_or_path)
        source, base_dir, read = str(path), path.parent, path.read_bytes
    try:
        raw = read()
    except FileNotFoundError:
        raise SceneError(f"{source}: no such scene file (a name without '/' or '.toml' is looked up in the "
                         f"catalogue: {', '.join(available_scenes())})") from None
    except (OSError, ValueError) as err:  # ValueError: a NUL character in the path
        raise SceneError(f"{source}: cannot read the scene file: {getattr(err, 'strerror', None) or err}") from None
    data, text = _parse(raw, source)
    return _build(data, source, _beside(base_dir), text)


_MANIFEST_KEYS = ("key", "path", "absolute", "sha256")


def texture_manifest(scene: Scene) -> list[dict]:
    """Where each ``file`` texture of ``scene`` came from, to store beside the scene's text.

    Parameters
    ----------
    scene : Scene
        A scene whose file textures were read by the loader or by
        :func:`tsmsim.scene.texture.from_file`.

    Returns
    -------
    list of dict
        One JSON-serialisable dict per file texture, in layer order:
        ``"key"``, the texture's dotted key (``"background.texture"``,
        ``"foreground[0].texture"``); ``"path"``, its path as written in the
        scene; ``"absolute"``, the absolute path that was read; ``"sha256"``,
        the hex digest of its bytes. Give it to :func:`scene_from_stored`.
    """
    if isinstance(scene, msh.MeshScene):
        entries = []
        for i, obj in enumerate(scene.objects):
            if (src := obj.shape.file) is not None:
                entries.append({"key": f"objects[{i}].shape", "path": src.path, "absolute": str(src.absolute),
                                "sha256": src.sha256})
            if (src := obj.texture.source) is not None:
                entries.append({"key": f"objects[{i}].texture", "path": src.path, "absolute": str(src.absolute),
                                "sha256": src.sha256})
        return entries
    keys = ["background", *(f"foreground[{i}]" for i in range(len(scene.foreground)))]
    return [{"key": f"{key}.texture", "path": src.path, "absolute": str(src.absolute), "sha256": src.sha256}
            for key, layer in zip(keys, scene.layers) if (src := layer.texture.source) is not None]


def _stored_finder(textures: list[dict] | None, near: Path | None, source: str) -> _Finder:
    """Candidates for a stored scene's file textures: see :func:`scene_from_stored`."""
    here = Path.cwd()
    if textures is None:
        def find_unchecked(key: str, written: str) -> tuple[list[Path], None]:
            return [here / written] + ([near / written] if near is not None else []), None
        return find_unchecked
    if not isinstance(textures, list):
        raise SceneError(f"{source}: texture manifest: expected a list of tables, got {_show(textures)}")
    entries = {}
    for i, entry in enumerate(textures):
        if (not isinstance(entry, dict) or set(entry) != set(_MANIFEST_KEYS)
                or not all(isinstance(entry[k], str) for k in _MANIFEST_KEYS)):
            raise SceneError(f"{source}: texture manifest[{i}]: expected a table of strings "
                             f"{', '.join(_MANIFEST_KEYS)}, got {_show(entry)}")
        entries[entry["key"]] = entry

    def find(key: str, written: str) -> tuple[list[Path], str]:
        entry = entries.get(key)
        if entry is None:
            raise SceneError(f"{source}: {key}: the texture manifest has no entry for this file texture "
                             f"(it has {', '.join(entries) or 'none'})")
        if entry["path"] != written:
            raise SceneError(f"{source}: {key}.path: the texture manifest records path {entry['path']!r}, "
                             f"the scene says {written!r}")
        nearby = [near / written] if near is not None else []
        return [Path(entry["absolute"]), *nearby, here / written], entry["sha256"]
    return find


def scene_from_stored(text: str, *, source: str, textures: list[dict] | None = None,
                      near: Path | None = None) -> Scene:
    """Rebuild a scene stored in an output file, finding its ``file`` textures again.

    Parameters
    ----------
    text : str
        The stored scene: TOML, or JSON (what :func:`scene_from_dict` keeps
        for a scene given as a dict).
    source : str
        What the text came from, for messages (e.g. ``"run.h5:scene"``).
    textures : list of dict, optional
        The scene's :func:`texture_manifest` as stored. Each file texture is
        looked for at its recorded absolute path, then at its path relative to
        ``near``, then relative to the current folder, and a file is accepted
        only if its SHA-256 is the recorded one. Without a manifest (files
        from older versions) the first readable image of: relative to the
        current folder, relative to ``near``, is used.
    near : pathlib.Path, optional
        The folder of the file the scene was stored in.

    Raises
    ------
    SceneError
        Text that is neither TOML nor JSON, a malformed manifest, a texture
        found nowhere (the message names the texture, every path tried and
        the expected hash), or an invalid scene.
    """
    if not isinstance(text, str):
        raise SceneError(f"{source}: expected the scene's text as a str, got {type(text).__name__}")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as toml_err:
        try:
            data = json.loads(text)
        except ValueError as json_err:
            raise SceneError(f"{source}: neither valid TOML ({toml_err}) nor JSON ({json_err})") from None
    return _build(data, source, _stored_finder(textures, near, source), text)
