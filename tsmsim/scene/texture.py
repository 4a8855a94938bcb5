"""Textures: procedural patterns, bundled photographs and image files.

A :class:`Texture` is a float32 intensity image in linear units (0 black,
1 white) with an optional alpha channel. Intensities are kept away from zero
(``low`` > 0) so that log intensity stays well defined.
"""

from __future__ import annotations

import hashlib
import stat
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter

__all__ = [
    "BUNDLED_IMAGES",
    "MAX_BLUR",
    "MAX_INTENSITY",
    "MAX_TEXTURE_PIXELS",
    "Texture",
    "TextureFile",
    "bars",
    "checkerboard",
    "from_file",
    "grating",
    "noise",
    "photo",
    "uniform",
]

DEFAULT_LOW = 0.1
"""Default darkest texture intensity (linear units)."""
DEFAULT_HIGH = 0.9
"""Default brightest texture intensity (linear units)."""

MAX_TEXTURE_PIXELS = 8192 * 8192
"""Most texels a texture may hold (width x height): 256 MiB as float32, the
size of a frame of the largest camera (``MAX_CAMERA_SIDE`` squared); building
a procedural texture takes a few float64 arrays of that size on top."""
MAX_BLUR = 100.0
"""Largest Gaussian ``blur`` (and noise ``scale``) sigma, texture px. The
filter costs ``8 * sigma + 1`` taps per texel and axis; a texture blurred by
more than this is flat for any practical size."""
MAX_INTENSITY = float(np.finfo(np.float32).max)
"""Largest intensity a texture can hold (it is stored as float32)."""

BUNDLED_IMAGES = ("brick", "grass", "gravel", "camera", "checkerboard", "coins", "moon", "text", "page")
"""Photographs bundled offline with scikit-image, usable by name."""


@dataclass(frozen=True)
class TextureFile:
    """Where a texture read from an image file came from.

    Attributes
    ----------
    path : str
        The path as written (in the scene file, or as given to :func:`from_file`).
    absolute : pathlib.Path
        The absolute path, symbolic links resolved, of the file that was read.
    sha256 : str
        Hex SHA-256 digest of the bytes that were decoded.
    """

    path: str
    absolute: Path
    sha256: str


@dataclass(frozen=True, eq=False)
class Texture:
    """An intensity image ``(h, w)`` float32 with optional alpha ``(h, w)`` in [0, 1].

    ``source`` says which file the texture was read from (see
    :class:`TextureFile`); None for procedural and bundled textures.
    """

    intensity: np.ndarray
    alpha: np.ndarray | None = None
    name: str = ""
    source: TextureFile | None = None

    def __post_init__(self) -> None:
        img = np.ascontiguousarray(self.intensity, dtype=np.float32)
        if img.ndim != 2 or min(img.shape) < 1:
            raise ValueError(f"texture intensity must be a 2-D image, got shape {img.shape}")
        if not np.all(np.isfinite(img)) or img.min() < 0:
            raise ValueError(f"texture {self.name!r} intensity must be finite and >= 0")
        object.__setattr__(self, "intensity", img)
        if self.alpha is not None:
            a = np.ascontiguousarray(self.alpha, dtype=np.float32)
            if a.shape != img.shape:
                raise ValueError(f"texture alpha shape {a.shape} differs from intensity shape {img.shape}")
            if a.min() < 0 or a.max() > 1:
                raise ValueError(f"texture {self.name!r} alpha must lie in [0, 1]")
            object.__setattr__(self, "alpha", a)

    @property
    def shape(self) -> tuple[int, int]:
        """``(height, width)`` in texture pixels."""
        return self.intensity.shape


def _finish(values01: np.ndarray, low: float, high: float, blur: float, name: str) -> Texture:
    if not 0 <= low <= high <= MAX_INTENSITY:
        raise ValueError(f"texture intensities need 0 <= low <= high <= {MAX_INTENSITY:.4g} (MAX_INTENSITY), "
                         f"got low={low}, high={high}")
    if not 0 <= blur <= MAX_BLUR:
        raise ValueError(f"blur must be in 0 .. {MAX_BLUR:g} px (MAX_BLUR), got {blur}")
    img = low + (high - low) * np.asarray(values01, dtype=np.float64)
    if blur > 0:
        img = gaussian_filter(img, blur, mode="reflect")
    return Texture(img.astype(np.float32), None, name)


