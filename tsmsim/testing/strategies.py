"""Hypothesis strategies for event-based optical flow: scenes, sensors, windows and events.

In the spirit of :mod:`hypothesis.extra.numpy`: each function returns a
strategy, takes its bounds as keyword arguments (validated up front), and
builds its draws from hypothesis' own strategies, so that a failing case
shrinks to a small, readable one (a step edge moving along x, no noise, few
events). Scenes are plain dicts in the layout of the scene files
(:func:`tsmsim.scene.scene_from_dict`, ``docs/scenes.md``), so a failing
scene prints as something that can be pasted into a TOML file.

Units: positions and sizes in px, times in seconds, scene velocities in
px/s; every speed *bound* is in px per ``dt`` of the window the strategy is
given (``v`` px per dt is ``v / dt`` px/s), the flow unit of the estimator.

Example::

    from hypothesis import given
    from tsmsim.testing import strategies as tst

    @given(tst.simulated_windows())
    def test_my_estimator_is_close(case):
        flow = my_estimator(case.events, case.window)
        assert abs(flow - case.flow)[case.mask].mean() < 0.5
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from hypothesis import strategies as st
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

from estimator import Window, event_mask
from estimator.defaults import DEFAULT_DT, DEFAULT_TAU
from tsmsim.events import Events
from tsmsim.scene import Scene, scene_from_dict
from tsmsim.scene.texture import BUNDLED_IMAGES
from tsmsim.sensor import MINIMUM_THRESHOLD, SensorConfig

__all__ = [
    "DEFAULT_MAX_SPEED",
    "DEFAULT_SHAPE",
    "DEFAULT_WINDOW",
    "MOTION_KINDS",
    "SIMULATION_LEAD",
    "TEXTURE_KINDS",
    "SimulatedWindow",
    "default_scene",
    "events",
    "motions",
    "scene_duration",
    "scenes",
    "sensor_configs",
    "simulate_window",
    "simulated_windows",
    "textures",
    "window_edge_times",
    "windows",
]

DEFAULT_SHAPE = (48, 64)
"""``(H, W)`` px of the drawn scenes: small, so that a simulated window costs a fraction of a second."""

SIMULATION_LEAD = 0.01
"""Seconds simulated before a window's start: each pixel's threshold levels are set there, so the first
events of the window are crossings of those levels, not of the first frame's."""

DEFAULT_WINDOW = Window(0.06, DEFAULT_TAU, DEFAULT_DT)
"""The paper's window (tau 50 ms, dt 5 ms) at the earliest ``t0`` that leaves :data:`SIMULATION_LEAD`
before its start: ``t0`` = 60 ms, so a simulation covers 0 to 65 ms."""

DEFAULT_MAX_SPEED = 2.0
"""Largest image speed of a drawn motion, px per dt (400 px/s for the paper's dt of 5 ms)."""

TEXTURE_KINDS = ("step_edge", "checkerboard", "bars", "ramp_edge", "grating", "line_segments", "dots", "noise",
                 "photo")
"""What :func:`textures` draws, simplest first (the order a failing case shrinks towards)."""

MOTION_KINDS = ("translation", "rotation", "zoom", "speed_change", "homography")
"""What :func:`motions` draws, simplest first."""

_GROUND, _BRIGHT = 0.15, 0.85
"""Linear intensities of the uniform ground and of the sprites (dots, line segments) on it."""
_DURATION_MARGIN = 1e-3
"""Seconds a scene lasts past the end of its window."""
_HOMOGRAPHY_MARGIN = 0.8
"""Fraction of the speed bound a plane motion's closed-form speed estimate may reach (see :func:`motions`)."""
_HOMOGRAPHY_TRAVEL = 0.05
"""Fraction of the nearest depth a plane motion's camera may travel over the scene (the depths it
sees, and so its speeds, change by little more)."""
_SPEED_CHANGE_SAMPLES = 2001
"""Times at which a keyframed translation's speed is evaluated to scale it within its bound."""
_SPEED_CHANGE_SAFETY = 0.999
"""Fraction of the bound a keyframed translation's sampled speed may reach (the samples miss the
peak by far less)."""


def _check_shape(shape: tuple[int, int]) -> tuple[int, int]:
    if (len(shape) != 2 or not all(isinstance(n, (int, np.integer)) and not isinstance(n, bool) for n in shape)
            or min(shape) < 2):
        raise ValueError(f"shape must be (H, W), integers >= 2 px, got {shape!r}")
    return int(shape[0]), int(shape[1])


def _check_range(name: str, low: float, high: float, floor: float = 0.0) -> None:
    if not (math.isfinite(low) and math.isfinite(high) and floor <= low <= high):
        raise ValueError(f"{name} needs {floor} <= low <= high, finite; got ({low!r}, {high!r})")


