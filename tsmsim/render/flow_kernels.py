"""numba kernels of the planar ground truth: visibility, velocity, displacement, edge sweeps.

The kernels work on the layers of one :class:`~tsmsim.render.planar.PlanarRenderer`,
passed as its kernel tables (see ``PlanarRenderer.__init__``): ``covers``, every
layer's coverage texture (its alpha, or ones of the texture's size) raveled
into one float32 array, with ``offsets`` (n,) int64 and ``shapes`` (n, 2) int64
saying where each starts and its ``(height, width)``; ``opaque`` (n,) bool
(no alpha) and ``borders`` (n,) int64 border codes; and the 3x3 matrices of
each layer at the times asked, stacked ``(n, 3, 3)`` float64.
:func:`visibility` says what each pixel shows at one time; :func:`velocity`
and :func:`displacement` turn one (two) of those into flow maps;
:func:`topmost_touching` and :func:`sweep_displacement` serve
:func:`tsmsim.groundtruth.event_flow_truth`.

Rows are independent: the three per-map kernels run them on the calling
thread by default, or spread blocks of them over numba's threads
(:data:`THREADS`), with the same maps bit for bit.

A layer's coverage of a pixel is the arithmetic of
:func:`tsmsim.render.planar._coverage_range` (the min and max of the bilinear
alpha over the pixel's ``ss x ss`` samples, rounded to float32 and compared
with the thresholds in float32, as numpy compared them), and the flow is that
of the numpy ground truth, formula for formula: masks are the same bit for
bit, values too but where numpy's matrix products (BLAS) round a last bit
differently. The speed comes from skipping work whose outcome is known:
layers below the topmost full one; rows an opaque layer covers wholly; per
row, the pixels beyond a sprite's reach (coverage 0) and those whose every
sample lies inside an opaque texture (coverage 1), both found from the
homography with margins far above rounding, so only a sprite's rim is
sampled; and divisions by a depth that is exactly 1 (affine layers).

Two numba habits shape the loops. A call from one compiled function into
another is not inlined, and costs more than a pixel's work (its arrays'
reference counts): so calls go per row or per run of pixels, not per pixel,
and the kernels loop over rows themselves. And an index numba cannot prove
non-negative gets a wraparound test that stops the loop from vectorising
(views of part of a row, indexed from 0, stop it too, by their slice
arithmetic): so loops over part of a row run an unsigned index (``_U``),
with ``n + n`` and ``n + n + _ONE`` for the interleaved (x, y) of a flow row
(an unsigned index times a signed 2 would be a float).
"""

from __future__ import annotations

import numba
import numpy as np

from tsmsim.render.planar import _TRANSPARENT, _interior, _sample

FULL = 1.0 - 1e-6
"""Coverage at or above which a layer fully covers a pixel."""
NONE = 1e-6
"""Coverage below which a layer does not touch a pixel."""

_jit = numba.njit(cache=True, error_model="numpy")
"""The kernels' compiler: numpy's error model, so that a division is a bare (vectorisable) division
(every one here is by a depth already tested positive, or its result is discarded)."""

_jit_rows = numba.njit(cache=True, error_model="numpy", parallel=True, nogil=True)
"""The compiler of the public per-map kernels: their rows go to numba's threads in blocks
(:func:`_blocks`), each block through a serial kernel with its own scratch rows. Rows are
independent, so the maps are the same bit for bit with any number of threads."""

_BLOCKS_PER_THREAD = 4
"""Row blocks per numba thread: more than one, since rows that meet a sprite cost more."""

_U = numba.uint64
"""Unsigned loop indices: see the module's docstring."""
_ONE = _U(1)

_FULL32 = np.float32(FULL)
_NONE32 = np.float32(NONE)
_BOUNDED = 2.0**40
"""Largest texture coordinate for which bilinear sampling of ones is known to give 1 (floor and
fraction exact, texel indices in range)."""
_EDGE = 1e-4
"""Texels: the texture boxes of the shortcuts are widened (reach) or narrowed (interior) by this."""
_PAD = 1e-3
"""Pixels: and their intervals along a row by this, far above the rounding of both."""
_CHUNK = 32
"""Pixels of a run that :func:`displacement` tests at once for landing without look-ups."""
_CONDITION = 1e10
"""Largest (coordinate terms) / depth for which the rounding of a texture coordinate stays far
below _EDGE (it is some 1e-16 of that ratio)."""


@_jit
def _views(covers, offsets, shapes):
    """Each layer's coverage texture as a 2-D view of ``covers``."""
    return [covers[offsets[k]:offsets[k] + shapes[k, 0] * shapes[k, 1]].reshape((shapes[k, 0], shapes[k, 1]))
            for k in range(offsets.shape[0])]


