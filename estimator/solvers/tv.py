"""Total-variation and primal-dual building blocks shared by the dense solvers.

A flow field is ``(H, W, 2)`` float64, ``[..., 0]`` along x. Two total
variations are offered, both built on the forward differences of
:func:`forward_gradient` (zero across the last column and row, i.e.
Neumann boundaries):

* isotropic, ``TV(u) = sum_c sum_x |grad u_c(x)|`` (:func:`tv_norm`,
  :func:`tv_denoise`, used by the dense variance solver);
* anisotropic, ``TV_1(u) = sum_c sum_x |d_x u_c(x)| + |d_y u_c(x)|``
  (:func:`anisotropic_tv_norm`, used by the dense surface-matching solver):
  a sum over the edges between neighbouring pixels, each counted once, so it
  is exactly invariant under translations, mirrors and 90-degree rotations
  of the grid (with ``u_x -> -u_x`` under a mirror in x). The isotropic
  norm of *forward* differences is not: mirrored, a forward difference
  becomes a backward one, and the solution moves (measured: 0.1 to 0.2 px
  per dt on average). Its dual set is a box, ``|p| <= lambda`` per entry,
  and its operator is the same gradient, so the step bound below holds.

The dual variable of a flow is ``(H, W, 2, 2)``: ``p[y, x, c, d]`` pairs
with the derivative of component ``c`` along direction ``d`` (0 = x, 1 = y).

The primal-dual scheme is that of Chambolle and Pock, "A first-order
primal-dual algorithm for convex problems with applications to imaging",
J. Math. Imaging Vis. 40 (2011): a dual ascent step on ``grad u`` followed
by projection onto the ball of radius lambda (:func:`project_dual`; the
box ``[-lambda, lambda]`` for the anisotropic TV), a primal step
``u + tau div p`` followed by the proximal map of the data term, and an over-relaxation ``u_bar = u + theta (u - u_old)``. The
forward-difference gradient has operator norm at most ``sqrt(8)``, so
``tau * sigma * 8 <= 1`` guarantees convergence.

Pyramids: :func:`masked_downsample` averages the *defined* values of a
NaN-masked image over the fine pixels that fall in each coarse pixel,
:func:`smoothed_downsample` first blurs the fine level by a Gaussian
(normalised over the defined pixels) so that textures finer than the
coarse grid do not alias, and :func:`upsample_flow` carries a coarse flow
to a finer level (bilinear, divided by the scale, so it stays in fine
pixels per dt).

The iteration kernels sweep rows; on images of at least
:data:`PARALLEL_MIN_PIXELS` they run one band of rows per numba thread. A
row is written by one thread only and reads nothing written in the same
sweep, so the result is the same for every thread count.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from estimator.representation import blur_kernel, gaussian_weights

__all__ = [
    "GRADIENT_NORM_SQUARED",
    "MIN_LEVEL_SIZE",
    "PARALLEL_MIN_PIXELS",
    "anisotropic_tv_norm",
    "band_count",
    "divergence",
    "forward_gradient",
    "masked_downsample",
    "project_dual",
    "pyramid_shapes",
    "smoothed_downsample",
    "tv_denoise",
    "tv_norm",
    "upsample_flow",
]

GRADIENT_NORM_SQUARED = 8.0
"""Upper bound of ``||grad||^2`` for 2-D forward differences: step sizes need ``tau * sigma * 8 <= 1``."""

MIN_LEVEL_SIZE = 16
"""A pyramid level is not built if its height or width would fall below this many pixels (as in scikit-image).

