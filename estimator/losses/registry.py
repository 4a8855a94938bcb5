"""Losses by name: ``make_loss("surface_matching", ...)`` or ``make_loss("variance", ...)``.

A loss is built from events and the method's times -- reference ``t0``,
window ``tau`` and shift ``dt`` (seconds, ``0 < dt < tau``) -- and is then a
function of the flow alone, in px per ``dt``:

* ``"surface_matching"``: ``S`` at ``t0`` and ``S'`` at ``t0 + dt``, both with
  window ``tau``; options ``rho`` (``"l1"``, ``"charbonnier"``, ``"l2"``) and
  ``normalise``. See :mod:`estimator.losses.surface_matching`.
* ``"variance"``: the events of ``(t0 - tau, t0 + dt]`` warped to ``t0``;
  option ``sigma`` (px, default :data:`~estimator.losses.variance.DEFAULT_VARIANCE_SIGMA`).
  See :mod:`estimator.losses.variance`.

New losses join with the :func:`register_loss` decorator.
"""

from __future__ import annotations

import inspect
from typing import Any, Callable, Protocol, runtime_checkable

import numpy as np

from estimator.losses.surface_matching import SurfaceMatchingLoss
from estimator.losses.variance import DEFAULT_VARIANCE_SIGMA, VarianceLoss
from estimator.representation import _check_shape, time_surfaces

__all__ = ["LOSSES", "GridLoss", "Loss", "available_losses", "make_loss", "register_loss"]


@runtime_checkable
class Loss(Protocol):
    """A loss of the flow: ``loss(flow) -> (value, gradient)``, flow (2,) or (H, W, 2) px per dt."""

    name: str

    def __call__(self, flow: Any) -> tuple[float, np.ndarray]: ...


@runtime_checkable
class GridLoss(Loss, Protocol):
    """A loss that also evaluates many single flows at once (used by the patch solver's grid search)."""

    def evaluate_grid(self, grid_u: np.ndarray, grid_v: np.ndarray) -> np.ndarray:
        """Loss at ``(grid_u[i], grid_v[j])`` for all i, j: a (len(grid_v), len(grid_u)) array."""
        ...


LossBuilder = Callable[..., Loss]
"""``builder(events, shape, t0, tau, dt, **options) -> Loss``, called with validated times."""

LOSSES: dict[str, LossBuilder] = {}
"""Every registered loss builder by name."""


def register_loss(name: str) -> Callable[[LossBuilder], LossBuilder]:
    """Decorator adding a builder to :data:`LOSSES` under ``name`` (which must be new)."""

    def decorate(builder: LossBuilder) -> LossBuilder:
        if name in LOSSES:
            raise ValueError(f"a loss called {name!r} is already registered")
        LOSSES[name] = builder
        return builder

    return decorate


def available_losses() -> list[str]:
    """Names of the registered losses, sorted."""
    return sorted(LOSSES)


def make_loss(name: str, events: Any, shape: tuple[int, int], t0: float, tau: float, dt: float, **options: Any) -> Loss:
    """Build the loss called ``name`` for events around ``t0``.

    Parameters
    ----------
    name : str
        One of :func:`available_losses`.
    events : object with ``x, y, t, p`` or tuple
        Events in any order (see :func:`estimator.representation.as_event_arrays`).
    shape : (H, W)
        Image (or patch) size in pixels.
    t0 : float
        Reference time, seconds.
    tau : float
        Time-surface window, seconds, ``> 0``.
    dt : float
        Shift, seconds, ``0 < dt < tau``; the unit of the flow.
    **options
        Options of that loss (see the module docstring).

    Returns
    -------
    Loss
        Callable ``loss(flow) -> (value, gradient)``.
    """
    if name not in LOSSES:
        raise ValueError(f"unknown loss {name!r}; expected one of {available_losses()}")
    shape = _check_shape(shape)
    if not np.isfinite(t0):
        raise ValueError(f"t0 must be a finite time in seconds, got {t0!r}")
    if not (np.isfinite(tau) and tau > 0):
        raise ValueError(f"tau must be a positive number of seconds, got {tau!r}")
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
    if dt >= tau:
        raise ValueError(f"dt must be shorter than tau, got dt={dt!r} >= tau={tau!r}")
    builder = LOSSES[name]
    accepted = list(inspect.signature(builder).parameters)[5:]
    unknown = sorted(set(options) - set(accepted))
    if unknown:
        raise TypeError(f"loss {name!r} has no option(s) {unknown}; it accepts {accepted}")
    return builder(events, shape, float(t0), float(tau), float(dt), **options)


@register_loss("surface_matching")
def _surface_matching(
    events: Any, shape: tuple[int, int], t0: float, tau: float, dt: float,
    rho: str = "l1", normalise: bool = False,
) -> SurfaceMatchingLoss:
    surface = time_surfaces(events, shape, t0, tau)
    shifted = time_surfaces(events, shape, t0 + dt, tau)
    return SurfaceMatchingLoss(surface, shifted, rho=rho, normalise=normalise)


@register_loss("variance")
def _variance(
    events: Any, shape: tuple[int, int], t0: float, tau: float, dt: float,
    sigma: float = DEFAULT_VARIANCE_SIGMA,
) -> VarianceLoss:
    return VarianceLoss(events, shape, t_ref=t0, dt=dt, t_start=t0 - tau, t_end=t0 + dt, sigma=sigma)