THREADS: int | None = 1
"""Threads over which :func:`visibility`, :func:`velocity` and :func:`displacement` spread their
rows: 1 (the default) runs them on the calling thread, serially; ``k > 1`` splits the rows into
:data:`_BLOCKS_PER_THREAD` blocks per thread over ``min(k, numba.get_num_threads())`` of numba's
threads; None, numba's current count. Not more by default: a map is about a millisecond of work,
and on a machine whose cores are busy with other work numba's threads may wait milliseconds for
a core at every map (measured in ``docs/scale.md``: the ground truth of a 1 s pan took 3 to 4 s
instead of 0.25 s with 2 threads on this project's loaded 2-core machine). The maps are the same
bit for bit with any number of threads."""


def _blocks(h: int) -> int:
    """Row blocks for ``h`` rows under :data:`THREADS` (1: serial), at most ``h``. Asked in Python:
    a compiled function that asks numba for its threads cannot be cached."""
    threads = numba.get_num_threads() if THREADS is None else min(int(THREADS), numba.get_num_threads())
    return max(1, min(int(h), 1 if threads <= 1 else _BLOCKS_PER_THREAD * threads))


@_jit
def _reach(hinv, shapes, borders, h):
    """Rows ``(y0, y1)`` (inclusive) outside which each layer has coverage 0.

    Only transparent borders have them: a sample touches a sprite only if it
    maps into the open texture box (-1, tw) x (-1, th), whose image under the
    homography is the quadrilateral of its corners when all of them are in
    front of the camera. The rows are widened by two pixels plus a relative
    margin far above the rounding of the inverse. Other layers get all rows.
    """
    n = hinv.shape[0]
    out = np.empty((n, 2), np.int64)
    for k in range(n):
        out[k, 0], out[k, 1] = 0, h - 1
        if borders[k] != _TRANSPARENT:
            continue
        m = hinv[k]
        # The adjugate of hinv: the homography up to the factor det(hinv).
        a10 = m[1, 2] * m[2, 0] - m[1, 0] * m[2, 2]
        a11 = m[0, 0] * m[2, 2] - m[0, 2] * m[2, 0]
        a12 = m[0, 2] * m[1, 0] - m[0, 0] * m[1, 2]
        a20 = m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0]
        a21 = m[0, 1] * m[2, 0] - m[0, 0] * m[2, 1]
        a22 = m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]
        det = m[0, 0] * (m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1]) + m[0, 1] * a10 + m[0, 2] * a20
        y_lo, y_hi = np.inf, -np.inf
        bounded = det != 0.0
        for cu in (-1.0, float(shapes[k, 1])):
            for cv in (-1.0, float(shapes[k, 0])):
                py = a10 * cu + a11 * cv + a12
                pz = a20 * cu + a21 * cv + a22
                if not (pz * det > 0.0 and abs(pz) > 1e-9 * (abs(a20 * cu) + abs(a21 * cv) + abs(a22))):
                    bounded = False  # a corner at or behind the horizon: the image is unbounded
                    continue
                y_lo, y_hi = min(y_lo, py / pz), max(y_hi, py / pz)
        if not (bounded and np.isfinite(y_lo) and np.isfinite(y_hi)):
            continue
        pad = 2.0 + 1e-6 * max(abs(y_lo), abs(y_hi))
        out[k, 0] = max(int(np.floor(max(y_lo - pad, -1.0))), 0)
        out[k, 1] = min(int(np.ceil(min(y_hi + pad, float(h)))), h - 1)
    return out


@_jit
def _covers_block(m, x0, x1, y0, y1):
    """True if an opaque layer that is not transparent outside its texture covers every
    sample of the block [x0, x1] x [y0, y1] fully.

    Bilinear sampling of ones with any other border gives 1 up to a few ulps
    (1.0 in float32) wherever the point is in front of the camera and its
    texture coordinates are bounded. The depth is affine in (x, y), so
    positive at the four corners with a margin far above rounding means
    positive over the block; the coordinates are then at most their
    numerators' bound over the smallest depth.
    """
    xm, ym = max(abs(x0), abs(x1)), max(abs(y0), abs(y1))
    scale = abs(m[2, 0]) * xm + abs(m[2, 1]) * ym + abs(m[2, 2])
    z_min = np.inf
    for x in (x0, x1):
        for y in (y0, y1):
            z_min = min(z_min, m[2, 0] * x + m[2, 1] * y + m[2, 2])
    if not z_min > 1e-9 * scale:
        return False
    u_max = abs(m[0, 0]) * xm + abs(m[0, 1]) * ym + abs(m[0, 2])
    v_max = abs(m[1, 0]) * xm + abs(m[1, 1]) * ym + abs(m[1, 2])
    return max(u_max, v_max) < _BOUNDED * z_min


