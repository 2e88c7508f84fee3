"""Per-contact forces from generalized forces: least squares, observability, splits.

Every estimator here ends with the same linear problem, one per sample: find
the stacked world-frame contact forces ``f`` (3k for k stance contacts) with

    G f = b,        G (n_rows, 3k),  b (n_rows,)

where ``G = J_pC^T`` and ``b`` the base rows of inverse dynamics (Zhang et
al., eq. 25), or ``G = J_C^T`` and ``b`` the whole generalized force (the
torque and momentum baselines). `least_squares_forces` returns the minimum
norm least-squares solution ``f = G^+ b`` (eq. 16 with the null space
dropped) and whether ``f`` is *observable*: ``G`` restricted to the
directions each contact can push the base in has full column rank.

A direction of a contact force that ``G`` cannot see at all (the y force of a
planar x-z base) is reported as 0: the minimum-norm solution has no
component there. Observability is judged on the visible directions only.

Speed: the problems are tiny (n <= 6 rows for eq. 25) and solved for thousands of
samples at once. Generic batched SVD pseudo-inverses cost 3-9 us a sample; instead the
solver picks, per contact pattern, a full-rank form solved sample by sample by a
compiled QR (`cfest.split_kernel`): ``G`` itself when it has full row rank, or ``G``
stacked on a basis of its null space that is known in closed form (a contact's invisible
directions; the squeeze between two point contacts on a 6-DoF base). Ill-conditioned
samples, and patterns the closed forms do not cover, fall back to the SVD
pseudo-inverse.

`friction_cone_split` is the other modelling choice for unobservable
samples: unilateral contacts inside a linearized friction cone.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from cfest.rotations import skew
from cfest.split_kernel import pattern_forces

SPLITS = ("min_norm", "qp")
DEFAULT_FRICTION = 0.8  # friction coefficient of the ``qp`` split
RANK_TOL = 1e-9  # singular values below this fraction of the largest are zero


def _rank(matrix: np.ndarray) -> int:
    s = np.linalg.svd(matrix, compute_uv=False)
    return int(np.sum(s > RANK_TOL * max(float(s[0]) if s.size else 0.0, 1e-300)))


def invisible_directions(G0: np.ndarray) -> tuple[np.ndarray, list[int]]:
    """Directions of each contact's force that ``G`` does not see, at one sample.

    Args:
        G0: (n_rows, 3k) one sample's ``G``.

    Returns:
        Z (3k, d) block-diagonal orthonormal basis of the invisible directions,
        and the number of visible directions of each contact.
    """
    k = G0.shape[1] // 3
    blocks, visible = [], []
    for i in range(k):
        _, s, vt = np.linalg.svd(G0[:, 3 * i : 3 * i + 3], full_matrices=True)
        r = int(np.sum(s > RANK_TOL * max(float(s[0]), 1e-300)))
        visible.append(r)
        block = np.zeros((3 * k, 3 - r))
        block[3 * i : 3 * i + 3] = vt[r:].T
        blocks.append(block)
    return np.concatenate(blocks, axis=1), visible


def _squeeze(points: np.ndarray) -> np.ndarray:
    """(B, 6, 1) internal force between two point contacts, along the line joining them."""
    e = points[:, 0] - points[:, 1]
    e = e / np.linalg.norm(e, axis=1, keepdims=True)
    return np.concatenate([e, -e], axis=1)[:, :, None] / np.sqrt(2.0)


def _plan(G0: np.ndarray, points0: np.ndarray | None) -> tuple[str, np.ndarray, bool]:
    """Choose the solve form for one contact pattern from its first sample."""
    n, m = G0.shape
    Z, visible = invisible_directions(G0)
    r = _rank(G0)
    observable = r == sum(visible)
    if observable:
        return "column", Z, True
    if r == n:
        return "row", Z, False
    if points0 is not None and m == 6 and sum(visible) == 6 and r == 5:
        z = _squeeze(points0[None])[0]
        if np.linalg.norm(G0 @ z) < RANK_TOL * np.linalg.norm(G0):
            return "squeeze", Z, False
    return "svd", Z, False


def _pinv_solve(G: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("bij,bj->bi", np.linalg.pinv(G, rcond=RANK_TOL), b)


def least_squares_forces(
    G: np.ndarray, b: np.ndarray, points: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-norm least-squares contact forces and their observability.

    Solves ``f = G^+ b`` per sample (Zhang et al., eqs. 16, 19 and 25 with
    ``H = I``), for samples sharing one contact pattern.

    Args:
        G: (B, n_rows, 3k) transposed stacked contact Jacobians.
        b: (B, n_rows) generalized forces.
        points: (B, k, 3) contact points in the world [m] (enables the
            closed-form squeeze null space of two contacts on a 6-DoF base).

    Returns:
        f (B, 3k) world-frame forces [N], and observable (B,) bool: ``G`` has
        full column rank on the visible directions.
    """
    f, obs, _ = _least_squares(G, b, points)
    return f, obs


