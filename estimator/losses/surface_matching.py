"""The surface-matching loss of Nagata, Sekikawa and Aoki (Sensors 2021).

For time surfaces ``S_p`` at ``t0`` and ``S'_p`` at ``t0 + dt`` (both relative
to their own reference time) and a flow ``u`` in px per ``dt``,

    L(u) = sum_p sum_x rho(S'_p(x + u(x)) - S_p(x)),

with ``S'_p`` sampled bilinearly. A term ``(p, x)`` takes part when

* ``S_p(x)`` is defined, and
* with ``(X, Y) = x + u(x)``, ``i0 = floor(X)``, ``j0 = floor(Y)``, all four
  neighbours ``S'_p[j0 + {0, 1}, i0 + {0, 1}]`` lie in the image and are
  defined -- even a neighbour whose bilinear weight is zero.

Within one pixel cell of ``x + u(x)`` the set of terms is fixed and every term
is a smooth function of ``u``, so ``L`` is smooth there and finite everywhere;
it jumps where ``x + u(x)`` crosses a pixel row or column and the set of
terms changes. The gradient is the exact derivative of the bilinear
interpolant inside the cell ``(i0, j0)``: at a cell border it is the one-sided
derivative from that cell. A window where no term takes part has loss 0.0
and zero gradient.

The sum is the paper's loss. ``normalise=True`` divides the value and the
gradient by the number of terms taking part (a mean, which does not reward
flows that push the surfaces apart); it is a named option, never the
default.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

from estimator.losses.robust import get_rho, rho_and_derivative
from estimator.representation import TimeSurfaces, as_flow

__all__ = ["SurfaceMatchingLoss", "surface_matching_loss"]


class SurfaceMatchingLoss:
    """Surface-matching loss of two time surfaces, as a function of the flow.

    Parameters
    ----------
    surface : TimeSurfaces
        ``S``, built at ``t0``.
    shifted : TimeSurfaces
        ``S'``, built at ``t0 + dt`` with the same window, same shape.
    rho : str
        Robust penalty by name, see :mod:`estimator.losses.robust`.
    normalise : bool
        Divide by the number of terms taking part (default: the paper's sum).

    Calling it with a flow ``(2,)`` or ``(H, W, 2)`` in px per ``dt`` returns
    ``(loss, gradient)``, the gradient shaped like the flow and in seconds
    (of ``rho``'s argument) per pixel.
    """

    name = "surface_matching"

    def __init__(
        self, surface: TimeSurfaces, shifted: TimeSurfaces, rho: str = "l1", normalise: bool = False,
    ) -> None:
        for label, s in (("surface", surface), ("shifted", shifted)):
            if not isinstance(s, TimeSurfaces):
                raise TypeError(f"{label} must be a TimeSurfaces, got {type(s).__name__}")
        if surface.shape != shifted.shape:
            raise ValueError(f"surface and shifted must have the same shape, got {surface.shape} and {shifted.shape}")
        self.rho = get_rho(rho)
        self.normalise = bool(normalise)
        self.shape = surface.shape
        self._shifted = np.ascontiguousarray(shifted.values)
        channel, row, col = np.nonzero(surface.defined)
        self._channel = channel.astype(np.int64)
        self._row = row.astype(np.int64)
        self._col = col.astype(np.int64)
        self._value = np.ascontiguousarray(surface.values[channel, row, col])
        self._dense = np.ascontiguousarray(surface.values)

    def __call__(self, flow: Any) -> tuple[float, np.ndarray]:
        u = as_flow(flow, self.shape)
        if u.ndim == 1:
            flow_x, flow_y = u[:1].copy(), u[1:].copy()
        else:
            flow_x = np.ascontiguousarray(u[self._row, self._col, 0])
            flow_y = np.ascontiguousarray(u[self._row, self._col, 1])
        grad_x = np.zeros_like(flow_x)
        grad_y = np.zeros_like(flow_y)
        value, terms = _loss_kernel(
            self._channel, self._row, self._col, self._value, self._shifted,
            flow_x, flow_y, self.rho.kind, self.rho.eps, grad_x, grad_y,
        )
        scale = 1.0 / terms if (self.normalise and terms > 0) else 1.0
        if u.ndim == 1:
            return float(value * scale), np.array([grad_x[0], grad_y[0]]) * scale
        h, w = self.shape
        pixel = self._row * w + self._col
        grad = np.stack(
            [np.bincount(pixel, grad_x, h * w), np.bincount(pixel, grad_y, h * w)], axis=-1,
        )
        return float(value * scale), grad.reshape(h, w, 2) * scale

    def evaluate_grid(self, grid_u: np.ndarray, grid_v: np.ndarray) -> np.ndarray:
        """Loss at every single flow ``(grid_u[i], grid_v[j])``: a (len(grid_v), len(grid_u)) array.

        Flows are grouped by their fractional parts: for each pair of
        fractions the shifted surface is interpolated once, on a padded grid
        covering every integer offset, and each flow of the pair then costs
        one look-up per pixel. A grid whose step divides 1 (0.25, 0.5, 1)
        has few fractions and is cheap.
        """
        int_u, frac_u, which_u = _split_offsets(grid_u)
        int_v, frac_v, which_v = _split_offsets(grid_v)
        out = np.empty((int_v.shape[0], int_u.shape[0]))
        _grid_kernel(
            self._dense, self._shifted, int_u, frac_u, which_u, int_v, frac_v, which_v,
            self.rho.kind, self.rho.eps, self.normalise, out,
        )
        return out


def _split_offsets(grid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Integer parts (int64), distinct fractional parts, and each flow's fraction index."""
    g = np.asarray(grid, dtype=np.float64).reshape(-1)
    if not np.all(np.isfinite(g)):
        raise ValueError(f"grid flows must be finite px per dt, got {g[~np.isfinite(g)][:3]}")
    whole = np.floor(g)
    fractions, which = np.unique(g - whole, return_inverse=True)
    return whole.astype(np.int64), fractions, which.astype(np.int64)


def surface_matching_loss(
    surface: TimeSurfaces, shifted: TimeSurfaces, flow: Any, rho: str = "l1", normalise: bool = False,
) -> tuple[float, np.ndarray]:
    """Surface-matching loss ``sum_p sum_x rho(S'_p(x + u(x)) - S_p(x))`` and its exact gradient.

    Parameters
    ----------
    surface : TimeSurfaces
        ``S`` at ``t0``, values (2, H, W) seconds relative to ``t0``, NaN where undefined.
    shifted : TimeSurfaces
        ``S'`` at ``t0 + dt``, same shape.
    flow : (2,) or (H, W, 2) array_like
        Flow in px per ``dt``: one for the whole image (patch) or one per pixel ``[y, x]``.
    rho : str
        Robust penalty: ``"l1"`` (default, the paper's), ``"charbonnier"`` or ``"l2"``.
    normalise : bool
        Mean over the terms taking part instead of the paper's sum.

    Returns
    -------
    loss : float
        Sum (or mean) of ``rho`` over the terms taking part (rules in the module docstring).
    gradient : float64 array shaped like ``flow``
        ``dL/du``, exact for the bilinear interpolant (one-sided at cell borders).
    """
    return SurfaceMatchingLoss(surface, shifted, rho, normalise)(flow)


@numba.njit(cache=True, nogil=True, inline="always")
def _sample(shifted, c, xs, ys):
    """Bilinear ``S'_c`` at ``(xs, ys)`` and its x, y derivatives; NaN value when a neighbour is missing."""
    h, w = shifted.shape[1], shifted.shape[2]
    if not (0.0 <= xs < w - 1 and 0.0 <= ys < h - 1):
        return np.nan, 0.0, 0.0
    i0 = int(xs)
    j0 = int(ys)
    fx = xs - i0
    fy = ys - j0
    a = shifted[c, j0, i0]
    b = shifted[c, j0, i0 + 1]
    cc = shifted[c, j0 + 1, i0]
    d = shifted[c, j0 + 1, i0 + 1]
    top = a + fx * (b - a)
    bottom = cc + fx * (d - cc)
    value = top + fy * (bottom - top)  # NaN if any neighbour is NaN
    d_x = (1.0 - fy) * (b - a) + fy * (d - cc)
    d_y = bottom - top
    return value, d_x, d_y


@numba.njit(cache=True, nogil=True)
def _loss_kernel(channel, row, col, value, shifted, flow_x, flow_y, kind, eps, grad_x, grad_y):
    total = 0.0
    terms = 0
    per_term = flow_x.shape[0] > 1
    for k in range(value.shape[0]):
        e = k if per_term else 0
        sampled, d_x, d_y = _sample(shifted, channel[k], col[k] + flow_x[e], row[k] + flow_y[e])
        if np.isnan(sampled):
            continue
        penalty, slope = rho_and_derivative(kind, eps, sampled - value[k])
        total += penalty
        terms += 1
        grad_x[e] += slope * d_x
        grad_y[e] += slope * d_y
    return total, terms


_SUM_FASTMATH = {"reassoc", "nsz", "contract"}
"""Lets the pixel sums vectorise; no "nnan", so undefined (NaN) pixels are still caught."""


@numba.njit(cache=True, nogil=True)
def _interpolate_padded(shifted, fx, fy, ix0, iy0, padded):
    """``padded[c, j, i]`` = bilinear ``S'_c`` at ``(i + ix0 + fx, j + iy0 + fy)``, NaN by the term rule."""
    h, w = shifted.shape[1], shifted.shape[2]
    for c in range(padded.shape[0]):
        for j in range(padded.shape[1]):
            j0 = j + iy0
            for i in range(padded.shape[2]):
                i0 = i + ix0
                if j0 < 0 or i0 < 0 or j0 + 1 >= h or i0 + 1 >= w:
                    padded[c, j, i] = np.nan
                    continue
                a = shifted[c, j0, i0]
                b = shifted[c, j0, i0 + 1]
                cc = shifted[c, j0 + 1, i0]
                d = shifted[c, j0 + 1, i0 + 1]
                top = a + fx * (b - a)
                bottom = cc + fx * (d - cc)
                padded[c, j, i] = top + fy * (bottom - top)


@numba.njit(cache=True, nogil=True, fastmath=_SUM_FASTMATH)
def _offset_sum(padded, dense, oy, ox, kind, eps):
    """Sum of rho over the defined terms of ``padded`` shifted by (oy, ox) against ``dense``; and their count."""
    total = 0.0
    terms = 0
    for c in range(dense.shape[0]):
        for y in range(dense.shape[1]):
            for x in range(dense.shape[2]):
                r = padded[c, y + oy, x + ox] - dense[c, y, x]
                defined = r == r
                total += rho_and_derivative(kind, eps, r)[0] if defined else 0.0
                terms += 1 if defined else 0
    return total, terms


@numba.njit(cache=True, nogil=True)
def _grid_kernel(dense, shifted, int_u, frac_u, which_u, int_v, frac_v, which_v, kind, eps, normalise, out):
    h, w = dense.shape[1], dense.shape[2]
    ix0, iy0 = int_u.min(), int_v.min()
    padded = np.empty((2, h + int_v.max() - iy0, w + int_u.max() - ix0))
    for a in range(frac_v.shape[0]):
        for b in range(frac_u.shape[0]):
            _interpolate_padded(shifted, frac_u[b], frac_v[a], ix0, iy0, padded)
            for jv in range(int_v.shape[0]):
                if which_v[jv] != a:
                    continue
                for iu in range(int_u.shape[0]):
                    if which_u[iu] != b:
                        continue
                    total, terms = _offset_sum(padded, dense, int_v[jv] - iy0, int_u[iu] - ix0, kind, eps)
                    out[jv, iu] = total / terms if (normalise and terms > 0) else total