@_jit
def _clip(lo, hi, a, b):
    """``[lo, hi]`` intersected with the half-line ``a x + b >= 0``."""
    if a > 0.0:
        return max(lo, -b / a), hi
    if a < 0.0:
        return lo, min(hi, -b / a)
    return (lo, hi) if b >= 0.0 else (np.inf, -np.inf)


@_jit
def _box_interval(m, y, u0, u1, v0, v1, z0, lo, hi):
    """The part of ``[lo, hi]`` of the line at image y where ``m`` maps x into the texture box
    [u0, u1] x [v0, v1] with depth >= z0 (> 0): five half-lines, the depth being affine in x
    and each bound, times the depth, too."""
    c, d = m[2, 0], m[2, 1] * y + m[2, 2]
    a, b = m[0, 0], m[0, 1] * y + m[0, 2]
    e, f = m[1, 0], m[1, 1] * y + m[1, 2]
    lo, hi = _clip(lo, hi, c, d - z0)
    lo, hi = _clip(lo, hi, a - u0 * c, b - u0 * d)
    lo, hi = _clip(lo, hi, u1 * c - a, u1 * d - b)
    lo, hi = _clip(lo, hi, e - v0 * c, f - v0 * d)
    return _clip(lo, hi, v1 * c - e, v1 * d - f)


@_jit
def _pixel_index(x, w):
    """``x`` clipped to a little beyond the row, as an integer (for index arithmetic)."""
    return int(min(max(x, -4.0), w + 4.0))


@_jit
def _row_span(j, m, th, tw, opaque, border, rows, ss, w):
    """How a layer (``H^-1 = m``, texture ``th`` x ``tw``) meets pixel row ``j``.

    Returns ``(full, t0, t1, f0, f1)``: ``full``, the layer covers every sample
    of the row fully; else pixels outside ``t0 .. t1`` have coverage 0 and
    those in ``f0 .. f1`` (within it) coverage 1 (all samples inside an
    opaque texture); the rest must be sampled. Empty ranges have end < start.

    The intervals hold where the depth keeps the rounding of a texture
    coordinate far below :data:`_EDGE` (coordinate terms over depth below
    :data:`_CONDITION`); where it may not (near the horizon), the whole row is sampled.
    """
    step = 1.0 / ss
    off = 0.5 * step - 0.5
    last = (ss - 1) * step  # from a pixel's first sample to its last
    y_top, y_bottom = j + off, j + last + off
    x_right = w - 1 + last + off
    if opaque:
        if border != _TRANSPARENT and _covers_block(m, off, x_right, y_top, y_bottom):
            return True, 0, w - 1, 1, 0
        # The row test of _coverage_range, for the rows it fills with ones.
        if (_interior(m, off, y_top, tw, th) and _interior(m, x_right, y_top, tw, th)
                and _interior(m, off, y_bottom, tw, th) and _interior(m, x_right, y_bottom, tw, th)):
            return True, 0, w - 1, 1, 0
    if border == _TRANSPARENT and (j < rows[0] or j > rows[1]):
        return False, 1, 0, 1, 0
    xm, ym = max(abs(off), abs(x_right)), max(abs(y_top), abs(y_bottom))
    z_scale = abs(m[2, 0]) * xm + abs(m[2, 1]) * ym + abs(m[2, 2])
    terms = (abs(m[0, 0]) * xm + abs(m[0, 1]) * ym + abs(m[0, 2]) + abs(m[1, 0]) * xm + abs(m[1, 1]) * ym
             + abs(m[1, 2]) + (tw + th) * z_scale)
    z_safe = max(1e-9 * z_scale, terms / _CONDITION)
    t0, t1 = 0, w - 1
    if border == _TRANSPARENT:
        lo, hi = np.inf, -np.inf  # the hull, over the sample rows, of where a sample can touch
        for sj in range(ss):
            y = j + sj * step + off
            a, b = _box_interval(m, y, -1.0 - _EDGE, tw + _EDGE, -1.0 - _EDGE, th + _EDGE, 0.0, -np.inf, np.inf)
            if a <= b:
                z_a, z_b = m[2, 0] * a + m[2, 1] * y + m[2, 2], m[2, 0] * b + m[2, 1] * y + m[2, 2]
                if not min(z_a, z_b) >= z_safe:  # (also where unbounded)
                    return False, 0, w - 1, 1, 0
                lo, hi = min(lo, a), max(hi, b)
        if not lo <= hi:
            return False, 1, 0, 1, 0
        t0 = max(_pixel_index(np.floor(lo - off - last - _PAD), w), 0)
        t1 = min(_pixel_index(np.ceil(hi - off + _PAD), w), w - 1)
    if not opaque or t0 > t1:
        return False, t0, t1, 1, 0
    lo, hi = -np.inf, np.inf  # where every sample maps inside the texture's interior
    for sj in range(ss):
        lo, hi = _box_interval(m, j + sj * step + off, _EDGE, tw - 1 - _EDGE, _EDGE, th - 1 - _EDGE, z_safe, lo, hi)
    if not lo <= hi:
        return False, t0, t1, 1, 0
    f0 = max(_pixel_index(np.ceil(lo - off + _PAD), w), t0)
    f1 = min(_pixel_index(np.floor(hi - off - last - _PAD), w), t1)
    return False, t0, t1, f0, f1


