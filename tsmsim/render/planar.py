"""Render planar layers at any float time by inverse warping (numba).

Each image pixel centre ``p`` is mapped to texture coordinates
``H(t)^-1 p`` and the texture is sampled bilinearly; layers are composited
back to front with their alpha. With ``supersampling = s`` every pixel is the
mean of an ``s x s`` grid of samples, against aliasing.
"""

from __future__ import annotations

import numba
import numpy as np

from tsmsim.render.base import speed_at_three_times
from tsmsim.scene.scene import BORDER_MODES, Scene

__all__ = ["PlanarRenderer", "render"]

_BORDER_CODES = {name: code for code, name in enumerate(BORDER_MODES)}
_TRANSPARENT, _REPEAT, _CLAMP = (_BORDER_CODES[m] for m in ("transparent", "repeat", "clamp"))  # reflect: the rest


@numba.njit(cache=True)
def _fold(i, n, border):
    """Map an integer texel index into [0, n) by the border rule; -1 if transparent and outside."""
    if 0 <= i < n:
        return i
    if border == _TRANSPARENT:
        return -1
    if border == _CLAMP:
        return 0 if i < 0 else n - 1
    if border == _REPEAT:
        return i % n
    period = 2 * n  # reflect: ... 1 0 | 0 1 ... n-1 | n-1 n-2 ...
    k = i % period
    return k if k < n else period - 1 - k


@numba.njit(cache=True)
def _sample(tex, alpha, has_alpha, u, v, border):
    """Bilinear (intensity * alpha, alpha) at texture point (u, v)."""
    h, w = tex.shape
    fu, fv = np.floor(u), np.floor(v)
    iu, iv = int(fu), int(fv)
    au, av = u - fu, v - fv
    if 0 <= iu < w - 1 and 0 <= iv < h - 1:  # fast path: all four texels inside
        if not has_alpha:
            top = tex[iv, iu] + au * (tex[iv, iu + 1] - tex[iv, iu])
            bottom = tex[iv + 1, iu] + au * (tex[iv + 1, iu + 1] - tex[iv + 1, iu])
            return top + av * (bottom - top), 1.0
        w00, w01 = (1.0 - av) * (1.0 - au), (1.0 - av) * au
        w10, w11 = av * (1.0 - au), av * au
        a00, a01 = alpha[iv, iu], alpha[iv, iu + 1]
        a10, a11 = alpha[iv + 1, iu], alpha[iv + 1, iu + 1]
        col = (w00 * a00 * tex[iv, iu] + w01 * a01 * tex[iv, iu + 1]
               + w10 * a10 * tex[iv + 1, iu] + w11 * a11 * tex[iv + 1, iu + 1])
        return col, w00 * a00 + w01 * a01 + w10 * a10 + w11 * a11
    col = 0.0
    cov = 0.0
    for dv in range(2):
        yy = _fold(iv + dv, h, border)
        wv = av if dv else 1.0 - av
        if yy < 0:
            continue
        for du in range(2):
            xx = _fold(iu + du, w, border)
            if xx < 0:
                continue
            wgt = wv * (au if du else 1.0 - au)
            a = alpha[yy, xx] if has_alpha else 1.0
            col += wgt * a * tex[yy, xx]
            cov += wgt * a
    return col, cov


@numba.njit(cache=True)
def _interior(hinv, x, y, tw, th):
    """True if image point (x, y) maps in front of the camera and inside the texture's interior."""
    z = hinv[2, 0] * x + hinv[2, 1] * y + hinv[2, 2]
    if z <= 0.0:
        return False
    u = (hinv[0, 0] * x + hinv[0, 1] * y + hinv[0, 2]) / z
    v = (hinv[1, 0] * x + hinv[1, 1] * y + hinv[1, 2]) / z
    return 0.0 <= u < tw - 1 and 0.0 <= v < th - 1


@numba.njit(cache=True)
def _row_interior(out, j, tex, hinv, y, step, off):
    """Row ``j`` lying wholly inside an opaque texture: plain bilinear lerps."""
    bx = hinv[0, 1] * y + hinv[0, 2]
    by = hinv[1, 1] * y + hinv[1, 2]
    bz = hinv[2, 1] * y + hinv[2, 2]
    for i in range(out.shape[1]):
        x = i * step + off
        z = hinv[2, 0] * x + bz
        u = (hinv[0, 0] * x + bx) / z
        v = (hinv[1, 0] * x + by) / z
        # Always true here (the row is interior), but it tells LLVM the indices are
        # non-negative, which removes numba's negative-index wraparound.
        if u >= 0.0 and v >= 0.0:
            iu, iv = int(u), int(v)
            au, av = u - iu, v - iv
            top = tex[iv, iu] + au * (tex[iv, iu + 1] - tex[iv, iu])
            bottom = tex[iv + 1, iu] + au * (tex[iv + 1, iu + 1] - tex[iv + 1, iu])
            out[j, i] = top + av * (bottom - top)


