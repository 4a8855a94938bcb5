"""Losses of the flow, each with its exact gradient, looked up by name.

See :mod:`estimator.losses.registry` for :func:`make_loss`, and the modules
:mod:`~estimator.losses.surface_matching`, :mod:`~estimator.losses.variance`
and :mod:`~estimator.losses.robust` for the maths.
"""

from estimator.losses.registry import LOSSES, GridLoss, Loss, available_losses, make_loss, register_loss
from estimator.losses.robust import RHOS, Rho, available_rhos, get_rho
from estimator.losses.surface_matching import SurfaceMatchingLoss, surface_matching_loss
from estimator.losses.variance import VarianceLoss, variance_loss

__all__ = [
    "LOSSES", "RHOS", "GridLoss", "Loss", "Rho", "SurfaceMatchingLoss", "VarianceLoss",
    "available_losses", "available_rhos", "get_rho", "make_loss", "register_loss",
    "surface_matching_loss", "variance_loss",
]
