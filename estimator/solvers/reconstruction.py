"""Reconstruction: joint log intensity and flow over a window of time slices (Bardow et al., CVPR 2016).

Bardow, Davison and Leutenegger, "Simultaneous Optical Flow and Intensity
Estimation from an Event Camera", CVPR 2016, estimate log intensity and flow
together over a sliding window of time slices by minimising a variational
energy with a primal-dual method. There is no faithful public code; this is
a reconstruction from the paper's description, written out with its
confidence in docs/method.md ("Reconstruction").

Unknowns of a window of ``K`` slices of length ``s`` (default ``s = dt``) ending at
``t0 + dt``: log intensities ``L[k]`` (K+1, H, W) at the slice boundaries
``t_k = t0 + dt - (K - k) s`` and flows ``u[k]`` (K, H, W, 2) during slice ``k``, px per
slice. The energy is

    E(L, u) = lambda_flow_tv      sum_k TV_eps_u(u[k])              (anisotropic, Huber eps_flow)
            + lambda_intensity_tv sum_k TV_eps_L(L[k])              (anisotropic, Huber eps_intensity)
            + lambda_flow_time    sum_k |u[k+1] - u[k]|_1
            + lambda_events       sum_k dz(L[k+1] - L[k] - C n[k]; w[k])
            + lambda_intensity_time sum_k |L[k+1] - L[k]|_1
            + lambda_bc           sum_k |L[k+1](x + u[k](x)) - L[k](x)|_1

with ``n[k]`` the signed event count of slice ``k`` at each pixel, ``C`` the
contrast threshold, ``dz(d; w) = max(0, |d| - w)`` a dead zone of half width
``w[k] = 0`` where the pixel fired in slice ``k`` and ``w[k] = C`` where it did not
(no event means a change smaller than the threshold), and the intensity
sampled bilinearly (point clamped to the image). Outer warps linearise the
brightness-constancy term in the flow about the current estimate ``u0``
(exact in ``L``): ``L[k+1](x + u0) + grad L0[k+1](x + u0) . (u - u0) - L[k](x)``,
which makes each warp's problem convex. Each warp solves it, plus the
anchor ``mu / 2 |x - x0|^2`` to its linearisation point (a proximal-point
step that keeps the linearisation honest and makes the primal-dual gap
finite), by preconditioned primal-dual iterations (Chambolle and Pock 2011
with the diagonal steps of Pock and Chambolle, ICCV 2011, alpha = 1) over all
slices jointly. The warp's step ``x0 -> x0 + a (x* - x0)`` takes the largest
``a`` of 1, 1/2, 1/4, 1/8 that does not raise ``E``, and none if all do, so the
energy never rises over a warp. Coarse to fine over ``n_levels`` levels of half
size (:func:`_pyramid`): the linearisation holds for about one px per slice, the
pyramid carries faster motion (the catalogue's rectangle at 2.2 px per dt: AEE 1.33
px per dt on one level, 0.17 on three). The problem is solved on the bounding box
of the slices' events (:data:`REGION_MARGIN`).

Cost: the kernels (:mod:`estimator.solvers._reconstruction_kernels`) are serial
and memory-bound, some 45 ns per pixel, slice and iteration on the 2-core machine
this was written on: a 346 x 260 window of the default 11 slices takes about 25 s
of CPU over its three levels (400 iterations each), 32 slices about three times that.

Output: the flow of the last slice (ending at ``t0 + dt``) times ``dt / s``, px
per dt, and the log intensity ``L[K]`` at ``t0 + dt``, defined up to a per-pixel
offset that events cannot see (the solver picks it by the intensity TV).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from estimator.representation import as_shape, select_window
from estimator.solvers import _reconstruction_kernels as kern
from estimator.solvers.dense_surface_matching import DenseResult
from estimator.solvers.tv import masked_downsample, pyramid_shapes, upsample_flow
from estimator.window import Window, require_window

__all__ = [
    "DEFAULT_CONTRAST",
    "ReconstructionParams",
    "ReconstructionResult",
    "ReconstructionState",
    "energy",
    "reconstruction_flow",
    "reconstruction_start",
]

DEFAULT_CONTRAST = 0.2
"""Contrast threshold ``C`` of the event term, log units: the simulator's default sensor's."""

MIN_EVENTS = 2
"""Fewest events in the window for an estimate: with fewer the flow is zero."""

REGION_MARGIN = 4
"""The problem is solved on the bounding box of the slices' events grown by this many px (clipped to the
image); outside it the flow is zero and the intensity NaN (no event ever says anything there)."""

PYRAMID_SCALE = 0.5
"""Size ratio between pyramid levels."""

LINE_SEARCH_STEPS = (1.0, 0.5, 0.25, 0.125)
"""Fractions of a warp's step tried in order; the first that does not raise the energy is taken."""


