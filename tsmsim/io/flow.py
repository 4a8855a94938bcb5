"""Flow files: an estimated dense flow with its window, method and solver facts, as ``.npz``.

Keys (``.npy`` members of a deflate-compressed zip, readable with ``np.load``)::

    format          ()        str      "tsmsim-flow"
    format_version  ()        int64    1
    flow            (H, W, 2) float64  px per dt over (t0, t0 + dt], [..., 0] along x
    velocity        (H, W, 2) float32  px/s, flow / dt (for plain numpy users; not read back)
    data_mask       (H, W)    bool     True where the events gave the solver data
    t0, tau, dt     ()        float64  the window, s
    method          ()        str      the estimator ("surface_matching", "variance", ...)
    info_json       ()        str      the solver's facts as JSON
    intensity       (H, W)    float32  optional: the log intensity at t0 + dt of a method that
                                       estimates one ("reconstruction"), up to a per-pixel offset

Files are written atomically (a temporary name, then a rename) and read
back exactly: every array bit for bit, ``info`` as JSON gives it back (tuples
become lists, numpy scalars Python numbers). Files of the first ``tsmsim
estimate``, which stored ``flow`` as float32 and no ``format_version``, are
read too.

:func:`write_dsec_png` and :func:`read_dsec_png` store one flow as a 16-bit
PNG in the convention of the DSEC benchmark's flow maps (see
:data:`DSEC_FLOW_SCALE`).
"""

from __future__ import annotations

import io
import json
import math
import os
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tsmsim.io._atomic import AtomicTarget, write_atomically
from tsmsim.io._errors import output_error, require_content

__all__ = [
    "DSEC_FLOW_OFFSET", "DSEC_FLOW_SCALE", "FLOW_FORMAT", "FLOW_FORMAT_VERSION", "FLOW_SUFFIXES", "FLO_MAGIC",
    "FLO_UNKNOWN", "FlowFile", "MVSEC_KEYS", "read_dsec_png", "read_flo", "read_flow", "read_mvsec_npz",
    "write_dsec_png", "write_flo", "write_flow", "write_mvsec_npz",
]

FLOW_FORMAT = "tsmsim-flow"
"""Value of the key ``format`` that marks a tsmsim flow file."""

FLOW_FORMAT_VERSION = 1
"""Layout version written under ``format_version``; files without the key are version 1."""

FLOW_SUFFIXES = (".npz",)
"""Suffixes of flow files (for :func:`tsmsim.io.check_output`)."""

_ARRAY_KEYS = ("flow", "data_mask")
_SCALAR_KEYS = ("t0", "tau", "dt", "method", "info_json")


