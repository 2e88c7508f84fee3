"""Contact forces from the base rows of inverse dynamics (Zhang et al., eq. 25).

At every sample, with ``q = [p; theta_S; theta_C]`` split by the contact state:

    theta_C'' = -J_thetaC^+ (J_pC p'' + Jdot_C qdot)        (contact constraint, eq. 3)
    q''*      = [p''_measured; theta_S''_reference; theta_C'']
    tau_b     = RNEA(q, qdot, q''*)[:n]                     (= left side of eq. 14)
    f_hat     = least-squares solution of J_pC^T f = tau_b  (eqs. 17-19, 25)

`tau_b` equals ``Lambda p'' + Phi theta_S'' + Omega qdot + eta`` of eq. (14), with
no mass matrix formed (`contact_space_terms` gives the explicit terms; the
tests check both agree). Contact Jacobians are LOCAL_WORLD_ALIGNED and the
drift is the classical acceleration of the contact constraint (`cfest.model`),
so ``f`` is the force on the robot in world axes.

Work is batched: per chunk of the samples with a contact in stance, one compiled walk of
the kinematic tree gives the contact kinematics and ``tau_b``'s terms ``h + M_b q''``
(`cfest.contact_kinematics`, `cfest.base_dynamics`; equal to pinocchio's RNEA; models
the walk does not cover use pinocchio's batched RNEA); one compiled pass solves eq. (3)
limb by limb (`cfest.stance_kernel`), and per contact pattern one compiled pass solves
for the forces (`cfest.split`). Flight samples have no contact and no forces: they need
only their RNEA base rows, kept as a diagnostic (and skipped with ``stance_only``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np
import pinocchio as pin

from cfest.base_dynamics import base_rows, body_table
from cfest.contact_kinematics import ContactKinematics, contact_kinematics
from cfest.contact_state import contact_patterns, touchdown_windows
from cfest.errors import DataError, check_choice
from cfest.forces import ForceEstimate
from cfest.model import RobotModel
from cfest.oracle import ContactSpaceTerms, contact_space_terms, joint_partition
from cfest.parallel import default_workers, map_ranges, shared_empty, split_ranges
from cfest.small_solve import full_rank_solve
from cfest.split import (
    DEFAULT_FRICTION,
    RANK_TOL,
    SPLITS,
    ContactSolution,
    solve_contacts,
)
from cfest.stance_kernel import BlockTable, constraint_rows
from cfest.state import RobotState

__all__ = [
    "ContactSpaceTerms",
    "constraint_consistent_acceleration",
    "contact_space_terms",
    "estimate_forces",
    "joint_partition",
    "rnea_batch",
]

CHUNK = 8192  # samples per batch: bounds memory (2 * 6 * nv floats a sample)


def _solve_small(A: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Batched ``A^+ rhs`` for tiny A (B, m, k): QR, SVD for near-singular samples."""
    if A.shape[2] == 0:
        return np.zeros((len(A), 0))
    x, bad = full_rank_solve(A, rhs)
    if np.any(bad):
        x[bad] = np.einsum("bij,bj->bi", np.linalg.pinv(A[bad], rcond=RANK_TOL), rhs[bad])
    return x


def limb_blocks(robot: RobotModel, stance: Sequence[int]) -> list[tuple[list[int], np.ndarray]]:
    """Stance contacts grouped so no two groups share a joint, with each group's joints."""
    blocks: list[tuple[list[int], set[int]]] = []
    for c in stance:
        joints, members = set(robot.contact_joint_v[c].tolist()), [c]
        for other in [b for b in blocks if b[1] & joints]:
            blocks.remove(other)
            members, joints = other[0] + members, other[1] | joints
        blocks.append((sorted(members), joints))
    return [(members, np.array(sorted(joints), dtype=int)) for members, joints in blocks]


