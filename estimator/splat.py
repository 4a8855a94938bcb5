"""Where a warped event lands, and how the Gaussian splat spreads its vote.

Every image of warped events moves event ``k`` of a window to
``x' = x_k - scale_k * u``, with ``scale_k = (t_k - t_ref) / dt`` and ``u``
in pixels per ``dt``: :func:`warped_position` (or :func:`warped_point`, the
same arithmetic for a pixel read once for all of its events), the one place
that warps.
The kernels take the events in runs that share a flow (all events for one
flow, the events of each pixel for a field, of each block for the dense
solver's levels; :func:`estimator.representation.event_flows`). It then
spreads the event's unit vote over the pixels near ``x'`` by one of
:data:`SPLATS`:

* ``"bilinear"``: over the four pixels around ``x'`` by bilinear weights
  (:func:`estimator.representation.vote_kernel`), then blurs the image by a
  Gaussian of ``sigma`` px. The image is piecewise linear in ``x'``: an
  event whose ``x'`` sits on a pixel row or column spreads nothing across
  it, so its contribution to the variance is larger there than between
  pixels, and a flow component of exactly 0 (every event on its own row)
  is rewarded. Measured (``tests/test_variance_splat.py``): on a 128 x 96
  crop of the brick photograph translating at (0.92, 0.39) px per dt the
  variance's grid minimum is (0.88, 0.00) at sigma 1 and 2; on exact events
  of a sharp checkered rectangle at that flow it is (0.87, 0.41); moving
  every event by the same sub-pixel amount changes the variance by up to
  5 % at sigma 1 (1.3 % at 2).
* ``"gaussian"``: over the ``2 r x 2 r`` pixel centres around ``x'``
  (``r = ceil(GAUSSIAN_TRUNCATE * sigma)``, :func:`gaussian_radius`) by the
  weights of a Gaussian of ``sigma`` px evaluated at each pixel centre, per
  axis ``exp(-d**2 / (2 sigma**2))`` at distance ``d``, lowered by the
  parabola ``e (1 + (r**2 - d**2) / (2 sigma**2))`` (``e`` its value at
  ``r``, 3e-4 at 4 sigma) that meets it with the same value and slope at
  ``d = r``: a pixel enters and leaves the support with zero weight and
  zero slope, so the image, and the variance, have a continuous gradient in
  ``x'``, with no kink where ``x'`` crosses a pixel row or column. The
  weights are normalised so that each event's total weight is exactly 1,
  as a bilinear vote's is (mass falling outside the image is lost in
  both). No blur follows: the splat is the blur. The sum over pixel
  centres of a product of two such Gaussians depends on the sub-pixel
  position of their midpoint only by about ``2 exp(-pi**2 sigma**2)``
  relative (Poisson summation), so the variance hardly changes when every
  event moves by the same sub-pixel amount (measured: 4e-5 at sigma 1,
  3e-6 at 2; but 0.24 at 0.5 px, where the splat is too narrow to be
  shift invariant), and no flow is favoured for putting events on pixel
  centres: on the checkered rectangle above the grid minimum is the true
  flow, on the brick crop (0.90, 0.22) at sigma 1 and (0.90, 0.14) at 2
  (the rest of that error is the photograph's smooth profiles, not the
  splat's). The normalisation makes the image's total, hence its mean,
  independent of the flow away from the border (the shift invariance of
  the sum of squares comes from the width, not from it); left unnormalised
  (the continuous Gaussian's ``1 / (2 pi sigma**2)``), the total would
  ripple with the sampling and the truncation too, and the image would not
  be on the bilinear image's scale. A bilinear vote costs 4 additions per
  event, a Gaussian one ``4 r**2`` (64 at 1 px) and 4 exponentials: about
  15 times the time.

The kernels are internal to the estimator (importable, not in ``__all__``)
and assume validated input; :func:`validate_splat` validates a splat's name
and width.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = [
    "DEFAULT_SPLAT", "GAUSSIAN_TRUNCATE", "MIN_GAUSSIAN_SIGMA", "SPLATS", "gaussian_constants", "gaussian_radius",
    "validate_splat",
]

SPLATS = ("bilinear", "gaussian")
"""Names of the ways an event's vote is spread over pixels (see the module docstring)."""

