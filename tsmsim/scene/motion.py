"""Motions: each gives a layer's homography ``H(t)`` and its exact derivative.

``H(t)`` maps homogeneous texture pixel coordinates ``(u, v, 1)`` to
homogeneous image pixel coordinates. Everything the renderer and the ground
truth need follows from ``H(t)`` and ``dH/dt``; both are analytic here (no
finite differences), so ground-truth flow is exact.

Two families:

- :class:`AffineMotion`: a 2D sprite or background moved in the image plane
  by translation, rotation and scale about a centre, each a
  :class:`Trajectory` (constant rate or keyframed with a C2 cubic spline).
- :class:`PlaneMotion`: a textured plane in the world seen by a pinhole
  camera whose pose follows a 6-DoF :class:`CameraTrajectory` (constant body
  twist, or keyframed poses with cubic-spline positions and a
  :class:`scipy.spatial.transform.RotationSpline`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation, RotationSpline

__all__ = [
    "AffineMotion",
    "CameraTrajectory",
    "ConstantTwist",
    "Intrinsics",
    "KeyframedPoses",
    "Motion",
    "PlaneMotion",
    "Trajectory",
    "constant",
    "keyframes",
]


class Trajectory:
    """A value (scalar or vector) as a smooth function of time in seconds.

    Build with :func:`constant` (``start + rate * t``) or :func:`keyframes`
    (C2 cubic spline through ``(time, value)`` pairs, natural ends).
    """

    def __init__(self, value, derivative, dim: int, description: str):
        self._value = value
        self._derivative = derivative
        self.dim = dim
        self.description = description

    def value(self, t: float) -> np.ndarray:
        """The value at time ``t`` (s), shape ``(dim,)``."""
        return np.asarray(self._value(t), dtype=np.float64).reshape(self.dim)

    def derivative(self, t: float) -> np.ndarray:
        """The rate of change at ``t`` in units per second, shape ``(dim,)``."""
        return np.asarray(self._derivative(t), dtype=np.float64).reshape(self.dim)

    def __repr__(self) -> str:
        return f"Trajectory({self.description})"


def constant(start, rate=0.0) -> Trajectory:
    """``start + rate * t``: a constant-rate trajectory."""
    start = np.atleast_1d(np.asarray(start, dtype=np.float64))
    rate = np.broadcast_to(np.atleast_1d(np.asarray(rate, dtype=np.float64)), start.shape).copy()
    return Trajectory(lambda t: start + rate * t, lambda t: rate, start.size, f"start={start}, rate={rate}")


def keyframes(times, values) -> Trajectory:
    """A C2 cubic spline through keyframes (natural boundary conditions).

    Two keyframes give linear motion. Outside the keyframe range the
    spline's end polynomials extrapolate; keep a scene's duration inside it.
    """
    times = np.asarray(times, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    if values.ndim == 1:
        values = values[:, None]
    if times.ndim != 1 or times.size < 2 or values.shape[0] != times.size:
        raise ValueError(
            f"keyframes need at least two times and one value per time, got {times.size} times "
            f"and {values.shape[0]} values"
        )
    if np.any(np.diff(times) <= 0):
        raise ValueError(f"keyframe times must be strictly increasing, got {times.tolist()}")
    bc = "natural" if times.size > 2 else "not-a-knot"
    spline = CubicSpline(times, values, axis=0, bc_type=bc)
    slope = spline.derivative()
    return Trajectory(spline, slope, values.shape[1], f"keyframes at {times.tolist()}")


def _translation(tx: float, ty: float) -> np.ndarray:
    return np.array([[1.0, 0.0, tx], [0.0, 1.0, ty], [0.0, 0.0, 1.0]])


class Motion:
    """Interface: ``homography(t)`` and ``homography_derivative(t)`` (both 3x3)."""

    def homography(self, t: float) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def homography_derivative(self, t: float) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def inverse_homography(self, t: float) -> np.ndarray:
        """``H(t)^-1`` (3x3), mapping image to texture coordinates at ``t`` (s).

        Raises
        ------
        ValueError
            ``H(t)`` is not invertible at ``t`` (named in the message): a
            camera that lies in the plane it looks at, or a texture scaled to
            nothing. Scenes from the loader are checked for this over their
            duration; this catches times outside it and scenes built in code.
        """
        with np.errstate(all="ignore"):
            try:
                inverse = np.linalg.inv(self.homography(t))
            except np.linalg.LinAlgError:
                inverse = None
        if inverse is None or not np.all(np.isfinite(inverse)):
            raise ValueError(f"{type(self).__name__}: the homography is singular at t = {t:.6g} s (a camera "
                             f"that lies in the plane it looks at, or a texture scaled to nothing)")
        return inverse


@dataclass(frozen=True)
class AffineMotion(Motion):
    """Translation, rotation and scale of a layer in the image plane.

    The texture is first placed with texture pixel ``(0, 0)`` at image point
    ``origin`` and ``texture_scale`` image pixels per texture pixel; then at
    time ``t`` it is scaled by ``exp(log_scale(t))`` and rotated by
    ``angle(t)`` (radians, clockwise on screen since y points down) about
    ``center``, and translated by ``translation(t)`` (image px).
    """

    translation: Trajectory = field(default_factory=lambda: constant([0.0, 0.0]))
    angle: Trajectory = field(default_factory=lambda: constant(0.0))
    log_scale: Trajectory = field(default_factory=lambda: constant(0.0))
    center: tuple[float, float] = (0.0, 0.0)
    origin: tuple[float, float] = (0.0, 0.0)
    texture_scale: float = 1.0

    def __post_init__(self) -> None:
        for name, dim in (("translation", 2), ("angle", 1), ("log_scale", 1)):
            if getattr(self, name).dim != dim:
                raise ValueError(f"{name} must be a {dim}-D trajectory, got {getattr(self, name).dim}-D")
        if not self.texture_scale > 0:
            raise ValueError(f"texture_scale must be > 0, got {self.texture_scale}")

    def _placement(self) -> np.ndarray:
        s = self.texture_scale
        return np.array([[s, 0.0, self.origin[0]], [0.0, s, self.origin[1]], [0.0, 0.0, 1.0]])

    def _linear(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The 2x2 linear part ``A = s R`` and its time derivative."""
        theta = self.angle.value(t)[0]
        s = np.exp(self.log_scale.value(t)[0])
        c, n = np.cos(theta), np.sin(theta)
        rot = np.array([[c, -n], [n, c]])
        drot = np.array([[-n, -c], [c, -n]]) * self.angle.derivative(t)[0]
        ds = s * self.log_scale.derivative(t)[0]
        return s * rot, ds * rot + s * drot

    def homography(self, t: float) -> np.ndarray:
        lin, _ = self._linear(t)
        cx, cy = self.center
        tr = self.translation.value(t)
        m = np.eye(3)
        m[:2, :2] = lin
        return _translation(cx + tr[0], cy + tr[1]) @ m @ _translation(-cx, -cy) @ self._placement()

    def homography_derivative(self, t: float) -> np.ndarray:
        # H = T(c + tr) M T(-c) P, and T(c + tr) dM = dM, dT(c + tr) M = dT: so
        # dH/dt = (dT + dM) T(-c) P.
        _, dlin = self._linear(t)
        d = np.zeros((3, 3))
        d[:2, :2] = dlin
        d[:2, 2] = self.translation.derivative(t)
        cx, cy = self.center
        return d @ _translation(-cx, -cy) @ self._placement()


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels (``fx, fy`` focal lengths, ``cx, cy`` principal point)."""

    fx: float
    fy: float
    cx: float
    cy: float

    @property
    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


def _hat(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _se3_exp(v: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``expm([[w^, v], [0, 0]])`` in closed form (Rodrigues), 4x4.

    Closed form rather than :func:`scipy.linalg.expm`, which is 100x slower
    per call and, through BLAS threads, slows the renderer's own threads.
    """
    theta = float(np.linalg.norm(w))
    k = _hat(w)
    k2 = k @ k
    if theta < 1e-4:  # Taylor series, error below theta**4
        a, b, c = 1.0 - theta**2 / 6, 0.5 - theta**2 / 24, 1.0 / 6 - theta**2 / 120
    else:
        a = np.sin(theta) / theta
        b = (1.0 - np.cos(theta)) / theta**2
        c = (theta - np.sin(theta)) / theta**3
    out = np.eye(4)
    out[:3, :3] = np.eye(3) + a * k + b * k2
    out[:3, 3] = (np.eye(3) + b * k + c * k2) @ v
    return out


