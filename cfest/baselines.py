"""Baselines that need joint torques: inverse dynamics and a momentum observer.

Both use every row of the joint-space dynamics (eq. 4),

    M q'' + h = S^T tau + J_C^T f,

instead of the base rows only, so with torques the per-contact forces are
usually observable (J_C^T has full column rank on the visible directions).

- `estimate_forces_torque` (Mistry, Buchli, Schaal, "Inverse dynamics control
  of floating base systems using orthogonal decomposition", ICRA 2010): with
  ``J_C^T = Q [R; 0]``, ``f = R^-1 Q_c^T (M q'' + h - S^T tau)``: the
  least-squares solution of ``J_C^T f = RNEA(q, qdot, q''_measured) - S^T tau``
  (solved by `cfest.split.least_squares_forces`; the same solution where J_C
  has full row rank, and the minimum-norm one otherwise).
- `estimate_forces_momentum` (the generalized-momentum observer used for
  contact detection on MIT Cheetah 3, Bledt et al., IROS 2018; De Luca et
  al. 2003): with ``p = M qdot`` and ``p' = S^T tau + C^T qdot - g + J_C^T f``,

      r = K (p - p(0) - integral(S^T tau + C^T qdot - g + r) dt)

  is a first-order low-pass (time constant 1/K) of ``J_C^T f``; then
  ``J_C^T f = r``. It needs no accelerations; it lags by ~1/K.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pinocchio as pin

from cfest.contact_kinematics import contact_kinematics
from cfest.contact_state import contact_patterns
from cfest.errors import DataError
from cfest.estimate import CHUNK, build_estimate, join_solutions, rnea_batch
from cfest.forces import ForceEstimate
from cfest.model import RobotModel
from cfest.oracle import mass_matrix
from cfest.split import DEFAULT_FRICTION, ContactSolution, solve_contacts
from cfest.state import RobotState

# Observer gain K [1/s]: a 1 ms time constant; the trapezoidal update is stable for any K.
DEFAULT_GAIN = 1000.0


def _check(
    robot: RobotModel, state: RobotState, contact: np.ndarray, effort: np.ndarray
) -> np.ndarray:
    t, c, j = len(state), len(robot.contact_frames), len(robot.joint_names)
    if np.shape(contact) != (t, c):
        raise DataError(f"contact has shape {np.shape(contact)}, expected ({t}, {c})")
    if effort.shape != (t, j):
        raise DataError(f"joint_effort has shape {effort.shape}, expected ({t}, {j})")
    for name, value in (("state.q", state.q), ("state.v", state.v), ("joint_effort", effort)):
        bad = np.flatnonzero(~np.isfinite(value).all(axis=1))
        if len(bad):
            raise DataError(f"{name} is non-finite at {len(bad)} samples (first: index {bad[0]})")
    return np.asarray(contact, dtype=bool)


def _solve_generalized(
    robot: RobotModel,
    state: RobotState,
    contact: np.ndarray,
    generalized: Callable[[slice], np.ndarray],
    split: str,
    friction: float,
    progress: Callable[[float], None] | None,
) -> ContactSolution:
    """Solve ``J_C^T f = generalized(chunk)`` over all nv rows, chunk by chunk."""
    parts, data, t = [], robot.data(), len(state)
    for start in range(0, t, CHUNK):
        sl = slice(start, min(start + CHUNK, t))
        kin = contact_kinematics(robot, state.q[sl], state.v[sl], data)
        problems = [
            (
                stance,
                idx,
                np.swapaxes(
                    np.concatenate([kin.contact_jacobian(c, idx) for c in stance], axis=1), 1, 2
                ),
            )
            for stance, idx in contact_patterns(contact[sl])
        ]
        parts.append(
            solve_contacts(problems, generalized(sl), kin, contact[sl].shape, split, friction)
        )
        if progress is not None:
            progress(sl.stop / t)
    return join_solutions(parts, robot.nv)


def estimate_forces_torque(
    robot: RobotModel,
    state: RobotState,
    contact: np.ndarray,
    joint_effort: np.ndarray,
    *,
    touchdown: np.ndarray | None = None,
    split: str = "min_norm",
    friction: float = DEFAULT_FRICTION,
    progress: Callable[[float], None] | None = None,
) -> ForceEstimate:
    """Contact forces from measured torques and accelerations (Mistry et al. 2010).

    Args:
        robot, state: The model and the state (all of ``state.a`` is used).
        contact: (T, C) bool stance state.
        joint_effort: (T, J) joint torques [N m or N], `joint_names` order.
        touchdown, split, friction, progress: As `cfest.estimate.estimate_forces`.
    """
    effort = np.asarray(joint_effort, dtype=float)
    contact = _check(robot, state, contact, effort)
    if not np.all(np.isfinite(state.a)):
        raise DataError(
            "state.a has non-finite values; the torque baseline needs all accelerations"
        )
    pool = pin.ModelPool(robot.model, 1) if hasattr(pin, "ModelPool") else None

    def generalized(sl: slice) -> np.ndarray:
        rhs = rnea_batch(robot, state.q[sl], state.v[sl], state.a[sl], pool)  # M q'' + h
        rhs[:, robot.joint_idx_v] -= effort[sl]  # - S^T tau
        return rhs

    parts = _solve_generalized(robot, state, contact, generalized, split, friction, progress)
    return build_estimate(
        robot, state, contact, touchdown, parts, split=split, friction=friction, method="torque"
    )


def _momentum_terms(
    robot: RobotModel, state: RobotState, effort: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(T, nv) momentum ``p = M qdot`` and its rate without contact, ``S^T tau + C^T qdot - g``."""
    model, data = robot.model, robot.data()
    p, beta = np.empty((len(state), robot.nv)), np.empty((len(state), robot.nv))
    for k, (q, v) in enumerate(zip(state.q, state.v, strict=True)):
        p[k] = mass_matrix(robot, data, q) @ v
        coriolis = pin.computeCoriolisMatrix(model, data, q, v)
        beta[k] = coriolis.T @ v - pin.computeGeneralizedGravity(model, data, q)
    beta[:, robot.joint_idx_v] += effort
    return p, beta


