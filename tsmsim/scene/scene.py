"""Scenes as objects: a camera, a duration and layers of textures in motion."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from numbers import Integral, Real

from tsmsim.scene.motion import Intrinsics, Motion
from tsmsim.scene.texture import Texture

__all__ = ["BORDER_MODES", "MAX_CAMERA_SIDE", "Camera", "Layer", "Scene"]

MAX_CAMERA_SIDE = 8192
"""Largest camera width or height, px: one float32 frame of 8192 x 8192 is
256 MiB, and the simulator holds a few frames and flow maps of that size."""

BORDER_MODES = ("transparent", "reflect", "repeat", "clamp")
"""How a layer is sampled outside its texture: not at all (a sprite), mirrored,
tiled, or by repeating the edge texel."""


@dataclass(frozen=True)
class Camera:
    """A pinhole sensor of ``width`` x ``height`` pixels (integers in
    ``1 .. MAX_CAMERA_SIDE``).

    ``focal`` (px) defaults to the width; the principal point defaults to the
    image centre ``((width - 1) / 2, (height - 1) / 2)`` in pixel-centre
    coordinates (pixel ``(x, y)`` has its centre at integer ``x, y``).
    """

    width: int
    height: int
    focal: float | None = None
    cx: float | None = None
    cy: float | None = None

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, Integral) or not 1 <= value <= MAX_CAMERA_SIDE:
                raise ValueError(f"camera.{name} must be an integer in 1 .. {MAX_CAMERA_SIDE} px "
                                 f"(MAX_CAMERA_SIDE), got {value!r}")
        for name in ("focal", "cx", "cy"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, Real)
                                      or not math.isfinite(value)):
                raise ValueError(f"camera.{name} must be a finite number of px or None, got {value!r}")
        if self.focal is not None and not self.focal > 0:
            raise ValueError(f"camera.focal must be > 0 px, got {self.focal!r}")

    @property
    def shape(self) -> tuple[int, int]:
        """``(height, width)``."""
        return (int(self.height), int(self.width))

    @property
    def intrinsics(self) -> Intrinsics:
        f = float(self.focal if self.focal is not None else self.width)
        cx = float(self.cx if self.cx is not None else (self.width - 1) / 2)
        cy = float(self.cy if self.cy is not None else (self.height - 1) / 2)
        return Intrinsics(f, f, cx, cy)


@dataclass(frozen=True)
class Layer:
    """A texture moved by a motion; ``border`` is one of :data:`BORDER_MODES`."""

    texture: Texture
    motion: Motion
    border: str = "transparent"
    name: str = ""

    def __post_init__(self) -> None:
        if self.border not in BORDER_MODES:
            raise ValueError(f"layer border must be one of {BORDER_MODES}, got {self.border!r}")


@dataclass(frozen=True)
class Scene:
    """Layers composited back to front: ``background`` first, then ``foreground``.

    ``source`` is the TOML text the scene was loaded from (stored in event
    files so that they describe themselves), or None for scenes built in code.
    """

    camera: Camera
    duration: float
    background: Layer
    foreground: tuple[Layer, ...] = ()
    name: str = ""
    description: str = ""
    source: str | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if not self.duration > 0:
            raise ValueError(f"scene duration must be > 0 s, got {self.duration}")
        object.__setattr__(self, "foreground", tuple(self.foreground))

    @property
    def layers(self) -> tuple[Layer, ...]:
        """All layers, back to front."""
        return (self.background, *self.foreground)

    @property
    def shape(self) -> tuple[int, int]:
        return self.camera.shape
