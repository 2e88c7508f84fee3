"""Tests of cfest.rotations: the conversions equal scipy's `Rotation`."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cfest.rotations import matrix_quaternion, quaternion_matrix, rotation_onto_z, skew

RNG = np.random.default_rng(7)
QUATERNIONS = RNG.normal(size=(2000, 4)) * RNG.uniform(0.2, 3.0, size=(2000, 1))


def test_quaternion_matrix_equals_scipy_for_unnormalized_quaternions():
    ours = quaternion_matrix(QUATERNIONS)
    np.testing.assert_allclose(ours, Rotation.from_quat(QUATERNIONS).as_matrix(), atol=2e-15)
    assert quaternion_matrix(QUATERNIONS.reshape(40, 50, 4)).shape == (40, 50, 3, 3)


def test_matrix_quaternion_equals_scipy_signs_included():
    """Every branch of the choice (trace and each diagonal entry) and scipy's signs."""
    matrices = Rotation.from_quat(QUATERNIONS).as_matrix()
    half_turns = np.stack(
        [np.eye(3), np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1])]
    )
    for m in (matrices, half_turns):
        np.testing.assert_allclose(
            matrix_quaternion(m), Rotation.from_matrix(m).as_quat(), atol=2e-15
        )
    diagonal = np.diagonal(matrices, axis1=1, axis2=2)
    branch = np.argmax(np.column_stack([diagonal, diagonal.sum(axis=1)]), axis=1)
    assert set(branch) == {0, 1, 2, 3}
    back = matrix_quaternion(matrices.reshape(20, 100, 3, 3))
    np.testing.assert_allclose(quaternion_matrix(back).reshape(-1, 3, 3), matrices, atol=2e-15)


@pytest.mark.parametrize(
    "direction", [*RNG.normal(size=(20, 3)), (0.0, 0.0, 2.0), (0.0, 0.0, -0.5), (1e-14, 0.0, -1.0)]
)
def test_rotation_onto_z_equals_scipy_align_vectors(direction):
    ours = rotation_onto_z(np.array(direction))
    theirs, _ = Rotation.align_vectors([[0.0, 0.0, 1.0]], [direction])
    np.testing.assert_allclose(ours, theirs.as_matrix(), atol=1e-12)
    up = np.asarray(direction) / np.linalg.norm(direction)
    np.testing.assert_allclose(ours @ up, [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(ours @ ours.T, np.eye(3), atol=1e-15)


def test_skew_is_the_cross_product():
    x, y = RNG.normal(size=(2, 3))
    np.testing.assert_allclose(skew(x) @ y, np.cross(x, y), atol=1e-15)
    np.testing.assert_array_equal(skew(x), -skew(x).T)
