"""Named sets of scenes for the comparisons: the catalogue's and the project's own test scenes.

The own scenes (:func:`own_scenes`) were written once, before any estimate
was run on them, and are never tuned against: they are the held-out half of
the comparison. Every one is built from a dict with the layout of the scene
files (:func:`tsmsim.scene.scene_from_dict`), on the catalogue's 346 x 260
camera, and lasts :data:`OWN_DURATION` s, just long enough for the window
``t0`` = 50 ms, ``tau`` = 50 ms, ``dt`` = 5 ms (events up to 55 ms).

Speeds are given in px per dt with dt = 5 ms (``v`` px per dt is ``200 v``
px/s). "Oblique" translations move along ``(0.8, 0.6)`` or ``(-0.6, 0.8)``,
so that neither image axis is the motion's:

========================  ==================================================================
scene                     what it is
========================  ==================================================================
own_camera_slow           photo "camera", translation (0.24, 0.18) px per dt (0.3 px per dt)
own_camera_fast           photo "camera", translation (2.0, 1.5) px per dt (2.5 px per dt)
own_coins_slow            photo "coins", translation (-0.18, 0.24) px per dt (0.3)
own_coins_fast            photo "coins", translation (-1.5, 2.0) px per dt (2.5)
own_camera_rotation       photo "camera" rotating at -1.5 rad/s about (120, 150), off centre
                          (up to 2.0 px per dt at the far corner)
own_coins_zoom            photo "coins" expanding at 2 /s about the image centre
                          (up to 2.2 px per dt at the corners)
own_dots                  48 bright 3 x 3 px dots at seeded random places on a dark plane,
                          translating together at (0.9, -1.2) px per dt
own_grating_8             sinusoidal grating, period 8 px, normal at 30 deg, moving 1 px per dt
                          along its normal
own_grating_16            the same, period 16 px
own_grating_32            the same, period 32 px
own_lines                 6 thin bright segments (2 x 60 px) at 0 to 150 deg on a dark plane,
                          translating together at (1.0, 0.5) px per dt
own_two_objects           a "camera" photo patch (128 x 128 px) moving (2.0, 0.5) px per dt and
                          a noise patch (96 x 72 px) moving (-1.0, -1.0) px per dt while turning
                          at 1 rad/s, over a static dark plane
========================  ==================================================================
"""

from __future__ import annotations

import math

import numpy as np

from tsmsim.scene import Scene, available_scenes, load_scene, scene_from_dict

__all__ = [
    "CATALOGUE_ORDER",
    "MESH_SCENES",
    "OWN_DURATION",
    "SCENE_SETS",
    "catalogue_and_own",
    "catalogue_scenes",
    "mesh_scenes",
    "own_scene_dicts",
    "own_scenes",
    "scene_set",
]

OWN_DURATION = 0.06
"""Duration of every own scene, seconds: the 55 ms of the window ``t0 = 50 ms``, ``dt = 5 ms``, with a margin."""

CATALOGUE_ORDER = ("rectangle", "checkerboard", "checkerboard_blurred", "brick", "grass", "gravel",
                   "rotation", "zoom", "objects", "speed_change", "tilted_plane", *("boxes_depth", "rotating_object"))
"""The catalogue's scenes in the order of the tables: the paper's sequences first, then the others, then
the mesh scenes (:data:`MESH_SCENES`)."""

MESH_SCENES = ("boxes_depth", "rotating_object")
"""The catalogue's mesh scenes (3-D objects rendered with pyrender, docs/meshes.md), in table order."""

_DT = 0.005  # s: the px-per-dt speeds of the module notes are px / _DT px/s
_CAMERA = {"width": 346, "height": 260}
_DOTS, _DOT_SEED = 48, 20240601


def _per_s(u: float, v: float) -> list[float]:
    """A translation of ``(u, v)`` px per dt as px/s."""
    return [u / _DT, v / _DT]


def _scene(name: str, description: str, background: dict, foreground: tuple[dict, ...] = ()) -> dict:
    return {"name": name, "description": description, "duration": OWN_DURATION, "camera": dict(_CAMERA),
            "background": background, "foreground": list(foreground)}


def _photo_translation(name: str, photo: str, u: float, v: float) -> dict:
    return _scene(name, f"Photograph {photo!r} translating at ({u:g}, {v:g}) px per 5 ms",
                  {"texture": {"kind": "photo", "name": photo},
                   "motion": {"kind": "affine", "velocity": _per_s(u, v)}})


def _grating(period: float) -> dict:
    angle = math.pi / 6
    return _scene(f"own_grating_{period:g}", f"Sinusoidal grating of period {period:g} px moving 1 px per 5 ms "
                  "along its normal (30 deg)",
                  {"texture": {"kind": "grating", "width": 512, "height": 512, "period": period, "angle": angle},
                   "motion": {"kind": "affine", "velocity": _per_s(math.cos(angle), math.sin(angle))}})