def constraint_consistent_acceleration(
    robot: RobotModel,
    kin: ContactKinematics,
    base_acceleration: np.ndarray,
    swing_acceleration: np.ndarray,
    contact: np.ndarray,
) -> tuple[np.ndarray, list[tuple[tuple[int, ...], np.ndarray, np.ndarray]]]:
    """``q''* = [p''; theta_S''; theta_C'']`` with the stance joints from eq. (3).

    ``theta_C'' = -J_thetaC^+ (J_pC p'' + drift)`` is solved limb by limb
    (limbs sharing a joint are solved together), in one compiled pass
    (`cfest.stance_kernel`); near-singular samples by the SVD pseudo-inverse.

    Returns:
        (B, nv) accelerations, and per stance pattern (stance, sample indices,
        G = J_pC^T (b, n, 3k)) for the force solve.
    """
    n = robot.n_base
    a = np.zeros((len(contact), robot.nv))
    a[:, :n] = base_acceleration
    a[:, robot.joint_idx_v] = swing_acceleration
    patterns = list(contact_patterns(contact))
    pattern = np.zeros(len(contact), dtype=np.int64)
    for p, (_, idx) in enumerate(patterns):
        pattern[idx] = p
    table = BlockTable([limb_blocks(robot, stance) for stance, _ in patterns])
    G, bad = constraint_rows(kin, a, n, pattern, table)  # Zhang et al., eq. (3)
    problems = []
    for stance, idx in patterns:
        cols = np.array([3 * c + r for c in stance for r in range(3)])
        trouble = idx[bad[idx]]
        if len(trouble):  # near-singular limbs: the SVD pseudo-inverse
            _pinv_stance_joints(robot, kin, a, trouble, stance)
        problems.append((stance, idx, np.take(np.take(G, idx, axis=0), cols, axis=2)))
    return a, problems


def _pinv_stance_joints(
    robot: RobotModel, kin: ContactKinematics, a: np.ndarray, idx: np.ndarray, stance: tuple
) -> None:
    """Eq. (3) at samples `idx` of one stance pattern, limb by limb, with `_solve_small`."""
    n = robot.n_base
    for members, joints in limb_blocks(robot, stance):
        cols = np.concatenate([np.arange(n), joints])
        jac = np.concatenate([kin.contact_jacobian(c, idx, cols) for c in members], axis=1)
        drift = np.concatenate([kin.contact_drift(c, idx) for c in members], axis=1)
        rhs = -(np.einsum("bin,bn->bi", jac[:, :, :n], a[idx, :n]) + drift)
        a[np.ix_(idx, joints)] = _solve_small(jac[:, :, n:], rhs)


def rnea_batch(
    robot: RobotModel, q: np.ndarray, v: np.ndarray, a: np.ndarray, pool: Any = None
) -> np.ndarray:
    """(B, nv) inverse dynamics of a batch, with pinocchio's batched RNEA when built in."""
    if hasattr(pin, "rneaInParallel"):
        pool = pool if pool is not None else pin.ModelPool(robot.model, 1)
        cols = [np.asarray(x, dtype=float).T for x in (q, v, a)]  # column-major, as Eigen's
        return np.asarray(pin.rneaInParallel(1, pool, *cols)).reshape(robot.nv, len(q)).T
    data = robot.data()
    return np.array([pin.rnea(robot.model, data, *row) for row in zip(q, v, a, strict=True)])


def _check_inputs(
    robot: RobotModel, state: RobotState, contact: np.ndarray, swing: np.ndarray, split: str
) -> np.ndarray:
    t, c, j = len(state), len(robot.contact_frames), len(robot.joint_names)
    contact = np.asarray(contact)
    if contact.shape != (t, c):
        raise DataError(f"contact has shape {contact.shape}, expected ({t}, {c})")
    if swing.shape != (t, j):
        raise DataError(f"swing_acceleration has shape {swing.shape}, expected ({t}, {j})")
    check_choice("split", split, SPLITS)
    n = robot.n_base
    named = (
        ("state.q", state.q),
        ("state.v", state.v),
        ("state.a base", state.a[:, :n]),
        ("swing_acceleration", swing),
    )
    for name, value in named:
        if np.isfinite(value).all():  # one flat pass; the rows are counted only when needed
            continue
        bad = np.flatnonzero(~np.isfinite(value).all(axis=1))
        raise DataError(f"{name} is non-finite at {len(bad)} samples (first: index {bad[0]})")
    return contact.astype(bool)


