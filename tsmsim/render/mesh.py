"""Render mesh scenes with OpenGL (pyrender's offscreen, headless context) and give their ground-truth flow.

One OpenGL pass per time does the rasterisation, in pyrender's offscreen
context but with this module's own two-line shader, vertex buffers and one
framebuffer per size: each sample gets its object's number and its depth
along the optical axis (the clip ``w``, interpolated perspective-correctly in
float32, so no depth-buffer linearisation), both read back by one
``glReadPixels`` (rows top first: the projection maps image rows down the
window). The depth test is the usual 24-bit buffer. Everything else is numba
on those two maps:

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
  plus the local depth spread (else it is occluded or disoccluded);
- **speeds**: :meth:`MeshRenderer.max_speed` is an analytic bound from the
  geometry, no pass: see :func:`_speed_bound`.

pyrender, PyOpenGL and trimesh are imported only when a :class:`MeshRenderer`
is made; ``PYOPENGL_PLATFORM`` defaults to ``egl`` (Mesa's EGL renders on the
CPU with no display).
"""

from __future__ import annotations

import os
import threading
import weakref
from collections import OrderedDict

import numba
import numpy as np

from tsmsim.groundtruth import event_window_interval
from tsmsim.render.base import speed_at_three_times
from tsmsim.render.planar import _BORDER_CODES, _box_mean, _fold
from tsmsim.scene.mesh import MeshScene, pose_matrix, pose_rate
from tsmsim.scene.motion import ConstantTwist

__all__ = ["DEPTH_JUMP", "OCCLUSION_TOLERANCE", "SPEED_SLACK", "MeshRenderer", "load_pyrender"]

DEPTH_JUMP = 0.05
"""Relative depth step between 4-neighbours above which a pixel lies on a depth edge (masked)."""

OCCLUSION_TOLERANCE = 0.01
"""Relative depth slack of the visibility test at ``t1`` (the point's depth against the depth seen there)."""

EVENT_SAMPLE_PERIOD = 0.001
"""Seconds between the renders of :meth:`MeshRenderer.event_flow_truth`."""

_PASSES_KEPT = 8
"""Pixel-resolution passes (depth, object) a renderer keeps, by time."""

def _is_static(trajectory) -> bool:
    """True for a pose that is the same matrix at every time: a :class:`ConstantTwist` with a zero twist."""
    return type(trajectory) is ConstantTwist and not any(trajectory.linear) and not any(trajectory.angular)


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
:class:`MeshRenderer` and never deleted. One, because GL objects (buffers, framebuffers) belong to the
context that made them; never deleted, because pyrender 0.1.45's EGL
``delete`` terminates the EGL display that every context of the process shares. Only its context
is used: the passes draw with this module's own GL objects (:data:`_GL`)."""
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


_VERTEX_SHADER = """#version 330 core
layout(location = 0) in vec3 position;
uniform mat4 pvm;
out float eye_z;
void main() { gl_Position = pvm * vec4(position, 1.0); eye_z = gl_Position.w; }
"""
_FRAGMENT_SHADER = """#version 330 core
in float eye_z;
uniform float object;
layout(location = 0) out vec2 result;
void main() { result = vec2(eye_z, object); }
"""
_GL: dict = {}
"""GL objects of the shared context: ``"program"`` (the id pass), ``"pvm"``/``"object"`` (its uniform
locations) and ``(width, height)`` -> framebuffer (an RG32F colour and a 24-bit depth renderbuffer),
one per pass size, kept (no resizing between sizes)."""
_DOOMED: list = []
"""Vertex arrays and buffers of renderers gone, deleted at the next pass (with the context current)."""


def _gl_program(gl):
    """The id pass's shader program and its uniform locations (made on first use; context current)."""
    if "program" not in _GL:
        program = gl.glCreateProgram()
        for kind, text in ((gl.GL_VERTEX_SHADER, _VERTEX_SHADER), (gl.GL_FRAGMENT_SHADER, _FRAGMENT_SHADER)):
            shader = gl.glCreateShader(kind)
            gl.glShaderSource(shader, text)
            gl.glCompileShader(shader)
            if not gl.glGetShaderiv(shader, gl.GL_COMPILE_STATUS):
                raise RuntimeError(f"mesh id shader: {gl.glGetShaderInfoLog(shader)!r}")
            gl.glAttachShader(program, shader)
        gl.glLinkProgram(program)
        if not gl.glGetProgramiv(program, gl.GL_LINK_STATUS):
            raise RuntimeError(f"mesh id program: {gl.glGetProgramInfoLog(program)!r}")
        _GL["pvm"] = gl.glGetUniformLocation(program, "pvm")
        _GL["object"] = gl.glGetUniformLocation(program, "object")
        _GL["program"] = program
    return _GL["program"]


