"""The views of the loss-behaviour notebook (``docs/notebook.py``): pure functions, one per view.

The notebook moves a textured plane at a constant flow, simulates one
window of it and shows how the two losses of the estimator see it. Every
view's arrays and its figure come from a function here, so that the
notebook's cells stay short and the views can be tested without it:

============================  =====================================================================
function                      what it gives
============================  =====================================================================
:func:`simulate_plane`        the events of one window of a plane moving at ``(speed, direction)``
:func:`event_cloud_figure`    the window's events in ``(x, t, y)``, coloured by polarity
:func:`surface_views`         ``S`` and ``S'`` per polarity, and the residual ``S'(x + u) - S(x)``
:func:`warped_images`         the image of warped events at zero flow and at a chosen flow
:func:`landscape`             one loss on a grid of single flows (:func:`landscape_grid`)
:func:`descent_path`          the iterates of gradient descent from zero flow
:func:`landscapes_figure`     both landscapes, the truth, the chosen flow and the two paths
============================  =====================================================================

Units: flows in px per ``dt`` (the estimator's), times in seconds (figures
label milliseconds), speeds in px per ``dt``, directions in degrees from
the x axis towards y (down in the image). Figures are
:class:`matplotlib.figure.Figure` objects made without :mod:`matplotlib.pyplot`
(no global state; a notebook displays them as they are); the image views are
colour-mapped ``(H, W, 3)`` uint8 arrays with captions (:func:`surface_images`,
:func:`warped_image_captions`), which a notebook shows without drawing a figure
(a matplotlib panel with its colour bar costs about 40 ms; six of them break the
notebook's budget of 1 s per redraw).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from matplotlib import colormaps
from matplotlib.figure import Figure
from scipy.ndimage import map_coordinates

from estimator import SURFACE_VARIANTS, Window, image_of_warped_events, loss_landscape, make_loss
from estimator.representation import EventArrays, TimeSurfaces, as_event_arrays, select_window, surface_pair
from tsmsim.events import Events
from tsmsim.scene import scene_from_dict
from tsmsim.sensor import SensorConfig
from tsmsim.simulate import simulate_chunks
from tsmsim.testing.strategies import SIMULATION_LEAD

__all__ = [
    "DEFAULT_SIZE",
    "LOSS_VARIANTS",
    "SIZE_VARIABLE",
    "TEXTURE_NAMES",
    "VARIANCE_EVENT_BUDGET",
    "DescentPath",
    "PlaneWindow",
    "SurfaceViews",
    "coloured",
    "descent_path",
    "event_cloud_figure",
    "landscape",
    "landscape_grid",
    "landscapes_figure",
    "make_notebook_loss",
    "residual",
    "scene_size",
    "simulate_plane",
    "surface_images",
    "surface_views",
    "texture",
    "warped_image_captions",
    "warped_images",
]

SIZE_VARIABLE = "TSMSIM_NOTEBOOK_SIZE"
"""Environment variable that sets the notebook's camera, ``"WxH"`` px (the tests set ``"80x60"``)."""

DEFAULT_SIZE = (240, 180)
"""``(W, H)`` px of the notebook's camera when :data:`SIZE_VARIABLE` is not set."""

TEXTURE_NAMES = ("checkerboard", "checkerboard_blurred", "bars", "grating", "noise", "brick", "grass")
"""The textures of :func:`texture`, sharpest first."""

LOSS_VARIANTS = tuple(SURFACE_VARIANTS)
"""Time-surface variants the notebook offers for the surface-matching loss (``estimator.SURFACE_VARIANTS``)."""

VARIANCE_EVENT_BUDGET = 20_000
"""Most events the variance landscape and its descent warp: a window with more is thinned by a stride.

Each flow of the landscape warps every event (and blurs the image): a 31 x 31 grid over the
150,000 to 700,000 events of a 240 x 180 window took 2 to 6 s on this project's 2-core machine;
20,000 events on the 25 x 25 grid of :func:`landscape_grid` take 0.21 s of CPU. Measured at
240 x 180 (brick, grass, blurred checkerboard, noise, realistic noise, 1 px per dt): the thinned
landscape correlates with the full one at 0.998 to 0.9999 and has the same grid minimum
(at 10,000 events: 0.990 to 0.9997, and brick's minimum moved by 0.5 px per dt).
"""

