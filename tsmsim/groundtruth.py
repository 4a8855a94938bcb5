"""Ground-truth optical flow, from the motion models (never from images).

For a layer whose texture is mapped to the image by the homography ``H(t)``
(texture pixel -> image pixel), the point seen at image pixel ``p`` at ``t0``
is at ``proj(H(t1) H(t0)^-1 p)`` at ``t1``; its velocity at ``t0`` is the
time derivative of that at ``t1 = t0``, computed from the analytic ``dH/dt``.
Where layers overlap, the top layer that fully covers a pixel wins; pixels on
anti-aliased edges, pixels whose point leaves the frame or is hidden by
another layer at ``t1`` are masked out.

The public functions take any :class:`~tsmsim.render.base.Renderer`:
:func:`velocity_at`, :func:`displacement_between`, :func:`max_speed` and
:func:`compute_ground_truth` ask the renderer, whose own methods give its
truth. For a :class:`~tsmsim.render.planar.PlanarRenderer` those methods are
the numba kernels of :mod:`tsmsim.render.flow_kernels` (one pass per map,
no per-layer arrays); :func:`visible_layer` and :func:`event_flow_truth` need
its layers and work on planar renderers only.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from tsmsim.render import flow_kernels as _fk
from tsmsim.render.base import Renderer
from tsmsim.render.planar import PlanarRenderer
from tsmsim.scene.motion import Motion

__all__ = [
    "SPEED_SAMPLES",
    "GroundTruth",
    "compute_ground_truth",
    "displacement_between",
    "event_flow_truth",
    "event_window_interval",
    "layer_displacement",
    "max_speed",
    "velocity_at",
    "visible_layer",
]


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """Dense ground-truth flow of a simulated sequence.

    Parameters
    ----------
    times : (N,) float64
        Times in seconds at which the velocity is given.
    velocity : (N, H, W, 2) float32
        Instantaneous optical flow in px/s, ``[..., 0]`` along x.
    velocity_mask : (N, H, W) bool
        True where ``velocity`` is defined (one layer fully covers the pixel).
    intervals : (M, 2) float64
        ``(t0, t1)`` pairs in seconds for which the displacement is given.
    displacement : (M, H, W, 2) float32
        Displacement in px of the point seen at each pixel at ``t0`` by ``t1``.
    displacement_mask : (M, H, W) bool
        True where ``displacement`` is valid (the point stays visible and in frame).
    """

    times: np.ndarray
    velocity: np.ndarray
    velocity_mask: np.ndarray
    intervals: np.ndarray
    displacement: np.ndarray
    displacement_mask: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "times", np.asarray(self.times, np.float64).reshape(-1))
        object.__setattr__(self, "intervals", np.asarray(self.intervals, np.float64).reshape(-1, 2))
        object.__setattr__(self, "velocity", np.asarray(self.velocity, np.float32))
        object.__setattr__(self, "displacement", np.asarray(self.displacement, np.float32))
        object.__setattr__(self, "velocity_mask", np.asarray(self.velocity_mask, bool))
        object.__setattr__(self, "displacement_mask", np.asarray(self.displacement_mask, bool))
        n, m = self.times.shape[0], self.intervals.shape[0]
        if self.velocity.shape[:1] != (n,) or self.velocity.shape[-1:] != (2,) or self.velocity.ndim != 4:
            raise ValueError(f"velocity must have shape ({n}, H, W, 2), got {self.velocity.shape}")
        if self.velocity_mask.shape != self.velocity.shape[:3]:
            raise ValueError(f"velocity_mask must have shape {self.velocity.shape[:3]}, got {self.velocity_mask.shape}")
        if self.displacement.ndim != 4 or self.displacement.shape[:1] != (m,) or self.displacement.shape[-1:] != (2,):
            raise ValueError(f"displacement must have shape ({m}, H, W, 2), got {self.displacement.shape}")
        if self.displacement_mask.shape != self.displacement.shape[:3]:
            raise ValueError(
                f"displacement_mask must have shape {self.displacement.shape[:3]}, got {self.displacement_mask.shape}"
            )

    @classmethod
    def empty(cls, *, height: int, width: int) -> "GroundTruth":
        """A ground truth with no samples, for a ``height`` x ``width`` sensor."""
        return cls(
            np.empty(0), np.empty((0, height, width, 2), np.float32), np.empty((0, height, width), bool),
            np.empty((0, 2)), np.empty((0, height, width, 2), np.float32), np.empty((0, height, width), bool),
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, GroundTruth):
            return NotImplemented
        fields = ("times", "velocity", "velocity_mask", "intervals", "displacement", "displacement_mask")
        return all(np.array_equal(getattr(self, f), getattr(other, f)) for f in fields)


def _planar(renderer, who: str) -> PlanarRenderer:
    """``renderer`` if it is planar; else a TypeError that says what ``who`` misses."""
    if isinstance(renderer, PlanarRenderer):
        return renderer
    missing = [name for name in ("scene", "coverage") if not hasattr(renderer, name)]
    lacks = f"has no {' and no '.join(missing)}" if missing else "is not a PlanarRenderer"
    raise TypeError(f"{who} needs a PlanarRenderer (the scene's layers, their motion models and coverage(t)); "
                    f"{type(renderer).__name__} {lacks}")


def _kernel_layers(renderer: PlanarRenderer) -> tuple:
    """The renderer's kernel tables: covers, offsets, shapes, opaque, borders."""
    return (renderer._covers, renderer._cover_offsets, renderer._cover_shapes, renderer._opaque, renderer._borders)