# -- textures --------------------------------------------------------------------------------------------------------


def _texture_side(shape: tuple[int, int]) -> int:
    """Side (px) of a procedural background texture: twice the frame's larger side."""
    return 2 * max(shape)


def _plane(texture: dict) -> dict:
    return {"background": {"texture": texture}, "foreground": []}


def _edge(side: int, angle: float, offset: float, blur: float) -> dict:
    """A ``bars`` texture with one edge: normal at ``angle`` in [0, pi/2] rad, ``offset`` px from the centre."""
    reach = (side - 1) * (math.cos(angle) + math.sin(angle))  # largest u cos(a) + v sin(a) over the texture
    period = 3.0 * side  # longer than reach: one edge, where the phase reaches the duty
    return {"kind": "bars", "width": side, "height": side, "period": period, "duty": (reach / 2 + offset) / period,
            "angle": angle, "blur": blur}


def _sprite(side: tuple[float, float], centre: tuple[float, float], angle: float) -> dict:
    """A uniform bright ``side`` (w, h) px sprite centred at ``centre`` (x, y) px, turned by ``angle`` rad."""
    w, h = side
    return {"origin": [centre[0] - (w - 1) / 2, centre[1] - (h - 1) / 2],
            "texture": {"kind": "uniform", "width": int(w), "height": int(h), "value": _BRIGHT},
            "motion": {"kind": "affine", "center": list(centre),
                       "angle": {"times": [0.0, 1.0], "values": [angle, angle]}}}


def _sprites(layers: list[dict], shape: tuple[int, int]) -> dict:
    ground = {"kind": "uniform", "width": _texture_side(shape), "height": _texture_side(shape), "value": _GROUND}
    return {"background": {"texture": ground}, "foreground": layers}


def _centres(shape: tuple[int, int]) -> st.SearchStrategy:
    h, w = shape
    return st.tuples(st.floats(0.0, w - 1.0), st.floats(0.0, h - 1.0))


def _blur(low: float, high: float) -> st.SearchStrategy:
    return st.one_of(st.just(0.0), st.floats(low, high))


def _texture_kind(kind: str, shape: tuple[int, int]) -> st.SearchStrategy:
    side = _texture_side(shape)
    angles = st.floats(0.0, math.pi)
    offsets = st.floats(-min(shape) / 4, min(shape) / 4)
    if kind in ("step_edge", "ramp_edge"):
        blur = st.just(0.0) if kind == "step_edge" else st.floats(1.0, 4.0)
        return st.builds(_edge, st.just(side), st.floats(0.0, math.pi / 2), offsets, blur).map(_plane)
    if kind == "checkerboard":
        return st.fixed_dictionaries({"kind": st.just(kind), "width": st.just(side), "height": st.just(side),
                                      "square": st.integers(4, 16), "blur": _blur(0.5, 2.0)}).map(_plane)
    if kind == "bars":
        return st.fixed_dictionaries({"kind": st.just(kind), "width": st.just(side), "height": st.just(side),
                                      "period": st.floats(4.0, 32.0), "duty": st.floats(0.2, 0.8), "angle": angles,
                                      "blur": _blur(0.5, 2.0)}).map(_plane)
    if kind == "grating":
        return st.fixed_dictionaries({"kind": st.just(kind), "width": st.just(side), "height": st.just(side),
                                      "period": st.floats(6.0, 48.0), "angle": angles}).map(_plane)
    if kind == "noise":
        return st.fixed_dictionaries({"kind": st.just(kind), "width": st.just(side), "height": st.just(side),
                                      "scale": st.floats(1.0, 6.0), "seed": st.integers(0, 2**16)}).map(_plane)
    if kind == "photo":
        return st.fixed_dictionaries({"kind": st.just(kind), "name": st.sampled_from(BUNDLED_IMAGES),
                                      "blur": _blur(0.5, 2.0)}).map(_plane)
    if kind == "dots":
        dot = st.integers(2, 4).flatmap(
            lambda n: st.builds(_sprite, st.just((n, n)), _centres(shape), st.just(0.0)))
        return st.lists(dot, min_size=1, max_size=6).map(lambda layers: _sprites(layers, shape))
    segment = st.builds(_sprite, st.tuples(st.integers(8, 32), st.integers(1, 3)), _centres(shape), angles)
    return st.lists(segment, min_size=1, max_size=3).map(lambda layers: _sprites(layers, shape))


