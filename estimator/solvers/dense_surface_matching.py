"""Dense optical flow by time-surface matching with TV regularisation (TV-L1).

Minimises, over a per-pixel flow ``u`` (H, W, 2) in pixels per ``dt``,

    E(u) = sum_p sum_x |S'_p(x + u(x)) - S_p(x)| + lambda_tv * TV_1(u),

where ``S_p`` is the time surface of polarity ``p`` at ``t0`` (events of
``(t0 - tau, t0]``) and ``S'_p`` the one at ``t0 + dt`` (events of
``(t0 + dt - tau, t0 + dt]``), for a :class:`~estimator.window.Window`
``(t0, tau, dt)`` (Nagata, Sekikawa and Aoki, Sensors 21(4):1150,
2021), read by the time-surface variant ``params.variant``
(:data:`~estimator.representation.SURFACE_VARIANTS`: what an undefined pixel
holds, smoothing) and expressed in units of ``dt`` (whatever the variant's
own unit) so that ``lambda_tv`` weighs one pixel of flow difference against
one ``dt`` of time-surface mismatch. ``TV_1`` is the anisotropic total variation
:func:`estimator.solvers.tv.anisotropic_tv_norm`, a sum over the edges
between neighbouring pixels: unlike the isotropic norm of forward
differences it is the same for a mirrored or rotated field.

The scheme is the primal-dual TV-L1 of Zach, Pock and Bischof ("A duality
based approach for realtime TV-L1 optical flow", DAGM 2007) in the
Chambolle-Pock form (see :mod:`estimator.solvers.tv`):

* the problem is solved on the *region* of the window's events: their
  bounding box grown by the variant's smoothing radius plus one pixel,
  rounded out to multiples of the coarsest pyramid step
  (:func:`coarsest_step`, counted from the image origin) and clipped to the
  image. Outside it no pixel has a data term that depends on the flow, and
  the flow is continued from the region's border (nearest pixel). So the
  result depends on where the events are, not on how much empty frame
  surrounds them: moving the events by a multiple of the coarsest step
  moves the flow with them, bit for bit, as long as the region stays inside
  the image;
* coarse to fine over a pyramid of time surfaces: each finer level is
  blurred by a Gaussian of ``pyramid_sigma / pyramid_scale`` fine px, then
  downsampled by the mean of its defined values
  (:func:`~estimator.solvers.tv.smoothed_downsample`; without the blur a
  texture finer than a coarse pixel folds into a false slow pattern and
  sends the flow far off: bars of 8 px period at 0.4 rad moving 2.5 px per
  dt came out at 5.2 px per dt with 3 levels), starting from zero flow at
  the coarsest level; the flow is carried down by
  :func:`~estimator.solvers.tv.upsample_flow`. Masked variants
  (``undefined="masked"``) are downsampled by block means alone, as before:
  blurred over their defined pixels only, the times of different edges mix
  across the gaps, and on the catalogue's checkerboard (moving along x, so
  ``v`` is seen only where the masks end) ``v`` drifted by 0.66 px per dt;
* at each level, ``n_warps`` times: linearise ``S'_p`` around the current
  flow ``u0``, ``rho_p(u) = S'_p(x + u0) + grad S'_p(x + u0) . (u - u0) - S_p(x)``
  (bilinear samples of ``S'_p`` and of its central-difference gradient);
* then ``n_iterations`` (more at coarser levels, see
  :data:`DEFAULT_COARSE_ITERATION_FACTOR`) primal-dual steps: dual ascent on
  ``grad u_bar`` clipped to the box ``[-lambda_tv, lambda_tv]``, primal step
  ``w = u + tau_primal div p`` followed by the exact proximal map of
  ``sum_p |rho_p(u)|``, over-relaxation by ``theta``. The steps are not
  equal: ``tau_primal / sigma_dual`` = :data:`DEFAULT_STEP_RATIO` (0.1 and
  1.25), the ratio that Chambolle and Pock's bound asks for, the primal's
  distance to go (a fraction of a pixel per level) over the dual's (of the
  order of ``lambda_tv``). With equal steps and so few iterations, each
  level's first iterations, before the dual had grown, sent every pixel
  towards its own data minimum and the TV this added was never undone: on
  photos moving 0.3 px per dt the solution's objective exceeded the zero
  field's and the final check returned zero. The coarsest level, which starts
  from zero flow with the whole flow to go, keeps equal steps (the same
  product): with the small primal step a single-level solve could not travel
  the 2.5 px per dt of a fine grating in its iterations (error 1.66 px per dt
  across the stripes, the bound 0.3);
* finally the objective ``E`` at full resolution, its data energy
  ``sum_p sum_x |S'_p(x + u(x)) - S_p(x)|`` not linearised, of the result is
  compared with that of the zero field and of the coarse start (the flow the
  finest level started from), and the least of the three is returned, in
  this order on ties; ``info["selected"]`` says which (``"solution"``,
  ``"coarse_start"``, ``"zero"``), ``info["data_energy"]`` and
  ``info["objective"]`` give the three values. The whole objective, not the
  data energy alone: on sparse windows of smooth photographs (a few hundred
  events) the solution overfits, with a data energy below the zero field's
  and the truth's and an AEE twice the zero field's; its TV gives it away.

Data terms follow the variant's rule for undefined pixels (as the loss,
:mod:`estimator.losses.surface_matching`): with ``undefined="masked"`` the
term of polarity ``p`` at pixel ``x`` needs ``S_p(x)`` defined and the
pixels around ``x + u0`` that the bilinear sample of ``S'_p`` reads with a
nonzero weight all inside the region and defined (unlike the loss, which
asks for all four: at a whole-pixel position, such as the zero start, the
solver then reads the same pixels for a mirrored window; the gradient of
``S'_p`` is a central difference, one-sided where one neighbour is
undefined); with ``undefined="oldest"``
every pixel has both terms and a sample beyond the region reads its nearest
pixel (its gradient across that border is zero). A term takes part in the
proximal step only where its linearisation depends on the flow (``grad
S'_p(x + u0) != 0``); a pixel with neither term takes its flow from its
neighbours through TV alone. Terms are recomputed at every warp, since
``x + u0`` moves.

The proximal map of a sum of *two* absolute linear terms (both polarities)
is not the single-term TV-L1 threshold. It is solved exactly
(:func:`prox_two_abs_linear`): at the minimiser ``u = w - step (s1 a1 + s2 a2)``
with ``s_i`` the sign of ``rho_i`` or anything in [-1, 1] where ``rho_i =
0``; each pattern (both residuals zero: the lines' crossing; one zero: a
projection on its line; none zero: four sign pairs) gives one candidate,
the first that meets this optimality condition is the unique minimiser
(the objective is strictly convex), and under rounding the candidate of
least objective is taken. The crossing is precomputed once per warp.

Symmetries: swapping the polarities or reordering the events gives the same
flow bit for bit; a constant added to every timestamp and to ``t0`` changes
it only through the rounding of the timestamps (times are taken relative to
``t0`` first, see :func:`~estimator.representation.surface_pair`); mirroring
or rotating the events by 90 degrees mirrors or rotates the flow up to
rounding when the image sides are multiples of the coarsest step (otherwise
the last block of each level is partial on one side only).

Kernels are numba loops over rows; the iteration kernels run in parallel
(one band of rows per thread, each row written by one thread only, so the
result does not depend on the thread count) on levels of at least
:data:`~estimator.solvers.tv.PARALLEL_MIN_PIXELS` pixels.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numba
import numpy as np

from estimator.representation import (
    DEFAULT_DENSE_VARIANT,
    SURFACE_VARIANTS,
    SurfaceVariant,
    as_shape,
    available_surface_variants,
    raw_surface_pair,
    read_by_variant,
    select_window,
    surface_variant,
)
from estimator.solvers.tv import (
    GRADIENT_NORM_SQUARED,
    _box_dual_ascent_kernel,
    _divergence_of,
    _use_parallel,
    anisotropic_tv_norm,
    band_count,
    pyramid_shapes,
    smoothed_downsample,
    upsample_flow,
)
from estimator.window import Window, require_window

__all__ = [
    "DEFAULT_LAMBDA_TV",
    "DenseParams",
    "DenseResult",
    "coarsest_step",
    "dense_surface_matching_flow",
    "prox_two_abs_linear",
]

DEFAULT_LAMBDA_TV = 1.5
"""TV weight: a jump of 1 px/dt between neighbours costs as much as 1.5 dt of time-surface mismatch.