@_jit
def _span_cover(cover, m, border, j, i0, i1, ss, need, full, touched):
    """Coverage of pixels ``i0 .. i1`` of row ``j`` by one layer, where ``need``: ``full``
    (least alpha over the samples >= FULL) and ``touched`` (greatest > NONE), row buffers.

    The arithmetic of _coverage_range; the interior case of ``_sample`` is
    written out here (a call per sample would cost more than the sample).
    For a layer with an affine inverse (depth exactly 1) the division by the
    depth, the identity, is skipped.
    """
    th, tw = cover.shape
    step = 1.0 / ss
    off = 0.5 * step - 0.5
    # In locals: the stores below could alias the matrix, which would be reloaded per sample.
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = m[0, 0], m[0, 1], m[0, 2], m[1, 0], m[1, 1], m[1, 2], \
        m[2, 0], m[2, 1], m[2, 2]
    affine = m20 == 0.0 and m21 == 0.0 and m22 == 1.0
    for i in range(_U(i0), _U(i1 + 1)):
        if not need[i]:
            continue
        a_min, a_max = 1.0, 0.0
        for sj in range(ss):
            y = j + sj * step + off
            for si in range(ss):
                x = i + si * step + off
                z = m20 * x + m21 * y + m22
                a = 0.0
                if z > 0.0:
                    u = m00 * x + m01 * y + m02
                    v = m10 * x + m11 * y + m12
                    if not affine:
                        u, v = u / z, v / z
                    if not (border == _TRANSPARENT and (u <= -1.0 or v <= -1.0 or u >= tw or v >= th)):
                        fu, fv = np.floor(u), np.floor(v)
                        iu, iv = int(fu), int(fv)
                        au, av = u - fu, v - fv
                        if 0 <= iu < tw - 1 and 0 <= iv < th - 1:
                            top = cover[iv, iu] + au * (cover[iv, iu + 1] - cover[iv, iu])
                            bottom = cover[iv + 1, iu] + au * (cover[iv + 1, iu + 1] - cover[iv + 1, iu])
                            a = top + av * (bottom - top)
                        else:
                            a, _ = _sample(cover, cover, False, u, v, border)
                a_min = min(a_min, a)
                a_max = max(a_max, a)
        full[i] = np.float32(a_min) >= _FULL32
        touched[i] = np.float32(a_max) > _NONE32


@_jit
def _sample_span(cover, m, border, j, t0, t1, f0, f1, ss, need, full, touched):
    """:func:`_span_cover` of pixels ``t0 .. t1`` but the interior ``f0 .. f1`` (if not empty)."""
    if f1 < f0:
        _span_cover(cover, m, border, j, t0, t1, ss, need, full, touched)
        return
    if f0 > t0:
        _span_cover(cover, m, border, j, t0, f0 - 1, ss, need, full, touched)
    if t1 > f1:
        _span_cover(cover, m, border, j, f1 + 1, t1, ss, need, full, touched)


def visibility(layer, clear, hull, covers, offsets, shapes, opaque, borders, hinv, ss):
    """What each pixel shows at the time of ``hinv``: the topmost fully covering layer and
    whether no layer above it touches the pixel (an anti-aliased edge).

    Fills ``hull`` (H, 3) int64 with, per row, ``(base, u0, u1)``: every pixel
    outside ``u0 .. u1`` shows layer ``base`` clearly (-1: none shows any);
    those within it (the hull of what layers above ``base`` met, empty if
    ``u1 < u0``) have their layer (-1: none) in ``layer`` (H, W) int64 and
    whether it is clear in ``clear`` (H, W) bool. Nothing else is written
    (see :func:`fill_visibility`). One call for all rows: a call per row
    costs more than most rows. The rows go to :data:`THREADS` threads.
    """
    n = _blocks(layer.shape[0])
    if n == 1:
        _visibility_serial(layer, clear, hull, covers, offsets, shapes, opaque, borders, hinv, ss)
    else:
        _visibility_blocks(layer, clear, hull, covers, offsets, shapes, opaque, borders, hinv, ss, n)


@_jit
def _visibility_serial(layer, clear, hull, covers, offsets, shapes, opaque, borders, hinv, ss):
    """:func:`visibility` on the calling thread."""
    h = layer.shape[0]
    _visibility_rows(layer, clear, hull, _views(covers, offsets, shapes), shapes, opaque, borders, hinv, ss,
                     _reach(hinv, shapes, borders, h), 0, h)


