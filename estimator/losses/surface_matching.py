"""The surface-matching loss of Nagata, Sekikawa and Aoki (Sensors 2021).

For time surfaces ``S_p`` at ``t0`` and ``S'_p`` at ``t0 + dt`` (both relative
to their own reference time, read by one
:class:`~estimator.representation.SurfaceVariant`) and a flow ``u`` in px per ``dt``,

    L(u) = sum_p sum_x rho(S'_p(x + u(x)) - S_p(x)),

with ``S'_p`` sampled bilinearly in the cell ``(i0, j0) = x + (floor(u),
floor(v))`` with the weights from the fractions ``u - floor(u)``,
``v - floor(v)`` (so the cell follows the flow alone, the same for every
pixel of a single flow). Which terms ``(p, x)`` take part follows the
variant's rule for undefined pixels:

* ``undefined="masked"`` (the paper's ``"paper"``, and
  ``"normalised_convolution"``): ``S_p(x)`` is defined and all four
  neighbours ``S'_p[j0 + {0, 1}, i0 + {0, 1}]`` lie in the image and are
  defined -- even a neighbour whose bilinear weight is zero. Within one
  pixel cell of ``x + u(x)`` the set of terms is fixed and ``L`` is smooth;
  it jumps where ``x + u(x)`` crosses a pixel row or column and the set of
  terms changes. The sum rewards flows that push terms out of the set (off
  the defined pixels or the image): measured, this gives dozens of local
  minima on photographs.
* ``undefined="oldest"`` (every ``"filled..."`` variant): every pixel of the
  image takes part, and a neighbour beyond the image reads the nearest
  image pixel (the border is replicated). ``L`` is then continuous in
  ``u`` everywhere, smooth inside each cell.

The gradient is the exact derivative of the bilinear interpolant inside the
cell ``(i0, j0)``: at a cell border it is the one-sided derivative from that
cell. A window where no term takes part has loss 0.0 and zero gradient.

The sum is the paper's loss. ``normalise=True`` divides the value and the
gradient by the number of terms taking part (a mean, which does not reward
flows that push the surfaces apart); it is a named option, never the
default.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

from estimator.losses.robust import _SUM_FASTMATH, _rho_and_derivative, _sum_rho_of_difference, get_rho
from estimator.representation import TimeSurfaces, as_flow

__all__ = ["SurfaceMatchingLoss", "surface_matching_loss"]


class SurfaceMatchingLoss:
    """Surface-matching loss of two time surfaces, as a function of the flow.

    Parameters
    ----------
    surface : TimeSurfaces
        ``S``, built at ``t0``.
    shifted : TimeSurfaces
        ``S'``, built at ``t0 + dt`` with the same window, same shape and the
        same :class:`~estimator.representation.SurfaceVariant`, whose
        ``undefined`` rule decides which terms take part (module docstring).
    rho : str
        Robust penalty by name, see :mod:`estimator.losses.robust` (keyword only, like ``normalise``).
    normalise : bool
        Divide by the number of terms taking part (default: the paper's sum).

    Calling it with a flow ``(2,)`` or ``(H, W, 2)`` in px per ``dt`` returns
    ``(loss, gradient)``, the gradient shaped like the flow and in the unit
    of the surfaces (seconds, or ``tau`` with ``normalise_time``) per pixel.
    """

    name = "surface_matching"

    def __init__(
        self, surface: TimeSurfaces, shifted: TimeSurfaces, *, rho: str = "l1", normalise: bool = False,
    ) -> None:
        for label, s in (("surface", surface), ("shifted", shifted)):
            if not isinstance(s, TimeSurfaces):
                raise TypeError(f"{label} must be a TimeSurfaces, got {type(s).__name__}")
        if surface.shape != shifted.shape:
            raise ValueError(f"surface and shifted must have the same shape, got {surface.shape} and {shifted.shape}")
        if surface.variant != shifted.variant:
            raise ValueError(
                f"surface and shifted must follow the same variant, got {surface.variant} and {shifted.variant}"
            )
        self.rho = get_rho(rho)
        self.normalise = bool(normalise)
        self.variant = surface.variant
        self.shape = surface.shape
        self._extend = surface.variant.extends_border
        self._surface = np.ascontiguousarray(surface.values)
        self._shifted = np.ascontiguousarray(shifted.values)
        channel, row, col = np.nonzero(surface.defined)
        self._channel = channel.astype(np.int64)
        self._row = row.astype(np.int64)
        self._col = col.astype(np.int64)
        self._value = np.ascontiguousarray(surface.values[channel, row, col])

    def __call__(self, flow: Any) -> tuple[float, np.ndarray]:
        u = as_flow(flow, self.shape)
        if u.ndim == 1:
            grad = np.zeros(2)
            value, terms = _single_flow_kernel(
                self._surface, self._shifted, u[0], u[1], self._extend, self.rho.kind, self.rho.eps, grad,
            )
            return self._normalised(value, grad, terms)
        flow_x = np.ascontiguousarray(u[self._row, self._col, 0])
        flow_y = np.ascontiguousarray(u[self._row, self._col, 1])
        grad_x = np.zeros_like(flow_x)
        grad_y = np.zeros_like(flow_y)
        value, terms = _per_pixel_kernel(
            self._channel, self._row, self._col, self._value, self._shifted,
            flow_x, flow_y, self._extend, self.rho.kind, self.rho.eps, grad_x, grad_y,
        )
        h, w = self.shape
        pixel = self._row * w + self._col
        grad = np.stack([np.bincount(pixel, grad_x, h * w), np.bincount(pixel, grad_y, h * w)], axis=-1)
        return self._normalised(value, grad.reshape(h, w, 2), terms)

    def evaluate_grid(self, grid_u: np.ndarray, grid_v: np.ndarray) -> np.ndarray:
        """Loss at every single flow ``(grid_u[i], grid_v[j])``: a (len(grid_v), len(grid_u)) array.

        Flows are grouped by their fractional parts: for each pair of
        fractions the shifted surface is interpolated once, on a padded grid
        that covers every integer offset, and each flow of the pair then
        costs one look-up per pixel. A grid whose step divides 1 (0.25, 0.5,
        1) has few fractions and is cheap.
        """
        h, w = self.shape
        int_u, frac_u, which_u = _split_offsets(grid_u, w)
        int_v, frac_v, which_v = _split_offsets(grid_v, h)
        out = np.empty((int_v.shape[0], int_u.shape[0]))
        _grid_kernel(
            self._surface, self._shifted, int_u, frac_u, which_u, int_v, frac_v, which_v, self._extend,
            self.rho.kind, self.rho.eps, self.normalise, out,
        )
        return out

    def _normalised(self, value: float, grad: np.ndarray, terms: float) -> tuple[float, np.ndarray]:
        scale = 1.0 / terms if (self.normalise and terms > 0) else 1.0
        return float(value * scale), grad * scale


def _split_offsets(grid: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Integer parts (int64), distinct fractional parts, and each flow's fraction index.

    Integer parts are clipped to ``[-size, size]``: a shift of a whole image
    size or more leaves no term (masked), or reads the border alone whatever
    the fraction (replicated border), either way.
    """
    g = np.asarray(grid, dtype=np.float64).reshape(-1)
    if not np.all(np.isfinite(g)):
        raise ValueError(f"grid flows must be finite px per dt, got {g[~np.isfinite(g)][:3]}")
    whole = np.floor(g)
    fractions = np.unique(g - whole)
    which = np.searchsorted(fractions, g - whole)
    return np.clip(whole, -size, size).astype(np.int64), fractions, which.astype(np.int64)


def surface_matching_loss(
    surface: TimeSurfaces, shifted: TimeSurfaces, flow: Any, *, rho: str = "l1", normalise: bool = False,
) -> tuple[float, np.ndarray]:
    """Surface-matching loss ``sum_p sum_x rho(S'_p(x + u(x)) - S_p(x))`` and its exact gradient.

    Parameters
    ----------
    surface : TimeSurfaces
        ``S`` at ``t0``, values (2, H, W) relative to ``t0`` (NaN where undefined).
    shifted : TimeSurfaces
        ``S'`` at ``t0 + dt``, same shape and variant.
    flow : (2,) or (H, W, 2) array_like
        Flow in px per ``dt``: one for the whole image (patch) or one per pixel ``[y, x]``.
    rho : str
        Robust penalty: ``"l1"`` (default, the paper's), ``"charbonnier"`` or ``"l2"`` (keyword only).
    normalise : bool
        Mean over the terms taking part instead of the paper's sum.

    Returns
    -------
    loss : float
        Sum (or mean) of ``rho`` over the terms taking part (rules in the module docstring).
    gradient : float64 array shaped like ``flow``
        ``dL/du``, exact for the bilinear interpolant (one-sided at cell borders).
    """
    return SurfaceMatchingLoss(surface, shifted, rho=rho, normalise=normalise)(flow)


@numba.njit(cache=True, nogil=True, inline="always", fastmath=_SUM_FASTMATH, error_model="numpy")
def _row_terms(kind, eps, top, bottom, surface_row, fx, fy):
    """Terms of one row for one flow: loss, count, d/du, d/dv.

    ``top``, ``bottom``: rows ``j0`` and ``j0 + 1`` of ``S'_c`` from column
    ``i0`` of the row's first pixel, one longer than ``surface_row``. A term
    whose residual is NaN (``S`` or a neighbour undefined) is dropped.
    """
    total = 0.0
    terms = 0.0
    grad_u = 0.0
    grad_v = 0.0
    for x in range(surface_row.shape[0]):
        a = top[x]
        b = top[x + 1]
        c = bottom[x]
        d = bottom[x + 1]
        upper = a + fx * (b - a)
        lower = c + fx * (d - c)
        r = upper + fy * (lower - upper) - surface_row[x]
        defined = r == r
        penalty, slope = _rho_and_derivative(kind, eps, r)
        total += penalty if defined else 0.0
        terms += 1.0 if defined else 0.0
        grad_u += slope * ((1.0 - fy) * (b - a) + fy * (d - c)) if defined else 0.0
        grad_v += slope * (lower - upper) if defined else 0.0
    return total, terms, grad_u, grad_v


@numba.njit(cache=True, nogil=True)
def _replicated_row(row, start, out):
    """``out[k] = row[clamp(start + k, 0, len(row) - 1)]``: a row read past its ends by replication."""
    w = row.shape[0]
    for k in range(out.shape[0]):
        out[k] = row[min(max(start + k, 0), w - 1)]


@numba.njit(cache=True, nogil=True, fastmath=_SUM_FASTMATH, error_model="numpy")
def _single_flow_kernel(surface, shifted, u, v, extend, kind, eps, grad):
    """Loss and number of terms for one flow (u, v); gradient into ``grad`` (2,).

    One flow gives every pixel the same cell offset ``floor(u), floor(v)`` and
    the same bilinear weights, so the sum runs over contiguous row slices
    (with ``extend``, over every pixel, the rows read by replication past the border).
    """
    n_channels, h, w = surface.shape
    total = 0.0
    terms = 0.0
    grad[:] = 0.0
    if extend:
        iu = int(np.floor(min(max(u, -w), float(w))))  # beyond, only the border is read: the same value
        iv = int(np.floor(min(max(v, -h), float(h))))
        fx = u - np.floor(u)
        fy = v - np.floor(v)
        top = np.empty(w + 1)
        bottom = np.empty(w + 1)
        for c in range(n_channels):
            for y in range(h):
                _replicated_row(shifted[c, min(max(y + iv, 0), h - 1)], iu, top)
                _replicated_row(shifted[c, min(max(y + iv + 1, 0), h - 1)], iu, bottom)
                row_total, row_terms, row_u, row_v = _row_terms(kind, eps, top, bottom, surface[c, y], fx, fy)
                total += row_total
                terms += row_terms
                grad[0] += row_u
                grad[1] += row_v
        return total, terms
    if not (-w < u < w and -h < v < h):  # no term; also keeps int() below in range
        return total, terms
    iu = int(np.floor(u))
    iv = int(np.floor(v))
    fx = u - iu
    fy = v - iv
    x_lo, x_hi = max(0, -iu), min(w, w - 1 - iu)
    if x_hi <= x_lo:
        return total, terms
    for c in range(n_channels):
        for y in range(max(0, -iv), min(h, h - 1 - iv)):
            j0 = y + iv
            row_total, row_terms, row_u, row_v = _row_terms(
                kind, eps, shifted[c, j0, x_lo + iu:x_hi + iu + 1], shifted[c, j0 + 1, x_lo + iu:x_hi + iu + 1],
                surface[c, y, x_lo:x_hi], fx, fy,
            )
            total += row_total
            terms += row_terms
            grad[0] += row_u
            grad[1] += row_v
    return total, terms


@numba.njit(cache=True, nogil=True)
def _interpolate_padded(shifted, fx, fy, ix0, iy0, extend, padded):
    """``padded[c, j, i]``: bilinear ``S'_c`` at ``(i + ix0 + fx, j + iy0 + fy)``.

    A neighbour beyond the image is NaN, or with ``extend`` the nearest image pixel.
    """
    h, w = shifted.shape[1], shifted.shape[2]
    for c in range(padded.shape[0]):
        for j in range(padded.shape[1]):
            j0 = j + iy0
            for i in range(padded.shape[2]):
                i0 = i + ix0
                if extend:
                    ja, jb = min(max(j0, 0), h - 1), min(max(j0 + 1, 0), h - 1)
                    ia, ib = min(max(i0, 0), w - 1), min(max(i0 + 1, 0), w - 1)
                elif j0 < 0 or i0 < 0 or j0 + 1 >= h or i0 + 1 >= w:
                    padded[c, j, i] = np.nan
                    continue
                else:
                    ja, jb, ia, ib = j0, j0 + 1, i0, i0 + 1
                a = shifted[c, ja, ia]
                b = shifted[c, ja, ib]
                cc = shifted[c, jb, ia]
                d = shifted[c, jb, ib]
                top = a + fx * (b - a)
                bottom = cc + fx * (d - cc)
                padded[c, j, i] = top + fy * (bottom - top)


@numba.njit(cache=True, nogil=True, fastmath=_SUM_FASTMATH, error_model="numpy")
def _grid_kernel(surface, shifted, int_u, frac_u, which_u, int_v, frac_v, which_v, extend, kind, eps, normalise,
                 out):
    n_channels, h, w = surface.shape
    ix0, iy0 = int_u.min(), int_v.min()
    padded = np.empty((n_channels, h + int_v.max() - iy0, w + int_u.max() - ix0))
    for a in range(frac_v.shape[0]):
        for b in range(frac_u.shape[0]):
            _interpolate_padded(shifted, frac_u[b], frac_v[a], ix0, iy0, extend, padded)
            for jv in range(int_v.shape[0]):
                if which_v[jv] != a:
                    continue
                oy = int_v[jv] - iy0
                for iu in range(int_u.shape[0]):
                    if which_u[iu] != b:
                        continue
                    ox = int_u[iu] - ix0
                    total = 0.0
                    terms = 0.0
                    for c in range(n_channels):
                        for y in range(h):
                            row_total, row_terms = _sum_rho_of_difference(
                                kind, eps, padded[c, y + oy, ox:ox + w], surface[c, y],
                            )
                            total += row_total
                            terms += row_terms
                    out[jv, iu] = total / terms if (normalise and terms > 0) else total


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _per_pixel_kernel(channel, row, col, value, shifted, flow_x, flow_y, extend, kind, eps, grad_x, grad_y):
    """Loss and number of terms for a flow per term ``k`` (at pixel ``row[k], col[k]``)."""
    h, w = shifted.shape[1], shifted.shape[2]
    total = 0.0
    terms = 0.0
    for k in range(value.shape[0]):
        whole_u = np.floor(flow_x[k])
        whole_v = np.floor(flow_y[k])
        fx = flow_x[k] - whole_u
        fy = flow_y[k] - whole_v
        if extend:  # clamp first: beyond the image only the border is read
            i0 = int(min(max(col[k] + whole_u, -1.0), float(w)))
            j0 = int(min(max(row[k] + whole_v, -1.0), float(h)))
            ia, ib = min(max(i0, 0), w - 1), min(max(i0 + 1, 0), w - 1)
            ja, jb = min(max(j0, 0), h - 1), min(max(j0 + 1, 0), h - 1)
        elif not (0 <= col[k] + whole_u < w - 1 and 0 <= row[k] + whole_v < h - 1):
            continue
        else:
            ia = col[k] + int(whole_u)
            ja = row[k] + int(whole_v)
            ib, jb = ia + 1, ja + 1
        c = channel[k]
        a = shifted[c, ja, ia]
        b = shifted[c, ja, ib]
        cc = shifted[c, jb, ia]
        d = shifted[c, jb, ib]
        top = a + fx * (b - a)
        bottom = cc + fx * (d - cc)
        r = top + fy * (bottom - top) - value[k]
        if np.isnan(r):
            continue
        penalty, slope = _rho_and_derivative(kind, eps, r)
        total += penalty
        terms += 1.0
        grad_x[k] = slope * ((1.0 - fy) * (b - a) + fy * (d - cc))
        grad_y[k] = slope * (bottom - top)
    return total, terms
