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
    rotations: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """`world_kinematics` without ``dJ``: its product with ``v`` per frame instead.

    Returns:
        (B, 6, nv) ``J``, (B, F, 3) frame positions [m], (B, F, 6) twists of
        the frames' bodies (as `frame_twists`), (B, F, 6) their bias
        accelerations ``dJ v`` over the supporting joints (the spatial
        acceleration at the world origin when every joint acceleration is 0),
        and with `rotations` (B, F, 3, 3) the frames' world orientations (else None).
    """
    b, f = len(q), len(frame_joint)
    J = np.zeros((b, 6, tree.nv))
    twist, bias = np.empty((b, f, 6)), np.empty((b, f, 6))
    rotation = np.empty((b, f, 3, 3)) if rotations else None
    none = np.zeros((0, 6, tree.nv))
    placed = _run(tree, q, v, frame_joint, frame_translation, J, none, twist, bias, rotation)
    return J, placed, twist, bias, rotation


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
    tree, q, v, frame_joint, frame_translation, J, dJ, twist, bias=None, rotation=None
) -> np.ndarray:
    placed = np.empty((len(q), len(frame_joint), 3))
    bias = np.zeros((0, 0, 6)) if bias is None else bias
    rotation = np.zeros((0, 0, 3, 3)) if rotation is None else rotation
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
        rotation,
    )
    return placed


@njit(cache=True, nogil=True)
def _kernel(
    parent, kind, axis, idx_q, idx_v, PR, Pt, q, v, frame_joint, frame_t, J, dJ, placed, twist,
    bias, rotation,
):  # fmt: skip
    """The tree walk; `J` (B or 0, 6, nv), `dJ`, `twist` and `bias` (B, F, 6) and
    `rotation` (B, F, 3, 3) are filled when not empty."""
    n = len(parent)
    store_J, store_dJ, twists, biases = len(J) > 0, len(dJ) > 0, len(twist) > 0, len(bias) > 0
    rotations = len(rotation) > 0
    rates = store_dJ or biases
    moving = rates or twists
    scratch = np.zeros((6, J.shape[2]))
    R = np.zeros((n, 3, 3))
    p = np.zeros((n, 3))
    ov = np.zeros((n, 6))
    oa = np.zeros((n, 6))
    column = np.empty(6)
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
            if rotations:
                for r in range(3):
                    for c in range(3):
                        rotation[k, f, r, c] = R[j, r, c]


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
