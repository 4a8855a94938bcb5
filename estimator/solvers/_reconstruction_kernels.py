"""Numba kernels of the Reconstruction solver (:mod:`estimator.solvers.reconstruction`).

The unknowns of a window of ``K`` slices are the log intensities ``L`` (K+1, H, W) at
the slice boundaries and the flows ``u`` (K, H, W, 2) of the slices, in px per slice,
``[..., 0]`` along x. The linear operator ``A`` of the primal-dual scheme maps them
to six blocks of rows (the dual variables have the same shapes):

* ``du`` (K, H, W, 2, 2): forward differences of ``u`` (component, direction; zero
  across the last column and row, as :func:`estimator.solvers.tv.forward_gradient`);
* ``dl`` (K+1, H, W, 2): forward differences of ``L``;
* ``tu`` (K-1, H, W, 2): ``u[k+1] - u[k]``;
* ``tl`` (K, H, W): ``L[k+1] - L[k]`` (shared by the event term and the temporal
  intensity term, which have one dual each);
* ``bc`` (K, H, W): the brightness-constancy residual linearised at the flow ``u0``
  of the last warp, ``L[k+1](x + u0) + G . u[k] - L[k](x)`` (its constant
  ``-G . u0`` is added by the dual step), where ``L[k+1](x + u0)`` is the bilinear
  sample (coordinates clamped to the image) with corner ``(i0, j0)`` and weights
  ``(fx, fy)``, and ``G`` the gradient of the warp's ``L[k+1]`` sampled there.

:func:`apply_a` computes ``A x`` and :func:`apply_at` its adjoint ``A^T y``; the
tests check ``<A x, y> = <x, A^T y>`` and the preconditioners against the explicit
matrix. Everything runs serially: the machine this was written on has two shared cores.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def bilinear_setup(u0, out_i, out_j, out_fx, out_fy):
    """Corner and weights of the sample point ``x + u0[k, y, x]``, clamped to the image.

    Parameters
    ----------
    u0 : (K, H, W, 2) float64
        Flow in px per slice.
    out_i, out_j : (K, H, W) int64
        Row and column of the upper-left corner (``<= H - 2``, ``<= W - 2``).
    out_fx, out_fy : (K, H, W) float64
        Fractional offsets in [0, 1].
    """
    n_k, h, w, _ = u0.shape
    for k in range(n_k):
        for y in range(h):
            for x in range(w):
                qx = min(max(x + u0[k, y, x, 0], 0.0), w - 1.0)
                qy = min(max(y + u0[k, y, x, 1], 0.0), h - 1.0)
                j = min(int(np.floor(qx)), w - 2)
                i = min(int(np.floor(qy)), h - 2)
                out_i[k, y, x] = i
                out_j[k, y, x] = j
                out_fx[k, y, x] = qx - j
                out_fy[k, y, x] = qy - i


@numba.njit(cache=True, nogil=True)
def _sample(img, i, j, fx, fy):
    return ((1.0 - fy) * ((1.0 - fx) * img[i, j] + fx * img[i, j + 1])
            + fy * ((1.0 - fx) * img[i + 1, j] + fx * img[i + 1, j + 1]))


@numba.njit(cache=True, nogil=True)
def sampled_gradient(L, bi, bj, bfx, bfy, out_gx, out_gy):
    """Central-difference gradient of ``L[k + 1]`` sampled bilinearly at the warp's points.

    ``L`` (K+1, H, W); outputs (K, H, W), log units per px.
    """
    n_k = bi.shape[0]
    h, w = L.shape[1], L.shape[2]
    gx = np.empty((h, w))
    gy = np.empty((h, w))
    for k in range(n_k):
        img = L[k + 1]
        for y in range(h):
            for x in range(w):
                xl = max(x - 1, 0)
                xr = min(x + 1, w - 1)
                yu = max(y - 1, 0)
                yd = min(y + 1, h - 1)
                gx[y, x] = (img[y, xr] - img[y, xl]) / max(xr - xl, 1)
                gy[y, x] = (img[yd, x] - img[yu, x]) / max(yd - yu, 1)
        for y in range(h):
            for x in range(w):
                i, j, fx, fy = bi[k, y, x], bj[k, y, x], bfx[k, y, x], bfy[k, y, x]
                out_gx[k, y, x] = _sample(gx, i, j, fx, fy)
                out_gy[k, y, x] = _sample(gy, i, j, fx, fy)


@numba.njit(cache=True, nogil=True)
def apply_a(L, u, bi, bj, bfx, bfy, gx, gy, du, dl, tu, tl, bc):
    """``A (L, u)`` into the row blocks ``du, dl, tu, tl, bc`` (see the module docstring)."""
    n_k, h, w, _ = u.shape
    for k in range(n_k):
        for y in range(h):
            for x in range(w):
                for c in range(2):
                    here = u[k, y, x, c]
                    du[k, y, x, c, 0] = u[k, y, x + 1, c] - here if x < w - 1 else 0.0
                    du[k, y, x, c, 1] = u[k, y + 1, x, c] - here if y < h - 1 else 0.0
    for k in range(n_k + 1):
        for y in range(h):
            for x in range(w):
                here = L[k, y, x]
                dl[k, y, x, 0] = L[k, y, x + 1] - here if x < w - 1 else 0.0
                dl[k, y, x, 1] = L[k, y + 1, x] - here if y < h - 1 else 0.0
    for k in range(n_k - 1):
        for y in range(h):
            for x in range(w):
                for c in range(2):
                    tu[k, y, x, c] = u[k + 1, y, x, c] - u[k, y, x, c]
    for k in range(n_k):
        nxt = L[k + 1]
        for y in range(h):
            for x in range(w):
                tl[k, y, x] = nxt[y, x] - L[k, y, x]
                bc[k, y, x] = (_sample(nxt, bi[k, y, x], bj[k, y, x], bfx[k, y, x], bfy[k, y, x])
                               + gx[k, y, x] * u[k, y, x, 0] + gy[k, y, x] * u[k, y, x, 1] - L[k, y, x])


@numba.njit(cache=True, nogil=True)
def apply_at(pu, pl, qu, qe, ql, r, bi, bj, bfx, bfy, gx, gy, out_l, out_u):
    """``A^T y`` into ``out_l`` (K+1, H, W) and ``out_u`` (K, H, W, 2).

    The dual of the ``tl`` rows is ``qe + ql`` (event term plus temporal intensity term).
    """
    n_k, h, w, _ = out_u.shape
    for k in range(n_k):
        for y in range(h):
            for x in range(w):
                for c in range(2):
                    v = 0.0
                    if x < w - 1:
                        v -= pu[k, y, x, c, 0]
                    if x > 0:
                        v += pu[k, y, x - 1, c, 0]
                    if y < h - 1:
                        v -= pu[k, y, x, c, 1]
                    if y > 0:
                        v += pu[k, y - 1, x, c, 1]
                    if k < n_k - 1:
                        v -= qu[k, y, x, c]
                    if k > 0:
                        v += qu[k - 1, y, x, c]
                    out_u[k, y, x, c] = v
                out_u[k, y, x, 0] += gx[k, y, x] * r[k, y, x]
                out_u[k, y, x, 1] += gy[k, y, x] * r[k, y, x]
    for k in range(n_k + 1):
        for y in range(h):
            for x in range(w):
                v = 0.0
                if x < w - 1:
                    v -= pl[k, y, x, 0]
                if x > 0:
                    v += pl[k, y, x - 1, 0]
                if y < h - 1:
                    v -= pl[k, y, x, 1]
                if y > 0:
                    v += pl[k, y - 1, x, 1]
                if k < n_k:
                    v -= qe[k, y, x] + ql[k, y, x] + r[k, y, x]
                if k > 0:
                    v += qe[k - 1, y, x] + ql[k - 1, y, x]
                out_l[k, y, x] = v
    for k in range(n_k):
        dst = out_l[k + 1]
        for y in range(h):
            for x in range(w):
                i, j, fx, fy, v = bi[k, y, x], bj[k, y, x], bfx[k, y, x], bfy[k, y, x], r[k, y, x]
                dst[i, j] += (1.0 - fy) * (1.0 - fx) * v
                dst[i, j + 1] += (1.0 - fy) * fx * v
                dst[i + 1, j] += fy * (1.0 - fx) * v
                dst[i + 1, j + 1] += fy * fx * v


@numba.njit(cache=True, nogil=True)
def column_sums(h, w, n_k, bi, bj, bfx, bfy, gx, gy, weights, out_l, out_u):
    """Weighted sums of ``|A_ij|`` over the rows of each primal unknown (Pock and Chambolle's ``1 / tau``).

    Each block of rows counts with its term's weight (``weights`` as in :func:`iterate`):
    the preconditioner of the operator whose rows are scaled by the weights, which is
    the same iteration as the unscaled operator with dual steps times the weights.
    """
    lam_u, lam_l, lam_ut, lam_ev, lam_lt, lam_bc = (weights[0], weights[2], weights[4], weights[5], weights[6],
                                                    weights[7])
    for k in range(n_k):
        for y in range(h):
            for x in range(w):
                n_tv = (x < w - 1) + (x > 0) + (y < h - 1) + (y > 0)
                n_t = (k < n_k - 1) + (k > 0)
                out_u[k, y, x, 0] = lam_u * n_tv + lam_ut * n_t + lam_bc * abs(gx[k, y, x])
                out_u[k, y, x, 1] = lam_u * n_tv + lam_ut * n_t + lam_bc * abs(gy[k, y, x])
    rows_tl = lam_ev + lam_lt
    for k in range(n_k + 1):
        for y in range(h):
            for x in range(w):
                n_tv = (x < w - 1) + (x > 0) + (y < h - 1) + (y > 0)
                v = lam_l * n_tv
                if k < n_k:
                    v += rows_tl + lam_bc  # tl rows of slice k, and -L[k] in bc
                if k > 0:
                    v += rows_tl
                out_l[k, y, x] = v
    for k in range(n_k):
        dst = out_l[k + 1]
        for y in range(h):
            for x in range(w):
                i, j, fx, fy = bi[k, y, x], bj[k, y, x], bfx[k, y, x], bfy[k, y, x]
                dst[i, j] += lam_bc * (1.0 - fy) * (1.0 - fx)
                dst[i, j + 1] += lam_bc * (1.0 - fy) * fx
                dst[i + 1, j] += lam_bc * fy * (1.0 - fx)
                dst[i + 1, j + 1] += lam_bc * fy * fx


@numba.njit(cache=True, nogil=True)
def _clip(v, bound):
    return min(max(v, -bound), bound)


@numba.njit(cache=True, nogil=True)
def _shrink(v, amount):
    if v > amount:
        return v - amount
    if v < -amount:
        return v + amount
    return 0.0


@numba.njit(cache=True, nogil=True)
def huber_dual_prox(v, sigma, weight, eps):
    """``prox_{sigma g*}(v)`` for ``g = weight * huber_eps``: ``clip(v / (1 + sigma eps / weight), weight)``."""
    if weight <= 0.0:
        return 0.0
    return _clip(v / (1.0 + sigma * eps / weight), weight)


@numba.njit(cache=True, nogil=True)
def dead_zone_dual_prox(v, sigma, weight, centre, width):
    """``prox_{sigma g*}(v)`` for ``g(d) = weight * max(0, |d - centre| - width)``."""
    if weight <= 0.0:
        return 0.0
    return _clip(_shrink(v - sigma * centre, sigma * width), weight)


@numba.njit(cache=True, nogil=True)
def abs_dual_prox(v, sigma, weight, offset):
    """``prox_{sigma g*}(v)`` for ``g(r) = weight * |r + offset|``: ``clip(v + sigma offset, weight)``."""
    if weight <= 0.0:
        return 0.0
    return _clip(v + sigma * offset, weight)


@numba.njit(cache=True, nogil=True)
def iterate(L, u, L_bar, u_bar, L_ref, u_ref, pu, pl, qu, qe, ql, r,
            du, dl, tu, tl, bc, at_l, at_u,
            bi, bj, bfx, bfy, gx, gy, bc_offset, bc_sigma, tau_l, tau_u,
            event_centre, event_width, weights, mu, n_iter):
    """``n_iter`` preconditioned primal-dual iterations (Chambolle and Pock, theta = 1).

    ``weights`` = (lambda_flow_tv, eps_flow, lambda_intensity_tv, eps_intensity,
    lambda_flow_time, lambda_events, lambda_intensity_time, lambda_bc). The primal
    function is ``mu / 2 |x - x_ref|^2`` (the warp's proximal anchor), whose
    proximal map is ``(v + tau mu x_ref) / (1 + tau mu)``. The dual step of a block is
    its term's weight over its rows' entry sums (2 for differences; ``bc_sigma``, already
    weighted, for brightness constancy): Pock and Chambolle's steps for the operator
    with rows scaled by the weights.
    """
    lam_u, eps_u, lam_l, eps_l, lam_ut, lam_ev, lam_lt, lam_bc = (
        weights[0], weights[1], weights[2], weights[3], weights[4], weights[5], weights[6], weights[7])
    n_k, h, w, _ = u.shape
    s_u, s_l, s_ut, s_ev, s_lt = 0.5 * lam_u, 0.5 * lam_l, 0.5 * lam_ut, 0.5 * lam_ev, 0.5 * lam_lt
    for _ in range(n_iter):
        # Dual step, fused with A x_bar (the rows are computed where they are used, never stored).
        for k in range(n_k + 1):
            img = L_bar[k]
            for y in range(h):
                for x in range(w):
                    here = img[y, x]
                    v0 = img[y, x + 1] - here if x < w - 1 else 0.0
                    v1 = img[y + 1, x] - here if y < h - 1 else 0.0
                    pl[k, y, x, 0] = huber_dual_prox(pl[k, y, x, 0] + s_l * v0, s_l, lam_l, eps_l)
                    pl[k, y, x, 1] = huber_dual_prox(pl[k, y, x, 1] + s_l * v1, s_l, lam_l, eps_l)
        for k in range(n_k):
            nxt = L_bar[k + 1]
            for y in range(h):
                for x in range(w):
                    for c in range(2):
                        here = u_bar[k, y, x, c]
                        v0 = u_bar[k, y, x + 1, c] - here if x < w - 1 else 0.0
                        v1 = u_bar[k, y + 1, x, c] - here if y < h - 1 else 0.0
                        pu[k, y, x, c, 0] = huber_dual_prox(pu[k, y, x, c, 0] + s_u * v0, s_u, lam_u, eps_u)
                        pu[k, y, x, c, 1] = huber_dual_prox(pu[k, y, x, c, 1] + s_u * v1, s_u, lam_u, eps_u)
                        if k < n_k - 1:
                            v = u_bar[k + 1, y, x, c] - here
                            qu[k, y, x, c] = huber_dual_prox(qu[k, y, x, c] + s_ut * v, s_ut, lam_ut, 0.0)
                    e = nxt[y, x] - L_bar[k, y, x]
                    qe[k, y, x] = dead_zone_dual_prox(qe[k, y, x] + s_ev * e, s_ev, lam_ev, event_centre[k, y, x],
                                                      event_width[k, y, x])
                    ql[k, y, x] = huber_dual_prox(ql[k, y, x] + s_lt * e, s_lt, lam_lt, 0.0)
                    b = (_sample(nxt, bi[k, y, x], bj[k, y, x], bfx[k, y, x], bfy[k, y, x])
                         + gx[k, y, x] * u_bar[k, y, x, 0] + gy[k, y, x] * u_bar[k, y, x, 1] - L_bar[k, y, x])
                    sb = bc_sigma[k, y, x]
                    r[k, y, x] = abs_dual_prox(r[k, y, x] + sb * b, sb, lam_bc, bc_offset[k, y, x])
        apply_at(pu, pl, qu, qe, ql, r, bi, bj, bfx, bfy, gx, gy, at_l, at_u)
        for k in range(n_k + 1):
            for y in range(h):
                for x in range(w):
                    t = tau_l[k, y, x]
                    old = L[k, y, x]
                    new = (old - t * at_l[k, y, x] + t * mu * L_ref[k, y, x]) / (1.0 + t * mu)
                    L[k, y, x] = new
                    L_bar[k, y, x] = 2.0 * new - old
        for k in range(n_k):
            for y in range(h):
                for x in range(w):
                    for c in range(2):
                        t = tau_u[k, y, x, c]
                        old = u[k, y, x, c]
                        new = (old - t * at_u[k, y, x, c] + t * mu * u_ref[k, y, x, c]) / (1.0 + t * mu)
                        u[k, y, x, c] = new
                        u_bar[k, y, x, c] = 2.0 * new - old


@numba.njit(cache=True, nogil=True)
def huber(v, eps):
    """``huber_eps(v)``: ``v^2 / (2 eps)`` for ``|v| <= eps``, else ``|v| - eps / 2`` (``|v|`` for ``eps = 0``)."""
    a = abs(v)
    if a <= eps:
        return a * a / (2.0 * eps) if eps > 0.0 else 0.0
    return a - 0.5 * eps


@numba.njit(cache=True, nogil=True)
def energy_terms(L, u, event_centre, event_width, eps_u, eps_l, out):
    """The unweighted terms of the model energy at ``(L, u)``, brightness constancy exact (warped).

    ``out`` (6,) float64 receives: flow TV, intensity TV, temporal flow, events (dead
    zone), temporal intensity, brightness constancy ``sum |L[k+1](x + u[k](x)) - L[k](x)|``
    with the sample point clamped to the image.
    """
    n_k, h, w, _ = u.shape
    for i in range(6):
        out[i] = 0.0
    for k in range(n_k):
        nxt = L[k + 1]
        for y in range(h):
            for x in range(w):
                for c in range(2):
                    if x < w - 1:
                        out[0] += huber(u[k, y, x + 1, c] - u[k, y, x, c], eps_u)
                    if y < h - 1:
                        out[0] += huber(u[k, y + 1, x, c] - u[k, y, x, c], eps_u)
                    if k < n_k - 1:
                        out[2] += abs(u[k + 1, y, x, c] - u[k, y, x, c])
                d = nxt[y, x] - L[k, y, x]
                out[3] += max(0.0, abs(d - event_centre[k, y, x]) - event_width[k, y, x])
                out[4] += abs(d)
                qx = min(max(x + u[k, y, x, 0], 0.0), w - 1.0)
                qy = min(max(y + u[k, y, x, 1], 0.0), h - 1.0)
                j = min(int(np.floor(qx)), w - 2)
                i = min(int(np.floor(qy)), h - 2)
                out[5] += abs(_sample(nxt, i, j, qx - j, qy - i) - L[k, y, x])
    for k in range(n_k + 1):
        for y in range(h):
            for x in range(w):
                if x < w - 1:
                    out[1] += huber(L[k, y, x + 1] - L[k, y, x], eps_l)
                if y < h - 1:
                    out[1] += huber(L[k, y + 1, x] - L[k, y, x], eps_l)


@numba.njit(cache=True, nogil=True)
def bin_events(x, y, t, p, t_start, slice_length, n_k, h, w, out_signed, out_count):
    """Signed event sums and event counts per slice and pixel.

    Slice ``k`` holds the events of ``(t_start + k s, t_start + (k + 1) s]``; events
    outside ``(t_start, t_start + n_k s]`` are skipped. ``out_*`` (K, H, W) float64, zeroed here.
    """
    out_signed[:] = 0.0
    out_count[:] = 0.0
    for e in range(t.shape[0]):
        rel = (t[e] - t_start) / slice_length
        k = int(np.ceil(rel)) - 1
        if k < 0 or k >= n_k or rel <= 0.0:
            continue
        out_signed[k, y[e], x[e]] += 1.0 if p[e] > 0 else -1.0
        out_count[k, y[e], x[e]] += 1.0