def textures(kinds: tuple[str, ...] = TEXTURE_KINDS, shape: tuple[int, int] = DEFAULT_SHAPE) -> st.SearchStrategy:
    """Scene fragments of textured layers, without motion: ``{"background": {...}, "foreground": [...]}``.

    Parameters
    ----------
    kinds : tuple of str
        Any of :data:`TEXTURE_KINDS`:

        - ``"step_edge"``: one sharp straight edge (a ``bars`` texture of one bar), normal at 0 to
          pi/2 rad, within ``min(H, W) / 4`` px of the frame centre; ``"ramp_edge"``: the same
          blurred by a Gaussian of 1 to 4 px;
        - ``"checkerboard"``: squares of 4 to 16 px, blur 0 or 0.5 to 2 px;
        - ``"bars"``: period 4 to 32 px, duty 0.2 to 0.8, any angle, blur 0 or 0.5 to 2 px;
        - ``"grating"``: a sinusoid of period 6 to 48 px, any angle;
        - ``"line_segments"``: 1 to 3 bright segments, 8 to 32 px long and 1 to 3 px thick, any
          angle, centred in the frame, over a uniform dark ground;
        - ``"dots"``: 1 to 6 bright squares of 2 to 4 px over a uniform dark ground;
        - ``"noise"``: smooth noise of scale 1 to 6 px (its seed is one drawn field);
        - ``"photo"``: one of the bundled photographs (:data:`tsmsim.scene.texture.BUNDLED_IMAGES`),
          blur 0 or 0.5 to 2 px.

        Procedural backgrounds are ``2 * max(H, W)`` px square, centred on the frame.
    shape : (int, int)
        ``(H, W)`` px of the frame the fragment is for.

    Returns
    -------
    SearchStrategy of dict
        Sprites (dots, segments) are foreground layers with a static ``affine`` motion (their
        angle and centre); :func:`scenes` gives every layer the drawn motion.
    """
    shape = _check_shape(shape)
    unknown = [k for k in kinds if k not in TEXTURE_KINDS]
    if unknown or not kinds:
        raise ValueError(f"texture kinds must be some of {', '.join(TEXTURE_KINDS)}, got {kinds!r}")
    return st.sampled_from(tuple(kinds)).flatmap(lambda kind: _texture_kind(kind, shape))


# -- motions ---------------------------------------------------------------------------------------------------------


def _frame_reach(shape: tuple[int, int], centre: tuple[float, float]) -> float:
    """Largest distance (px) from ``centre`` to a corner of the frame (at least 1)."""
    h, w = shape
    return max(1.0, max(math.hypot(x - centre[0], y - centre[1]) for x in (0, w - 1) for y in (0, h - 1)))


def _vectors(min_speed: float, max_speed: float) -> st.SearchStrategy:
    """``(u, v)`` with ``min_speed <= |(u, v)| <= max_speed`` (any unit), components shrinking to 0."""
    def vector(u: float) -> st.SearchStrategy:
        room = math.sqrt(max(max_speed**2 - u**2, 0.0))
        return st.tuples(st.just(u), st.floats(-room, room))
    return (st.floats(-max_speed, max_speed).flatmap(vector)
            .filter(lambda uv: min_speed <= math.hypot(*uv) <= max_speed))


def _translation(window: Window, min_speed: float, max_speed: float) -> st.SearchStrategy:
    return _vectors(min_speed, max_speed).map(
        lambda uv: {"kind": "affine", "velocity": [uv[0] / window.dt, uv[1] / window.dt]})


def _about_centre(key: str, shape, window: Window, min_speed: float, max_speed: float) -> st.SearchStrategy:
    """Rotation (``angular_velocity``, rad/s) or zoom (``scale_rate``, 1/s) about a point of the frame."""
    def motion(centre):
        reach = _frame_reach(shape, centre)
        fastest = max_speed / window.dt / reach
        rates = st.floats(-fastest, fastest).filter(lambda r: abs(r) * reach * window.dt >= min_speed)
        return rates.map(lambda r: {"kind": "affine", key: r, "center": list(centre)})
    return _centres(shape).flatmap(motion)


def _fastest(times: list[float], values: list[list[float]]) -> float:
    """Largest speed (px/s) of the translation through ``values`` (px) at three ``times`` (s).

    The loader's spline through three keyframes (natural ends), sampled finely; it can overshoot
    the speeds its keyframes were drawn from.
    """
    slope = CubicSpline(times, values, axis=0, bc_type="natural").derivative()
    return float(np.max(np.hypot(*slope(np.linspace(times[0], times[-1], _SPEED_CHANGE_SAMPLES)).T)))


