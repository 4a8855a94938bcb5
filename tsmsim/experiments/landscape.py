"""Loss landscapes of one global flow: the paper's Figures 5 and 6 on a simulated window.

For a scene that translates (one true flow for every pixel with events),
:func:`compute_landscapes` evaluates the variance loss and the
surface-matching loss (:func:`estimator.make_loss`) at every flow of a square
grid centred on zero flow (:func:`flow_grid`), finds each grid's minimum and
its strict local minima, and takes each loss's exact gradient on a coarser
sub-grid. It keeps what the insets show: the image of warped events
(:func:`estimator.image_of_warped_events`) at the true flow and at a wrong
one, and the ON time surfaces ``S_+`` at ``t0``, ``S'_+`` at ``t0 + dt`` and
``S'_+(x + u_true)``, which the identity of the method makes equal to
``S_+(x)``.

:func:`landscape_figure` draws both landscapes side by side, each min-max
normalised to [0, 1], with the true flow, the grid minimum and the wrong
flow marked and arrows along minus the gradient (unit length: the direction
only, since the magnitudes span decades), and the five insets below.
:func:`write_landscape` writes the figure as PNG and the raw grids as
``.npz`` (:data:`NPZ_KEYS`), both atomically.

Flows are in px per dt throughout; times in seconds.

Examples
--------
>>> from tsmsim.experiments.cases import simulate_case
>>> case = simulate_case("brick")                               # doctest: +SKIP
>>> result = compute_landscapes(case, variant="filled_gaussian")  # doctest: +SKIP
>>> result.argmin("surface_matching")                           # doctest: +SKIP
array([1., 0.])
"""

from __future__ import annotations

import io
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from estimator import (DEFAULT_SURFACE_VARIANT, SURFACE_VARIANTS, Window, image_of_warped_events, loss_landscape,
                       make_loss)
from estimator.representation import surface_pair
from tsmsim.experiments.cases import AccuracyCase
from tsmsim.io import write_atomically

__all__ = [
    "DEFAULT_ARROW_SPACING",
    "DEFAULT_GRID_STEP",
    "DEFAULT_RADIUS",
    "DEFAULT_WRONG_OFFSET",
    "LANDSCAPE_LOSSES",
    "NPZ_KEYS",
    "TRUTH_TOLERANCE",
    "Landscapes",
    "compute_landscapes",
    "flow_grid",
    "global_truth",
    "landscape_figure",
    "normalised",
    "strict_local_minima",
    "write_landscape",
]

LANDSCAPE_LOSSES = ("variance", "surface_matching")
"""The two losses drawn, left to right (names of :func:`estimator.make_loss`)."""

DEFAULT_RADIUS = 4.0
"""Half-width of the flow grid, px per dt: flows in ``[-4, 4]^2``."""

DEFAULT_GRID_STEP = 0.1
"""Spacing of the flow grid, px per dt."""

DEFAULT_ARROW_SPACING = 0.5
"""Spacing of the gradient arrows, px per dt (rounded to a whole number of grid steps)."""

DEFAULT_WRONG_OFFSET = (1.0, 1.0)
"""The wrong flow of the insets, unless given: the true flow plus this, px per dt."""

TRUTH_TOLERANCE = 1e-3
"""Largest spread of the true flow over the scored pixels, px per dt, for the scene to count as one flow."""

NPZ_KEYS = ("scene", "variant", "t0", "tau", "dt", "u", "v", "variance", "surface_matching", "truth", "wrong_flow",
            "argmin_variance", "argmin_surface_matching", "local_minima_variance", "local_minima_surface_matching",
            "arrow_u", "arrow_v", "gradient_variance", "gradient_surface_matching")
"""Members of the ``.npz``: grids ``[j, i]`` at ``(u[i], v[j])`` (raw loss values), flows (2,) px per dt,
gradients ``(len(arrow_v), len(arrow_u), 2)`` per px per dt."""


