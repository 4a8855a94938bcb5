"""Exact events of sharp patterns in pure translation, with no pixel model in between.

A :class:`SharpPattern` is a piecewise-constant intensity ``I(q)`` whose
edges lie on the lines ``q_x = b`` (``b`` in ``x_edges``) and ``q_y = b``
(``b`` in ``y_edges``), in px. Translating at velocity ``v`` (px/s) it sits
at its own coordinates at ``t_pattern`` (s), so pixel centre ``(x, y)``
(integers) sees ``I((x, y) - v (t - t_pattern))`` and meets the edge ``b``
of the x axis at the exact time ``t = (x - b) / v_x + t_pattern``.

At each distinct time at which a pixel meets one or more edges it fires one
event if its intensity is higher afterwards (+1) or lower (-1), none if it is
the same (a checkerboard's corner passing through the pixel centre). A sharp
edge crosses every threshold level at once, and a time surface keeps only
the latest event of a pixel, so one event per pixel and crossing time is
what a noise-free sensor with any threshold gives a time surface. The
time-surface identity ``S'_p(x + u) = S_p(x)`` then holds exactly for an
integer displacement ``u = v * dt``, and the ground-truth flow is ``v * dt``
px per ``dt`` everywhere.

Events are returned as :class:`estimator.representation.EventArrays` (int64
``x, y``, float64 ``t`` in seconds, int8 ``p``), sorted by time, ties by
pixel in row-major order: the estimator's input, with no sensor size
attached and no bound on the pixels. Wrap them in
``tsmsim.events.Events(*arrays, width=W, height=H)`` for a container.
:func:`pattern_frame` renders the same pattern as an image, for frame-based
methods.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from estimator.representation import EventArrays

__all__ = [
    "STATE_PROBE",
    "SharpPattern",
    "bars",
    "checkerboard",
    "checkerboard_events",
    "line_segment",
    "pattern_events",
    "pattern_frame",
    "rectangle",
    "rectangle_events",
    "step_edge",
    "textured_rectangle",
]

STATE_PROBE = 1e-9
"""Seconds before and after a crossing at which a pixel's intensity is read, or less: halfway to the
pixel's neighbouring crossing where that is nearer (near-simultaneous crossings make one change)."""


@dataclass(frozen=True)
class SharpPattern:
    """A piecewise-constant intensity with axis-aligned edges.

    Attributes
    ----------
    intensity : callable
        ``intensity(qx, qy) -> array``: the intensity (any unit) at pattern
        coordinates ``qx, qy`` (px, arrays of one shape), constant between
        consecutive edges.
    x_edges, y_edges : (K,) float64
        Positions (px) of the edges on the x and the y axis. They must hold
        every edge that passes a pixel in the times asked for.
    """

    intensity: Callable[[np.ndarray, np.ndarray], np.ndarray]
    x_edges: np.ndarray
    y_edges: np.ndarray


def checkerboard(square: float, reach: float, offset: tuple[float, float] = (0.0, 0.0)) -> SharpPattern:
    """Squares of ``square`` px, intensities 0 and 1, edges listed over ``[-reach, reach]`` px.

    The square ``[ox, ox + square) x [oy, oy + square)`` (``offset = (ox, oy)``, px) is dark.
    """
    ox, oy = offset
    k = np.arange(-np.ceil(reach / square) - 1, np.ceil(reach / square) + 2)

    def intensity(qx, qy):
        return (np.floor((qx - ox) / square) + np.floor((qy - oy) / square)) % 2

    return SharpPattern(intensity, ox + k * square, oy + k * square)


def rectangle(corner: tuple[float, float], size: tuple[float, float]) -> SharpPattern:
    """A bright (1) rectangle ``[x0, x0 + w) x [y0, y0 + h)`` on a dark (0) ground.

    ``corner`` is ``(x0, y0)`` and ``size`` is ``(w, h)``, px.
    """
    x0, y0 = corner
    x1, y1 = x0 + size[0], y0 + size[1]

    def intensity(qx, qy):
        return ((qx >= x0) & (qx < x1) & (qy >= y0) & (qy < y1)).astype(float)

    return SharpPattern(intensity, np.array([x0, x1], float), np.array([y0, y1], float))


def line_segment(start: tuple[float, float], length: float, thickness: float = 1.0,
                 vertical: bool = False) -> SharpPattern:
    """A bright (1) axis-aligned segment from ``start`` (x, y), ``length`` px long, ``thickness`` px thick.

    Horizontal (along x) unless ``vertical``: a thin :func:`rectangle`.
    """
    return rectangle(start, (thickness, length) if vertical else (length, thickness))