@numba.njit(cache=True)
def _row_general(out, j, tex, alpha, has_alpha, hinv, border, y, step, off):
    """Row ``j`` with borders, alpha or points behind the camera: composite over it."""
    th, tw = tex.shape
    bx = hinv[0, 1] * y + hinv[0, 2]
    by = hinv[1, 1] * y + hinv[1, 2]
    bz = hinv[2, 1] * y + hinv[2, 2]
    for i in range(out.shape[1]):
        x = i * step + off
        z = hinv[2, 0] * x + bz
        if z <= 0.0:  # the plane is behind the camera here
            continue
        u = (hinv[0, 0] * x + bx) / z
        v = (hinv[1, 0] * x + by) / z
        if border == _TRANSPARENT and (u <= -1.0 or v <= -1.0 or u >= tw or v >= th):
            continue  # no texel of a sprite within reach: nothing to composite
        col, cov = _sample(tex, alpha, has_alpha, u, v, border)
        if cov >= 1.0:
            out[j, i] = col
        elif cov > 0.0:
            out[j, i] = col + (1.0 - cov) * out[j, i]


@numba.njit(cache=True)
def _row_folded(out, j, tex, hinv, border, y, step, off):
    """Row ``j`` of an opaque texture whose border rule fills all of the plane (repeat, clamp,
    reflect), in front of the camera along the whole row: the interior row's lerps, with the four
    texel indices folded by the border rule."""
    th, tw = tex.shape
    bx = hinv[0, 1] * y + hinv[0, 2]
    by = hinv[1, 1] * y + hinv[1, 2]
    bz = hinv[2, 1] * y + hinv[2, 2]
    affine = hinv[2, 0] == 0.0 and bz == 1.0  # the depth is exactly 1: dividing by it changes nothing
    for i in range(out.shape[1]):
        x = i * step + off
        u = hinv[0, 0] * x + bx
        v = hinv[1, 0] * x + by
        if not affine:
            z = hinv[2, 0] * x + bz
            u, v = u / z, v / z
        fu, fv = np.floor(u), np.floor(v)
        iu, iv = int(fu), int(fv)
        au, av = u - fu, v - fv
        # Both texels inside (most pixels): no folding, whose integer divisions cost more than the lerps.
        if 0 <= iu < tw - 1:
            u0, u1 = iu, iu + 1
        else:
            u0, u1 = _fold(iu, tw, border), _fold(iu + 1, tw, border)
        if 0 <= iv < th - 1:
            v0, v1 = iv, iv + 1
        else:
            v0, v1 = _fold(iv, th, border), _fold(iv + 1, th, border)
        # Unsigned: the indices are in range (no border here gives -1), and numba then
        # drops its negative-index wraparound from the four look-ups.
        a0, a1, b0, b1 = numba.uint64(u0), numba.uint64(u1), numba.uint64(v0), numba.uint64(v1)
        top = tex[b0, a0] + au * (tex[b0, a1] - tex[b0, a0])
        bottom = tex[b1, a0] + au * (tex[b1, a1] - tex[b1, a0])
        out[j, i] = top + av * (bottom - top)


@numba.njit(cache=True)
def _in_front(hinv, x, y):
    return hinv[2, 0] * x + hinv[2, 1] * y + hinv[2, 2] > 0.0


@numba.njit(cache=True, parallel=True)
def _composite(out, tex, alpha, has_alpha, hinv, border, ss):
    """Composite one layer over ``out`` (H*ss, W*ss), each output sample independent."""
    hh, ww = out.shape
    th, tw = tex.shape
    step = 1.0 / ss
    off = 0.5 * step - 0.5
    x_last = (ww - 1) * step + off
    for j in numba.prange(hh):
        y = j * step + off
        # A homography maps the row (z > 0 along it) to a segment of texture space: if
        # both ends are inside the texture's interior, all of it is, and the row is
        # plain bilinear lerps with no border, alpha or depth cases. (Rows are passed
        # as (out, j), not as views out[j]: a view per row costs more than the row.)
        if not has_alpha and _interior(hinv, off, y, tw, th) and _interior(hinv, x_last, y, tw, th):
            _row_interior(out, j, tex, hinv, y, step, off)
        elif (not has_alpha and border != _TRANSPARENT and _in_front(hinv, off, y)
              and _in_front(hinv, x_last, y)):  # z is linear along the row: both ends in front, all of it
            _row_folded(out, j, tex, hinv, border, y, step, off)
        else:
            _row_general(out, j, tex, alpha, has_alpha, hinv, border, y, step, off)


