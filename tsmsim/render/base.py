"""What the simulator and the ground truth ask of a renderer.

:class:`Renderer` is a structural protocol: any object with these members is
one, no subclassing needed. :class:`~tsmsim.render.planar.PlanarRenderer` is
the project's; :func:`tsmsim.groundtruth.compute_ground_truth`,
:func:`~tsmsim.groundtruth.velocity_at`,
:func:`~tsmsim.groundtruth.displacement_between` and
:func:`~tsmsim.groundtruth.max_speed` take any of them.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["Renderer", "speed_at_three_times"]


@runtime_checkable
class Renderer(Protocol):
    """A scene seen by a sensor at any float time, with its exact optical flow.

    Times are float64 seconds; images and flows are indexed ``[y, x]``, flow
    ``[..., 0]`` along x (see the project's conventions).
    """

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)``: sensor height and width in pixels."""
        ...

    def render(self, t: float) -> np.ndarray:
        """Linear intensity image ``(H, W)`` float32 at ``t`` (s)."""
        ...

    def velocity(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Instantaneous optical flow at ``t`` (s).

        Returns ``(velocity (H, W, 2) float32 px/s, mask (H, W) bool)``; the
        mask is True where the velocity is defined (one surface clearly seen).
        """
        ...

    def displacement(self, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray]:
        """Where the point seen at each pixel at ``t0`` (s) is at ``t1`` (s), minus the pixel.

        Returns ``(displacement (H, W, 2) float32 px, mask (H, W) bool)``; the
        mask is True where the point is clearly seen at ``t0`` and still seen,
        inside the frame, at ``t1``. ``t1`` may precede ``t0``.
        """
        ...

    def max_speed(self, t: float) -> float:
        """Largest image speed (px/s) over the frame at ``t`` (s), >= 0.

        The adaptive sampler divides its largest displacement per step by it.
        """
        ...

    def speed_bound(self, t0: float, t1: float) -> float:
        """Largest image speed (px/s) over the frame over the closed interval ``[t0, t1]`` (s).

        Each renderer documents how tight and how safe its bound is; the
        sampler takes a step from ``t0`` to ``t1`` only while the bound times
        the step stays within its displacement budget.
        """
        ...


def speed_at_three_times(max_speed, t0: float, t1: float) -> float:
    """The largest of ``max_speed(t)`` (px/s) at ``t0``, the midpoint and ``t1`` (s): the interval bound
    the project's renderers offer as :meth:`Renderer.speed_bound` (each says when it holds).

    Raises
    ------
    ValueError
        ``t0`` or ``t1`` is not finite, or ``t1 < t0``.
    """
    t0, t1 = float(t0), float(t1)
    if not (np.isfinite(t0) and np.isfinite(t1) and t0 <= t1):
        raise ValueError(f"speed_bound needs finite t0 <= t1 in seconds, got t0={t0!r}, t1={t1!r}")
    return max(max_speed(t) for t in (t0, 0.5 * (t0 + t1), t1))