@dataclass(frozen=True, eq=False)
class Landscapes:
    """Both loss landscapes of one window, their minima and gradients, and the images of the insets.

    Attributes
    ----------
    scene : str
        Scene name.
    window : estimator.Window
        The estimation window, seconds.
    variant : str
        Time-surface variant of the surface-matching loss (a key of :data:`estimator.SURFACE_VARIANTS`).
    u, v : (nx,), (ny,) float64
        Flow components of the grid, px per dt.
    grids : dict of str to (ny, nx) float64
        Raw loss at ``(u[i], v[j])`` in ``[j, i]``, per name of :data:`LANDSCAPE_LOSSES`.
    truth : (2,) float64
        The scene's one true flow, px per dt (:func:`global_truth`).
    wrong_flow : (2,) float64
        The flow of the "wrong" insets, px per dt.
    local_minima : dict of str to int
        Strict local minima of each grid (:func:`strict_local_minima`).
    arrow_u, arrow_v : (mx,), (my,) float64
        The sub-grid of the gradients, px per dt (points of the grid).
    gradients : dict of str to (my, mx, 2) float64
        Each loss's exact gradient ``(dL/du, dL/dv)`` at ``(arrow_u[i], arrow_v[j])``.
    iwe_truth, iwe_wrong : (H, W) float64
        Images of warped events (votes) at ``truth`` and ``wrong_flow``.
    surface, shifted, shifted_back : (H, W) float64
        The ON channel of ``S`` (relative to ``t0``), of ``S'`` (relative to ``t0 + dt``) and
        ``S'(x + truth)``, seconds; NaN where the variant leaves a pixel undefined.
    """

    scene: str
    window: Window
    variant: str
    u: np.ndarray
    v: np.ndarray
    grids: dict[str, np.ndarray]
    truth: np.ndarray
    wrong_flow: np.ndarray
    local_minima: dict[str, int]
    arrow_u: np.ndarray
    arrow_v: np.ndarray
    gradients: dict[str, np.ndarray]
    iwe_truth: np.ndarray
    iwe_wrong: np.ndarray
    surface: np.ndarray
    shifted: np.ndarray
    shifted_back: np.ndarray

    def argmin(self, loss: str) -> np.ndarray:
        """The grid flow ``(u, v)`` with the lowest value of ``loss``, px per dt: the marked minimum."""
        j, i = np.unravel_index(np.argmin(self.grids[loss]), self.grids[loss].shape)
        return np.array([self.u[i], self.v[j]])


def flow_grid(radius: float = DEFAULT_RADIUS, step: float = DEFAULT_GRID_STEP) -> np.ndarray:
    """The flow components ``step * (-m .. m)`` with ``m = round(radius / step)``, px per dt.

    Zero and every multiple of ``step`` within ``radius`` are on the grid exactly (to 12 decimals).

    Raises
    ------
    ValueError
        ``radius`` or ``step`` not finite and positive, or ``step > radius``.
    """
    if not (np.isfinite(radius) and radius > 0 and np.isfinite(step) and 0 < step <= radius):
        raise ValueError(f"need 0 < grid step <= radius, finite, in px per dt; got step {step!r}, radius {radius!r}")
    m = int(round(radius / step))
    return np.round(step * np.arange(-m, m + 1), 12)


def global_truth(case: AccuracyCase, tolerance: float = TRUTH_TOLERANCE) -> np.ndarray:
    """The one true flow of a translating case: the median of ``case.truth`` over ``case.mask``, px per dt.

    Raises
    ------
    ValueError
        No pixel is scored, or the truth varies by more than ``tolerance`` px per dt over them
        (the scene does not move as one flow: rotation, zoom, several objects).
    """
    flows = case.truth[case.mask]
    if not len(flows):
        raise ValueError(f"scene {case.scene!r} fired no scored pixel in the window {case.window}")
    truth = np.median(flows, axis=0)
    spread = float(np.abs(flows - truth).max())
    if spread > tolerance:
        raise ValueError(f"scene {case.scene!r} does not move as one flow: its true flow varies by {spread:.3g} px "
                         f"per dt over the window's pixels (at most {tolerance:g} allowed); a landscape of one "
                         "global flow needs a translating scene")
    return truth