_FIGURE_DPI = 80
"""Dots per inch of the figures: small figures draw faster."""
_UNDEFINED_GREY = 153
"""Grey level (0..255) of pixels without a value in the colour images."""
_CLOUD_POINTS = 3000
"""Most events the event cloud draws (a stride over the window's events)."""


def scene_size(environ: dict[str, str]) -> tuple[int, int]:
    """``(H, W)`` px of the notebook's camera: :data:`SIZE_VARIABLE` (``"WxH"``) or :data:`DEFAULT_SIZE`.

    Raises ValueError for a value that is not two integers of at least 8 joined by ``x``.
    """
    text = environ.get(SIZE_VARIABLE)
    if text is None:
        return DEFAULT_SIZE[1], DEFAULT_SIZE[0]
    width, _, height = text.lower().partition("x")
    if not (width.strip().isdigit() and height.strip().isdigit() and int(width) >= 8 and int(height) >= 8):
        raise ValueError(f"{SIZE_VARIABLE} must be 'WxH' px, both at least 8, got {text!r}")
    return int(height), int(width)


def texture(name: str, shape: tuple[int, int]) -> dict:
    """The texture table (``docs/scenes.md``) called ``name`` for a camera of ``shape`` = ``(H, W)`` px.

    ``"checkerboard"``: sharp squares of ``min(H, W) / 11`` px (at least 4), where the
    surface-matching identity is exact; ``"checkerboard_blurred"``: the same blurred by an
    eighth of a square (2 px at 240 x 180); ``"bars"``: vertical bars, whose
    flow along them no loss can see (the aperture problem); ``"grating"``: a sinusoid at
    30 degrees; ``"noise"``: smooth random noise; ``"brick"``, ``"grass"``: photographs.
    Procedural textures are twice the camera's larger side and repeat beyond it.
    """
    side = 2 * max(shape)
    square = max(4, min(shape) // 11)
    tables = {
        "checkerboard": {"kind": "checkerboard", "square": square},
        "checkerboard_blurred": {"kind": "checkerboard", "square": square, "blur": square / 8},
        "bars": {"kind": "bars", "period": 2.0 * square, "duty": 0.5, "angle": 0.0},
        "grating": {"kind": "grating", "period": 2.0 * square, "angle": math.pi / 6},
        "noise": {"kind": "noise", "scale": 3.0, "seed": 7},
        "brick": {"kind": "photo", "name": "brick"},
        "grass": {"kind": "photo", "name": "grass"},
    }
    if name not in tables:
        raise ValueError(f"texture must be one of {', '.join(TEXTURE_NAMES)}, got {name!r}")
    table = tables[name]
    return table if table["kind"] == "photo" else {**table, "width": side, "height": side}


@dataclass(frozen=True)
class PlaneWindow:
    """The events of one window of a translating plane, and its true flow.

    Attributes
    ----------
    events : EventArrays
        Every simulated event, from 0 s (``tsmsim.testing.strategies.SIMULATION_LEAD`` before
        ``window.start``) to ``window.end``.
    shape : (int, int)
        ``(H, W)`` px.
    window : estimator.Window
        ``t0 = SIMULATION_LEAD + tau`` s, so the simulation starts at 0 s.
    true_flow : (2,) float64
        The plane's flow, px per ``dt``: the same at every pixel.
    """

    events: EventArrays
    shape: tuple[int, int]
    window: Window
    true_flow: np.ndarray


def simulate_plane(texture_name: str, speed: float, direction: float, *, tau: float, dt: float,
                   threshold: float, shot_noise_rate: float, threshold_mismatch: float,
                   shape: tuple[int, int], seed: int = 0) -> PlaneWindow:
    """Simulate a plane of :func:`texture` ``texture_name`` translating at a constant flow.

    Parameters
    ----------
    texture_name : str
        One of :data:`TEXTURE_NAMES`.
    speed : float
        px per ``dt``, ``>= 0``.
    direction : float
        Degrees from the x axis towards y (down).
    tau, dt : float
        The window's length and shift, seconds, ``0 < dt < tau``.
    threshold : float
        Contrast threshold ``C+ = C-``, log units.
    shot_noise_rate : float
        Noise events, Hz per pixel.
    threshold_mismatch : float
        Per-pixel spread of the thresholds (standard deviation), log units.
    shape : (int, int)
        ``(H, W)`` px.
    seed : int
        Seeds the mismatch and the noise.

    Returns
    -------
    PlaneWindow
    """
    window = Window(SIMULATION_LEAD + tau, tau, dt)
    angle = math.radians(direction)
    flow = np.array([speed * math.cos(angle), speed * math.sin(angle)])
    height, width = shape
    scene = scene_from_dict({
        "name": f"notebook_{texture_name}", "duration": window.end + 1e-3,
        "camera": {"height": height, "width": width},
        "background": {"texture": texture(texture_name, shape), "border": "repeat",
                       "motion": {"kind": "affine", "velocity": (flow / dt).tolist()}},
    })
    sensor = SensorConfig(contrast_threshold_pos=threshold, contrast_threshold_neg=threshold,
                          threshold_mismatch=threshold_mismatch, shot_noise_rate=shot_noise_rate)
    threads = numba.get_num_threads()
    numba.set_num_threads(1)  # small frames: a parallel launch per render costs more than the render
    try:
        chunks = list(simulate_chunks(scene, sensor, seed=seed, t_start=0.0, t_end=window.end))
    finally:
        numba.set_num_threads(threads)
    return PlaneWindow(as_event_arrays(Events.concatenate(chunks, width=width, height=height)), (height, width),
                       window, flow)


def _strided(events: EventArrays, most: int) -> EventArrays:
    """Every ``k``-th event, ``k`` the least stride that leaves at most ``most`` of them."""
    stride = max(1, math.ceil(events.t.shape[0] / most))
    return EventArrays(*(np.ascontiguousarray(a[::stride]) for a in events))


def make_notebook_loss(name: str, plane: PlaneWindow, variant: str = "filled_gaussian") -> Any:
    """The loss ``name`` (``"surface_matching"`` or ``"variance"``) of the plane's window.

    The surface-matching loss reads the time surfaces by ``variant`` (one of
    :data:`LOSS_VARIANTS`); the variance loss warps at most :data:`VARIANCE_EVENT_BUDGET` of the
    window's events (a stride over them in time order), which changes its scale and hardly its
    shape. Both are ``estimator.make_loss`` losses: ``loss(flow) -> (value, gradient)``.
    """
    if name == "variance":
        inside = select_window(plane.events, plane.shape, t_start=plane.window.start, t_end=plane.window.end)
        return make_loss("variance", _strided(inside, VARIANCE_EVENT_BUDGET), plane.shape, plane.window)
    if name != "surface_matching":
        raise ValueError(f"the notebook's losses are 'surface_matching' and 'variance', got {name!r}")
    return make_loss(name, plane.events, plane.shape, plane.window, variant=variant)


def landscape_grid(radius: float = 3.0, step: float = 0.25) -> np.ndarray:
    """Flow components ``-radius .. radius`` px per dt at ``step`` (25 values by default).

    A step that divides 1 px keeps the surface-matching grid cheap (few fractional offsets).
    """
    count = int(round(2 * radius / step)) + 1
    return np.linspace(-radius, radius, count)


def landscape(loss: Any, grid: np.ndarray) -> np.ndarray:
    """``loss`` at every single flow ``(grid[i], grid[j])``: ``(len(grid), len(grid))``, ``[j, i]`` = ``(u_i, v_j)``."""
    return loss_landscape(loss, grid, grid)


@dataclass(frozen=True)
class DescentPath:
    """Iterates of :func:`descent_path`.

    Attributes
    ----------
    flows : (n, 2) float64
        px per dt, the start first.
    values : (n,) float64
        The loss at each.
    """

    flows: np.ndarray
    values: np.ndarray


def descent_path(loss: Any, *, start: tuple[float, float] = (0.0, 0.0), max_steps: int = 40,
                 largest_step: float = 0.5, smallest_step: float = 0.01, bound: float = 3.0) -> DescentPath:
    """Normalised gradient descent with backtracking, from ``start``: the path of a plain optimiser.

    Each iteration moves along minus the gradient's *direction* by a step
    length that is halved until the loss decreases, and after a success grows
    by half (at most ``largest_step``). Using the direction alone makes the
    path independent of the loss's scale (seconds for surface matching,
    squared event counts for the variance), so both losses are walked the
    same way. The path stops when the step falls below ``smallest_step``,
    the gradient vanishes, or after ``max_steps``; flows are kept in
    ``[-bound, bound]^2`` px per dt (the landscape's box).

    Parameters
    ----------
    loss : callable
        ``loss(flow) -> (value, gradient)`` for a single flow ``(2,)`` px per dt.
    start : (float, float)
        px per dt.
    max_steps : int
        Iterations at most.
    largest_step, smallest_step, bound : float
        px per dt.

    Returns
    -------
    DescentPath
    """
    flow = np.clip(np.asarray(start, dtype=np.float64), -bound, bound)
    value, gradient = loss(flow)
    flows, values = [flow], [value]
    step = largest_step
    for _ in range(max_steps):
        norm = math.hypot(*gradient)
        if norm == 0.0 or not math.isfinite(norm):
            break
        direction = -np.asarray(gradient) / norm
        while step >= smallest_step:
            candidate = np.clip(flow + step * direction, -bound, bound)
            candidate_value, candidate_gradient = loss(candidate)
            if candidate_value < value:
                break
            step /= 2
        else:
            break
        flow, value, gradient = candidate, candidate_value, candidate_gradient
        flows.append(flow)
        values.append(value)
        step = min(1.5 * step, largest_step)
    return DescentPath(np.array(flows), np.array(values, dtype=np.float64))


def residual(surface: TimeSurfaces, shifted: TimeSurfaces, flow: np.ndarray) -> np.ndarray:
    """``S'_p(x + u) - S_p(x)`` for both polarities, seconds: (2, H, W), zero where the identity holds.

    ``S'`` is sampled bilinearly, a position beyond the image reading the nearest image pixel, as
    the surface-matching loss reads it: on filled surfaces the loss is the sum of ``rho`` over this
    image. NaN where a masked variant leaves a sample undefined (the masked loss also drops the
    terms whose undefined neighbour has zero bilinear weight; the image keeps them).
    """
    h, w = surface.shape
    rows, cols = np.mgrid[0:h, 0:w].astype(np.float64)
    where = np.stack([rows + flow[1], cols + flow[0]])
    moved = np.stack([map_coordinates(channel, where, order=1, mode="nearest") for channel in shifted.values])
    return moved - surface.values


def event_cloud_figure(plane: PlaneWindow, most: int = _CLOUD_POINTS) -> Figure:
    """The window's events in the central sixteenth of the image (a quarter of each side), in ``(x, t - t0, y)``.

    px, ms, px; blue ON, red OFF; at most ``most`` drawn (a stride over them in time order). The
    crop keeps the edges' sheets visible: over the whole frame a few thousand points look uniform.
    """
    window = plane.window
    h, w = plane.shape
    every = select_window(plane.events, plane.shape, t_start=window.start, t_end=window.end)
    central = (np.abs(every.x - (w - 1) / 2) <= w / 8) & (np.abs(every.y - (h - 1) / 2) <= h / 8)
    cropped = EventArrays(*(a[central] for a in every))
    stride = max(1, math.ceil(cropped.t.size / most))
    drawn = _strided(cropped, most)
    figure = Figure(figsize=(4.4, 3.6), dpi=_FIGURE_DPI)
    axes = figure.add_subplot(projection="3d")
    colours = np.where(drawn.p > 0, "tab:blue", "tab:red")
    axes.scatter(drawn.x, (drawn.t - window.t0) * 1e3, drawn.y, c=colours, s=1, depthshade=False)
    axes.set(xlabel="x [px]", ylabel="t - t0 [ms]", zlabel="y [px]",
             zlim=((h - 1) / 2 + h / 8, (h - 1) / 2 - h / 8))  # y down, as in the image
    thinned = f", 1 in {stride} drawn" if stride > 1 else ""
    axes.set_title(f"{every.t.size:,} events in ({-window.tau * 1e3:g}, {window.dt * 1e3:g}] ms;\n"
                   f"{cropped.t.size:,} in the central sixteenth{thinned}", fontsize=9)
    return figure


@dataclass(frozen=True)
class SurfaceViews:
    """The time surfaces of a window and their residual at one flow.

    Attributes
    ----------
    surface, shifted : TimeSurfaces
        ``S`` at ``t0`` and ``S'`` at ``t0 + dt`` (``estimator.representation.surface_pair``).
    residual : (2, H, W) float64
        ``S'_p(x + u) - S_p(x)``, seconds (:func:`residual`).
    flow : (2,) float64
        ``u``, px per dt.
    """

    surface: TimeSurfaces
    shifted: TimeSurfaces
    residual: np.ndarray
    flow: np.ndarray


def surface_views(plane: PlaneWindow, variant: str, flow: Any) -> SurfaceViews:
    """Both surfaces of the window read by ``variant`` (one of :data:`LOSS_VARIANTS`), and the residual at ``flow``."""
    chosen = np.asarray(flow, dtype=np.float64)
    surface, shifted = surface_pair(plane.events, plane.shape, plane.window, variant)
    return SurfaceViews(surface, shifted, residual(surface, shifted, chosen), chosen)


def coloured(values: np.ndarray, colours: str, low: float, high: float) -> np.ndarray:
    """``values`` through the matplotlib colour map ``colours`` over ``[low, high]``: (H, W, 3) uint8, NaN grey."""
    scaled = np.clip((values - low) / (high - low), 0.0, 1.0) if high > low else np.zeros_like(values)
    rgb = (colormaps[colours](scaled)[..., :3] * 255).round().astype(np.uint8)
    rgb[np.isnan(values)] = _UNDEFINED_GREY
    return rgb


def surface_images(views: SurfaceViews) -> list[tuple[str, np.ndarray]]:
    """Captioned colour images of :class:`SurfaceViews`: per polarity ``S``, ``S'`` and the residual.

    Surfaces run from ``-tau`` (dark) to 0 (yellow, ``viridis``); the residual from minus to plus
    its 99th percentile of magnitudes (blue to red, ``coolwarm``; white where the identity holds).
    Undefined pixels are grey.
    """
    tau_ms = views.surface.tau * 1e3
    finite = np.abs(views.residual[np.isfinite(views.residual)])
    spread = max(float(np.percentile(finite, 99)) * 1e3, 1e-3) if finite.size else 1.0
    u, v = views.flow
    images = []
    for channel, label in enumerate(("ON", "OFF")):
        images += [
            (f"S {label} at t0, -{tau_ms:g} .. 0 ms", coloured(views.surface.values[channel] * 1e3, "viridis",
                                                               -tau_ms, 0.0)),
            (f"S' {label} at t0 + dt, -{tau_ms:g} .. 0 ms", coloured(views.shifted.values[channel] * 1e3, "viridis",
                                                                     -tau_ms, 0.0)),
            (f"S'(x + u) - S(x) {label} at u = ({u:.2f}, {v:.2f}), -{spread:.3g} .. {spread:.3g} ms",
             coloured(views.residual[channel] * 1e3, "coolwarm", -spread, spread)),
        ]
    return images


def warped_images(plane: PlaneWindow, flow: Any) -> tuple[np.ndarray, np.ndarray]:
    """Images of the window's events warped to ``t0`` at zero flow and at ``flow`` (px per dt): (H, W) each.

    Vote counts blurred by the estimator's default 1 px (``estimator.image_of_warped_events``).
    """
    window = plane.window
    times = {"t_ref": window.t0, "dt": window.dt, "t_start": window.start, "t_end": window.end}
    return (image_of_warped_events(plane.events, plane.shape, np.zeros(2), **times),
            image_of_warped_events(plane.events, plane.shape, np.asarray(flow, dtype=np.float64), **times))


def warped_image_captions(images: tuple[np.ndarray, np.ndarray], flow: Any) -> list[tuple[str, np.ndarray]]:
    """Captioned grey images of :func:`warped_images` on one scale (white 0, black the 99.5th percentile)."""
    top = max(float(np.percentile(np.concatenate([image.ravel() for image in images]), 99.5)), 1e-9)
    u, v = flow
    titles = ("zero flow", f"u = ({u:.2f}, {v:.2f}) px per dt")
    return [(f"warped at {title}: variance {image.var():.3g} (events per px)^2", coloured(image, "gray_r", 0.0, top))
            for title, image in zip(titles, images)]


def landscapes_figure(grid: np.ndarray, panels: list[tuple[str, np.ndarray, DescentPath]], truth: np.ndarray,
                      chosen: np.ndarray) -> Figure:
    """Loss landscapes side by side, each with its descent path from zero, the truth and ``chosen``.

    Each landscape is scaled to 0 (dark) .. 1 (bright) over the grid, with 8 contour lines; the
    path is cyan (dots at the iterates), the truth a green ``+``, ``chosen`` a white ``x``. No
    legend and no layout engine: each costs 30 to 50 ms a redraw.

    Parameters
    ----------
    grid : (n,) float64
        Flow components, px per dt (:func:`landscape_grid`).
    panels : list of (title, landscape, path)
        A ``(n, n)`` landscape (``[j, i]`` at ``(grid[i], grid[j])``) and its :class:`DescentPath`.
    truth, chosen : (2,) float64
        px per dt.
    """
    figure = Figure(figsize=(4.2 * len(panels), 4.0), dpi=_FIGURE_DPI)
    figure.subplots_adjust(left=0.08, right=0.98, bottom=0.13, top=0.86, wspace=0.25)
    extent = (grid[0], grid[-1], grid[-1], grid[0])  # v grows downwards, as y does in the image
    for axes, (title, values, path) in zip(np.atleast_1d(figure.subplots(1, len(panels))), panels):
        low, high = np.nanmin(values), np.nanmax(values)
        scaled = (values - low) / (high - low) if high > low else np.zeros_like(values)
        axes.imshow(scaled, extent=extent, cmap="magma", interpolation="nearest")
        axes.contour(grid, grid, scaled, levels=8, colors="white", linewidths=0.4, alpha=0.6)
        axes.plot(path.flows[:, 0], path.flows[:, 1], "-o", color="cyan", markersize=2.5, linewidth=1.2)
        axes.plot(*truth, "+", color="lime", markersize=12, markeredgewidth=2)
        axes.plot(*chosen, "x", color="white", markersize=8, markeredgewidth=2)
        best = np.unravel_index(np.nanargmin(values), values.shape)
        axes.set_title(f"{title}\ngrid minimum ({grid[best[1]]:.2f}, {grid[best[0]]:.2f}), "
                       f"{len(path.flows) - 1} descent steps", fontsize=9)
        axes.set(xlabel="u [px per dt]", ylabel="v [px per dt]", xlim=(grid[0], grid[-1]), ylim=(grid[-1], grid[0]))
    return figure
