"""Ground-truth optical flow, from the motion models (never from images).

For a layer whose texture is mapped to the image by the homography ``H(t)``
(texture pixel -> image pixel), the point seen at image pixel ``p`` at ``t0``
is at ``proj(H(t1) H(t0)^-1 p)`` at ``t1``; its velocity at ``t0`` is the
time derivative of that at ``t1 = t0``, computed from the analytic ``dH/dt``.
Where layers overlap, the top layer that fully covers a pixel wins; pixels on
anti-aliased edges, pixels whose point leaves the frame or is hidden by
another layer at ``t1`` are masked out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["GroundTruth"]


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """Dense ground-truth flow of a simulated sequence.

    Parameters
    ----------
    times : (N,) float64
        Times in seconds at which the velocity is given.
    velocity : (N, H, W, 2) float32
        Instantaneous optical flow in px/s, ``[..., 0]`` along x.
    velocity_mask : (N, H, W) bool
        True where ``velocity`` is defined (one layer fully covers the pixel).
    intervals : (M, 2) float64
        ``(t0, t1)`` pairs in seconds for which the displacement is given.
    displacement : (M, H, W, 2) float32
        Displacement in px of the point seen at each pixel at ``t0`` by ``t1``.
    displacement_mask : (M, H, W) bool
        True where ``displacement`` is valid (the point stays visible and in frame).
    """

    times: np.ndarray
    velocity: np.ndarray
    velocity_mask: np.ndarray
    intervals: np.ndarray
    displacement: np.ndarray
    displacement_mask: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "times", np.asarray(self.times, np.float64).reshape(-1))
        object.__setattr__(self, "intervals", np.asarray(self.intervals, np.float64).reshape(-1, 2))
        object.__setattr__(self, "velocity", np.asarray(self.velocity, np.float32))
        object.__setattr__(self, "displacement", np.asarray(self.displacement, np.float32))
        object.__setattr__(self, "velocity_mask", np.asarray(self.velocity_mask, bool))
        object.__setattr__(self, "displacement_mask", np.asarray(self.displacement_mask, bool))
        n, m = self.times.shape[0], self.intervals.shape[0]
        if self.velocity.shape[:1] != (n,) or self.velocity.shape[-1:] != (2,) or self.velocity.ndim != 4:
            raise ValueError(f"velocity must have shape ({n}, H, W, 2), got {self.velocity.shape}")
        if self.velocity_mask.shape != self.velocity.shape[:3]:
            raise ValueError(f"velocity_mask must have shape {self.velocity.shape[:3]}, got {self.velocity_mask.shape}")
        if self.displacement.ndim != 4 or self.displacement.shape[:1] != (m,) or self.displacement.shape[-1:] != (2,):
            raise ValueError(f"displacement must have shape ({m}, H, W, 2), got {self.displacement.shape}")
        if self.displacement_mask.shape != self.displacement.shape[:3]:
            raise ValueError(
                f"displacement_mask must have shape {self.displacement.shape[:3]}, got {self.displacement_mask.shape}"
            )

    @classmethod
    def empty(cls, height: int, width: int) -> "GroundTruth":
        """A ground truth with no samples, for a ``height`` x ``width`` sensor."""
        return cls(
            np.empty(0), np.empty((0, height, width, 2), np.float32), np.empty((0, height, width), bool),
            np.empty((0, 2)), np.empty((0, height, width, 2), np.float32), np.empty((0, height, width), bool),
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, GroundTruth):
            return NotImplemented
        fields = ("times", "velocity", "velocity_mask", "intervals", "displacement", "displacement_mask")
        return all(np.array_equal(getattr(self, f), getattr(other, f)) for f in fields)