def _speed_change(window: Window, duration: float, min_speed: float, max_speed: float) -> st.SearchStrategy:
    """Velocity ``u0`` px per dt until a time inside the window, then ``u1``, through a C2 spline,
    scaled down where the spline would overshoot ``max_speed``."""
    def motion(change: float, before, after) -> tuple[dict, float]:
        v0, v1 = np.asarray(before) / window.dt, np.asarray(after) / window.dt
        at_change = v0 * change
        times = [0.0, change, duration]
        values = [[0.0, 0.0], at_change.tolist(), (at_change + v1 * (duration - change)).tolist()]
        fastest = _fastest(times, values)
        scale = min(1.0, _SPEED_CHANGE_SAFETY * max_speed / window.dt / fastest) if fastest > 0 else 1.0
        table = {"times": times, "values": [[scale * x, scale * y] for x, y in values]}
        return {"kind": "affine", "translation": table}, scale * fastest * window.dt
    changes = st.floats(window.start + window.dt, window.end - window.dt / 2)
    return (st.builds(motion, changes, _vectors(min_speed, max_speed), _vectors(min_speed, max_speed))
            .filter(lambda drawn: drawn[1] >= min_speed).map(lambda drawn: drawn[0]))


def _homography(shape, window: Window, duration: float, min_speed: float, max_speed: float) -> st.SearchStrategy:
    """A tilted plane at 1 m seen by a camera translating at a constant velocity (a ``plane`` motion).

    With focal length ``f`` = W px (the loader's default), a point at depth ``Z`` and normalised
    offset ``r`` from the principal point moves at most ``f (|v_xy| + r |v_z|) / Z`` px/s; the
    draw keeps that below :data:`_HOMOGRAPHY_MARGIN` of the bound at the nearest point of the plane,
    and the camera within :data:`_HOMOGRAPHY_TRAVEL` of that depth of where it started.
    """
    h, w = shape
    focal = float(w)
    corners = [((x - (w - 1) / 2) / focal, (y - (h - 1) / 2) / focal) for x in (0, w - 1) for y in (0, h - 1)]
    radius = max(math.hypot(*c) for c in corners)

    def motion(tilt, direction, forward_share, fraction) -> dict:
        normal = Rotation.from_rotvec([tilt[0], tilt[1], 0.0]).as_matrix()[:, 2]
        nearest = min(normal[2] / (normal[0] * x + normal[1] * y + normal[2]) for x, y in corners)  # m
        budget = fraction * _HOMOGRAPHY_MARGIN * max_speed / window.dt * nearest / focal  # |v_xy| + r |v_z|, m/s
        linear = budget * np.array([(1 - abs(forward_share)) * math.cos(direction),
                                    (1 - abs(forward_share)) * math.sin(direction), forward_share / radius])
        linear *= min(1.0, _HOMOGRAPHY_TRAVEL * nearest / duration / max(float(np.linalg.norm(linear)), 1e-300))
        return {"kind": "plane", "depth": 1.0, "plane_rotation": [tilt[0], tilt[1], 0.0],
                "camera": {"kind": "twist", "linear": linear.tolist()}}
    tilts = st.tuples(st.floats(-0.4, 0.4), st.floats(-0.4, 0.4))
    fractions = st.floats(min(1.0, min_speed / max_speed) if max_speed > 0 else 0.0, 1.0)
    return st.builds(motion, tilts, st.floats(0.0, 2 * math.pi), st.floats(-0.5, 0.5), fractions)


def motions(kinds: tuple[str, ...] = MOTION_KINDS, *, window: Window = DEFAULT_WINDOW,
            shape: tuple[int, int] = DEFAULT_SHAPE, min_speed: float = 0.0,
            max_speed: float = DEFAULT_MAX_SPEED) -> st.SearchStrategy:
    """Layer motions (the ``motion`` table of a layer) whose image speed stays within bounds.

    Parameters
    ----------
    kinds : tuple of str
        Any of :data:`MOTION_KINDS`:

        - ``"translation"``: a constant ``velocity``;
        - ``"rotation"``: a constant ``angular_velocity`` (rad/s) about a point of the frame;
        - ``"zoom"``: a constant ``scale_rate`` (1/s) about a point of the frame;
        - ``"speed_change"``: ``translation`` keyframes at 0 s, at a time inside the window and at
          the scene's end, through a C2 spline: the velocity changes within the window;
        - ``"homography"``: a ``plane`` tilted by up to 0.4 rad about x and y at 1 m, seen by a
          camera translating at a constant velocity (perspective flow; not for sprites).
    window : estimator.Window
        The estimation window: its ``dt`` is the unit of the speeds, and the scene lasts until
        :func:`scene_duration` of it.
    shape : (int, int)
        ``(H, W)`` px of the frame: rotations and zooms are bounded at its farthest corner.
    min_speed, max_speed : float
        Bounds, px per ``window.dt``, on the largest image speed over the frame and the scene's
        duration (a translation's speed; a rotation's or zoom's at the farthest corner). A
        homography's largest speed is bounded by a closed-form estimate kept within 80 % of
        ``max_speed``, and is at least ``min_speed`` times that estimate's 80 %, not exactly.

    Returns
    -------
    SearchStrategy of dict
        ``{"kind": "affine", ...}`` or ``{"kind": "plane", ...}``, shrinking towards slow
        translations along x.
    """
    shape = _check_shape(shape)
    _check_range("min_speed, max_speed", min_speed, max_speed)
    unknown = [k for k in kinds if k not in MOTION_KINDS]
    if unknown or not kinds:
        raise ValueError(f"motion kinds must be some of {', '.join(MOTION_KINDS)}, got {kinds!r}")
    duration = scene_duration(window)
    if window.start < 0:
        raise ValueError(f"window must start at t >= 0 s (scenes start at 0), got start {window.start!r}")
    options = {
        "translation": lambda: _translation(window, min_speed, max_speed),
        "rotation": lambda: _about_centre("angular_velocity", shape, window, min_speed, max_speed),
        "zoom": lambda: _about_centre("scale_rate", shape, window, min_speed, max_speed),
        "speed_change": lambda: _speed_change(window, duration, min_speed, max_speed),
        "homography": lambda: _homography(shape, window, duration, min_speed, max_speed),
    }
    return st.sampled_from(tuple(kinds)).flatmap(lambda kind: options[kind]())