class CameraTrajectory:
    """Camera-to-world pose ``(R, c)`` over time and its derivative.

    ``pose(t)`` returns ``(R, c)``; ``pose_derivative(t)`` returns
    ``(dR/dt, dc/dt)``. The camera looks along its +z axis, x right, y down.
    """

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - interface
        raise NotImplementedError

    def pose_derivative(self, t: float) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
        raise NotImplementedError


@dataclass(frozen=True)
class ConstantTwist(CameraTrajectory):
    """``T_wc(t) = T_wc(0) exp(t [v, w]^)``: constant body-frame twist.

    ``linear`` is in metres per second along the camera's own axes, ``angular``
    in radians per second about them (body frame). ``position`` and
    ``rotation`` (a rotation vector, radians) give the pose at ``t = 0``.
    """

    linear: tuple[float, float, float] = (0.0, 0.0, 0.0)
    angular: tuple[float, float, float] = (0.0, 0.0, 0.0)
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rotation: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def _twist_matrix(self) -> np.ndarray:
        xi = np.zeros((4, 4))
        xi[:3, :3] = _hat(np.asarray(self.angular, dtype=np.float64))
        xi[:3, 3] = self.linear
        return xi

    def _pose4(self, t: float) -> np.ndarray:
        t0 = np.eye(4)
        t0[:3, :3] = Rotation.from_rotvec(self.rotation).as_matrix()
        t0[:3, 3] = self.position
        return t0 @ _se3_exp(t * np.asarray(self.linear, float), t * np.asarray(self.angular, float))

    def pose(self, t):
        m = self._pose4(t)
        return m[:3, :3], m[:3, 3]

    def pose_derivative(self, t):
        d = self._pose4(t) @ self._twist_matrix()
        return d[:3, :3], d[:3, 3]


