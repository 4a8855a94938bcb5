"""Pictures of flow: the Middlebury colour wheel, its legend, and quiver plots.

:func:`flow_to_color` is the colour coding of Baker et al., "A database and
evaluation methodology for optical flow" (IJCV 92, 2011): the hue gives the
direction (on a 55-colour wheel red - yellow - green - cyan - blue - magenta),
the saturation the magnitude relative to ``max_magnitude`` (white is zero
flow), and flows longer than ``max_magnitude`` are drawn darker. Image
coordinates: x to the right, y down, so a flow with ``v > 0`` points down.
Pixels without data (outside the mask, or whose flow is not finite) are the
neutral grey :data:`NO_DATA_COLOR`, a colour the wheel never produces, so
that a flow a dense solver filled in from its neighbours is not mistaken
for a measured one. :func:`flow_image_with_legend` puts the colour wheel and
a note of both conventions beside the picture.

Matplotlib is imported only by :func:`quiver_plot`, with the Agg backend
(no display needed), and OpenCV only by :func:`flow_image_with_legend`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = [
    "COLOR_WHEEL", "INTENSITY_PERCENTILES", "LEGEND_NO_DATA_NOTE", "NO_DATA_COLOR", "color_wheel_legend",
    "flow_and_intensity_image", "flow_image_with_legend", "flow_to_color", "intensity_image", "quiver_plot",
]

_WHEEL_SEGMENTS = (15, 6, 4, 11, 13, 6)
"""Colours per segment of the wheel: red-yellow, yellow-green, green-cyan, cyan-blue, blue-magenta, magenta-red."""

SATURATED_DARKENING = 0.75
"""Flows longer than ``max_magnitude`` keep their hue at this brightness."""

NO_DATA_COLOR = (128, 128, 128)
"""RGB of pixels without data: neutral grey (every wheel colour has unequal channels, white aside)."""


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


def _with_data(flow: np.ndarray, mask: Any) -> np.ndarray:
    """(H, W) bool: pixels in ``mask`` (all if None) whose flow is finite."""
    valid = np.isfinite(flow).all(axis=2)
    if mask is None:
        return valid
    mask = np.asarray(mask)
    if mask.shape != flow.shape[:2] or mask.dtype != bool:
        raise ValueError(f"mask must be a boolean array of shape {flow.shape[:2]}, got {mask.dtype} {mask.shape}")
    return valid & mask


def _largest_magnitude(flow: np.ndarray, valid: np.ndarray) -> float:
    """The largest magnitude among the ``valid`` pixels; 1.0 if there is none or it is 0."""
    magnitude = np.hypot(flow[..., 0][valid], flow[..., 1][valid])
    largest = float(magnitude.max()) if magnitude.size else 0.0
    return largest if largest > 0 else 1.0


def flow_to_color(flow: Any, max_magnitude: float | None = None, mask: Any = None) -> np.ndarray:
    """Colour-code a flow field.

    Parameters
    ----------
    flow : (H, W, 2) array_like
        Flow in any unit, ``[..., 0]`` along x (right), ``[..., 1]`` along y (down).
    max_magnitude : float, optional
        Magnitude drawn fully saturated, ``> 0``, in the flow's unit; default
        the largest finite magnitude among the pixels with data (1 if all are zero).
    mask : (H, W) bool, optional
        Pixels with data (e.g. ``FlowEstimate.data_mask``); the others are
        drawn in :data:`NO_DATA_COLOR`, as are pixels whose flow is not finite.

    Returns
    -------
    (H, W, 3) uint8
        RGB image; zero flow is white, no data is grey.
    """
    flow = _check_flow(flow)
    valid = _with_data(flow, mask)
    if max_magnitude is None:
        max_magnitude = _largest_magnitude(flow, valid)
    if not (np.isfinite(max_magnitude) and max_magnitude > 0):
        raise ValueError(f"max_magnitude must be a finite number > 0, got {max_magnitude!r}")
    u = np.where(valid, flow[..., 0], 0.0)
    v = np.where(valid, flow[..., 1], 0.0)
    radius = np.hypot(u, v) / max_magnitude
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
    image[~valid] = NO_DATA_COLOR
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


LEGEND_NO_DATA_NOTE = "grey: no data"
"""The legend's note on :data:`NO_DATA_COLOR`, drawn beside a swatch of it."""

_LEGEND_FONT_SCALE = 0.4
_LEGEND_MARGIN = 4
"""Pixels around the wheel, around the text and between its lines."""

_LEGEND_MIN_WHEEL = 32
"""The legend's wheel is at least this many pixels across, however small the flow image."""


