"""Compiled per-sample recursions behind `cfest.filtering`.

Two problems, each run sample by sample over float64 C-contiguous arrays:

* `switching_smoother`: the Kalman filter with measurement rows that come and
  go, applied one scalar row at a time, then the RTS smoother. Its forward
  pass keeps only the posterior covariances (upper triangles) for the
  backward pass, which recomputes each prior covariance from them.
* `pieces_means` and `pieces_stds`: filter and smoother of pieces that all
  start from one prior, so that the gains and covariances depend only on the
  samples since the piece's start; they are computed once (`cfest.filtering`)
  and indexed by ``min(samples since start, steady)``.

In `switching_smoother` and `pieces_means` the state dimension ``n`` is a
compile-time constant, the length of the ``tag`` argument (a tuple of n
zeros, whose length is part of its type): the small loops over states are
then unrolled, about twice as fast as loops of unknown length. They are
compiled once per ``n`` and cached; `pieces_stds`, which runs only the first
and last samples of most pieces, takes ``n`` at run time and is compiled once.
The loops copy element by element, without slice assignments: those cost
nothing to run but seconds to compile.

Symbols: ``F`` transition, ``Q`` process noise, ``P`` posterior covariance,
``P⁻`` prior covariance, ``C`` RTS gain, ``n`` states, ``K`` channels.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def switching_smoother(F, Q, H, r, z, available, x0, P0, causal, tag):
    """Filter (and RTS-smooth) K channels that share a model with switching rows.

    Per sample: ``x ← F x``, ``P ← F P Fᵀ + Q``; then for each available row
    ``h`` with variance ``ρ``, in turn: ``p = P h``, ``g = p / (hᵀp + ρ)``,
    ``x ← x + g (z − hᵀx)``, ``P ← P − g pᵀ``. The backward pass is
    `_switching_backward`.

    Args:
        F: (n, n) transition. Q: (n, n) process noise.
        H: (m, n) measurement rows. r: (T, m) their noise variances.
        z: (T, K, m) measurements, read only where available.
        available: (T, m) bool.
        x0: (K, n) state before the first sample. P0: (n, n) its covariance.
        causal: Forward filter only.
        tag: A tuple of n zeros: its length is part of the type, so that the
            state dimension n is a compile-time constant.

    Returns:
        (T, K, n) means and (T, n) stds.
    """
    n = len(tag)
    t, n_ch, m = z.shape
    mean, std = np.empty((t, n_ch, n)), np.empty((t, n))
    packed = np.empty((0 if causal else t, n * (n + 1) // 2))  # upper triangles of P
    P, FP, x = P0.copy(), np.empty((n, n)), x0.copy()
    ph, g = np.empty(n), np.empty(n)
    for k in range(t):
        _predict_cov(F, Q, P, FP, P, n)
        for c in range(n_ch):
            _predict_mean(F, x, c, g, n)
        for i in range(m):
            if available[k, i]:
                _update_row(P, H, i, r[k, i], ph, g, x, z, k, n)
        for c in range(n_ch):
            for i in range(n):
                mean[k, c, i] = x[c, i]
        for i in range(n):
            std[k, i] = np.sqrt(P[i, i])
        if not causal:
            _pack(P, packed, k, n)
    if not causal and t > 0:
        _switching_backward(F, Q, packed, mean, std, n)
    return mean, std


@njit(cache=True, inline="always")
def _predict_mean(F, x, c, tmp, n):
    """``x[c] ← F x[c]``."""
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += F[i, j] * x[c, j]
        tmp[i] = s
    for i in range(n):
        x[c, i] = tmp[i]


@njit(cache=True, inline="always")
def _update_row(P, H, row, rho, ph, g, x, z, k, n):
    """Measurement row ``H[row]`` of sample k on the covariance `P` and the means ``x`` (K, n)."""
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += P[i, j] * H[row, j]
        ph[i] = s
    s = 0.0
    for i in range(n):
        s += H[row, i] * ph[i]
    s += rho
    for i in range(n):
        g[i] = ph[i] / s
    for i in range(n):
        for j in range(i, n):
            P[i, j] -= g[i] * ph[j]
            P[j, i] = P[i, j]
    for c in range(x.shape[0]):
        innov = z[k, c, row]
        for j in range(n):
            innov -= H[row, j] * x[c, j]
        for i in range(n):
            x[c, i] += g[i] * innov


@njit(cache=True)
def _switching_backward(F, Q, packed, mean, std, n):
    """RTS pass in place over the filtered means; `std` gets the smoothed stds.

    Backward from ``xˢ_T = x_T``: ``Cₖ = Pₖ Fᵀ (P⁻ₖ₊₁)⁻¹`` (a solve with the
    symmetric ``P⁻ₖ₊₁``), ``xˢₖ = xₖ + Cₖ (xˢₖ₊₁ − F xₖ)``,
    ``Pˢₖ = Pₖ + Cₖ (Pˢₖ₊₁ − P⁻ₖ₊₁) Cₖᵀ``.
    """
    t, n_ch = mean.shape[0], mean.shape[1]
    P, FP, Pp = np.empty((n, n)), np.empty((n, n)), np.empty((n, n))
    Ps, D, E, C = np.empty((n, n)), np.empty((n, n)), np.empty((n, n)), np.empty((n, n))
    d = np.empty(n)
    _unpack(packed, t - 1, Ps, n)
    for k in range(t - 2, -1, -1):
        _unpack(packed, k, P, n)
        _predict_cov(F, Q, P, FP, Pp, n)
        _solve_rts_gain(Pp, FP, D, C, n)
        for c in range(n_ch):
            _rts_mean(F, C, mean, k, c, d, n)
        for i in range(n):
            for j in range(n):
                D[i, j] = Ps[i, j] - Pp[i, j]
        _congruence(C, D, P, E, Ps, n)
        for i in range(n):
            std[k, i] = np.sqrt(Ps[i, i])


@njit(cache=True, inline="always")
def _pack(P, packed, k, n):
    """The upper triangle of `P` into ``packed[k]``."""
    q = 0
    for i in range(n):
        for j in range(i, n):
            packed[k, q] = P[i, j]
            q += 1


@njit(cache=True, inline="always")
def _unpack(packed, k, P, n):
    """`P` from the upper triangle ``packed[k]``."""
    q = 0
    for i in range(n):
        for j in range(i, n):
            P[i, j] = packed[k, q]
            P[j, i] = packed[k, q]
            q += 1


@njit(cache=True, inline="always")
def _predict_cov(F, Q, P, FP, out, n):
    """``FP = F P`` and ``out = FP Fᵀ + Q`` (symmetric, n × n; `out` may be `P`)."""
    _congruence(F, P, Q, FP, out, n)


@njit(cache=True, inline="always")
def _solve_rts_gain(Pp, FP, A, C, n):
    """``C = (P⁻⁻¹ F P)ᵀ``: Gaussian elimination with partial pivoting; `FP` is overwritten.

    ``P⁻`` is symmetric, so ``C = P Fᵀ P⁻⁻¹`` is the transpose of the solution.
    """
    for i in range(n):
        for j in range(n):
            A[i, j] = Pp[i, j]
    for col in range(n):
        piv = col
        for i in range(col + 1, n):
            if abs(A[i, col]) > abs(A[piv, col]):
                piv = i
        for j in range(n):
            A[col, j], A[piv, j] = A[piv, j], A[col, j]
            FP[col, j], FP[piv, j] = FP[piv, j], FP[col, j]
        for i in range(col + 1, n):
            f = A[i, col] / A[col, col]
            for j in range(col + 1, n):
                A[i, j] -= f * A[col, j]
            for j in range(n):
                FP[i, j] -= f * FP[col, j]
    for col in range(n - 1, -1, -1):
        for j in range(n):
            s = FP[col, j]
            for i in range(col + 1, n):
                s -= A[col, i] * FP[i, j]
            FP[col, j] = s / A[col, col]
            C[j, col] = FP[col, j]


@njit(cache=True, inline="always")
def _congruence(C, D, P, E, out, n):
    """``E = C D`` and ``out = P + E Cᵀ`` (symmetric, n × n; `out` may be `D`, not `P`)."""
    for i in range(n):
        for j in range(n):
            s = 0.0
            for k in range(n):
                s += C[i, k] * D[k, j]
            E[i, j] = s
    for i in range(n):
        for j in range(i, n):
            s = 0.0
            for k in range(n):
                s += E[i, k] * C[j, k]
            out[i, j] = P[i, j] + s
            out[j, i] = out[i, j]


@njit(cache=True, nogil=True)
def pieces_means(F, h, gains, C, x0, z, edges, causal, tag):
    """Filter (and RTS-smooth) K channels of scalar measurements, restarted at `edges`.

    In piece ``[a, b)`` at sample ``k``, with ``j = min(k − a, steady)``:
    ``x⁻ = F xₖ₋₁``, ``xₖ = x⁻ + gⱼ (zₖ − hᵀx⁻)`` from ``x₀`` of the piece;
    backward ``xˢₖ = xₖ + Cⱼ (xˢₖ₊₁ − F xₖ)`` from ``xˢ_{b−1} = x_{b−1}``.

    Args:
        F: (n, n) transition. h: (n,) measurement row.
        gains: (L, n) filter gains, the last one steady (``steady = L − 1``).
        C: (L, n, n) RTS gains ``Pⱼ Fᵀ (F Pⱼ Fᵀ + Q)⁻¹``.
        x0: (pieces, K, n) state before each piece. z: (T, K) measurements.
        edges: (pieces + 1,) int64 piece boundaries, from 0 to T.
        causal: Forward filter only.
        tag: A tuple of n zeros: its length is part of the type, so that the
            state dimension n is a compile-time constant.

    Returns:
        (T, K, n) means.
    """
    n = len(tag)
    t, n_ch = z.shape
    steady = gains.shape[0] - 1
    mean = np.empty((t, n_ch, n))
    x, tmp = np.empty((n_ch, n)), np.empty(n)
    for p in range(len(edges) - 1):
        a, b = edges[p], edges[p + 1]
        for c in range(n_ch):
            for i in range(n):
                x[c, i] = x0[p, c, i]
        for k in range(a, b):
            j = min(k - a, steady)
            for c in range(n_ch):
                innov = z[k, c]
                for i in range(n):
                    s = 0.0
                    for l in range(n):
                        s += F[i, l] * x[c, l]
                    tmp[i] = s
                    innov -= h[i] * s
                for i in range(n):
                    x[c, i] = tmp[i] + gains[j, i] * innov
                    mean[k, c, i] = x[c, i]
        if not causal:
            _pieces_backward(F, C, mean, a, b, steady, tmp, n)
    return mean


@njit(cache=True, inline="always")
def _rts_mean(F, C, mean, k, c, tmp, n):
    """RTS step of channel c: ``mean[k, c] += C (mean[k + 1, c] − F mean[k, c])``."""
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += F[i, j] * mean[k, c, j]
        tmp[i] = mean[k + 1, c, i] - s
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += C[i, j] * tmp[j]
        mean[k, c, i] += s


@njit(cache=True, inline="always")
def _pieces_backward(F, C, mean, a, b, steady, tmp, n):
    """RTS pass over the filtered means of piece ``[a, b)``, in place."""
    for k in range(b - 2, a - 1, -1):
        Ck = C[min(k - a, steady)]
        for c in range(mean.shape[1]):
            _rts_mean(F, Ck, mean, k, c, tmp, n)


@njit(cache=True)
def pieces_stds(p_post, p_pred, C, edges, tol):
    """(T, n) smoothed stds of the pieces of `pieces_means`.

    ``Pˢₖ = Pⱼ + Cⱼ (Pˢₖ₊₁ − P⁻ⱼ) Cⱼᵀ`` backward from ``Pˢ_{b−1} = P_{b−1}``,
    ``P⁻ⱼ = F Pⱼ Fᵀ + Q`` (`_piece_stds`). Going back from the end with the
    steady gains, it settles after some samples, stays there until the
    filter's transient and then runs the transient: every piece long enough
    for that has the same front and tail, copied from the longest piece;
    shorter ones run alone.

    Args:
        p_post: (L, n, n) posterior covariances, the last one steady.
        p_pred: (L, n, n) ``F Pⱼ Fᵀ + Q``. C: (L, n, n) RTS gains.
        edges: (pieces + 1,) int64 piece boundaries.
        tol: Relative change per step below which the smoothed covariance is settled.
    """
    n = p_post.shape[1]
    pieces, steady = len(edges) - 1, p_post.shape[0] - 1
    std = np.empty((edges[pieces], n))
    ref = 0  # the longest piece, first
    for p in range(pieces):
        if edges[p + 1] - edges[p] > edges[ref + 1] - edges[ref]:
            ref = p
    settle = -1
    for q in range(pieces):
        p = ref if q == 0 else (q - 1 if q <= ref else q)
        a, b = edges[p], edges[p + 1]
        if q == 0 or settle < 0 or b - a - 1 <= steady or b - a - 1 - settle < steady:
            m = _piece_stds(p_post, p_pred, C, tol, std, a, b)
            settle = m if q == 0 else settle
        else:
            al, bl = edges[ref], edges[ref + 1]
            for k in range(a, b):
                if k < a + steady:  # front
                    src = al + k - a
                elif k < b - 1 - settle:  # the settled middle
                    src = bl - 1 - settle
                else:  # tail
                    src = bl - (b - k)
                for i in range(n):
                    std[k, i] = std[src, i]
    return std


@njit(cache=True)
def _piece_stds(p_post, p_pred, C, tol, std, a, b):
    """Smoothed stds of piece ``[a, b)`` into `std`; the steps back from the end to settle.

    Returns -1 where the covariance did not settle before the filter's transient.
    """
    n = p_post.shape[1]
    t, steady = b - a, p_post.shape[0] - 1
    first_tv = min(steady, t - 1)  # the gains vary before this sample
    Ps = p_post[min(t - 1, steady)].copy()
    D, E, new = np.empty((n, n)), np.empty((n, n)), np.empty((n, n))
    for i in range(n):
        std[b - 1, i] = np.sqrt(Ps[i, i])
    settle, k = -1, t - 2
    while k >= 0:
        j = steady if k >= first_tv else k
        for i in range(n):
            for l in range(n):
                D[i, l] = Ps[i, l] - p_pred[j, i, l]
        _congruence(C[j], D, p_post[j], E, new, n)
        diff, scale = 0.0, 0.0
        for i in range(n):
            for l in range(n):
                diff = max(diff, abs(new[i, l] - Ps[i, l]))
                scale = max(scale, abs(Ps[i, l]))
                Ps[i, l] = new[i, l]
        for i in range(n):
            std[a + k, i] = np.sqrt(Ps[i, i])
        if k >= first_tv and settle < 0 and diff <= 10.0 * tol * scale:
            settle = t - 1 - k
            for kk in range(first_tv, k):
                for i in range(n):
                    std[a + kk, i] = std[a + k, i]
            k = first_tv
        k -= 1
    return settle
