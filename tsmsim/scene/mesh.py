"""Mesh scenes: textured 3-D objects, each on its own 6-DoF trajectory, seen by a moving camera.

A :class:`MeshScene` is a :class:`~tsmsim.scene.scene.Scene` (so that every
function taking a scene takes it) with no layers: it holds
:class:`MeshObject` s instead, and :func:`tsmsim.render.make_renderer` gives
it a :class:`~tsmsim.render.mesh.MeshRenderer` (pyrender, offscreen). This
module needs neither trimesh nor pyrender: a scene is a description, and the
renderer builds the geometry.

Poses are rigid transforms object-to-world (and camera-to-world), each a
:class:`~tsmsim.scene.motion.CameraTrajectory` (the name is historical: any
pose over time): a constant body-frame twist about the object's own origin
(:class:`~tsmsim.scene.motion.ConstantTwist`, also the static pose, with a
zero twist) or keyframed poses (:class:`~tsmsim.scene.motion.KeyframedPoses`).
The camera looks along its +z axis, x right, y down; world units are metres.

Textures are mapped onto the surfaces by the object's local coordinates (see
:class:`MeshShape`), ``texel_size`` metres per texel, so that a surface point's
texture coordinate follows from its 3-D position alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tsmsim.scene.motion import CameraTrajectory, ConstantTwist
from tsmsim.scene.scene import BORDER_MODES, Layer, Scene
from tsmsim.scene.texture import Texture

__all__ = ["MESH_BORDERS", "SHAPE_KINDS", "MeshFile", "MeshObject", "MeshScene", "MeshShape", "pose_matrix",
           "pose_rate"]

SHAPE_KINDS = ("box", "sphere", "plane", "file")
"""Object shapes: trimesh primitives (box, icosphere, a one-quad plane) or a mesh file trimesh reads."""

MESH_BORDERS = tuple(mode for mode in BORDER_MODES if mode != "transparent")
"""How a texture is sampled outside itself on a mesh: every layer border but ``transparent``
(a mesh is opaque)."""


@dataclass(frozen=True)
class MeshFile:
    """A mesh file: ``path`` as written, the ``absolute`` path read and the SHA-256 of its bytes."""

    path: str
    absolute: Path
    sha256: str


@dataclass(frozen=True)
class MeshShape:
    """The geometry of an object, in its own frame (metres), centred on its origin.

    - ``box``: ``size`` = (x, y, z) side lengths. A face's texture runs along
      its two in-face axes (x faces: z, y; y faces: x, z; z faces: x, y).
    - ``sphere``: ``radius``, an icosphere of ``subdivisions`` (20 * 4**n
      triangles); the texture wraps once, equirectangular: u along the
      longitude ``atan2(x, z)``, v along the polar angle from -y.
    - ``plane``: ``size`` = (x, y), a quad in the local z = 0 plane, normal +z,
      seen from both sides; the texture runs along x and y.
    - ``file``: a mesh ``file`` read by trimesh, its vertices times ``scale``;
      the texture is projected along the local z axis (x and y as for the plane).

    For box, plane and file the texel at texture coordinate ``(u, v)`` lies at
    local ``(a, b) = texel_size * (u - (tw - 1) / 2, v - (th - 1) / 2)`` on the
    face: the texture's centre is at the face's centre.
    """

    kind: str
    size: tuple[float, ...] = ()
    radius: float = 0.0
    subdivisions: int = 3
    file: MeshFile | None = None
    scale: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in SHAPE_KINDS:
            raise ValueError(f"shape kind must be one of {SHAPE_KINDS}, got {self.kind!r}")
        need = {"box": 3, "plane": 2}.get(self.kind)
        if need is not None and (len(self.size) != need or not all(math.isfinite(s) and s > 0 for s in self.size)):
            raise ValueError(f"a {self.kind} needs size = {need} finite side lengths > 0 m, got {self.size!r}")
        if self.kind == "sphere":
            if not (math.isfinite(self.radius) and self.radius > 0):
                raise ValueError(f"a sphere needs a finite radius > 0 m, got {self.radius!r}")
            if not 0 <= self.subdivisions <= 6:
                raise ValueError(f"sphere subdivisions must be in 0 .. 6, got {self.subdivisions!r}")
        if self.kind == "file" and self.file is None:
            raise ValueError("a file shape needs its MeshFile")
        if not (math.isfinite(self.scale) and self.scale > 0):
            raise ValueError(f"shape scale must be a finite number > 0, got {self.scale!r}")

    @property
    def extent(self) -> float:
        """The largest side (box, plane) or the diameter (sphere), metres; 1 for a file (unknown here)."""
        if self.kind in ("box", "plane"):
            return float(max(self.size))
        if self.kind == "sphere":
            return 2.0 * self.radius
        return 1.0

    @property
    def bounding_radius(self) -> float | None:
        """Radius (m) of a ball about the origin holding the shape; None for a file (unknown here)."""
        if self.kind in ("box", "plane"):
            return 0.5 * float(np.linalg.norm(self.size))
        if self.kind == "sphere":
            return self.radius
        return None


@dataclass(frozen=True, eq=False)
class MeshObject:
    """A textured shape on its own pose trajectory (object-to-world).

    ``texel_size`` (m per texel, > 0) defaults to the shape's
    :attr:`~MeshShape.extent` over the texture's width (one copy of the
    texture across the largest side). ``border`` is one of :data:`MESH_BORDERS`.
    """

    shape: MeshShape
    texture: Texture
    trajectory: CameraTrajectory = field(default_factory=ConstantTwist)
    texel_size: float | None = None
    border: str = "repeat"
    name: str = ""

    def __post_init__(self) -> None:
        if self.border not in MESH_BORDERS:
            raise ValueError(f"mesh object border must be one of {MESH_BORDERS}, got {self.border!r}")
        if self.texel_size is None:
            object.__setattr__(self, "texel_size", self.shape.extent / self.texture.shape[1])
        if not (math.isfinite(self.texel_size) and self.texel_size > 0):
            raise ValueError(f"texel_size must be a finite number of metres > 0, got {self.texel_size!r}")


def pose_matrix(trajectory: CameraTrajectory, t: float) -> np.ndarray:
    """The 4 x 4 pose (local-to-world) of ``trajectory`` at ``t`` (s)."""
    rot, c = trajectory.pose(float(t))
    m = np.eye(4)
    m[:3, :3] = rot
    m[:3, 3] = c
    return m


def pose_rate(trajectory: CameraTrajectory, t: float) -> np.ndarray:
    """The 4 x 4 time derivative (per second) of :func:`pose_matrix` at ``t`` (s); last row zero."""
    drot, dc = trajectory.pose_derivative(float(t))
    m = np.zeros((4, 4))
    m[:3, :3] = drot
    m[:3, 3] = dc
    return m


@dataclass(frozen=True, eq=False)
class MeshScene(Scene):
    """Textured objects seen by a camera on a pose trajectory: a :class:`Scene` with no layers.

    Parameters
    ----------
    camera, duration, name, description, source
        As for :class:`Scene`.
    objects : tuple of MeshObject
        At least one.
    trajectory : CameraTrajectory
        The camera's pose (camera-to-world) over time; default: the identity.
    backdrop : float
        Linear intensity (>= 0) where no object is seen; its flow is undefined (masked).
    near, far : float
        Clipping distances of the renderer (m, ``0 < near < far``); the depth
        buffer's resolution is about ``z**2 / (near * 2**24)`` m at depth ``z``.
    """

    background: Layer | None = None
    objects: tuple[MeshObject, ...] = ()
    trajectory: CameraTrajectory = field(default_factory=ConstantTwist)
    backdrop: float = 0.1
    near: float = 0.05
    far: float = 100.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.background is not None or self.foreground:
            raise ValueError("a MeshScene has objects, not layers: leave background and foreground out")
        object.__setattr__(self, "objects", tuple(self.objects))
        if not self.objects or not all(isinstance(o, MeshObject) for o in self.objects):
            raise ValueError(f"a MeshScene needs at least one MeshObject, got {self.objects!r}")
        if not (math.isfinite(self.backdrop) and self.backdrop >= 0):
            raise ValueError(f"backdrop must be a finite intensity >= 0, got {self.backdrop!r}")
        if not (math.isfinite(self.near) and math.isfinite(self.far) and 0 < self.near < self.far):
            raise ValueError(f"need finite 0 < near < far metres, got near={self.near!r}, far={self.far!r}")

    @property
    def layers(self) -> tuple:
        """No layers: a mesh scene's content is :attr:`objects`."""
        return ()