Coarser levels alias fine textures (8 px checker squares are 2 px at 1/4
and 1 px at 1/8) and send the flow to a false match."""

PARALLEL_MIN_PIXELS = 16384
"""Images smaller than this (128 x 128) are swept by one thread: a parallel launch would cost more."""


# --------------------------------------------------------------------------- kernels


@numba.njit(cache=True, nogil=True)
def _divergence_of(px_here, px_left, py_here, py_up, x, y, w, h):
    """Divergence at ``(y, x)`` of an ``h x w`` dual field from its four neighbouring values.

    ``px_here = p_x[y, x]``, ``px_left = p_x[y, x-1]``, ``py_here = p_y[y, x]``,
    ``py_up = p_y[y-1, x]``; values across the border are ignored, which makes
    this minus the adjoint of :func:`forward_gradient`. Kernels pass scalars
    (reading index -1 at the border wraps harmlessly), so the call is cheap.
    """
    d = 0.0
    if x < w - 1:
        d += px_here
    if x > 0:
        d -= px_left
    if y < h - 1:
        d += py_here
    if y > 0:
        d -= py_up
    return d


@numba.njit(cache=True, nogil=True)
def _dual_ascent_row(u_bar, p, y, sigma, radius):
    """Row ``y`` of :func:`_dual_ascent_kernel`."""
    h, w, n_comp = u_bar.shape
    radius_squared = radius * radius
    y_next = y + 1 if y + 1 < h else h - 1
    for x in range(w):
        x_next = x + 1 if x + 1 < w else w - 1
        for c in range(n_comp):
            q0 = p[y, x, c, 0] + sigma * (u_bar[y, x_next, c] - u_bar[y, x, c])
            q1 = p[y, x, c, 1] + sigma * (u_bar[y_next, x, c] - u_bar[y, x, c])
            norm_squared = q0 * q0 + q1 * q1
            if norm_squared > radius_squared:
                shrink = radius / math.sqrt(norm_squared)
                q0 *= shrink
                q1 *= shrink
            p[y, x, c, 0] = q0
            p[y, x, c, 1] = q1


@numba.njit(cache=True, nogil=True)
def _dual_ascent_serial(u_bar, p, sigma, radius):
    for y in range(u_bar.shape[0]):
        _dual_ascent_row(u_bar, p, y, sigma, radius)


@numba.njit(cache=True, nogil=True, parallel=True)
def _dual_ascent_parallel(u_bar, p, sigma, radius, n_bands):
    h = u_bar.shape[0]
    for band in numba.prange(n_bands):
        for y in range(band * h // n_bands, (band + 1) * h // n_bands):
            _dual_ascent_row(u_bar, p, y, sigma, radius)


@numba.njit(cache=True, nogil=True)
def _dual_ascent_kernel(u_bar, p, sigma, radius, n_bands):
    """``p <- proj_{|.| <= radius}(p + sigma grad u_bar)`` per pixel and component, in place.

    The forward difference across the last column (row) is zero: the
    neighbour index is clamped to the pixel itself there. Each row writes
    only itself, so the result does not depend on ``n_bands`` (see
    :func:`band_count`) nor on the thread count.
    """
    if _use_parallel(u_bar.shape[0], u_bar.shape[1], n_bands):
        _dual_ascent_parallel(u_bar, p, sigma, radius, n_bands)
    else:
        _dual_ascent_serial(u_bar, p, sigma, radius)


@numba.njit(cache=True, nogil=True)
def _box_dual_ascent_row(u_bar, p, y, sigma, radius):
    """Row ``y`` of :func:`_box_dual_ascent_kernel`."""
    h, w, n_comp = u_bar.shape
    y_next = y + 1 if y + 1 < h else h - 1
    for x in range(w):
        x_next = x + 1 if x + 1 < w else w - 1
        for c in range(n_comp):
            q0 = p[y, x, c, 0] + sigma * (u_bar[y, x_next, c] - u_bar[y, x, c])
            q1 = p[y, x, c, 1] + sigma * (u_bar[y_next, x, c] - u_bar[y, x, c])
            p[y, x, c, 0] = min(max(q0, -radius), radius)
            p[y, x, c, 1] = min(max(q1, -radius), radius)


@numba.njit(cache=True, nogil=True)
def _box_dual_ascent_serial(u_bar, p, sigma, radius):
    for y in range(u_bar.shape[0]):
        _box_dual_ascent_row(u_bar, p, y, sigma, radius)


@numba.njit(cache=True, nogil=True, parallel=True)
def _box_dual_ascent_parallel(u_bar, p, sigma, radius, n_bands):
    h = u_bar.shape[0]
    for band in numba.prange(n_bands):
        for y in range(band * h // n_bands, (band + 1) * h // n_bands):
            _box_dual_ascent_row(u_bar, p, y, sigma, radius)


@numba.njit(cache=True, nogil=True)
def _box_dual_ascent_kernel(u_bar, p, sigma, radius, n_bands):
    """The dual step of the anisotropic TV: ``p <- clip(p + sigma grad u_bar, -radius, radius)``, in place.

    Each entry is clipped on its own (the box is the dual set of the sum of
    absolute differences). Like :func:`_dual_ascent_kernel`, each row
    writes only itself, so the result does not depend on ``n_bands``.
    """
    if _use_parallel(u_bar.shape[0], u_bar.shape[1], n_bands):
        _box_dual_ascent_parallel(u_bar, p, sigma, radius, n_bands)
    else:
        _box_dual_ascent_serial(u_bar, p, sigma, radius)


@numba.njit(cache=True, nogil=True)
def _use_parallel(h, w, n_bands):
    """Whether an ``h x w`` sweep is worth a parallel launch.

    The parallel kernels run one band of rows per thread (a ``prange`` over
    single rows costs numba more in scheduling than the rows themselves),
    and only on images of at least :data:`PARALLEL_MIN_PIXELS` pixels:
    below that a launch costs more than the sweep.
    """
    return n_bands > 1 and h * w >= PARALLEL_MIN_PIXELS


@numba.njit(cache=True, nogil=True)
def _gradient_kernel(u, out):
    h, w, n_comp = u.shape
    for y in range(h):
        y_next = y + 1 if y + 1 < h else h - 1
        for x in range(w):
            x_next = x + 1 if x + 1 < w else w - 1
            for c in range(n_comp):
                out[y, x, c, 0] = u[y, x_next, c] - u[y, x, c]
                out[y, x, c, 1] = u[y_next, x, c] - u[y, x, c]


@numba.njit(cache=True, nogil=True)
def _divergence_kernel(p, out):
    h, w, n_comp = out.shape
    for y in range(h):
        for x in range(w):
            for c in range(n_comp):
                out[y, x, c] = _divergence_of(p[y, x, c, 0], p[y, x - 1, c, 0], p[y, x, c, 1],
                                              p[y - 1, x, c, 1], x, y, w, h)


@numba.njit(cache=True, nogil=True)
def _project_kernel(p, radius):
    h, w, n_comp = p.shape[0], p.shape[1], p.shape[2]
    for y in range(h):
        for x in range(w):
            for c in range(n_comp):
                norm = math.sqrt(p[y, x, c, 0] ** 2 + p[y, x, c, 1] ** 2)
                if norm > radius:
                    p[y, x, c, 0] *= radius / norm
                    p[y, x, c, 1] *= radius / norm


@numba.njit(cache=True, nogil=True)
def _rof_primal_row(u, u_bar, p, f, y, tau, theta):
    h, w, n_comp = u.shape
    for x in range(w):
        for c in range(n_comp):
            old = u[y, x, c]
            div = _divergence_of(p[y, x, c, 0], p[y, x - 1, c, 0], p[y, x, c, 1], p[y - 1, x, c, 1], x, y, w, h)
            new = (old + tau * div + tau * f[y, x, c]) / (1.0 + tau)
            u[y, x, c] = new
            u_bar[y, x, c] = new + theta * (new - old)


@numba.njit(cache=True, nogil=True)
def _rof_primal_serial(u, u_bar, p, f, tau, theta):
    for y in range(u.shape[0]):
        _rof_primal_row(u, u_bar, p, f, y, tau, theta)


@numba.njit(cache=True, nogil=True, parallel=True)
def _rof_primal_parallel(u, u_bar, p, f, tau, theta, n_bands):
    h = u.shape[0]
    for band in numba.prange(n_bands):
        for y in range(band * h // n_bands, (band + 1) * h // n_bands):
            _rof_primal_row(u, u_bar, p, f, y, tau, theta)


@numba.njit(cache=True, nogil=True)
def _rof_primal_kernel(u, u_bar, p, f, tau, theta, n_bands):
    """Primal step of ``min_u 1/2 |u - f|^2 + TV``: ``u <- (u + tau div p + tau f) / (1 + tau)``."""
    if _use_parallel(u.shape[0], u.shape[1], n_bands):
        _rof_primal_parallel(u, u_bar, p, f, tau, theta, n_bands)
    else:
        _rof_primal_serial(u, u_bar, p, f, tau, theta)


@numba.njit(cache=True, nogil=True)
def _masked_downsample_kernel(values, scale, out_sum, out_count):
    n_ch, h, w = values.shape
    for ch in range(n_ch):
        for y in range(h):
            yc = int(y * scale)
            for x in range(w):
                v = values[ch, y, x]
                if v == v:  # defined (not NaN)
                    xc = int(x * scale)
                    out_sum[ch, yc, xc] += v
                    out_count[ch, yc, xc] += 1.0


@numba.njit(cache=True, nogil=True)
def _upsample_flow_kernel(coarse, scale, out):
    hc, wc, n_comp = coarse.shape
    h, w = out.shape[0], out.shape[1]
    for y in range(h):
        yc = min(max((y + 0.5) * scale - 0.5, 0.0), hc - 1.0)
        y0 = min(int(yc), hc - 1)
        y1 = min(y0 + 1, hc - 1)
        fy = yc - y0
        for x in range(w):
            xc = min(max((x + 0.5) * scale - 0.5, 0.0), wc - 1.0)
            x0 = min(int(xc), wc - 1)
            x1 = min(x0 + 1, wc - 1)
            fx = xc - x0
            for c in range(n_comp):
                v = ((1 - fy) * ((1 - fx) * coarse[y0, x0, c] + fx * coarse[y0, x1, c])
                     + fy * ((1 - fx) * coarse[y1, x0, c] + fx * coarse[y1, x1, c]))
                out[y, x, c] = v / scale


# --------------------------------------------------------------------------- wrappers


def band_count() -> int:
    """Bands of rows for the parallel kernels: one per numba thread."""
    return max(1, numba.get_num_threads())


def _as_flow(flow: np.ndarray, name: str = "flow") -> np.ndarray:
    flow = np.asarray(flow, dtype=np.float64)
    if flow.ndim != 3 or flow.shape[2] != 2 or flow.shape[0] < 1 or flow.shape[1] < 1:
        raise ValueError(f"{name} must have shape (H, W, 2), got {flow.shape}")
    return np.ascontiguousarray(flow)


def _as_dual(p: np.ndarray) -> np.ndarray:
    p = np.asarray(p, dtype=np.float64)
    if p.ndim != 4 or p.shape[2] != 2 or p.shape[3] != 2 or p.shape[0] < 1 or p.shape[1] < 1:
        raise ValueError(f"dual variable must have shape (H, W, 2, 2), got {p.shape}")
    return np.ascontiguousarray(p)


def forward_gradient(flow: np.ndarray) -> np.ndarray:
    """Forward differences of each flow component.

    Parameters
    ----------
    flow : (H, W, 2) float
        Flow field (any unit).

    Returns
    -------
    (H, W, 2, 2) float64
        ``g[y, x, c, 0] = flow[y, x+1, c] - flow[y, x, c]`` (0 in the last
        column), ``g[y, x, c, 1] = flow[y+1, x, c] - flow[y, x, c]`` (0 in the
        last row).
    """
    flow = _as_flow(flow)
    out = np.empty(flow.shape + (2,))
    _gradient_kernel(flow, out)
    return out


def divergence(p: np.ndarray) -> np.ndarray:
    """Discrete divergence, the negative adjoint of :func:`forward_gradient`.

    ``<forward_gradient(u), p> = -<u, divergence(p)>`` for every ``u`` and ``p``.

    Parameters
    ----------
    p : (H, W, 2, 2) float
        Dual field, ``p[y, x, c, d]`` for flow component ``c`` and direction ``d``.

    Returns
    -------
    (H, W, 2) float64
    """
    p = _as_dual(p)
    out = np.empty(p.shape[:3])
    _divergence_kernel(p, out)
    return out


def project_dual(p: np.ndarray, radius: float) -> np.ndarray:
    """Project each 2-vector ``p[y, x, c, :]`` onto the disc of ``radius`` (a copy).

    This is the proximal map of the convex conjugate of ``radius * TV``.
    """
    if not (np.isfinite(radius) and radius >= 0):
        raise ValueError(f"radius must be a finite number >= 0, got {radius!r}")
    p = _as_dual(p).copy()
    _project_kernel(p, float(radius))
    return p


def tv_norm(flow: np.ndarray) -> float:
    """Isotropic total variation ``sum_c sum_x |grad flow_c(x)|`` of a flow (H, W, 2)."""
    g = forward_gradient(flow)
    return float(np.sqrt(g[..., 0] ** 2 + g[..., 1] ** 2).sum())


def anisotropic_tv_norm(flow: np.ndarray) -> float:
    """Anisotropic total variation ``sum_c sum_x |d_x flow_c(x)| + |d_y flow_c(x)|`` of a flow (H, W, 2).

    The sum of the absolute differences across every edge between
    neighbouring pixels (forward differences, Neumann boundaries).
    """
    g = forward_gradient(flow)
    return float(np.abs(g[..., 0]).sum() + np.abs(g[..., 1]).sum())


def tv_denoise(
    flow: np.ndarray, weight: float, n_iterations: int, dual: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Proximal map of ``weight * TV``: ``argmin_u 1/2 |u - flow|^2 + weight TV(u)``.

    Solved by the Chambolle-Pock primal-dual iteration with ``tau = sigma =
    1/sqrt(8)``, warm-started from ``dual`` when given (a solver calling it
    repeatedly keeps the dual between calls).

    Parameters
    ----------
    flow : (H, W, 2) float
        The point to denoise.
    weight : float
        TV weight, ``>= 0``.
    n_iterations : int
        Primal-dual iterations, ``>= 1``.
    dual : (H, W, 2, 2) float, optional
        Initial dual variable; it is not modified.

    Returns
    -------
    denoised : (H, W, 2) float64
    dual : (H, W, 2, 2) float64
        The final dual variable (projected to radius ``weight``).
    """
    f = _as_flow(flow)
    if not (np.isfinite(weight) and weight >= 0):
        raise ValueError(f"weight must be a finite number >= 0, got {weight!r}")
    if int(n_iterations) < 1:
        raise ValueError(f"n_iterations must be >= 1, got {n_iterations!r}")
    if dual is None:
        p = np.zeros(f.shape + (2,))
    else:
        p = project_dual(dual, weight)
        if p.shape[:3] != f.shape:
            raise ValueError(f"dual must have shape {f.shape + (2,)}, got {p.shape}")
    step = 1.0 / math.sqrt(GRADIENT_NORM_SQUARED)
    u = f.copy()
    u_bar = f.copy()
    n_bands = band_count()
    for _ in range(int(n_iterations)):
        _dual_ascent_kernel(u_bar, p, step, float(weight), n_bands)
        _rof_primal_kernel(u, u_bar, p, f, step, 1.0, n_bands)
    return u, p


