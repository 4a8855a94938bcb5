"""Robust penalties rho of time residuals, looked up by name.

The residuals these penalties see are differences of time surfaces, so they
are in **seconds**; every scale below is in seconds too. Each penalty is
shifted so that ``rho(0) = 0``: the surface-matching loss sums rho over the
pixels that overlap, and a perfect match must cost nothing whatever the
number of pixels.

========================  =====================================  ==============
name                      rho(r)                                 scale
========================  =====================================  ==============
``"l1"``                  ``sqrt(r**2 + eps**2) - eps``          ``L1_EPS``
``"charbonnier"``         ``sqrt(r**2 + eps**2) - eps``          ``CHARBONNIER_EPS``
``"l2"``                  ``r**2 / 2``                           none
========================  =====================================  ==============

``"l1"`` is the paper's penalty, smoothed only in a band of ``L1_EPS`` = 10 us
around zero (ten times the 1 us timestamp resolution of common sensors, and at
1 px per dt with dt = 5 ms about 0.002 px of flow), so it is |r| for every
residual that matters and still has a derivative at 0. ``"charbonnier"`` has
the same form with ``CHARBONNIER_EPS`` = 1 ms: quadratic for residuals below
a millisecond, linear above, a smoother landscape for quasi-Newton solvers.

Each formula is written once, in a small inline numba function; the loss
kernels of this package reach them through the private ``_rho_and_derivative``
(one residual) and ``_sum_rho_of_difference`` (a row of residuals, vectorised),
compiled with the fastmath flags ``_SUM_FASTMATH``; :class:`Rho` evaluates
them on arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

__all__ = ["CHARBONNIER_EPS", "L1_EPS", "RHOS", "Rho", "available_rhos", "get_rho"]

L1_EPS = 1e-5
"""Smoothing band of the ``"l1"`` penalty, in seconds (10 us)."""

CHARBONNIER_EPS = 1e-3
"""Scale of the ``"charbonnier"`` penalty, in seconds (1 ms)."""

_KIND_SMOOTH_ABS = 0
_KIND_HALF_SQUARE = 1


_SUM_FASTMATH = {"reassoc", "nsz", "contract"}
"""numba fastmath flags of kernels that sum over pixels: they let the sums vectorise
(reassociation), and leave out "nnan" so that NaN (undefined) terms are still caught.
Inlined helpers run under their caller's flags, so callers use these too."""


@numba.njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _smooth_abs(r, eps):
    root = np.sqrt(r * r + eps * eps)
    return root - eps, r / root


@numba.njit(cache=True, nogil=True, inline="always")
def _half_square(r):
    return 0.5 * r * r, r


@numba.njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _rho_and_derivative(kind, eps, r):
    """Penalty and its derivative at residual ``r`` (seconds), for a kernel code ``kind``."""
    if kind == _KIND_HALF_SQUARE:
        return _half_square(r)
    return _smooth_abs(r, eps)


@numba.njit(cache=True, nogil=True, inline="always", fastmath=_SUM_FASTMATH, error_model="numpy")
def _sum_rho_of_difference(kind, eps, a, b):
    """Sum of rho(a - b) over the entries where ``a - b`` is not NaN, and their number (float).

    ``a`` and ``b`` are 1-D rows of equal length (slices: the loop then
    sees unit strides and vectorises).
    """
    total = 0.0
    terms = 0.0
    for i in range(b.shape[0]):
        r = a[i] - b[i]
        defined = r == r
        total += _rho_and_derivative(kind, eps, r)[0] if defined else 0.0
        terms += 1.0 if defined else 0.0
    return total, terms


@numba.njit(cache=True, nogil=True)
def _rho_array_kernel(kind, eps, r, value, derivative):
    for i in range(r.shape[0]):
        value[i], derivative[i] = _rho_and_derivative(kind, eps, r[i])


@dataclass(frozen=True)
class Rho:
    """A robust penalty: its name, kernel code and scale.

    Attributes
    ----------
    name : str
        Registry name.
    kind : int
        Code the numba kernels switch on.
    eps : float
        Scale in seconds (unused by ``"l2"``).
    """

    name: str
    kind: int
    eps: float

    def __call__(self, residual: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Penalty and derivative of residuals (any shape, seconds), both float64 of that shape."""
        r = np.asarray(residual, dtype=np.float64)
        flat = np.ascontiguousarray(r).reshape(-1)
        value = np.empty_like(flat)
        derivative = np.empty_like(flat)
        _rho_array_kernel(self.kind, self.eps, flat, value, derivative)
        return value.reshape(r.shape), derivative.reshape(r.shape)


RHOS: dict[str, Rho] = {
    "l1": Rho("l1", _KIND_SMOOTH_ABS, L1_EPS),
    "charbonnier": Rho("charbonnier", _KIND_SMOOTH_ABS, CHARBONNIER_EPS),
    "l2": Rho("l2", _KIND_HALF_SQUARE, 0.0),
}
"""Every penalty by name."""


def available_rhos() -> list[str]:
    """Names of the robust penalties, sorted."""
    return sorted(RHOS)


def get_rho(name: str) -> Rho:
    """The penalty called ``name``; ValueError listing the known names otherwise."""
    try:
        return RHOS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown rho {name!r}; expected one of {available_rhos()}") from None
