"""The ground truth as it was before the numba kernels, kept as the oracle of the tests.

A verbatim copy of the numpy implementation of :mod:`tsmsim.groundtruth` (per
layer, from :meth:`PlanarRenderer.coverage <tsmsim.render.planar.PlanarRenderer.coverage>`)
that the numba kernels replaced: ``tests/test_groundtruth_kernels.py`` checks
the kernels against it. Test-only; do not edit it to follow changes of the
kernels, it is the reference they must keep matching.
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING

import numpy as np

from tsmsim.groundtruth import GroundTruth

if TYPE_CHECKING:
    from tsmsim.render.planar import PlanarRenderer

_FULL = 1.0 - 1e-6
"""Coverage at or above which a layer fully covers a pixel."""
_NONE = 1e-6
"""Coverage below which a layer does not touch a pixel."""


def visible_layer(renderer: "PlanarRenderer", t: float) -> tuple[np.ndarray, np.ndarray]:
    """Which layer each pixel shows at ``t``, and whether that is unambiguous.

    Returns ``(layer, clear)``: ``layer`` (H, W) int is the index (into
    ``scene.layers``) of the topmost layer that fully covers the pixel, -1 if
    none; ``clear`` (H, W) bool is False where a layer above it touches the
    pixel (an anti-aliased edge) or no layer covers it.
    """
    lowest, highest = renderer.coverage(t)
    n, h, w = lowest.shape
    layer = np.full((h, w), -1, np.int64)
    for k in range(n):  # back to front: a later full layer wins
        layer[lowest[k] >= _FULL] = k
    touched_above = np.zeros((h, w), bool)
    clear = layer >= 0
    for k in range(n - 1, -1, -1):  # front to back
        clear &= ~(touched_above & (layer == k))
        touched_above |= highest[k] > _NONE
    return layer, clear


def _pixel_grid(shape: tuple[int, int]) -> np.ndarray:
    h, w = shape
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    return np.stack([xs, ys, np.ones_like(xs)], axis=-1)  # (H, W, 3) homogeneous pixel centres


def _layer_velocity(motion, t: float, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Velocity (px/s) and depth sign of image ``points`` (..., 3) on one layer."""
    inv = motion.inverse_homography(t)
    q = points @ (motion.homography_derivative(t) @ inv).T  # d/dt of the image point, at scale 1
    vel = q[..., :2] - points[..., :2] * q[..., 2:3]
    return vel, (points @ inv[2]) > 0


def velocity_at(renderer: "PlanarRenderer", t: float) -> tuple[np.ndarray, np.ndarray]:
    """Instantaneous optical flow at ``t``: ``(velocity (H, W, 2) px/s, mask (H, W))``."""
    layers = renderer.scene.layers
    layer, clear = visible_layer(renderer, t)
    pts = _pixel_grid(renderer.shape)
    vel = np.zeros(pts.shape[:2] + (2,))
    mask = np.zeros(pts.shape[:2], bool)
    for k in np.unique(layer[clear]):
        sel = clear & (layer == k)
        v, front = _layer_velocity(layers[k].motion, t, pts[sel])
        vel[sel] = v
        mask[sel] = front
    return vel.astype(np.float32), mask


