"""The compiled small solves against numpy's least squares and pseudo-inverse."""

from __future__ import annotations

import numpy as np
import pytest

from cfest.small_solve import full_rank_solve


@pytest.mark.parametrize("shape", [(3, 2), (3, 3), (6, 4), (2, 6), (5, 9), (1, 3), (4, 1)])
def test_full_rank_solve_equals_pinv(shape):
    """Least squares (tall) and minimum norm (wide) equal pinv(A) b to 1e-10."""
    rng = np.random.default_rng(sum(shape))
    A = rng.normal(size=(200, *shape)) * rng.uniform(0.1, 10.0, size=(200, 1, 1))
    b = rng.normal(size=(200, shape[0]))
    x, bad = full_rank_solve(A, b)
    expected = np.einsum("bij,bj->bi", np.linalg.pinv(A), b)
    assert not np.any(bad)
    assert np.max(np.abs(x - expected)) < 1e-10 * max(1.0, np.max(np.abs(expected)))


def test_rank_deficient_samples_are_flagged():
    """A sample with a dependent column is flagged and left at 0; the others are solved."""
    rng = np.random.default_rng(4)
    A = rng.normal(size=(5, 4, 2))
    A[2, :, 1] = 3.0 * A[2, :, 0]
    b = rng.normal(size=(5, 4))
    x, bad = full_rank_solve(A, b)
    assert bad.tolist() == [False, False, True, False, False]
    assert np.all(x[2] == 0.0)
    fine = ~bad
    expected = np.einsum("bij,bj->bi", np.linalg.pinv(A[fine]), b[fine])
    assert np.max(np.abs(x[fine] - expected)) < 1e-10


def test_empty_batch():
    """No samples give empty results."""
    x, bad = full_rank_solve(np.zeros((0, 3, 2)), np.zeros((0, 3)))
    assert x.shape == (0, 2) and bad.shape == (0,)
