"""The base rows of inverse dynamics, from the tree walk of the contact kinematics.

Eq. (25) needs ``tau_b = RNEA(q, qdot, q''*)[:n]``. The compiled walk that gives
the contact Jacobians (`cfest.world_kinematics`) also gives, for every body
with mass, its centre of mass ``x``, twist ``[v_O; ω]``, bias acceleration (the
spatial acceleration with every joint acceleration 0) and orientation ``R``;
`cfest.contact_kinematics.contact_kinematics` asks for them with
``dynamics=True``. With those, `base_rows` needs no second walk. Per sample,
in world axes at the world origin:

    a_i = bias_i + Σ_{joints j up to i} J_j q''_j      (spatial acceleration of body i)
    ẋ = v_O + ω × x,   ẍ = a_O + α × x + ω × ẋ
    F_i = m (ẍ − g),   τ_i = R (I_c α_b + ω_b × I_c ω_b) + x × F_i,   ω_b = Rᵀω, α_b = Rᵀα
    tau_c = J_cᵀ Σ_{bodies i carried by joint(c)} [F_i; τ_i]

which is RNEA's result written in one frame: the tests check it against
pinocchio's to 1e-9. Models the walk does not cover use pinocchio's RNEA.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numba import njit


@dataclass(frozen=True, slots=True)
class BodyTable:
    """The model's bodies with mass, and its joint tree, as arrays for `base_rows`.

    Attributes:
        joint: (M,) the joint carrying each body. com: (M, 3) its centre of mass
            in that joint's frame [m]. mass: (M,) [kg]. inertia: (M, 3, 3) about
            the centre of mass, joint axes [kg m^2].
        gravity: (3,) [m/s^2]. parent, idx_v, nv_joint: (N,) per joint.
        joint_of_v: (nv,) the joint of each velocity coordinate.
    """

    joint: np.ndarray
    com: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    gravity: np.ndarray
    parent: np.ndarray
    idx_v: np.ndarray
    nv_joint: np.ndarray
    joint_of_v: np.ndarray


def body_table(model: pin.Model) -> BodyTable:
    """`BodyTable` of a pinocchio model (one body per joint, as pinocchio merges them)."""
    joints = [i for i in range(1, model.njoints) if model.inertias[i].mass > 0.0]
    joint_of_v = np.zeros(model.nv, dtype=np.int64)
    for i in range(1, model.njoints):
        jm = model.joints[i]
        joint_of_v[jm.idx_v : jm.idx_v + jm.nv] = i
    return BodyTable(
        joint=np.array(joints, dtype=np.int64),
        com=np.array([model.inertias[i].lever for i in joints]).reshape(-1, 3),
        mass=np.array([model.inertias[i].mass for i in joints]),
        inertia=np.array([model.inertias[i].inertia for i in joints]).reshape(-1, 3, 3),
        gravity=np.array(model.gravity.linear, dtype=float),
        parent=np.array(model.parents, dtype=np.int64),
        idx_v=np.array([max(j.idx_v, 0) for j in model.joints], dtype=np.int64),
        nv_joint=np.array([j.nv if i else 0 for i, j in enumerate(model.joints)], dtype=np.int64),
        joint_of_v=joint_of_v,
    )


def base_rows(
    table: BodyTable,
    J: np.ndarray,
    com_world: np.ndarray,
    twist: np.ndarray,
    bias: np.ndarray,
    rotation: np.ndarray,
    a: np.ndarray,
    n: int,
) -> np.ndarray:
    """(B, n) the first n rows of RNEA at accelerations `a` (B, nv).

    Args:
        table: `body_table` of the model.
        J: (B, 6, nv) world joint Jacobians.
        com_world, twist, bias, rotation: (B, M, ...) of the bodies of `table`,
            in its order (centre of mass [m], twist, bias acceleration, orientation).
    """
    out = np.empty((len(a), n))
    _kernel(
        table.mass, table.inertia, table.gravity, table.joint, table.parent, table.idx_v,
        table.nv_joint, table.joint_of_v, J, com_world, twist, bias, rotation,
        np.ascontiguousarray(a, dtype=float), out,
    )  # fmt: skip
    return out


@njit(cache=True, nogil=True)
def _kernel(
    mass, inertia, gravity, body_joint, parent, idx_v, nv_joint, joint_of_v, J, X, T, A, R, a,
    out,
):  # fmt: skip
    n_joints, n_rows = len(parent), out.shape[1]
    acc = np.zeros((n_joints, 6))  # Σ J_j q''_j up to each joint
    W = np.zeros((n_joints, 6))
    for s in range(len(a)):
        for i in range(1, n_joints):
            lam = parent[i]
            for r in range(6):
                total = acc[lam, r]
                for c in range(idx_v[i], idx_v[i] + nv_joint[i]):
                    total += J[s, r, c] * a[s, c]
                acc[i, r] = total
        for i in range(n_joints):
            for r in range(6):
                W[i, r] = 0.0
        for b in range(len(body_joint)):
            j = body_joint[b]
            m = mass[b]
            x0, x1, x2 = X[s, b, 0], X[s, b, 1], X[s, b, 2]
            w0, w1, w2 = T[s, b, 3], T[s, b, 4], T[s, b, 5]
            e0, e1, e2 = A[s, b, 3] + acc[j, 3], A[s, b, 4] + acc[j, 4], A[s, b, 5] + acc[j, 5]
            v0 = T[s, b, 0] + w1 * x2 - w2 * x1  # ẋ = v_O + ω × x
            v1 = T[s, b, 1] + w2 * x0 - w0 * x2
            v2 = T[s, b, 2] + w0 * x1 - w1 * x0
            a0, a1, a2 = A[s, b, 0] + acc[j, 0], A[s, b, 1] + acc[j, 1], A[s, b, 2] + acc[j, 2]
            f0 = m * (a0 + e1 * x2 - e2 * x1 + w1 * v2 - w2 * v1 - gravity[0])  # m (ẍ − g)
            f1 = m * (a1 + e2 * x0 - e0 * x2 + w2 * v0 - w0 * v2 - gravity[1])
            f2 = m * (a2 + e0 * x1 - e1 * x0 + w0 * v1 - w1 * v0 - gravity[2])
            b0 = R[s, b, 0, 0] * w0 + R[s, b, 1, 0] * w1 + R[s, b, 2, 0] * w2  # ω_b = Rᵀ ω
            b1 = R[s, b, 0, 1] * w0 + R[s, b, 1, 1] * w1 + R[s, b, 2, 1] * w2
            b2 = R[s, b, 0, 2] * w0 + R[s, b, 1, 2] * w1 + R[s, b, 2, 2] * w2
            c0 = R[s, b, 0, 0] * e0 + R[s, b, 1, 0] * e1 + R[s, b, 2, 0] * e2  # α_b = Rᵀ α
            c1 = R[s, b, 0, 1] * e0 + R[s, b, 1, 1] * e1 + R[s, b, 2, 1] * e2
            c2 = R[s, b, 0, 2] * e0 + R[s, b, 1, 2] * e1 + R[s, b, 2, 2] * e2
            I = inertia[b]
            h0 = I[0, 0] * b0 + I[0, 1] * b1 + I[0, 2] * b2  # I_c ω_b
            h1 = I[1, 0] * b0 + I[1, 1] * b1 + I[1, 2] * b2
            h2 = I[2, 0] * b0 + I[2, 1] * b1 + I[2, 2] * b2
            t0 = I[0, 0] * c0 + I[0, 1] * c1 + I[0, 2] * c2 + b1 * h2 - b2 * h1
            t1 = I[1, 0] * c0 + I[1, 1] * c1 + I[1, 2] * c2 + b2 * h0 - b0 * h2
            t2 = I[2, 0] * c0 + I[2, 1] * c1 + I[2, 2] * c2 + b0 * h1 - b1 * h0
            W[j, 0] += f0
            W[j, 1] += f1
            W[j, 2] += f2
            W[j, 3] += (
                R[s, b, 0, 0] * t0 + R[s, b, 0, 1] * t1 + R[s, b, 0, 2] * t2 + x1 * f2 - x2 * f1
            )
            W[j, 4] += (
                R[s, b, 1, 0] * t0 + R[s, b, 1, 1] * t1 + R[s, b, 1, 2] * t2 + x2 * f0 - x0 * f2
            )
            W[j, 5] += (
                R[s, b, 2, 0] * t0 + R[s, b, 2, 1] * t1 + R[s, b, 2, 2] * t2 + x0 * f1 - x1 * f0
            )
        for i in range(n_joints - 1, 0, -1):  # leaves to root: what each joint carries
            lam = parent[i]
            if lam > 0:
                for r in range(6):
                    W[lam, r] += W[i, r]
        for c in range(n_rows):
            j = joint_of_v[c]
            total = 0.0
            for r in range(6):
                total += J[s, r, c] * W[j, r]
            out[s, c] = total
