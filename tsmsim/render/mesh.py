"""Render mesh scenes with pyrender (offscreen, headless) and give their ground-truth flow.

One pyrender pass per time does the rasterisation: a segmentation pass
(:attr:`pyrender.RenderFlags.SEG`, one flat colour per object, no lighting)
gives each sample's object and, from the depth buffer, its depth along the
optical axis. Everything else is numba on those two maps:

- **intensity**: each sample is back-projected to a 3-D point, moved into its
  object's frame, mapped to texture coordinates by the object's shape
  (:class:`~tsmsim.scene.mesh.MeshShape`) and the texture sampled bilinearly
  with the object's border rule, exactly as a planar layer is sampled. So the
  image is float32 linear intensity (no 8-bit colour buffer); with
  ``supersampling = s`` the pass runs at ``s`` times the resolution and each
  pixel is the mean of its ``s x s`` samples, as for planar layers;
- **velocity** at ``t``: the back-projected point ``X`` (camera frame) of each
  pixel centre moves at ``dX/dt = A_k X + b_k``, from the camera's pose rate and
  the pose rate of the object ``k`` it belongs to; the pinhole Jacobian turns
  that into px/s;
- **displacement** ``t0 -> t1``: ``X`` is carried rigidly with its object,
  ``X1 = M_k X + m_k`` (the two camera poses and the two object poses), and
  projected. Valid where the pixel is clear at ``t0`` (same object and no depth
  jump among its four neighbours), the point is in front of the camera at
  ``t1``, lands inside the frame, and at its nearest pixel at ``t1`` the same
  object is seen clearly at a depth within :data:`OCCLUSION_TOLERANCE` (relative)
  plus the local depth spread (else it is occluded or disoccluded).

pyrender, PyOpenGL and trimesh are imported only when a :class:`MeshRenderer`
is made; ``PYOPENGL_PLATFORM`` defaults to ``egl`` (Mesa's EGL renders on the
CPU with no display).
"""

from __future__ import annotations

import os
import threading
from collections import OrderedDict

import numba
import numpy as np

from tsmsim.render.planar import _BORDER_CODES, _box_mean, _fold
from tsmsim.scene.mesh import MeshScene, pose_matrix, pose_rate

__all__ = ["DEPTH_JUMP", "OCCLUSION_TOLERANCE", "MeshRenderer", "load_pyrender"]

DEPTH_JUMP = 0.05
"""Relative depth step between 4-neighbours above which a pixel lies on a depth edge (masked)."""

OCCLUSION_TOLERANCE = 0.01
"""Relative depth slack of the visibility test at ``t1`` (the point's depth against the depth seen there)."""

EVENT_SAMPLE_PERIOD = 0.001
"""Seconds between the renders of :meth:`MeshRenderer.event_flow_truth`."""

SPEED_STRIDE = 4
"""Pixel spacing of the pass from which :meth:`MeshRenderer.max_speed` takes its speeds: a pass at a
quarter of the resolution, each sample at the centre of a 4 x 4 block of pixels."""

_PASSES_KEPT = 8
"""Pixel-resolution passes (depth, object) a renderer keeps, by time."""

_SHAPE_CODES = {"plane": 0, "file": 0, "box": 1, "sphere": 2}
_INSTALL = ("mesh scenes need trimesh, pyrender 0.1.45 and PyOpenGL 3.1.0 (pip install -e '.[mesh]') and an "
            "OpenGL that renders offscreen: Mesa's EGL (Debian/Ubuntu: apt-get install libegl1 libgl1-mesa-dri; "
            "PYOPENGL_PLATFORM=egl, the default here) or OSMesa (PYOPENGL_PLATFORM=osmesa)")


def load_pyrender():
    """Import and return ``(pyrender, trimesh)``, ready for offscreen rendering.

    Sets ``PYOPENGL_PLATFORM=egl`` unless set, and restores ``numpy.infty``
    (removed in numpy 2, still used by pyrender 0.1.45).

    Raises
    ------
    ImportError
        One of them is missing; the message says what to install.
    """
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    if not hasattr(np, "infty"):
        np.infty = np.inf
    try:
        import pyrender
        import trimesh
    except ImportError as err:
        raise ImportError(f"{_INSTALL}; importing failed with: {err}") from err
    return pyrender, trimesh