# -- scenes ----------------------------------------------------------------------------------------------------------


def scene_duration(window: Window) -> float:
    """Seconds a scene for ``window`` lasts: its end plus a millisecond."""
    return window.end + _DURATION_MARGIN


def _turned(point, centre, angle: float) -> list[float]:
    """``point`` (x, y) turned by ``angle`` rad about ``centre``."""
    c, s = math.cos(angle), math.sin(angle)
    dx, dy = point[0] - centre[0], point[1] - centre[1]
    return [centre[0] + c * dx - s * dy, centre[1] + s * dx + c * dy]


def _moved_sprite(layer: dict, motion: dict, centre: list[float], duration: float) -> dict:
    """A sprite of :func:`textures` (at its own centre and angle at t = 0) moved by ``motion`` about ``centre``.

    The sprite is placed so that ``motion``'s rotation and scale about ``centre`` keep its own
    centre and angle at t = 0; its static angle joins the motion's angle (a constant rate becomes
    two keyframes, which the spline keeps linear).
    """
    own = layer["motion"]
    angle = own["angle"]["values"][0]
    size = (layer["texture"]["width"], layer["texture"]["height"])
    placed = _turned(own["center"], centre, -angle)
    moved = {key: value for key, value in motion.items() if key != "angular_velocity"}
    rate = motion.get("angular_velocity", 0.0)
    moved.update(center=list(centre), angle={"times": [0.0, duration], "values": [angle, angle + rate * duration]})
    return {**layer, "origin": [placed[0] - (size[0] - 1) / 2, placed[1] - (size[1] - 1) / 2], "motion": moved}


def _scene(fragment: dict, motion: dict, shape: tuple[int, int], window: Window) -> dict:
    h, w = shape
    duration = scene_duration(window)
    scene = {"name": "drawn", "duration": duration, "camera": {"width": w, "height": h}}
    if fragment["foreground"]:
        centre = motion.get("center", [(w - 1) / 2, (h - 1) / 2])
        scene["background"] = dict(fragment["background"])
        scene["foreground"] = [_moved_sprite(layer, motion, centre, duration) for layer in fragment["foreground"]]
    else:
        scene["background"] = {**fragment["background"], "motion": motion}
    return scene


def _all_textures(shape: tuple[int, int]) -> st.SearchStrategy:
    return textures(shape=shape)


def _all_motions(window: Window, shape: tuple[int, int]) -> st.SearchStrategy:
    return motions(window=window, shape=shape)


def scenes(textures: st.SearchStrategy | None = None, motions: st.SearchStrategy | None = None, *,
           shape: tuple[int, int] = DEFAULT_SHAPE, window: Window = DEFAULT_WINDOW) -> st.SearchStrategy:
    """Whole scenes as dicts for :func:`tsmsim.scene.scene_from_dict`: a texture fragment moved by a motion.

    Parameters
    ----------
    textures : SearchStrategy of dict, optional
        Fragments as :func:`textures` draws them (default: all kinds, for ``shape``).
    motions : SearchStrategy of dict, optional
        Motions as :func:`motions` draws them (default: all kinds, for ``window`` and ``shape``).
        Sprites (dots, segments) all take the drawn motion about one centre, so they move as one
        rigid picture; a ``plane`` motion is never given to sprites (such draws are rejected).
    shape : (int, int)
        ``(H, W)`` px of the camera.
    window : estimator.Window
        The scene lasts :func:`scene_duration` of it.

    Returns
    -------
    SearchStrategy of dict
        ``name``, ``duration``, ``camera``, ``background`` and, for sprites, ``foreground``.
    """
    shape = _check_shape(shape)
    fragments = _all_textures(shape) if textures is None else textures
    moves = _all_motions(window, shape) if motions is None else motions

    @st.composite
    def scene(draw) -> dict:
        fragment = draw(fragments)
        motion = draw(moves.filter(lambda m: m["kind"] != "plane") if fragment["foreground"] else moves)
        return _scene(fragment, motion, shape, window)
    return scene()