def _gl_framebuffer(gl, width, height):
    """The framebuffer of one pass size (made on first use; context current)."""
    key = (int(width), int(height))
    if key not in _GL:
        colour, depth = gl.glGenRenderbuffers(2)
        gl.glBindRenderbuffer(gl.GL_RENDERBUFFER, colour)
        gl.glRenderbufferStorage(gl.GL_RENDERBUFFER, gl.GL_RG32F, *key)
        gl.glBindRenderbuffer(gl.GL_RENDERBUFFER, depth)
        gl.glRenderbufferStorage(gl.GL_RENDERBUFFER, gl.GL_DEPTH_COMPONENT24, *key)
        fb = gl.glGenFramebuffers(1)
        gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, fb)
        gl.glFramebufferRenderbuffer(gl.GL_FRAMEBUFFER, gl.GL_COLOR_ATTACHMENT0, gl.GL_RENDERBUFFER, colour)
        gl.glFramebufferRenderbuffer(gl.GL_FRAMEBUFFER, gl.GL_DEPTH_ATTACHMENT, gl.GL_RENDERBUFFER, depth)
        if gl.glCheckFramebufferStatus(gl.GL_FRAMEBUFFER) != gl.GL_FRAMEBUFFER_COMPLETE:
            raise RuntimeError(f"mesh pass: an RG32F + DEPTH24 framebuffer of {key} is not complete")
        _GL[key] = fb
    return _GL[key]


def _doom(vaos, vbos):
    """Finaliser of a renderer: its vertex arrays and buffers, to delete at the next pass."""
    _DOOMED.append((vaos, vbos))


def _projection(fx, fy, cx, cy, width, height, near, far):
    """Clip coordinates (4, 4) of camera-frame points (x right, y down, z forward) for a pass of
    ``width x height`` samples, sample ``(i, j)`` at ``u = fx x / z + cx = i``, ``v = fy y / z + cy = j``.

    Window ``y`` runs down the image (row 0 read back first); clip ``w = z``; NDC depth -1 at
    ``near`` and +1 at ``far`` (m)."""
    p = np.zeros((4, 4))
    p[0, 0], p[0, 2] = 2.0 * fx / width, 2.0 * (cx + 0.5) / width - 1.0
    p[1, 1], p[1, 2] = 2.0 * fy / height, 2.0 * (cy + 0.5) / height - 1.0
    p[2, 2], p[2, 3] = (far + near) / (far - near), -2.0 * far * near / (far - near)
    p[3, 2] = 1.0
    return p