_VIEWER: list = []
"""The process's one pyrender offscreen renderer (one OpenGL context), shared by every
:class:`MeshRenderer` and never deleted. One, because a pyrender mesh, once drawn, is bound to the
context that drew it (a second context refuses it); never deleted, because pyrender 0.1.45's EGL
``delete`` terminates the EGL display that every context of the process shares. Its viewport is
set to each pass's size."""
_LOCK = threading.Lock()


def _viewer():
    """The process's offscreen renderer (made on first use)."""
    if not _VIEWER:
        pyrender, _ = load_pyrender()
        try:
            _VIEWER.append(pyrender.OffscreenRenderer(8, 8))
        except Exception as err:  # no EGL / OSMesa, a driver error: say what to install
            raise RuntimeError(f"{_INSTALL}; making an offscreen OpenGL context failed with: "
                               f"{type(err).__name__}: {err}") from err
    return _VIEWER[0]


def _geometry(obj, trimesh):
    """The trimesh of ``obj``'s shape, in its own frame (metres), seen from both sides.

    pyrender culls back faces in its segmentation pass whatever its flags, so
    an open surface (a plane, a file mesh that is not watertight) gets each
    triangle twice, once in each winding."""
    mesh = _shape_mesh(obj.shape, trimesh)
    if not mesh.is_watertight:
        faces = np.asarray(mesh.faces)
        mesh = trimesh.Trimesh(np.asarray(mesh.vertices), np.concatenate([faces, faces[:, ::-1]]), process=False)
    return mesh


def _shape_mesh(shape, trimesh):
    """The trimesh of ``shape``, one side."""
    if shape.kind == "box":
        return trimesh.creation.box(extents=shape.size)
    if shape.kind == "sphere":
        return trimesh.creation.icosphere(subdivisions=shape.subdivisions, radius=shape.radius)
    if shape.kind == "plane":
        hx, hy = 0.5 * shape.size[0], 0.5 * shape.size[1]
        vertices = np.array([[-hx, -hy, 0.0], [hx, -hy, 0.0], [hx, hy, 0.0], [-hx, hy, 0.0]])
        return trimesh.Trimesh(vertices, np.array([[0, 1, 2], [0, 2, 3]]), process=False)
    loaded = trimesh.load(str(shape.file.absolute), force="mesh")
    loaded.apply_scale(shape.scale)
    return loaded


@numba.njit(cache=True)
def _texcoord(kind, x, y, z, hx, hy, hz, tex_h, tex_w, texel):
    """Texture coordinates (u, v) of the local surface point (x, y, z) of a shape of ``kind``."""
    if kind == 2:  # sphere: equirectangular, one wrap
        r = np.sqrt(x * x + y * y + z * z)
        if r <= 0.0:
            return 0.0, 0.0
        c = min(1.0, max(-1.0, -y / r))
        u = (np.arctan2(x, z) / (2.0 * np.pi) + 0.5) * tex_w - 0.5
        v = np.arccos(c) / np.pi * tex_h - 0.5
        return u, v
    a, b = x, y
    if kind == 1:  # box: the face of the largest |coordinate| / half side
        fx, fy, fz = abs(x) / hx, abs(y) / hy, abs(z) / hz
        if fx >= fy and fx >= fz:
            a, b = z, y
        elif fy >= fz:
            a, b = x, z
    return a / texel + 0.5 * (tex_w - 1), b / texel + 0.5 * (tex_h - 1)