def _dots() -> dict:
    rng = np.random.default_rng(_DOT_SEED)
    places = rng.uniform((10.0, 10.0), (336.0, 250.0), size=(_DOTS, 2))
    velocity = _per_s(0.9, -1.2)
    dots = tuple({"name": f"dot{i}", "origin": [round(float(x), 2), round(float(y), 2)],
                  "texture": {"kind": "uniform", "width": 3, "height": 3, "value": 0.85},
                  "motion": {"kind": "affine", "velocity": velocity}} for i, (x, y) in enumerate(places))
    return _scene("own_dots", f"{_DOTS} bright 3 x 3 px dots translating at (0.9, -1.2) px per 5 ms",
                  {"texture": {"kind": "uniform", "width": 400, "height": 300, "value": 0.15}}, dots)


def _lines() -> dict:
    velocity = _per_s(1.0, 0.5)
    centres = [(70, 60), (175, 55), (280, 70), (80, 190), (180, 170), (275, 195)]
    segments = []
    for (cx, cy), degrees in zip(centres, range(0, 180, 30)):
        angle = math.radians(degrees)
        segments.append({"name": f"line{degrees}", "origin": [cx - 29.5, cy - 0.5],
                         "texture": {"kind": "uniform", "width": 60, "height": 2, "value": 0.85},
                         "motion": {"kind": "affine", "velocity": velocity,
                                    "angle": {"times": [0.0, OWN_DURATION], "values": [angle, angle]}}})
    return _scene("own_lines", "Six thin segments (2 x 60 px) at 0..150 deg translating at (1, 0.5) px per 5 ms",
                  {"texture": {"kind": "uniform", "width": 400, "height": 300, "value": 0.15}}, tuple(segments))


def own_scene_dicts() -> list[dict]:
    """The own scenes as dicts with the layout of the scene files (see the module notes), in table order."""
    return [
        _photo_translation("own_camera_slow", "camera", 0.24, 0.18),
        _photo_translation("own_camera_fast", "camera", 2.0, 1.5),
        _photo_translation("own_coins_slow", "coins", -0.18, 0.24),
        _photo_translation("own_coins_fast", "coins", -1.5, 2.0),
        _scene("own_camera_rotation", "Photograph 'camera' rotating at -1.5 rad/s about (120, 150)",
               {"texture": {"kind": "photo", "name": "camera"},
                "motion": {"kind": "affine", "angular_velocity": -1.5, "center": [120.0, 150.0]}}),
        _scene("own_coins_zoom", "Photograph 'coins' expanding at 2 /s about the image centre",
               {"texture": {"kind": "photo", "name": "coins"},
                "motion": {"kind": "affine", "scale_rate": 2.0, "center": [172.5, 129.5]}}),
        _dots(),
        _grating(8),
        _grating(16),
        _grating(32),
        _lines(),
        _scene("own_two_objects", "A photo patch and a turning noise patch moving differently over a static plane",
               {"texture": {"kind": "uniform", "width": 400, "height": 300, "value": 0.2}},
               ({"name": "photo", "origin": [40.0, 60.0], "texture_scale": 0.25,
                 "texture": {"kind": "photo", "name": "camera"},
                 "motion": {"kind": "affine", "velocity": _per_s(2.0, 0.5)}},
                {"name": "noise", "origin": [220.0, 150.0],
                 "texture": {"kind": "noise", "width": 96, "height": 72, "seed": 3, "scale": 2.0},
                 "motion": {"kind": "affine", "velocity": _per_s(-1.0, -1.0), "angular_velocity": 1.0}})),
    ]


def own_scenes() -> list[Scene]:
    """The project's own test scenes, built from :func:`own_scene_dicts` (see the module notes)."""
    return [scene_from_dict(data, source=f"own_scenes:{data['name']}") for data in own_scene_dicts()]


def catalogue_scenes() -> list[Scene]:
    """The catalogue's scenes in :data:`CATALOGUE_ORDER`, then any others it holds, sorted."""
    names = list(CATALOGUE_ORDER) + sorted(set(available_scenes()) - set(CATALOGUE_ORDER))
    return [load_scene(name) for name in names]


def catalogue_and_own() -> list[Scene]:
    """:func:`catalogue_scenes` followed by :func:`own_scenes`."""
    return catalogue_scenes() + own_scenes()


def mesh_scenes() -> list[Scene]:
    """The catalogue's mesh scenes, :data:`MESH_SCENES` (also part of :func:`catalogue_scenes`)."""
    return [load_scene(name) for name in MESH_SCENES]


SCENE_SETS = {"catalogue": catalogue_scenes, "own": own_scenes, "catalogue_and_own": catalogue_and_own,
              "mesh": mesh_scenes}
"""The named scene sets: name -> function returning the list of scenes."""


def scene_set(name: str) -> list[Scene]:
    """The scenes of the set ``name``, a key of :data:`SCENE_SETS`."""
    if name not in SCENE_SETS:
        raise ValueError(f"unknown scene set {name!r}; expected one of {', '.join(SCENE_SETS)}")
    return SCENE_SETS[name]()
