"""The stance-joint accelerations of eq. (3) and the base rows ``G = J_pCᵀ``, compiled.

`constraint_rows` does, for a batch of samples, what
`cfest.estimate.constraint_consistent_acceleration` describes, one sample at a
time in one numba kernel: for each limb block of the sample's stance pattern
(stance contacts sharing joints are one block), the contact point Jacobians
``J = J_lin − [p]× J_ang`` over the block's columns (`cfest.contact_kinematics`),
the drift ``a_lin + α × p + ω × v_c`` from the contact body's twist and bias
acceleration, then the minimum-norm (or least-squares) solve

    J_θC θ_C'' = −(J_pC p'' + drift)

by Householder QR (`cfest.small_solve`). No (B, 3k, nv) array is formed. A
sample whose QR is too close to singular is flagged; the caller solves it with
the SVD pseudo-inverse instead.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numba import njit

from cfest.small_solve import COND_TOL, solve_one


class BlockTable:
    """Stance patterns and their limb blocks as flat arrays, for `constraint_rows`.

    Attributes:
        block_start: (P + 1,) pattern p's blocks are ``block_start[p]:block_start[p+1]``.
        member_start, members: block b's contacts are ``members[member_start[b]:member_start[b+1]]``.
        joint_start, joints: block b's joint columns in v, likewise.
    """

    def __init__(self, blocks: Sequence[Sequence[tuple[Sequence[int], np.ndarray]]]) -> None:
        flat = [block for pattern in blocks for block in pattern]
        self.block_start = np.cumsum([0, *(len(p) for p in blocks)]).astype(np.int64)
        self.member_start = np.cumsum([0, *(len(m) for m, _ in flat)]).astype(np.int64)
        self.members = np.array([c for m, _ in flat for c in m], dtype=np.int64)
        self.joint_start = np.cumsum([0, *(len(j) for _, j in flat)]).astype(np.int64)
        self.joints = np.array([c for _, j in flat for c in j], dtype=np.int64)


def constraint_rows(
    kin, a: np.ndarray, n: int, pattern: np.ndarray, table: BlockTable
) -> tuple[np.ndarray, np.ndarray]:
    """Stance-joint accelerations into `a`, and each contact's base rows, for a batch.

    Args:
        kin: `cfest.contact_kinematics.ContactKinematics` of the B samples (with rates).
        a: (B, nv) accelerations: base and swing joints set; the stance joints
            of each sample's blocks are written.
        n: Base coordinates.
        pattern: (B,) each sample's pattern in `table`.
        table: The patterns' limb blocks.

    Returns:
        G (B, n, 3C): ``J_pCᵀ`` of every contact, 0 for contacts in no block,
        and bad (B,) bool: samples whose solve was too close to singular (their
        stance joints are left as they were).
    """
    b, c = kin.centre_world.shape[:2]
    G = np.zeros((b, n, 3 * c))
    bad = np.zeros(b, dtype=np.bool_)
    _kernel(
        kin.joint_jacobian_world,
        kin.contact_twist,
        kin.contact_bias,
        kin.centre_world,
        np.asarray(kin.radius, dtype=float),
        kin.support,
        n,
        pattern,
        table.block_start,
        table.member_start,
        table.members,
        table.joint_start,
        table.joints,
        COND_TOL,
        a,
        G,
        bad,
    )
    return G, bad


@njit(cache=True, nogil=True)
def _kernel(
    J, twist, bias, centre, radius, support, n, pattern, block_start, member_start, members,
    joint_start, joints, tol, a, G, bad,
):  # fmt: skip
    nv, n_contacts = J.shape[2], centre.shape[1]
    size = max(3 * n_contacts, nv)
    Ab = np.empty((3 * n_contacts, nv))  # the block's J_θC
    rhs = np.empty(3 * n_contacts)
    y = np.empty(size)
    x = np.empty(size)
    p, drift, vc = np.empty(3), np.empty(3), np.empty(3)
    for s in range(len(pattern)):
        q = pattern[s]
        for blk in range(block_start[q], block_start[q + 1]):
            m0, m1 = member_start[blk], member_start[blk + 1]
            j0, j1 = joint_start[blk], joint_start[blk + 1]
            rows, nj = 3 * (m1 - m0), j1 - j0
            for i in range(m1 - m0):
                cc = members[m0 + i]
                for r in range(3):
                    p[r] = centre[s, cc, r]
                p[2] -= radius[cc]
                # drift = a_lin + α × p + ω × (v_O + ω × centre)
                w0, w1, w2 = twist[s, cc, 3], twist[s, cc, 4], twist[s, cc, 5]
                c0, c1, c2 = centre[s, cc, 0], centre[s, cc, 1], centre[s, cc, 2]
                vc[0] = twist[s, cc, 0] + w1 * c2 - w2 * c1
                vc[1] = twist[s, cc, 1] + w2 * c0 - w0 * c2
                vc[2] = twist[s, cc, 2] + w0 * c1 - w1 * c0
                e0, e1, e2 = bias[s, cc, 3], bias[s, cc, 4], bias[s, cc, 5]
                drift[0] = bias[s, cc, 0] + e1 * p[2] - e2 * p[1] + w1 * vc[2] - w2 * vc[1]
                drift[1] = bias[s, cc, 1] + e2 * p[0] - e0 * p[2] + w2 * vc[0] - w0 * vc[2]
                drift[2] = bias[s, cc, 2] + e0 * p[1] - e1 * p[0] + w0 * vc[1] - w1 * vc[0]
                for r in range(3):
                    rhs[3 * i + r] = -drift[r]
                for col in range(n):  # base columns: G, and J_pC p'' into the right side
                    if support[cc, col]:
                        jx, jy, jz = _point_column(J, s, col, p)
                    else:
                        jx, jy, jz = 0.0, 0.0, 0.0
                    G[s, col, 3 * cc], G[s, col, 3 * cc + 1], G[s, col, 3 * cc + 2] = jx, jy, jz
                    rhs[3 * i] -= jx * a[s, col]
                    rhs[3 * i + 1] -= jy * a[s, col]
                    rhs[3 * i + 2] -= jz * a[s, col]
                for jj in range(nj):
                    col = joints[j0 + jj]
                    if support[cc, col]:
                        jx, jy, jz = _point_column(J, s, col, p)
                    else:
                        jx, jy, jz = 0.0, 0.0, 0.0
                    Ab[3 * i, jj], Ab[3 * i + 1, jj], Ab[3 * i + 2, jj] = jx, jy, jz
            W = np.empty((max(rows, nj), min(rows, nj)))  # QR scratch, exactly sized
            V = np.empty((min(rows, nj), max(rows, nj)))
            if not solve_one(Ab, rows, nj, rhs, tol, W, V, y, x):
                bad[s] = True
                continue
            for jj in range(nj):
                a[s, joints[j0 + jj]] = x[jj]


@njit(cache=True, inline="always")
def _point_column(J, s, col, p):
    """Column `col` of the world-aligned Jacobian of the body point at p: ``J_lin − p × J_ang``."""
    ax, ay, az = J[s, 3, col], J[s, 4, col], J[s, 5, col]
    return (
        J[s, 0, col] - (p[1] * az - p[2] * ay),
        J[s, 1, col] - (p[2] * ax - p[0] * az),
        J[s, 2, col] - (p[0] * ay - p[1] * ax),
    )