def default_scene(shape: tuple[int, int] = DEFAULT_SHAPE, window: Window = DEFAULT_WINDOW) -> dict:
    """A catalogue-like scene: the bundled ``brick`` photograph translating at (1.0, 0.5) px per dt.

    Parameters
    ----------
    shape : (int, int)
        ``(H, W)`` px of the camera.
    window : estimator.Window
        Its ``dt`` is the unit of the speed; the scene lasts :func:`scene_duration` of it.

    Returns
    -------
    dict
        A scene for :func:`tsmsim.scene.scene_from_dict`.
    """
    motion = {"kind": "affine", "velocity": [1.0 / window.dt, 0.5 / window.dt]}
    return _scene(_plane({"kind": "photo", "name": "brick"}), motion, _check_shape(shape), window) | {"name": "brick"}


# -- sensors and windows ---------------------------------------------------------------------------------------------


def sensor_configs(*, thresholds: tuple[float, float] = (0.1, 0.5), max_mismatch: float = 0.05,
                   max_refractory_period: float = 1e-3, max_leak_rate: float = 1.0,
                   max_shot_noise_rate: float = 5.0, presets: bool = True) -> st.SearchStrategy:
    """Pixel models: :class:`tsmsim.sensor.SensorConfig` with drawn thresholds and imperfections.

    Parameters
    ----------
    thresholds : (float, float)
        Range of ``C+`` and ``C-`` (drawn apart), log units, at least
        :data:`~tsmsim.sensor.MINIMUM_THRESHOLD`.
    max_mismatch : float
        Largest per-pixel threshold spread (standard deviation), log units.
    max_refractory_period : float
        Seconds.
    max_leak_rate, max_shot_noise_rate : float
        Hz (shot noise: Hz per pixel).
    presets : bool
        Also draw the noise-free default ``SensorConfig()`` (what a failing case shrinks to) and
        :meth:`SensorConfig.realistic`.

    Returns
    -------
    SearchStrategy of SensorConfig
    """
    _check_range("thresholds", *thresholds, floor=MINIMUM_THRESHOLD)
    for name, value in (("max_mismatch", max_mismatch), ("max_refractory_period", max_refractory_period),
                        ("max_leak_rate", max_leak_rate), ("max_shot_noise_rate", max_shot_noise_rate)):
        _check_range(name, 0.0, value)
    threshold = st.floats(*thresholds)
    drawn = st.builds(SensorConfig, contrast_threshold_pos=threshold, contrast_threshold_neg=threshold,
                      threshold_mismatch=st.floats(0.0, max_mismatch),
                      refractory_period=st.floats(0.0, max_refractory_period),
                      leak_rate=st.floats(0.0, max_leak_rate), shot_noise_rate=st.floats(0.0, max_shot_noise_rate))
    return st.one_of(st.just(SensorConfig()), st.just(SensorConfig.realistic()), drawn) if presets else drawn


def windows(*, t0: tuple[float, float] = (DEFAULT_WINDOW.t0, 0.2), tau: tuple[float, float] = (0.01, 0.1),
            dt: tuple[float, float] = (0.001, 0.01),
            start_at_least: float | None = SIMULATION_LEAD) -> st.SearchStrategy:
    """Estimation windows :class:`estimator.Window` ``(t0, tau, dt)``, every draw valid (``0 < dt < tau``).

    Parameters
    ----------
    t0, tau, dt : (float, float)
        Ranges in seconds; ``dt`` is drawn below ``tau / 2`` as well.
    start_at_least : float or None
        Least ``t0 - tau`` (s) (default :data:`SIMULATION_LEAD`, so that a scene starting at 0 s
        can be simulated before the window); None for no bound.

    Returns
    -------
    SearchStrategy of Window
    """
    for name, bounds, floor in (("t0", t0, -math.inf), ("tau", tau, 0.0), ("dt", dt, 0.0)):
        if not (len(bounds) == 2 and bounds[0] <= bounds[1] and bounds[0] >= floor and bounds[1] < math.inf):
            raise ValueError(f"{name} must be a range (low, high) of seconds, low > {floor}, got {bounds!r}")
    least = -math.inf if start_at_least is None else start_at_least - 1e-12  # rounding of t0 - tau
    tau_low, tau_high = max(tau[0], 2 * dt[0]), min(tau[1], t0[1] - least)
    if tau_low > tau_high:
        raise ValueError(f"no window with t0 in {t0!r}, tau in {tau!r} and dt in {dt!r} starts at or after "
                         f"{least} s with dt < tau / 2")

    def window(taus: float) -> st.SearchStrategy:
        t0s = st.floats(max(t0[0], least + taus), t0[1])
        return st.builds(Window, t0s, st.just(taus), st.floats(dt[0], min(dt[1], taus / 2)))
    return st.floats(tau_low, tau_high).flatmap(window)