def _json_value(value: Any) -> Any:
    """numpy scalars and arrays as the Python values JSON stores; anything else is refused."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} {value!r} is not JSON-serialisable")


@dataclass(frozen=True, eq=False)
class FlowFile:
    """An estimated flow, validated on construction.

    Parameters
    ----------
    flow : (H, W, 2) array_like of float
        Flow in px per ``dt`` over ``(t0, t0 + dt]``, ``[..., 0]`` along x;
        stored as float64.
    data_mask : (H, W) array_like of bool
        True where the events gave the solver data.
    t0 : float
        Reference time in seconds, finite.
    tau : float
        Time-surface window in seconds, ``> 0``.
    dt : float
        Shift of the second surface in seconds, ``0 < dt < tau``: the unit of ``flow``.
    method : str
        The estimator's name, not empty.
    info : dict
        Facts from the solver (iterations, timings, ...), stored as JSON:
        numbers, strings, lists, dicts, numpy scalars and arrays.
    intensity : (H, W) array_like of float or None
        The method's log intensity at ``t0 + dt`` (default None: the method gives none),
        stored as float32.

    Raises
    ------
    ValueError
        A shape, dtype or value outside the above; the message names the
        field and what was expected.
    """

    flow: np.ndarray
    data_mask: np.ndarray
    t0: float
    tau: float
    dt: float
    method: str
    info: dict
    intensity: np.ndarray | None = None

    def __post_init__(self) -> None:
        flow = np.asarray(self.flow)
        if flow.dtype.kind not in "fiu" or flow.ndim != 3 or flow.shape[2] != 2:
            raise ValueError(f"flow must be a float array of shape (H, W, 2) in px per dt, "
                             f"got {flow.dtype} of shape {flow.shape}")
        mask = np.asarray(self.data_mask)
        if mask.dtype != bool or mask.shape != flow.shape[:2]:
            raise ValueError(f"data_mask must be a bool array of shape {flow.shape[:2]} (H, W of the flow), "
                             f"got {mask.dtype} of shape {mask.shape}")
        times = {}
        for name in ("t0", "tau", "dt"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
                    or not math.isfinite(value):
                raise ValueError(f"{name} must be a finite number of seconds, got {value!r}")
            times[name] = float(value)
        if not 0 < times["dt"] < times["tau"]:
            raise ValueError(f"the window must have 0 < dt < tau, got dt={times['dt']!r} s, tau={times['tau']!r} s")
        if not isinstance(self.method, str) or not self.method:
            raise ValueError(f"method must be the estimator's name (a non-empty str), got {self.method!r}")
        if not isinstance(self.info, dict):
            raise ValueError(f"info must be a dict, got {type(self.info).__name__}")
        if self.intensity is not None:
            intensity = np.asarray(self.intensity)
            if intensity.dtype.kind not in "fiu" or intensity.shape != flow.shape[:2]:
                raise ValueError(f"intensity must be a float array of shape {flow.shape[:2]} (H, W of the flow) "
                                 f"in log units, or None, got {intensity.dtype} of shape {intensity.shape}")
            object.__setattr__(self, "intensity", intensity.astype(np.float32))
        object.__setattr__(self, "flow", flow.astype(np.float64))
        object.__setattr__(self, "data_mask", mask)
        for name, value in times.items():
            object.__setattr__(self, name, value)

    @property
    def velocity(self) -> np.ndarray:
        """The flow in px/s, ``flow / dt``, (H, W, 2) float64."""
        from estimator.units import to_velocity

        return to_velocity(self.flow, self.dt)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, FlowFile):
            return NotImplemented
        return (np.array_equal(self.flow, other.flow, equal_nan=True)
                and np.array_equal(self.data_mask, other.data_mask)
                and ((self.intensity is None and other.intensity is None)
                     or (self.intensity is not None and other.intensity is not None
                         and np.array_equal(self.intensity, other.intensity, equal_nan=True)))
                and (self.t0, self.tau, self.dt, self.method, self.info)
                == (other.t0, other.tau, other.dt, other.method, other.info))


def write_flow(path: str | os.PathLike, result: FlowFile) -> Path:
    """Write a :class:`FlowFile` as ``.npz``, atomically.

    Parameters
    ----------
    path : path-like
        The output file; its suffix must be ``.npz``.
    result : FlowFile
        The flow to store.

    Returns
    -------
    pathlib.Path
        The path written.

    Raises
    ------
    ValueError
        Another suffix, or an ``info`` that JSON cannot store.
    OutputError
        ``path`` is a folder, its folder does not exist, or the operating
        system refuses the file (one line naming ``path``; no temporary file
        is left).
    """
    path = Path(path)
    if not isinstance(result, FlowFile):
        raise TypeError(f"write_flow takes a FlowFile, got {type(result).__name__}")
    if path.suffix.lower() not in FLOW_SUFFIXES:
        raise ValueError(f"cannot write {path}: a flow file is {', '.join(FLOW_SUFFIXES)}, got {path.suffix!r}")
    try:
        info_json = json.dumps(result.info, default=_json_value)
    except (TypeError, ValueError) as err:
        raise ValueError(f"cannot write {path}: info must be JSON-serialisable: {err}") from None
    with np.errstate(over="ignore"):  # a velocity beyond float32 is stored as inf; flow is exact anyway
        velocity = result.velocity.astype(np.float32)
    extra = {} if result.intensity is None else {"intensity": result.intensity}
    target = AtomicTarget(path)
    try:
        with open(target.temp, "wb") as handle:
            np.savez_compressed(
                handle, format=np.str_(FLOW_FORMAT), format_version=np.int64(FLOW_FORMAT_VERSION),
                flow=result.flow, velocity=velocity, data_mask=result.data_mask,
                t0=np.float64(result.t0), tau=np.float64(result.tau), dt=np.float64(result.dt),
                method=np.str_(result.method), info_json=np.str_(info_json), **extra,
            )
    except OSError as err:
        target.discard()
        raise output_error(path, err) from None
    except BaseException:
        target.discard()
        raise
    return target.commit()


def _member(archive: np.lib.npyio.NpzFile, key: str, path: Path) -> np.ndarray:
    if key not in archive.files:
        raise ValueError(f"{path}: not a complete tsmsim flow file: no key '{key}' "
                         f"(expected {', '.join(_ARRAY_KEYS + _SCALAR_KEYS)})")
    try:
        return archive[key]
    except (ValueError, OSError, EOFError, zipfile.BadZipFile, zlib.error) as err:  # a damaged member
        raise ValueError(f"{path}: key '{key}' cannot be read: {err}") from None


def _scalar(archive: np.lib.npyio.NpzFile, key: str, path: Path, kind: str) -> Any:
    value = _member(archive, key, path)
    if value.shape != () or value.dtype.kind not in kind:
        expected = "a number" if kind == "fiu" else "a string"
        raise ValueError(f"{path}: key '{key}' must be {expected} (a 0-d array), "
                         f"got {value.dtype} of shape {value.shape}")
    return value.item()


def read_flow(path: str | os.PathLike) -> FlowFile:
    """Read a flow written by :func:`write_flow` (``tsmsim estimate``).

    Parameters
    ----------
    path : path-like
        A ``.npz`` flow file.

    Returns
    -------
    FlowFile
        As written: ``flow`` and ``data_mask`` bit for bit.

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    ValueError
        One line naming ``path``: an empty file, not a zip archive, not a
        tsmsim flow file, a newer ``format_version``, or a key missing or of
        the wrong shape or dtype (the key is named).
    """
    path = Path(path)
    require_content(path, "a zip archive's directory")
    if not path.is_dir() and path.exists() and not zipfile.is_zipfile(path):
        raise ValueError(f"{path} is not a flow file: expected a .npz (zip) archive written by tsmsim estimate")
    try:
        archive = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise
    except (OSError, EOFError, ValueError, zipfile.BadZipFile) as err:
        raise ValueError(f"{path} is not a readable flow file: {err}") from None
    with archive:
        if "format" not in archive.files or str(_member(archive, "format", path)) != FLOW_FORMAT:
            raise ValueError(f"{path}: not a tsmsim flow file (expected the key 'format' = {FLOW_FORMAT!r})")
        version = _scalar(archive, "format_version", path, "iu") if "format_version" in archive.files else 1
        if version > FLOW_FORMAT_VERSION:
            raise ValueError(f"{path} has format_version {version}; this tsmsim reads versions up to "
                             f"{FLOW_FORMAT_VERSION}")
        flow, data_mask = (_member(archive, key, path) for key in _ARRAY_KEYS)
        if flow.dtype.kind != "f":
            raise ValueError(f"{path}: key 'flow' must be float (px per dt), got {flow.dtype}")
        t0, tau, dt = (_scalar(archive, key, path, "fiu") for key in ("t0", "tau", "dt"))
        method, info_json = (_scalar(archive, key, path, "U") for key in ("method", "info_json"))
        intensity = _member(archive, "intensity", path) if "intensity" in archive.files else None
    try:
        info = json.loads(info_json)
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: key 'info_json' is not valid JSON: {err}") from None
    try:
        return FlowFile(flow, data_mask, t0, tau, dt, method, info, intensity)
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from None


DSEC_FLOW_SCALE = 128
"""Codes per pixel of flow in a DSEC flow PNG: the code is ``round(flow * 128 + 2**15)``, so 1/128 px steps.

