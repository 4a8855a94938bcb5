"""Ground truth from the motion models: derivatives, composition, masks, warping."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.ndimage import map_coordinates

from tsmsim.groundtruth import (
    compute_ground_truth,
    displacement_between,
    layer_displacement,
    max_speed,
    velocity_at,
)
from tsmsim.render.planar import PlanarRenderer
from tsmsim.scene import load_scene
from tsmsim.scene import motion as mo
from tsmsim.scene import texture as tx
from tsmsim.scene.scene import Camera, Layer, Scene

small = st.floats(-1.0, 1.0)
times = st.floats(0.0, 0.5)


@st.composite
def motions(draw):
    """Affine motions (constant rate or keyframed) and planes under twists or keyframed poses."""
    kind = draw(st.sampled_from(["affine", "affine_keyframes", "plane_twist", "plane_keyframes"]))
    if kind == "affine":
        return mo.AffineMotion(
            translation=mo.constant([0.0, 0.0], [draw(st.floats(-500, 500)), draw(st.floats(-500, 500))]),
            angle=mo.constant(draw(small), draw(st.floats(-3, 3))),
            log_scale=mo.constant(0.0, draw(small)),
            center=(draw(st.floats(0, 50)), draw(st.floats(0, 40))),
            origin=(draw(st.floats(-20, 0)), draw(st.floats(-20, 0))), texture_scale=draw(st.floats(0.5, 2.0)))
    if kind == "affine_keyframes":
        values = draw(st.lists(st.tuples(st.floats(-30, 30), st.floats(-30, 30)), min_size=3, max_size=3))
        return mo.AffineMotion(translation=mo.keyframes([0.0, 0.3, 0.6], values),
                               angle=mo.keyframes([0.0, 0.6], [0.0, draw(small)]))
    k = mo.Intrinsics(60.0, 60.0, 24.5, 19.5)
    if kind == "plane_twist":
        cam = mo.ConstantTwist(linear=tuple(draw(st.floats(-0.3, 0.3)) for _ in range(3)),
                               angular=tuple(draw(st.floats(-0.3, 0.3)) for _ in range(3)))
    else:
        pos = [[0, 0, 0], [draw(small) * 0.1, draw(small) * 0.1, draw(small) * 0.1], [0.05, 0.0, 0.1]]
        rot = [[0, 0, 0], [draw(small) * 0.1, draw(small) * 0.1, 0.0], [0.0, 0.05, 0.02]]
        cam = mo.KeyframedPoses([0.0, 0.3, 0.6], pos, rot)
    return mo.PlaneMotion(k, cam, (64, 64), depth=2.0, plane_rotation=(draw(small) * 0.3, 0.0, 0.0))


def _grid(w=50, h=40, step=7):
    ys, xs = np.mgrid[0:h:step, 0:w:step].astype(float)
    return np.stack([xs, ys, np.ones_like(xs)], axis=-1).reshape(-1, 3)


@given(motion=motions(), t=times)
def test_homography_derivative_matches_the_motion(motion, t):
    h = 1e-6
    numeric = (motion.homography(t + h) - motion.homography(t - h)) / (2 * h)
    scale = np.abs(numeric).max() + np.abs(motion.homography(t)).max()
    np.testing.assert_allclose(motion.homography_derivative(t), numeric, atol=1e-6 * scale)


@given(motion=motions(), t0=times, t1=times, t2=times)
def test_displacement_composes(motion, t0, t1, t2):
    pts = _grid()
    d01, f01 = layer_displacement(motion, t0, t1, pts)
    moved = pts.copy()
    moved[:, :2] += d01
    d12, f12 = layer_displacement(motion, t1, t2, moved)
    d02, f02 = layer_displacement(motion, t0, t2, pts)
    ok = f01 & f12 & f02
    np.testing.assert_allclose((d01 + d12)[ok], d02[ok], atol=1e-7 * (1 + np.abs(d02[ok]).max(initial=0)))


@given(motion=motions(), t=st.floats(0.01, 0.5))
def test_velocity_is_the_time_derivative_of_displacement(motion, t):
    scene = Scene(Camera(50, 40, focal=60.0), 1.0, Layer(tx.uniform(8, 8, 0.5), motion, "reflect"))
    renderer = PlanarRenderer(scene)
    vel, vmask = velocity_at(renderer, t)
    pts = _grid()
    h = 1e-5
    forward, f1 = layer_displacement(motion, t, t + h, pts)
    backward, f2 = layer_displacement(motion, t, t - h, pts)
    numeric = (forward - backward) / (2 * h)
    xy = pts[:, :2].astype(int)
    analytic = vel[xy[:, 1], xy[:, 0]]
    ok = f1 & f2 & vmask[xy[:, 1], xy[:, 0]]
    np.testing.assert_allclose(analytic[ok], numeric[ok], atol=1e-3 * (1 + np.abs(numeric).max()))


def _warp_back_error(scene, t0, t1, scale=1.0):
    """Mean |frame(t1) sampled at p + scale * d(p) - frame(t0)| over the mask."""
    renderer = PlanarRenderer(scene)
    f0, f1 = renderer.render(t0), renderer.render(t1)
    disp, mask = displacement_between(renderer, t0, t1)
    h, w = f0.shape
    ys, xs = np.mgrid[0:h, 0:w].astype(float)
    warped = map_coordinates(f1, [ys + scale * disp[..., 1], xs + scale * disp[..., 0]], order=1, mode="nearest")
    return float(np.abs(warped - f0)[mask].mean()), mask


def _smooth_textured(scene):
    """The same scene and motions with smooth noise textures (alpha kept)."""
    def smooth(layer, seed):
        h, w = layer.texture.shape
        noise = tx.noise(w, h, seed=seed, scale=3.0)
        return dataclasses.replace(layer, texture=tx.Texture(noise.intensity, layer.texture.alpha))
    fg = tuple(smooth(layer, k + 1) for k, layer in enumerate(scene.foreground))
    return dataclasses.replace(scene, background=smooth(scene.background, 0), foreground=fg)


def test_frame_warped_back_matches_exactly_for_integer_displacement():
    scene = load_scene("brick")  # 200 px/s: exactly 2 px in 10 ms
    err, mask = _warp_back_error(scene, 0.02, 0.03)
    assert mask.mean() > 0.95
    assert err < 1e-7


@pytest.mark.parametrize("name", ["rotation", "zoom", "tilted_plane", "objects", "speed_change"])
def test_frame_warped_back_by_ground_truth_beats_any_rescaled_flow(name):
    # Resampling a rendered frame adds interpolation error, so the warped frame matches
    # only approximately; the law is that the true displacement is the photometric
    # optimum: shrinking or stretching it by 3 % is worse, and it removes most of the
    # unwarped difference. Smooth textures keep interpolation error small.
    scene = _smooth_textured(load_scene(name))
    err, mask = _warp_back_error(scene, 0.04, 0.06)
    assert mask.mean() > 0.9
    for scale in (0.97, 1.03):
        assert err < _warp_back_error(scene, 0.04, 0.06, scale)[0]
    assert err < 0.1 * _warp_back_error(scene, 0.04, 0.06, 0.0)[0]


def test_occluded_and_departing_points_are_masked():
    scene = load_scene("rectangle")  # (400, -200) px/s over a static background
    renderer = PlanarRenderer(scene)
    disp, mask = displacement_between(renderer, 0.0, 0.05)  # the rectangle moves by (20, -10)
    # background just up-right of the rectangle at t0 is covered at t1
    assert not mask[115, 215]
    # the rectangle's own pixels move with it and stay visible
    assert mask[140, 150] and np.allclose(disp[140, 150], [20.0, -10.0])
    # the background far away is static and valid
    assert mask[10, 10] and np.all(disp[10, 10] == 0)
    far = compute_ground_truth(renderer, [], [(0.0, 10.0)])  # the rectangle leaves the frame
    assert not far.displacement_mask[0, 140, 150]


def test_anti_aliased_edges_are_masked():
    scene = load_scene("rectangle")
    renderer = PlanarRenderer(scene)
    _, mask = velocity_at(renderer, 0.0011)  # (0.44, -0.22) px off the pixel grid
    lowest, highest = renderer.coverage(0.0011)
    partial = (highest[1] > 0) & (lowest[1] < 1)
    assert partial.sum() > 100
    assert not mask[partial].any()
    assert mask[~partial].all()


@given(t=times)
def test_max_speed_bounds_the_velocity_field_of_affine_scenes(t):
    scene = load_scene("objects")
    renderer = PlanarRenderer(scene)
    vel, mask = velocity_at(renderer, t)
    assert np.hypot(vel[..., 0], vel[..., 1])[mask].max() <= max_speed(renderer, t) * (1 + 1e-6)


def test_event_flow_truth_gives_swept_pixels_the_occluders_motion():
    from tsmsim.groundtruth import event_flow_truth

    renderer = PlanarRenderer(load_scene("rectangle"))
    truth, mask = event_flow_truth(renderer, 0.05, 0.05, 0.005)
    plain, plain_mask = displacement_between(renderer, 0.05, 0.055)
    # At t0 the rectangle spans x 150..229, y 110..159; 50 ms earlier it was at x 130..
    trailing = (slice(120, 150), slice(135, 148))  # uncovered background, static itself
    assert np.all(plain[trailing] == 0)
    np.testing.assert_allclose(truth[trailing], np.broadcast_to([2.0, -1.0], truth[trailing].shape), atol=1e-9)
    assert mask[trailing].all()
    untouched = (slice(0, 50), slice(0, 50))
    assert np.all(truth[untouched] == 0) and mask[untouched].all()
    leading = (slice(120, 150), slice(230, 232))  # covered by the rectangle during (t0, t0 + dt]
    assert not plain_mask[leading].any() and mask[leading].all()


def test_event_flow_truth_equals_displacement_without_occlusions():
    from tsmsim.groundtruth import event_flow_truth

    renderer = PlanarRenderer(load_scene("rotation"))
    truth, mask = event_flow_truth(renderer, 0.05, 0.05, 0.005)
    plain, plain_mask = displacement_between(renderer, 0.05, 0.055)
    np.testing.assert_array_equal(mask, plain_mask)
    np.testing.assert_array_equal(truth, plain)


def test_event_flow_truth_follows_what_was_there_at_each_pixels_latest_event():
    from tsmsim.groundtruth import event_flow_truth

    renderer = PlanarRenderer(load_scene("rectangle"))  # left edge at x = 130 + 400 t
    rows, col = slice(120, 150), 140
    latest = np.full(renderer.shape, np.nan)
    latest[rows, col] = 0.025  # fired when the trailing edge crossed x = 140
    truth, mask = event_flow_truth(renderer, 0.05, 0.05, 0.005, latest)
    np.testing.assert_allclose(truth[rows, col], np.broadcast_to([2.0, -1.0], (30, 2)), atol=1e-9)
    latest[rows, col] = 0.049  # fired long after the edge left: only the background was there
    truth, mask = event_flow_truth(renderer, 0.05, 0.05, 0.005, latest)
    assert np.all(truth[rows, col] == 0) and mask[rows, col].all()
    with pytest.raises(ValueError, match="sensor shape"):
        event_flow_truth(renderer, 0.05, 0.05, 0.005, latest[:10])


def test_latest_times_are_each_pixels_last_event_in_the_window():
    from tsmsim.events import Events

    ev = Events(np.array([1, 1, 2, 1]), np.array([0, 0, 1, 0]), np.array([0.1, 0.2, 0.3, 0.4]), np.array([1, -1, 1, 1]), width=3, height=2)
    latest = ev.latest_times(0.1, 0.3)  # (0.1, 0.3]: the first event is outside
    assert latest[0, 1] == 0.2 and latest[1, 2] == 0.3
    assert np.isnan(latest[0, 0]) and np.isnan(latest).sum() == 4


@pytest.mark.parametrize("lead", [0.0103, 0.01])
def test_a_pixel_a_trailing_edge_left_just_after_a_render_keeps_the_edges_motion(lead):
    # A rectangle on a uniform ground moving up 300 px/s; its side columns lie on pixel centres, half
    # covered. A pixel the rectangle leaves just after a render fires its last event at the next render,
    # up to one render interval later: that event is the rectangle's, so its truth is the rectangle's motion.
    # Before the fix the truth looked for the rectangle within 1 ms of the event only, and gave 30 of 392
    # pixels (lead 10.3 ms) the ground's zero; with a lead of 10 ms, events just after the window's start
    # had their cause before it.
    from tsmsim.events import Events
    from tsmsim.groundtruth import event_flow_truth
    from tsmsim.scene import scene_from_dict
    from tsmsim.simulate import simulate_chunks

    t0, tau, dt, flow = 0.1, 0.05, 0.005, np.array([0.0, -1.5])
    velocity = flow / dt
    origin = np.array([(63 - 20) / 2, (47 - 12) / 2]) - velocity * (t0 + (dt - tau) / 2)
    scene = scene_from_dict({
        "name": "rectangle_y", "duration": t0 + 2 * dt + lead, "camera": {"height": 48, "width": 64},
        "background": {"texture": {"kind": "uniform", "width": 8, "height": 8, "value": 0.2}},
        "foreground": [{"origin": origin.tolist(), "texture": {"kind": "uniform", "width": 20, "height": 12,
                                                               "value": 0.8},
                        "motion": {"kind": "affine", "velocity": velocity.tolist()}}]})
    events = Events.concatenate(list(simulate_chunks(scene, t_start=t0 - tau - lead, t_end=t0 + 2 * dt, seed=0)),
                                width=64, height=48)
    latest = events.latest_times(t0 - tau, t0 + dt)
    truth, valid = event_flow_truth(PlanarRenderer(scene), t0, tau, dt, latest)
    fired = valid & np.isfinite(latest)
    assert fired.sum() > 300
    np.testing.assert_allclose(truth[fired], np.broadcast_to(flow, truth[fired].shape), atol=1e-6)


def test_the_truths_render_interval_is_the_samplers_longest_gap():
    # The default render_interval is the longest step the default sampler takes in the window: with
    # it given explicitly, the truth is the same.
    from tsmsim.groundtruth import event_flow_truth
    from tsmsim.scene import load_scene
    from tsmsim.sensor import SamplingConfig

    renderer = PlanarRenderer(load_scene("rectangle"))
    latest = np.full(renderer.shape, 0.05)
    longest = SamplingConfig().max_displacement / renderer.max_speed(0.05)  # constant speed
    derived = event_flow_truth(renderer, 0.05, 0.05, 0.005, latest)
    given_ = event_flow_truth(renderer, 0.05, 0.05, 0.005, latest, render_interval=longest)
    assert all(np.array_equal(a, b) for a, b in zip(derived, given_))