def _geometry(obj, trimesh):
    """The trimesh of ``obj``'s shape, in its own frame (metres), seen from both sides.

    The pass culls back faces (as pyrender's segmentation pass did), so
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


@numba.njit(cache=True)
def _unpack(buf, n, depth, ids):
    """Split a pass read back (H, W, 2) float32 (depth m, object number) into ``depth`` and ``ids``
    (0 and 0 where nothing, or no object 1 .. n, is seen)."""
    h, w = ids.shape
    for j in range(h):
        for i in range(w):
            d, k = buf[j, i, 0], buf[j, i, 1]
            if d > 0 and 1.0 <= k <= n:
                depth[j, i] = d
                ids[j, i] = np.int32(k)
            else:
                depth[j, i] = 0.0
                ids[j, i] = 0


_BOX_FACES = np.array([[0, 1, 3, 2], [4, 5, 7, 6], [0, 1, 5, 4], [2, 3, 7, 6], [0, 2, 6, 4], [1, 3, 7, 5]], np.int64)
"""The faces of a box whose corner ``4 a + 2 b + c`` is at ``(x_a, y_b, z_c)``, each a cycle of 4 corners."""

SPEED_SLACK = 1e-5
"""Relative margin :meth:`MeshRenderer.max_speed` adds to its bound: covers the float32 rounding of
the depth and velocity maps it bounds (a few 1e-7)."""


@numba.njit(cache=True)
def _clip(poly, n, plane, out):
    """Sutherland-Hodgman: the polygon ``poly[:n]`` (3-D, a cycle) cut to ``plane . (X, 1) >= 0`` into ``out``;
    returns its number of vertices."""
    m = 0
    for a in range(n):
        b = a + 1 if a + 1 < n else 0
        dp = plane[0] * poly[a, 0] + plane[1] * poly[a, 1] + plane[2] * poly[a, 2] + plane[3]
        dq = plane[0] * poly[b, 0] + plane[1] * poly[b, 1] + plane[2] * poly[b, 2] + plane[3]
        if dp >= 0.0:
            out[m, :] = poly[a, :]
            m += 1
        if (dp >= 0.0) != (dq >= 0.0):
            s = dp / (dp - dq)
            out[m, :] = poly[a, :] + s * (poly[b, :] - poly[a, :])
            m += 1
    return m


@numba.njit(cache=True)
def _speed_bound(corners, to_local, lo, hi, rates, planes, frustum, fx, fy, xl, xr, yl, yr):
    """Bound (px/s) on the image speed of every surface point seen at a pixel centre, over all objects.

    Object ``k``'s geometry lies in its local box ``[lo[k], hi[k]]``, whose 8
    corners are ``corners[k]`` (8, 3) in the camera frame; ``to_local[k]``
    (4, 4) maps camera to local coordinates, ``rates[k]`` (4, 4) is its
    ``[A | b]`` (camera-frame velocity ``A X + b``, m/s). A point seen at a
    pixel centre lies in ``Q = box ∩ F``, ``F`` the view volume (``planes``
    (6, 4): near, far and the four planes through the outermost pixel centres,
    ``xl <= x / z <= xr``, ``yl <= y / z <= yr``; ``frustum`` (8, 3) its
    corners); its speed is ``|(fx (dx - xn dz), fy (dy - yn dz))| / z``.
    ``dx - xn dz`` is affine in the point (for a given ``xn``) and in ``xn``,
    so its largest magnitude over ``Q x [xl, xr]`` is at a vertex of ``Q``
    and an end of ``[xl, xr]``; ``z`` is smallest at a vertex of ``Q``. The
    vertices of ``Q`` are those of the box's faces clipped to ``F`` and the
    corners of ``F`` inside the box: so the bound, ``|(fx Nx, fy Ny)| / zmin``
    per object, holds for every point (up to rounding), however far it is
    from the truth (the largest numerator and the nearest depth need not be
    at the same point). 0 for an object outside ``F``.
    """
    best = 0.0
    a = np.empty((16, 3))
    b = np.empty((16, 3))
    for k in range(corners.shape[0]):
        r = rates[k]
        zmin, nx, ny = np.inf, 0.0, 0.0
        for f in range(6 + 8):
            if f < 6:
                for c in range(4):
                    a[c, :] = corners[k, _BOX_FACES[f, c], :]
                n = 4
                for p in range(6):
                    n = _clip(a, n, planes[p], b)
                    a[:n, :] = b[:n, :]
                    if n == 0:
                        break
            else:
                x, y, z = frustum[f - 6, 0], frustum[f - 6, 1], frustum[f - 6, 2]
                inside = True
                for c in range(3):
                    u = to_local[k, c, 0] * x + to_local[k, c, 1] * y + to_local[k, c, 2] * z + to_local[k, c, 3]
                    tol = 1e-9 * (1.0 + abs(lo[k, c]) + abs(hi[k, c]))
                    if not (lo[k, c] - tol <= u <= hi[k, c] + tol):
                        inside = False
                if not inside:
                    continue
                a[0, 0], a[0, 1], a[0, 2] = x, y, z
                n = 1
            for v in range(n):
                x, y, z = a[v, 0], a[v, 1], a[v, 2]
                dx = r[0, 0] * x + r[0, 1] * y + r[0, 2] * z + r[0, 3]
                dy = r[1, 0] * x + r[1, 1] * y + r[1, 2] * z + r[1, 3]
                dz = r[2, 0] * x + r[2, 1] * y + r[2, 2] * z + r[2, 3]
                zmin = min(zmin, z)
                nx = max(nx, abs(dx - xl * dz), abs(dx - xr * dz))
                ny = max(ny, abs(dy - yl * dz), abs(dy - yr * dz))
        if zmin < np.inf and zmin > 0.0:
            best = max(best, np.sqrt((fx * nx) ** 2 + (fy * ny) ** 2) / zmin)
    return best


class MeshRenderer:
    """Renders a :class:`~tsmsim.scene.mesh.MeshScene` with OpenGL, and gives its exact flow.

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
        _, trimesh = load_pyrender()
        self.scene = scene
        self.supersampling = ss = int(supersampling)
        h, w = scene.shape
        k = scene.camera.intrinsics
        self._k = (k.fx, k.fy, k.cx, k.cy)
        n = len(scene.objects)
        meshes = [_geometry(obj, trimesh) for obj in scene.objects]
        # Each object's box (local, m) and its 8 corners 4 a + 2 b + c at (x_a, y_b, z_c): for the speed bound.
        self._lo = np.array([np.asarray(m.vertices).min(0) for m in meshes], np.float64)
        self._hi = np.array([np.asarray(m.vertices).max(0) for m in meshes], np.float64)
        bits = np.array([[(c >> 2) & 1, (c >> 1) & 1, c & 1] for c in range(8)], bool)
        self._corners = np.where(bits[None], self._hi[:, None], self._lo[:, None])  # (n, 8, 3)
        near, far = float(scene.near), float(scene.far)
        xl, xr, yl, yr = -k.cx / k.fx, (w - 1 - k.cx) / k.fx, -k.cy / k.fy, (h - 1 - k.cy) / k.fy
        self._view = (xl, xr, yl, yr)
        self._planes = np.array([[0, 0, 1, -near], [0, 0, -1, far], [1, 0, -xl, 0], [-1, 0, xr, 0],
                                 [0, 1, -yl, 0], [0, -1, yr, 0]], np.float64)
        self._frustum = np.array([[x * z, y * z, z] for z in (near, far) for x in (xl, xr) for y in (yl, yr)])
        # Pass sizes and projections: sample i of the pass at scale s is at pixel (i + 0.5) / s - 0.5.
        self._sizes = {s: (w * s, h * s) for s in sorted({1, ss})}
        self._projections = {s: _projection(k.fx * s, k.fy * s, (k.cx + 0.5) * s - 0.5, (k.cy + 0.5) * s - 0.5,
                                            w * s, h * s, near, far) for s in self._sizes}
        self._reads = {s: np.empty((hh, ww, 2), np.float32) for s, (ww, hh) in self._sizes.items()}
        with _LOCK:
            self._viewer = _viewer()
            self._viewer._platform.make_current()
            from OpenGL import GL as gl

            self._glmod = gl
            _gl_program(gl)
            self._vaos, self._vbos, self._counts = [], [], []
            for mesh in meshes:  # one vertex array per object: its triangles' corners, float32, unindexed
                positions = np.ascontiguousarray(np.asarray(mesh.vertices)[np.asarray(mesh.faces)].reshape(-1, 3),
                                                 np.float32)
                vao, vbo = gl.glGenVertexArrays(1), gl.glGenBuffers(1)
                gl.glBindVertexArray(vao)
                gl.glBindBuffer(gl.GL_ARRAY_BUFFER, vbo)
                gl.glBufferData(gl.GL_ARRAY_BUFFER, positions.nbytes, positions, gl.GL_STATIC_DRAW)
                gl.glVertexAttribPointer(0, 3, gl.GL_FLOAT, False, 0, None)
                gl.glEnableVertexAttribArray(0)
                gl.glBindVertexArray(0)
                self._vaos.append(int(vao))
                self._vbos.append(int(vbo))
                self._counts.append(len(positions))
        weakref.finalize(self, _doom, list(self._vaos), list(self._vbos))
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
        self._n = n
        trajectories = [scene.trajectory] + [obj.trajectory for obj in scene.objects]
        # A static pose (a zero twist) is the same matrix at every time, exactly: evaluated once.
        self._fixed = [(pose_matrix(tr, 0.0), pose_rate(tr, 0.0)) if _is_static(tr) else None for tr in trajectories]
        self._trajectories = trajectories
        self._passes: OrderedDict = OrderedDict()
        self._pose_cache: OrderedDict = OrderedDict()
        self._speeds: OrderedDict = OrderedDict()

    # -- rasterisation -------------------------------------------------------------------------

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)``: the sensor's height and width in pixels."""
        return self.scene.shape

    def _kinematics(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(camera pose (4, 4), object poses (n, 4, 4), camera rate (4, 4), object rates (n, 4, 4))`` at
        ``t`` (s), to world; the last few times are kept, static poses evaluated once."""
        hit = self._pose_cache.get(t)
        if hit is None:
            pairs = [fixed if fixed is not None else (pose_matrix(tr, t), pose_rate(tr, t))
                     for fixed, tr in zip(self._fixed, self._trajectories)]
            hit = (pairs[0][0], np.stack([p[0] for p in pairs[1:]]), pairs[0][1], np.stack([p[1] for p in pairs[1:]]))
            self._pose_cache[t] = hit
            while len(self._pose_cache) > 4 * _PASSES_KEPT:
                self._pose_cache.popitem(last=False)
        return hit

    def poses(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``(camera (4, 4), objects (n, 4, 4))``: the camera's and each object's pose (to world) at ``t`` (s)."""
        cam, objects = self._kinematics(float(t))[:2]
        return cam.copy(), objects.copy()

    def _raster(self, t: float, scale: int) -> tuple[np.ndarray, np.ndarray]:
        """One pass at ``scale`` x the resolution: ``(depth (m, float32, 0 none), object (int32, 0 none))``."""
        t = float(t)
        cam, objects = self._kinematics(t)[:2]
        if not (np.all(np.isfinite(cam)) and np.all(np.isfinite(objects))):
            raise ValueError(f"mesh scene {self.scene.name!r}: a pose is not finite at t = {t:.6g} s")
        pvm = (self._projections[scale] @ np.linalg.inv(cam) @ objects).astype(np.float32)
        width, height = self._sizes[scale]
        buf = self._reads[scale]
        gl = self._glmod
        with _LOCK:  # one OpenGL context for the process: one pass at a time
            self._viewer._platform.make_current()
            while _DOOMED:
                vaos, vbos = _DOOMED.pop()
                gl.glDeleteVertexArrays(len(vaos), vaos)
                gl.glDeleteBuffers(len(vbos), vbos)
            gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, _gl_framebuffer(gl, width, height))
            gl.glViewport(0, 0, width, height)
            gl.glDisable(gl.GL_MULTISAMPLE)
            gl.glDisable(gl.GL_BLEND)
            gl.glEnable(gl.GL_DEPTH_TEST)
            gl.glDepthMask(gl.GL_TRUE)
            gl.glDepthFunc(gl.GL_LESS)
            gl.glDepthRange(0.0, 1.0)
            gl.glEnable(gl.GL_CULL_FACE)  # outward faces only (open surfaces come twice, one per winding)
            gl.glCullFace(gl.GL_BACK)
            gl.glFrontFace(gl.GL_CW)  # window y runs down the image: a mirror, so outward faces turn clockwise
            gl.glClearColor(0.0, 0.0, 0.0, 0.0)
            gl.glClearDepth(1.0)
            gl.glClear(gl.GL_COLOR_BUFFER_BIT | gl.GL_DEPTH_BUFFER_BIT)
            gl.glUseProgram(_GL["program"])
            for k in range(self._n):
                gl.glUniformMatrix4fv(_GL["pvm"], 1, gl.GL_TRUE, pvm[k])
                gl.glUniform1f(_GL["object"], float(k + 1))
                gl.glBindVertexArray(self._vaos[k])
                gl.glDrawArrays(gl.GL_TRIANGLES, 0, self._counts[k])
            gl.glBindVertexArray(0)
            gl.glPixelStorei(gl.GL_PACK_ALIGNMENT, 4)
            gl.glReadPixels(0, 0, width, height, gl.GL_RG, gl.GL_FLOAT, buf)
        depth = np.empty((height, width), np.float32)
        ids = np.empty((height, width), np.int32)
        _unpack(buf, self._n, depth, ids)
        return depth, ids

    def raster(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The pixel-resolution pass at ``t`` (s): ``(depth (H, W) float32 m along the optical axis, 0 where
        nothing is seen; object (H, W) int32, 1 + the index into ``scene.objects``, 0 for none;
        clear (H, W) bool, see the module notes)``. The last few are kept."""
        t = float(t)
        hit = self._pass(t)
        if hit[2] is None:  # clear is made when first asked (render needs only depth and object)
            hit[2] = np.empty(hit[1].shape, bool)
            _clear(hit[2], hit[0], hit[1])
        return hit[0], hit[1], hit[2]

    def _pass(self, t: float) -> list:
        """The kept pixel-resolution pass at ``t``: ``[depth, object, clear or None]``."""
        hit = self._passes.get(t)
        if hit is None:
            hit = self._passes[t] = [*self._raster(t, 1), None]
            while len(self._passes) > _PASSES_KEPT:
                self._passes.popitem(last=False)
        return hit

    def depth(self, t: float) -> np.ndarray:
        """Depth (H, W) float32 in metres along the optical axis at ``t`` (s); 0 where no object is seen."""
        return self.raster(t)[0]

    def _to_local(self, t: float) -> np.ndarray:
        """Each object's camera-to-object transform at ``t``, (n, 4, 4)."""
        cam, objects = self._kinematics(float(t))[:2]
        return np.linalg.inv(objects) @ cam

    def render(self, t: float) -> np.ndarray:
        """Linear intensity image ``(H, W)`` float32 at ``t`` (s)."""
        t, ss = float(t), self.supersampling
        depth, ids = self._pass(t)[:2] if ss == 1 else self._raster(t, ss)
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
        cam, objects, dcam, dobj = self._kinematics(float(t))
        cinv = np.linalg.inv(cam)
        dcinv = -cinv @ dcam @ cinv
        return np.ascontiguousarray(dcinv @ cam + cinv @ dobj @ np.linalg.inv(objects) @ cam)

    def _moves(self, t0: float, t1: float) -> np.ndarray:
        """Each object's camera(t0)-to-camera(t1) transform of its points, (n, 4, 4)."""
        cam0, obj0 = self._kinematics(float(t0))[:2]
        cam1, obj1 = self._kinematics(float(t1))[:2]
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
        """A bound (px/s) on the image speed at ``t`` (s) of every surface point seen at a pixel centre.

        Analytic, no pass (see :func:`_speed_bound`): per object, the largest
        numerator of the pinhole velocity over the vertices of its local
        bounding box clipped to the view volume, over the nearest depth there;
        the largest over the objects, plus :data:`SPEED_SLACK`. It bounds
        :meth:`velocity` at every pixel showing an object (tested), and is
        above the largest speed seen by the spread of the numerator and of
        the depth over an object's box (measured 1.0-1.6x on the catalogue
        scenes). The last few times asked are remembered.
        """
        t = float(t)
        speed = self._speeds.get(t)
        if speed is None:
            cam, objects = self._kinematics(t)[:2]
            to_cam = np.linalg.inv(cam) @ objects  # (n, 4, 4) local -> camera
            corners = np.einsum("kij,kcj->kci", to_cam[:, :3, :3], self._corners) + to_cam[:, None, :3, 3]
            fx, fy = self._k[:2]
            speed = (1.0 + SPEED_SLACK) * _speed_bound(
                np.ascontiguousarray(corners), np.ascontiguousarray(np.linalg.inv(to_cam)), self._lo, self._hi,
                self._rates(t), self._planes, self._frustum, fx, fy, *self._view)
            self._speeds[t] = speed
            while len(self._speeds) > 4 * _PASSES_KEPT:
                self._speeds.popitem(last=False)
        return speed

    def speed_bound(self, t0: float, t1: float) -> float:
        """Largest image speed (px/s) over ``[t0, t1]`` (s): the largest :meth:`max_speed` at ``t0``, the
        midpoint and ``t1``.

        Each of the three is a bound at its time; over the interval the
        result is, as for planar layers in perspective, an estimate: it holds
        where the bound peaks at one of those times (monotone over the step,
        or one peak in its middle). An object entering the frame counts once
        its box enters the view volume.

        Raises
        ------
        ValueError
            ``t0`` or ``t1`` is not finite, or ``t1 < t0``.
        """
        return speed_at_three_times(self.max_speed, t0, t1)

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
        render_interval = event_window_interval(self, t0, tau, dt, latest, render_interval)
        h, w = self.shape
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