def textured_rectangle(corner: tuple[float, float], size: tuple[float, float], square: float) -> SharpPattern:
    """A :func:`rectangle` filled with a checkerboard of ``square`` px (intensities 1 and 2) on a dark (0) ground."""
    board = checkerboard(square, max(abs(corner[0]) + size[0], abs(corner[1]) + size[1]))
    frame = rectangle(corner, size)

    def intensity(qx, qy):
        return frame.intensity(qx, qy) * (1 + board.intensity(qx, qy))

    keep_x = (board.x_edges > corner[0]) & (board.x_edges < corner[0] + size[0])
    keep_y = (board.y_edges > corner[1]) & (board.y_edges < corner[1] + size[1])
    return SharpPattern(
        intensity, np.concatenate([frame.x_edges, board.x_edges[keep_x]]),
        np.concatenate([frame.y_edges, board.y_edges[keep_y]]),
    )


def bars(period: float, reach: float, duty: float = 0.5, offset: float = 0.0, vertical: bool = True) -> SharpPattern:
    """Bright (1) bars ``duty * period`` px wide every ``period`` px on a dark (0) ground.

    Vertical bars (edges on the x axis) unless not ``vertical``; a bar starts at ``offset`` px;
    edges are listed over ``[-reach, reach]`` px.
    """
    if not (period > 0 and 0 < duty < 1):
        raise ValueError(f"bars need period > 0 px and 0 < duty < 1, got period={period!r}, duty={duty!r}")
    k = np.arange(-np.ceil(reach / period) - 1, np.ceil(reach / period) + 2)
    edges = np.sort(np.concatenate([offset + k * period, offset + (k + duty) * period]))

    def intensity(qx, qy):
        phase = ((qx if vertical else qy) - offset) / period
        return ((phase - np.floor(phase)) < duty).astype(float)

    return SharpPattern(intensity, *((edges, np.empty(0)) if vertical else (np.empty(0), edges)))


def step_edge(position: float, vertical: bool = True) -> SharpPattern:
    """Dark (0) before ``position`` px, bright (1) from it on: along x if ``vertical`` (a vertical edge), else y."""
    def intensity(qx, qy):
        return ((qx if vertical else qy) >= position).astype(float)

    edge = np.array([position], float)
    return SharpPattern(intensity, *((edge, np.empty(0)) if vertical else (np.empty(0), edge)))


def pattern_frame(pattern: SharpPattern, shape: tuple[int, int], velocity: tuple[float, float], t: float,
                  t_pattern: float = 0.0) -> np.ndarray:
    """The intensity image of ``pattern`` at time ``t`` (s), sampled at pixel centres.

    Parameters
    ----------
    pattern : SharpPattern
    shape : (int, int)
        ``(H, W)`` in px.
    velocity : (float, float)
        ``(vx, vy)`` in px/s.
    t, t_pattern : float
        Seconds; the pattern is at its own coordinates at ``t_pattern``.

    Returns
    -------
    (H, W) float64
    """
    ys, xs = np.mgrid[0:shape[0], 0:shape[1]].astype(float)
    return pattern.intensity(xs - velocity[0] * (t - t_pattern), ys - velocity[1] * (t - t_pattern)).astype(float)


def _axis_crossings(coords: np.ndarray, edges: np.ndarray, speed: float, t_pattern: float,
                    t_start: float, t_end: float) -> tuple[np.ndarray, np.ndarray]:
    """``(coordinate index, time)`` of each edge crossing of each coordinate in ``(t_start, t_end]``."""
    if speed == 0 or edges.size == 0:
        return np.empty(0, np.int64), np.empty(0)
    times = (coords[:, None] - edges[None, :]) / speed + t_pattern
    index, column = np.nonzero((times > t_start) & (times <= t_end))
    return index, times[index, column]