def _check_size(width: int, height: int) -> None:
    if width < 1 or height < 1:
        raise ValueError(f"texture size must be positive, got {width}x{height}")
    if width * height > MAX_TEXTURE_PIXELS:
        raise ValueError(f"texture of {width}x{height} = {width * height} texels is larger than "
                         f"{MAX_TEXTURE_PIXELS} (MAX_TEXTURE_PIXELS)")


def _grid(width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    _check_size(width, height)
    return np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))


def uniform(width: int, height: int, value: float = DEFAULT_HIGH) -> Texture:
    """A uniform rectangle of ``value`` (with ``border="transparent"``, a sprite)."""
    _check_size(width, height)
    if not 0 <= value <= MAX_INTENSITY:
        raise ValueError(f"uniform texture value must be in 0 .. {MAX_INTENSITY:.4g} (MAX_INTENSITY), got {value}")
    return Texture(np.full((height, width), value, np.float32), None, "uniform")


def checkerboard(width: int, height: int, square: int = 16, low: float = DEFAULT_LOW,
                 high: float = DEFAULT_HIGH, blur: float = 0.0) -> Texture:
    """Squares of ``square`` texture px, alternating ``low`` and ``high``."""
    if square < 1:
        raise ValueError(f"checkerboard square must be >= 1 px, got {square}")
    u, v = _grid(width, height)
    cells = ((u // square) + (v // square)) % 2
    return _finish(cells, low, high, blur, "checkerboard")


def bars(width: int, height: int, period: float = 16.0, duty: float = 0.5, angle: float = 0.0,
         low: float = DEFAULT_LOW, high: float = DEFAULT_HIGH, blur: float = 0.0) -> Texture:
    """Straight bars: ``duty`` of each ``period`` (px) is bright; ``angle`` (rad) of the bar normal."""
    if period <= 0 or not 0 < duty < 1:
        raise ValueError(f"bars need period > 0 and 0 < duty < 1, got period={period}, duty={duty}")
    u, v = _grid(width, height)
    phase = (u * np.cos(angle) + v * np.sin(angle)) / period
    return _finish((phase - np.floor(phase)) < duty, low, high, blur, "bars")


def grating(width: int, height: int, period: float = 32.0, angle: float = 0.0,
            low: float = DEFAULT_LOW, high: float = DEFAULT_HIGH) -> Texture:
    """A sinusoidal grating of ``period`` px along direction ``angle`` (rad)."""
    if period <= 0:
        raise ValueError(f"grating period must be > 0 px, got {period}")
    u, v = _grid(width, height)
    phase = 2 * np.pi * (u * np.cos(angle) + v * np.sin(angle)) / period
    return _finish(0.5 + 0.5 * np.sin(phase), low, high, 0.0, "grating")


def noise(width: int, height: int, seed: int = 0, scale: float = 4.0,
          low: float = DEFAULT_LOW, high: float = DEFAULT_HIGH) -> Texture:
    """Seeded smooth noise: white noise blurred by ``scale`` px, stretched to [low, high]."""
    if not 0 <= scale <= MAX_BLUR:
        raise ValueError(f"noise scale must be in 0 .. {MAX_BLUR:g} px (MAX_BLUR), got {scale}")
    _check_size(width, height)
    field = np.random.default_rng(seed).standard_normal((height, width))
    if scale > 0:
        field = gaussian_filter(field, scale, mode="wrap")
    span = field.max() - field.min()
    return _finish((field - field.min()) / (span if span > 0 else 1.0), low, high, 0.0, "noise")


def _to_unit(image: np.ndarray) -> np.ndarray:
    """Grey levels in [0, 1] from an image of any dtype (RGB averaged)."""
    img = np.asarray(image)
    scale = float(np.iinfo(img.dtype).max) if np.issubdtype(img.dtype, np.integer) else 1.0
    img = img.astype(np.float64) / scale
    if img.ndim == 3:
        img = img[..., :3].mean(axis=2)
    return np.clip(img, 0.0, 1.0)


def photo(name: str, low: float = DEFAULT_LOW, high: float = DEFAULT_HIGH, blur: float = 0.0) -> Texture:
    """A photograph bundled with scikit-image, by name (see :data:`BUNDLED_IMAGES`)."""
    if name not in BUNDLED_IMAGES:
        raise ValueError(f"unknown bundled image {name!r}; expected one of {', '.join(BUNDLED_IMAGES)}")
    from skimage import data  # imported here: only photo textures need it

    grey = _to_unit(getattr(data, name)())
    span = grey.max() - grey.min()
    # Stretch to the full [low, high] range: the photos differ widely in contrast.
    return _finish((grey - grey.min()) / (span if span > 0 else 1.0), low, high, blur, name)


def _read(path: Path, sha256: str | None) -> tuple[bytes, Path, str]:
    """The bytes of an image file, its absolute path and their SHA-256; ValueError says why not."""
    data = None
    try:
        absolute = path.resolve()
        if stat.S_ISREG(absolute.stat().st_mode):
            data = absolute.read_bytes()
        reason = "not a regular file"
    except FileNotFoundError:
        reason = "no such file"
    except (OSError, ValueError) as err:  # ValueError: a NUL character in the path
        reason = getattr(err, "strerror", None) or str(err)
    if data is None:
        raise ValueError(f"cannot read texture image {str(path)!r}: {reason}")
    digest = hashlib.sha256(data).hexdigest()
    if sha256 is not None and digest != sha256:
        raise ValueError(f"cannot use texture image {str(path)!r}: its sha256 is {digest}, expected {sha256}")
    return data, absolute, digest


def from_file(path: str | Path, low: float = DEFAULT_LOW, high: float = DEFAULT_HIGH,
              blur: float = 0.0, *, sha256: str | None = None) -> Texture:
    """An image file (PNG, JPEG, ... decoded by OpenCV); a fourth channel becomes alpha.

    The file is read once; its bytes are hashed and decoded, so the
    texture's ``source`` (:class:`TextureFile`) names exactly what was used.
    Nothing is printed for a missing or undecodable file (OpenCV's log is
    silenced while it decodes).

    Parameters
    ----------
    path : str or pathlib.Path
        The image file; a relative path is relative to the current folder.
    low, high : float
        Linear intensities the image's black and white are mapped to.
    blur : float
        Gaussian sigma in texture px, ``0 .. MAX_BLUR``.
    sha256 : str, optional
        Expected hex SHA-256 of the file's bytes; another content is refused.

    Raises
    ------
    ValueError
        The file is missing, unreadable, has another hash, is not an image,
        or has more than :data:`MAX_TEXTURE_PIXELS` pixels.
    """
    import cv2

    data, absolute, digest = _read(Path(path), sha256)
    level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    try:
        raw = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED) if data else None
    except cv2.error:
        raw = None
    finally:
        cv2.utils.logging.setLogLevel(level)
    if raw is None:
        raise ValueError(f"cannot read texture image {str(path)!r}: not an image OpenCV can decode")
    if raw.shape[0] * raw.shape[1] > MAX_TEXTURE_PIXELS:
        raise ValueError(f"texture image {str(path)!r} of {raw.shape[1]}x{raw.shape[0]} pixels is larger than "
                         f"{MAX_TEXTURE_PIXELS} (MAX_TEXTURE_PIXELS)")
    alpha = None
    if raw.ndim == 3 and raw.shape[2] in (2, 4):  # grey + alpha, or BGR + alpha
        alpha = _to_unit(raw[..., -1])
        raw = raw[..., :-1]
    grey = _to_unit(raw)
    if not (np.all(np.isfinite(grey)) and (alpha is None or np.all(np.isfinite(alpha)))):
        raise ValueError(f"texture image {str(path)!r} holds values that are not finite")
    tex = _finish(grey, low, high, blur, Path(path).name)
    return Texture(tex.intensity, alpha, tex.name, TextureFile(str(path), absolute, digest))
