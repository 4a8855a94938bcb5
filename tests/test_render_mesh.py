"""The mesh renderer (OpenGL in pyrender's EGL offscreen context): the plane-as-mesh cross-check against a planar layer,
flow laws, occlusion masks, determinism. Renders for real: nothing here is skipped."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tsmsim.groundtruth import compute_ground_truth, displacement_between, event_flow_truth, max_speed, velocity_at
from tsmsim.render import make_renderer
from tsmsim.render.base import Renderer
from tsmsim.render.mesh import MeshRenderer
from tsmsim.render.planar import PlanarRenderer
from tsmsim.scene import texture as tx
from tsmsim.scene.mesh import MeshObject, MeshScene, MeshShape
from tsmsim.scene.motion import ConstantTwist, PlaneMotion
from tsmsim.scene.scene import Camera, Layer, Scene

CAMERA = Camera(96, 72, focal=90.0)
DEPTH, TILT, SCALE = 1.5, (0.25, -0.15, 0.1), 1.0  # plane at 1.5 m, tilted; 1 image px per texel
TWIST = ConstantTwist(linear=(0.3, -0.1, 0.2), angular=(0.2, 0.4, -0.3))


def _texture():
    return tx.noise(64, 48, seed=5, scale=2.0)


def _pair():
    """The same textured plane as a planar layer and as a mesh, seen by the same moving camera."""
    texture = _texture()
    motion = PlaneMotion(CAMERA.intrinsics, TWIST, texture.shape, depth=DEPTH, plane_rotation=TILT,
                         texture_scale=SCALE)
    planar = Scene(CAMERA, 0.1, Layer(texture, motion, "repeat"))
    texel = DEPTH * SCALE / CAMERA.intrinsics.fx  # PlaneMotion's metres per texel
    plane = MeshObject(MeshShape("plane", (40.0, 40.0)), texture,
                       ConstantTwist(position=(0.0, 0.0, DEPTH), rotation=TILT), texel_size=texel, border="repeat")
    return planar, MeshScene(CAMERA, 0.1, objects=(plane,), trajectory=TWIST)


def _plane_depth(t):
    """Depth (m along the optical axis) of the tilted plane at each pixel centre at ``t``, analytically."""
    rot, c = TWIST.pose(t)
    normal = Rotation.from_rotvec(TILT).as_matrix()[:, 2]
    k = CAMERA.intrinsics
    ys, xs = np.mgrid[0:CAMERA.height, 0:CAMERA.width].astype(float)
    rays = np.stack([(xs - k.cx) / k.fx, (ys - k.cy) / k.fy, np.ones_like(xs)], -1) @ rot.T
    return (normal @ (np.array([0.0, 0.0, DEPTH]) - c)) / (rays @ normal)


@pytest.fixture(scope="module")
def pair():
    planar, mesh = _pair()
    return PlanarRenderer(planar), make_renderer(mesh)


def test_make_renderer_gives_a_mesh_renderer_that_is_a_renderer(pair):
    assert isinstance(pair[1], MeshRenderer) and isinstance(pair[1], Renderer)
    assert pair[1].shape == (72, 96)


@pytest.mark.parametrize("t", [0.0, 0.04])
def test_plane_as_mesh_gives_the_planar_image_depth_and_flow(pair, t):
    planar, mesh = pair
    # Image: within 0.01 everywhere (a plane filling the frame has no edges); measured max ~1e-4.
    image_gap = np.abs(mesh.render(t) - planar.render(t))
    assert image_gap.max() < 0.01, image_gap.max()
    # Depth: the pass's interpolated clip w against the ray-plane intersection, relative (float32:
    # measured 4e-7; the 24-bit depth buffer read back before gave ~1e-5).
    depth = mesh.depth(t)
    assert np.abs(depth / _plane_depth(t) - 1.0).max() < 2e-6
    # Velocity: the same px/s where both are defined (all pixels), measured to ~1e-3 px/s.
    vm, mm = velocity_at(mesh, t)
    vp, mp = velocity_at(planar, t)
    assert mm.all() and mp.all()
    assert np.abs(vm - vp).max() < 0.05, np.abs(vm - vp).max()
    # Displacement over 5 ms and 30 ms: the same px, the same mask but for a few frame-border pixels.
    for dt in (0.005, 0.03):
        dm, km = displacement_between(mesh, t, t + dt)
        dp, kp = displacement_between(planar, t, t + dt)
        both = km & kp
        assert both.sum() > 0.8 * both.size
        assert (km != kp).mean() < 0.01
        assert np.abs(dm - dp)[both].max() < 1e-3, np.abs(dm - dp)[both].max()


def test_plane_as_mesh_supersampled_matches_too():
    planar, mesh = _pair()
    gap = np.abs(make_renderer(mesh, 2).render(0.02) - PlanarRenderer(planar, 2).render(0.02))
    assert gap.max() < 0.01, gap.max()


def test_velocity_is_the_rate_of_displacement(pair):
    """Law: displacement(t, t + h) / h tends to the velocity at t (error O(h))."""
    mesh = pair[1]
    vel, vmask = mesh.velocity(0.01)
    errors = []
    for h in (1e-3, 1e-4):
        disp, dmask = mesh.displacement(0.01, 0.01 + h)
        both = vmask & dmask
        errors.append(np.abs(disp[both] / h - vel[both]).max())
    assert errors[1] < 0.2 * errors[0] + 1e-3 and errors[1] < 1.0


def _occluder_scene(speed=2.0):
    wall = MeshObject(MeshShape("plane", (6.0, 6.0)), tx.checkerboard(64, 64, square=8),
                      ConstantTwist(position=(0.0, 0.0, 3.0)))
    box = MeshObject(MeshShape("box", (0.3, 0.3, 0.3)), tx.noise(32, 32, seed=2),
                     ConstantTwist(position=(-0.2, 0.0, 1.0), linear=(speed, 0.0, 0.0), angular=(0.0, 1.0, 0.0)))
    return MeshScene(CAMERA, 0.1, objects=(wall, box))


def test_occlusion_and_disocclusion_are_masked():
    r = make_renderer(_occluder_scene())
    t0, t1 = 0.0, 0.02  # the box moves 4 cm: about 3.6 px
    ids0, ids1 = r.raster(t0)[1], r.raster(t1)[1]
    disp, mask = r.displacement(t0, t1)
    covered = (ids0 == 1) & (ids1 == 2)  # wall pixels the box covers at t1: their wall points are hidden
    ys, xs = np.nonzero(covered)
    # A wall point seen at t0 stays at its pixel (static camera and wall): hidden where the box is at t1.
    assert covered.sum() > 20 and not mask[ys, xs].any()
    assert np.abs(disp[ids0 == 1]).max() < 1e-3  # the wall does not move
    # Box pixels at t0 move with the box; their mask is the box still seen there, by the depth test.
    box = mask & (ids0 == 2)
    assert box.sum() > 0.5 * (ids0 == 2).sum()
    assert (disp[box, 0] > 2.0).all()
    # Disocclusion: the pixels the box leaves show the wall at t1, whose velocity is zero.
    vel, vmask = r.velocity(t1)
    left = (ids0 == 2) & (ids1 == 1) & vmask
    assert left.sum() > 10 and np.abs(vel[left]).max() < 1e-6


def test_translating_box_moves_at_focal_times_speed_over_depth():
    """A box translating along x at v, static camera: every box pixel moves at fx * v / Z px/s along x, 0 along y."""
    wall = MeshObject(MeshShape("plane", (6.0, 6.0)), tx.checkerboard(64, 64, square=8),
                      ConstantTwist(position=(0.0, 0.0, 3.0)))
    box = MeshObject(MeshShape("box", (0.3, 0.3, 0.3)), tx.noise(32, 32, seed=2),
                     ConstantTwist(position=(0.0, 0.0, 1.0), rotation=(0.0, 0.5, 0.0), linear=(0.7, 0.0, 0.0)))
    r = make_renderer(MeshScene(CAMERA, 0.1, objects=(wall, box)))
    depth, ids, clear = r.raster(0.01)
    vel, mask = r.velocity(0.01)
    on_box = mask & (ids == 2)
    assert on_box.sum() > 100
    # The body twist is along the box's own x, turned by 0.5 rad about y: world velocity 0.7 * (cos, 0, -sin).
    vx, vz = 0.7 * np.cos(0.5), -0.7 * np.sin(0.5)
    k = CAMERA.intrinsics
    ys, xs = np.nonzero(on_box)
    z = depth[on_box].astype(float)
    expected_x = k.fx * (vx - (xs - k.cx) / k.fx * vz) / z
    expected_y = k.fy * (0.0 - (ys - k.cy) / k.fy * vz) / z
    assert np.abs(vel[on_box, 0] - expected_x).max() < 1e-3
    assert np.abs(vel[on_box, 1] - expected_y).max() < 1e-3
    assert np.abs(vel[mask & (ids == 1)]).max() == 0.0


def test_renders_are_deterministic_and_finite():
    a = make_renderer(_occluder_scene()).render(0.013)
    b = make_renderer(_occluder_scene()).render(0.013)
    assert a.dtype == np.float32 and a.shape == (72, 96)
    assert a.tobytes() == b.tobytes() and np.isfinite(a).all()


def test_speeds_and_ground_truth_take_the_mesh_renderer():
    r = make_renderer(_occluder_scene())
    speed = max_speed(r, 0.01)
    vel, mask = r.velocity(0.01)
    assert speed >= np.hypot(vel[mask, 0], vel[mask, 1]).max() > 0
    assert r.speed_bound(0.0, 0.02) >= max(r.max_speed(0.0), r.max_speed(0.02))
    with pytest.raises(ValueError, match="t0 <= t1"):
        r.speed_bound(0.02, 0.0)
    truth = compute_ground_truth(r, [0.01], [(0.01, 0.015)])
    assert truth.velocity.shape == (1, 72, 96, 2) and truth.displacement_mask[0].any()


def test_event_flow_truth_without_latest_is_the_displacement():
    r = make_renderer(_occluder_scene())
    disp, mask = event_flow_truth(r, 0.05, 0.05, 0.005, None, render_interval=0.001)
    d2, m2 = r.displacement(0.05, 0.055)
    assert np.array_equal(disp, d2) and np.array_equal(mask, m2)


def test_event_flow_truth_gives_trailing_edge_pixels_the_box_motion():
    """Pixels the box uncovered just before their latest event carry the box's motion, as for planar sprites."""
    r = make_renderer(_occluder_scene())
    t0 = 0.05
    ids_then, ids_now = r.raster(t0 - 0.004)[1], r.raster(t0)[1]
    uncovered = (ids_then == 2) & (ids_now == 1)
    latest = np.full(r.shape, np.nan)
    latest[uncovered] = t0 - 0.003
    disp, mask = r.event_flow_truth(t0, 0.05, 0.005, latest, render_interval=0.001)
    box_disp, box_mask = r.displacement(t0, t0 + 0.005)
    assert uncovered.sum() > 5
    assert mask[uncovered].mean() > 0.5
    assert (disp[uncovered & mask, 0] > 0.5).all()  # the box moves ~1 px per 5 ms here; the wall would give 0
    assert np.array_equal(disp[~uncovered], box_disp[~uncovered])


