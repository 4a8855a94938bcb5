"""Textures: procedural patterns, bundled photographs and image files.

A :class:`Texture` is a float32 intensity image in linear units (0 black,
1 white) with an optional alpha channel. Intensities are kept away from zero
(``low`` > 0) so that log intensity stays well defined.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter

__all__ = [
    "BUNDLED_IMAGES",
    "Texture",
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

BUNDLED_IMAGES = ("brick", "grass", "gravel", "camera", "checkerboard", "coins", "moon", "text", "page")
"""Photographs bundled offline with scikit-image, usable by name."""


@dataclass(frozen=True, eq=False)
class Texture:
    """An intensity image ``(h, w)`` float32 with optional alpha ``(h, w)`` in [0, 1]."""

    intensity: np.ndarray
    alpha: np.ndarray | None = None
    name: str = ""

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
    if not 0 <= low <= high:
        raise ValueError(f"texture intensities need 0 <= low <= high, got low={low}, high={high}")
    if blur < 0:
        raise ValueError(f"blur must be >= 0 px, got {blur}")
    img = low + (high - low) * np.asarray(values01, dtype=np.float64)
    if blur > 0:
        img = gaussian_filter(img, blur, mode="reflect")
    return Texture(img.astype(np.float32), None, name)


def _grid(width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    if width < 1 or height < 1:
        raise ValueError(f"texture size must be positive, got {width}x{height}")
    return np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))


def uniform(width: int, height: int, value: float = DEFAULT_HIGH) -> Texture:
    """A uniform rectangle of ``value`` (with ``border="transparent"``, a sprite)."""
    _grid(width, height)
    if value < 0:
        raise ValueError(f"uniform texture value must be >= 0, got {value}")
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
    if scale < 0:
        raise ValueError(f"noise scale must be >= 0 px, got {scale}")
    _grid(width, height)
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


def from_file(path: str | Path, low: float = DEFAULT_LOW, high: float = DEFAULT_HIGH,
              blur: float = 0.0) -> Texture:
    """An image file (PNG, JPEG, ... via OpenCV); a fourth channel becomes alpha."""
    import cv2

    path = Path(path)
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise ValueError(f"cannot read texture image {str(path)!r}: missing or not an image")
    alpha = None
    if raw.ndim == 3 and raw.shape[2] == 4:
        alpha = _to_unit(raw[..., 3])
        raw = raw[..., :3]
    tex = _finish(_to_unit(raw), low, high, blur, path.name)
    return Texture(tex.intensity, alpha, path.name)
