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
                self._surface, self._shifted, u[0], u[1], self.rho.kind, self.rho.eps, True, grad,
            )
            return self._normalised(value, grad, terms)
        flow_x = np.ascontiguousarray(u[self._row, self._col, 0])
        flow_y = np.ascontiguousarray(u[self._row, self._col, 1])
        grad_x = np.zeros_like(flow_x)
        grad_y = np.zeros_like(flow_y)
        value, terms = _per_pixel_kernel(
            self._channel, self._row, self._col, self._value, self._shifted,
            flow_x, flow_y, self.rho.kind, self.rho.eps, grad_x, grad_y,
        )
        h, w = self.shape
        pixel = self._row * w + self._col
        grad = np.stack([np.bincount(pixel, grad_x, h * w), np.bincount(pixel, grad_y, h * w)], axis=-1)
        return self._normalised(value, grad.reshape(h, w, 2), terms)

    def evaluate_grid(self, grid_u: np.ndarray, grid_v: np.ndarray) -> np.ndarray:
        """Loss at every single flow ``(grid_u[i], grid_v[j])``: a (len(grid_v), len(grid_u)) array."""
        gu = np.ascontiguousarray(grid_u, dtype=np.float64).reshape(-1)
        gv = np.ascontiguousarray(grid_v, dtype=np.float64).reshape(-1)
        if not (np.all(np.isfinite(gu)) and np.all(np.isfinite(gv))):
            raise ValueError("grid_u and grid_v must be finite flows in px per dt")
        out = np.empty((gv.shape[0], gu.shape[0]))
        _grid_kernel(self._surface, self._shifted, gu, gv, self.rho.kind, self.rho.eps, self.normalise, out)
        return out

    def _normalised(self, value: float, grad: np.ndarray, terms: float) -> tuple[float, np.ndarray]:
        scale = 1.0 / terms if (self.normalise and terms > 0) else 1.0
        return float(value * scale), grad * scale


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


_SUM_FASTMATH = {"reassoc", "nsz", "contract"}
"""Lets the pixel sums vectorise; no "nnan", so undefined (NaN) pixels are still caught."""


@numba.njit(cache=True, nogil=True, fastmath=_SUM_FASTMATH, error_model="numpy")
def _single_flow_kernel(surface, shifted, u, v, kind, eps, with_gradient, grad):
    """Loss, number of terms, and (if asked) gradient into ``grad`` (2,), for one flow (u, v).

    One flow gives every pixel the same cell offset ``floor(u), floor(v)`` and
    the same bilinear weights, so the sum runs over contiguous rows; a term is
    dropped when its residual is NaN (``S`` or a neighbour undefined).
    """
    n_channels, h, w = surface.shape
    iu = int(np.floor(u))
    iv = int(np.floor(v))
    fx = u - iu
    fy = v - iv
    total = 0.0
    terms = 0.0
    grad_u = 0.0
    grad_v = 0.0
    for c in range(n_channels):
        for y in range(max(0, -iv), min(h, h - 1 - iv)):
            j0 = y + iv
            for x in range(max(0, -iu), min(w, w - 1 - iu)):
                i0 = x + iu
                a = shifted[c, j0, i0]
                b = shifted[c, j0, i0 + 1]
                cc = shifted[c, j0 + 1, i0]
                d = shifted[c, j0 + 1, i0 + 1]
                top = a + fx * (b - a)
                bottom = cc + fx * (d - cc)
                r = top + fy * (bottom - top) - surface[c, y, x]
                defined = r == r
                penalty, slope = rho_and_derivative(kind, eps, r)
                total += penalty if defined else 0.0
                terms += 1.0 if defined else 0.0
                if with_gradient:
                    grad_u += slope * ((1.0 - fy) * (b - a) + fy * (d - cc)) if defined else 0.0
                    grad_v += slope * (bottom - top) if defined else 0.0
    grad[0] = grad_u
    grad[1] = grad_v
    return total, terms


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _grid_kernel(surface, shifted, grid_u, grid_v, kind, eps, normalise, out):
    unused = np.zeros(2)
    for jv in range(grid_v.shape[0]):
        for iu in range(grid_u.shape[0]):
            total, terms = _single_flow_kernel(surface, shifted, grid_u[iu], grid_v[jv], kind, eps, False, unused)
            out[jv, iu] = total / terms if (normalise and terms > 0) else total


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _per_pixel_kernel(channel, row, col, value, shifted, flow_x, flow_y, kind, eps, grad_x, grad_y):
    """Loss and number of terms for a flow per term ``k`` (at pixel ``row[k], col[k]``)."""
    h, w = shifted.shape[1], shifted.shape[2]
    total = 0.0
    terms = 0.0
    for k in range(value.shape[0]):
        xs = col[k] + flow_x[k]
        ys = row[k] + flow_y[k]
        if not (0.0 <= xs < w - 1 and 0.0 <= ys < h - 1):
            continue
        i0 = int(xs)
        j0 = int(ys)
        fx = xs - i0
        fy = ys - j0
        c = channel[k]
        a = shifted[c, j0, i0]
        b = shifted[c, j0, i0 + 1]
        cc = shifted[c, j0 + 1, i0]
        d = shifted[c, j0 + 1, i0 + 1]
        top = a + fx * (b - a)
        bottom = cc + fx * (d - cc)
        r = top + fy * (bottom - top) - value[k]
        if np.isnan(r):
            continue
        penalty, slope = rho_and_derivative(kind, eps, r)
        total += penalty
        terms += 1.0
        grad_x[k] = slope * ((1.0 - fy) * (b - a) + fy * (d - cc))
        grad_y[k] = slope * (bottom - top)
    return total, terms