def displacement_between(renderer: "PlanarRenderer", t0: float, t1: float) -> tuple[np.ndarray, np.ndarray]:
    """Displacement from ``t0`` to ``t1`` (px) of the point seen at each pixel at ``t0``.

    Exact composition of the warps: ``proj(H(t1) H(t0)^-1 p) - p``. Valid
    where the pixel shows one layer unambiguously at ``t0``, the point is in
    front of the camera at both times, lands inside the frame at ``t1`` and
    is still the visible, unambiguous layer at its new pixel there.
    Returns ``(displacement (H, W, 2) float32, mask (H, W) bool)``.
    """
    layers = renderer.scene.layers
    h, w = renderer.shape
    layer0, clear0 = visible_layer(renderer, t0)
    layer1, clear1 = visible_layer(renderer, t1) if t1 != t0 else (layer0, clear0)
    pts = _pixel_grid((h, w))
    disp = np.zeros((h, w, 2))
    mask = np.zeros((h, w), bool)
    for k in np.unique(layer0[clear0]):
        sel = clear0 & (layer0 == k)
        d, front = layer_displacement(layers[k].motion, t0, t1, pts[sel])
        target = pts[sel][:, :2] + d
        ok = front & (target[:, 0] > -0.5) & (target[:, 0] < w - 0.5) & (target[:, 1] > -0.5) & (target[:, 1] < h - 0.5)
        tx = np.clip(np.rint(np.where(ok, target[:, 0], 0)), 0, w - 1).astype(np.int64)
        ty = np.clip(np.rint(np.where(ok, target[:, 1], 0)), 0, h - 1).astype(np.int64)
        ok &= (layer1[ty, tx] == k) & clear1[ty, tx]
        disp[sel] = np.where(ok[:, None], d, 0.0)
        mask[sel] = ok
    return disp.astype(np.float32), mask


EDGE_SAMPLE_PERIOD = 0.001
"""Seconds between the visibility samples of :func:`event_flow_truth`."""

RENDER_INTERVAL = 0.001
"""Seconds: the simulator's longest gap between two renders by default, ``1 / SamplingConfig().min_rate``."""


def event_flow_truth(renderer: "PlanarRenderer", t0: float, tau: float, dt: float,
                     latest: np.ndarray | None = None, *,
                     render_interval: float = RENDER_INTERVAL) -> tuple[np.ndarray, np.ndarray]:
    """Displacement over ``(t0, t0 + dt)`` of what fired the events of the window.

    Time-surface methods see the events of ``(t0 - tau, t0 + dt]``. Where an
    occluding edge swept across a pixel in that window, the pixel's events
    were fired by that edge, which moves with the layer it belongs to (the
    upper one): for the paper's rectangle over a uniform background, the
    pixels its trailing edge uncovered carry the rectangle's motion, not the
    background's zero. Each pixel takes the displacement of the topmost layer
    that touched it, extended to the pixel by that layer's motion model;
    touching is sampled every :data:`EDGE_SAMPLE_PERIOD` s:

    - with ``latest`` (H, W), the time in seconds of each pixel's latest event
      in the window (NaN where none): from ``render_interval`` plus one
      sample before that time to one sample after it, i.e. what was there
      when the pixel last fired (a textured layer uncovered by an edge and
      firing afterwards gets its own motion). The simulator only sees the
      scene at its renders, so an event at ``t`` may come from a change
      anywhere since the previous render: a trailing edge that left a pixel
      just after one render fires the pixel's last event at the next
      (``render_interval`` is the longest gap between renders, ``1 /
      min_rate`` of the :class:`~tsmsim.sensor.SamplingConfig`, 1 ms by
      default);
    - without it, or where it is NaN: at any time of the window.

    Where the chosen layer is the one visible at ``t0`` the result is
    :func:`displacement_between`'s, mask included.

    Returns ``(displacement (H, W, 2) float32 px, mask (H, W) bool)``.
    """
    if not (tau > 0 and dt > 0):
        raise ValueError(f"tau and dt must be > 0 s, got tau={tau}, dt={dt}")
    if not render_interval >= 0:
        raise ValueError(f"render_interval must be >= 0 s, got {render_interval!r}")
    h, w = renderer.shape
    if latest is not None and np.shape(latest) != (h, w):
        raise ValueError(f"latest must have the sensor shape {(h, w)}, got {np.shape(latest)}")
    disp, mask = displacement_between(renderer, t0, t0 + dt)
    layer0, clear0 = visible_layer(renderer, t0)
    n = int(np.ceil((tau + dt) / EDGE_SAMPLE_PERIOD)) + 1
    step = (tau + dt) / (n - 1)
    back = int(np.ceil(render_interval / step)) + 1 if latest is not None else 0
    times = t0 - tau + step * np.arange(-back, n)  # the window's samples, after `back` samples before it
    touching = np.full((times.size, h, w), -1, np.int16)  # topmost layer touching each pixel per sample
    for s, t in enumerate(times):
        _, highest = renderer.coverage(float(t))
        for k in range(highest.shape[0]):  # an edge that only grazed a pixel still fired it
            touching[s][highest[k] > _NONE] = k
    top = np.maximum(np.where(clear0, layer0, -1), touching[back:].max(axis=0))
    if latest is not None:
        fired = np.isfinite(latest)
        nearest = back + np.clip(np.rint((np.where(fired, latest, t0) - (t0 - tau)) / step), 0, n - 1)
        around = [np.take_along_axis(touching, np.clip(nearest + o, 0, times.size - 1).astype(np.int64)[None], 0)[0]
                  for o in range(-back, 2)]
        top = np.where(fired, np.maximum.reduce(around), top)
    swept = (top >= 0) & ~(clear0 & (top == layer0))
    pts = _pixel_grid((h, w))
    disp = disp.astype(np.float64)
    for k in np.unique(top[swept]):
        sel = swept & (top == k)
        d, front = layer_displacement(renderer.scene.layers[k].motion, t0, t0 + dt, pts[sel])
        target = pts[sel][:, :2] + d
        ok = front & (target[:, 0] > -0.5) & (target[:, 0] < w - 0.5) & (target[:, 1] > -0.5) & (target[:, 1] < h - 0.5)
        disp[sel] = np.where(ok[:, None], d, 0.0)
        mask[sel] = ok
    return disp.astype(np.float32), mask