# -- events ----------------------------------------------------------------------------------------------------------


def window_edge_times(window: Window) -> tuple[float, ...]:
    """The times (s) at which an event changes sides of a boundary of ``window``'s intervals.

    ``start = t0 - tau`` (left out of the window), the first time after it, ``t0 - tau + dt``
    (left out of the shifted surface's ``(t0 + dt - tau, t0 + dt]``) and the first after it,
    ``t0`` (the last of the surface's), the first after it, and ``end = t0 + dt`` (the last of
    the window's) and the first after it.
    """
    edges = (window.start, window.end - window.tau, window.t0, window.end)
    return tuple(sorted({t for edge in edges for t in (edge, float(np.nextafter(edge, np.inf)))}))


def _sorted_events(draw, width: int, height: int, times: list[float]) -> Events:
    n = len(times)
    xs = draw(st.lists(st.integers(0, width - 1), min_size=n, max_size=n))
    ys = draw(st.lists(st.integers(0, height - 1), min_size=n, max_size=n))
    ps = draw(st.lists(st.sampled_from((1, -1)), min_size=n, max_size=n))
    order = np.argsort(np.asarray(times, dtype=np.float64), kind="stable")
    return Events(np.asarray(xs)[order], np.asarray(ys)[order], np.asarray(times, dtype=np.float64)[order],
                  np.asarray(ps)[order], width=width, height=height)


def events(width: int, height: int, *, min_events: int = 0, max_events: int = 50,
           times: tuple[float, float] = (0.0, 0.1), window: Window | None = None,
           all_edges: bool = False) -> st.SearchStrategy:
    """Events :class:`tsmsim.events.Events` of a ``width`` x ``height`` sensor, sorted, often on the same times.

    Parameters
    ----------
    width, height : int
        Sensor size, px.
    min_events, max_events : int
        Range of the number of events.
    times : (float, float)
        Range of times, s, when no ``window`` is given.
    window : estimator.Window, optional
        Draw times from ``(start - dt, end + dt)`` and from :func:`window_edge_times`, so that
        events fall exactly on the edges of the window's ``(a, b]`` intervals.
    all_edges : bool
        With ``window``: every time of :func:`window_edge_times` has at least one event (and
        ``min_events`` is raised to their number).

    Returns
    -------
    SearchStrategy of Events
        Times are drawn from a short list of distinct times, so several events share a time.
    """
    for name, value in (("width", width), ("height", height)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"{name} must be an integer >= 1 px, got {value!r}")
    if not 0 <= min_events <= max_events:
        raise ValueError(f"need 0 <= min_events <= max_events, got {min_events!r}, {max_events!r}")
    if all_edges and (window is None or max_events < len(window_edge_times(window))):
        raise ValueError(f"all_edges needs a window and max_events >= the number of its edge times, got "
                         f"window {window!r}, max_events {max_events!r}")
    if window is None:
        _check_range("times", *times, floor=-math.inf)
        pool = st.floats(*times)
        edges: tuple[float, ...] = ()
    else:
        edges = window_edge_times(window)
        pool = st.one_of(st.sampled_from(edges), st.floats(window.start - window.dt, window.end + window.dt))
    required = list(edges) if all_edges else []
    least = max(min_events - len(required), 0)
    most = max(max_events - len(required), least)

    @st.composite
    def drawn(draw) -> Events:
        distinct = draw(st.lists(pool, min_size=1, max_size=max(1, most)))
        extra = draw(st.lists(st.sampled_from(distinct), min_size=least, max_size=most))
        return _sorted_events(draw, int(width), int(height), required + extra)
    return drawn()