@numba.njit(cache=True, parallel=True)
def _coverage_range(lo, hi, cover, opaque, hinv, border, ss):
    """Min and max over each pixel's ``ss x ss`` samples of a layer's bilinear alpha."""
    hh, ww = lo.shape
    th, tw = cover.shape
    step = 1.0 / ss
    off = 0.5 * step - 0.5
    for j in numba.prange(hh):
        # An opaque layer covers a whole row fully when the row's first and last
        # sample rows lie inside its texture (see _composite for why this suffices).
        y_top, y_bottom = j + off, j + (ss - 1) * step + off
        x_right = ww - 1 + (ss - 1) * step + off
        if opaque and (_interior(hinv, off, y_top, tw, th) and _interior(hinv, x_right, y_top, tw, th)
                       and _interior(hinv, off, y_bottom, tw, th) and _interior(hinv, x_right, y_bottom, tw, th)):
            for i in range(ww):
                lo[j, i] = 1.0
                hi[j, i] = 1.0
            continue
        for i in range(ww):
            a_min, a_max = 1.0, 0.0
            for sj in range(ss):
                y = j + sj * step + off
                for si in range(ss):
                    x = i + si * step + off
                    z = hinv[2, 0] * x + hinv[2, 1] * y + hinv[2, 2]
                    a = 0.0
                    if z > 0.0:
                        u = (hinv[0, 0] * x + hinv[0, 1] * y + hinv[0, 2]) / z
                        v = (hinv[1, 0] * x + hinv[1, 1] * y + hinv[1, 2]) / z
                        if not (border == _TRANSPARENT and (u <= -1.0 or v <= -1.0 or u >= tw or v >= th)):
                            a, _ = _sample(cover, cover, False, u, v, border)
                    a_min = min(a_min, a)
                    a_max = max(a_max, a)
            lo[j, i] = a_min
            hi[j, i] = a_max


@numba.njit(cache=True, parallel=True)
def _box_mean(buf, ss, out):
    """Mean of each ``ss x ss`` block of ``buf`` into ``out`` (the pixel it samples)."""
    h, w = out.shape
    norm = 1.0 / (ss * ss)
    for j in numba.prange(h):
        for i in range(w):
            acc = 0.0
            for sj in range(ss):
                for si in range(ss):
                    acc += buf[j * ss + sj, i * ss + si]
            out[j, i] = acc * norm


_SPEEDS_KEPT = 16
"""Times whose :meth:`PlanarRenderer.max_speed` is remembered."""