@numba.njit(cache=True)
def _bilinear(textures, start, th, tw, u, v, border):
    """Bilinear sample at texture point (u, v) of the texture ``textures[start:start + th * tw]`` (rows of
    ``tw``), folded by ``border`` outside it: a planar layer's ``_sample`` for an opaque texture."""
    fu, fv = np.floor(u), np.floor(v)
    iu, iv = int(fu), int(fv)
    au, av = u - fu, v - fv
    if 0 <= iu < tw - 1 and 0 <= iv < th - 1:
        u0, u1, v0, v1 = iu, iu + 1, iv, iv + 1
    else:
        u0, u1 = _fold(iu, tw, border), _fold(iu + 1, tw, border)
        v0, v1 = _fold(iv, th, border), _fold(iv + 1, th, border)
    r0, r1 = start + v0 * tw, start + v1 * tw
    top = textures[r0 + u0] + au * (textures[r0 + u1] - textures[r0 + u0])
    bottom = textures[r1 + u0] + au * (textures[r1 + u1] - textures[r1 + u0])
    return top + av * (bottom - top)


@numba.njit(cache=True, parallel=True, error_model="numpy")
def _shade(out, depth, ids, fx, fy, cx, cy, to_local, kinds, halves, texels, textures, offsets, shapes, borders,
           backdrop):
    """Intensity of every sample of a pass: its object's texture at its surface point, else ``backdrop``."""
    hh, ww = out.shape
    for j in numba.prange(hh):
        for i in range(ww):
            k = ids[j, i] - 1
            if k < 0:
                out[j, i] = backdrop
                continue
            d = np.float64(depth[j, i])
            xc, yc = (i - cx) / fx * d, (j - cy) / fy * d
            x = to_local[k, 0, 0] * xc + to_local[k, 0, 1] * yc + to_local[k, 0, 2] * d + to_local[k, 0, 3]
            y = to_local[k, 1, 0] * xc + to_local[k, 1, 1] * yc + to_local[k, 1, 2] * d + to_local[k, 1, 3]
            z = to_local[k, 2, 0] * xc + to_local[k, 2, 1] * yc + to_local[k, 2, 2] * d + to_local[k, 2, 3]
            th, tw = shapes[k, 0], shapes[k, 1]
            u, v = _texcoord(kinds[k], x, y, z, halves[k, 0], halves[k, 1], halves[k, 2], th, tw, texels[k])
            out[j, i] = _bilinear(textures, offsets[k], th, tw, u, v, borders[k])


@numba.njit(cache=True)
def _clear(clear, depth, ids):
    """True where a pixel shows an object and its four neighbours show the same one with no depth jump."""
    h, w = ids.shape
    for j in range(h):
        for i in range(w):
            k = ids[j, i]
            ok = k > 0
            d = depth[j, i]
            for dj, di in ((-1, 0), (1, 0), (0, -1), (0, 1)):
                if not ok:
                    break
                jj, ii = j + dj, i + di
                if 0 <= jj < h and 0 <= ii < w:
                    if ids[jj, ii] != k or abs(depth[jj, ii] - d) > DEPTH_JUMP * d:
                        ok = False
            clear[j, i] = ok


@numba.njit(cache=True)
def _velocity(vel, depth, ids, fx, fy, cx, cy, rates):
    """Image velocity (px/s) at every pixel showing an object: ``dX = A X + b`` projected; 0 elsewhere."""
    h, w = ids.shape
    for j in range(h):
        for i in range(w):
            k = ids[j, i] - 1
            if k < 0:
                vel[j, i, 0] = 0.0
                vel[j, i, 1] = 0.0
                continue
            z = np.float64(depth[j, i])
            xn, yn = (i - cx) / fx, (j - cy) / fy
            x, y = xn * z, yn * z
            a = rates[k]
            dx = a[0, 0] * x + a[0, 1] * y + a[0, 2] * z + a[0, 3]
            dy = a[1, 0] * x + a[1, 1] * y + a[1, 2] * z + a[1, 3]
            dz = a[2, 0] * x + a[2, 1] * y + a[2, 2] * z + a[2, 3]
            vel[j, i, 0] = fx * (dx - xn * dz) / z
            vel[j, i, 1] = fy * (dy - yn * dz) / z