def flow_image_with_legend(
    flow: Any, mask: Any = None, *, max_magnitude: float | None = None, unit: str = "px/dt",
) -> np.ndarray:
    """The flow's colours with a legend beside them: the colour wheel, its scale and "grey: no data".

    Parameters
    ----------
    flow : (H, W, 2) array_like
        Flow, ``[..., 0]`` along x (right), ``[..., 1]`` along y (down).
    mask : (H, W) bool, optional
        Pixels with data (e.g. ``FlowEstimate.data_mask``); the others are
        grey (see :func:`flow_to_color`).
    max_magnitude : float, optional
        Magnitude at the wheel's rim, ``> 0``; default the largest among the pixels with data.
    unit : str
        Unit of the flow, written after the rim's magnitude (default px per
        dt, the estimator's).

    Returns
    -------
    (H', W + L, 3) uint8
        RGB. Left: :func:`flow_to_color` of ``flow`` (``H' = H`` unless the
        legend needs more rows, which are then white). Right: a white panel
        ``L = max(H // 3, text width)`` px wide with :func:`color_wheel_legend`
        (at least 32 px across),
        the line ``"rim: <max_magnitude> <unit>"`` and a grey swatch followed
        by :data:`LEGEND_NO_DATA_NOTE`.
    """
    import cv2

    flow = _check_flow(flow)
    valid = _with_data(flow, mask)
    if max_magnitude is None:
        max_magnitude = _largest_magnitude(flow, valid)
    colours = flow_to_color(flow, max_magnitude, valid)
    font = cv2.FONT_HERSHEY_SIMPLEX
    lines = [f"rim: {max_magnitude:.3g} {unit}", LEGEND_NO_DATA_NOTE]
    sizes = [cv2.getTextSize(text, font, _LEGEND_FONT_SCALE, 1) for text in lines]
    m = _LEGEND_MARGIN
    line_height = max(height + baseline for (_, height), baseline in sizes) + m
    swatch = line_height - m
    width = max(colours.shape[0] // 3, max(w for (w, _), _ in sizes) + swatch + 3 * m)
    h, w = colours.shape[:2]
    wheel = max(_LEGEND_MIN_WHEEL, min(width, h - len(lines) * line_height) - 2 * m)
    image = np.full((max(h, wheel + 2 * m + len(lines) * line_height), w + width, 3), 255, np.uint8)
    image[:h, :w] = colours
    image[m:m + wheel, w + m:w + m + wheel] = color_wheel_legend(wheel)
    for k, (text, ((_, text_height), descent)) in enumerate(zip(lines, sizes)):
        top = wheel + 2 * m + k * line_height
        x = w + m
        if text == LEGEND_NO_DATA_NOTE:
            image[top:top + swatch, x:x + swatch] = NO_DATA_COLOR
            x += swatch + m
        cv2.putText(image, text, (x, top + text_height), font, _LEGEND_FONT_SCALE, (0, 0, 0), 1, cv2.LINE_AA)
    return image


INTENSITY_PERCENTILES = (1.0, 99.0)
"""Percentiles of the log intensity mapped to black and white by :func:`intensity_image`."""


def intensity_image(log_intensity: Any) -> np.ndarray:
    """A log-intensity image as grey levels, from its 1st (black) to its 99th percentile (white).

    Parameters
    ----------
    log_intensity : (H, W) array_like of float
        Log intensity (any offset; e.g. ``FlowEstimate.intensity``). NaNs are black.

    Returns
    -------
    (H, W, 3) uint8
        RGB grey.
    """
    image = np.asarray(log_intensity, dtype=np.float64)
    if image.ndim != 2:
        raise ValueError(f"log intensity must be an (H, W) array, got shape {image.shape}")
    finite = np.isfinite(image)
    if finite.any():
        low, high = np.percentile(image[finite], INTENSITY_PERCENTILES)
    else:
        low = high = 0.0
    scaled = (image - low) / (high - low) if high > low else np.zeros_like(image)
    grey = np.round(255 * np.clip(np.nan_to_num(scaled, nan=0.0), 0.0, 1.0)).astype(np.uint8)
    return np.repeat(grey[..., None], 3, axis=2)


def flow_and_intensity_image(flow: Any, log_intensity: Any, mask: Any = None, **options: Any) -> np.ndarray:
    """:func:`flow_image_with_legend` with :func:`intensity_image` to its right, a 4 px white gap between.

    Parameters
    ----------
    flow : (H, W, 2) array_like
        Flow in px per dt.
    log_intensity : (H, W) array_like of float
        The method's log intensity (same H, W).
    mask : (H, W) bool, optional
        Pixels with data, as :func:`flow_image_with_legend` takes it.
    **options
        Passed to :func:`flow_image_with_legend`.

    Returns
    -------
    (H', W + L + 4 + W, 3) uint8
    """
    left = flow_image_with_legend(flow, mask, **options)
    right = intensity_image(log_intensity)
    if right.shape[:2] != np.shape(flow)[:2]:
        raise ValueError(f"log intensity of shape {right.shape[:2]} does not match the flow's {np.shape(flow)[:2]}")
    height = max(left.shape[0], right.shape[0])
    image = np.full((height, left.shape[1] + 4 + right.shape[1], 3), 255, np.uint8)
    image[:left.shape[0], :left.shape[1]] = left
    image[:right.shape[0], left.shape[1] + 4:] = right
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