def estimate_forces(
    robot: RobotModel,
    state: RobotState,
    contact: np.ndarray,
    swing_acceleration: np.ndarray,
    *,
    touchdown: np.ndarray | None = None,
    split: str = "min_norm",
    friction: float = DEFAULT_FRICTION,
    progress: Callable[[float], None] | None = None,
    metadata: dict[str, Any] | None = None,
    workers: int | None = None,
    stance_only: bool = False,
    previous: ForceEstimate | None = None,
) -> ForceEstimate:
    """Estimate contact forces with eq. (25) at every sample.

    Eq. (25) holds sample by sample, so a long log is cut into contiguous,
    overlap-free ranges (on `CHUNK` boundaries, so every batch is the one a
    single process would form) solved in parallel processes
    (`cfest.parallel`); the result is the same either way.

    Args:
        robot: The model.
        state: q, v and (base) accelerations at every sample.
        contact: (T, C) bool stance state.
        swing_acceleration: (T, J) joint accelerations used for joints not in
            stance (the commands by default, eq. 24; or the measured ones).
        touchdown: (T, C) bool touchdown windows; None derives them from the
            config's ``windows.touchdown_s``.
        split: Per-contact split where forces are not observable: ``min_norm``
            (eq. 16) or ``qp`` (unilateral, friction pyramid, `cfest.split`).
        friction: Friction coefficient of the ``qp`` split.
        progress: Called with the fraction done.
        metadata: Merged into the estimate's metadata (e.g.
            `cfest.references.ReferenceAcceleration.metadata`).
        workers: Processes to use; None: `cfest.parallel.default_workers`
            (one for short logs).
        stance_only: Solve only the samples where some contact is in stance;
            in flight the forces are 0 and the diagnostics NaN without the
            inverse dynamics being run (enough for
            `cfest.contact_state.refine_contact`, which reads stance samples).
        previous: An estimate of this function from the same state, swing
            accelerations and options, with another contact state. Eq. (25) is
            solved again only at the samples whose contact differs, in this
            process; the other samples keep their forces. Its arrays are taken
            over: it must not be used afterwards.

    Returns:
        The estimate; the total wrench is taken about the base link origin. In
        flight the total is 0 and the base rows of RNEA are kept in
        ``metadata["diagnostics"]["generalized_force"]``.
    """
    swing = np.asarray(swing_acceleration, dtype=float)
    contact = _check_inputs(robot, state, contact, swing, split)
    t = len(state)
    job = _Job(robot, state, contact, swing, split, friction, stance_only)
    count = default_workers(t) if workers is None else max(1, int(workers))
    if previous is not None:
        out = _solution_of(previous, t)
        _solve_changed(job, np.flatnonzero((previous.contact != contact).any(axis=1)), out)
    elif count > 1:  # each process writes its range straight into the shared arrays
        out = empty_solution(t, contact.shape[1], robot.n_base, empty=shared_empty)

        def solve(job: _Job, rows: slice, progress: Callable[[float], None] | None = None) -> None:
            _solve_into(job, rows, out, progress)

        map_ranges(solve, job, split_ranges(t, count, CHUNK), progress, local=solve)
    else:
        out = empty_solution(t, contact.shape[1], robot.n_base)
        _solve_into(job, slice(0, t), out, progress)
    return build_estimate(
        robot, state, contact, touchdown, out, split=split, friction=friction, extra=metadata
    )