On the sharp analytic scenes of tsmsim.testing.analytic every value from 1
to 2 gives AEE below 0.08 px per dt; at 0.5 and below the checkerboard's
jumpy surfaces start to win over the smoothness term and outliers appear."""

DEFAULT_N_WARPS = 4
"""Linearisations per pyramid level."""

DEFAULT_N_ITERATIONS = 10
"""Primal-dual iterations per warp at the finest level.

With 4 warps and :data:`DEFAULT_COARSE_ITERATION_FACTOR` the AEE on the
analytic checkerboards and rectangles is 0.012 to 0.06 px per dt (the worst
on a large untextured rectangle, where TV must fill the aperture); on one
thread of the project's 2-core machine, the 346 x 260 window of
benchmarks/bench_dense.py (a textured rectangle) takes 54 ms with the
``"paper"`` variant and 85 ms with ``"filled_gaussian"``, a frame full of
texture 155 and 188 ms; 3 warps are a quarter faster and about twice as far
off on that rectangle."""

DEFAULT_N_LEVELS = 4
"""Pyramid levels: the coarsest, at 1/8, still sees flows of several px per dt as under one pixel."""

DEFAULT_COARSE_ITERATION_FACTOR = 2.0
"""Each coarser level runs this many times more iterations per warp than the one below it.

TV carries information about one pixel per iteration, and a coarse pixel
covers ``1/scale`` fine ones at ``scale**2`` of the cost, so iterations are
cheapest and carry furthest at the top of the pyramid (at scale 0.5 the
factor 2 doubles the total cost at most)."""

DEFAULT_PYRAMID_SCALE = 0.5
"""Size ratio between consecutive pyramid levels."""

DEFAULT_PYRAMID_SIGMA = 0.5
"""Anti-aliasing blur before each downsampling, in px of the *coarser* level: a Gaussian of
``0.5 / scale`` fine px (1 px at scale 0.5), the ``1 / (2 scale)`` of classical TV-L1 pyramids.

Measured on a grating of 8 px period moving 2.5 px per dt, with 4 levels: block means alone
returned 17.8 px per dt."""

DEFAULT_STEP_RATIO = 0.08
"""``tau_primal / sigma_dual`` of the defaults: the distance the primal has to go over the one the dual has.