class KeyframedPoses(CameraTrajectory):
    """Poses at keyframes, positions by a C2 cubic spline, rotations by a
    :class:`~scipy.spatial.transform.RotationSpline` (C2, body angular rate)."""

    def __init__(self, times, positions, rotations):
        times = np.asarray(times, dtype=np.float64)
        rotations = np.asarray(rotations, dtype=np.float64)
        self.times = times
        self._positions = keyframes(times, np.asarray(positions, dtype=np.float64).reshape(-1, 3))
        if rotations.shape != (times.size, 3):
            raise ValueError(f"need one rotation vector (3 values) per keyframe, got shape {rotations.shape}")
        self._rotations = RotationSpline(times, Rotation.from_rotvec(rotations))

    def pose(self, t):
        return self._rotations(t).as_matrix(), self._positions.value(t)

    def pose_derivative(self, t):
        rot = self._rotations(t).as_matrix()
        omega_body = self._rotations(t, 1)
        return rot @ _hat(omega_body), self._positions.derivative(t)


@dataclass(frozen=True)
class PlaneMotion(Motion):
    """A textured plane seen by a moving pinhole camera.

    At ``t = 0`` with the identity pose the plane is at ``depth`` metres on
    the optical axis, tilted by ``plane_rotation`` (rotation vector, radians)
    about its centre, and the texture's centre pixel projects to the principal
    point with ``texture_scale`` image px per texture px (for an untilted plane).
    """

    intrinsics: Intrinsics
    camera: CameraTrajectory
    texture_size: tuple[int, int]  # (height, width) in texture pixels
    depth: float = 1.0
    plane_rotation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    texture_scale: float = 1.0

    def __post_init__(self) -> None:
        if not self.depth > 0:
            raise ValueError(f"plane depth must be > 0 metres, got {self.depth}")
        if not self.texture_scale > 0:
            raise ValueError(f"texture_scale must be > 0, got {self.texture_scale}")

    def _plane_basis(self) -> np.ndarray:
        """3x3 ``B`` with world point ``X = B @ (u, v, 1)``."""
        h, w = self.texture_size
        metres_per_texel = self.depth * self.texture_scale / self.intrinsics.fx
        rot = Rotation.from_rotvec(self.plane_rotation).as_matrix()
        e1, e2 = rot[:, 0] * metres_per_texel, rot[:, 1] * metres_per_texel
        uc, vc = (w - 1) / 2.0, (h - 1) / 2.0
        centre = np.array([0.0, 0.0, self.depth])
        return np.column_stack([e1, e2, centre - uc * e1 - vc * e2])

    def camera_distance(self, t: float) -> float:
        """Signed distance in metres from the camera centre to the plane at ``t`` (s).

        Positive on the side of the plane that the camera sees from the
        identity pose (the plane's front). The homography is singular where
        it is 0: the camera lies in the plane.
        """
        _, c = self.camera.pose(t)
        normal = Rotation.from_rotvec(self.plane_rotation).as_matrix()[:, 2]
        return float(normal @ (np.array([0.0, 0.0, self.depth]) - c))

    def homography(self, t: float) -> np.ndarray:
        rot, c = self.camera.pose(t)
        r_cw = rot.T
        t_cw = -r_cw @ c
        return self.intrinsics.matrix @ (r_cw @ self._plane_basis() + np.outer(t_cw, [0.0, 0.0, 1.0]))

    def homography_derivative(self, t: float) -> np.ndarray:
        rot, c = self.camera.pose(t)
        drot, dc = self.camera.pose_derivative(t)
        dr_cw = drot.T
        dt_cw = -dr_cw @ c - rot.T @ dc
        return self.intrinsics.matrix @ (dr_cw @ self._plane_basis() + np.outer(dt_cw, [0.0, 0.0, 1.0]))