@dataclass(frozen=True, slots=True)
class _Job:
    """What every range of an `estimate_forces` call shares."""

    robot: RobotModel
    state: RobotState
    contact: np.ndarray
    swing: np.ndarray
    split: str
    friction: float
    stance_only: bool = False


def _solve_into(
    job: _Job,
    rows: slice,
    out: ContactSolution,
    progress: Callable[[float], None] | None = None,
) -> None:
    """Eq. (25) on the samples `rows`, `CHUNK` at a time, written into `out`."""
    robot, state, n = job.robot, job.state, job.robot.n_base
    data, pool = robot.data(), pin.ModelPool(robot.model, 1) if hasattr(pin, "ModelPool") else None
    bodies = body_table(robot.model, n)
    for start in range(rows.start, rows.stop, CHUNK):
        sl = slice(start, min(start + CHUNK, rows.stop))
        stance = job.contact[sl].any(axis=1)
        _put_flight(out, sl)  # the whole chunk; stance samples are overwritten below
        flight = np.flatnonzero(~stance)
        if len(flight) and not job.stance_only:  # no contact: b only for the diagnostics
            b = _flight_b(job, sl.start + flight, pool)
            out.generalized_force[sl][flight] = b
            out.residual[sl][flight] = np.linalg.norm(b, axis=1)
        picked = np.flatnonzero(stance)
        if len(picked):
            idx = sl.start + picked
            q, v = state.q.take(idx, axis=0), state.v.take(idx, axis=0)
            a_base = state.a.take(idx, axis=0)[:, :n]
            contact = job.contact.take(idx, axis=0)
            kin = contact_kinematics(robot, q, v, data, dynamics=bodies)
            a_star, problems = constraint_consistent_acceleration(
                robot, kin, a_base, job.swing.take(idx, axis=0), contact
            )
            if kin.base_terms is not None:  # Zhang et al., eq. (25), from the same tree walk
                tau_b = base_rows(*kin.base_terms, a_star)
            else:
                tau_b = rnea_batch(robot, q, v, a_star, pool)[:, :n]
            part = solve_contacts(problems, tau_b, kin, contact.shape, job.split, job.friction)
            for f in fields(ContactSolution):
                getattr(out, f.name)[sl][picked] = getattr(part, f.name)
        if progress is not None:
            progress((sl.stop - rows.start) / max(rows.stop - rows.start, 1))


def _solution_of(forces: ForceEstimate, t: int) -> ContactSolution:
    """The arrays of an estimate of `estimate_forces`, as the solution they were built from."""
    diagnostics = forces.metadata.get("diagnostics")
    if len(forces) != t or diagnostics is None:
        raise DataError(
            f"the previous estimate has {len(forces)} samples and "
            f"{'' if diagnostics else 'no '}diagnostics; expected an estimate_forces "
            f"result of {t} samples"
        )
    return ContactSolution(
        force=forces.contact_force_world,
        observable=forces.observable,
        split_force=forces.split_force_world,
        total_force=forces.total_force_world,
        total_moment=forces.total_moment_world,
        total_observable=diagnostics["total_observable"],
        residual=diagnostics["fit_residual"],
        generalized_force=diagnostics["generalized_force"],
    )


def _solve_changed(job: _Job, rows: np.ndarray, out: ContactSolution) -> None:
    """Eq. (25) again at the samples `rows` (indices) only, written into `out`."""
    if not len(rows):
        return
    state = job.state
    picked = RobotState(
        stamp_ns=state.stamp_ns[rows],
        q=state.q[rows],
        v=state.v[rows],
        a=state.a[rows],
        contact=job.contact[rows],
        base_linear_acceleration_world=state.base_linear_acceleration_world[rows],
        base_linear_velocity_world=state.base_linear_velocity_world[rows],
    )
    sub = replace(job, state=picked, contact=job.contact[rows], swing=job.swing[rows])
    part = empty_solution(len(rows), job.contact.shape[1], job.robot.n_base)
    _solve_into(sub, slice(0, len(rows)), part)
    for f in fields(ContactSolution):
        getattr(out, f.name)[rows] = getattr(part, f.name)