@numba.njit(cache=True)
def _displace(disp, mask, depth0, ids0, clear0, depth1, ids1, clear1, fx, fy, cx, cy, moves, near, check):
    """Displacement t0 -> t1 of each pixel's point, carried by its object's rigid motion; see the module notes.

    ``check`` False skips the look-up at t1 (only in front and inside the frame are required)."""
    h, w = ids0.shape
    for j in range(h):
        for i in range(w):
            disp[j, i, 0] = 0.0
            disp[j, i, 1] = 0.0
            mask[j, i] = False
            k = ids0[j, i] - 1
            if k < 0:
                continue
            z = np.float64(depth0[j, i])
            x, y = (i - cx) / fx * z, (j - cy) / fy * z
            m = moves[k]
            x1 = m[0, 0] * x + m[0, 1] * y + m[0, 2] * z + m[0, 3]
            y1 = m[1, 0] * x + m[1, 1] * y + m[1, 2] * z + m[1, 3]
            z1 = m[2, 0] * x + m[2, 1] * y + m[2, 2] * z + m[2, 3]
            if not z1 > near:
                continue
            u, v = fx * x1 / z1 + cx, fy * y1 / z1 + cy
            disp[j, i, 0] = u - i
            disp[j, i, 1] = v - j
            if not clear0[j, i] or not (-0.5 <= u < w - 0.5 and -0.5 <= v < h - 0.5):
                continue
            if not check:
                mask[j, i] = True
                continue
            ii, jj = int(np.floor(u + 0.5)), int(np.floor(v + 0.5))
            if ids1[jj, ii] != k + 1 or not clear1[jj, ii]:
                continue
            d = np.float64(depth1[jj, ii])
            spread = 0.0
            for dj, di in ((-1, 0), (1, 0), (0, -1), (0, 1)):
                nj, ni = jj + dj, ii + di
                if 0 <= nj < h and 0 <= ni < w:
                    spread = max(spread, abs(np.float64(depth1[nj, ni]) - d))
            mask[j, i] = abs(z1 - d) <= OCCLUSION_TOLERANCE * z1 + spread


@numba.njit(cache=True)
def _nearest_sample(choice, depths, ids, first, last):
    """Per pixel, the index in ``first .. last`` of the sample with the nearest object (-1 if none)."""
    n, h, w = depths.shape
    for j in range(h):
        for i in range(w):
            best, best_d = -1, np.inf
            for s in range(first[j, i], last[j, i] + 1):
                if ids[s, j, i] > 0 and depths[s, j, i] < best_d:
                    best, best_d = s, depths[s, j, i]
            choice[j, i] = best


_GL_FROM_CV = np.diag([1.0, -1.0, -1.0, 1.0])  # pyrender's camera looks along -z with y up


