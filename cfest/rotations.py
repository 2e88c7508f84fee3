"""Rotation matrices and quaternions (``x y z w``, pinocchio's order), for arrays of them.

The three conversions an estimate needs, and the cross-product matrix, in numpy:
scipy's `Rotation` gives the same results (the tests compare them), but
importing ``scipy.spatial`` costs a command about 0.2 s, more than these take
on a 10-minute log.
"""

from __future__ import annotations

import numpy as np


def quaternion_matrix(quaternion: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations of (..., 4) quaternions ``x y z w``, normalized first."""
    q = np.asarray(quaternion, dtype=float)
    x, y, z, w = np.moveaxis(q / np.linalg.norm(q, axis=-1, keepdims=True), -1, 0)
    out = np.empty((*q.shape[:-1], 3, 3))
    out[..., 0, 0] = 1.0 - 2.0 * (y * y + z * z)
    out[..., 0, 1] = 2.0 * (x * y - z * w)
    out[..., 0, 2] = 2.0 * (x * z + y * w)
    out[..., 1, 0] = 2.0 * (x * y + z * w)
    out[..., 1, 1] = 1.0 - 2.0 * (x * x + z * z)
    out[..., 1, 2] = 2.0 * (y * z - x * w)
    out[..., 2, 0] = 2.0 * (x * z - y * w)
    out[..., 2, 1] = 2.0 * (y * z + x * w)
    out[..., 2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return out


def matrix_quaternion(rotation: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions ``x y z w`` of (..., 3, 3) rotations.

    Each is computed from the largest of the diagonal entries and the trace,
    the stable choice (Shepperd), as scipy's `Rotation.from_matrix` does, so
    the signs match scipy's too.
    """
    m = np.asarray(rotation, dtype=float)
    flat = m.reshape(-1, 3, 3)
    diagonal = np.diagonal(flat, axis1=1, axis2=2)
    trace = diagonal.sum(axis=1)
    choice = np.argmax(np.column_stack([diagonal, trace]), axis=1)
    q = np.empty((len(flat), 4))
    # The trace case for every rotation (most, near the identity), then the others
    q[:, 0] = flat[:, 2, 1] - flat[:, 1, 2]
    q[:, 1] = flat[:, 0, 2] - flat[:, 2, 0]
    q[:, 2] = flat[:, 1, 0] - flat[:, 0, 1]
    q[:, 3] = 1.0 + trace
    for i in range(3):
        rows = np.flatnonzero(choice == i)
        if len(rows) == 0:
            continue
        j, k = (i + 1) % 3, (i + 2) % 3
        r = flat[rows]
        q[rows, i] = 1.0 - trace[rows] + 2.0 * r[:, i, i]
        q[rows, j] = r[:, j, i] + r[:, i, j]
        q[rows, k] = r[:, k, i] + r[:, i, k]
        q[rows, 3] = r[:, k, j] - r[:, j, k]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q.reshape((*m.shape[:-2], 4))


def rotation_onto_z(direction: np.ndarray) -> np.ndarray:
    """(3, 3) the smallest rotation that maps `direction` onto +z (no yaw about it).

    Rodrigues' formula about ``direction × z``; a direction along -z turns
    half a turn about y, as scipy's `Rotation.align_vectors` does.
    """
    u = np.asarray(direction, dtype=float)
    u = u / np.linalg.norm(u)
    axis = np.cross(u, [0.0, 0.0, 1.0])
    s, c = float(np.linalg.norm(axis)), float(u[2])
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([-1.0, 1.0, -1.0])
    cross = skew(axis / s)
    return np.eye(3) + s * cross + (1.0 - c) * cross @ cross


def skew(x: np.ndarray) -> np.ndarray:
    """(3, 3) ``[x]×``, the matrix of ``y ↦ x × y``."""
    return np.array([[0.0, -x[2], x[1]], [x[2], 0.0, -x[0]], [-x[1], x[0], 0.0]])