DSEC's flow maps are 16-bit, 3-channel PNGs; read as RGB (the DSEC devkit reads
them with imageio), R holds the x flow, G the y flow, B the validity (1 valid,
0 not), and the flow of a valid pixel is ``(code - 2**15) / 128`` px. The
representable flow is ``-256 .. 256 - 1/128`` px.
"""

DSEC_FLOW_OFFSET = 2**15
"""The code of zero flow in a DSEC flow PNG."""

_DSEC_MIN, _DSEC_MAX = -DSEC_FLOW_OFFSET / DSEC_FLOW_SCALE, (2**16 - 1 - DSEC_FLOW_OFFSET) / DSEC_FLOW_SCALE


def write_dsec_png(path: str | os.PathLike, flow: Any, valid: Any) -> Path:
    """Write a flow as a 16-bit PNG in DSEC's convention (:data:`DSEC_FLOW_SCALE`), atomically.

    Parameters
    ----------
    path : path-like
        The PNG to write; its suffix must be ``.png``.
    flow : (H, W, 2) array_like of float
        Flow in px (over the interval the caller chose; ``tsmsim estimate``
        writes px per dt), ``[..., 0]`` along x. Every finite value must lie
        in ``-256 .. 256 - 1/128`` px; values are rounded to the nearest
        1/128 px. A non-finite value is allowed at an invalid pixel only,
        and written as 0 px.
    valid : (H, W) array_like of bool
        The validity channel: True where the flow is valid.

    Returns
    -------
    pathlib.Path
        The path written.

    Raises
    ------
    ValueError
        Another suffix, a shape other than the above, a finite flow outside
        the representable range or a non-finite flow at a valid pixel (the
        message gives the value and its pixel ``(x, y)``). Out-of-range values
        are refused rather than clipped: a clipped flow would be scored as if
        the estimator had produced it.
    OutputError
        The folder does not exist or the operating system refuses the file.
    """
    import cv2

    path = Path(path)
    if path.suffix.lower() != ".png":
        raise ValueError(f"cannot write {path}: a DSEC flow map is a .png, got {path.suffix!r}")
    flow = np.asarray(flow, dtype=np.float64)
    valid = np.asarray(valid)
    if flow.ndim != 3 or flow.shape[2] != 2:
        raise ValueError(f"cannot write {path}: flow must be (H, W, 2) px, got shape {flow.shape}")
    if valid.dtype != bool or valid.shape != flow.shape[:2]:
        raise ValueError(f"cannot write {path}: valid must be a bool array of shape {flow.shape[:2]} (H, W), "
                         f"got {valid.dtype} of shape {valid.shape}")
    finite = np.isfinite(flow)
    bad = finite & ((flow < _DSEC_MIN) | (flow > _DSEC_MAX))
    if bad.any():
        y, x, c = (int(i[0]) for i in np.nonzero(bad))
        raise ValueError(f"cannot write {path}: flow {'xy'[c]} = {float(flow[y, x, c])!r} px at pixel (x={x}, y={y}) "
                         f"is outside the {_DSEC_MIN:g} .. {_DSEC_MAX:g} px a DSEC flow PNG holds")
    lost = valid[..., None] & ~finite
    if lost.any():
        y, x, c = (int(i[0]) for i in np.nonzero(lost))
        raise ValueError(f"cannot write {path}: flow {'xy'[c]} = {float(flow[y, x, c])!r} at valid pixel "
                         f"(x={x}, y={y}); a valid pixel needs a finite flow")
    codes = np.rint(np.where(finite, flow, 0.0) * DSEC_FLOW_SCALE + DSEC_FLOW_OFFSET).astype(np.uint16)
    # OpenCV writes its channels as B, G, R: give it (valid, y, x) so that an RGB reader sees (x, y, valid).
    bgr = np.dstack([valid.astype(np.uint16), codes[..., 1], codes[..., 0]])
    ok, data = cv2.imencode(".png", bgr)
    if not ok:
        raise ValueError(f"cannot encode a flow of shape {flow.shape} as PNG for {path}")
    return write_atomically(path, data.tobytes())


def read_dsec_png(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a flow PNG in DSEC's convention (:data:`DSEC_FLOW_SCALE`).

    Parameters
    ----------
    path : path-like
        A 16-bit, 3-channel PNG (a DSEC ground-truth flow map, or one
        :func:`write_dsec_png` wrote).

    Returns
    -------
    flow : (H, W, 2) float64
        ``(code - 2**15) / 128`` px at every pixel, ``[..., 0]`` along x
        (at invalid pixels whatever the file holds; DSEC's devkit sets those to 0).
    valid : (H, W) bool
        The validity channel.

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    ValueError
        Not a PNG, not 16-bit with 3 channels, or a validity channel with
        values other than 0 and 1 (the message gives the value and its pixel).
    """
    import cv2

    path = Path(path)
    require_content(path, "a PNG signature")
    image = cv2.imdecode(np.frombuffer(path.read_bytes(), dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise ValueError(f"{path} is not a readable PNG image")
    if image.dtype != np.uint16 or image.ndim != 3 or image.shape[2] != 3:
        channels = image.shape[2] if image.ndim == 3 else 1
        raise ValueError(f"{path} is not a DSEC flow map: expected a 16-bit PNG with 3 channels, "
                         f"got {image.dtype.itemsize * 8}-bit with {channels}")
    codes = image[..., ::-1]  # OpenCV gives B, G, R: back to (x, y, valid)
    marks = codes[..., 2]
    if not np.all(marks <= 1):
        y, x = (int(i[0]) for i in np.nonzero(marks > 1))
        raise ValueError(f"{path}: the validity channel must be 0 or 1, got {int(marks[y, x])} at pixel (x={x}, y={y})")
    flow = (codes[..., :2].astype(np.float64) - DSEC_FLOW_OFFSET) / DSEC_FLOW_SCALE
    return flow, marks == 1


# --- Middlebury .flo and MVSEC-style .npz ground truth --------------------------------------------

FLO_MAGIC = 202021.25
"""The float32 that opens every Middlebury ``.flo`` file (its bytes read ``PIEH``)."""

FLO_UNKNOWN = 1e10
"""What tsmsim writes for unknown flow in ``.flo``; Middlebury reads any component above :data:`FLO_UNKNOWN_ABOVE`
as unknown."""

FLO_UNKNOWN_ABOVE = 1e9

_FLO_HEADER = np.dtype([("magic", "<f4"), ("width", "<i4"), ("height", "<i4")])


def _flow_and_valid(path: Path, flow: Any, valid: Any) -> tuple[np.ndarray, np.ndarray]:
    flow = np.asarray(flow, dtype=np.float64)
    if flow.ndim != 3 or flow.shape[2] != 2 or 0 in flow.shape:
        raise ValueError(f"cannot write {path}: flow must be (H, W, 2) px, got shape {flow.shape}")
    valid = np.asarray(valid)
    if valid.dtype != bool or valid.shape != flow.shape[:2]:
        raise ValueError(f"cannot write {path}: valid must be a bool array of shape {flow.shape[:2]} (H, W), "
                         f"got {valid.dtype} {valid.shape}")
    bad = valid & ~np.isfinite(flow).all(axis=2)
    if bad.any():
        y, x = (int(v[0]) for v in np.nonzero(bad))
        raise ValueError(f"cannot write {path}: flow at valid pixel (x={x}, y={y}) is not finite")
    return flow, valid


def write_flo(path: str | os.PathLike, flow: Any, valid: Any) -> Path:
    """Write a flow as a Middlebury ``.flo`` file, atomically.

    Layout (little-endian): float32 :data:`FLO_MAGIC`, int32 width, int32
    height, then ``height * width`` pairs of float32 ``(u, v)``, row by row.

    Parameters
    ----------
    path : path-like
        The file, ``.flo``.
    flow : (H, W, 2) array_like of float
        Flow in px, ``[..., 0]`` along x; stored as float32.
    valid : (H, W) bool
        False where the flow is unknown: both components are written as
        :data:`FLO_UNKNOWN` (Middlebury's "unknown" is any value above 1e9).

    Raises
    ------
    ValueError
        Not ``.flo``, wrong shapes, or a non-finite flow at a valid pixel.
    """
    path = Path(path)
    if path.suffix.lower() != ".flo":
        raise ValueError(f"cannot write {path}: a Middlebury flow file is a .flo, got {path.suffix!r}")
    flow, valid = _flow_and_valid(path, flow, valid)
    values = np.where(valid[..., None], flow, FLO_UNKNOWN).astype("<f4")
    header = np.array([(FLO_MAGIC, flow.shape[1], flow.shape[0])], dtype=_FLO_HEADER)
    return write_atomically(path, header.tobytes() + values.tobytes())


def read_flo(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a Middlebury ``.flo`` file.

    Returns
    -------
    flow : (H, W, 2) float32
        px, ``[..., 0]`` along x; NaN where unknown.
    valid : (H, W) bool
        False where a component exceeds 1e9 in magnitude (Middlebury's unknown) or is not finite.

    Raises
    ------
    ValueError
        Naming the file: empty, a wrong magic number, a bad size, or a
        length that does not match ``width * height`` pairs.
    """
    path = Path(path)
    require_content(path, "a 12-byte header (magic, width, height)")
    data = path.read_bytes()
    if len(data) < _FLO_HEADER.itemsize:
        raise ValueError(f"{path} ends inside its .flo header ({len(data)} of {_FLO_HEADER.itemsize} bytes)")
    header = np.frombuffer(data, _FLO_HEADER, count=1)[0]
    if header["magic"] != np.float32(FLO_MAGIC):
        raise ValueError(f"{path} is not a Middlebury .flo file: magic {float(header['magic'])!r}, "
                         f"expected {FLO_MAGIC}")
    width, height = int(header["width"]), int(header["height"])
    if not (0 < width < 2**20 and 0 < height < 2**20):
        raise ValueError(f"{path}: .flo size {width}x{height} is not a plausible image size")
    expected = _FLO_HEADER.itemsize + width * height * 8
    if len(data) != expected:
        raise ValueError(f"{path}: a {width}x{height} .flo file holds {expected} bytes, this one {len(data)}")
    flow = np.frombuffer(data, "<f4", offset=_FLO_HEADER.itemsize).reshape(height, width, 2).astype(np.float32)
    valid = (np.abs(flow) <= FLO_UNKNOWN_ABOVE).all(axis=2)
    flow[~valid] = np.nan
    return flow, valid


MVSEC_KEYS = ("timestamps", "x_flow_dist", "y_flow_dist")
"""The arrays of an MVSEC ``*_gt_flow_dist.npz`` file."""


def write_mvsec_npz(path: str | os.PathLike, timestamps: Any, flow: Any, valid: Any) -> Path:
    """Write flows in MVSEC's ground-truth layout (``np.load`` keys :data:`MVSEC_KEYS`), atomically.

    Parameters
    ----------
    path : path-like
        The file, ``.npz``.
    timestamps : (N,) array_like of float
        Time of each flow in seconds (MVSEC: the start of its interval).
    flow : (N, H, W, 2) array_like of float
        Displacement in px; stored as float64 ``x_flow_dist`` (``[..., 0]``)
        and ``y_flow_dist`` (``[..., 1]``), each (N, H, W).
    valid : (N, H, W) bool
        MVSEC has no validity map: its unknown flow is 0, so that is what
        invalid pixels hold.
    """
    path = Path(path)
    if path.suffix.lower() != ".npz":
        raise ValueError(f"cannot write {path}: MVSEC ground truth is a .npz, got {path.suffix!r}")
    flow, valid, timestamps = np.asarray(flow, np.float64), np.asarray(valid), np.asarray(timestamps, np.float64)
    if flow.ndim != 4 or flow.shape[3] != 2 or valid.shape != flow.shape[:3] or timestamps.shape != flow.shape[:1]:
        raise ValueError(f"cannot write {path}: expected timestamps (N,), flow (N, H, W, 2), valid (N, H, W); got "
                         f"{timestamps.shape}, {flow.shape}, {valid.shape}")
    flow = np.where(valid[..., None] & np.isfinite(flow), flow, 0.0)
    buffer = io.BytesIO()
    np.savez(buffer, timestamps=timestamps, x_flow_dist=flow[..., 0], y_flow_dist=flow[..., 1])
    return write_atomically(path, buffer.getvalue())


def read_mvsec_npz(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read an MVSEC-style ground-truth ``.npz``: ``(timestamps (N,) s, flow (N, H, W, 2) px)``."""
    path = Path(path)
    require_content(path, "a zip archive")
    try:
        with np.load(path) as archive:
            missing = [key for key in MVSEC_KEYS if key not in archive.files]
            if missing:
                raise ValueError(f"{path}: not MVSEC ground truth: no key {', '.join(missing)} "
                                 f"(expected {', '.join(MVSEC_KEYS)})")
            timestamps = archive["timestamps"]
            flow = np.stack([archive["x_flow_dist"], archive["y_flow_dist"]], axis=-1)
    except (zipfile.BadZipFile, OSError, EOFError) as err:
        raise ValueError(f"{path} is not a readable .npz archive: {err}") from None
    return timestamps, flow