def layer_displacement(motion, t0: float, t1: float, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Displacement (px) from ``t0`` to ``t1`` of image ``points`` (..., 3) on one layer.

    Returns ``(displacement (..., 2), front (...))``; ``front`` is False where
    the point is behind the camera at either time (displacement then 0).
    """
    inv0 = motion.inverse_homography(t0)
    q = points @ (motion.homography(t1) @ inv0).T
    front = (q[..., 2] > 0) & ((points @ inv0.T)[..., 2] > 0)
    safe = np.where(front, q[..., 2], 1.0)[..., None]
    d = np.where(front[..., None], q[..., :2] / safe - points[..., :2], 0.0)
    return d, front


@functools.lru_cache(maxsize=8)
def _speed_grid(h: int, w: int, samples: int) -> np.ndarray:
    xs, ys = np.meshgrid(np.linspace(0, w - 1, samples), np.linspace(0, h - 1, samples))
    grid = np.stack([xs, ys, np.ones_like(xs)], axis=-1).reshape(-1, 3)
    grid.flags.writeable = False
    return grid


def max_speed(renderer: "PlanarRenderer", t: float, samples: int = 9) -> float:
    """Largest image speed (px/s) of any layer at ``t`` over a grid of image points.

    For affine layers the speed is a convex function of the pixel, so its
    maximum over the frame is at a corner, which the grid includes; for
    planes seen in perspective the grid (``samples`` x ``samples``, corners
    included) gives an estimate.
    """
    pts = _speed_grid(*renderer.shape, samples)
    fastest = 0.0
    for layer in renderer.scene.layers:
        v, front = _layer_velocity(layer.motion, t, pts)
        if front.any():
            fastest = max(fastest, float(np.hypot(v[front, 0], v[front, 1]).max()))
    return fastest


def compute_ground_truth(renderer: "PlanarRenderer", times, intervals) -> GroundTruth:
    """Velocity at each of ``times`` and displacement over each ``(t0, t1)`` of ``intervals``."""
    times = np.asarray(times, np.float64).reshape(-1)
    intervals = np.asarray(intervals, np.float64).reshape(-1, 2)
    h, w = renderer.shape
    vel = np.empty((times.size, h, w, 2), np.float32)
    vmask = np.empty((times.size, h, w), bool)
    for i, t in enumerate(times):
        vel[i], vmask[i] = velocity_at(renderer, float(t))
    disp = np.empty((intervals.shape[0], h, w, 2), np.float32)
    dmask = np.empty((intervals.shape[0], h, w), bool)
    for i, (t0, t1) in enumerate(intervals):
        disp[i], dmask[i] = displacement_between(renderer, float(t0), float(t1))
    return GroundTruth(times, vel, vmask, intervals, disp, dmask)
