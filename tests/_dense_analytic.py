"""Analytic events of sharp-edged patterns in pure translation, for the dense-solver tests.

A pattern with intensity ``I(q)`` translates at velocity ``v`` (px/s): pixel
centre ``(x, y)`` sees ``I((x, y) - v t)``. The pattern is piecewise constant
with edges on the lines ``q_x = b`` (``b`` in ``x_edges``) and ``q_y = b``,
so pixel ``x`` sees an edge at the exact times ``t = (x - b) / v_x``. At
each such time the pixel fires one event if its intensity rises (+1) or
falls (-1); a sharp edge crosses all threshold levels at once, so the events
of one pixel at one time are one event here (a time surface keeps only the
latest). The ground-truth flow is ``v * dt`` pixels per ``dt`` everywhere.
"""

from __future__ import annotations

import numpy as np

from estimator.representation import EventArrays

_PARITY_PROBE = 1e-9
"""Seconds before and after a crossing at which the intensity is compared."""


def _checkerboard(square: float):
    def intensity(qx, qy):
        return (np.floor(qx / square) + np.floor(qy / square)) % 2

    return intensity


def _rectangle(x0: float, y0: float, x1: float, y1: float):
    def intensity(qx, qy):
        return ((qx >= x0) & (qx < x1) & (qy >= y0) & (qy < y1)).astype(float)

    return intensity


def _events(shape, velocity, t_start, t_end, intensity, x_edges, y_edges) -> EventArrays:
    h, w = shape
    vx, vy = velocity
    ys, xs = np.mgrid[0:h, 0:w]
    xs = xs.reshape(-1, 1).astype(float)
    ys = ys.reshape(-1, 1).astype(float)
    columns = []
    if vx != 0 and len(x_edges):
        columns.append((xs - np.asarray(x_edges, float)[None, :]) / vx)
    if vy != 0 and len(y_edges):
        columns.append((ys - np.asarray(y_edges, float)[None, :]) / vy)
    if not columns:
        return EventArrays(*(np.empty(0, d) for d in (np.int64, np.int64, float, np.int8)))
    times = np.concatenate(columns, axis=1)
    pixel = np.broadcast_to(np.arange(h * w)[:, None], times.shape)
    keep = (times > t_start) & (times <= t_end)
    times, pixel = times[keep], pixel[keep]
    px, py = xs[pixel, 0], ys[pixel, 0]
    before = intensity(px - vx * (times - _PARITY_PROBE), py - vy * (times - _PARITY_PROBE))
    after = intensity(px - vx * (times + _PARITY_PROBE), py - vy * (times + _PARITY_PROBE))
    fired = before != after
    times, pixel, polarity = times[fired], pixel[fired], np.where(after[fired] > before[fired], 1, -1)
    order = np.argsort(times, kind="stable")
    return EventArrays(
        (pixel[order] % w).astype(np.int64), (pixel[order] // w).astype(np.int64),
        times[order], polarity[order].astype(np.int8),
    )


def checkerboard_events(shape, velocity, t_start, t_end, square=8.0) -> EventArrays:
    """Events of a checkerboard of ``square``-pixel squares translating at ``velocity`` px/s."""
    h, w = shape
    reach = max(abs(velocity[0]), abs(velocity[1])) * max(abs(t_start), abs(t_end)) + max(h, w)
    k = np.arange(-np.ceil(reach / square) - 1, np.ceil(reach / square) + 2)
    return _events(shape, velocity, t_start, t_end, _checkerboard(square), k * square, k * square)


def rectangle_events(shape, velocity, t_start, t_end, corner, size) -> EventArrays:
    """Events of a bright rectangle (``corner`` (x, y) at t = 0, ``size`` (w, h)) on a dark ground."""
    x0, y0 = corner
    x1, y1 = x0 + size[0], y0 + size[1]
    return _events(shape, velocity, t_start, t_end, _rectangle(x0, y0, x1, y1), [x0, x1], [y0, y1])