Chambolle and Pock's bound on the primal-dual gap after N iterations
(J. Math. Imaging Vis. 40, 2011, Thm. 1) is
``(||u0 - u*||^2 / tau + ||p0 - p*||^2 / sigma) / (2 N)``; for a fixed
``tau sigma ||grad||^2 = 1`` it is least at ``tau / sigma = ||u0 - u*|| / ||p0 - p*||``.
Measured at convergence (4 warps of 300 iterations per level, the catalogue's
rectangle, checkerboard, brick, rotation and objects and the own slow and fast
camera photo, dots, lines and zooming coins, ``filled_gaussian`` and ``paper``,
all four levels): the median of ``||u_end - u_start|| / ||p_end||`` per level
is 0.084 (0.02 to 0.5): each level corrects the flow by a fraction of a pixel
while the dual (started at 0) grows to the order of ``lambda_tv``. Equal steps
(the ratio 1 used before) moved the primal 3.5 times too far per iteration and
the dual 3.5 times too little: in the first iterations of a level, before the
dual had grown, every pixel jumped towards its own data minimum, and the 10
iterations of a warp did not undo the TV this added. On the photos moving
0.3 px per dt the solution's objective was then 1.2 times the zero field's at
every level (data energy 25 % lower, TV 5 600 instead of 0), and the final
check returned the zero field (AEE = the speed)."""

DEFAULT_TAU_PRIMAL = math.sqrt(DEFAULT_STEP_RATIO / GRADIENT_NORM_SQUARED)
"""Primal step, 0.1: with :data:`DEFAULT_SIGMA_DUAL`, ``tau * sigma * 8 = 1``, the largest product that
converges (``||grad||^2 <= 8``; the anisotropic TV has the same operator, only its dual set is a box),
at the ratio :data:`DEFAULT_STEP_RATIO`."""

DEFAULT_SIGMA_DUAL = 1.0 / math.sqrt(DEFAULT_STEP_RATIO * GRADIENT_NORM_SQUARED)
"""Dual step, 1.25 (see :data:`DEFAULT_TAU_PRIMAL`)."""

DEFAULT_STEP = 1.0 / math.sqrt(GRADIENT_NORM_SQUARED)
"""Equal primal and dual steps with ``tau * sigma * 8 = 1`` (the defaults before
:data:`DEFAULT_STEP_RATIO`; kept for comparison)."""

DEFAULT_THETA = 1.0
"""Over-relaxation of the primal-dual scheme (1 is Chambolle-Pock's choice)."""

REGION_MARGIN = 1
"""Pixels added around the events' bounding box, beyond the variant's smoothing radius: the
bilinear samples and central differences of a pixel reach one pixel further."""

MIN_EVENTS = 2
"""Fewest events in the window for a flow estimate: with fewer the flow is zero."""

SELECTION_ORDER = ("solution", "coarse_start", "zero")
"""Candidates of the final check, in the order that wins ties (see the module docstring)."""

TERM_DTYPE = np.float32
"""Storage of the linearised data terms during a warp: they are read at every
iteration, and single precision (relative error 6e-8, far below the error
of the linearisation itself) makes the primal step about a quarter faster."""

_STEP_PRODUCT_TOLERANCE = 1e-9


@dataclass(frozen=True)
class DenseParams:
    """Parameters of :func:`dense_surface_matching_flow`.

    Attributes
    ----------
    lambda_tv : float
        Weight of ``TV(u)``, ``> 0``; see :data:`DEFAULT_LAMBDA_TV` for its unit.
    n_warps : int
        Linearisations per pyramid level, ``>= 1``.
    n_iterations : int
        Primal-dual iterations per warp, ``>= 1``.
    n_levels : int
        Pyramid levels, ``>= 1`` (fewer are used where a level would be
        smaller than :data:`estimator.solvers.tv.MIN_LEVEL_SIZE`).
    coarse_iteration_factor : float
        Level ``l`` (0 finest) runs ``round(n_iterations * factor**l)``
        iterations per warp, ``factor >= 1``.
    pyramid_scale : float
        Size ratio between levels, in (0, 1).
    pyramid_sigma : float
        Anti-aliasing Gaussian before each downsampling, in px of the coarser
        level, ``>= 0`` (0: block means alone); see :data:`DEFAULT_PYRAMID_SIGMA`.
        Masked variants are not blurred (module docstring).
    theta : float
        Over-relaxation, in [0, 1].
    tau_primal, sigma_dual : float
        Step sizes, positive with ``tau_primal * sigma_dual * 8 <= 1``; the
        defaults have the ratio :data:`DEFAULT_STEP_RATIO`.
    equal_coarsest_steps : bool
        On the coarsest level, which starts from zero flow, use equal steps
        ``sqrt(tau_primal * sigma_dual)`` (the same product): there the primal
        has the whole flow to go, not a correction, and Chambolle and Pock's
        ratio is of order 1 (see :data:`DEFAULT_STEP_RATIO`).
    variant : str
        Time-surface variant, a name of :data:`~estimator.representation.SURFACE_VARIANTS`
        (default :data:`~estimator.representation.DEFAULT_DENSE_VARIANT`).
    """

    lambda_tv: float = DEFAULT_LAMBDA_TV
    n_warps: int = DEFAULT_N_WARPS
    n_iterations: int = DEFAULT_N_ITERATIONS
    n_levels: int = DEFAULT_N_LEVELS
    coarse_iteration_factor: float = DEFAULT_COARSE_ITERATION_FACTOR
    pyramid_scale: float = DEFAULT_PYRAMID_SCALE
    pyramid_sigma: float = DEFAULT_PYRAMID_SIGMA
    theta: float = DEFAULT_THETA
    tau_primal: float = DEFAULT_TAU_PRIMAL
    sigma_dual: float = DEFAULT_SIGMA_DUAL
    equal_coarsest_steps: bool = True
    variant: str = DEFAULT_DENSE_VARIANT

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lambda_tv) and self.lambda_tv > 0):
            raise ValueError(f"lambda_tv must be a finite number > 0, got {self.lambda_tv!r}")
        for name in ("n_warps", "n_iterations", "n_levels"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if not (math.isfinite(self.coarse_iteration_factor) and self.coarse_iteration_factor >= 1.0):
            raise ValueError(f"coarse_iteration_factor must be a finite number >= 1, got {self.coarse_iteration_factor!r}")
        if not (0.0 < self.pyramid_scale < 1.0):
            raise ValueError(f"pyramid_scale must be in (0, 1), got {self.pyramid_scale!r}")
        if not (math.isfinite(self.pyramid_sigma) and self.pyramid_sigma >= 0):
            raise ValueError(f"pyramid_sigma must be a finite blur >= 0 px, got {self.pyramid_sigma!r}")
        if not (0.0 <= self.theta <= 1.0):
            raise ValueError(f"theta must be in [0, 1], got {self.theta!r}")
        if not isinstance(self.equal_coarsest_steps, (bool, np.bool_)):
            raise ValueError(f"equal_coarsest_steps must be True or False, got {self.equal_coarsest_steps!r}")
        for name in ("tau_primal", "sigma_dual"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        if self.tau_primal * self.sigma_dual * GRADIENT_NORM_SQUARED > 1.0 + _STEP_PRODUCT_TOLERANCE:
            raise ValueError(
                "step sizes must satisfy tau_primal * sigma_dual * 8 <= 1 to converge, got "
                f"tau_primal={self.tau_primal!r}, sigma_dual={self.sigma_dual!r}"
            )
        if not isinstance(self.variant, str) or self.variant not in SURFACE_VARIANTS:
            raise ValueError(f"variant must be one of {available_surface_variants()}, got {self.variant!r}")


@dataclass
class DenseResult:
    """Result of a dense solver.

    Attributes
    ----------
    flow : (H, W, 2) float64
        Flow in pixels per ``dt``, ``[..., 0]`` along x.
    data_mask : (H, W) bool
        Pixels with a data term that depends on the flow, at full resolution,
        for the returned flow; the others got their flow from TV alone.
    info : dict
        ``level_shapes`` (finest first), ``total_iterations`` (primal-dual
        iterations, all levels), timings in seconds and solver-specific entries.
    """

    flow: np.ndarray
    data_mask: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)


# --------------------------------------------------------------------------- proximal map


@numba.njit(cache=True, nogil=True)
def _two_term_objective(u0, u1, w0, w1, terms, step):
    a10, a11, b1, a20, a21, b2 = terms
    return (((u0 - w0) ** 2 + (u1 - w1) ** 2) / (2.0 * step)
            + abs(a10 * u0 + a11 * u1 + b1) + abs(a20 * u0 + a21 * u1 + b2))


@numba.njit(cache=True, nogil=True)
def _prox_one(w0, w1, a0, a1, b, step):
    """``argmin_u |u - w|^2 / (2 step) + |a.u + b|``: the TV-L1 threshold."""
    g2 = a0 * a0 + a1 * a1
    rho = a0 * w0 + a1 * w1 + b
    if rho < -step * g2:
        return w0 + step * a0, w1 + step * a1
    if rho > step * g2:
        return w0 - step * a0, w1 - step * a1
    if g2 > 0.0:
        return w0 - rho / g2 * a0, w1 - rho / g2 * a1
    return w0, w1


@numba.njit(cache=True, nogil=True)
def _keep_better(best, u0, u1, w0, w1, terms, step):
    """``best = (u0, u1, objective)``, replaced by the candidate ``(u0, u1)`` if lower."""
    value = _two_term_objective(u0, u1, w0, w1, terms, step)
    if value < best[2]:
        return (u0, u1, value)
    return best


@numba.njit(cache=True, nogil=True)
def _prox_two(w0, w1, a10, a11, b1, a20, a21, b2, step):
    """``argmin_u |u - w|^2 / (2 step) + |a1.u + b1| + |a2.u + b2|``, exactly.

    At the minimiser ``u = w - step (s1 a1 + s2 a2)`` with ``s_i = sign(rho_i)``
    where ``rho_i = a_i.u + b_i != 0`` and ``s_i`` in [-1, 1] where
    ``rho_i = 0`` (the optimality condition; it is also sufficient, the
    objective being strictly convex). Each sign pattern gives one candidate:
    both residuals zero (the intersection of the lines ``rho_i = 0``), one
    zero (the projection of ``w - step s_j a_j`` on the line ``rho_i = 0``,
    ``s_j = +-1``), none zero (``s`` in {-1, 1}^2). The first candidate that
    meets the optimality condition is returned; should rounding make every
    check fail, the candidate of least objective is (the minimiser is one
    of them). Parallel lines that coincide are covered by the projections.
    The two terms are first put in lexicographic order of ``(a, b)``, so the
    result does not depend on which polarity is which, to the last bit.
    """
    if (a20, a21, b2) < (a10, a11, b1):  # one order for both: swapping the terms changes no rounding
        a10, a11, b1, a20, a21, b2 = a20, a21, b2, a10, a11, b1
    g1 = a10 * a10 + a11 * a11
    g2 = a20 * a20 + a21 * a21
    det = a10 * a21 - a11 * a20
    if det != 0.0:  # rho_1 = rho_2 = 0
        u0 = (-b1 * a21 + b2 * a11) / det
        u1 = (-b2 * a10 + b1 * a20) / det
        d0 = (w0 - u0) / step
        d1 = (w1 - u1) / step
        s1 = (d0 * a21 - d1 * a20) / det
        s2 = (a10 * d1 - a11 * d0) / det
        if abs(s1) <= 1.0 and abs(s2) <= 1.0:
            return u0, u1
    for s in (-1.0, 1.0):
        if g1 > 0.0:  # rho_1 = 0, s2 = s
            q0 = w0 - step * s * a20
            q1 = w1 - step * s * a21
            r = (a10 * q0 + a11 * q1 + b1) / g1
            u0 = q0 - r * a10
            u1 = q1 - r * a11
            if abs(r) <= step and s * (a20 * u0 + a21 * u1 + b2) >= 0.0:
                return u0, u1
        if g2 > 0.0:  # rho_2 = 0, s1 = s
            q0 = w0 - step * s * a10
            q1 = w1 - step * s * a11
            r = (a20 * q0 + a21 * q1 + b2) / g2
            u0 = q0 - r * a20
            u1 = q1 - r * a21
            if abs(r) <= step and s * (a10 * u0 + a11 * u1 + b1) >= 0.0:
                return u0, u1
    for s1 in (-1.0, 1.0):
        for s2 in (-1.0, 1.0):
            u0 = w0 - step * (s1 * a10 + s2 * a20)
            u1 = w1 - step * (s1 * a11 + s2 * a21)
            if s1 * (a10 * u0 + a11 * u1 + b1) >= 0.0 and s2 * (a20 * u0 + a21 * u1 + b2) >= 0.0:
                return u0, u1
    return _prox_two_by_objective(w0, w1, a10, a11, b1, a20, a21, b2, step)


@numba.njit(cache=True, nogil=True)
def _prox_two_by_objective(w0, w1, a10, a11, b1, a20, a21, b2, step):
    """The candidate of :func:`_prox_two` with the least objective (the fallback under rounding)."""
    terms = (a10, a11, b1, a20, a21, b2)
    best = (w0, w1, np.inf)
    for s1 in (-1.0, 1.0):
        for s2 in (-1.0, 1.0):
            best = _keep_better(best, w0 - step * (s1 * a10 + s2 * a20),
                                w1 - step * (s1 * a11 + s2 * a21), w0, w1, terms, step)
    g1 = a10 * a10 + a11 * a11
    g2 = a20 * a20 + a21 * a21
    for s in (-1.0, 1.0):
        if g1 > 0.0:
            q0 = w0 - step * s * a20
            q1 = w1 - step * s * a21
            r = (a10 * q0 + a11 * q1 + b1) / g1
            best = _keep_better(best, q0 - r * a10, q1 - r * a11, w0, w1, terms, step)
        if g2 > 0.0:
            q0 = w0 - step * s * a10
            q1 = w1 - step * s * a11
            r = (a20 * q0 + a21 * q1 + b2) / g2
            best = _keep_better(best, q0 - r * a20, q1 - r * a21, w0, w1, terms, step)
    det = a10 * a21 - a11 * a20
    if det != 0.0:
        best = _keep_better(best, (-b1 * a21 + b2 * a11) / det, (-b2 * a10 + b1 * a20) / det,
                            w0, w1, terms, step)
    return best[0], best[1]


@numba.njit(cache=True, nogil=True)
def _prox_pixel(w0, w1, on0, on1, a00, a01, b0, a10, a11, b1, step):
    """Proximal map of the active terms among ``|a0.u + b0|`` (``on0``) and ``|a1.u + b1|`` (``on1``)."""
    if on0 and on1:
        return _prox_two(w0, w1, a00, a01, b0, a10, a11, b1, step)
    if on0:
        return _prox_one(w0, w1, a00, a01, b0, step)
    if on1:
        return _prox_one(w0, w1, a10, a11, b1, step)
    return w0, w1


@numba.njit(cache=True, nogil=True)
def _prox_batch_kernel(w, a, b, active, step, out):
    for i in range(w.shape[0]):
        out[i, 0], out[i, 1] = _prox_pixel(
            w[i, 0], w[i, 1], active[i, 0], active[i, 1],
            a[i, 0, 0], a[i, 0, 1], b[i, 0], a[i, 1, 0], a[i, 1, 1], b[i, 1], step,
        )


def prox_two_abs_linear(
    w: np.ndarray, a: np.ndarray, b: np.ndarray, step: float, active: np.ndarray | None = None,
) -> np.ndarray:
    """Proximal map of a sum of absolute linear terms, pointwise.

    For each point ``i`` returns
    ``argmin_u |u - w_i|^2 / (2 step) + sum_k active_ik |a_ik . u + b_ik|``
    over ``u`` in R^2, exactly (the thresholding step of the dense solver).

    Parameters
    ----------
    w : (N, 2) float
        Points.
    a : (N, 2, 2) float
        ``a[i, k]`` is the coefficient vector of term ``k`` (one per polarity).
    b : (N, 2) float
        Offsets ``b[i, k]``.
    step : float
        Proximal step, ``> 0``.
    active : (N, 2) bool, optional
        Which terms count (all by default).

    Returns
    -------
    (N, 2) float64
    """
    w = np.ascontiguousarray(w, dtype=np.float64)
    if w.ndim != 2 or w.shape[1] != 2:
        raise ValueError(f"w must have shape (N, 2), got {w.shape}")
    n = w.shape[0]
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != (n, 2, 2):
        raise ValueError(f"a must have shape {(n, 2, 2)}, got {a.shape}")
    if b.shape != (n, 2):
        raise ValueError(f"b must have shape {(n, 2)}, got {b.shape}")
    if active is None:
        active = np.ones((n, 2), bool)
    active = np.asarray(active, dtype=bool)
    if active.shape != (n, 2):
        raise ValueError(f"active must have shape {(n, 2)}, got {active.shape}")
    if not (math.isfinite(step) and step > 0):
        raise ValueError(f"step must be a finite number > 0, got {step!r}")
    out = np.empty((n, 2))
    _prox_batch_kernel(w, np.ascontiguousarray(a), np.ascontiguousarray(b), np.ascontiguousarray(active),
                       float(step), out)
    return out


# --------------------------------------------------------------------------- dense kernels


@numba.njit(cache=True, nogil=True)
def _neighbour(surface, ch, y, x, extend):
    """``surface[ch, y, x]``; beyond the array the nearest pixel (``extend``) or NaN."""
    h, w = surface.shape[1], surface.shape[2]
    if extend:
        return surface[ch, min(max(y, 0), h - 1), min(max(x, 0), w - 1)]
    if x < 0 or y < 0 or x >= w or y >= h:
        return np.nan
    return surface[ch, y, x]


@numba.njit(cache=True, nogil=True)
def _one_derivative(before, centre, after):
    """Central difference, one-sided where one neighbour is NaN, 0 where both are."""
    if before == before and after == after:
        return 0.5 * (after - before)
    if after == after:
        return after - centre
    if before == before:
        return centre - before
    return 0.0


@numba.njit(cache=True, nogil=True)
def _surface_gradient_kernel(surface, extend, grad):
    """Central differences of each channel, one-sided next to undefined pixels, 0 if isolated or undefined.

    Beyond the array a neighbour is the nearest pixel (``extend``) or undefined.
    """
    n_ch, h, w = surface.shape
    for ch in range(n_ch):
        for y in range(h):
            for x in range(w):
                centre = surface[ch, y, x]
                gx = 0.0
                gy = 0.0
                if centre == centre:
                    gx = _one_derivative(_neighbour(surface, ch, y, x - 1, extend), centre,
                                         _neighbour(surface, ch, y, x + 1, extend))
                    gy = _one_derivative(_neighbour(surface, ch, y - 1, x, extend), centre,
                                         _neighbour(surface, ch, y + 1, x, extend))
                grad[ch, y, x, 0] = gx
                grad[ch, y, x, 1] = gy


@numba.njit(cache=True, nogil=True)
def _bilinear_cell(px, py, h, w, extend):
    """The cell read by a bilinear sample at ``(px, py)``: ``(ok, xa, xb, ya, yb, fx, fy, out_x, out_y)``.

    Masked (``extend`` False): ``ok`` when all four pixels lie in the array.
    Extended: always ``ok``, indices clamped to the array, and ``out_x``
    (``out_y``) True where the sample lies beyond it along x (y), where the
    sample does not change with x (y). Coordinates are clamped to
    ``[-2, size + 1]`` first, so any finite flow is safe.
    """
    px = min(max(px, -2.0), w + 1.0)
    py = min(max(py, -2.0), h + 1.0)
    x0 = int(math.floor(px))
    y0 = int(math.floor(py))
    fx = px - x0
    fy = py - y0
    if extend:
        return (True, min(max(x0, 0), w - 1), min(max(x0 + 1, 0), w - 1), min(max(y0, 0), h - 1),
                min(max(y0 + 1, 0), h - 1), fx, fy, px < 0.0 or px > w - 1.0, py < 0.0 or py > h - 1.0)
    xb = x0 + 1 if fx > 0.0 else x0  # a neighbour of weight 0 is not read: the same pixels for a mirrored sample
    yb = y0 + 1 if fy > 0.0 else y0
    ok = x0 >= 0 and y0 >= 0 and xb < w and yb < h
    return ok, x0, xb, y0, yb, fx, fy, False, False


@numba.njit(cache=True, nogil=True)
def _linearise_row(surface, shifted, shifted_grad, u0, extend, step, terms, active, crossing, y):
    """Row ``y`` of :func:`_linearise_kernel`."""
    n_ch, h, w = surface.shape
    for x in range(w):
        ok, xa, xb, ya, yb, fx, fy, out_x, out_y = _bilinear_cell(x + u0[y, x, 0], y + u0[y, x, 1], h, w, extend)
        w00 = (1 - fx) * (1 - fy)
        w01 = fx * (1 - fy)
        w10 = (1 - fx) * fy
        w11 = fx * fy
        for ch in range(n_ch):
            s = surface[ch, y, x]
            on = False
            if ok and s == s:
                v00 = shifted[ch, ya, xa]
                v01 = shifted[ch, ya, xb]
                v10 = shifted[ch, yb, xa]
                v11 = shifted[ch, yb, xb]
                if v00 == v00 and v01 == v01 and v10 == v10 and v11 == v11:
                    value = w00 * v00 + w01 * v01 + w10 * v10 + w11 * v11
                    g0 = 0.0
                    g1 = 0.0
                    if not out_x:
                        g0 = (w00 * shifted_grad[ch, ya, xa, 0] + w01 * shifted_grad[ch, ya, xb, 0]
                              + w10 * shifted_grad[ch, yb, xa, 0] + w11 * shifted_grad[ch, yb, xb, 0])
                    if not out_y:
                        g1 = (w00 * shifted_grad[ch, ya, xa, 1] + w01 * shifted_grad[ch, ya, xb, 1]
                              + w10 * shifted_grad[ch, yb, xa, 1] + w11 * shifted_grad[ch, yb, xb, 1])
                    on = g0 != 0.0 or g1 != 0.0
                    terms[y, x, ch, 0] = g0
                    terms[y, x, ch, 1] = g1
                    terms[y, x, ch, 2] = value - g0 * u0[y, x, 0] - g1 * u0[y, x, 1] - s
            active[y, x, ch] = on
        crossing[y, x, 0] = np.nan
        if active[y, x, 0] and active[y, x, 1]:
            a00, a01, b0 = terms[y, x, 0, 0], terms[y, x, 0, 1], terms[y, x, 0, 2]
            a10, a11, b1 = terms[y, x, 1, 0], terms[y, x, 1, 1], terms[y, x, 1, 2]
            det = a00 * a11 - a01 * a10
            if det != 0.0:
                crossing[y, x, 0] = (-b0 * a11 + b1 * a01) / det
                crossing[y, x, 1] = (-b1 * a00 + b0 * a10) / det
                scale = 1.0 / (det * step)
                crossing[y, x, 2] = a11 * scale
                crossing[y, x, 3] = -a10 * scale
                crossing[y, x, 4] = -a01 * scale
                crossing[y, x, 5] = a00 * scale


@numba.njit(cache=True, nogil=True, parallel=True)
def _linearise_parallel(surface, shifted, shifted_grad, u0, extend, step, terms, active, crossing, n_bands):
    h = surface.shape[1]
    for band in numba.prange(n_bands):
        for y in range(band * h // n_bands, (band + 1) * h // n_bands):
            _linearise_row(surface, shifted, shifted_grad, u0, extend, step, terms, active, crossing, y)


@numba.njit(cache=True, nogil=True)
def _linearise_kernel(surface, shifted, shifted_grad, u0, extend, step, terms, active, crossing, n_bands):
    """Linearise ``S'_p(x + u) - S_p(x)`` around ``u0``: ``rho_p = a_p . u + b_p``.

    Writes ``terms[y, x, p] = (a_p0, a_p1, b_p)``, ``active[y, x, p]`` (the
    term is defined and ``a_p != 0``) and, where both terms are active and
    their zero lines cross, ``crossing[y, x] = (c0, c1, m00, m01, m10, m11)``:
    the crossing point ``c`` and ``M^-1 / step`` with ``M = [a_0 a_1]``, so
    that the multipliers of the prox at ``w`` are ``m (w - c)``
    (``crossing[y, x, 0]`` is NaN elsewhere). The terms stay fixed for a
    warp, so this moves the divisions of the commonest case of
    :func:`_prox_two` out of the iterations.
    """
    if _use_parallel(surface.shape[1], surface.shape[2], n_bands):
        _linearise_parallel(surface, shifted, shifted_grad, u0, extend, step, terms, active, crossing, n_bands)
    else:
        for y in range(surface.shape[1]):
            _linearise_row(surface, shifted, shifted_grad, u0, extend, step, terms, active, crossing, y)


@numba.njit(cache=True, nogil=True)
def _data_energy_kernel(surface, shifted, flow, extend, energy):
    """``energy[p] = sum_x |S'_p(x + u(x)) - S_p(x)|`` over the defined terms, bilinear, not linearised."""
    n_ch, h, w = surface.shape
    for ch in range(n_ch):
        total = 0.0
        for y in range(h):
            for x in range(w):
                s = surface[ch, y, x]
                if s != s:
                    continue
                ok, xa, xb, ya, yb, fx, fy, _, _ = _bilinear_cell(x + flow[y, x, 0], y + flow[y, x, 1], h, w, extend)
                if not ok:
                    continue
                top = shifted[ch, ya, xa] + fx * (shifted[ch, ya, xb] - shifted[ch, ya, xa])
                bottom = shifted[ch, yb, xa] + fx * (shifted[ch, yb, xb] - shifted[ch, yb, xa])
                r = top + fy * (bottom - top) - s
                if r == r:
                    total += abs(r)
        energy[ch] = total


@numba.njit(cache=True, nogil=True)
def _primal_row(u, u_bar, p, terms, active, crossing, y, tau, theta):
    """Row ``y`` of :func:`_primal_kernel`."""
    h, w = u.shape[0], u.shape[1]
    for x in range(w):
        old0 = u[y, x, 0]
        old1 = u[y, x, 1]
        w0 = old0 + tau * _divergence_of(p[y, x, 0, 0], p[y, x - 1, 0, 0], p[y, x, 0, 1],
                                         p[y - 1, x, 0, 1], x, y, w, h)
        w1 = old1 + tau * _divergence_of(p[y, x, 1, 0], p[y, x - 1, 1, 0], p[y, x, 1, 1],
                                         p[y - 1, x, 1, 1], x, y, w, h)
        on0 = active[y, x, 0]
        on1 = active[y, x, 1]
        new0, new1 = w0, w1
        if on0 and on1:
            c0 = crossing[y, x, 0]
            c1 = crossing[y, x, 1]
            s0 = crossing[y, x, 2] * (w0 - c0) + crossing[y, x, 3] * (w1 - c1)
            s1 = crossing[y, x, 4] * (w0 - c0) + crossing[y, x, 5] * (w1 - c1)
            if abs(s0) <= 1.0 and abs(s1) <= 1.0:  # both residuals zero (False where c is NaN)
                new0, new1 = c0, c1
            else:
                new0, new1 = _prox_two(w0, w1, terms[y, x, 0, 0], terms[y, x, 0, 1], terms[y, x, 0, 2],
                                       terms[y, x, 1, 0], terms[y, x, 1, 1], terms[y, x, 1, 2], tau)
        elif on0:
            new0, new1 = _prox_one(w0, w1, terms[y, x, 0, 0], terms[y, x, 0, 1], terms[y, x, 0, 2], tau)
        elif on1:
            new0, new1 = _prox_one(w0, w1, terms[y, x, 1, 0], terms[y, x, 1, 1], terms[y, x, 1, 2], tau)
        u[y, x, 0] = new0
        u[y, x, 1] = new1
        u_bar[y, x, 0] = new0 + theta * (new0 - old0)
        u_bar[y, x, 1] = new1 + theta * (new1 - old1)


@numba.njit(cache=True, nogil=True)
def _primal_serial(u, u_bar, p, terms, active, crossing, tau, theta):
    for y in range(u.shape[0]):
        _primal_row(u, u_bar, p, terms, active, crossing, y, tau, theta)


@numba.njit(cache=True, nogil=True, parallel=True)
def _primal_parallel(u, u_bar, p, terms, active, crossing, tau, theta, n_bands):
    h = u.shape[0]
    for band in numba.prange(n_bands):
        for y in range(band * h // n_bands, (band + 1) * h // n_bands):
            _primal_row(u, u_bar, p, terms, active, crossing, y, tau, theta)


@numba.njit(cache=True, nogil=True)
def _primal_kernel(u, u_bar, p, terms, active, crossing, tau, theta, n_bands):
    """``u <- prox_{tau G}(u + tau div p)``, ``u_bar <- u + theta (u - u_old)``, per pixel.

    ``crossing`` (see :func:`_linearise_kernel`) must have been computed with
    this ``tau``. Each row writes only itself: deterministic in parallel.
    """
    if _use_parallel(u.shape[0], u.shape[1], n_bands):
        _primal_parallel(u, u_bar, p, terms, active, crossing, tau, theta, n_bands)
    else:
        _primal_serial(u, u_bar, p, terms, active, crossing, tau, theta)


@numba.njit(cache=True, nogil=True)
def _solve_level(surface, shifted, shifted_grad, extend, u, p, u_bar, terms, active, crossing,
                 lambda_tv, n_warps, n_iterations, tau, sigma, theta, n_bands):
    for _ in range(n_warps):
        _linearise_kernel(surface, shifted, shifted_grad, u, extend, tau, terms, active, crossing, n_bands)
        for _ in range(n_iterations):
            _box_dual_ascent_kernel(u_bar, p, sigma, lambda_tv, n_bands)
            _primal_kernel(u, u_bar, p, terms, active, crossing, tau, theta, n_bands)


# --------------------------------------------------------------------------- public solver


def _level_steps(params: DenseParams, coarsest: bool) -> tuple[float, float]:
    """``(tau_primal, sigma_dual)`` of a level: equal steps on the coarsest, which starts from zero flow."""
    if coarsest and params.equal_coarsest_steps:
        step = math.sqrt(params.tau_primal * params.sigma_dual)
        return step, step
    return float(params.tau_primal), float(params.sigma_dual)


def coarsest_step(params: DenseParams) -> int:
    """Fine pixels per pixel of the coarsest level that ``params`` asks for: ``(1/scale)**(n_levels - 1)``.

    The solver's region is rounded out to multiples of it (see the module
    docstring). 1 where ``1 / pyramid_scale`` is not an integer: such levels
    have no whole step.
    """
    ratio = 1.0 / params.pyramid_scale
    whole = round(ratio)
    if abs(ratio - whole) > 1e-9:
        return 1
    return int(whole) ** (params.n_levels - 1)


def _region(x: np.ndarray, y: np.ndarray, shape: tuple[int, int], margin: int, step: int) -> tuple[slice, slice]:
    """Rows and columns of the solver's region: the bounding box of pixels ``(x, y)`` grown by ``margin``,
    rounded out to multiples of ``step`` and clipped to the image ``shape``."""
    bounds = []
    for low, high, size in ((int(y.min()), int(y.max()), shape[0]), (int(x.min()), int(x.max()), shape[1])):
        start = (low - margin) // step * step
        stop = -((-(high + 1 + margin)) // step) * step
        bounds.append(slice(max(start, 0), min(stop, size)))
    return bounds[0], bounds[1]


def _region_levels(region_shape: tuple[int, int], shape: tuple[int, int], params: DenseParams) -> list[tuple[int, int]]:
    """Shapes of the region's pyramid, finest first: as many levels as the whole image's
    (:func:`~estimator.solvers.tv.pyramid_shapes`), each ``ceil(scale * size)`` of the one before."""
    shapes = [region_shape]
    for _ in pyramid_shapes(shape, params.n_levels, params.pyramid_scale)[1:]:
        shapes.append(tuple(math.ceil(params.pyramid_scale * size) for size in shapes[-1]))
    return shapes


def _read_region(raw: np.ndarray, rows: slice, cols: slice, tau: float, variant: SurfaceVariant) -> np.ndarray:
    """The region of raw latest times read by the variant as the whole image would be
    (:func:`~estimator.representation.read_by_variant` on a crop reaching its radius further)."""
    reach = variant.radius
    top, left = max(rows.start - reach, 0), max(cols.start - reach, 0)
    crop = raw[:, top:min(rows.stop + reach, raw.shape[1]), left:min(cols.stop + reach, raw.shape[2])]
    read = read_by_variant(crop, tau, variant)
    return np.ascontiguousarray(read[:, rows.start - top:rows.stop - top, cols.start - left:cols.stop - left])


def _pyramid(values: np.ndarray, shapes: list[tuple[int, int]], scale: float, sigma: float) -> list[np.ndarray]:
    levels = [np.ascontiguousarray(values)]
    for _ in shapes[1:]:
        levels.append(smoothed_downsample(levels[-1], scale, sigma))
    return levels


def _continued(region_values: np.ndarray, rows: slice, cols: slice, shape: tuple[int, int]) -> np.ndarray:
    """A region's (h, w, ...) values on the whole image, continued beyond the region by its nearest pixel."""
    pad = [(rows.start, shape[0] - rows.stop), (cols.start, shape[1] - cols.stop)] + [(0, 0)] * (region_values.ndim - 2)
    return np.pad(region_values, pad, mode="edge")


def dense_surface_matching_flow(
    events: Any, shape: tuple[int, int], window: Window, params: DenseParams | None = None,
) -> DenseResult:
    """Dense flow from the time surfaces at ``t0`` and ``t0 + dt`` by TV-L1.

    Parameters
    ----------
    events : object with ``x, y, t, p`` or tuple
        Events (see :func:`estimator.representation.as_event_arrays`); those
        in ``(t0 - tau, t0 + dt]`` are used.
    shape : (H, W)
        Sensor size.
    window : Window
        Reference time ``t0``, time-surface window ``tau`` and shift ``dt``, seconds.
    params : DenseParams, optional
        Solver parameters (default ``DenseParams()``, the defaults documented
        in this module), the time-surface variant among them.

    Returns
    -------
    DenseResult
        ``flow`` (H, W, 2) float64 in px per ``dt``; ``data_mask`` (H, W) bool:
        pixels with a data term that depends on the flow, at full resolution,
        for the returned flow. ``info``: ``variant``, ``region`` (rows and
        columns ``[start, stop)`` the problem was solved on), ``level_shapes``,
        ``level_iterations``, ``total_iterations``, ``selected``,
        ``data_energy`` and ``objective`` (the final check, per candidate),
        timings. Windows with fewer than
        :data:`MIN_EVENTS` events give zero flow and an empty mask.

    Raises
    ------
    ValueError
        For a bad shape.
    TypeError
        If ``window`` is not a :class:`~estimator.window.Window` or ``params`` not a :class:`DenseParams`.
    """
    h, w = as_shape(shape)
    window = require_window(window)
    if params is None:
        params = DenseParams()
    if not isinstance(params, DenseParams):
        raise TypeError(f"params must be a DenseParams, got {type(params).__name__}")
    start = time.perf_counter()
    variant = surface_variant(params.variant)
    ev = select_window(events, (h, w), t_start=window.start, t_end=window.end)
    info: dict[str, Any] = {"variant": params.variant, "n_events": int(ev.t.shape[0])}
    if ev.t.shape[0] < MIN_EVENTS:
        info.update(level_shapes=[(h, w)], level_iterations=[0], total_iterations=0, selected="zero",
                    total_s=time.perf_counter() - start)
        return DenseResult(flow=np.zeros((h, w, 2)), data_mask=np.zeros((h, w), bool), info=info)

    rows, cols = _region(ev.x, ev.y, (h, w), variant.radius + REGION_MARGIN, coarsest_step(params))
    unit = (window.tau if variant.normalise_time else 1.0) / window.dt  # residuals in units of dt
    shapes = _region_levels((rows.stop - rows.start, cols.stop - cols.start), (h, w), params)
    sigma = params.pyramid_sigma / params.pyramid_scale if variant.extends_border else 0.0
    surfaces, shifteds = (
        _pyramid(_read_region(raw, rows, cols, window.tau, variant) * unit, shapes, params.pyramid_scale, sigma)
        for raw in raw_surface_pair(ev, (h, w), window)
    )
    extend = variant.extends_border
    surfaces_done = time.perf_counter()

    level_seconds = []
    level_iterations = [round(params.n_iterations * params.coarse_iteration_factor ** lv) for lv in range(len(shapes))]
    n_bands = band_count()
    flow = np.zeros(shapes[-1] + (2,))
    coarse_start = flow
    for level in range(len(shapes) - 1, -1, -1):
        level_start = time.perf_counter()
        lh, lw = shapes[level]
        if flow.shape[:2] != (lh, lw):
            flow = upsample_flow(flow, (lh, lw), params.pyramid_scale)
        if level == 0:
            coarse_start = flow.copy()
        shifted_grad = np.empty((2, lh, lw, 2))
        _surface_gradient_kernel(shifteds[level], extend, shifted_grad)
        terms = np.zeros((lh, lw, 2, 3), TERM_DTYPE)
        active = np.zeros((lh, lw, 2), np.bool_)
        crossing = np.empty((lh, lw, 6), TERM_DTYPE)
        _solve_level(
            surfaces[level], shifteds[level], shifted_grad, extend, flow, np.zeros((lh, lw, 2, 2)), flow.copy(),
            terms, active, crossing, float(params.lambda_tv), int(params.n_warps), int(level_iterations[level]),
            *_level_steps(params, level == len(shapes) - 1), float(params.theta), n_bands,
        )
        level_seconds.append(time.perf_counter() - level_start)

    candidates = {"solution": flow, "coarse_start": coarse_start, "zero": np.zeros_like(flow)}
    if len(shapes) == 1:
        del candidates["coarse_start"]  # it is the zero field
    energies = {}
    objectives = {}
    for name, candidate in candidates.items():
        per_polarity = np.zeros(2)
        _data_energy_kernel(surfaces[0], shifteds[0], candidate, extend, per_polarity)
        energies[name] = float(per_polarity[0] + per_polarity[1])  # commutative: the same for swapped polarities
        objectives[name] = energies[name] + params.lambda_tv * anisotropic_tv_norm(candidate)
    selected = min(candidates, key=lambda name: (objectives[name], SELECTION_ORDER.index(name)))
    flow = candidates[selected]
    _linearise_kernel(surfaces[0], shifteds[0], shifted_grad, flow, extend, float(params.tau_primal),
                      terms, active, crossing, n_bands)
    data_mask = np.zeros((h, w), bool)
    data_mask[rows, cols] = active.any(axis=2)
    end = time.perf_counter()
    info.update(
        region=((rows.start, rows.stop), (cols.start, cols.stop)),
        level_shapes=shapes,
        level_iterations=level_iterations,
        total_iterations=params.n_warps * sum(level_iterations),
        selected=selected,
        data_energy=energies,
        objective=objectives,
        surfaces_s=surfaces_done - start,
        level_s=level_seconds[::-1],
        total_s=end - start,
    )
    return DenseResult(flow=_continued(flow, rows, cols, (h, w)), data_mask=data_mask, info=info)