DEFAULT_SPLAT = "bilinear"
"""The splat of every image of warped events unless told otherwise: the variance loss, its
registry entry, :func:`~estimator.representation.image_of_warped_events`, the flow warp loss and
the dense variance solver all take their default from here, so switching is this one line."""

MIN_GAUSSIAN_SIGMA = 0.1
"""Narrowest Gaussian splat, px. Below it the weights of a pixel's neighbours span more than
``e**50`` and underflow: the splat is nearest-pixel voting, with none of the smoothness it is for."""

GAUSSIAN_TRUNCATE = 4.0
"""The Gaussian splat reaches this many sigmas (as the bilinear splat's blur does,
:data:`estimator.representation.BLUR_TRUNCATE`)."""


def validate_splat(splat: str, sigma: float) -> str:
    """Check a splat's name and Gaussian width; return the name.

    Parameters
    ----------
    splat : str
        One of :data:`SPLATS`.
    sigma : float
        Gaussian width in px: the blur after a bilinear vote, ``>= 0``; the
        splat itself for ``"gaussian"``, ``>= MIN_GAUSSIAN_SIGMA``.

    Raises
    ------
    ValueError
        Naming the bad value.
    """
    if splat not in SPLATS:
        raise ValueError(f"splat must be one of {SPLATS}, got {splat!r}")
    if not (math.isfinite(sigma) and sigma >= 0):
        raise ValueError(f"sigma must be a finite blur width >= 0 in pixels, got {sigma!r}")
    if splat == "gaussian" and sigma < MIN_GAUSSIAN_SIGMA:
        raise ValueError(f"the gaussian splat needs sigma >= {MIN_GAUSSIAN_SIGMA} px, got {sigma!r}")
    return splat


def gaussian_radius(sigma: float) -> int:
    """Half the side, in pixels, of the square of pixels a Gaussian splat of ``sigma`` px reaches."""
    return max(1, math.ceil(GAUSSIAN_TRUNCATE * sigma))


@numba.njit(cache=True, nogil=True)
def warped_position(x, y, scale, k, u, v):
    """Position ``(x', y')`` of event ``k`` warped to ``t_ref`` by the flow ``(u, v)``: ``x' = x - scale * u``, px."""
    return x[k] - scale[k] * u, y[k] - scale[k] * v


@numba.njit(cache=True, nogil=True)
def warped_point(x, y, scale, u, v):
    """:func:`warped_position` of an event at pixel ``(x, y)`` with ``scale = (t - t_ref) / dt``: the same arithmetic.

    For kernels that read a pixel once for all of its events.
    """
    return x - scale * u, y - scale * v


def gaussian_constants(sigma: float, radius: int) -> tuple[float, float, np.ndarray]:
    """``(spread, edge, ratio)`` of a Gaussian splat, for :func:`gaussian_taps`.

    ``spread = 1 / (2 sigma**2)`` (px**-2), ``edge = exp(-spread radius**2)``
    (the Gaussian at the truncation radius), and ``ratio[m]`` the factor from
    tap ``m`` to tap ``m + 1`` at fraction 0, ``exp(-spread (2 (m - radius + 1) + 1))``.
    """
    spread = 0.5 / (sigma * sigma)
    offsets = np.arange(2 * radius, dtype=np.float64) - radius + 1
    return spread, math.exp(-spread * radius * radius), np.exp(-spread * (2.0 * offsets + 1.0))


@numba.njit(cache=True, nogil=True)
def gaussian_taps(frac, radius, spread, edge, ratio, weights):
    """Weights of the ``2 radius`` pixels ``i0 - radius + 1 ... i0 + radius`` around ``i0 + frac``, into ``weights``.

    ``frac`` is in ``[0, 1)``; ``spread, edge, ratio`` are those of
    :func:`gaussian_constants`. Tap ``m`` lies at ``d = m - radius + 1 - frac``
    from the position and weighs ``exp(-spread d**2) - edge (1 + spread
    (radius**2 - d**2))``, normalised so that the taps sum to 1. Each tap's
    Gaussian is the previous one's times ``ratio[m - 1] exp(2 spread frac)``,
    so an axis costs two exponentials, not ``2 radius``.
    """
    g = math.exp(-spread * (radius - 1 + frac) ** 2)
    step = math.exp(2.0 * spread * frac)
    total = 0.0
    for m in range(2 * radius):
        d = m - radius + 1 - frac
        weights[m] = max(0.0, g - edge * (1.0 + spread * (radius * radius - d * d)))  # 0, not -1e-20, at the edge
        total += weights[m]
        g *= ratio[m] * step
    inverse = 1.0 / total
    for m in range(2 * radius):
        weights[m] *= inverse