def _crossings(pattern: SharpPattern, shape: tuple[int, int], velocity: tuple[float, float], t_pattern: float,
               t_start: float, t_end: float) -> tuple[np.ndarray, np.ndarray]:
    """``(pixel, time)`` of every distinct edge crossing in ``(t_start, t_end]``, sorted by pixel then time."""
    h, w = shape
    column, tx = _axis_crossings(np.arange(w, dtype=float), pattern.x_edges, velocity[0], t_pattern, t_start, t_end)
    row, ty = _axis_crossings(np.arange(h, dtype=float), pattern.y_edges, velocity[1], t_pattern, t_start, t_end)
    rows = np.arange(h)
    pixel = np.concatenate([(rows[None, :] * w + column[:, None]).ravel(), (row[:, None] * w + np.arange(w)).ravel()])
    times = np.concatenate([np.repeat(tx, h), np.repeat(ty, w)])
    order = np.lexsort((times, pixel))
    pixel, times = pixel[order], times[order]
    distinct = np.ones(pixel.size, bool)
    distinct[1:] = (pixel[1:] != pixel[:-1]) | (times[1:] != times[:-1])
    return pixel[distinct], times[distinct]


def _probe_times(pixel: np.ndarray, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Times just before and just after each crossing at which the pixel's intensity is read (see
    :data:`STATE_PROBE`); ``pixel, times`` sorted by pixel then time, distinct."""
    same_pixel = pixel[1:] == pixel[:-1]
    before, after = times - STATE_PROBE, times + STATE_PROBE
    before[1:] = np.where(same_pixel, np.maximum(before[1:], (times[:-1] + times[1:]) / 2), before[1:])
    after[:-1] = np.where(same_pixel, np.minimum(after[:-1], (times[:-1] + times[1:]) / 2), after[:-1])
    return before, after


def pattern_events(pattern: SharpPattern, shape: tuple[int, int], velocity: tuple[float, float],
                   t_start: float, t_end: float, t_pattern: float = 0.0) -> EventArrays:
    """Events of ``pattern`` translating at ``velocity``, with ``t_start < t <= t_end``.

    Parameters
    ----------
    pattern : SharpPattern
        Its edges must cover every edge that passes a pixel in the interval.
    shape : (int, int)
        ``(H, W)`` of the sensor, px.
    velocity : (float, float)
        ``(vx, vy)`` in px/s.
    t_start, t_end : float
        The interval ``(t_start, t_end]`` in seconds.
    t_pattern : float
        Seconds at which the pattern is at its own coordinates.

    Returns
    -------
    EventArrays
        One event per pixel and crossing time where the intensity changes
        (see the module notes), sorted by time, ties by pixel (row-major).
    """
    h, w = shape
    vx, vy = velocity
    pixel, times = _crossings(pattern, shape, velocity, t_pattern, t_start, t_end)
    before, after = _probe_times(pixel, times)
    px, py = (pixel % w).astype(float), (pixel // w).astype(float)

    def seen(t):
        return pattern.intensity(px - vx * (t - t_pattern), py - vy * (t - t_pattern))

    before, after = seen(before), seen(after)
    fired = before != after
    pixel, times = pixel[fired], times[fired]
    polarity = np.where(after[fired] > before[fired], 1, -1).astype(np.int8)
    order = np.lexsort((pixel, times))
    return EventArrays((pixel[order] % w).astype(np.int64), (pixel[order] // w).astype(np.int64),
                       times[order], polarity[order])


def checkerboard_events(shape: tuple[int, int], velocity: tuple[float, float], t_start: float, t_end: float,
                        square: float = 8.0, offset: tuple[float, float] = (0.0, 0.0)) -> EventArrays:
    """Events of a :func:`checkerboard` of ``square`` px squares translating at ``velocity`` px/s.

    The board is at its own coordinates (``offset``, px) at ``t = 0``; events with
    ``t_start < t <= t_end`` (s), as :func:`pattern_events` gives them.
    """
    reach = (max(abs(velocity[0]), abs(velocity[1])) * max(abs(t_start), abs(t_end)) + max(shape)
             + max(abs(offset[0]), abs(offset[1])))
    return pattern_events(checkerboard(square, reach, offset), shape, velocity, t_start, t_end)


def rectangle_events(shape: tuple[int, int], velocity: tuple[float, float], t_start: float, t_end: float,
                     corner: tuple[float, float], size: tuple[float, float], t_pattern: float = 0.0) -> EventArrays:
    """Events of a bright :func:`rectangle` on a dark ground.

    ``corner`` (x, y) at ``t_pattern`` s and ``size`` (w, h) are in px, ``velocity`` in px/s;
    events with ``t_start < t <= t_end`` (s), as :func:`pattern_events` gives them: each pixel
    the rectangle passes fires +1 when its centre enters and -1 when it leaves.
    """
    return pattern_events(rectangle(corner, size), shape, velocity, t_start, t_end, t_pattern)