def pyramid_shapes(shape: tuple[int, int], n_levels: int, scale: float) -> list[tuple[int, int]]:
    """Shapes of a pyramid, finest first.

    Level ``l + 1`` has shape ``ceil(scale * shape_l)``; levels whose height
    or width would fall below :data:`MIN_LEVEL_SIZE` are not built, so fewer
    than ``n_levels`` shapes may be returned (always at least the finest).
    """
    if int(n_levels) < 1:
        raise ValueError(f"n_levels must be >= 1, got {n_levels!r}")
    if not (0.0 < scale < 1.0):
        raise ValueError(f"pyramid scale must be in (0, 1), got {scale!r}")
    shapes = [(int(shape[0]), int(shape[1]))]
    while len(shapes) < int(n_levels):
        h, w = shapes[-1]
        hc, wc = math.ceil(h * scale), math.ceil(w * scale)
        if hc < MIN_LEVEL_SIZE or wc < MIN_LEVEL_SIZE:
            break
        shapes.append((hc, wc))
    return shapes


def masked_downsample(values: np.ndarray, scale: float) -> np.ndarray:
    """Downsample NaN-masked images by the mean of their defined values.

    Fine pixel ``(y, x)`` falls in coarse pixel ``(floor(scale y), floor(scale x))``;
    a coarse pixel is the mean of its defined fine pixels, and undefined
    (NaN) when none is defined. Undefined pixels must not count as zeros:
    that would mix "no event" into the times. On a locally linear surface
    the mean is the value at the block centre, the coarse pixel's own centre
    in the convention of :func:`upsample_flow`, so a time-surface ramp keeps
    its position and gets, per coarse pixel, ``1/scale`` times steeper, just
    as the flow gets ``scale`` times shorter; the mean also averages out
    some of the pixels' timing jitter. The max (the latest event of the
    block, a time surface of coarse pixels) would put each value at a
    corner that depends on the direction of motion, half a fine pixel off
    the centre, and keep every pixel's jitter.

    Parameters
    ----------
    values : (C, H, W) float
        Images, NaN where undefined.
    scale : float
        In (0, 1); the coarse shape is ``ceil(scale * (H, W))``.

    Returns
    -------
    (C, ceil(scale H), ceil(scale W)) float64
    """
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 3:
        raise ValueError(f"values must have shape (C, H, W), got {values.shape}")
    if not (0.0 < scale < 1.0):
        raise ValueError(f"scale must be in (0, 1), got {scale!r}")
    n_ch, h, w = values.shape
    coarse_shape = (n_ch, math.ceil(h * scale), math.ceil(w * scale))
    total = np.zeros(coarse_shape)
    count = np.zeros(coarse_shape)
    _masked_downsample_kernel(np.ascontiguousarray(values), float(scale), total, count)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1.0), np.nan)