def _homographies(renderer: PlanarRenderer, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Each layer's ``H(t)`` and ``H(t)^-1``, stacked (n, 3, 3).

    The inverses are those of :meth:`Motion.inverse_homography
    <tsmsim.scene.motion.Motion.inverse_homography>` (the same LAPACK
    inverse, bit for bit), taken in one call for all layers; a motion with
    its own inverse, or a singular one, is asked itself (which raises).
    """
    motions = [layer.motion for layer in renderer.scene.layers]
    forward = np.stack([motion.homography(t) for motion in motions])
    if all(type(motion).inverse_homography is Motion.inverse_homography for motion in motions):
        with np.errstate(all="ignore"):
            try:
                inverse = np.linalg.inv(forward)
            except np.linalg.LinAlgError:
                inverse = None
        if inverse is not None and np.all(np.isfinite(inverse)):
            return forward, inverse
    return forward, np.stack([motion.inverse_homography(t) for motion in motions])


_FRAMES_KEPT = 2
"""Times whose matrices and visibility a planar renderer keeps (:func:`_frame`): a velocity at
t and a displacement from t, as :func:`compute_ground_truth` asks them, share one."""


@dataclass(eq=False)
class _Frame:
    """A planar renderer's layers at one time: ``forward`` ``H(t)`` and ``inverse``
    ``H(t)^-1`` (n, 3, 3), and once asked, ``visibility``: the ``(layer, clear, hull)``
    of :func:`tsmsim.render.flow_kernels.visibility`."""

    forward: np.ndarray
    inverse: np.ndarray
    visibility: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None


def _frame(renderer: PlanarRenderer, t: float) -> _Frame:
    """The renderer's :class:`_Frame` at ``t`` (s), from its few latest or made now."""
    frames = renderer._frames
    frame = frames.get(t)
    if frame is None:
        frame = frames[t] = _Frame(*_homographies(renderer, t))
        while len(frames) > _FRAMES_KEPT:
            del frames[next(iter(frames))]  # the oldest
    return frame


def _visibility(renderer: PlanarRenderer, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`tsmsim.render.flow_kernels.visibility` of the renderer at ``t`` (s), made once per frame."""
    frame = _frame(renderer, t)
    if frame.visibility is None:
        h, w = renderer.shape
        layer, clear, hull = np.empty((h, w), np.int64), np.empty((h, w), bool), np.empty((h, 3), np.int64)
        _fk.visibility(layer, clear, hull, *_kernel_layers(renderer), frame.inverse, renderer.supersampling)
        frame.visibility = (layer, clear, hull)
    return frame.visibility


def visible_layer(renderer: PlanarRenderer, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Which layer each pixel shows at ``t``, and whether that is unambiguous.

    Returns ``(layer, clear)``: ``layer`` (H, W) int is the index (into
    ``scene.layers``) of the topmost layer that fully covers the pixel, -1 if
    none; ``clear`` (H, W) bool is False where a layer above it touches the
    pixel (an anti-aliased edge) or no layer covers it. Planar renderers only.
    """
    return _fk.fill_visibility(*_visibility(_planar(renderer, "visible_layer"), float(t)))


def _layer_velocity(motion, t: float, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Velocity (px/s) and depth sign of image ``points`` (..., 3) on one layer."""
    inv = motion.inverse_homography(t)
    q = points @ (motion.homography_derivative(t) @ inv).T  # d/dt of the image point, at scale 1
    vel = q[..., :2] - points[..., :2] * q[..., 2:3]
    return vel, (points @ inv[2]) > 0


def velocity_at(renderer: Renderer, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Instantaneous optical flow at ``t``: ``(velocity (H, W, 2) float32 px/s, mask (H, W) bool)``.

    The renderer's :meth:`~tsmsim.render.base.Renderer.velocity`.
    """
    return renderer.velocity(float(t))


def planar_velocity(renderer: PlanarRenderer, t: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`velocity_at` of a planar renderer: the top clear layer's ``dH/dt H^-1``."""
    h, w = renderer.shape
    hinv = _frame(renderer, t).inverse
    rate = np.stack([layer.motion.homography_derivative(t) @ inv for layer, inv in zip(renderer.scene.layers, hinv)])
    vel = np.empty((h, w, 2), np.float32)
    mask = np.empty((h, w), bool)
    _fk.velocity(vel, mask, *_visibility(renderer, t), hinv, rate)
    return vel, mask


def displacement_between(renderer: Renderer, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray]:
    """Displacement from ``t0`` to ``t1`` (px) of the point seen at each pixel at ``t0``.

    The renderer's :meth:`~tsmsim.render.base.Renderer.displacement`. For
    planar layers it is the exact composition of the warps: ``proj(H(t1)
    H(t0)^-1 p) - p``, valid where the pixel shows one layer unambiguously
    at ``t0``, the point is in front of the camera at both times, lands
    inside the frame at ``t1`` and is still the visible, unambiguous layer at
    its new pixel there. Returns ``(displacement (H, W, 2) float32, mask (H, W) bool)``.
    """
    return renderer.displacement(float(t0), float(t1))


def _warps(renderer: PlanarRenderer, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray]:
    """Each layer's ``H(t0)^-1`` and ``H(t1) H(t0)^-1``, stacked (n, 3, 3)."""
    inv0 = _frame(renderer, t0).inverse
    return inv0, np.stack([forward @ inv for forward, inv in zip(_frame(renderer, t1).forward, inv0)])


def planar_displacement(renderer: PlanarRenderer, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`displacement_between` of a planar renderer."""
    h, w = renderer.shape
    inv0, warp = _warps(renderer, t0, t1)
    disp = np.empty((h, w, 2), np.float32)
    mask = np.empty((h, w), bool)
    _fk.displacement(disp, mask, *_visibility(renderer, t0), *_visibility(renderer, t1), inv0, warp)
    return disp, mask


EDGE_SAMPLE_PERIOD = 0.001
"""Seconds between the visibility samples of :func:`event_flow_truth`."""

RENDER_INTERVAL_SAMPLES = 12
"""Speed samples over the window from which :func:`event_flow_truth` derives its default ``render_interval``."""


def event_window_interval(renderer: Renderer, t0: float, tau: float, dt: float, latest: np.ndarray | None,
                          render_interval: float | None) -> float:
    """Check the arguments of an event truth (:func:`event_flow_truth`, or a renderer's own) and resolve its
    ``render_interval`` (s): as given, or the longest gap the default sampling leaves in the window.

    Raises
    ------
    ValueError
        ``tau`` or ``dt`` not > 0, ``render_interval`` < 0, or ``latest`` not of the sensor's shape.
    """
    if not (tau > 0 and dt > 0):
        raise ValueError(f"tau and dt must be > 0 s, got tau={tau}, dt={dt}")
    if render_interval is None:
        from tsmsim.sensor.sampling import SamplingConfig, longest_step

        render_interval = longest_step(renderer.max_speed, t0 - tau, t0 + dt, SamplingConfig(),
                                       sample_period=(tau + dt) / (RENDER_INTERVAL_SAMPLES - 1))
    if not render_interval >= 0:
        raise ValueError(f"render_interval must be >= 0 s, got {render_interval!r}")
    h, w = renderer.shape
    if latest is not None and np.shape(latest) != (h, w):
        raise ValueError(f"latest must have the sensor shape {(h, w)}, got {np.shape(latest)}")
    return float(render_interval)


def event_flow_truth(renderer: Renderer, t0: float, tau: float, dt: float,
                     latest: np.ndarray | None = None, *,
                     render_interval: float | None = None) -> tuple[np.ndarray, np.ndarray]:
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
      (``render_interval`` is the longest gap between renders in seconds;
      by default the one the default :class:`~tsmsim.sensor.SamplingConfig`
      can leave in the window, :func:`tsmsim.sensor.longest_step` over
      :data:`RENDER_INTERVAL_SAMPLES` speed samples; pass the sampler's own
      for other settings);
    - without it, or where it is NaN: at any time of the window.

    Where the chosen layer is the one visible at ``t0`` the result is
    :func:`displacement_between`'s, mask included.

    Computed here for a :class:`~tsmsim.render.planar.PlanarRenderer` (it
    needs the layers, their coverage at any time and their motion models);
    another renderer that has its own ``event_flow_truth(t0, tau, dt, latest,
    render_interval=...)`` method is asked for it; any other raises a TypeError.

    Returns ``(displacement (H, W, 2) float32 px, mask (H, W) bool)``.
    """
    if not isinstance(renderer, PlanarRenderer) and hasattr(renderer, "event_flow_truth"):
        return renderer.event_flow_truth(t0, tau, dt, latest, render_interval=render_interval)
    renderer = _planar(renderer, "event_flow_truth")
    render_interval = event_window_interval(renderer, t0, tau, dt, latest, render_interval)
    h, w = renderer.shape
    t0, t1 = float(t0), float(t0 + dt)
    disp, mask = planar_displacement(renderer, t0, t1)
    layer0, clear0 = visible_layer(renderer, t0)
    n = int(np.ceil((tau + dt) / EDGE_SAMPLE_PERIOD)) + 1
    step = (tau + dt) / (n - 1)
    back = int(np.ceil(render_interval / step)) + 1 if latest is not None else 0
    times = t0 - tau + step * np.arange(-back, n)  # the window's samples, after `back` samples before it
    hinvs = np.stack([_homographies(renderer, float(t))[1] for t in times])
    # Each pixel's topmost touching layer over its samples first..last: the whole window, or
    # around its latest event, where it fired (there what was visible at t0 does not count).
    top = np.where(clear0, layer0, -1)
    first = np.full((h, w), back, np.int64)
    last = np.full((h, w), times.size - 1, np.int64)
    if latest is not None:
        fired = np.isfinite(latest)
        nearest = back + np.clip(np.rint((np.where(fired, latest, t0) - (t0 - tau)) / step), 0, n - 1).astype(np.int64)
        first[fired] = np.maximum(nearest[fired] - back, 0)
        last[fired] = np.minimum(nearest[fired] + 1, times.size - 1)
        top[fired] = -1
    _fk.topmost_touching(top, first, last, *_kernel_layers(renderer), hinvs, renderer.supersampling)
    _fk.sweep_displacement(disp, mask, top, layer0, clear0, *_warps(renderer, t0, t1))
    return disp, mask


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


SPEED_SAMPLES = 9
"""Points per side of the image grid on which a planar renderer's :func:`max_speed` looks."""


@functools.lru_cache(maxsize=8)
def _speed_grid(h: int, w: int, samples: int) -> np.ndarray:
    xs, ys = np.meshgrid(np.linspace(0, w - 1, samples), np.linspace(0, h - 1, samples))
    grid = np.stack([xs, ys, np.ones_like(xs)], axis=-1).reshape(-1, 3)
    grid.flags.writeable = False
    return grid


def max_speed(renderer: Renderer, t: float, samples: int | None = None) -> float:
    """Largest image speed (px/s) over the frame at ``t``: the renderer's
    :meth:`~tsmsim.render.base.Renderer.max_speed`.

    For a planar renderer: the largest speed of any layer over a grid of
    ``samples`` x ``samples`` image points, corners included
    (:data:`SPEED_SAMPLES` when None). For affine layers the speed is a
    convex function of the pixel, so its maximum over the frame is at a
    corner, which the grid includes; for planes seen in perspective the grid
    gives an estimate. ``samples`` applies to planar renderers only.
    """
    if samples is None:
        return float(renderer.max_speed(float(t)))
    return planar_max_speed(_planar(renderer, "max_speed with samples"), float(t), samples)


def planar_max_speed(renderer: PlanarRenderer, t: float, samples: int = SPEED_SAMPLES) -> float:
    """:func:`max_speed` of a planar renderer over a ``samples`` x ``samples`` grid."""
    pts = _speed_grid(*renderer.shape, samples)
    fastest = 0.0
    for layer in renderer.scene.layers:
        v, front = _layer_velocity(layer.motion, t, pts)
        if front.any():
            fastest = max(fastest, float(np.hypot(v[front, 0], v[front, 1]).max()))
    return fastest


def compute_ground_truth(renderer: Renderer, times, intervals) -> GroundTruth:
    """Velocity at each of ``times`` and displacement over each ``(t0, t1)`` of ``intervals``, from
    the renderer's :meth:`~tsmsim.render.base.Renderer.velocity` and
    :meth:`~tsmsim.render.base.Renderer.displacement`."""
    times = np.asarray(times, np.float64).reshape(-1)
    intervals = np.asarray(intervals, np.float64).reshape(-1, 2)
    h, w = renderer.shape
    vel = np.empty((times.size, h, w, 2), np.float32)
    vmask = np.empty((times.size, h, w), bool)
    disp = np.empty((intervals.shape[0], h, w, 2), np.float32)
    dmask = np.empty((intervals.shape[0], h, w), bool)
    for i in range(max(times.size, intervals.shape[0])):  # interleaved: a velocity at t, then the
        if i < times.size:                                  # displacement from t, share work
            vel[i], vmask[i] = renderer.velocity(float(times[i]))
        if i < intervals.shape[0]:
            disp[i], dmask[i] = renderer.displacement(float(intervals[i, 0]), float(intervals[i, 1]))
    return GroundTruth(times, vel, vmask, intervals, disp, dmask)
