"""The per-sample solve of `cfest.split.least_squares_forces`, compiled.

For the samples of one contact pattern, `pattern_forces` solves the
full-rank form the pattern's plan chose (``G`` alone, or ``G`` stacked on a
null-space basis of closed form) by Householder QR (`cfest.small_solve`),
checks that the invisible directions taken from the pattern's first sample
hold at every sample, and gives the fit residual ``|G f − b|``. Samples that
fail either check are flagged for the SVD pseudo-inverse.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from cfest.small_solve import COND_TOL, solve_one


def pattern_forces(
    G: np.ndarray,
    b: np.ndarray,
    invisible: np.ndarray,
    stack_invisible: bool,
    points: np.ndarray | None,
    rank_tol: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimum-norm forces of the samples of one pattern, by a full-rank solve.

    Args:
        G: (B, n, m) ``J_pCᵀ``. b: (B, n).
        invisible: (d, m) ``Zᵀ``, the invisible force directions (of the first sample).
        stack_invisible: Solve ``[G; Zᵀ] f = [b; 0]`` (else ``G f = b``, G of full row rank).
        points: (B, 2, 3) contact points: also stack the squeeze direction
            between them (`cfest.split._squeeze`); None: no squeeze row.
        rank_tol: A sample where ``|G Z| > rank_tol |G|`` is flagged.

    Returns:
        f (B, m), residual (B,) ``|G f − b|`` and bad (B,) bool (f, residual
        unspecified there).
    """
    B, _, m = G.shape
    f, residual = np.zeros((B, m)), np.zeros(B)
    bad = np.zeros(B, dtype=np.bool_)
    squeeze = points is not None
    pts = np.ascontiguousarray(points, dtype=float) if squeeze else np.zeros((0, 2, 3))
    _kernel(
        np.ascontiguousarray(G, dtype=float),
        np.ascontiguousarray(b, dtype=float),
        np.ascontiguousarray(invisible, dtype=float),
        stack_invisible,
        squeeze,
        pts,
        COND_TOL,
        rank_tol,
        f,
        residual,
        bad,
    )
    return f, residual, bad


@njit(cache=True, nogil=True)
def _kernel(G, b, Zt, stack, squeeze, points, tol, rank_tol, f, residual, bad):
    B, n, m = G.shape
    d = Zt.shape[0]
    rows = n + (d if stack else 0) + (1 if squeeze else 0)
    M, rhs = np.zeros((rows, m)), np.zeros(rows)
    W, V = np.empty((max(rows, m), min(rows, m))), np.empty((min(rows, m), max(rows, m)))
    y, x = np.empty(max(rows, m)), np.empty(max(rows, m))
    for s in range(B):
        for i in range(n):
            rhs[i] = b[s, i]
            for j in range(m):
                M[i, j] = G[s, i, j]
        r = n
        if stack:
            for i in range(d):
                for j in range(m):
                    M[r, j] = Zt[i, j]
                r += 1
        if squeeze:  # the internal force along the line joining the two contacts
            e0 = points[s, 0, 0] - points[s, 1, 0]
            e1 = points[s, 0, 1] - points[s, 1, 1]
            e2 = points[s, 0, 2] - points[s, 1, 2]
            scale = 1.0 / (np.sqrt(e0 * e0 + e1 * e1 + e2 * e2) * np.sqrt(2.0))
            M[r, 0], M[r, 1], M[r, 2] = e0 * scale, e1 * scale, e2 * scale
            M[r, 3], M[r, 4], M[r, 5] = -e0 * scale, -e1 * scale, -e2 * scale
        if not solve_one(M, rows, m, rhs, tol, W, V, y, x):
            bad[s] = True
            continue
        if d:  # the first sample's invisible directions must hold here too
            gz, gg = 0.0, 0.0
            for i in range(n):
                for j in range(m):
                    gg += G[s, i, j] * G[s, i, j]
                for q in range(d):
                    acc = 0.0
                    for j in range(m):
                        acc += G[s, i, j] * Zt[q, j]
                    gz += acc * acc
            if np.sqrt(gz) > rank_tol * np.sqrt(gg):
                bad[s] = True
                continue
        res = 0.0
        for i in range(n):
            acc = -b[s, i]
            for j in range(m):
                acc += G[s, i, j] * x[j]
            res += acc * acc
        residual[s] = np.sqrt(res)
        for j in range(m):
            f[s, j] = x[j]