class PlanarRenderer:
    """Renders a :class:`~tsmsim.scene.scene.Scene` of planar layers.

    A :class:`~tsmsim.render.base.Renderer`: besides images it gives the
    exact optical flow of its layers' motion models
    (:mod:`tsmsim.groundtruth`, numba kernels).

    Parameters
    ----------
    scene : Scene
        The scene; its textures are prepared once here.
    supersampling : int
        Samples per pixel along each axis (1 = one bilinear sample at the centre).
    """

    def __init__(self, scene: Scene, supersampling: int = 1):
        if int(supersampling) != supersampling or supersampling < 1:
            raise ValueError(f"supersampling must be a positive integer, got {supersampling!r}")
        self.scene = scene
        self.supersampling = int(supersampling)
        # Kernel tables of the ground truth (tsmsim.render.flow_kernels): every layer's coverage
        # texture (its alpha, or for a layer without alpha a solid block of ones of the texture's
        # size) raveled into one array, where each layer's `cover` is a view.
        shapes = np.array([layer.texture.shape for layer in scene.layers], np.int64).reshape(-1, 2)
        sizes = shapes[:, 0] * shapes[:, 1]
        offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
        covers = np.ones(int(sizes.sum()), np.float32)
        self._layers = []
        for layer, start, size in zip(scene.layers, offsets, sizes):
            tex = layer.texture
            alpha = tex.alpha if tex.alpha is not None else np.ones((1, 1), np.float32)
            cover = covers[start:start + size].reshape(tex.shape)
            if tex.alpha is not None:
                cover[:] = tex.alpha
            self._layers.append((layer, tex.intensity, alpha, tex.alpha is not None, cover))
        self._covers, self._cover_offsets, self._cover_shapes = covers, offsets, shapes
        self._opaque = np.array([layer.texture.alpha is None for layer in scene.layers], bool)
        self._borders = np.array([_BORDER_CODES[layer.border] for layer in scene.layers], np.int64)
        self._frames: dict = {}  # the ground truth's matrices and visibility at its latest times (groundtruth._frame)
        ss = self.supersampling
        h, w = scene.shape
        self._buffer_shape = (h * ss, w * ss)
        self._speeds: dict[float, float] = {}

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)``: the sensor's height and width in pixels."""
        return self.scene.shape

    def render(self, t: float) -> np.ndarray:
        """Linear intensity image ``(H, W)`` float32 at time ``t`` (s)."""
        buf = np.zeros(self._buffer_shape, np.float32)
        for layer, intensity, alpha, has_alpha, _ in self._layers:
            hinv = layer.motion.inverse_homography(float(t))
            _composite(buf, intensity, alpha, has_alpha, hinv, _BORDER_CODES[layer.border], self.supersampling)
        if self.supersampling == 1:
            return buf
        out = np.empty(self.shape, np.float32)
        _box_mean(buf, self.supersampling, out)
        return out

    def coverage(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Least and greatest alpha of each layer over each pixel's samples.

        Returns ``(lowest, highest)``, each ``(n_layers, H, W)`` float32 in
        [0, 1]: a layer covers a pixel fully where ``lowest == 1`` and does
        not touch it where ``highest == 0``; anything else is an anti-aliased edge.
        """
        h, w = self.shape
        lowest = np.empty((len(self._layers), h, w), np.float32)
        highest = np.empty_like(lowest)
        for k, (layer, _, _, has_alpha, cover) in enumerate(self._layers):
            hinv = layer.motion.inverse_homography(float(t))
            _coverage_range(lowest[k], highest[k], cover, not has_alpha, hinv, _BORDER_CODES[layer.border],
                            self.supersampling)
        return lowest, highest

    def velocity(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Instantaneous optical flow at ``t`` (s): ``(velocity (H, W, 2) float32 px/s, mask (H, W) bool)``.

        Each pixel takes the velocity of the topmost layer that fully covers it;
        the mask is False on anti-aliased edges (a layer above touches the
        pixel), where no layer covers it, and where the plane is behind the camera.
        """
        from tsmsim.groundtruth import planar_velocity

        return planar_velocity(self, float(t))

    def displacement(self, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray]:
        """Displacement (px) from ``t0`` to ``t1`` (s) of the point seen at each pixel at ``t0``.

        See :func:`tsmsim.groundtruth.displacement_between`. Returns
        ``(displacement (H, W, 2) float32, mask (H, W) bool)``.
        """
        from tsmsim.groundtruth import planar_displacement

        return planar_displacement(self, float(t0), float(t1))

    def max_speed(self, t: float) -> float:
        """Largest image speed (px/s) of any layer at ``t`` (s), over a grid of image points.

        The grid has :data:`~tsmsim.groundtruth.SPEED_SAMPLES` points a side,
        corners included, and looks at every layer whether visible or not. For
        affine layers the speed is a convex function of the pixel, so this is
        the maximum over the frame; for planes in perspective, an estimate.
        The last few times asked are remembered: the sampler asks each one
        again (a step's end is the next step's start, :meth:`speed_bound`).
        """
        from tsmsim.groundtruth import planar_max_speed

        t = float(t)
        speed = self._speeds.get(t)
        if speed is None:
            if len(self._speeds) >= _SPEEDS_KEPT:
                self._speeds.clear()
            speed = self._speeds[t] = planar_max_speed(self, t)
        return speed

    def speed_bound(self, t0: float, t1: float) -> float:
        """Largest image speed (px/s) over the frame over ``[t0, t1]`` (s): the largest
        :meth:`max_speed` at ``t0``, at the midpoint and at ``t1``.

        Guarantee: an upper bound (up to rounding) when every layer is affine
        with translation, angle and log-scale changing at constant rates (the
        image velocity at a pixel is then affine in time, so the speed is
        convex in time as well as in the pixel, and peaks at an end of the
        interval and at a corner of the frame). For keyframed trajectories the
        speed may peak between the three times, and for planes in perspective
        between the grid's points: there it is an estimate, as good as the
        interval is short against the motion's changes.

        Raises
        ------
        ValueError
            ``t0`` or ``t1`` is not finite, or ``t1 < t0``.
        """
        return speed_at_three_times(self.max_speed, t0, t1)


def render(scene: Scene, t: float, supersampling: int = 1) -> np.ndarray:
    """Render ``scene`` at time ``t`` (s): linear intensity ``(H, W)`` float32."""
    return PlanarRenderer(scene, supersampling).render(t)
