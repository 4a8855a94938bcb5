"""Losses by name: ``make_loss("surface_matching", events, shape, window)`` or ``make_loss("variance", ...)``.

A loss is built from events and a :class:`~estimator.window.Window` --
reference ``t0``, window ``tau`` and shift ``dt`` (seconds, ``0 < dt < tau``)
-- and is then a function of the flow alone, in px per ``dt``:

* ``"surface_matching"``: ``S`` at ``t0`` from the events of ``(t0 - tau, t0]``
  and ``S'`` at ``t0 + dt`` from those of ``(t0 + dt - tau, t0 + dt]``
  (:func:`~estimator.representation.surface_pair`); options ``rho``
  (``"l1"``, ``"charbonnier"``, ``"l2"``), ``normalise`` and ``variant``
  (a name of :data:`~estimator.representation.SURFACE_VARIANTS` or a
  :class:`~estimator.representation.SurfaceVariant`, default
  :data:`~estimator.representation.DEFAULT_SURFACE_VARIANT`).
  See :mod:`estimator.losses.surface_matching`.
* ``"variance"``: the events of ``(t0 - tau, t0 + dt]`` warped to ``t0``;
  options ``sigma`` (px, default :data:`~estimator.defaults.DEFAULT_VARIANCE_SIGMA`)
  and ``splat`` (``"bilinear"`` or ``"gaussian"``, default
  :data:`~estimator.splat.DEFAULT_SPLAT`; see :mod:`estimator.splat`).
  See :mod:`estimator.losses.variance`.

New losses join with the :func:`register_loss` decorator; :func:`loss_options`
lists a loss's options and their defaults.
"""

from __future__ import annotations

import inspect
from typing import Any, Callable, Protocol, runtime_checkable

import numpy as np

from estimator.defaults import DEFAULT_VARIANCE_SIGMA
from estimator.losses.surface_matching import SurfaceMatchingLoss
from estimator.losses.variance import VarianceLoss
from estimator.representation import DEFAULT_SURFACE_VARIANT, SurfaceVariant, as_shape, surface_pair
from estimator.splat import DEFAULT_SPLAT
from estimator.window import Window, require_window

__all__ = ["LOSSES", "GridLoss", "Loss", "available_losses", "loss_options", "make_loss", "register_loss"]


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
"""``builder(events, shape, window, **options) -> Loss``, called with a validated shape and
:class:`~estimator.window.Window`; its parameters after ``window`` are the loss's options."""

_BUILDER_ARGUMENTS = 3
"""``events, shape, window``: the parameters of a builder before its options."""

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


def loss_options(name: str) -> dict[str, Any]:
    """The options of the loss called ``name`` and their defaults (``inspect.Parameter.empty`` if none).

    Raises ValueError listing the known names for an unknown ``name``.
    """
    if name not in LOSSES:
        raise ValueError(f"unknown loss {name!r}; expected one of {available_losses()}")
    parameters = list(inspect.signature(LOSSES[name]).parameters.values())[_BUILDER_ARGUMENTS:]
    return {p.name: p.default for p in parameters}


def make_loss(name: str, events: Any, shape: tuple[int, int], window: Window, **options: Any) -> Loss:
    """Build the loss called ``name`` for the events of a window.

    Parameters
    ----------
    name : str
        One of :func:`available_losses`.
    events : object with ``x, y, t, p`` or tuple
        Events in any order (see :func:`estimator.representation.as_event_arrays`);
        only those of ``(window.start, window.end]`` matter.
    shape : (H, W)
        Image (or patch) size in pixels.
    window : Window
        Reference time ``t0``, window ``tau`` and shift ``dt`` in seconds;
        ``dt`` is the unit of the flow.
    **options
        Options of that loss (see the module docstring and :func:`loss_options`).

    Returns
    -------
    Loss
        Callable ``loss(flow) -> (value, gradient)``.

    Raises
    ------
    ValueError
        For an unknown ``name`` (listing the known ones) or a bad shape.
    TypeError
        If ``window`` is not a :class:`~estimator.window.Window`, or for an
        option the loss does not have (naming it and listing the accepted ones).
    """
    accepted = list(loss_options(name))
    shape = as_shape(shape)
    window = require_window(window)
    unknown = sorted(set(options) - set(accepted))
    if unknown:
        raise TypeError(f"loss {name!r} has no option(s) {unknown}; it accepts {accepted}")
    return LOSSES[name](events, shape, window, **options)


@register_loss("surface_matching")
def _surface_matching(
    events: Any, shape: tuple[int, int], window: Window, rho: str = "l1", normalise: bool = False,
    variant: str | SurfaceVariant = DEFAULT_SURFACE_VARIANT,
) -> SurfaceMatchingLoss:
    surface, shifted = surface_pair(events, shape, window, variant)
    return SurfaceMatchingLoss(surface, shifted, rho=rho, normalise=normalise)


@register_loss("variance")
def _variance(
    events: Any, shape: tuple[int, int], window: Window, sigma: float = DEFAULT_VARIANCE_SIGMA,
    splat: str = DEFAULT_SPLAT,
) -> VarianceLoss:
    return VarianceLoss(
        events, shape, t_ref=window.t0, dt=window.dt, t_start=window.start, t_end=window.end, sigma=sigma,
        splat=splat,
    )