@numba.njit(cache=True, nogil=True)
def gaussian_taps_and_slopes(frac, radius, spread, edge, ratio, weights, slopes):
    """:func:`gaussian_taps`, and into ``slopes`` their derivatives with respect to the position (per px)."""
    g = math.exp(-spread * (radius - 1 + frac) ** 2)
    step = math.exp(2.0 * spread * frac)
    total = 0.0
    total_slope = 0.0
    for m in range(2 * radius):
        d = m - radius + 1 - frac
        weights[m] = max(0.0, g - edge * (1.0 + spread * (radius * radius - d * d)))
        total += weights[m]
        # d(weight)/dd = -2 spread d (g - edge), and d(d)/d(position) = -1
        slopes[m] = 2.0 * spread * d * (g - edge)
        total_slope += slopes[m]
        g *= ratio[m] * step
    inverse = 1.0 / total
    for m in range(2 * radius):
        weights[m] *= inverse
        slopes[m] = (slopes[m] - weights[m] * total_slope) * inverse


@numba.njit(cache=True, nogil=True)
def gaussian_cell(xs, ys, radius, h, w):
    """The square of pixels a Gaussian splat at ``(xs, ys)`` reaches in an ``h x w`` image.

    Returns ``(inside, col0, row0, fx, fy)``: pixel ``(col0, row0)`` is the
    square's top-left, ``fx, fy`` the fractional parts of the position;
    ``inside`` is False when no pixel of the square is in the image.
    """
    if not (-radius <= xs < w - 1 + radius and -radius <= ys < h - 1 + radius):
        return False, 0, 0, 0.0, 0.0
    i0 = int(math.floor(xs))
    j0 = int(math.floor(ys))
    return True, i0 - radius + 1, j0 - radius + 1, xs - i0, ys - j0


@numba.njit(cache=True, nogil=True)
def gaussian_splat_kernel(x, y, scale, starts, flow_x, flow_y, spread, edge, ratio, image):
    """Add the Gaussian splats of the events warped to ``t_ref`` to ``image`` (H, W), C-contiguous.

    ``x, y`` are the events' pixels, ``scale`` their ``(t - t_ref) / dt``.
    The events come in runs that share a flow: run ``r``, events
    ``starts[r]`` to ``starts[r + 1]``, moves by ``(flow_x[r], flow_y[r])``.
    ``spread, edge, ratio`` are those of :func:`gaussian_constants`
    (``2 radius = len(ratio)`` taps per axis).
    """
    h, w = image.shape
    flat = image.reshape(-1)
    n = ratio.shape[0]
    radius = n // 2
    wx = np.empty(n)
    wy = np.empty(n)
    for run in range(flow_x.shape[0]):
        u = flow_x[run]
        v = flow_y[run]
        for k in range(starts[run], starts[run + 1]):
            xs, ys = warped_position(x, y, scale, k, u, v)
            inside, col0, row0, fx, fy = gaussian_cell(xs, ys, radius, h, w)
            if not inside:
                continue
            gaussian_taps(fx, radius, spread, edge, ratio, wx)
            gaussian_taps(fy, radius, spread, edge, ratio, wy)
            if col0 >= 0 and row0 >= 0 and col0 + n <= w and row0 + n <= h:  # the whole square: unsigned indices
                corner = np.uint64(row0) * np.uint64(w) + np.uint64(col0)
                for a in range(n):
                    weight = wy[a]
                    for b in range(np.uint64(n)):  # vectorises, as no index can be negative
                        flat[corner + b] += weight * wx[b]
                    corner += np.uint64(w)
                continue
            b_lo, b_hi = max(0, -col0), min(n, w - col0)
            for a in range(max(0, -row0), min(n, h - row0)):
                weight = wy[a]
                row = image[row0 + a]
                for b in range(b_lo, b_hi):
                    row[col0 + b] += weight * wx[b]
