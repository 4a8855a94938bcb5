"""Default parameters of the method, defined once.

The values are those of Nagata, Sekikawa and Aoki (Sensors 2021): a time
window ``tau`` of 50 ms and a shift ``dt`` of 5 ms.
"""

DEFAULT_TAU = 0.050
"""Time-surface window in seconds: events in ``(t0 - tau, t0]`` count."""

DEFAULT_DT = 0.005
"""Shift in seconds between the time surface and the shifted one."""