def smoothed_downsample(values: np.ndarray, scale: float, sigma: float) -> np.ndarray:
    """Blur NaN-masked images by a Gaussian over their defined pixels, then :func:`masked_downsample`.

    The blur is a normalised convolution, ``G*(v M) / G*M`` with ``M`` the
    defined mask (zero padding, so at the border the kernel is
    renormalised), evaluated at the defined pixels only: the coarse level
    is defined where the fine one was, as with :func:`masked_downsample`. It is
    the anti-aliasing of an image pyramid: with ``sigma = 1 / (2 scale)``
    fine px (1 px for scale 0.5, the classical TV-L1 choice), a texture of a
    period that the coarse grid cannot hold is attenuated instead of folding
    into a false slow pattern (measured: a grating of 8 px period moving
    2.5 px per dt was sent to 17.8 px per dt by a 4-level pyramid of block
    means alone).

    Parameters
    ----------
    values : (C, H, W) float
        Images, NaN where undefined.
    scale : float
        In (0, 1); the coarse shape is ``ceil(scale * (H, W))``.
    sigma : float
        Gaussian standard deviation in fine px, ``>= 0`` (0: no blur).

    Returns
    -------
    (C, ceil(scale H), ceil(scale W)) float64
    """
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 3:
        raise ValueError(f"values must have shape (C, H, W), got {values.shape}")
    taps = gaussian_weights(sigma)
    if taps.size == 1:
        return masked_downsample(values, scale)
    blurred = np.empty_like(values)
    scratch = np.empty(values.shape[1:])
    total = np.empty(values.shape[1:])
    everywhere = None  # the normaliser of a channel without undefined pixels, computed once
    for c in range(values.shape[0]):
        defined = ~np.isnan(values[c])
        blur_kernel(np.where(defined, values[c], 0.0), taps, scratch, total)
        if defined.all():
            if everywhere is None:
                everywhere = np.empty(values.shape[1:])
                blur_kernel(np.ones(values.shape[1:]), taps, scratch, everywhere)
            blurred[c] = total / everywhere
        else:
            norm = np.empty(values.shape[1:])
            blur_kernel(defined.astype(np.float64), taps, scratch, norm)
            blurred[c] = np.where(defined, total / np.where(defined, norm, 1.0), np.nan)
    return masked_downsample(blurred, scale)


def upsample_flow(flow: np.ndarray, fine_shape: tuple[int, int], scale: float) -> np.ndarray:
    """Carry a coarse flow to the next finer level.

    Fine pixel ``y`` samples the coarse flow at ``(y + 0.5) scale - 0.5``
    (pixel centres aligned, clamped at the border), bilinearly, and the
    result is divided by ``scale`` so it is in fine pixels.

    Parameters
    ----------
    flow : (h, w, 2) float
        Coarse flow in coarse pixels per dt.
    fine_shape : (H, W)
        Shape of the finer level.
    scale : float
        Coarse size over fine size, in (0, 1).

    Returns
    -------
    (H, W, 2) float64
        Flow in fine pixels per dt.
    """
    flow = _as_flow(flow)
    if not (0.0 < scale < 1.0):
        raise ValueError(f"scale must be in (0, 1), got {scale!r}")
    out = np.empty((int(fine_shape[0]), int(fine_shape[1]), 2))
    _upsample_flow_kernel(flow, float(scale), out)
    return out