def strict_local_minima(grid: np.ndarray) -> int:
    """Points of ``grid`` strictly below all their 8 neighbours (neighbours beyond the grid ignored)."""
    padded = np.pad(np.asarray(grid, dtype=np.float64), 1, constant_values=np.inf)
    h, w = grid.shape
    centre = padded[1:-1, 1:-1]
    lower = np.ones((h, w), bool)
    for dy in (0, 1, 2):
        for dx in (0, 1, 2):
            if (dy, dx) != (1, 1):
                lower &= centre < padded[dy:dy + h, dx:dx + w]
    return int(lower.sum())


def normalised(grid: np.ndarray) -> np.ndarray:
    """``grid`` min-max scaled to [0, 1] (all zeros for a constant grid)."""
    low, high = float(np.min(grid)), float(np.max(grid))
    return (grid - low) / (high - low) if high > low else np.zeros_like(grid, dtype=np.float64)


def _shifted_back(shifted: np.ndarray, flow: np.ndarray) -> np.ndarray:
    """``shifted(x + flow)``, bilinear, the border replicated (NaN spreads to the cells it touches)."""
    from scipy.ndimage import map_coordinates

    h, w = shifted.shape
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    return map_coordinates(shifted, [ys + flow[1], xs + flow[0]], order=1, mode="nearest")


