"""Batched solves of tiny full-rank systems by Householder QR, compiled.

Eq. (25) and the stance-joint accelerations of eq. (3) are a least-squares or
minimum-norm problem of a few unknowns at every sample. numpy's batched
``qr`` and ``solve`` spend most of their time in per-call and per-sample
overhead at this size; `full_rank_solve` runs one numba kernel over the batch.

Tall or square ``A`` (p >= m): ``A = Q R``, ``x = R⁻¹ Qᵀ b`` (least squares).
Wide ``A`` (p < m): ``Aᵀ = Q R``, ``x = Q R⁻ᵀ b`` (minimum norm). Unlike the
normal equations this does not square the condition number. A sample whose
``R`` has a diagonal entry below `COND_TOL` times its largest is flagged, and
its ``x`` is left at 0 for the caller to solve another way.
"""

from __future__ import annotations

import numpy as np
from numba import njit

COND_TOL = 1e-6  # R diagonal ratio below this: the caller's fallback solves the sample


def full_rank_solve(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Batched ``A⁺ b`` for full-rank A (B, p, m), flagging ill-conditioned samples.

    Returns:
        x (B, m), and bad (B,) bool where R is too close to singular to trust
        (x is 0 there).
    """
    A = np.ascontiguousarray(A, dtype=float)
    b = np.ascontiguousarray(b, dtype=float)
    x = np.zeros((A.shape[0], A.shape[2]))
    bad = np.zeros(A.shape[0], dtype=np.bool_)
    if A.shape[0]:
        _solve_batch(A, b, COND_TOL, x, bad)
    return x, bad


@njit(cache=True)
def _solve_batch(A, b, tol, x, bad):
    p, m = A.shape[1], A.shape[2]
    W, V = np.empty((max(p, m), min(p, m))), np.empty((min(p, m), max(p, m)))
    y, xs = np.empty(max(p, m)), np.empty(max(p, m))
    for s in range(A.shape[0]):
        if solve_one(A[s], p, m, b[s], tol, W, V, y, xs):
            for i in range(m):
                x[s, i] = xs[i]
        else:
            bad[s] = True


@njit(cache=True, inline="always")
def solve_one(A, p, m, b, tol, W, V, y, x):
    """``x[:m] = A[:p, :m]⁺ b[:p]`` for one sample; False (x unspecified) where R is too
    close to singular. Scratch: `W` (max(p, m), min(p, m)) and `V` (min(p, m),
    max(p, m)), exactly (they hold R and the reflectors); `y` and `x` of at least
    max(p, m)."""
    tall = p >= m
    rows, cols = (p, m) if tall else (m, p)
    for i in range(rows):
        for j in range(cols):
            W[i, j] = A[i, j] if tall else A[j, i]
    _householder(W, V)
    big, small = 0.0, np.inf
    for k in range(cols):
        d = abs(W[k, k])
        big, small = max(big, d), min(small, d)
    if small <= tol * big:
        return False
    yy = y[:rows]
    if tall:  # R x = (Qᵀ b)[:m]
        for i in range(rows):
            yy[i] = b[i]
        _apply_transpose(V, yy)
        for i in range(cols - 1, -1, -1):
            acc = yy[i]
            for j in range(i + 1, cols):
                acc -= W[i, j] * x[j]
            x[i] = acc / W[i, i]
    else:  # Rᵀ z = b, then x = Q [z; 0]
        for i in range(cols):
            acc = b[i]
            for j in range(i):
                acc -= W[j, i] * yy[j]
            yy[i] = acc / W[i, i]
        for i in range(cols, rows):
            yy[i] = 0.0
        _apply(V, yy)
        for i in range(rows):
            x[i] = yy[i]
    return True


@njit(cache=True, inline="always")
def _householder(W, V):
    """In-place QR of W (r, c), r >= c: R in the upper triangle, reflectors in V."""
    r, c = W.shape
    for k in range(c):
        norm = 0.0
        for i in range(k, r):
            norm += W[i, k] * W[i, k]
        norm = np.sqrt(norm)
        alpha = -norm if W[k, k] >= 0.0 else norm
        vnorm = 0.0
        for i in range(k, r):
            V[k, i] = W[i, k]
        V[k, k] -= alpha
        for i in range(k, r):
            vnorm += V[k, i] * V[k, i]
        if vnorm == 0.0:  # the column is already zero below the diagonal
            for i in range(k, r):
                V[k, i] = 0.0
            continue
        scale = 2.0 / vnorm
        for j in range(k, c):
            dot = 0.0
            for i in range(k, r):
                dot += V[k, i] * W[i, j]
            dot *= scale
            for i in range(k, r):
                W[i, j] -= dot * V[k, i]


@njit(cache=True, inline="always")
def _reflect(V, k, y):
    r = V.shape[1]
    vnorm, dot = 0.0, 0.0
    for i in range(k, r):
        vnorm += V[k, i] * V[k, i]
        dot += V[k, i] * y[i]
    if vnorm == 0.0:
        return
    dot *= 2.0 / vnorm
    for i in range(k, r):
        y[i] -= dot * V[k, i]


@njit(cache=True, inline="always")
def _apply_transpose(V, y):
    """y ← Qᵀ y = H_c ... H_1 y."""
    for k in range(V.shape[0]):
        _reflect(V, k, y)


@njit(cache=True, inline="always")
def _apply(V, y):
    """y ← Q y = H_1 ... H_c y."""
    for k in range(V.shape[0] - 1, -1, -1):
        _reflect(V, k, y)