class MeshRenderer:
    """Renders a :class:`~tsmsim.scene.mesh.MeshScene` with pyrender, and gives its exact flow.

    A :class:`~tsmsim.render.base.Renderer` (see the module notes for what is
    computed how). The ground truth (velocity, displacement, speeds) is taken
    at the pixel centres from a pass at the sensor's resolution, whatever the
    ``supersampling``.

    Parameters
    ----------
    scene : MeshScene
        The scene; its geometry and textures are prepared once here.
    supersampling : int
        Samples per pixel along each axis (1: one sample at the pixel centre).

    Raises
    ------
    ImportError, RuntimeError
        pyrender or trimesh is missing, or no OpenGL context can be made
        offscreen; the message says what to install.
    """

    def __init__(self, scene: MeshScene, supersampling: int = 1):
        if not isinstance(scene, MeshScene):
            raise TypeError(f"MeshRenderer needs a MeshScene, got {type(scene).__name__}")
        if int(supersampling) != supersampling or supersampling < 1:
            raise ValueError(f"supersampling must be a positive integer, got {supersampling!r}")
        pyrender, trimesh = load_pyrender()
        self._pyrender = pyrender
        self.scene = scene
        self.supersampling = ss = int(supersampling)
        h, w = scene.shape
        k = scene.camera.intrinsics
        self._k = (k.fx, k.fy, k.cx, k.cy)
        self._gl = pyrender.Scene(bg_color=[0.0, 0.0, 0.0, 0.0], ambient_light=[0.0, 0.0, 0.0])
        self._nodes, self._colours = [], {}
        for n, obj in enumerate(scene.objects, start=1):
            mesh = pyrender.Mesh.from_trimesh(_geometry(obj, trimesh), smooth=False)
            node = self._gl.add(mesh, pose=pose_matrix(obj.trajectory, 0.0))
            self._nodes.append(node)
            self._colours[node] = np.array([n & 255, (n >> 8) & 255, (n >> 16) & 255], np.uint8)
        self._cameras = {}
        for scale in sorted({1, ss}):  # pixel centre of sample i at (i + 0.5) / scale - 0.5 px
            cam = pyrender.IntrinsicsCamera(k.fx * scale, k.fy * scale, (k.cx + 0.5) * scale, (k.cy + 0.5) * scale,
                                            znear=scene.near, zfar=scene.far)
            self._cameras[scale] = self._gl.add(cam, pose=np.eye(4))
        q = SPEED_STRIDE  # the speed pass: sample I at pixel q * I + (q - 1) / 2, i.e. cx / q in its own pixels
        self._speed_size = (-(-w // q), -(-h // q))
        cam = pyrender.IntrinsicsCamera(k.fx / q, k.fy / q, (k.cx + 0.5) / q, (k.cy + 0.5) / q,
                                        znear=scene.near, zfar=scene.far)
        self._cameras["speed"] = self._gl.add(cam, pose=np.eye(4))
        self._sizes = {scale: (w * scale, h * scale) for scale in self._cameras if scale != "speed"}
        self._sizes["speed"] = self._speed_size
        with _LOCK:
            self._viewer = _viewer()
        textures = [obj.texture.intensity for obj in scene.objects]
        sizes = np.array([t.size for t in textures], np.int64)
        self._textures = np.concatenate([t.ravel() for t in textures]).astype(np.float32)
        self._offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
        self._shapes = np.array([t.shape for t in textures], np.int64)
        self._kinds = np.array([_SHAPE_CODES[obj.shape.kind] for obj in scene.objects], np.int64)
        self._halves = np.array([[0.5 * s for s in obj.shape.size] if obj.shape.kind == "box" else [1.0, 1.0, 1.0]
                                 for obj in scene.objects], np.float64)
        self._texels = np.array([obj.texel_size for obj in scene.objects], np.float64)
        self._borders = np.array([_BORDER_CODES[obj.border] for obj in scene.objects], np.int64)
        self._passes: OrderedDict = OrderedDict()
        self._speeds: dict[float, float] = {}

    # -- rasterisation -------------------------------------------------------------------------

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)``: the sensor's height and width in pixels."""
        return self.scene.shape

    def poses(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``(camera (4, 4), objects (n, 4, 4))``: the camera's and each object's pose (to world) at ``t`` (s)."""
        cam = pose_matrix(self.scene.trajectory, t)
        return cam, np.stack([pose_matrix(obj.trajectory, t) for obj in self.scene.objects])

    def _raster(self, t: float, scale: int) -> tuple[np.ndarray, np.ndarray]:
        """One segmentation pass at ``scale`` x the resolution: ``(depth (m, float32), object (int32, 0 none))``."""
        cam, objects = self.poses(t)
        if not (np.all(np.isfinite(cam)) and np.all(np.isfinite(objects))):
            raise ValueError(f"mesh scene {self.scene.name!r}: a pose is not finite at t = {t:.6g} s")
        for node, pose in zip(self._nodes, objects):
            self._gl.set_pose(node, pose)
        self._gl.set_pose(self._cameras[scale], cam @ _GL_FROM_CV)
        self._gl.main_camera_node = self._cameras[scale]
        flags = self._pyrender.RenderFlags.SEG | self._pyrender.RenderFlags.SKIP_CULL_FACES
        with _LOCK:  # one OpenGL context for the process: one pass at a time
            self._viewer.viewport_width, self._viewer.viewport_height = self._sizes[scale]
            colour, depth = self._viewer.render(self._gl, flags, seg_node_map=self._colours)
        c = colour.astype(np.int32)
        ids = c[..., 0] | (c[..., 1] << 8) | (c[..., 2] << 16)
        ids[(ids > len(self._nodes)) | (depth <= 0)] = 0  # a colour no object has: treat as nothing seen
        return np.ascontiguousarray(depth, np.float32), np.ascontiguousarray(ids, np.int32)

    def raster(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The pixel-resolution pass at ``t`` (s): ``(depth (H, W) float32 m along the optical axis, 0 where
        nothing is seen; object (H, W) int32, 1 + the index into ``scene.objects``, 0 for none;
        clear (H, W) bool, see the module notes)``. The last few are kept."""
        t = float(t)
        hit = self._passes.get(t)
        if hit is None:
            depth, ids = self._raster(t, 1)
            clear = np.empty(ids.shape, bool)
            _clear(clear, depth, ids)
            hit = self._passes[t] = (depth, ids, clear)
            while len(self._passes) > _PASSES_KEPT:
                self._passes.popitem(last=False)
        return hit

    def depth(self, t: float) -> np.ndarray:
        """Depth (H, W) float32 in metres along the optical axis at ``t`` (s); 0 where no object is seen."""
        return self.raster(t)[0]

    def _to_local(self, t: float) -> np.ndarray:
        """Each object's camera-to-object transform at ``t``, (n, 4, 4)."""
        cam, objects = self.poses(t)
        return np.linalg.inv(objects) @ cam

    def render(self, t: float) -> np.ndarray:
        """Linear intensity image ``(H, W)`` float32 at ``t`` (s)."""
        t, ss = float(t), self.supersampling
        depth, ids = self.raster(t)[:2] if ss == 1 else self._raster(t, ss)
        fx, fy, cx, cy = self._k
        buf = np.empty(ids.shape, np.float32)
        _shade(buf, depth, ids, fx * ss, fy * ss, (cx + 0.5) * ss - 0.5, (cy + 0.5) * ss - 0.5,
               np.ascontiguousarray(self._to_local(t)), self._kinds, self._halves, self._texels, self._textures,
               self._offsets, self._shapes, self._borders, float(self.scene.backdrop))
        if ss == 1:
            return buf
        out = np.empty(self.shape, np.float32)
        _box_mean(buf, ss, out)
        return out

    # -- ground truth ----------------------------------------------------------------------------

    def _rates(self, t: float) -> np.ndarray:
        """Each object's ``[A | b]`` (n, 4, 4) at ``t``: camera-frame velocity ``dX/dt = A X + b`` of its points.

        With ``X = C^-1 O x`` (``C``, ``O`` the camera's and the object's poses,
        ``x`` fixed in the object), ``dX/dt = (dC^-1 C + C^-1 dO O^-1 C) X``."""
        cam, objects = self.poses(t)
        dcam = pose_rate(self.scene.trajectory, t)
        dobj = np.stack([pose_rate(obj.trajectory, t) for obj in self.scene.objects])
        cinv = np.linalg.inv(cam)
        dcinv = -cinv @ dcam @ cinv
        return np.ascontiguousarray(dcinv @ cam + cinv @ dobj @ np.linalg.inv(objects) @ cam)

    def _moves(self, t0: float, t1: float) -> np.ndarray:
        """Each object's camera(t0)-to-camera(t1) transform of its points, (n, 4, 4)."""
        cam0, obj0 = self.poses(t0)
        cam1, obj1 = self.poses(t1)
        return np.ascontiguousarray(np.linalg.inv(cam1) @ obj1 @ np.linalg.inv(obj0) @ cam0)

    def velocity(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Instantaneous optical flow at ``t`` (s): ``(velocity (H, W, 2) float32 px/s, mask (H, W) bool)``.

        The mask is True where the pixel is clear (one object, no depth edge
        among its four neighbours); the velocity is given (and exact for the
        rendered geometry) at every pixel showing an object, 0 elsewhere.
        """
        t = float(t)
        depth, ids, clear = self.raster(t)
        vel = np.empty((*self.shape, 2), np.float32)
        _velocity(vel, depth, ids, *self._k, self._rates(t))
        return vel, clear.copy()

    def displacement(self, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray]:
        """Displacement (px) from ``t0`` to ``t1`` (s) of the point seen at each pixel at ``t0``.

        Returns ``(displacement (H, W, 2) float32, mask (H, W) bool)``; see
        the module notes for the mask (occlusion and disocclusion by a depth
        test at ``t1``). 0 where no object is seen or the point is behind the camera.
        """
        t0, t1 = float(t0), float(t1)
        depth0, ids0, clear0 = self.raster(t0)
        depth1, ids1, clear1 = self.raster(t1)
        disp = np.empty((*self.shape, 2), np.float32)
        mask = np.empty(self.shape, bool)
        _displace(disp, mask, depth0, ids0, clear0, depth1, ids1, clear1, *self._k, self._moves(t0, t1),
                  float(self.scene.near), True)
        return disp, mask

    def max_speed(self, t: float) -> float:
        """Largest image speed (px/s) at ``t`` (s) over a grid of image points every :data:`SPEED_STRIDE` px.

        From a pass at a quarter of the resolution (cheaper than a full pass:
        the sampler asks for two speeds per render): the exact speed, for the
        rendered geometry, of the surface seen at each of the grid's points
        (centres of 4 x 4 pixel blocks, object edges included). An estimate,
        not a bound, as the planar renderer's 9 x 9 grid is for planes in
        perspective: it misses objects smaller than the grid's spacing, the
        speed's change between grid points, and objects outside the frame.
        The last few times asked are remembered.
        """
        t = float(t)
        speed = self._speeds.get(t)
        if speed is None:
            q = SPEED_STRIDE
            depth, ids = self._raster(t, "speed")
            vel = np.empty((*ids.shape, 2), np.float32)
            fx, fy, cx, cy = self._k
            _velocity(vel, depth, ids, fx / q, fy / q, (cx + 0.5) / q - 0.5, (cy + 0.5) / q - 0.5, self._rates(t))
            seen = ids > 0
            speed = q * float(np.sqrt(np.max(vel[seen, 0].astype(np.float64) ** 2 + vel[seen, 1] ** 2.0))) \
                if seen.any() else 0.0
            if len(self._speeds) >= 2 * _PASSES_KEPT:
                self._speeds.clear()
            self._speeds[t] = speed
        return speed

    def speed_bound(self, t0: float, t1: float) -> float:
        """Largest image speed (px/s) over ``[t0, t1]`` (s): the largest :meth:`max_speed` at ``t0``, the
        midpoint and ``t1``.

        As for planar layers in perspective, an estimate: it holds where the
        speed peaks at one of those times (monotone over the step, or one peak
        in its middle), up to the speed's change between pixel centres; an
        object entering the frame is seen once it covers a pixel centre.

        Raises
        ------
        ValueError
            ``t0`` or ``t1`` is not finite, or ``t1 < t0``.
        """
        t0, t1 = float(t0), float(t1)
        if not (np.isfinite(t0) and np.isfinite(t1) and t0 <= t1):
            raise ValueError(f"speed_bound needs finite t0 <= t1 in seconds, got t0={t0!r}, t1={t1!r}")
        return max(self.max_speed(t) for t in (t0, 0.5 * (t0 + t1), t1))

    def event_flow_truth(self, t0: float, tau: float, dt: float, latest: np.ndarray | None = None, *,
                         render_interval: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Displacement over ``(t0, t0 + dt)`` of what fired each pixel's latest event in ``(t0 - tau, t0 + dt]``.

        An approximation of :func:`tsmsim.groundtruth.event_flow_truth` for
        meshes. Passes are made every :data:`EVENT_SAMPLE_PERIOD` s (and
        ``render_interval`` before the window). Where ``latest`` (H, W) s is
        finite, the pixel takes, among the samples from ``render_interval``
        plus one sample before its latest event to one after it, the one whose
        surface at the pixel centre was nearest the camera (the front surface
        that swept over the pixel, as the planar truth takes the topmost
        layer); that surface point is carried with its object to ``t0`` and to
        ``t0 + dt`` and the difference of its two projections is the
        displacement, valid where it is in front of the camera at both and
        projects inside the frame at both. Where ``latest`` is None or NaN, the
        result is :meth:`displacement` ``(t0, t0 + dt)``, mask included.
        ``render_interval`` defaults to that of the default sampling, as for
        the planar truth.

        Returns ``(displacement (H, W, 2) float32 px, mask (H, W) bool)``.
        """
        if not (tau > 0 and dt > 0):
            raise ValueError(f"tau and dt must be > 0 s, got tau={tau}, dt={dt}")
        h, w = self.shape
        if latest is not None and np.shape(latest) != (h, w):
            raise ValueError(f"latest must have the sensor shape {(h, w)}, got {np.shape(latest)}")
        if render_interval is None:
            from tsmsim.groundtruth import RENDER_INTERVAL_SAMPLES
            from tsmsim.sensor.sampling import SamplingConfig, longest_step

            render_interval = longest_step(self.max_speed, t0 - tau, t0 + dt, SamplingConfig(),
                                           sample_period=(tau + dt) / (RENDER_INTERVAL_SAMPLES - 1))
        if not render_interval >= 0:
            raise ValueError(f"render_interval must be >= 0 s, got {render_interval!r}")
        t0, t1 = float(t0), float(t0 + dt)
        disp, mask = self.displacement(t0, t1)
        if latest is None or not np.isfinite(latest).any():
            return disp, mask
        fired = np.isfinite(latest)
        n = int(np.ceil((tau + dt) / EVENT_SAMPLE_PERIOD)) + 1
        step = (tau + dt) / (n - 1)
        back = int(np.ceil(render_interval / step)) + 1
        nearest = back + np.clip(np.rint((np.where(fired, latest, t0) - (t0 - tau)) / step), 0, n - 1).astype(np.int64)
        first = np.maximum(nearest - back, 0)
        last = np.minimum(nearest + 1, back + n - 1)
        times = t0 - tau + step * np.arange(-back, n)
        used = np.unique(np.concatenate([np.arange(a, b + 1) for a, b in
                                         np.unique(np.stack([first[fired], last[fired]], 1), axis=0)]))
        depths = np.zeros((times.size, h, w), np.float32)
        ids = np.zeros((times.size, h, w), np.int32)
        for s in used:
            depths[s], ids[s] = self._raster(float(times[s]), 1)
        choice = np.empty((h, w), np.int64)
        _nearest_sample(choice, depths, ids, np.where(fired, first, 0), np.where(fired, last, -1))
        near = float(self.scene.near)
        one = np.ones((h, w), bool)
        for s in np.unique(choice[fired & (choice >= 0)]):
            here = fired & (choice == s)
            ts = float(times[s])
            at0 = np.empty((h, w, 2), np.float32)
            ok0 = np.empty((h, w), bool)
            at1 = np.empty((h, w, 2), np.float32)
            ok1 = np.empty((h, w), bool)
            _displace(at0, ok0, depths[s], ids[s], one, depths[s], ids[s], one, *self._k, self._moves(ts, t0),
                      near, False)
            _displace(at1, ok1, depths[s], ids[s], one, depths[s], ids[s], one, *self._k, self._moves(ts, t1),
                      near, False)
            disp[here] = at1[here] - at0[here]
            mask[here] = ok0[here] & ok1[here]
        lost = fired & (choice < 0)
        disp[lost] = 0.0
        mask[lost] = False
        return disp, mask