@_jit_rows
def _visibility_blocks(layer, clear, hull, covers, offsets, shapes, opaque, borders, hinv, ss, n):
    """:func:`visibility` in ``n`` blocks of rows, spread over numba's threads."""
    h = layer.shape[0]
    views = _views(covers, offsets, shapes)
    rows = _reach(hinv, shapes, borders, h)
    for b in numba.prange(n):
        _visibility_rows(layer, clear, hull, views, shapes, opaque, borders, hinv, ss, rows, b * h // n,
                         (b + 1) * h // n)


@_jit
def _visibility_rows(layer, clear, hull, views, shapes, opaque, borders, hinv, ss, rows, j0, j1):
    """:func:`visibility` of rows ``j0 .. j1 - 1``, with scratch rows of its own."""
    w = layer.shape[1]
    need = np.empty(w, np.bool_)
    full = np.empty(w, np.bool_)
    touches = np.empty(w, np.bool_)
    touched = np.empty(w, np.bool_)
    for j in range(j0, j1):
        lay, clr = layer[j], clear[j]
        base, u0, u1 = -1, w, -1  # u0 .. u1: the hull of the pixels that layers above met
        for k in range(hinv.shape[0] - 1, -1, -1):  # front to back: stop at the first full layer
            m = hinv[k]
            full_row, t0, t1, f0, f1 = _row_span(j, m, shapes[k, 0], shapes[k, 1], opaque[k], borders[k], rows[k],
                                                 ss, w)
            if full_row:
                for i in range(_U(u0), _U(u1 + 1)):  # what no layer above covers fully is this one's
                    free = lay[i] < 0
                    lay[i] = k if free else lay[i]
                    clr[i] = (not touched[i]) if free else clr[i]
                base = k
                break
            if t0 > t1:
                continue
            # Grow the hull over t0 .. t1, resetting the pixels it gains (the gap between a
            # disjoint span and the hull too: the hull is one range).
            if u1 < u0:
                u0, u1 = t0 + 1, t0
            for i in range(_U(t0), _U(u0)):
                lay[i] = -1
                clr[i] = False
                touched[i] = False
            for i in range(_U(u1 + 1), _U(t1 + 1)):
                lay[i] = -1
                clr[i] = False
                touched[i] = False
            u0, u1 = min(u0, t0), max(u1, t1)
            for i in range(_U(t0), _U(t1 + 1)):
                need[i] = lay[i] < 0
                full[i] = True  # the interior f0 .. f1 is full; the rest is sampled
            _sample_span(views[k], m, borders[k], j, t0, t1, f0, f1, ss, need, full, touches)
            for i in range(_U(t0), _U(t1 + 1)):
                covered = need[i] & full[i]
                lay[i] = k if covered else lay[i]
                clr[i] = (not touched[i]) if covered else clr[i]
                touched[i] = touched[i] | (need[i] & touches[i] & ~full[i])
        hull[j, 0], hull[j, 1], hull[j, 2] = base, u0, u1


@_jit
def fill_visibility(layer, clear, hull):
    """Complete :func:`visibility`'s ``layer`` and ``clear`` outside each row's hull: copies,
    as :func:`tsmsim.groundtruth.visible_layer` returns them."""
    h, w = layer.shape
    layer_out, clear_out = np.empty_like(layer), np.empty_like(clear)
    for j in range(h):
        base, u0, u1 = hull[j, 0], hull[j, 1], hull[j, 2]
        layer_out[j] = base
        clear_out[j] = base >= 0
        for i in range(_U(max(u0, 0)), _U(u1 + 1)):
            layer_out[j, i] = layer[j, i]
            clear_out[j, i] = clear[j, i]
    return layer_out, clear_out


@_jit
def _run_end(layer, clear, hull, j, i, w):
    """``(k, stop)``: pixels ``i .. stop - 1`` of row ``j`` all show layer ``k`` clearly (-1: none)."""
    base, u0, u1 = hull[j, 0], hull[j, 1], hull[j, 2]
    if i < u0:
        return base, u0
    if i > u1:
        return base, w
    k = layer[j, i] if clear[j, i] else -1
    stop = i + 1
    while stop <= u1 and (layer[j, stop] if clear[j, stop] else -1) == k:
        stop += 1
    return k, stop


def velocity(vel, mask, layer, clear, hull, hinv, rate):
    """Instantaneous flow: ``vel`` (H, W, 2) float32 px/s and ``mask`` (H, W) bool, C-contiguous.

    ``layer``, ``clear``, ``hull``: :func:`visibility` at t; ``hinv`` (n, 3, 3)
    is each layer's ``H(t)^-1`` and ``rate`` (n, 3, 3) its ``dH/dt H(t)^-1``;
    the image point ``p`` moves by ``q = rate p`` (at scale 1), i.e. at
    ``q[:2] - p q[2]``. Visible (clear) pixels get their layer's velocity; it
    is valid where the point is in front of the camera. The rows go to
    :data:`THREADS` threads.
    """
    n = _blocks(mask.shape[0])
    if n == 1:
        _velocity_serial(vel, mask, layer, clear, hull, hinv, rate)
    else:
        _velocity_blocks(vel, mask, layer, clear, hull, hinv, rate, n)


@_jit
def _velocity_serial(vel, mask, layer, clear, hull, hinv, rate):
    """:func:`velocity` on the calling thread."""
    h, w = mask.shape
    _velocity_rows(vel.reshape((h, 2 * w)), mask, layer, clear, hull, hinv, rate, np.arange(w).astype(np.float64),
                   0, h)


@_jit_rows
def _velocity_blocks(vel, mask, layer, clear, hull, hinv, rate, n):
    """:func:`velocity` in ``n`` blocks of rows, spread over numba's threads."""
    h, w = mask.shape
    flat = vel.reshape((h, 2 * w))
    xs = np.arange(w).astype(np.float64)
    for b in numba.prange(n):
        _velocity_rows(flat, mask, layer, clear, hull, hinv, rate, xs, b * h // n, (b + 1) * h // n)


@_jit
def _velocity_rows(flat, mask, layer, clear, hull, hinv, rate, xs, j0, j1):
    """:func:`velocity` of rows ``j0 .. j1 - 1`` (``flat``: the map as (H, 2 W))."""
    w = mask.shape[1]
    for j in range(j0, j1):
        out, valid, y = flat[j], mask[j], float(j)
        i = 0
        while i < w:  # runs of one layer, whose matrices stay in registers
            k, stop = _run_end(layer, clear, hull, j, i, w)
            if k < 0:
                for n in range(_U(i), _U(stop)):
                    out[n + n] = 0.0
                    out[n + n + _ONE] = 0.0
                    valid[n] = False
            else:
                r00, r01, r02 = rate[k, 0, 0], rate[k, 0, 1], rate[k, 0, 2]
                r10, r11, r12 = rate[k, 1, 0], rate[k, 1, 1], rate[k, 1, 2]
                r20, r21, r22 = rate[k, 2, 0], rate[k, 2, 1], rate[k, 2, 2]
                m20, m21, m22 = hinv[k, 2, 0], hinv[k, 2, 1], hinv[k, 2, 2]
                for n in range(_U(i), _U(stop)):
                    x = xs[n]
                    q0 = r00 * x + r01 * y + r02
                    q1 = r10 * x + r11 * y + r12
                    q2 = r20 * x + r21 * y + r22
                    out[n + n] = q0 - x * q2
                    out[n + n + _ONE] = q1 - y * q2
                    valid[n] = m20 * x + m21 * y + m22 > 0.0
            i = stop


def displacement(disp, mask, layer0, clear0, hull0, layer1, clear1, hull1, hinv0, warp):
    """Displacement from t0 to t1: ``disp`` (H, W, 2) float32 px and ``mask`` (H, W) bool, C-contiguous.

    ``layer0``, ``clear0``, ``hull0`` and ``layer1``, ``clear1``, ``hull1``:
    :func:`visibility` at t0 and at t1; ``hinv0`` (n, 3, 3) is each layer's
    ``H(t0)^-1``, ``warp`` (n, 3, 3) its ``H(t1) H(t0)^-1``. Valid where the
    pixel shows one layer clearly at t0, the point is in front of the camera
    at both times (:func:`tsmsim.groundtruth.layer_displacement`; 0
    elsewhere), lands inside the frame and its nearest pixel there shows the
    same layer clearly at t1.

    Along a run of one layer whose points are all in front, the target's x and
    y are monotone (ratios of functions affine in x), so the pixels a piece of
    it reaches lie within the box of the piece's ends, give or take a pixel;
    if every row of that box shows the layer clearly outside its hull, and
    the hull misses the box, the landing pixels need no look-up. Where both
    matrices are affine (last row 0, 0, 1) the depth is exactly 1 and the
    division by it, the identity, is skipped. The rows go to :data:`THREADS` threads.
    """
    n = _blocks(mask.shape[0])
    if n == 1:
        _displacement_serial(disp, mask, layer0, clear0, hull0, layer1, clear1, hull1, hinv0, warp)
    else:
        _displacement_blocks(disp, mask, layer0, clear0, hull0, layer1, clear1, hull1, hinv0, warp, n)


@_jit
def _displacement_serial(disp, mask, layer0, clear0, hull0, layer1, clear1, hull1, hinv0, warp):
    """:func:`displacement` on the calling thread."""
    h, w = mask.shape
    _displacement_rows(disp.reshape((h, 2 * w)), mask, layer0, clear0, hull0, layer1, clear1, hull1, hinv0, warp,
                       np.arange(w).astype(np.float64), 0, h)


@_jit_rows
def _displacement_blocks(disp, mask, layer0, clear0, hull0, layer1, clear1, hull1, hinv0, warp, n):
    """:func:`displacement` in ``n`` blocks of rows, spread over numba's threads."""
    h, w = mask.shape
    flat = disp.reshape((h, 2 * w))
    xs = np.arange(w).astype(np.float64)
    for b in numba.prange(n):
        _displacement_rows(flat, mask, layer0, clear0, hull0, layer1, clear1, hull1, hinv0, warp, xs, b * h // n,
                           (b + 1) * h // n)


@_jit
def _displacement_rows(flat, mask, layer0, clear0, hull0, layer1, clear1, hull1, hinv0, warp, xs, j0, j1):
    """:func:`displacement` of rows ``j0 .. j1 - 1`` (``flat``: the map as (H, 2 W)), with scratch
    rows of its own."""
    h, w = mask.shape
    dx = np.empty(w)
    dy = np.empty(w)
    front = np.empty(w, np.bool_)
    direct = np.empty(w // _CHUNK + 1, np.bool_)
    x_top, y_top = w - 0.5, h - 0.5
    for j in range(j0, j1):
        out, valid, y = flat[j], mask[j], float(j)
        i = 0
        while i < w:
            k, stop = _run_end(layer0, clear0, hull0, j, i, w)
            if k < 0:
                for n in range(_U(i), _U(stop)):
                    out[n + n] = 0.0
                    out[n + n + _ONE] = 0.0
                    valid[n] = False
                i = stop
                continue
            a00, a01, a02 = warp[k, 0, 0], warp[k, 0, 1], warp[k, 0, 2]
            a10, a11, a12 = warp[k, 1, 0], warp[k, 1, 1], warp[k, 1, 2]
            a20, a21, a22 = warp[k, 2, 0], warp[k, 2, 1], warp[k, 2, 2]
            m20, m21, m22 = hinv0[k, 2, 0], hinv0[k, 2, 1], hinv0[k, 2, 2]
            count = stop - i
            if a20 == 0.0 and a21 == 0.0 and a22 == 1.0 and m20 == 0.0 and m21 == 0.0 and m22 == 1.0:
                for n in range(_U(i), _U(stop)):
                    x = xs[n]
                    dx[n] = (a00 * x + a01 * y + a02) - x
                    dy[n] = (a10 * x + a11 * y + a12) - y
                    front[n] = True
            else:
                count = 0
                for n in range(_U(i), _U(stop)):
                    x = xs[n]
                    q0 = a00 * x + a01 * y + a02
                    q1 = a10 * x + a11 * y + a12
                    q2 = a20 * x + a21 * y + a22
                    ok = (q2 > 0.0) & (m20 * x + m21 * y + m22 > 0.0)
                    # Divide whatever the sign (a bare division vectorises); keep the quotient only in front.
                    ux, uy = q0 / q2 - x, q1 / q2 - y
                    dx[n] = ux if ok else 0.0
                    dy[n] = uy if ok else 0.0
                    front[n] = ok
                    count += ok
            # Chunks whose landing pixels all show k clearly need no look-up (the docstring);
            # chunks rather than the run: the run beside a sprite lands by it only in part.
            all_front = count == stop - i
            n_chunks = (stop - i + _CHUNK - 1) // _CHUNK
            for c in range(n_chunks):
                a, b = i + c * _CHUNK, min(i + (c + 1) * _CHUNK, stop) - 1
                direct[c] = all_front
                if all_front:
                    x_a, x_b, y_a, y_b = xs[a] + dx[a], xs[b] + dx[b], y + dy[a], y + dy[b]
                    c0 = _pixel_index(np.floor(min(x_a, x_b) - 1.0), w)
                    c1 = _pixel_index(np.ceil(max(x_a, x_b) + 1.0), w)
                    r0 = max(_pixel_index(np.floor(min(y_a, y_b) - 1.0), h), 0)
                    r1 = min(_pixel_index(np.ceil(max(y_a, y_b) + 1.0), h), h - 1)
                    for r in range(r0, r1 + 1):
                        direct[c] &= (hull1[r, 0] == k) & ((hull1[r, 2] < hull1[r, 1]) | (hull1[r, 2] < c0)
                                                           | (hull1[r, 1] > c1))
            # Whether each point lands in the frame (in place of front), then on its layer.
            # Branch-free loops with few arrays each: they vectorise.
            for n in range(_U(i), _U(stop)):
                tx, ty = xs[n] + dx[n], y + dy[n]
                front[n] = front[n] & (tx > -0.5) & (tx < x_top) & (ty > -0.5) & (ty < y_top)
            for c in range(n_chunks):
                if direct[c]:
                    continue
                for n in range(_U(i + c * _CHUNK), _U(min(i + (c + 1) * _CHUNK, stop))):
                    if front[n]:
                        iy = min(max(int(np.rint(y + dy[n])), 0), h - 1)
                        ix = min(max(int(np.rint(xs[n] + dx[n])), 0), w - 1)
                        if hull1[iy, 1] <= ix <= hull1[iy, 2]:
                            front[n] = clear1[iy, ix] and layer1[iy, ix] == k
                        else:
                            front[n] = hull1[iy, 0] == k
            zero = np.float32(0.0)
            for n in range(_U(i), _U(stop)):
                # Rounded to float32 before the choice: a choice between two float32 values vectorises.
                ok, vx, vy = front[n], np.float32(dx[n]), np.float32(dy[n])
                out[n + n] = vx if ok else zero
                out[n + n + _ONE] = vy if ok else zero
                valid[n] = ok
            i = stop


@_jit
def topmost_touching(top, first, last, covers, offsets, shapes, opaque, borders, hinvs, ss):
    """Raise ``top`` (H, W) int64 to the topmost layer touching each pixel at any of its samples.

    ``hinvs`` (S, n, 3, 3) holds each layer's ``H^-1`` at S sample times;
    pixel (i, j) looks at samples ``first[j, i] .. last[j, i]``. A layer
    touches a pixel where its greatest coverage exceeds :data:`NONE` (an edge
    that only grazed the pixel counts). Layers at or below a pixel's current
    ``top`` cannot raise it and are not evaluated.
    """
    h, w = top.shape
    views = _views(covers, offsets, shapes)
    n_layers = hinvs.shape[1]
    row_first = np.empty(h, np.int64)
    row_last = np.empty(h, np.int64)
    row_low = np.empty(h, np.int64)  # the lowest top of each row: layers at or below it change nothing there
    for j in range(h):
        row_first[j], row_last[j], row_low[j] = first[j].min(), last[j].max(), top[j].min()
    need = np.empty(w, np.bool_)
    full = np.empty(w, np.bool_)
    touches = np.empty(w, np.bool_)
    for s in range(hinvs.shape[0]):
        hinv = hinvs[s]
        rows = _reach(hinv, shapes, borders, h)
        for j in range(h):
            if s < row_first[j] or s > row_last[j]:
                continue
            changed = False
            for k in range(n_layers - 1, row_low[j], -1):
                m = hinv[k]
                full_row, t0, t1, f0, f1 = _row_span(j, m, shapes[k, 0], shapes[k, 1], opaque[k], borders[k],
                                                     rows[k], ss, w)
                if full_row:
                    t0, t1, f0, f1 = 0, w - 1, 0, w - 1
                if t0 > t1:
                    continue
                tops, firsts, lasts = top[j], first[j], last[j]
                any_need = False
                for i in range(_U(t0), _U(t1 + 1)):
                    need[i] = (tops[i] < k) & (firsts[i] <= s) & (s <= lasts[i])
                    touches[i] = True  # the interior f0 .. f1 is touched; the rest is sampled
                    any_need |= need[i]
                if any_need:
                    _sample_span(views[k], m, borders[k], j, t0, t1, f0, f1, ss, need, full, touches)
                    for i in range(_U(t0), _U(t1 + 1)):
                        raised = need[i] & touches[i]
                        tops[i] = k if raised else tops[i]
                        changed |= raised
                if full_row:
                    break
            if changed:
                row_low[j] = top[j].min()


@_jit
def sweep_displacement(disp, mask, top, layer0, clear0, hinv0, warp):
    """Give the pixels whose topmost touching layer ``top`` is not their clear layer at t0
    that layer's displacement (no visibility test at t1: what fired them moved with it)."""
    h, w = mask.shape
    for j in range(h):
        y = float(j)
        for i in range(w):
            k = top[j, i]
            if k < 0 or (clear0[j, i] and k == layer0[j, i]):
                continue
            x = float(i)
            q0 = warp[k, 0, 0] * x + warp[k, 0, 1] * y + warp[k, 0, 2]
            q1 = warp[k, 1, 0] * x + warp[k, 1, 1] * y + warp[k, 1, 2]
            q2 = warp[k, 2, 0] * x + warp[k, 2, 1] * y + warp[k, 2, 2]
            ok = q2 > 0.0 and hinv0[k, 2, 0] * x + hinv0[k, 2, 1] * y + hinv0[k, 2, 2] > 0.0
            dx, dy = (q0 / q2 - x, q1 / q2 - y) if ok else (0.0, 0.0)
            ok = ok and x + dx > -0.5 and x + dx < w - 0.5 and y + dy > -0.5 and y + dy < h - 0.5
            disp[j, i, 0] = dx if ok else 0.0
            disp[j, i, 1] = dy if ok else 0.0
            mask[j, i] = ok
