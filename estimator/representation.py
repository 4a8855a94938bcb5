"""Event representations: time surfaces and the image of warped events.

A time surface of polarity ``p`` at reference time ``t_ref`` holds, at each
pixel, the latest timestamp of a ``p`` event in ``(t_ref - tau, t_ref]``,
relative to ``t_ref`` (so values lie in ``(-tau, 0]``). Times are made
relative (``t - t_ref``, or ``t - t0`` for the pair of a window) before any
other arithmetic, so timestamps of any size (``1.7e9`` s since 1970) give the
same surfaces up to their own float64 resolution.

What a pixel without such an event holds, and whether the surface is
smoothed, is a :class:`SurfaceVariant`, looked up by name in
:data:`SURFACE_VARIANTS` (:func:`surface_variant`); :data:`DEFAULT_SURFACE_VARIANT`
is the one every loss and solver uses unless told otherwise. The paper's
rule, ``"paper"``: such pixels are undefined, NaN in :attr:`TimeSurfaces.values`,
False in :attr:`TimeSurfaces.defined`, never zero.

The image of warped events moves each event of a time window along a flow
to a reference time, ``x' = x - (t - t_ref) / dt * u`` with ``u`` in pixels
per ``dt`` (:func:`estimator.splat.warped_position`), and accumulates the
events there by a splat of :data:`~estimator.splat.SPLATS`: bilinear voting
blurred by a Gaussian of :data:`~estimator.defaults.DEFAULT_VARIANCE_SIGMA`
px, or a Gaussian splat of that width (:mod:`estimator.splat` compares
them). The numba kernel ``warped_image_kernel`` (bilinear ``vote_kernel``,
``blur_kernel``, or the Gaussian splat) is the single place that builds the
image; the variance loss builds on it. These, ``warped_cell`` and
``event_flows`` are internal to the estimator (importable, not in
``__all__``): they assume validated input.

Every time interval is half-open, ``(a, b]`` (see :mod:`estimator.window`),
and every function taking more than one time takes them by keyword.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numba
import numpy as np

from estimator.defaults import DEFAULT_VARIANCE_SIGMA
from estimator.splat import (
    DEFAULT_SPLAT, gaussian_constants, gaussian_radius, gaussian_splat_kernel, validate_splat, warped_position,
)

__all__ = [
    "BLUR_TRUNCATE", "DEFAULT_DENSE_VARIANT", "DEFAULT_SURFACE_VARIANT", "POLARITIES", "SMOOTHINGS", "SURFACE_VARIANTS", "UNDEFINED_RULES",
    "EventArrays", "SurfaceVariant", "TimeSurfaces", "as_event_arrays", "as_flow", "as_shape",
    "available_surface_variants", "gaussian_weights", "image_of_warped_events", "select_window",
    "surface_pair", "surface_variant", "time_surfaces",
]

POLARITIES = (1, -1)
"""Polarity of each channel of a :class:`TimeSurfaces`: channel 0 is +1, channel 1 is -1."""

BLUR_TRUNCATE = 4.0
"""The Gaussian blur of an image of warped events is cut off at this many sigmas."""


class EventArrays(NamedTuple):
    """Events as plain arrays: ``x``, ``y`` int64 pixels, ``t`` float64 s, ``p`` int8 +1/-1."""

    x: np.ndarray
    y: np.ndarray
    t: np.ndarray
    p: np.ndarray


def as_event_arrays(events: Any) -> EventArrays:
    """Read events from an object with ``x, y, t, p`` attributes or a 4-tuple.

    Also accepts a structured array with fields ``x, y, t, p``. Polarity may
    be given as +1/-1 or as 1/0 (a boolean "on" flag); it is returned as +1/-1.
    """
    if isinstance(events, np.ndarray) and events.dtype.names:
        x, y, t, p = (events[name] for name in ("x", "y", "t", "p"))
    elif all(hasattr(events, a) for a in ("x", "y", "t", "p")):
        x, y, t, p = events.x, events.y, events.t, events.p
    elif isinstance(events, (tuple, list)) and len(events) == 4:
        x, y, t, p = events
    else:
        raise TypeError(
            "events must have attributes x, y, t, p or be a tuple (x, y, t, p), "
            f"got {type(events).__name__}"
        )
    x = np.asarray(x).astype(np.int64, copy=False).reshape(-1)
    y = np.asarray(y).astype(np.int64, copy=False).reshape(-1)
    t = np.asarray(t, dtype=np.float64).reshape(-1)
    p = np.asarray(p).reshape(-1)
    if not (x.shape == y.shape == t.shape == p.shape):
        raise ValueError(f"x, y, t, p must have the same length, got {x.size}, {y.size}, {t.size}, {p.size}")
    p = np.where(p > 0, 1, -1).astype(np.int8)
    return EventArrays(x, y, t, p)


UNDEFINED_RULES = ("masked", "oldest")
"""What a pixel without an event in the window holds, see :attr:`SurfaceVariant.undefined`."""

SMOOTHINGS = ("none", "gaussian", "normalised_convolution")
"""Spatial smoothings of a time surface, see :attr:`SurfaceVariant.smoothing`."""


@dataclass(frozen=True)
class SurfaceVariant:
    """A convention for reading time surfaces: undefined pixels, smoothing, unit of time.

    Attributes
    ----------
    undefined : {"masked", "oldest"}
        What a pixel without an event in the window holds. ``"masked"``: it
        is undefined (NaN), and so is every position beyond the image; a
        surface-matching term that reads one drops out of the sum (the
        paper's loss as written). ``"oldest"``: the oldest time of the
        window, ``-tau`` relative to the surface's own reference (it "fired
        long ago"), so the surface is defined on the whole image; a position
        beyond the image reads the nearest image pixel (a replicated border,
        as scikit-image's TV-L1 warps with ``mode="edge"``), so no term ever
        drops out.
    smoothing : {"none", "gaussian", "normalised_convolution"}
        ``"gaussian"``: the (filled) surface blurred by a Gaussian of
        ``sigma`` px, the image continued beyond its border by its nearest
        pixel (as the loss reads it there); needs ``undefined="oldest"``.
        ``"normalised_convolution"``: the Gaussian-weighted mean of the times
        of the pixels *with* an event, ``G*(S M) / G*M`` with ``M`` the
        defined mask (none beyond the image); a pixel whose kernel reaches no
        such pixel is left to ``undefined``. Both are separable and cut at
        :data:`BLUR_TRUNCATE` sigmas. Neither depends on how far the events
        are from the border as long as the kernel does not reach past it
        from a pixel near an event.
    sigma : float
        Gaussian standard deviation in px: ``> 0`` with a smoothing, ``0`` without.
    normalise_time : bool
        Divide the values by ``tau``, so they are in units of the window,
        in ``(-1, 0]``, instead of seconds. Losses are then in those units
        (the penalties' scales too, see :mod:`estimator.losses.robust`); the
        dense solver works in units of ``dt`` whatever the variant, so that
        ``lambda_tv`` keeps its meaning. No named variant uses it: the
        patch solver is invariant to the scale of the loss, and the
        dense solver does not see it.

    Raises
    ------
    ValueError
        For an unknown rule or smoothing, a ``sigma`` that does not fit the
        smoothing, or a Gaussian on masked surfaces; the message names the value.
    """

    undefined: str = "masked"
    smoothing: str = "none"
    sigma: float = 0.0
    normalise_time: bool = False

    def __post_init__(self) -> None:
        if self.undefined not in UNDEFINED_RULES:
            raise ValueError(f"undefined must be one of {UNDEFINED_RULES}, got {self.undefined!r}")
        if self.smoothing not in SMOOTHINGS:
            raise ValueError(f"smoothing must be one of {SMOOTHINGS}, got {self.smoothing!r}")
        if isinstance(self.sigma, bool) or not isinstance(self.sigma, (int, float)) or not math.isfinite(self.sigma):
            raise ValueError(f"sigma must be a finite number of pixels, got {self.sigma!r}")
        if self.smoothing == "none" and self.sigma != 0:
            raise ValueError(f"sigma must be 0 without smoothing, got sigma={self.sigma!r}")
        if self.smoothing != "none" and not self.sigma > 0:
            raise ValueError(f"smoothing={self.smoothing!r} needs sigma > 0 px, got sigma={self.sigma!r}")
        if self.smoothing == "gaussian" and self.undefined != "oldest":
            raise ValueError(
                f"smoothing='gaussian' blurs the filled surface and needs undefined='oldest', got {self.undefined!r}"
            )
        if not isinstance(self.normalise_time, bool):
            raise ValueError(f"normalise_time must be True or False, got {self.normalise_time!r}")

    @property
    def extends_border(self) -> bool:
        """Whether positions beyond the image read the nearest image pixel (``undefined="oldest"``)."""
        return self.undefined == "oldest"

    @property
    def radius(self) -> int:
        """Pixels that the smoothing reaches from an event: ``ceil(BLUR_TRUNCATE * sigma)``, 0 without."""
        return int(math.ceil(BLUR_TRUNCATE * self.sigma))


SURFACE_SIGMA = 1.5
"""Gaussian of the smoothed variants, px: on the photo textures tried, 1.5 px made the
single-flow landscape of the filled surfaces unimodal (a measured lead, see docs/method.md)."""

SURFACE_VARIANTS: dict[str, SurfaceVariant] = {
    "paper": SurfaceVariant("masked", "none"),
    "filled": SurfaceVariant("oldest", "none"),
    "filled_gaussian": SurfaceVariant("oldest", "gaussian", SURFACE_SIGMA),
    "normalised_convolution": SurfaceVariant("masked", "normalised_convolution", SURFACE_SIGMA),
    "filled_normalised_convolution": SurfaceVariant("oldest", "normalised_convolution", SURFACE_SIGMA),
}
"""The named time-surface variants.

* ``"paper"``: undefined pixels masked, no smoothing: the paper's loss as written, a sum
  over the terms whose samples are all defined.
* ``"filled"``: undefined pixels hold ``-tau``; positions beyond the image read the border.
* ``"filled_gaussian"``: ``"filled"``, then a Gaussian of :data:`SURFACE_SIGMA` px.
* ``"normalised_convolution"``: masked; each pixel the Gaussian-weighted mean of the times
  of the pixels with an event within reach, undefined where none is.
* ``"filled_normalised_convolution"``: the same, ``-tau`` where no event is within reach.
"""

DEFAULT_SURFACE_VARIANT = "filled_gaussian"
"""The variant of the losses and of the single-flow (patch) solver unless told otherwise.

The filled and smoothed surfaces make the single-flow landscape unimodal on every
textured scene tried, with the minimum at the truth (tests/test_surface_variants.py);
the paper's masked sum has dozens of strict local minima on photos, because a flow
that pushes terms out of the sum is rewarded. The dense solver's default is
:data:`DEFAULT_DENSE_VARIANT`, chosen by the rule of docs/method.md."""

DEFAULT_DENSE_VARIANT = "filled_gaussian"
"""The variant of the dense solver unless told otherwise (a name of :data:`SURFACE_VARIANTS`).

The rule of docs/method.md (of the variants within 100 ms per 346 x 260 window,
the lowest median dense AEE over the catalogue and the project's own scenes at
the paper's window, noise-free and with realistic noise) gives, with the dense
solver's unequal primal-dual steps: paper 0.157, filled_gaussian 0.176,
normalised_convolution 0.291, filled 0.300, filled_normalised_convolution 0.314
px per dt. ``"paper"`` is not the default all the same: it runs away outside
the window it was scored on. In the tau x dt study (``tsmsim study``) at tau =
25 ms it returns 15.1 px per dt on checkerboard_blurred and 1.1 to 2.5 on brick,
where ``"filled_gaussian"`` stays at or below 0.40 in every cell; the masked
sum rewards flows that push terms out of it, and a better minimiser finds
them. ``"filled_gaussian"`` is also the better variant with realistic noise
(median 0.189 against 0.209) and beats the variance in more cases (37 of 46
against 29)."""


def available_surface_variants() -> list[str]:
    """Names of the time-surface variants, sorted."""
    return sorted(SURFACE_VARIANTS)


def surface_variant(variant: str | SurfaceVariant = DEFAULT_SURFACE_VARIANT) -> SurfaceVariant:
    """The :class:`SurfaceVariant` called ``variant`` (a variant itself is returned as it is).

    Raises ValueError listing the known names for an unknown name.
    """
    if isinstance(variant, SurfaceVariant):
        return variant
    try:
        return SURFACE_VARIANTS[variant]
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown time-surface variant {variant!r}; expected one of {available_surface_variants()} "
            "or a SurfaceVariant"
        ) from None


@dataclass(frozen=True, eq=False)
class TimeSurfaces:
    """Time surfaces of both polarities at one reference time.

    Attributes
    ----------
    values : (2, H, W) float64
        Latest event time minus ``t_ref``, in seconds (in units of ``tau``
        when ``variant.normalise_time``), in ``(-tau, 0]``, read by the
        ``variant``'s rules: NaN where undefined (``"masked"``), ``-tau``
        there (``"oldest"``), smoothed. Channel order is :data:`POLARITIES`.
    t_ref : float
        Reference time in seconds.
    tau : float
        Window length in seconds.
    variant : SurfaceVariant
        The convention the values follow (default: the paper's, ``"paper"``).
    """

    values: np.ndarray
    t_ref: float
    tau: float
    variant: SurfaceVariant = SURFACE_VARIANTS["paper"]

    @property
    def defined(self) -> np.ndarray:
        """(2, H, W) bool: pixels with a value (with the paper's rule, an event in the window)."""
        return ~np.isnan(self.values)

    @property
    def shape(self) -> tuple[int, int]:
        return self.values.shape[1:]


def as_shape(shape: tuple[int, int]) -> tuple[int, int]:
    """Validate an image size ``(H, W)`` in pixels, both ``>= 1``; return it as two ints."""
    if len(shape) != 2 or int(shape[0]) <= 0 or int(shape[1]) <= 0:
        raise ValueError(f"shape must be (height, width) with positive sizes, got {shape!r}")
    return int(shape[0]), int(shape[1])


def time_surfaces(
    events: Any, shape: tuple[int, int], *, t_ref: float, tau: float,
    variant: str | SurfaceVariant = DEFAULT_SURFACE_VARIANT,
) -> TimeSurfaces:
    """Latest-timestamp surfaces of both polarities.

    Parameters
    ----------
    events : object with ``x, y, t, p`` or tuple
        Events in any order; see :func:`as_event_arrays`.
    shape : (H, W)
        Sensor size; events outside it are ignored.
    t_ref : float
        Reference time in seconds (keyword only, like ``tau``).
    tau : float
        Window in seconds, ``> 0``: events with ``t_ref - tau < t <= t_ref`` count.
    variant : str or SurfaceVariant
        How undefined pixels and smoothing are read (default
        :data:`DEFAULT_SURFACE_VARIANT`); see :data:`SURFACE_VARIANTS`.

    Returns
    -------
    TimeSurfaces
        ``values[c, y, x]`` is the latest such event time minus ``t_ref``,
        read by the variant's rules.

    Notes
    -----
    For a :class:`~estimator.window.Window` use :func:`surface_pair`, which
    builds both surfaces of the method with times relative to ``t0``.
    """
    if not (np.isfinite(tau) and tau > 0):
        raise ValueError(f"tau must be a positive number of seconds, got {tau!r}")
    if not np.isfinite(t_ref):
        raise ValueError(f"t_ref must be a finite time in seconds, got {t_ref!r}")
    h, w = as_shape(shape)
    chosen = surface_variant(variant)
    ev = as_event_arrays(events)
    t_ref, tau = float(t_ref), float(tau)
    values = _latest_relative(ev, (h, w), ev.t - t_ref, (t_ref - tau) - t_ref, 0.0, 0.0)
    return TimeSurfaces(read_by_variant(values, tau, chosen), t_ref, tau, chosen)


def surface_pair(
    events: Any, shape: tuple[int, int], window: Any, variant: str | SurfaceVariant = DEFAULT_SURFACE_VARIANT,
) -> tuple[TimeSurfaces, TimeSurfaces]:
    """The method's two surfaces of a window: ``S`` at ``t0`` and ``S'`` at ``t0 + dt``.

    Parameters
    ----------
    events : object with ``x, y, t, p`` or tuple
        Events in any order; see :func:`as_event_arrays`.
    shape : (H, W)
        Sensor size; events outside it are ignored.
    window : Window
        ``S`` holds the events of ``(window.start, window.t0]``, ``S'`` those
        of ``(window.end - tau, window.end]``.
    variant : str or SurfaceVariant
        How undefined pixels and smoothing are read (default :data:`DEFAULT_SURFACE_VARIANT`).

    Returns
    -------
    surface, shifted : TimeSurfaces
        ``S`` relative to ``t0``, ``S'`` relative to ``t0 + dt``.

    Notes
    -----
    Every timestamp is first taken relative to ``t0`` (one float64
    subtraction); the interval ends are the window's own, taken relative to
    ``t0`` the same way, so an event lies in an interval exactly when
    :meth:`~estimator.window.Window.contains` says so for the same ends
    (subtraction of the same ``t0`` keeps the order). The values are
    ``t - t0`` and ``t - t0 - dt``, with the window's exact ``dt`` (its end
    ``t0 + dt`` is rounded at large ``t0``: a value of ``S'`` may then exceed
    0 by that rounding). So adding a constant to every timestamp and to
    ``t0`` changes the surfaces by the rounding of the timestamps alone, and
    not at all when the sums are exact (timestamps on a binary grid such as
    multiples of 2**-20 s, offsets below 2**31 s).
    """
    from estimator.window import require_window  # estimator.window imports this module

    window = require_window(window)
    chosen = surface_variant(variant)
    surface, shifted = raw_surface_pair(as_event_arrays(events), as_shape(shape), window)
    return (
        TimeSurfaces(read_by_variant(surface, window.tau, chosen), window.t0, window.tau, chosen),
        TimeSurfaces(read_by_variant(shifted, window.tau, chosen), window.end, window.tau, chosen),
    )


def raw_surface_pair(ev: EventArrays, shape: tuple[int, int], window: Any) -> tuple[np.ndarray, np.ndarray]:
    """The latest times of :func:`surface_pair` before any variant reads them: (2, H, W) each, NaN where no event.

    Internal to the estimator (validated input): with :func:`read_by_variant` it lets a solver read
    the variant on the part of the image it needs.
    """
    relative = ev.t - window.t0
    surface = _latest_relative(ev, shape, relative, window.start - window.t0, 0.0, 0.0)
    shifted = _latest_relative(
        ev, shape, relative, (window.end - window.tau) - window.t0, window.end - window.t0, window.dt,
    )
    return surface, shifted


def _latest_relative(
    ev: EventArrays, shape: tuple[int, int], relative: np.ndarray, low: float, high: float, origin: float,
) -> np.ndarray:
    """(2, H, W): latest ``relative - origin`` per pixel and polarity over ``low < relative <= high``, NaN if none."""
    values = np.full((2,) + shape, np.nan)
    _latest_kernel(ev.x, ev.y, np.ascontiguousarray(relative), ev.p, float(low), float(high), float(origin), values)
    return values


@numba.njit(cache=True, nogil=True)
def _latest_kernel(x, y, relative, p, low, high, origin, values):
    h, w = values.shape[1], values.shape[2]
    for k in range(relative.shape[0]):
        rk = relative[k]
        if rk <= low or rk > high:
            continue
        xk, yk = x[k], y[k]
        if xk < 0 or yk < 0 or xk >= w or yk >= h:
            continue
        c = 0 if p[k] > 0 else 1
        value = rk - origin
        old = values[c, yk, xk]
        if not (old >= value):  # also true when old is NaN
            values[c, yk, xk] = value


def read_by_variant(values: np.ndarray, tau: float, variant: SurfaceVariant) -> np.ndarray:
    """Raw latest times (NaN where no event) read by a variant's rules; see :class:`SurfaceVariant`.

    Internal to the estimator (validated input). A pixel's value depends only on the raw values
    within :attr:`SurfaceVariant.radius` of it and on the image border, so a crop that reaches that
    far beyond the pixels wanted (or to the border) reads them as the whole image would.

    Smoothing works on the age above the window's start, ``values + tau``
    (0 where no event), so that far from any event a filled surface is
    exactly ``-tau``.
    """
    defined = ~np.isnan(values)
    age = np.where(defined, values + tau, 0.0)
    taps = gaussian_weights(variant.sigma)
    out = np.empty_like(values)
    for c in range(values.shape[0]):
        if variant.smoothing == "none":
            out[c] = np.where(defined[c], values[c], np.nan if variant.undefined == "masked" else -tau)
        elif variant.smoothing == "gaussian":
            out[c] = _blurred(age[c], taps, "edge") - tau
        else:
            total = _blurred(age[c], taps, "constant")
            norm = _blurred(defined[c].astype(np.float64), taps, "constant")
            reached = norm > 0
            out[c] = np.where(reached, total / np.where(reached, norm, 1.0) - tau,
                              np.nan if variant.undefined == "masked" else -tau)
    return out / tau if variant.normalise_time else out


def _blurred(image: np.ndarray, taps: np.ndarray, mode: str) -> np.ndarray:
    """Separable blur of an (H, W) image (:func:`blur_kernel`), continued beyond its border by
    ``np.pad`` ``mode``: ``"edge"`` (nearest pixel) or ``"constant"`` (zeros)."""
    radius = taps.size // 2
    padded = np.pad(image, radius, mode=mode)
    out = np.empty_like(padded)
    blur_kernel(padded, taps, np.empty_like(padded), out)
    return out[radius:radius + image.shape[0], radius:radius + image.shape[1]]


def as_flow(flow: Any, shape: tuple[int, int]) -> np.ndarray:
    """Validate a flow in pixels per ``dt``: one flow ``(2,)`` or a per-pixel field ``(H, W, 2)``.

    Parameters
    ----------
    flow : array_like, (2,) or (H, W, 2)
        ``[..., 0]`` is the x component. Values must be finite.
    shape : (H, W)
        Image size the per-pixel field must match.

    Returns
    -------
    np.ndarray
        The flow as a float64 C-contiguous array of the same shape.
    """
    arr = np.ascontiguousarray(flow, dtype=np.float64)
    if arr.shape == (2,):
        finite = math.isfinite(arr[0]) and math.isfinite(arr[1])  # faster than numpy on two numbers
    else:
        h, w = as_shape(shape)
        if arr.shape != (h, w, 2):
            raise ValueError(f"flow must have shape (2,) or {(h, w, 2)} (px per dt, [..., 0] = x), got {arr.shape}")
        finite = bool(np.all(np.isfinite(arr)))
    if not finite:
        raise ValueError(f"flow must be finite, got {np.count_nonzero(~np.isfinite(arr))} non-finite values")
    return arr


def select_window(events: Any, shape: tuple[int, int], *, t_start: float, t_end: float) -> EventArrays:
    """Events of ``(t_start, t_end]`` inside an image, in their input order.

    Parameters
    ----------
    events : object with ``x, y, t, p`` or tuple
        Events in any order; see :func:`as_event_arrays`.
    shape : (H, W)
        Image size; events outside it are left out.
    t_start, t_end : float
        Window in seconds, finite, ``t_start <= t_end``: events with
        ``t_start < t <= t_end`` are kept (for a :class:`~estimator.window.Window`
        ``w``, ``t_start=w.start, t_end=w.end``).

    Returns
    -------
    EventArrays
        Contiguous copies of the kept events.
    """
    h, w = as_shape(shape)
    if not (np.isfinite(t_start) and np.isfinite(t_end) and t_start <= t_end):
        raise ValueError(f"need finite t_start <= t_end in seconds, got t_start={t_start!r}, t_end={t_end!r}")
    ev = as_event_arrays(events)
    keep = (ev.t > t_start) & (ev.t <= t_end) & (ev.x >= 0) & (ev.x < w) & (ev.y >= 0) & (ev.y < h)
    return EventArrays(*(np.ascontiguousarray(a[keep]) for a in ev))


def gaussian_weights(sigma: float) -> np.ndarray:
    """Normalised 1-D Gaussian taps of standard deviation ``sigma`` px, cut at :data:`BLUR_TRUNCATE` sigmas.

    ``sigma = 0`` gives the single tap ``[1.0]`` (no blur). The taps are
    symmetric, so the zero-padded blur they define is a symmetric linear map.
    """
    if not (np.isfinite(sigma) and sigma >= 0):
        raise ValueError(f"sigma must be a finite blur width >= 0 in pixels, got {sigma!r}")
    radius = int(np.ceil(BLUR_TRUNCATE * sigma))
    if radius == 0:
        return np.ones(1)
    offsets = np.arange(-radius, radius + 1, dtype=np.float64)
    taps = np.exp(-0.5 * (offsets / sigma) ** 2)
    return taps / taps.sum()


def image_of_warped_events(
    events: Any, shape: tuple[int, int], flow: Any, *,
    t_ref: float, dt: float, t_start: float, t_end: float, sigma: float = DEFAULT_VARIANCE_SIGMA,
    splat: str = DEFAULT_SPLAT,
) -> np.ndarray:
    """Image of the events of ``(t_start, t_end]`` warped to ``t_ref`` along ``flow``.

    Each event moves to ``x' = x - (t - t_ref) / dt * u``. With
    ``splat="bilinear"`` it splits its unit vote bilinearly among the four
    pixels around ``x'`` and the image is then blurred by a Gaussian of
    ``sigma`` px with zero padding; with ``splat="gaussian"`` it spreads its
    unit vote over the pixel centres near ``x'`` by a Gaussian of ``sigma``
    px (see :mod:`estimator.splat`). Votes that land (or are blurred)
    outside the image are lost.

    Parameters
    ----------
    events : object with ``x, y, t, p`` or tuple
        Events in any order; see :func:`as_event_arrays`. Polarity is ignored.
    shape : (H, W)
        Image size; events outside it are ignored.
    flow : (2,) or (H, W, 2) array_like
        Flow in px per ``dt``: one for all events, or a field looked up at each
        event's own pixel ``[y, x]``.
    t_ref : float
        Time the events are warped to, seconds (keyword only, like all times).
    dt : float
        Time unit of the flow, seconds, ``> 0``.
    t_start, t_end : float
        Window in seconds: events with ``t_start < t <= t_end`` count.
    sigma : float
        Gaussian width in pixels: the blur after bilinear votes, ``>= 0`` (0
        means none), or the Gaussian splat's, ``>=``
        :data:`~estimator.splat.MIN_GAUSSIAN_SIGMA`. Default
        :data:`~estimator.defaults.DEFAULT_VARIANCE_SIGMA`, that of every
        variance in the estimator.
    splat : {"bilinear", "gaussian"}
        How an event's vote is spread (default :data:`~estimator.splat.DEFAULT_SPLAT`).

    Returns
    -------
    (H, W) float64
        Vote counts (each event carries total weight 1).
    """
    h, w = as_shape(shape)
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
    if not np.isfinite(t_ref):
        raise ValueError(f"t_ref must be a finite time in seconds, got {t_ref!r}")
    arguments = splat_arguments(splat, sigma)
    u = as_flow(flow, (h, w))
    ev = select_window(events, (h, w), t_start=t_start, t_end=t_end)
    starts, flow_x, flow_y = event_flows(u, ev)
    image = np.empty((h, w))
    warped_image_kernel(ev.x, ev.y, (ev.t - float(t_ref)) / float(dt), starts, flow_x, flow_y, *arguments,
                        np.empty((h, w)), np.empty((h, w)), image)
    return image


def splat_arguments(splat: str, sigma: float) -> tuple[bool, float, float, np.ndarray, np.ndarray]:
    """The splat's arguments of :func:`warped_image_kernel`: ``(gaussian, spread, edge, ratio, taps)``.

    For ``"gaussian"``, :func:`estimator.splat.gaussian_constants` of ``sigma``
    and a single blur tap; for ``"bilinear"``, dummies and the blur taps of
    :func:`gaussian_weights`. Validates both (:func:`estimator.splat.validate_splat`).
    """
    if validate_splat(splat, sigma) == "gaussian":
        spread, edge, ratio = gaussian_constants(float(sigma), gaussian_radius(sigma))
        return True, spread, edge, ratio, np.ones(1)
    return False, 0.0, 0.0, np.zeros(0), gaussian_weights(sigma)


def event_flows(
    flow: np.ndarray, ev: EventArrays,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The flows the events see, as runs of events sharing a flow (the kernels' layout).

    Returns ``(starts, flow_x, flow_y)``: events ``starts[r]`` to
    ``starts[r + 1]`` move by ``(flow_x[r], flow_y[r])``. One flow ``(2,)``
    is one run of all events; for a field ``(H, W, 2)`` each event is a run
    of its own with its pixel's flow, so the events keep their order.
    """
    n = ev.t.shape[0]
    if flow.ndim == 1:
        return np.array([0, n]), flow[:1].copy(), flow[1:].copy()
    return np.arange(n + 1), np.ascontiguousarray(flow[ev.y, ev.x, 0]), np.ascontiguousarray(flow[ev.y, ev.x, 1])


@numba.njit(cache=True, nogil=True)
def warped_cell(x, y, scale, k, u, v, h, w):
    """The bilinear cell where event ``k`` lands when warped by ``(u, v)`` (:func:`estimator.splat.warped_position`).

    Returns ``(inside, i0, j0, fx, fy)``: the cell's top-left pixel
    ``(i0, j0)`` and the fractional offsets; ``inside`` is False when no vote
    lands in the ``h x w`` image.
    """
    xs, ys = warped_position(x, y, scale, k, u, v)
    if not (-1.0 < xs < w and -1.0 < ys < h):
        return False, 0, 0, 0.0, 0.0
    i0 = int(np.floor(xs))
    j0 = int(np.floor(ys))
    return True, i0, j0, xs - i0, ys - j0


@numba.njit(cache=True, nogil=True)
def vote_kernel(x, y, scale, starts, flow_x, flow_y, image):
    """Add the bilinear votes of events warped to ``t_ref`` to ``image`` (H, W), C-contiguous.

    ``scale`` is each event's ``(t - t_ref) / dt``; run ``r``, events
    ``starts[r]`` to ``starts[r + 1]``, moves by ``(flow_x[r], flow_y[r])``.
    """
    h, w = image.shape
    flat = image.reshape(-1)
    for run in range(flow_x.shape[0]):
        u = flow_x[run]
        v = flow_y[run]
        for k in range(starts[run], starts[run + 1]):
            xs, ys = warped_position(x, y, scale, k, u, v)
            if 0.0 <= xs < w - 1 and 0.0 <= ys < h - 1:  # all four pixels inside: unsigned indices, no border tests
                i0 = np.uint64(xs)
                j0 = np.uint64(ys)
                fx = xs - i0
                fy = ys - j0
                corner = j0 * np.uint64(w) + i0
                flat[corner] += (1.0 - fx) * (1.0 - fy)
                flat[corner + np.uint64(1)] += fx * (1.0 - fy)
                flat[corner + np.uint64(w)] += (1.0 - fx) * fy
                flat[corner + np.uint64(w + 1)] += fx * fy
                continue
            inside, i0, j0, fx, fy = warped_cell(x, y, scale, k, u, v, h, w)
            if not inside:
                continue
            if j0 >= 0:
                if i0 >= 0:
                    image[j0, i0] += (1.0 - fx) * (1.0 - fy)
                if i0 + 1 < w:
                    image[j0, i0 + 1] += fx * (1.0 - fy)
            if j0 + 1 < h:
                if i0 >= 0:
                    image[j0 + 1, i0] += (1.0 - fx) * fy
                if i0 + 1 < w:
                    image[j0 + 1, i0 + 1] += fx * fy


@numba.njit(cache=True, nogil=True)
def warped_image_kernel(x, y, scale, starts, flow_x, flow_y, gaussian, spread, edge, ratio, taps, votes, scratch, out):
    """The image of warped events into ``out`` (H, W), C-contiguous, overwritten.

    Gaussian splats (``spread, edge, ratio`` of
    :func:`estimator.splat.gaussian_constants`) if ``gaussian``; otherwise
    bilinear votes (into ``votes``) blurred by ``taps`` (a single tap: no
    blur). :func:`splat_arguments` gives these five arguments; ``votes``
    and ``scratch`` are (H, W) work space. The events come in runs as for
    :func:`vote_kernel`.
    """
    if gaussian:
        out[:, :] = 0.0
        gaussian_splat_kernel(x, y, scale, starts, flow_x, flow_y, spread, edge, ratio, out)
    elif taps.shape[0] == 1:
        out[:, :] = 0.0
        vote_kernel(x, y, scale, starts, flow_x, flow_y, out)
    else:
        votes[:, :] = 0.0
        vote_kernel(x, y, scale, starts, flow_x, flow_y, votes)
        blur_kernel(votes, taps, scratch, out)


@numba.njit(cache=True, nogil=True)
def blur_kernel(image, taps, scratch, out):
    """Separable blur of ``image`` (H, W) with symmetric ``taps``, zero padding, into ``out``.

    All three arrays are C-contiguous. Each pass adds one tap at a time to
    every pixel, in tap order, as one long slice of the flattened arrays so
    that the loop vectorises (row by row, or with a shifted index, it stays
    scalar and takes twice as long). Along rows, the pixels whose tap falls
    past their row's end would take a value of the next row: they are kept
    as they were, as zero padding asks.
    """
    h, w = image.shape
    n = h * w
    radius = taps.shape[0] // 2
    source = image.reshape(-1)
    middle = scratch.reshape(-1)
    target = out.reshape(-1)
    kept = np.empty(h * radius)
    middle[:] = 0.0
    for d in range(taps.shape[0]):
        shift = d - radius
        reach = abs(shift)
        if reach >= w:  # the tap falls outside every row
            continue
        first = w - reach if shift > 0 else 0  # the columns [first, first + reach) take no tap this time
        for j in range(h):
            for i in range(reach):
                kept[j * reach + i] = middle[j * w + first + i]
        if shift >= 0:
            _add_scaled(middle[:n - shift], source[shift:], taps[d])
        else:
            _add_scaled(middle[reach:], source[:n - reach], taps[d])
        for j in range(h):
            for i in range(reach):
                middle[j * w + first + i] = kept[j * reach + i]
    target[:] = 0.0
    for d in range(taps.shape[0]):
        shift = d - radius  # row j takes row j + shift, for the rows where it exists
        lo, hi = max(0, -shift), min(h, h - shift)
        if lo < hi:
            _add_scaled(target[lo * w:hi * w], middle[(lo + shift) * w:(hi + shift) * w], taps[d])


@numba.njit(cache=True, nogil=True)
def _add_scaled(target, source, factor):
    """``target += factor * source`` for two 1-D arrays of the same length, in place."""
    for i in range(target.shape[0]):
        target[i] += factor * source[i]
