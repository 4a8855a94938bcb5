"""The own test scenes move as their notes say (tsmsim.experiments.scene_sets)."""

from __future__ import annotations

import numpy as np
import pytest

from estimator import Window
from tsmsim.experiments.cases import DEFAULT_T0
from tsmsim.experiments.scene_sets import (
    CATALOGUE_ORDER,
    OWN_DURATION,
    own_scene_dicts,
    own_scenes,
    scene_set,
)
from tsmsim.groundtruth import displacement_between
from tsmsim.render.planar import PlanarRenderer
from tsmsim.scene import available_scenes

WINDOW = Window(DEFAULT_T0)
TRANSLATIONS = {  # px per dt, everywhere the scene shows
    "own_camera_slow": (0.24, 0.18), "own_camera_fast": (2.0, 1.5),
    "own_coins_slow": (-0.18, 0.24), "own_coins_fast": (-1.5, 2.0),
    "own_grating_8": (np.cos(np.pi / 6), 0.5), "own_grating_16": (np.cos(np.pi / 6), 0.5),
    "own_grating_32": (np.cos(np.pi / 6), 0.5),
}


@pytest.fixture(scope="module")
def own():
    return {scene.name: scene for scene in own_scenes()}


def truth(scene):
    return displacement_between(PlanarRenderer(scene), WINDOW.t0, WINDOW.t0 + WINDOW.dt)


def test_own_scenes_are_held_out_of_the_catalogue_on_its_camera(own):
    assert list(own) == [d["name"] for d in own_scene_dicts()]
    assert not set(own) & set(available_scenes()) and all(name.startswith("own_") for name in own)
    for scene in own.values():
        assert (scene.camera.width, scene.camera.height) == (346, 260)
        assert scene.duration == OWN_DURATION >= WINDOW.end


def test_catalogue_order_names_every_catalogue_scene_and_sets_are_named():
    assert sorted(CATALOGUE_ORDER) == available_scenes()
    with pytest.raises(ValueError, match="unknown scene set 'mine'; expected one of catalogue, own"):
        scene_set("mine")


@pytest.mark.parametrize("name", sorted(TRANSLATIONS))
def test_translations_move_at_their_stated_speed(own, name):
    flow, mask = truth(own[name])
    assert mask.mean() > 0.9
    np.testing.assert_allclose(flow[mask], np.broadcast_to(TRANSLATIONS[name], (mask.sum(), 2)), atol=1e-4)


def test_slow_and_fast_speeds_are_three_tenths_and_two_and_a_half_px_per_dt():
    for name, speed in [("own_camera_slow", 0.3), ("own_coins_fast", 2.5)]:
        assert np.hypot(*TRANSLATIONS[name]) == pytest.approx(speed)


def test_rotation_and_zoom_grow_with_the_distance_from_their_centre(own):
    for name, centre, rate in [("own_camera_rotation", (120.0, 150.0), 1.5), ("own_coins_zoom", (172.5, 129.5), 2.0)]:
        flow, mask = truth(own[name])
        yy, xx = np.mgrid[0:260, 0:346]
        radius = np.hypot(xx - centre[0], yy - centre[1])
        # |flow| = rate * r * dt to first order (the scale grows by exp(rate * t)).
        np.testing.assert_allclose(np.hypot(*flow[mask].T), rate * radius[mask] * WINDOW.dt, rtol=0.02, atol=2e-3)


def test_dots_and_lines_move_together_and_two_objects_move_differently(own):
    for name, velocity in [("own_dots", (0.9, -1.2)), ("own_lines", (1.0, 0.5))]:
        flow, mask = truth(own[name])
        moving = mask & (np.hypot(*np.moveaxis(flow, 2, 0)) > 0)
        assert moving.sum() > 100
        np.testing.assert_allclose(flow[moving], np.broadcast_to(velocity, (moving.sum(), 2)), atol=1e-4)
    flow, mask = truth(own["own_two_objects"])
    speeds = np.hypot(*flow[mask].T.astype(np.float64))
    for speed in (0.0, np.hypot(2.0, 0.5)):  # the plane, the photo patch
        assert np.sum(np.abs(speeds - speed) < 1e-4) > 2000
    assert np.sum((speeds > 1.2) & (speeds < 1.7)) > 2000  # the turning patch, about sqrt(2) px per dt