# -- simulated windows -----------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class SimulatedWindow:
    """The events of one window of a scene and their exact ground truth.

    Attributes
    ----------
    scene : dict or Scene
        The scene as given (a dict for :func:`tsmsim.scene.scene_from_dict` is what a failing
        case prints).
    window : estimator.Window
    events : tsmsim.events.Events
        Simulated from :data:`SIMULATION_LEAD` before ``window.start`` to ``window.end``.
    flow : (H, W, 2) float64
        True flow, px per ``window.dt``, of what fired each pixel's events
        (:func:`tsmsim.groundtruth.event_flow_truth`).
    mask : (H, W) bool
        Pixels with an event in the window and valid truth.
    sensor : SensorConfig
    seed : int
    """

    scene: dict | Scene
    window: Window
    events: Events = field(repr=False)
    flow: np.ndarray = field(repr=False)
    mask: np.ndarray = field(repr=False)
    sensor: SensorConfig = SensorConfig()
    seed: int = 0

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` px."""
        return self.events.shape


def simulate_window(scene: dict | Scene, window: Window = DEFAULT_WINDOW, *, sensor: SensorConfig = SensorConfig(),
                    seed: int = 0, lead: float = SIMULATION_LEAD) -> SimulatedWindow:
    """Simulate ``scene`` from ``lead`` s before ``window.start`` to ``window.end`` and pair it with its truth.

    Parameters
    ----------
    scene : dict or Scene
        A scene dict (:func:`scenes`, :func:`default_scene`) or a built scene; it must last until
        ``window.end``.
    window : estimator.Window
    sensor : SensorConfig
    seed : int
        Seeds the threshold mismatch and the noise.
    lead : float
        Seconds simulated before the window (clipped at 0 s).

    Returns
    -------
    SimulatedWindow
    """
    import numba

    from tsmsim.groundtruth import event_flow_truth
    from tsmsim.render import make_renderer
    from tsmsim.simulate import simulate_chunks

    built = scene if isinstance(scene, Scene) else scene_from_dict(scene, source="<drawn scene>")
    if window.end > built.duration or window.start < 0:
        raise ValueError(f"window ({window.start}, {window.end}] s must lie inside the scene's 0..{built.duration} s")
    h, w = built.shape
    threads = numba.get_num_threads()
    numba.set_num_threads(1)  # small frames: a parallel launch per render costs more than the render
    try:
        chunks = list(simulate_chunks(built, sensor, seed=seed, t_start=max(window.start - lead, 0.0),
                                      t_end=window.end))
    finally:
        numba.set_num_threads(threads)
    simulated = Events.concatenate(chunks, width=w, height=h)
    latest = simulated.latest_times(window.start, window.end)
    flow, valid = event_flow_truth(make_renderer(built), window.t0, window.tau, window.dt, latest)
    mask = valid & event_mask(simulated, (h, w), t_start=window.start, t_end=window.end)
    return SimulatedWindow(scene, window, simulated, flow.astype(np.float64), mask, sensor, seed)


def simulated_windows(*, textures: st.SearchStrategy | None = None, motion_kinds: tuple[str, ...] = MOTION_KINDS,
                      windows: st.SearchStrategy | None = None, sensors: st.SearchStrategy | None = None,
                      shape: tuple[int, int] = DEFAULT_SHAPE, min_speed: float = 0.0,
                      max_speed: float = DEFAULT_MAX_SPEED) -> st.SearchStrategy:
    """Simulated windows of drawn scenes, with their ground truth (see :class:`SimulatedWindow`).

    Parameters
    ----------
    textures : SearchStrategy of dict, optional
        Fragments as :func:`textures` draws them (default: all kinds for ``shape``).
    motion_kinds : tuple of str
        Kinds of :func:`motions`, drawn for each window.
    windows : SearchStrategy of Window, optional
        Default: ``DEFAULT_WINDOW`` only (the paper's tau and dt), the cheapest to simulate;
        every window must start at least :data:`SIMULATION_LEAD` after 0 s.
    sensors : SearchStrategy of SensorConfig, optional
        Default: the noise-free ``SensorConfig()`` only.
    shape : (int, int)
        ``(H, W)`` px of the camera.
    min_speed, max_speed : float
        Image speed bounds, px per dt of each window (see :func:`motions`).

    Returns
    -------
    SearchStrategy of SimulatedWindow
        Each draw simulates (some 0.1 s of CPU for the default shape and window).
    """
    shape = _check_shape(shape)
    window_draws = st.just(DEFAULT_WINDOW) if windows is None else windows
    sensor_draws = st.just(SensorConfig()) if sensors is None else sensors
    fragments = _all_textures(shape) if textures is None else textures

    @st.composite
    def simulated(draw) -> SimulatedWindow:
        window = draw(window_draws)
        if window.start < SIMULATION_LEAD - 1e-12:  # DEFAULT_WINDOW's start is 0.06 - 0.05 in float64
            raise ValueError(f"simulated windows must start at least {SIMULATION_LEAD} s after 0, got {window!r}")
        moves = motions(motion_kinds, window=window, shape=shape, min_speed=min_speed, max_speed=max_speed)
        scene = draw(scenes(fragments, moves, shape=shape, window=window))
        return simulate_window(scene, window, sensor=draw(sensor_draws))
    return simulated()
