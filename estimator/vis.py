"""Pictures of flow: the Middlebury colour wheel, its legend, and quiver plots.

:func:`flow_to_color` is the colour coding of Baker et al., "A database and
evaluation methodology for optical flow" (IJCV 92, 2011): the hue gives the
direction (on a 55-colour wheel red - yellow - green - cyan - blue - magenta),
the saturation the magnitude relative to ``max_magnitude`` (white is zero
flow), and flows longer than ``max_magnitude`` are drawn darker. Image
coordinates: x to the right, y down, so a flow with ``v > 0`` points down.
Masked pixels and pixels whose flow is not finite are black.

Matplotlib is imported only by :func:`quiver_plot`, with the Agg backend
(no display needed).
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["COLOR_WHEEL", "color_wheel_legend", "flow_to_color", "quiver_plot"]

_WHEEL_SEGMENTS = (15, 6, 4, 11, 13, 6)
"""Colours per segment of the wheel: red-yellow, yellow-green, green-cyan, cyan-blue, blue-magenta, magenta-red."""

SATURATED_DARKENING = 0.75
"""Flows longer than ``max_magnitude`` keep their hue at this brightness."""


def _ramp(n: int) -> np.ndarray:
    return np.floor(255 * np.arange(n) / n)


def _make_color_wheel() -> np.ndarray:
    ry, yg, gc, cb, bm, mr = _WHEEL_SEGMENTS
    wheel = np.zeros((sum(_WHEEL_SEGMENTS), 3))
    col = 0
    wheel[col:col + ry, 0] = 255
    wheel[col:col + ry, 1] = _ramp(ry)
    col += ry
    wheel[col:col + yg, 0] = 255 - _ramp(yg)
    wheel[col:col + yg, 1] = 255
    col += yg
    wheel[col:col + gc, 1] = 255
    wheel[col:col + gc, 2] = _ramp(gc)
    col += gc
    wheel[col:col + cb, 1] = 255 - _ramp(cb)
    wheel[col:col + cb, 2] = 255
    col += cb
    wheel[col:col + bm, 2] = 255
    wheel[col:col + bm, 0] = _ramp(bm)
    col += bm
    wheel[col:col + mr, 2] = 255 - _ramp(mr)
    wheel[col:col + mr, 0] = 255
    return wheel


COLOR_WHEEL = _make_color_wheel()
"""(55, 3) float64 RGB in [0, 255]: the Middlebury colour wheel."""


def _check_flow(flow: Any) -> np.ndarray:
    flow = np.asarray(flow, dtype=np.float64)
    if flow.ndim != 3 or flow.shape[2] != 2:
        raise ValueError(f"flow must have shape (H, W, 2), got {flow.shape}")
    return flow


def flow_to_color(flow: Any, max_magnitude: float | None = None, mask: Any = None) -> np.ndarray:
    """Colour-code a flow field.

    Parameters
    ----------
    flow : (H, W, 2) array_like
        Flow in any unit, ``[..., 0]`` along x (right), ``[..., 1]`` along y (down).
    max_magnitude : float, optional
        Magnitude drawn fully saturated, ``> 0``; default the largest finite
        magnitude in ``flow`` (1 if all are zero).
    mask : (H, W) bool, optional
        Pixels to draw; the others are black.

    Returns
    -------
    (H, W, 3) uint8
        RGB image; zero flow is white.
    """
    flow = _check_flow(flow)
    valid = np.isfinite(flow).all(axis=2)
    if mask is not None:
        mask = np.asarray(mask)
        if mask.shape != flow.shape[:2] or mask.dtype != bool:
            raise ValueError(f"mask must be a boolean array of shape {flow.shape[:2]}, got {mask.dtype} {mask.shape}")
        valid &= mask
    u = np.where(valid, flow[..., 0], 0.0)
    v = np.where(valid, flow[..., 1], 0.0)
    magnitude = np.hypot(u, v)
    if max_magnitude is None:
        largest = float(magnitude.max()) if magnitude.size else 0.0
        max_magnitude = largest if largest > 0 else 1.0
    if not (np.isfinite(max_magnitude) and max_magnitude > 0):
        raise ValueError(f"max_magnitude must be a finite number > 0, got {max_magnitude!r}")
    radius = magnitude / max_magnitude
    n_colors = COLOR_WHEEL.shape[0]
    angle = np.arctan2(-v, -u) / np.pi  # in [-1, 1]
    position = (angle + 1) / 2 * (n_colors - 1)
    k0 = np.floor(position).astype(np.int64)
    k1 = (k0 + 1) % n_colors
    frac = (position - k0)[..., None]
    color = ((1 - frac) * COLOR_WHEEL[k0] + frac * COLOR_WHEEL[k1]) / 255.0
    inside = (radius <= 1)[..., None]
    color = np.where(inside, 1 - radius[..., None] * (1 - color), color * SATURATED_DARKENING)
    image = np.floor(255 * color).astype(np.uint8)
    image[~valid] = 0
    return image


def color_wheel_legend(size: int) -> np.ndarray:
    """The colour code itself: a ``size`` x ``size`` RGB uint8 disc of flows up to magnitude 1.

    Pixel ``(y, x)`` shows the flow pointing from the centre to it (x right,
    y down), of magnitude 1 at the rim; outside the disc is white.
    """
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 1:
        raise ValueError(f"size must be an integer >= 1, got {size!r}")
    centre = (size - 1) / 2
    radius = max(centre, 0.5)
    ys, xs = np.mgrid[0:size, 0:size]
    flow = np.stack([(xs - centre) / radius, (ys - centre) / radius], axis=-1)
    inside = np.hypot(flow[..., 0], flow[..., 1]) <= 1
    image = flow_to_color(flow, max_magnitude=1.0)
    image[~inside] = 255
    return image


def quiver_plot(
    flow: Any, step: int, ax: Any = None, mask: Any = None, scale: float = 1.0,
    color: str = "k", background: bool = True, **quiver_options: Any,
) -> Any:
    """Arrows of a flow field, one every ``step`` pixels, over its colour coding.

    Parameters
    ----------
    flow : (H, W, 2) array_like
        Flow, ``[..., 0]`` along x (right), ``[..., 1]`` along y (down).
    step : int
        Spacing of the arrows in pixels, ``>= 1``.
    ax : matplotlib Axes, optional
        Where to draw; default a new Agg figure's axes.
    mask : (H, W) bool, optional
        Only pixels in it get an arrow (and colour).
    scale : float
        Arrows are ``scale`` times the flow, in pixels, ``> 0``.
    color : str
        Arrow colour.
    background : bool
        Draw :func:`flow_to_color` under the arrows.
    **quiver_options
        Passed to :meth:`matplotlib.axes.Axes.quiver`.

    Returns
    -------
    matplotlib Axes
    """
    flow = _check_flow(flow)
    if isinstance(step, bool) or not isinstance(step, (int, np.integer)) or step < 1:
        raise ValueError(f"step must be an integer >= 1 pixel, got {step!r}")
    if not (np.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be a finite number > 0, got {scale!r}")
    h, w = flow.shape[:2]
    if mask is None:
        mask = np.ones((h, w), bool)
    mask = np.asarray(mask)
    if mask.shape != (h, w) or mask.dtype != bool:
        raise ValueError(f"mask must be a boolean array of shape {(h, w)}, got {mask.dtype} {mask.shape}")
    if ax is None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        figure = Figure(figsize=(max(w, 1) / 50, max(h, 1) / 50))
        FigureCanvasAgg(figure)
        ax = figure.add_subplot(1, 1, 1)
    if background:
        ax.imshow(flow_to_color(flow, mask=mask), interpolation="nearest")
    ys, xs = np.mgrid[step // 2:h:step, step // 2:w:step]
    keep = mask[ys, xs] & np.isfinite(flow[ys, xs]).all(axis=-1)
    ax.quiver(
        xs[keep], ys[keep], flow[ys, xs, 0][keep], flow[ys, xs, 1][keep],
        angles="xy", scale_units="xy", scale=1.0 / scale, color=color, **quiver_options,
    )
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_aspect("equal")
    return ax