def _flight_b(job: _Job, rows: np.ndarray, pool: Any) -> np.ndarray:
    """(b, n) base rows of RNEA at flight samples `rows`, every joint at its swing acceleration."""
    robot, state, n = job.robot, job.state, job.robot.n_base
    a = robot.velocity(state.a[rows, :n], job.swing[rows])
    return rnea_batch(robot, state.q[rows], state.v[rows], a, pool)[:, :n]


def _put_flight(out: ContactSolution, target: slice) -> None:
    """Samples `target` as in flight: zero forces, the whole wrench observable (it is 0),
    no diagnostics (NaN)."""
    for name in ("force", "split_force", "total_force", "total_moment", "observable"):
        getattr(out, name)[target] = 0
    out.total_observable[target] = True
    out.generalized_force[target] = np.nan
    out.residual[target] = np.nan


def empty_solution(
    t: int, c: int, n: int, empty: Callable[..., np.ndarray] = np.empty
) -> ContactSolution:
    """A `ContactSolution` of `t` samples to fill (uninitialized arrays from `empty`)."""
    return ContactSolution(
        force=empty((t, c, 3)),
        observable=empty((t, c), dtype=bool),
        split_force=empty((t, c, 3)),
        total_force=empty((t, 3)),
        total_moment=empty((t, 3)),
        total_observable=empty((t, 6), dtype=bool),
        residual=empty(t),
        generalized_force=empty((t, n)),
    )


def _put(out: ContactSolution, rows: slice, part: ContactSolution) -> None:
    """Copy `part` into the samples `rows` of `out`."""
    for f in fields(ContactSolution):
        getattr(out, f.name)[rows] = getattr(part, f.name)


def join_solutions(parts: list[ContactSolution], n: int) -> ContactSolution:
    """The solutions of consecutive chunks as one; `parts` is emptied as they are copied."""
    t = sum(len(p.residual) for p in parts)
    c = parts[0].force.shape[1] if parts else 0
    out, start = empty_solution(t, c, n), 0
    while parts:
        part = parts.pop(0)
        _put(out, slice(start, start + len(part.residual)), part)
        start += len(part.residual)
    return out


def build_estimate(
    robot: RobotModel,
    state: RobotState,
    contact: np.ndarray,
    touchdown: np.ndarray | None,
    solution: ContactSolution,
    *,
    split: str,
    friction: float,
    method: str = "paper",
    extra: dict[str, Any] | None = None,
) -> ForceEstimate:
    """Assemble a `ForceEstimate` from the solution of every sample (its arrays are taken over)."""
    if touchdown is None:
        touchdown = touchdown_windows(contact, state.stamp_ns, robot.config.windows.touchdown_s)
    cat = {f.name: getattr(solution, f.name) for f in fields(ContactSolution)}
    force = cat["force"]
    force[~cat["observable"]] = np.nan
    metadata = {
        "equation": {"paper": "Zhang et al., eq. (25)"}.get(method, method),
        "n_base": robot.n_base,
        "weight": robot.weight,
        "friction": friction if split == "qp" else None,
        "touchdown_s": robot.config.windows.touchdown_s,
        **(extra or {}),
        "diagnostics": {
            "generalized_force": cat["generalized_force"],
            "fit_residual": cat["residual"],
            "total_observable": cat["total_observable"],
        },
    }
    return ForceEstimate(
        stamp_ns=state.stamp_ns,
        contact_names=robot.config.contact_names,
        total_force_world=cat["total_force"],
        total_moment_world=cat["total_moment"],
        contact_force_world=force,
        observable=cat["observable"],
        split_force_world=cat["split_force"],
        contact=contact,
        touchdown=np.asarray(touchdown, dtype=bool),
        method=method,
        split=split,
        moment_point="base origin",
        metadata=metadata,
    )