def _positive(name: str, value: Any, *, allow_zero: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"ReconstructionParams {name} must be a number, got {type(value).__name__} {value!r}")
    value = float(value)
    if not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"ReconstructionParams {name} must be finite and {bound}, got {value!r}")
    return value


def _count(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"ReconstructionParams {name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class ReconstructionParams:
    """Parameters of :func:`reconstruction_flow` (see the module docstring for the energy).

    Attributes
    ----------
    n_slices : int or None
        Slices ``K`` of the window, ``>= 2``. None (default): ``round((tau + dt) / s)``,
        so that the window holds the same events ``(t0 - tau, t0 + dt]`` as the other
        methods (11 slices at the paper's tau = 50 ms, dt = 5 ms).
    slices_per_dt : int
        Slices per ``dt``, ``>= 1`` (default 1: slices of length ``dt``).
    contrast : float
        Contrast threshold ``C``, log units, ``> 0``.
    lambda_events, lambda_bc, lambda_flow_tv, lambda_intensity_tv, lambda_flow_time, lambda_intensity_time : float
        Weights of the terms, ``>= 0`` (``lambda_events`` and ``lambda_bc`` ``> 0``).
    eps_flow, eps_intensity : float
        Huber widths of the two TV terms, ``>= 0`` (0: plain L1), px per slice and log units.
    n_warps : int
        Outer warps (re-linearisations of brightness constancy), ``>= 1``.
    n_iterations : int
        Primal-dual iterations per warp, ``>= 1``.
    anchor : float
        ``mu`` of the proximal anchor of each warp, ``> 0``.
    n_levels : int
        Pyramid levels, ``>= 1`` (scale :data:`PYRAMID_SCALE`; levels below 16 px are not built):
        each level runs ``n_warps`` warps; a warm start solves the finest level only.
    """

    n_slices: int | None = None
    slices_per_dt: int = 1
    contrast: float = DEFAULT_CONTRAST
    lambda_events: float = 5.0
    lambda_bc: float = 1.0
    lambda_flow_tv: float = 0.02
    lambda_intensity_tv: float = 0.05
    lambda_flow_time: float = 0.02
    lambda_intensity_time: float = 0.0
    eps_flow: float = 0.0
    eps_intensity: float = 0.01
    n_warps: int = 10
    n_iterations: int = 40
    anchor: float = 0.001
    n_levels: int = 3

    def __post_init__(self) -> None:
        if self.n_slices is not None:
            _count("n_slices", self.n_slices, 2)
        _count("slices_per_dt", self.slices_per_dt, 1)
        _count("n_warps", self.n_warps, 1)
        _count("n_levels", self.n_levels, 1)
        _count("n_iterations", self.n_iterations, 1)
        for name in ("contrast", "lambda_events", "lambda_bc", "anchor"):
            _positive(name, getattr(self, name))
        for name in ("lambda_flow_tv", "lambda_intensity_tv", "lambda_flow_time", "lambda_intensity_time",
                     "eps_flow", "eps_intensity"):
            _positive(name, getattr(self, name), allow_zero=True)

    def weights(self) -> np.ndarray:
        """The weight vector of the kernels (see :func:`estimator.solvers._reconstruction_kernels.iterate`)."""
        return np.array([self.lambda_flow_tv, self.eps_flow, self.lambda_intensity_tv, self.eps_intensity,
                         self.lambda_flow_time, self.lambda_events, self.lambda_intensity_time, self.lambda_bc])


def _slicing(window: Window, params: ReconstructionParams) -> tuple[int, float, float]:
    """``(K, s, t_start)``: slice count, slice length and window start, seconds."""
    if params.n_slices is None:
        span = window.end - window.start
        k = max(2, round(span * params.slices_per_dt / window.dt))
        return k, span / k, window.start
    s = window.dt / params.slices_per_dt
    return params.n_slices, s, window.end - params.n_slices * s


def reconstruction_start(window: Window, params: ReconstructionParams | None = None) -> float:
    """Start of the slices of ``window``, s: events of ``(start, window.end]`` are used."""
    return _slicing(require_window(window), params or ReconstructionParams())[2]


@dataclass(frozen=True, eq=False)
class ReconstructionState:
    """The unknowns of one window, for a warm start of the next (see :func:`reconstruction_flow`).

    Attributes
    ----------
    t_end : float
        End of the window, s.
    slice_length : float
        Slice length, s.
    intensity : (K+1, H, W) float64
        Log intensity at the slice boundaries.
    flow : (K, H, W, 2) float64
        Flow of each slice, px per slice.
    """

    t_end: float
    slice_length: float
    intensity: np.ndarray
    flow: np.ndarray


@dataclass
class ReconstructionResult(DenseResult):
    """A :class:`~estimator.solvers.DenseResult` with the log intensity and the state of the window.

    Attributes
    ----------
    intensity : (H, W) float32 or None
        Log intensity at ``t0 + dt`` (up to a per-pixel offset events cannot see); NaN outside
        the region solved (:data:`REGION_MARGIN`).
    state : ReconstructionState or None
        All slices' unknowns, to warm-start the next window.
    """

    intensity: np.ndarray | None = None
    state: ReconstructionState | None = None


@dataclass
class _Problem:
    """The fixed data of one window: event sums, dead zones and the weights."""

    signed: np.ndarray
    centre: np.ndarray
    width: np.ndarray
    params: ReconstructionParams
    lin: dict[str, np.ndarray] = field(default_factory=dict)


def _problem(ev, shape, k, s, t_start, params) -> _Problem:
    h, w = shape
    signed = np.zeros((k, h, w))
    count = np.zeros((k, h, w))
    kern.bin_events(ev.x.astype(np.int64), ev.y.astype(np.int64), ev.t.astype(np.float64), ev.p.astype(np.int64),
                    float(t_start), float(s), k, h, w, signed, count)
    centre = params.contrast * signed
    width = np.where(count > 0, 0.0, params.contrast)
    return _Problem(signed, centre, width, params)


def _linearise(prob: _Problem, L: np.ndarray, u: np.ndarray) -> None:
    k, h, w, _ = u.shape
    lin = {name: np.empty((k, h, w), np.int64) for name in ("bi", "bj")}
    lin.update({name: np.empty((k, h, w)) for name in ("bfx", "bfy", "gx", "gy")})
    kern.bilinear_setup(u, lin["bi"], lin["bj"], lin["bfx"], lin["bfy"])
    kern.sampled_gradient(L, lin["bi"], lin["bj"], lin["bfx"], lin["bfy"], lin["gx"], lin["gy"])
    # Where the sample point is clamped to the border the energy does not depend on that flow component:
    # a gradient there would let the flow run off (measured: 27 px per dt in brick's last column).
    qx = np.arange(w)[None, None, :] + u[..., 0]
    qy = np.arange(h)[None, :, None] + u[..., 1]
    lin["gx"][(qx < 0) | (qx > w - 1)] = 0.0
    lin["gy"][(qy < 0) | (qy > h - 1)] = 0.0
    lin["offset"] = -(lin["gx"] * u[..., 0] + lin["gy"] * u[..., 1])
    lin["bc_sigma"] = prob.params.lambda_bc / (2.0 + np.abs(lin["gx"]) + np.abs(lin["gy"]))
    col_l = np.empty((k + 1, h, w))
    col_u = np.empty((k, h, w, 2))
    kern.column_sums(h, w, k, lin["bi"], lin["bj"], lin["bfx"], lin["bfy"], lin["gx"], lin["gy"],
                     prob.params.weights(), col_l, col_u)
    lin["tau_l"] = 1.0 / np.maximum(col_l, 1e-12)
    lin["tau_u"] = 1.0 / np.maximum(col_u, 1e-12)
    prob.lin = lin


def energy(prob: _Problem, L: np.ndarray, u: np.ndarray) -> float:
    """The model energy ``E(L, u)`` of the module docstring (brightness constancy warped exactly)."""
    p = prob.params
    terms = np.empty(6)
    kern.energy_terms(L, u, prob.centre, prob.width, p.eps_flow, p.eps_intensity, terms)
    weights = np.array([p.lambda_flow_tv, p.lambda_intensity_tv, p.lambda_flow_time, p.lambda_events,
                        p.lambda_intensity_time, p.lambda_bc])
    return float(weights @ terms)


class _Duals:
    def __init__(self, k: int, h: int, w: int) -> None:
        self.pu = np.zeros((k, h, w, 2, 2))
        self.pl = np.zeros((k + 1, h, w, 2))
        self.qu = np.zeros((max(k - 1, 0), h, w, 2))
        self.qe = np.zeros((k, h, w))
        self.ql = np.zeros((k, h, w))
        self.r = np.zeros((k, h, w))

    def arrays(self):
        return self.pu, self.pl, self.qu, self.qe, self.ql, self.r


def _rows(k, h, w):
    return (np.empty((k, h, w, 2, 2)), np.empty((k + 1, h, w, 2)), np.empty((max(k - 1, 0), h, w, 2)),
            np.empty((k, h, w)), np.empty((k, h, w)))


def _huber_sum(v: np.ndarray, eps: float) -> float:
    """Sum of :func:`~estimator.solvers._reconstruction_kernels.huber` over ``v``, vectorised."""
    a = np.abs(v)
    if eps <= 0.0:
        return float(a.sum())
    return float(np.where(a <= eps, a * a / (2.0 * eps), a - 0.5 * eps).sum())


def linearised_gap(prob: _Problem, L, u, L_ref, u_ref, duals: _Duals) -> tuple[float, float]:
    """Primal and dual objectives of the current warp's convex problem at ``(L, u)`` and the duals.

    Returns ``(primal, dual)``; their difference is the primal-dual gap (``>= 0``).
    """
    p, lin = prob.params, prob.lin
    k, h, w, _ = u.shape
    du, dl, tu, tl, bc = _rows(k, h, w)
    kern.apply_a(L, u, lin["bi"], lin["bj"], lin["bfx"], lin["bfy"], lin["gx"], lin["gy"], du, dl, tu, tl, bc)
    primal = (p.lambda_flow_tv * _huber_sum(du, p.eps_flow) + p.lambda_intensity_tv * _huber_sum(dl, p.eps_intensity)
              + p.lambda_flow_time * np.abs(tu).sum()
              + p.lambda_events * np.maximum(0.0, np.abs(tl - prob.centre) - prob.width).sum()
              + p.lambda_intensity_time * np.abs(tl).sum() + p.lambda_bc * np.abs(bc + lin["offset"]).sum()
              + 0.5 * p.anchor * (((L - L_ref) ** 2).sum() + ((u - u_ref) ** 2).sum()))
    pu, pl, qu, qe, ql, r = duals.arrays()
    conj = (p.eps_flow / (2 * p.lambda_flow_tv) * (pu ** 2).sum() if p.lambda_flow_tv > 0 else 0.0)
    conj += p.eps_intensity / (2 * p.lambda_intensity_tv) * (pl ** 2).sum() if p.lambda_intensity_tv > 0 else 0.0
    conj += (prob.centre * qe).sum() + (prob.width * np.abs(qe)).sum() - (lin["offset"] * r).sum()
    at_l = np.empty((k + 1, h, w))
    at_u = np.empty((k, h, w, 2))
    kern.apply_at(pu, pl, qu, qe, ql, r, lin["bi"], lin["bj"], lin["bfx"], lin["bfy"], lin["gx"], lin["gy"],
                  at_l, at_u)
    f_conj = -((at_l * L_ref).sum() + (at_u * u_ref).sum()) + ((at_l ** 2).sum() + (at_u ** 2).sum()) / (2 * p.anchor)
    return float(primal), float(-conj - f_conj)


def _initial(prob: _Problem, k: int, h: int, w: int, s: float, t_end: float, state: ReconstructionState | None):
    """Start: integrated events and zero flow, or the previous window's slices shifted."""
    L = np.zeros((k + 1, h, w))
    L[1:] = np.cumsum(prob.centre, axis=0)
    u = np.zeros((k, h, w, 2))
    if state is None or state.intensity.shape[1:] != (h, w) or not math.isclose(state.slice_length, s, rel_tol=1e-9):
        return L, u, False
    shift = round((t_end - state.t_end) / s)
    k_old = state.flow.shape[0]
    if shift < 0 or not math.isclose(t_end - state.t_end, shift * s, rel_tol=0.0, abs_tol=1e-6 * s):
        return L, u, False
    # New boundary j is old boundary j + offset; outside the old window integrate the events.
    offset = shift + k_old - k
    inside = [j for j in range(k + 1) if 0 <= j + offset <= k_old]
    if not inside:
        return L, u, False
    first, last = inside[0], inside[-1]
    old_l = state.intensity[first + offset:last + offset + 1]
    L[first:last + 1] = np.where(np.isfinite(old_l), old_l, L[first:last + 1])
    for j in range(first - 1, -1, -1):
        L[j] = L[j + 1] - prob.centre[j]
    for j in range(last + 1, k + 1):
        L[j] = L[j - 1] + prob.centre[j - 1]
    old = np.clip(np.arange(k) + offset, 0, k_old - 1)
    u[:] = state.flow[old]
    return L, u, True


def _pyramid(prob: _Problem, params: ReconstructionParams) -> list[_Problem]:
    """The problem at each level, finest first: event sums averaged over blocks of ``1 / PYRAMID_SCALE`` px.

    A coarse pixel's log intensity is the mean of its fine pixels', so its change is ``C`` times the mean signed
    count; its dead zone is ``C`` wide where none of its pixels fired, else 0.
    """
    shapes = pyramid_shapes(prob.centre.shape[1:], params.n_levels, PYRAMID_SCALE)
    levels = [prob]
    for _ in shapes[1:]:
        fine = levels[-1]
        centre = masked_downsample(fine.centre, PYRAMID_SCALE)
        fired = masked_downsample((fine.width == 0.0).astype(np.float64), PYRAMID_SCALE) > 0
        levels.append(_Problem(centre / params.contrast, centre, np.where(fired, 0.0, params.contrast), params))
    return levels


def _upsample(fine: _Problem, L: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Carry a coarse solution to the finer level: flow bilinearly (in fine px), the first image bilinearly,
    and the later images from it by the fine level's events."""
    k, h, w = fine.centre.shape
    u_fine = np.stack([upsample_flow(u[i], (h, w), PYRAMID_SCALE) for i in range(k)])
    first = upsample_flow(np.stack([L[0], L[0]], axis=-1), (h, w), PYRAMID_SCALE)[..., 0] * PYRAMID_SCALE
    L_fine = np.empty((k + 1, h, w))
    L_fine[0] = first
    L_fine[1:] = first + np.cumsum(fine.centre, axis=0)
    return L_fine, u_fine


def _solve(prob: _Problem, L: np.ndarray, u: np.ndarray, track_gap: int):
    """The outer warps of one level from ``(L, u)``: returns ``L, u, energies, steps, gaps, kernel CPU seconds``."""
    params = prob.params
    k, h, w, _ = u.shape
    duals = _Duals(k, h, w)
    rows = _rows(k, h, w)
    at_l, at_u = np.empty((k + 1, h, w)), np.empty((k, h, w, 2))
    weights = params.weights()
    energies = [energy(prob, L, u)]
    steps, gaps = [], []
    iter_s = 0.0
    for _ in range(params.n_warps):
        _linearise(prob, L, u)
        lin = prob.lin
        L_ref, u_ref = L.copy(), u.copy()
        L_new, u_new = L.copy(), u.copy()
        L_bar, u_bar = L.copy(), u.copy()
        chunk = track_gap if track_gap > 0 else params.n_iterations
        done, warp_gaps = 0, []
        while done < params.n_iterations:
            n = min(chunk, params.n_iterations - done)
            t_it = time.process_time()
            kern.iterate(L_new, u_new, L_bar, u_bar, L_ref, u_ref, *duals.arrays(), *rows, at_l, at_u,
                         lin["bi"], lin["bj"], lin["bfx"], lin["bfy"], lin["gx"], lin["gy"], lin["offset"],
                         lin["bc_sigma"], lin["tau_l"], lin["tau_u"], prob.centre, prob.width, weights,
                         params.anchor, n)
            iter_s += time.process_time() - t_it
            done += n
            if track_gap > 0:
                primal, dual = linearised_gap(prob, L_new, u_new, L_ref, u_ref, duals)
                warp_gaps.append(primal - dual)
        gaps.append(warp_gaps)
        taken = 0.0
        for a in LINE_SEARCH_STEPS:
            L_try = L_ref + a * (L_new - L_ref)
            u_try = u_ref + a * (u_new - u_ref)
            if energy(prob, L_try, u_try) <= energies[-1]:
                L, u, taken = L_try, u_try, a
                break
        energies.append(energy(prob, L, u))
        steps.append(taken)
    return L, u, energies, steps, gaps, iter_s


def reconstruction_flow(
    events: Any, shape: tuple[int, int], window: Window, params: ReconstructionParams | None = None, *,
    state: ReconstructionState | None = None, track_gap: int = 0,
) -> ReconstructionResult:
    """Flow in px per ``dt`` at ``window.t0`` and log intensity at ``t0 + dt`` by the Reconstruction method.

    Parameters
    ----------
    events : object with ``x, y, t, p`` or tuple
        Events in any order; those of ``(start, window.end]`` are used, ``start``
        the slices' start (:func:`reconstruction_start`; ``window.start`` by default).
    shape : (H, W)
        Sensor size.
    window : Window
        Reference time, window and shift, s.
    params : ReconstructionParams, optional
        Solver parameters (default ``ReconstructionParams()``).
    state : ReconstructionState, optional
        The previous window's :attr:`ReconstructionResult.state`: a warm start when the
        window slid by a whole number of slices of the same length (otherwise ignored).
    track_gap : int
        If ``> 0``, record the primal-dual gap of each warp every ``track_gap``
        iterations in ``info["gaps"]`` (slow; for tests).

    Returns
    -------
    ReconstructionResult
        ``flow`` (H, W, 2) px per dt of the last slice; ``data_mask``: pixels with an
        event in the slices; ``intensity`` (H, W) float32; ``state``; ``info``:
        ``n_slices``, ``slice_length``, ``n_slice_events``, ``energies`` (before the first warp and after each),
        ``steps`` (line-search fraction of each warp; both of the finest level),
        ``level_energies`` and ``level_shapes`` (finest last and first), ``total_iterations``,
        ``warm_start``, ``total_s`` (wall), ``kernel_cpu_s`` and ``iteration_cpu_s`` (CPU
        seconds of one iteration per level, finest first) and, with ``track_gap``, ``gaps``.

    Raises
    ------
    TypeError
        If ``window`` is not a Window or ``params`` not a ReconstructionParams.
    ValueError
        For a bad shape.
    """
    h, w = as_shape(shape)
    window = require_window(window)
    params = ReconstructionParams() if params is None else params
    if not isinstance(params, ReconstructionParams):
        raise TypeError(f"params must be a ReconstructionParams, got {type(params).__name__}")
    if h < 2 or w < 2:
        raise ValueError(f"reconstruction needs an image of at least 2 x 2 px, got shape {(h, w)}")
    start = time.perf_counter()
    k, s, t_start = _slicing(window, params)
    ev = select_window(events, (h, w), t_start=t_start, t_end=window.end)
    info: dict[str, Any] = {"n_slices": k, "slice_length": s, "n_slice_events": int(ev.t.shape[0])}
    if ev.t.shape[0] < MIN_EVENTS:
        info.update(total_iterations=0, energies=[], steps=[], warm_start=False, total_s=time.perf_counter() - start)
        return ReconstructionResult(flow=np.zeros((h, w, 2)), data_mask=np.zeros((h, w), bool), info=info,
                                    intensity=np.zeros((h, w), np.float32), state=None)
    y0, y1 = max(int(ev.y.min()) - REGION_MARGIN, 0), min(int(ev.y.max()) + REGION_MARGIN + 1, h)
    x0, x1 = max(int(ev.x.min()) - REGION_MARGIN, 0), min(int(ev.x.max()) + REGION_MARGIN + 1, w)
    y0, x0 = min(y0, h - 2), min(x0, w - 2)
    y1, x1 = max(y1, y0 + 2), max(x1, x0 + 2)
    full = (h, w)
    info["region"] = [[y0, y1], [x0, x1]]
    if state is not None and state.flow.shape[1:3] == full:
        state = ReconstructionState(state.t_end, state.slice_length, state.intensity[:, y0:y1, x0:x1],
                                    state.flow[:, y0:y1, x0:x1])
    ev = type(ev)(ev.x - x0, ev.y - y0, ev.t, ev.p)
    h, w = y1 - y0, x1 - x0
    prob = _problem(ev, (h, w), k, s, t_start, params)
    L, u, warm = _initial(prob, k, h, w, s, window.end, state)
    levels = [prob] if warm else _pyramid(prob, params)
    level_energies, level_seconds, n_iterations, iter_s = [], [], 0, 0.0
    for index in range(len(levels) - 1, -1, -1):
        level = levels[index]
        if index == len(levels) - 1 and not warm:
            lk, lh, lw = level.centre.shape
            L = np.zeros((lk + 1, lh, lw))
            L[1:] = np.cumsum(level.centre, axis=0)
            u = np.zeros((lk, lh, lw, 2))
        elif not warm:
            L, u = _upsample(level, L, u)
        L, u, energies, steps, gaps, seconds = _solve(level, L, u, track_gap)
        level_energies.append(energies)
        level_seconds.append(seconds / (params.n_warps * params.n_iterations))
        n_iterations += params.n_warps * params.n_iterations
        iter_s += seconds
    ratio = window.dt / s
    flow = np.zeros(full + (2,))
    flow[y0:y1, x0:x1] = u[-1] * ratio
    data_mask = np.zeros(full, bool)
    data_mask[y0:y1, x0:x1] = np.any(prob.width == 0.0, axis=0)
    intensity = np.full(full, np.nan, np.float32)
    intensity[y0:y1, x0:x1] = L[-1]
    full_l = np.full((k + 1,) + full, np.nan)
    full_l[:, y0:y1, x0:x1] = L
    full_u = np.zeros((k,) + full + (2,))
    full_u[:, y0:y1, x0:x1] = u
    info.update(energies=energies, steps=steps, level_energies=level_energies,
                level_shapes=[list(level.centre.shape[1:]) for level in levels], total_iterations=n_iterations,
                warm_start=warm, iteration_cpu_s=level_seconds[::-1], kernel_cpu_s=iter_s,
                total_s=time.perf_counter() - start)
    if track_gap > 0:
        info["gaps"] = gaps
    return ReconstructionResult(flow=flow, data_mask=data_mask, info=info, intensity=intensity,
                                state=ReconstructionState(window.end, s, full_l, full_u))