def momentum_residual(
    robot: RobotModel, state: RobotState, joint_effort: np.ndarray, gain: float
) -> np.ndarray:
    """(T, nv) observer output ``r``, an estimate of ``J_C^T f``, restarted at each segment.

    Discretized with the trapezoidal (Tustin) rule, exact for any gain: with
    ``u = r / K``, ``u_k = (1 - K dt/2) / (1 + K dt/2) u_(k-1) + dy_k / (1 + K dt/2)``,
    ``dy_k = p_k - p_(k-1) - (beta_k + beta_(k-1)) dt / 2``. ``r`` starts at 0.
    """
    if gain <= 0:
        raise DataError(f"momentum observer gain must be > 0, found {gain}")
    p, beta = _momentum_terms(robot, state, np.asarray(joint_effort, dtype=float))
    t_s = (state.stamp_ns - state.stamp_ns[0]) * 1e-9
    segments = state.segments if state.segments is not None else np.array([[0, len(state)]])
    u = np.zeros_like(p)
    for start, stop in segments:
        for k in range(start + 1, stop):
            dt = t_s[k] - t_s[k - 1]
            dy = p[k] - p[k - 1] - 0.5 * (beta[k] + beta[k - 1]) * dt
            u[k] = ((1.0 - 0.5 * gain * dt) * u[k - 1] + dy) / (1.0 + 0.5 * gain * dt)
    return gain * u


def estimate_forces_momentum(
    robot: RobotModel,
    state: RobotState,
    contact: np.ndarray,
    joint_effort: np.ndarray,
    gain: float = DEFAULT_GAIN,
    *,
    touchdown: np.ndarray | None = None,
    split: str = "min_norm",
    friction: float = DEFAULT_FRICTION,
    progress: Callable[[float], None] | None = None,
) -> ForceEstimate:
    """Contact forces from a generalized-momentum observer (Bledt et al. 2018).

    Args:
        robot, state: The model and the state (``state.a`` is not used).
        contact: (T, C) bool stance state.
        joint_effort: (T, J) joint torques, `joint_names` order.
        gain: Observer gain K [1/s]; the estimate lags by about 1/K.
        touchdown, split, friction, progress: As `cfest.estimate.estimate_forces`.
    """
    effort = np.asarray(joint_effort, dtype=float)
    contact = _check(robot, state, contact, effort)
    r = momentum_residual(robot, state, effort, gain)
    parts = _solve_generalized(robot, state, contact, lambda sl: r[sl], split, friction, progress)
    extra = {"observer_gain": gain, "observer_time_constant_s": 1.0 / gain}
    return build_estimate(
        robot,
        state,
        contact,
        touchdown,
        parts,
        split=split,
        friction=friction,
        method="momentum",
        extra=extra,
    )