def _fastest_seen(r, t):
    """The largest speed (px/s) of the velocity map at ``t`` over every pixel showing an object."""
    vel, _ = r.velocity(t)
    return np.hypot(vel[..., 0], vel[..., 1])[r.raster(t)[1] > 0].max()


@pytest.mark.parametrize("name, loose", [("pair", 1.33), ("occluder", 1.25), ("boxes_depth", 1.003),
                                         ("rotating_object", 1.56)])
def test_max_speed_bounds_the_velocity_map(name, loose):
    """The analytic speed is at least the speed of every pixel showing an object (not only clear ones), and
    within the looseness measured on each scene (9 times over the duration)."""
    from tsmsim.scene import load_scene

    scene = {"pair": lambda: _pair()[1], "occluder": _occluder_scene}.get(name, lambda: load_scene(name))()
    r = make_renderer(scene)
    ratios = [r.max_speed(t) / _fastest_seen(r, t) for t in np.linspace(0.0, scene.duration, 9)]
    assert 1.0 <= min(ratios) and max(ratios) <= loose, ratios


def test_max_speed_ignores_objects_outside_the_view_and_counts_them_once_they_enter():
    """A fast box behind the camera, or beside the frame, adds nothing; the same box in front is counted."""
    base = _occluder_scene()
    fast = ConstantTwist(linear=(50.0, 0.0, 0.0), angular=(0.0, 30.0, 0.0))

    def with_box(position):
        box = MeshObject(MeshShape("box", (0.2, 0.2, 0.2)), tx.noise(16, 16, seed=3),
                         ConstantTwist(position=position, linear=fast.linear, angular=fast.angular))
        return make_renderer(MeshScene(CAMERA, 0.1, objects=(*base.objects, box)))

    alone = make_renderer(base).max_speed(0.0)
    assert with_box((0.0, 0.0, -1.0)).max_speed(0.0) == alone  # behind the camera
    assert with_box((5.0, 0.0, 1.0)).max_speed(0.0) == alone  # beside the frame (x / z = 5 > 0.53)
    seen = with_box((0.0, 0.3, 2.0))
    assert seen.max_speed(0.0) >= _fastest_seen(seen, 0.0) > 5 * alone