def _least_squares(
    G: np.ndarray, b: np.ndarray, points: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`least_squares_forces`, and the residual ``|G f - b|`` (B,)."""
    form, Z, observable = _plan(G[0], None if points is None else points[0])
    if form == "svd":
        f = _pinv_solve(G, b)
        return f, _observable_svd(G), _residual(G, f, b)
    f, residual, bad = pattern_forces(
        G, b, Z.T, form != "row", points if form == "squeeze" else None, RANK_TOL
    )
    obs = np.full(len(G), observable)
    if np.any(bad):
        f[bad] = _pinv_solve(G[bad], b[bad])
        obs[bad] = _observable_svd(G[bad])
        residual[bad] = _residual(G[bad], f[bad], b[bad])
    return f, obs, residual


def _residual(G: np.ndarray, f: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.einsum("bij,bj->bi", G, f) - b, axis=1)


def _observable_svd(G: np.ndarray) -> np.ndarray:
    """(B,) full column rank on the visible directions, by singular values."""
    if len(G) == 0:
        return np.zeros(0, dtype=bool)
    k = G.shape[2] // 3
    s = np.linalg.svd(G, compute_uv=False)
    rank = np.sum(s > RANK_TOL * s[:, :1], axis=1)
    visible = np.zeros(len(G), dtype=int)
    for i in range(k):
        si = np.linalg.svd(G[:, :, 3 * i : 3 * i + 3], compute_uv=False)
        visible += np.sum(si > RANK_TOL * np.maximum(si[:, :1], 1e-300), axis=1)
    return rank == visible


def pyramid_edges(friction: float, n_edges: int = 8) -> np.ndarray:
    """(3, n_edges) unit generators of a friction pyramid inscribed in the cone.

    The cone ``|f_t| <= friction * f_n`` about the world z normal; any
    nonnegative combination of the edges lies inside it.
    """
    phi = 2.0 * np.pi * np.arange(n_edges) / n_edges
    edges = np.stack([friction * np.cos(phi), friction * np.sin(phi), np.ones(n_edges)])
    return edges / np.linalg.norm(edges, axis=0)


def friction_cone_split(
    G: np.ndarray, b: np.ndarray, friction: float, n_edges: int = 8, regularization: float = 1e-8
) -> np.ndarray:
    """Unilateral, friction-limited contact forces that best explain ``b``.

    Each force is a nonnegative combination of pyramid edges, ``f_i = E beta_i``,
    ``beta_i >= 0``, and per sample

        min_beta ||G E beta - b||^2 + regularization * s^2 * ||beta||^2,

    with ``s`` the largest singular value of ``G E``. Where ``b`` is reachable
    inside the cones the fit is exact (to ~regularization) and the small
    penalty spreads the load over the edges; otherwise it is the closest fit.
    This is a nonnegative least-squares problem, which scipy's Lawson-Hanson
    active-set method (`scipy.optimize.nnls`) solves to its exact optimum in
    finitely many steps: no QP solver is needed (quadprog and qpsolvers are
    not dependencies) and no penalty or barrier parameter is tuned. Force
    directions ``G`` cannot see are projected out afterwards.

    Args:
        G: (B, n_rows, 3k); b: (B, n_rows).
        friction: Friction coefficient of the cone.
        n_edges: Edges of the pyramid per contact.
        regularization: Relative weight of the spreading penalty.

    Returns:
        (B, 3k) world-frame forces [N].
    """
    from scipy.optimize import nnls  # here: only the qp split pays its import

    B, _, m = G.shape
    k = m // 3
    E = np.kron(np.eye(k), pyramid_edges(friction, n_edges))  # (3k, k n_edges)
    Z, _ = invisible_directions(G[0]) if B else (np.zeros((m, 0)), [])
    out = np.zeros((B, m))
    for s in range(B):
        A = G[s] @ E
        weight = np.sqrt(regularization) * np.linalg.norm(A, 2)
        lhs = np.vstack([A, weight * np.eye(A.shape[1])])
        beta, _ = nnls(lhs, np.concatenate([b[s], np.zeros(A.shape[1])]), maxiter=50 * A.shape[1])
        out[s] = E @ beta
    return out - out @ Z @ Z.T


@dataclass(frozen=True, slots=True)
class ContactSolution:
    """Forces of a batch of samples (B samples, C contacts; see `solve_contacts`)."""

    force: np.ndarray  # (B, C, 3) least-squares forces, world [N]; 0 in swing
    observable: np.ndarray  # (B, C) bool, in stance and determined
    split_force: np.ndarray  # (B, C, 3) observable force or the split; 0 in swing
    total_force: np.ndarray  # (B, 3) world [N]
    total_moment: np.ndarray  # (B, 3) about the base origin, world [N m]
    total_observable: np.ndarray  # (B, 6) bool, per component of [force; moment]
    residual: np.ndarray  # (B,) |G f - b|, or |b| in flight
    generalized_force: np.ndarray  # (B, n_rows) b


def _sum_contacts(per_contact: np.ndarray) -> np.ndarray:
    """(B, 3) sum over the contacts of (B, C, 3), contact by contact in order: numpy's
    reduction over the short middle axis is five times slower."""
    total = per_contact[:, 0].copy()
    for c in range(1, per_contact.shape[1]):
        total += per_contact[:, c]
    return total


def _wrench_map(points: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """(6, 3k) map from stacked forces to [total force; moment about origin]."""
    r = points - origin
    return np.vstack([np.tile(np.eye(3), len(r)), np.hstack([skew(x) for x in r])])


def _total_observable(G0: np.ndarray, A0: np.ndarray) -> np.ndarray:
    """(6,) which wrench components lie in the row space of ``G`` (one sample)."""
    P = np.eye(G0.shape[1]) - np.linalg.pinv(G0, rcond=RANK_TOL) @ G0
    scale = np.maximum(np.linalg.norm(A0, axis=1), 1.0)
    return np.linalg.norm(A0 @ P, axis=1) <= 1e-7 * scale


def solve_contacts(
    problems: list[tuple[tuple[int, ...], np.ndarray, np.ndarray]],
    b: np.ndarray,
    kin: Any,
    shape: tuple[int, int],
    split: str,
    friction: float,
) -> ContactSolution:
    """Least-squares forces, split and totals of a batch, pattern by pattern.

    Args:
        problems: Per stance pattern: (stance contacts, sample indices, G (b, n_rows, 3k)).
        b: (B, n_rows) generalized force to explain.
        kin: `cfest.contact_kinematics.ContactKinematics` of the batch.
        shape: (B, C).
        split: ``min_norm`` or ``qp``.
        friction: Friction coefficient of the ``qp`` split.
    """
    B, C = shape
    force, split_force = np.zeros((B, C, 3)), np.zeros((B, C, 3))
    observable = np.zeros((B, C), dtype=bool)
    total_obs = np.ones((B, 6), dtype=bool)
    residual = np.linalg.norm(b, axis=1)
    points, origin = kin.point_world, kin.base_origin_world
    for stance, idx, G in problems:
        k, st = len(stance), list(stance)
        f, obs, residual[idx] = _least_squares(G, b[idx], points[idx][:, st])
        force[np.ix_(idx, st)] = f.reshape(-1, k, 3)
        observable[np.ix_(idx, st)] = obs[:, None]
        if split == "qp" and not np.all(obs):
            f = f.copy()
            f[~obs] = friction_cone_split(G[~obs], b[idx][~obs], friction)
        split_force[np.ix_(idx, st)] = f.reshape(-1, k, 3)
        total_obs[idx] = _total_observable(G[0], _wrench_map(points[idx[0], st], origin[idx[0]]))
    moment = np.cross(points - origin[:, None], force)
    return ContactSolution(
        force=force,
        observable=observable,
        split_force=split_force,
        total_force=_sum_contacts(force),
        total_moment=_sum_contacts(moment),
        total_observable=total_obs,
        residual=residual,
        generalized_force=b,
    )
