"""Optical flow from events: time surfaces, losses, solvers and metrics.

This package never imports :mod:`tsmsim`: it works on any events given as
arrays ``x, y, t, p`` (or an object with those attributes), simulated or real.
Flow inside the estimator is in pixels per ``dt`` (the shift of the second
time surface), see :mod:`estimator.units` to convert.
"""

from estimator.defaults import DEFAULT_DT, DEFAULT_TAU
from estimator.representation import EventArrays, TimeSurfaces, as_event_arrays, time_surfaces

__all__ = ["DEFAULT_DT", "DEFAULT_TAU", "EventArrays", "TimeSurfaces", "as_event_arrays", "time_surfaces"]
