"""Forward kinematics of many samples at once, compiled.

`world_kinematics` gives, for a batch of configurations, what pinocchio's
``computeJointJacobiansTimeVariation`` (or ``computeJointJacobians``) followed by
``updateFramePlacement`` gives for one: the joint Jacobian ``J`` in the world
frame (``data.J``: each joint's motion as a spatial velocity at the world
origin, world axes; linear rows first), its time derivative ``dJ``
(``data.dJ``) and the world positions of some frames. Pinocchio has no batched
form of these, and one call per sample costs about 3.5 us of Python overhead,
more than the arithmetic; here the model's tree is turned once into arrays
(`KinematicTree`) and a numba kernel walks it for every sample.

Per joint ``i`` with parent ``λ(i)``, placement ``λMi`` and motion ``Mj(q)``::

    oMi  = oMλ · λMi · Mj(q)                    (world placement R, p)
    Jcol = [R s_v + p × (R s_w); R s_w]         (motion subspace S = [s_v; s_w], local)
    ov_i = ov_λ + Σ Jcol v                      (body spatial velocity, world)
    dJcol = ov_i ×m Jcol,   [v; w] ×m [v'; w'] = [w × v' + v × w'; w × w']
    oa_i = oa_λ + Σ dJcol v                     (bias acceleration dJ v, world)

as in pinocchio's forward pass. The joints covered are the revolute (about x,
y, z or any axis; about x, y or z also unbounded), prismatic (x, y, z or any axis) and the
free flyer; `kinematic_tree` returns None for a model with any other joint,
and callers fall back to pinocchio. The tests check the kernel against
pinocchio.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numba import njit

_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


REVOLUTE, REVOLUTE_UNBOUNDED, PRISMATIC, FREE_FLYER = range(4)


@dataclass(frozen=True, slots=True)
class KinematicTree:
    """A model's joints as arrays, in pinocchio's (topological) order, universe first.

    Attributes:
        parent: (N,) parent joint index (the universe's own entry is 0).
        kind: (N,) `REVOLUTE`, `REVOLUTE_UNBOUNDED`, `PRISMATIC` or `FREE_FLYER`.
        axis: (N, 3) unit axis in the joint frame (unused for the free flyer).
        idx_q: (N,) first configuration index. idx_v: (N,) first velocity index.
        placement_rotation: (N, 3, 3) and placement_translation: (N, 3) of λMi.
        nv: Velocity dimension.
    """

    parent: np.ndarray
    kind: np.ndarray
    axis: np.ndarray
    idx_q: np.ndarray
    idx_v: np.ndarray
    placement_rotation: np.ndarray
    placement_translation: np.ndarray
    nv: int


def _joint_kind(joint: pin.JointModel) -> tuple[int, tuple[float, float, float]] | None:
    """The kind and axis of a joint the batched pass covers, or None."""
    name = joint.shortname()
    if name == "JointModelFreeFlyer":
        return FREE_FLYER, (0.0, 0.0, 0.0)
    for prefix, kind in (
        ("JointModelRUB", REVOLUTE_UNBOUNDED),
        ("JointModelR", REVOLUTE),
        ("JointModelP", PRISMATIC),
    ):
        suffix = name[len(prefix) :]
        if name.startswith(prefix) and suffix in _AXES:
            return kind, _AXES[suffix]
    unaligned = {
        "JointModelRevoluteUnaligned": REVOLUTE,
        "JointModelPrismaticUnaligned": PRISMATIC,
    }
    if name in unaligned:
        axis = np.asarray(joint.extract().axis, dtype=float)
        return unaligned[name], tuple(axis)  # as pinocchio holds it (it expects a unit axis)
    return None


def kinematic_tree(model: pin.Model) -> KinematicTree | None:
    """The model's tree as arrays, or None if a joint is not one the kernel covers."""
    n = model.njoints
    kind, axis = np.zeros(n, dtype=np.int64), np.zeros((n, 3))
    for i in range(1, n):
        found = _joint_kind(model.joints[i])
        if found is None:
            return None
        kind[i], axis[i] = found
    placements = [model.jointPlacements[i] for i in range(n)]
    return KinematicTree(
        parent=np.array(model.parents, dtype=np.int64),
        kind=kind,
        axis=axis,
        idx_q=np.array([max(j.idx_q, 0) for j in model.joints], dtype=np.int64),
        idx_v=np.array([max(j.idx_v, 0) for j in model.joints], dtype=np.int64),
        placement_rotation=np.array([m.rotation for m in placements]),
        placement_translation=np.array([m.translation for m in placements]),
        nv=model.nv,
    )


def world_kinematics(
    tree: KinematicTree,
    q: np.ndarray,
    v: np.ndarray | None,
    frame_joint: np.ndarray,
    frame_translation: np.ndarray,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """World joint Jacobians, their time derivative and frame positions of a batch.

    Args:
        tree: `kinematic_tree` of the model.
        q: (B, nq) configurations.
        v: (B, nv) velocities, or None to skip the time derivative.
        frame_joint: (F,) parent joint of each frame whose position to return.
        frame_translation: (F, 3) each frame's translation in its parent joint's frame [m].

    Returns:
        (B, 6, nv) ``J``, (B, 6, nv) ``dJ`` (None without `v`), (B, F, 3) frame positions [m].
    """
    b, rates = len(q), v is not None
    J = np.zeros((b, 6, tree.nv))
    dJ = np.zeros((b, 6, tree.nv) if rates else (0, 6, tree.nv))
    placed = _run(tree, q, v, frame_joint, frame_translation, J, dJ, np.zeros((0, 0, 6)))
    return J, (dJ if rates else None), placed


def frame_twists(
    tree: KinematicTree,
    q: np.ndarray,
    v: np.ndarray,
    frame_joint: np.ndarray,
    frame_translation: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """World positions of frames and the spatial velocities of their bodies, no Jacobian formed.

    Returns:
        (B, F, 3) frame positions [m] and (B, F, 6) twists ``[v_O; ω]`` of the
        bodies that carry them (``v_O`` the velocity of the body point at the
        world origin): a point ``p`` of the body moves at ``v_O + ω × p``.
    """
    b, f = len(q), len(frame_joint)
    twist = np.empty((b, f, 6))
    none = np.zeros((0, 6, tree.nv))
    placed = _run(tree, q, v, frame_joint, frame_translation, none, none, twist)
    return placed, twist


def frame_motion(
    tree: KinematicTree,
    q: np.ndarray,
    v: np.ndarray,
    frame_joint: np.ndarray,
    frame_translation: np.ndarray,
    bodies: tuple | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, tuple | None]:
    """`world_kinematics` without ``dJ``: its product with ``v`` per frame instead.

    Args:
        bodies: `cfest.base_dynamics.BodyTable.arrays` of the model: also give
            the base rows of the dynamics, ``h`` and ``M`` (`_base_terms`).

    Returns:
        (B, 6, nv) ``J``, (B, F, 3) frame positions [m], (B, F, 6) twists of
        the frames' bodies (as `frame_twists`), (B, F, 6) their bias
        accelerations ``dJ v`` over the supporting joints (the spatial
        acceleration at the world origin when every joint acceleration is 0),
        and with `bodies` ((B, n) h, (B, n, nv) M), else None.
    """
    b, f = len(q), len(frame_joint)
    J = np.zeros((b, 6, tree.nv))
    twist, bias = np.empty((b, f, 6)), np.empty((b, f, 6))
    none = np.zeros((0, 6, tree.nv))
    terms = None
    if bodies is not None:
        n = bodies[4].shape[0]  # the rows of `deeper`: base coordinates
        terms = (np.zeros((b, n)), np.zeros((b, n, tree.nv)))
    dynamics = None if terms is None else (bodies, *terms)
    placed = _run(tree, q, v, frame_joint, frame_translation, J, none, twist, bias, dynamics)
    return J, placed, twist, bias, terms


def frame_positions_and_jacobian(
    tree: KinematicTree, q: np.ndarray, frame_joint: np.ndarray, frame_translation: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(B, 6, nv) ``J`` and (B, F, 3) frame positions [m]: `world_kinematics` without ``v``."""
    J, _, placed = world_kinematics(tree, q, None, frame_joint, frame_translation)
    return J, placed


def frame_positions(
    tree: KinematicTree, q: np.ndarray, frame_joint: np.ndarray, frame_translation: np.ndarray
) -> np.ndarray:
    """(B, F, 3) world positions of frames [m], nothing else computed."""
    none = np.zeros((0, 6, tree.nv))
    return _run(tree, q, None, frame_joint, frame_translation, none, none, np.zeros((0, 0, 6)))


def _run(
    tree, q, v, frame_joint, frame_translation, J, dJ, twist, bias=None, dynamics=None
) -> np.ndarray:
    placed = np.empty((len(q), len(frame_joint), 3))
    bias = np.zeros((0, 0, 6)) if bias is None else bias
    bodies, h, M = dynamics if dynamics is not None else (_NO_BODIES, np.zeros((0, 0)), J[:0])
    _kernel(
        tree.parent,
        tree.kind,
        tree.axis,
        tree.idx_q,
        tree.idx_v,
        tree.placement_rotation,
        tree.placement_translation,
        np.ascontiguousarray(q, dtype=float),
        np.ascontiguousarray(v if v is not None else np.zeros((0, tree.nv)), dtype=float),
        np.asarray(frame_joint, dtype=np.int64),
        np.ascontiguousarray(frame_translation, dtype=float),
        J,
        dJ,
        placed,
        twist,
        bias,
        bodies,
        h,
        M,
    )
    return placed


@njit(cache=True, nogil=True)
def _kernel(
    parent, kind, axis, idx_q, idx_v, PR, Pt, q, v, frame_joint, frame_t, J, dJ, placed, twist,
    bias, bodies, h, mass_rows,
):  # fmt: skip
    """The tree walk; `J` (B or 0, 6, nv), `dJ`, `twist` and `bias` (B, F, 6), and the
    base terms `h` (B, n) and `mass_rows` (B, n, nv) of `bodies` (`_base_terms`) are
    filled when not empty."""
    n = len(parent)
    store_J, store_dJ, twists, biases = len(J) > 0, len(dJ) > 0, len(twist) > 0, len(bias) > 0
    dynamics = len(h) > 0
    rates = store_dJ or biases or dynamics
    moving = rates or twists
    scratch = np.zeros((6, J.shape[2]))
    R = np.zeros((n, 3, 3))
    p = np.zeros((n, 3))
    ov = np.zeros((n, 6))
    oa = np.zeros((n, 6))
    column = np.empty(6)
    IC, W, y = np.zeros((n, 10)), np.zeros((n, 6)), np.empty(6)  # scratch of `_base_terms`
    A = np.empty((3, 3))
    M = np.empty((3, 3))
    w = np.empty(3)
    for d in range(3):
        R[0, d, d] = 1.0
    for k in range(len(q)):
        Jk = J[k] if store_J else scratch
        for i in range(1, n):
            lam = parent[i]
            # A = R_λ · λR_i, p_i = p_λ + R_λ · λt_i
            for r in range(3):
                for c in range(3):
                    A[r, c] = (
                        R[lam, r, 0] * PR[i, 0, c]
                        + R[lam, r, 1] * PR[i, 1, c]
                        + R[lam, r, 2] * PR[i, 2, c]
                    )
                p[i, r] = (
                    p[lam, r]
                    + R[lam, r, 0] * Pt[i, 0]
                    + R[lam, r, 1] * Pt[i, 1]
                    + R[lam, r, 2] * Pt[i, 2]
                )
            iq, iv = idx_q[i], idx_v[i]
            nvj = 1
            if kind[i] == PRISMATIC:
                R[i] = A
                for r in range(3):
                    s = A[r, 0] * axis[i, 0] + A[r, 1] * axis[i, 1] + A[r, 2] * axis[i, 2]
                    p[i, r] += s * q[k, iq]
                    Jk[r, iv] = s
                    Jk[3 + r, iv] = 0.0
            elif kind[i] == FREE_FLYER:
                _quaternion_matrix(q[k, iq + 3], q[k, iq + 4], q[k, iq + 5], q[k, iq + 6], M)
                _matmul3(A, M, R[i])
                for r in range(3):
                    p[i, r] += A[r, 0] * q[k, iq] + A[r, 1] * q[k, iq + 1] + A[r, 2] * q[k, iq + 2]
                for c in range(3):
                    for r in range(3):
                        w[r] = R[i, r, c]
                        Jk[r, iv + c] = w[r]
                        Jk[3 + r, iv + c] = 0.0
                        Jk[3 + r, iv + 3 + c] = w[r]
                    _cross_into(p[i], w, Jk[:3, iv + 3 + c])
                nvj = 6
            else:
                if kind[i] == REVOLUTE:
                    cq, sq = np.cos(q[k, iq]), np.sin(q[k, iq])
                else:
                    cq, sq = q[k, iq], q[k, iq + 1]
                _axis_matrix(axis[i], cq, sq, M)
                _matmul3(A, M, R[i])
                for r in range(3):
                    w[r] = (
                        R[i, r, 0] * axis[i, 0] + R[i, r, 1] * axis[i, 1] + R[i, r, 2] * axis[i, 2]
                    )
                    Jk[3 + r, iv] = w[r]
                _cross_into(p[i], w, Jk[:3, iv])
            if moving:
                for r in range(6):
                    acc = ov[lam, r]
                    for c in range(iv, iv + nvj):
                        acc += Jk[r, c] * v[k, c]
                    ov[i, r] = acc
            if rates:
                for r in range(6):
                    oa[i, r] = oa[lam, r]
                for c in range(iv, iv + nvj):
                    _motion_cross(ov[i], Jk[:, c], column)
                    for r in range(6):
                        oa[i, r] += column[r] * v[k, c]
                        if store_dJ:
                            dJ[k, r, c] = column[r]
        for f in range(len(frame_joint)):
            j = frame_joint[f]
            for r in range(3):
                placed[k, f, r] = (
                    p[j, r]
                    + R[j, r, 0] * frame_t[f, 0]
                    + R[j, r, 1] * frame_t[f, 1]
                    + R[j, r, 2] * frame_t[f, 2]
                )
            if twists:
                for r in range(6):
                    twist[k, f, r] = ov[j, r]
            if biases:
                for r in range(6):
                    bias[k, f, r] = oa[j, r]
        if dynamics:
            _base_terms(k, parent, kind, idx_v, R, p, ov, oa, Jk, bodies, h, mass_rows, IC, W, y)


_NO_BODIES = (
    np.zeros(0, dtype=np.int64),
    np.zeros(0),
    np.zeros((0, 3)),
    np.zeros((0, 3, 3)),
    np.zeros((0, 0), dtype=np.int64),
    np.zeros(3),
)


@njit(cache=True, nogil=True)
def _base_terms(k, parent, kind, idx_v, R, p, ov, oa, Jk, bodies, h, M, IC, W, y):
    """Sample k's base rows of the dynamics, ``tau_b = h + M q''``, from the walk's state.

    In world axes at the origin, each body with mass (joint j, mass m, centre
    of mass c, inertia I_c) has its centre at ``x = p_j + R_j c`` and the
    spatial inertia ``[[m, −m[x]×], [m[x]×, Ī]]``, ``Ī = R I_c Rᵀ + m (|x|² 1 − x xᵀ)``:
    ten numbers, the mass, the first moment ``m x`` and the symmetric ``Ī``,
    which add up over each joint's subtree to its composite inertia. Then
    ``M[r, c] = J_rᵀ I^C J_c`` with I^C that of the deeper of the two
    coordinates' joints (CRBA), where ``I^C [v; w] = [m v + w × mx; mx × v + Ī w]``.
    ``h`` is RNEA at zero joint acceleration: each body's wrench ``[F; τ_O]``,
    ``F = m (ẍ − g)``, ``τ_O = R (I_c α_b + ω_b × I_c ω_b) + x × F``, from its bias
    acceleration ``oa_j``, summed over the subtree of row r's joint and projected
    on ``J_r``. `IC` (N, 10: m, mx, Ī xx yy zz xy xz yz), `W` (N, 6) and `y` (6,)
    are scratch.
    """
    joint, mass, com, inertia, deeper, gravity = bodies
    n, nv, n_joints = h.shape[1], M.shape[2], len(parent)
    IC[:] = 0.0
    W[:] = 0.0
    for b in range(len(joint)):
        j, m = joint[b], mass[b]
        x0 = p[j, 0] + R[j, 0, 0] * com[b, 0] + R[j, 0, 1] * com[b, 1] + R[j, 0, 2] * com[b, 2]
        x1 = p[j, 1] + R[j, 1, 0] * com[b, 0] + R[j, 1, 1] * com[b, 1] + R[j, 1, 2] * com[b, 2]
        x2 = p[j, 2] + R[j, 2, 0] * com[b, 0] + R[j, 2, 1] * com[b, 1] + R[j, 2, 2] * com[b, 2]
        I = inertia[b]
        # T = I_c Rᵀ, then the six entries of R T = R I_c Rᵀ
        t00 = I[0, 0] * R[j, 0, 0] + I[0, 1] * R[j, 0, 1] + I[0, 2] * R[j, 0, 2]
        t01 = I[0, 0] * R[j, 1, 0] + I[0, 1] * R[j, 1, 1] + I[0, 2] * R[j, 1, 2]
        t02 = I[0, 0] * R[j, 2, 0] + I[0, 1] * R[j, 2, 1] + I[0, 2] * R[j, 2, 2]
        t10 = I[1, 0] * R[j, 0, 0] + I[1, 1] * R[j, 0, 1] + I[1, 2] * R[j, 0, 2]
        t11 = I[1, 0] * R[j, 1, 0] + I[1, 1] * R[j, 1, 1] + I[1, 2] * R[j, 1, 2]
        t12 = I[1, 0] * R[j, 2, 0] + I[1, 1] * R[j, 2, 1] + I[1, 2] * R[j, 2, 2]
        t20 = I[2, 0] * R[j, 0, 0] + I[2, 1] * R[j, 0, 1] + I[2, 2] * R[j, 0, 2]
        t21 = I[2, 0] * R[j, 1, 0] + I[2, 1] * R[j, 1, 1] + I[2, 2] * R[j, 1, 2]
        t22 = I[2, 0] * R[j, 2, 0] + I[2, 1] * R[j, 2, 1] + I[2, 2] * R[j, 2, 2]
        mx0, mx1, mx2 = m * x0, m * x1, m * x2
        xx = mx0 * x0 + mx1 * x1 + mx2 * x2  # m |x|²
        composite = IC[j]
        composite[0] += m
        composite[1] += mx0
        composite[2] += mx1
        composite[3] += mx2
        composite[4] += R[j, 0, 0] * t00 + R[j, 0, 1] * t10 + R[j, 0, 2] * t20 + xx - mx0 * x0
        composite[5] += R[j, 1, 0] * t01 + R[j, 1, 1] * t11 + R[j, 1, 2] * t21 + xx - mx1 * x1
        composite[6] += R[j, 2, 0] * t02 + R[j, 2, 1] * t12 + R[j, 2, 2] * t22 + xx - mx2 * x2
        composite[7] += R[j, 0, 0] * t01 + R[j, 0, 1] * t11 + R[j, 0, 2] * t21 - mx0 * x1
        composite[8] += R[j, 0, 0] * t02 + R[j, 0, 1] * t12 + R[j, 0, 2] * t22 - mx0 * x2
        composite[9] += R[j, 1, 0] * t02 + R[j, 1, 1] * t12 + R[j, 1, 2] * t22 - mx1 * x2
        # the wrench of its motion at zero joint acceleration
        w0, w1, w2 = ov[j, 3], ov[j, 4], ov[j, 5]
        e0, e1, e2 = oa[j, 3], oa[j, 4], oa[j, 5]
        v0 = ov[j, 0] + w1 * x2 - w2 * x1  # ẋ = v_O + ω × x
        v1 = ov[j, 1] + w2 * x0 - w0 * x2
        v2 = ov[j, 2] + w0 * x1 - w1 * x0
        f0 = m * (oa[j, 0] + e1 * x2 - e2 * x1 + w1 * v2 - w2 * v1 - gravity[0])  # m (ẍ − g)
        f1 = m * (oa[j, 1] + e2 * x0 - e0 * x2 + w2 * v0 - w0 * v2 - gravity[1])
        f2 = m * (oa[j, 2] + e0 * x1 - e1 * x0 + w0 * v1 - w1 * v0 - gravity[2])
        b0 = R[j, 0, 0] * w0 + R[j, 1, 0] * w1 + R[j, 2, 0] * w2  # ω_b = Rᵀ ω
        b1 = R[j, 0, 1] * w0 + R[j, 1, 1] * w1 + R[j, 2, 1] * w2
        b2 = R[j, 0, 2] * w0 + R[j, 1, 2] * w1 + R[j, 2, 2] * w2
        c0 = R[j, 0, 0] * e0 + R[j, 1, 0] * e1 + R[j, 2, 0] * e2  # α_b = Rᵀ α
        c1 = R[j, 0, 1] * e0 + R[j, 1, 1] * e1 + R[j, 2, 1] * e2
        c2 = R[j, 0, 2] * e0 + R[j, 1, 2] * e1 + R[j, 2, 2] * e2
        h0 = I[0, 0] * b0 + I[0, 1] * b1 + I[0, 2] * b2  # I_c ω_b
        h1 = I[1, 0] * b0 + I[1, 1] * b1 + I[1, 2] * b2
        h2 = I[2, 0] * b0 + I[2, 1] * b1 + I[2, 2] * b2
        t0 = I[0, 0] * c0 + I[0, 1] * c1 + I[0, 2] * c2 + b1 * h2 - b2 * h1
        t1 = I[1, 0] * c0 + I[1, 1] * c1 + I[1, 2] * c2 + b2 * h0 - b0 * h2
        t2 = I[2, 0] * c0 + I[2, 1] * c1 + I[2, 2] * c2 + b0 * h1 - b1 * h0
        W[j, 0] += f0
        W[j, 1] += f1
        W[j, 2] += f2
        W[j, 3] += R[j, 0, 0] * t0 + R[j, 0, 1] * t1 + R[j, 0, 2] * t2 + x1 * f2 - x2 * f1
        W[j, 4] += R[j, 1, 0] * t0 + R[j, 1, 1] * t1 + R[j, 1, 2] * t2 + x2 * f0 - x0 * f2
        W[j, 5] += R[j, 2, 0] * t0 + R[j, 2, 1] * t1 + R[j, 2, 2] * t2 + x0 * f1 - x1 * f0
    for i in range(n_joints - 1, 0, -1):  # leaves to root: each joint's subtree
        lam = parent[i]
        if lam > 0:
            for r in range(6):
                W[lam, r] += W[i, r]
            for r in range(10):
                IC[lam, r] += IC[i, r]
    for r in range(n):
        jr = deeper[r, r]  # row r's own joint
        acc = 0.0
        for u in range(6):
            acc += Jk[u, r] * W[jr, u]
        h[k, r] = acc
    for c in range(nv):
        last = -1
        for r in range(n):
            d = deeper[r, c]
            if d <= 0:
                continue
            if d != last:  # y = I^C_d J_c
                _inertia_times(IC[d], Jk[:, c], y)
                last = d
            acc = 0.0
            for u in range(6):
                acc += Jk[u, r] * y[u]
            M[k, r, c] = acc


@njit(cache=True, inline="always")
def _inertia_times(ic, s, out):
    """``[m v + w × mx; mx × v + Ī w]``: the composite inertia `ic` (10,) times the motion
    `s` = [v; w] (6,)."""
    m, h0, h1, h2 = ic[0], ic[1], ic[2], ic[3]
    v0, v1, v2, w0, w1, w2 = s[0], s[1], s[2], s[3], s[4], s[5]
    out[0] = m * v0 + w1 * h2 - w2 * h1
    out[1] = m * v1 + w2 * h0 - w0 * h2
    out[2] = m * v2 + w0 * h1 - w1 * h0
    out[3] = h1 * v2 - h2 * v1 + ic[4] * w0 + ic[7] * w1 + ic[8] * w2
    out[4] = h2 * v0 - h0 * v2 + ic[7] * w0 + ic[5] * w1 + ic[9] * w2
    out[5] = h0 * v1 - h1 * v0 + ic[8] * w0 + ic[9] * w1 + ic[6] * w2


@njit(cache=True, inline="always")
def _matmul3(a, b, out):
    for r in range(3):
        for c in range(3):
            out[r, c] = a[r, 0] * b[0, c] + a[r, 1] * b[1, c] + a[r, 2] * b[2, c]


@njit(cache=True, inline="always")
def _cross_into(a, b, out):
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit(cache=True, inline="always")
def _motion_cross(m, x, out):
    """Spatial motion cross product ``[v; w] ×m [v'; w'] = [w × v' + v × w'; w × w']``."""
    out[0] = m[4] * x[2] - m[5] * x[1] + m[1] * x[5] - m[2] * x[4]
    out[1] = m[5] * x[0] - m[3] * x[2] + m[2] * x[3] - m[0] * x[5]
    out[2] = m[3] * x[1] - m[4] * x[0] + m[0] * x[4] - m[1] * x[3]
    out[3] = m[4] * x[5] - m[5] * x[4]
    out[4] = m[5] * x[3] - m[3] * x[5]
    out[5] = m[3] * x[4] - m[4] * x[3]


@njit(cache=True, inline="always")
def _axis_matrix(u, c, s, out):
    """Rotation about unit axis u by the angle of cosine c and sine s (Rodrigues)."""
    t = 1.0 - c
    out[0, 0] = c + t * u[0] * u[0]
    out[0, 1] = t * u[0] * u[1] - s * u[2]
    out[0, 2] = t * u[0] * u[2] + s * u[1]
    out[1, 0] = t * u[0] * u[1] + s * u[2]
    out[1, 1] = c + t * u[1] * u[1]
    out[1, 2] = t * u[1] * u[2] - s * u[0]
    out[2, 0] = t * u[0] * u[2] - s * u[1]
    out[2, 1] = t * u[1] * u[2] + s * u[0]
    out[2, 2] = c + t * u[2] * u[2]


@njit(cache=True, inline="always")
def _quaternion_matrix(x, y, z, w, out):
    """Rotation of the quaternion ``x y z w``, as Eigen's ``toRotationMatrix``."""
    tx, ty, tz = 2.0 * x, 2.0 * y, 2.0 * z
    twx, twy, twz = tx * w, ty * w, tz * w
    txx, txy, txz = tx * x, ty * x, tz * x
    tyy, tyz, tzz = ty * y, tz * y, tz * z
    out[0, 0], out[0, 1], out[0, 2] = 1.0 - (tyy + tzz), txy - twz, txz + twy
    out[1, 0], out[1, 1], out[1, 2] = txy + twz, 1.0 - (txx + tzz), tyz - twx
    out[2, 0], out[2, 1], out[2, 2] = txz - twy, tyz + twx, 1.0 - (txx + tyy)
