"""Analytic events of sharp-edged patterns in pure translation, for the dense-solver tests.

A pattern with intensity ``I(q)`` translates at velocity ``v`` (px/s): pixel
centre ``(x, y)`` sees ``I((x, y) - v t)``. The pattern is piecewise constant
with edges on the lines ``q_x = b`` (``b`` in ``x_edges``) and ``q_y = b``,
so pixel ``x`` sees an edge at the exact times ``t = (x - b) / v_x``. At
each such time the pixel fires one event if its intensity rises (+1) or
falls (-1); a sharp edge crosses all threshold levels at once, so the events
of one pixel at one time are one event here (a time surface keeps only the
latest). The ground-truth flow is ``v * dt`` pixels per ``dt`` everywhere.
:func:`pattern_frame` renders the same pattern as an image, for frame-based
flow in ``benchmarks/bench_dense.py``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from estimator.representation import EventArrays

_PARITY_PROBE = 1e-9
"""Seconds before and after a crossing at which the intensity is compared."""


@dataclass(frozen=True)
class Pattern:
    """Piecewise-constant ``intensity(qx, qy)`` with edges on ``q_x = b`` (``b`` in ``x_edges``) or ``q_y = b``."""

    intensity: Callable[[np.ndarray, np.ndarray], np.ndarray]
    x_edges: np.ndarray
    y_edges: np.ndarray


def checkerboard(square: float, reach: float) -> Pattern:
    """Squares of ``square`` px, 0 and 1, edges covering ``[-reach, reach]``."""
    k = np.arange(-np.ceil(reach / square) - 1, np.ceil(reach / square) + 2)

    def intensity(qx, qy):
        return (np.floor(qx / square) + np.floor(qy / square)) % 2

    return Pattern(intensity, k * square, k * square)


def rectangle(corner, size) -> Pattern:
    """A bright rectangle (``corner`` (x, y), ``size`` (w, h)) on a dark ground."""
    x0, y0 = corner
    x1, y1 = x0 + size[0], y0 + size[1]

    def intensity(qx, qy):
        return ((qx >= x0) & (qx < x1) & (qy >= y0) & (qy < y1)).astype(float)

    return Pattern(intensity, np.array([x0, x1], float), np.array([y0, y1], float))


def textured_rectangle(corner, size, square: float) -> Pattern:
    """A rectangle filled with a checkerboard (intensities 1 and 2) on a dark (0) ground."""
    board = checkerboard(square, max(abs(corner[0]) + size[0], abs(corner[1]) + size[1]))
    frame = rectangle(corner, size)

    def intensity(qx, qy):
        return frame.intensity(qx, qy) * (1 + board.intensity(qx, qy))

    keep_x = (board.x_edges > corner[0]) & (board.x_edges < corner[0] + size[0])
    keep_y = (board.y_edges > corner[1]) & (board.y_edges < corner[1] + size[1])
    return Pattern(
        intensity, np.concatenate([frame.x_edges, board.x_edges[keep_x]]),
        np.concatenate([frame.y_edges, board.y_edges[keep_y]]),
    )


def pattern_frame(pattern: Pattern, shape, velocity, t: float) -> np.ndarray:
    """The intensity image (H, W) at time ``t``, sampled at pixel centres."""
    ys, xs = np.mgrid[0:shape[0], 0:shape[1]].astype(float)
    return pattern.intensity(xs - velocity[0] * t, ys - velocity[1] * t).astype(float)


def pattern_events(pattern: Pattern, shape, velocity, t_start, t_end) -> EventArrays:
    """Events of ``pattern`` translating at ``velocity`` px/s, with ``t_start < t <= t_end``."""
    h, w = shape
    vx, vy = velocity
    ys, xs = np.mgrid[0:h, 0:w]
    xs = xs.reshape(-1, 1).astype(float)
    ys = ys.reshape(-1, 1).astype(float)
    columns = []
    if vx != 0 and len(pattern.x_edges):
        columns.append((xs - pattern.x_edges[None, :]) / vx)
    if vy != 0 and len(pattern.y_edges):
        columns.append((ys - pattern.y_edges[None, :]) / vy)
    if not columns:
        return EventArrays(*(np.empty(0, d) for d in (np.int64, np.int64, float, np.int8)))
    times = np.concatenate(columns, axis=1)
    pixel = np.broadcast_to(np.arange(h * w)[:, None], times.shape)
    keep = (times > t_start) & (times <= t_end)
    times, pixel = times[keep], pixel[keep]
    px, py = xs[pixel, 0], ys[pixel, 0]
    before = pattern.intensity(px - vx * (times - _PARITY_PROBE), py - vy * (times - _PARITY_PROBE))
    after = pattern.intensity(px - vx * (times + _PARITY_PROBE), py - vy * (times + _PARITY_PROBE))
    fired = before != after
    times, pixel, polarity = times[fired], pixel[fired], np.where(after[fired] > before[fired], 1, -1)
    order = np.argsort(times, kind="stable")
    return EventArrays(
        (pixel[order] % w).astype(np.int64), (pixel[order] // w).astype(np.int64),
        times[order], polarity[order].astype(np.int8),
    )


def checkerboard_events(shape, velocity, t_start, t_end, square=8.0) -> EventArrays:
    """Events of a checkerboard of ``square``-pixel squares translating at ``velocity`` px/s."""
    reach = max(abs(velocity[0]), abs(velocity[1])) * max(abs(t_start), abs(t_end)) + max(shape)
    return pattern_events(checkerboard(square, reach), shape, velocity, t_start, t_end)


def rectangle_events(shape, velocity, t_start, t_end, corner, size) -> EventArrays:
    """Events of a bright rectangle (``corner`` (x, y) at t = 0, ``size`` (w, h)) on a dark ground."""
    return pattern_events(rectangle(corner, size), shape, velocity, t_start, t_end)