def compute_landscapes(
    case: AccuracyCase, *, variant: str = DEFAULT_SURFACE_VARIANT, radius: float = DEFAULT_RADIUS,
    step: float = DEFAULT_GRID_STEP, arrow_spacing: float = DEFAULT_ARROW_SPACING, wrong_flow: Any = None,
    progress: Callable[[int, int, str], None] | None = None,
) -> Landscapes:
    """Both losses over a grid of global flows, their gradients on a sub-grid, and the insets' images.

    Parameters
    ----------
    case : AccuracyCase
        A window of a translating scene with its truth (:func:`tsmsim.experiments.cases.simulate_case`).
    variant : str
        Time-surface variant of the surface-matching loss, a key of :data:`estimator.SURFACE_VARIANTS`
        (default :data:`estimator.DEFAULT_SURFACE_VARIANT`).
    radius, step : float
        The grid :func:`flow_grid` ``(radius, step)`` for both components, px per dt
        (default :data:`DEFAULT_RADIUS`, :data:`DEFAULT_GRID_STEP`); it must hold the true flow.
    arrow_spacing : float
        Spacing of the gradient sub-grid, px per dt, rounded to a whole number (>= 1) of steps
        (default :data:`DEFAULT_ARROW_SPACING`).
    wrong_flow : (2,) array_like, optional
        Flow of the "wrong" inset, px per dt (default the truth plus :data:`DEFAULT_WRONG_OFFSET`).
    progress : callable, optional
        Called as ``progress(done, total, label)`` after each of the four stages.

    Returns
    -------
    Landscapes

    Raises
    ------
    ValueError
        An unknown variant, a bad grid, a scene that is not one flow (:func:`global_truth`), or a
        true flow outside the grid.
    """
    if variant not in SURFACE_VARIANTS:
        raise ValueError(f"unknown time-surface variant {variant!r}; expected one of {', '.join(SURFACE_VARIANTS)}")
    if not (np.isfinite(arrow_spacing) and arrow_spacing > 0):
        raise ValueError(f"arrow spacing must be a finite number > 0 px per dt, got {arrow_spacing!r}")
    grid = flow_grid(radius, step)
    truth = global_truth(case)
    if np.abs(truth).max() > grid[-1]:
        raise ValueError(f"the true flow ({truth[0]:.3g}, {truth[1]:.3g}) px per dt lies outside the grid "
                         f"+/-{grid[-1]:g}; give a larger radius")
    wrong = truth + DEFAULT_WRONG_OFFSET if wrong_flow is None else np.asarray(wrong_flow, dtype=np.float64)
    if wrong.shape != (2,) or not np.isfinite(wrong).all():
        raise ValueError(f"wrong flow must be two finite numbers (u, v) px per dt, got {wrong_flow!r}")
    events, shape, window = case.events, case.events.shape, case.window
    options = {"variance": {}, "surface_matching": {"variant": variant}}
    every = max(1, int(round(arrow_spacing / step)))
    arrows = grid[(len(grid) // 2) % every::every]  # the sub-grid holds zero flow
    total = len(LANDSCAPE_LOSSES) + 2
    grids, minima, gradients = {}, {}, {}
    for done, name in enumerate(LANDSCAPE_LOSSES, start=1):
        loss = make_loss(name, events, shape, window, **options[name])
        grids[name] = loss_landscape(loss, grid, grid)
        minima[name] = strict_local_minima(grids[name])
        gradients[name] = np.array([[loss(np.array([u, v]))[1] for u in arrows] for v in arrows])
        if progress is not None:
            progress(done, total, f"{name} landscape")
    iwe = {key: image_of_warped_events(events, shape, flow, t_ref=window.t0, dt=window.dt, t_start=window.start,
                                       t_end=window.end) for key, flow in (("truth", truth), ("wrong", wrong))}
    if progress is not None:
        progress(total - 1, total, "images of warped events")
    surface, shifted = (s.values[0] for s in surface_pair(events, shape, window, variant))
    if progress is not None:
        progress(total, total, "time surfaces")
    return Landscapes(case.scene, window, variant, grid, grid.copy(), grids, truth, wrong, minima, arrows,
                      arrows.copy(), gradients, iwe["truth"], iwe["wrong"], surface, shifted,
                      _shifted_back(shifted, truth))


_TITLES = {"variance": "variance (contrast maximisation)", "surface_matching": "surface matching"}


def _landscape_panel(ax: Any, result: Landscapes, name: str, figure: Any) -> None:
    step = result.u[1] - result.u[0]
    extent = (result.u[0] - step / 2, result.u[-1] + step / 2, result.v[0] - step / 2, result.v[-1] + step / 2)
    shown = normalised(result.grids[name])
    image = ax.imshow(shown, origin="lower", extent=extent, cmap="viridis", vmin=0, vmax=1, interpolation="nearest")
    ax.contour(result.u, result.v, shown, levels=(0.05, 0.1, 0.2, 0.4, 0.6, 0.8), colors="white", linewidths=0.5,
               alpha=0.6)
    direction = -result.gradients[name]
    length = np.hypot(direction[..., 0], direction[..., 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = np.where(length[..., None] > 0, direction / length[..., None], np.nan)
    spacing = result.arrow_u[1] - result.arrow_u[0] if len(result.arrow_u) > 1 else step
    au, av = np.meshgrid(result.arrow_u, result.arrow_v)
    ax.quiver(au, av, unit[..., 0], unit[..., 1], angles="xy", scale_units="xy", scale=1 / (0.7 * spacing),
              color="white", width=0.003, alpha=0.8)
    best = result.argmin(name)
    ax.plot(*result.truth, marker="+", color="red", markersize=16, markeredgewidth=2.5, linestyle="none",
            label=f"true flow ({result.truth[0]:.2f}, {result.truth[1]:.2f})")
    ax.plot(*best, marker="o", markerfacecolor="none", color="orange", markersize=12, markeredgewidth=2,
            linestyle="none", label=f"grid minimum ({best[0]:.2f}, {best[1]:.2f})")
    ax.plot(*result.wrong_flow, marker="x", color="magenta", markersize=10, markeredgewidth=2, linestyle="none",
            label="wrong flow of the insets")
    ax.set_title(f"{_TITLES[name]}: {result.local_minima[name]} strict local minim"
                 f"{'um' if result.local_minima[name] == 1 else 'a'}", fontsize=11)
    ax.set_xlabel("u [px per dt] (right)")
    ax.set_ylabel("v [px per dt] (down in the image)")
    ax.legend(loc="upper left", fontsize=8, framealpha=0.8)
    figure.colorbar(image, ax=ax, fraction=0.046, pad=0.03, label="loss, min-max normalised")


def landscape_figure(result: Landscapes) -> Any:
    """The figure: both normalised landscapes side by side, the five insets below.

    Each landscape panel marks the true flow (red +), the grid minimum (orange circle, the
    line labelled ``"grid minimum ..."``, at :meth:`Landscapes.argmin`) and the wrong flow
    (magenta x), with white arrows of unit length along minus the gradient and contours
    of the normalised loss at 0.05, 0.1, 0.2, 0.4, 0.6 and 0.8.

    Returns
    -------
    matplotlib.figure.Figure
        On an Agg canvas (no display needed).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(16, 10.5), layout="constrained")
    FigureCanvasAgg(figure)
    top, bottom = figure.subfigures(2, 1, height_ratios=(1.7, 1))
    for ax, name in zip(top.subplots(1, 2), LANDSCAPE_LOSSES):
        _landscape_panel(ax, result, name, top)
    w = result.window
    top.suptitle(f"scene {result.scene}: t0 = {w.t0 * 1e3:g} ms, tau = {w.tau * 1e3:g} ms, dt = {w.dt * 1e3:g} ms; "
                 f"surface variant {result.variant}; arrows: direction of minus the exact gradient", fontsize=12)
    insets = bottom.subplots(1, 5)
    vmax = max(float(result.iwe_truth.max()), 1e-12)
    for ax, image, flow, label in ((insets[0], result.iwe_truth, result.truth, "IWE at the true flow"),
                                   (insets[1], result.iwe_wrong, result.wrong_flow, "IWE at the wrong flow")):
        ax.imshow(image, cmap="gray_r", vmin=0, vmax=vmax, interpolation="nearest")
        ax.set_title(f"{label}\n({flow[0]:.2f}, {flow[1]:.2f}) px per dt", fontsize=10)
    from matplotlib import colormaps

    cmap = colormaps["magma"].with_extremes(bad=(0.6, 0.6, 0.6))
    shown = None
    for ax, image, label in ((insets[2], result.surface, "S+ at t0 (ON)"),
                             (insets[3], result.shifted, "S'+ at t0 + dt (ON)"),
                             (insets[4], result.shifted_back, "S'+(x + u_true): should equal S+")):
        shown = ax.imshow(image * 1e3, cmap=cmap, vmin=-w.tau * 1e3, vmax=0, interpolation="nearest")
        ax.set_title(label, fontsize=10)
    for ax in insets:
        ax.set_xticks([])
        ax.set_yticks([])
    bottom.colorbar(shown, ax=list(insets[2:]), fraction=0.02, pad=0.01,
                    label="latest event time - reference [ms] (grey: undefined)")
    return figure


def _npz_members(result: Landscapes) -> dict[str, np.ndarray]:
    w = result.window
    members = {"scene": np.str_(result.scene), "variant": np.str_(result.variant), "t0": np.float64(w.t0),
               "tau": np.float64(w.tau), "dt": np.float64(w.dt), "u": result.u, "v": result.v,
               "truth": result.truth, "wrong_flow": result.wrong_flow, "arrow_u": result.arrow_u,
               "arrow_v": result.arrow_v}
    for name in LANDSCAPE_LOSSES:
        members[name] = result.grids[name]
        members[f"argmin_{name}"] = result.argmin(name)
        members[f"local_minima_{name}"] = np.int64(result.local_minima[name])
        members[f"gradient_{name}"] = result.gradients[name]
    return members


def write_landscape(result: Landscapes, png: str | os.PathLike, npz: str | os.PathLike) -> tuple[Path, Path]:
    """Write :func:`landscape_figure` to ``png`` and the grids (:data:`NPZ_KEYS`) to ``npz``, each atomically.

    Check both paths first with :func:`tsmsim.io.check_output`; existing files are replaced.

    Returns
    -------
    (pathlib.Path, pathlib.Path)
        The PNG and the ``.npz`` written.

    Raises
    ------
    OutputError
        A folder that does not exist, or a write the operating system refuses (nothing left behind).
    """
    figure, archive = io.BytesIO(), io.BytesIO()
    landscape_figure(result).savefig(figure, format="png", dpi=100)
    np.savez_compressed(archive, **_npz_members(result))
    return write_atomically(Path(png), figure.getvalue()), write_atomically(Path(npz), archive.getvalue())
