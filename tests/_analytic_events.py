"""Events of sharp patterns translating at constant velocity, with exact timestamps.

A pixel samples the scene at its centre ``(x, y)`` (integers). A bright
pattern on a dark background moves by ``velocity * t`` px; a pixel fires one
event each time its centre enters (+1) or leaves (-1) the bright set, at the
exact crossing time. No thresholds, no noise: the time-surface identity
``S'_p(x + u) = S_p(x)`` holds exactly for integer ``u = velocity * dt``.
"""

from __future__ import annotations

import numpy as np

from estimator.representation import EventArrays


def _crossings(coord: np.ndarray, edges: np.ndarray, speed: float, t_start: float, t_end: float):
    """Times in ``(t_start, t_end]`` when ``coord - speed * t`` passes each edge position, per pixel."""
    if speed == 0:
        return np.empty((coord.size, 0))
    times = (coord[:, None] - edges[None, :]) / speed
    return np.where((times > t_start) & (times <= t_end), times, np.nan)


def _sorted(x, y, t, p) -> EventArrays:
    order = np.argsort(np.asarray(t, dtype=np.float64), kind="stable")
    return EventArrays(
        np.asarray(x, dtype=np.int64)[order], np.asarray(y, dtype=np.int64)[order],
        np.asarray(t, dtype=np.float64)[order], np.asarray(p, dtype=np.int8)[order],
    )


def _events_from_toggles(xs, ys, times, start_bright) -> EventArrays:
    """Each pixel toggles brightness at its crossing times; simultaneous toggles cancel."""
    out_x, out_y, out_t, out_p = [], [], [], []
    for x, y, row, bright in zip(xs, ys, times, start_bright):
        unique, counts = np.unique(row[np.isfinite(row)], return_counts=True)
        for t in unique[counts % 2 == 1]:
            bright = not bright
            out_x.append(x), out_y.append(y), out_t.append(t), out_p.append(1 if bright else -1)
    return _sorted(out_x, out_y, out_t, out_p)


def _inside_interval(coord: np.ndarray, lo: float, hi: float, speed: float):
    """Times when ``lo + speed t <= coord < hi + speed t``, as ``[enter, leave)`` per pixel."""
    if speed == 0:
        inside = (lo <= coord) & (coord < hi)
        return np.where(inside, -np.inf, np.inf), np.where(inside, np.inf, -np.inf)
    a, b = (coord - hi) / speed, (coord - lo) / speed
    return np.minimum(a, b), np.maximum(a, b)


def translating_rectangle(
    shape: tuple[int, int], corners: tuple[float, float, float, float],
    velocity: tuple[float, float], t_start: float, t_end: float, t_corners: float = 0.0,
) -> EventArrays:
    """Events of a bright rectangle ``[x0, x1) x [y0, y1)`` at ``t_corners``, moving at ``velocity`` px/s.

    Each pixel centre is inside during one interval: +1 when it enters, -1
    when it leaves. Events with ``t_start < t <= t_end``, sorted by time.
    """
    h, w = shape
    x0, y0, x1, y1 = corners
    yy, xx = np.mgrid[0:h, 0:w]
    xs, ys = xx.ravel(), yy.ravel()
    enter_x, leave_x = _inside_interval(xs.astype(np.float64), x0, x1, velocity[0])
    enter_y, leave_y = _inside_interval(ys.astype(np.float64), y0, y1, velocity[1])
    enter = np.maximum(enter_x, enter_y) + t_corners
    leave = np.minimum(leave_x, leave_y) + t_corners
    ever = enter < leave
    out = [], [], [], []
    for times, polarity in ((enter, 1), (leave, -1)):
        keep = ever & (times > t_start) & (times <= t_end)
        for acc, values in zip(out, (xs[keep], ys[keep], times[keep], np.full(keep.sum(), polarity))):
            acc.extend(values)
    return _sorted(*out)


def translating_checkerboard(
    shape: tuple[int, int], square: float, velocity: tuple[float, float], t_start: float, t_end: float,
    offset: tuple[float, float] = (0.25, 0.25),
) -> EventArrays:
    """Events of a checkerboard of ``square`` px squares moving at ``velocity`` px/s.

    The pattern at time t is bright where ``floor((x - ox - vx t)/square) +
    floor((y - oy - vy t)/square)`` is even. Events with ``t_start < t <= t_end``,
    sorted by time.
    """
    h, w = shape
    vx, vy = velocity
    ox, oy = offset
    yy, xx = np.mgrid[0:h, 0:w]
    xs, ys = xx.ravel().astype(np.float64), yy.ravel().astype(np.float64)
    reach = abs(vx) * max(abs(t_start), abs(t_end)) + abs(vy) * max(abs(t_start), abs(t_end)) + w + h
    edges = square * np.arange(-np.ceil(reach / square) - 1, np.ceil(reach / square) + 2)
    times = np.concatenate(
        [_crossings(xs - ox, edges, vx, t_start, t_end), _crossings(ys - oy, edges, vy, t_start, t_end)], axis=1,
    )
    parity = np.floor((xs - ox - vx * t_start) / square) + np.floor((ys - oy - vy * t_start) / square)
    return _events_from_toggles(xx.ravel(), yy.ravel(), times, parity % 2 == 0)
