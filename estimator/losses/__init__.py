"""Losses of the flow, each with its exact gradient, looked up by name.

Build one with ``make_loss(name, events, shape, window)`` (a
:class:`~estimator.window.Window`); see :mod:`estimator.losses.registry`, and the modules
:mod:`~estimator.losses.surface_matching`, :mod:`~estimator.losses.variance`
and :mod:`~estimator.losses.robust` for the maths.
"""

from estimator.losses.registry import LOSSES, GridLoss, Loss, available_losses, loss_options, make_loss, register_loss
from estimator.losses.robust import RHOS, Rho, available_rhos, get_rho
from estimator.losses.surface_matching import SurfaceMatchingLoss, surface_matching_loss
from estimator.losses.variance import VarianceLoss, variance_loss

__all__ = [
    "LOSSES", "RHOS", "GridLoss", "Loss", "Rho", "SurfaceMatchingLoss", "VarianceLoss",
    "available_losses", "available_rhos", "get_rho", "loss_options", "make_loss", "register_loss",
    "surface_matching_loss", "variance_loss",
]