def test_static_poses_are_the_trajectory_at_every_time():
    """Poses of zero twists are evaluated once: the same matrices as the trajectory gives at any time."""
    from tsmsim.scene.mesh import pose_matrix

    scene = _occluder_scene()
    r = make_renderer(scene)
    for t in (0.0, 0.0371, 0.1):
        cam, objects = r.poses(t)
        assert np.array_equal(cam, pose_matrix(scene.trajectory, t))
        for obj, pose in zip(scene.objects, objects):
            assert np.array_equal(pose, pose_matrix(obj.trajectory, t))


def test_the_test_kit_simulates_a_mesh_window_with_its_truth():
    """tsmsim.testing's simulate_window takes a mesh scene as it takes a planar one (through make_renderer):
    events, the events' true flow and its mask, on which the default estimator is accurate (measured AEE
    0.153 px per dt on rotating_object at t0 = 50 ms)."""
    from estimator import Window, estimate_flow, evaluate_flow
    from tsmsim.scene import load_scene
    from tsmsim.testing.strategies import simulate_window

    scene, window = load_scene("rotating_object"), Window(0.05)
    simulated = simulate_window(scene, window)
    assert len(simulated.events) > 10_000 and simulated.mask.sum() > 5_000
    flow = estimate_flow(simulated.events, scene.shape, window).flow
    assert evaluate_flow(flow, simulated.flow, simulated.mask).aee < 0.25
