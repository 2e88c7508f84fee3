"""Batched contact-point kinematics: `cfest.model.contact_point_kinematics` for many samples.

The world-frame joint Jacobian ``J_w`` (spatial velocities at the world
origin, pinocchio's ``data.J``), and for each contact frame its body's twist
``J_w v`` and bias acceleration ``dJ_w v``, come from one compiled pass over
the kinematic tree for the whole batch (`cfest.world_kinematics`); the
contact-point quantities follow by vectorized algebra, only for the contacts
and columns a caller asks for.

For a contact whose frame (a ball's centre, or a point foot) is at ``c``, the
ground point is ``p = c - r e_z`` (r = 0 for a point foot). With ``J_w``
restricted to the joints that support the frame, and ``omega``, ``alpha`` the
frame's angular velocity and drift acceleration:

    J      = J_lin - [p]x J_ang                  (material point at p, world axes)
    drift  = a_lin + alpha x p + omega x v_c     (classical drift of c, plus alpha x (p - c))

which is exactly `cfest.model.contact_point_kinematics` (LOCAL_WORLD_ALIGNED,
rolling ball: the centripetal term uses the centre, not p); the tests check it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from cfest.base_dynamics import BodyTable
from cfest.errors import UsageError
from cfest.model import RobotModel
from cfest.world_kinematics import frame_motion, frame_positions_and_jacobian


def support_masks(robot: RobotModel) -> np.ndarray:
    """(C, nv) bool: the velocity coordinates that move each contact frame."""
    return robot.contact_support


def _rows_cols(a: np.ndarray, idx: np.ndarray | slice, cols: np.ndarray) -> np.ndarray:
    """``a[idx][:, :, cols]`` of a (B, 6, nv) array, by two `np.take` (faster than indexing)."""
    rows = a[idx] if isinstance(idx, slice) else np.take(a, idx, axis=0)
    return np.take(rows, cols, axis=2)


def _cross_columns(p: np.ndarray, w: np.ndarray) -> np.ndarray:
    """(B, 3, N) ``p x w`` for (B, 3) p and (B, 3, N) columns w."""
    px, py, pz = p[:, 0, None], p[:, 1, None], p[:, 2, None]
    out = np.empty_like(w)
    out[:, 0] = py * w[:, 2] - pz * w[:, 1]
    out[:, 1] = pz * w[:, 0] - px * w[:, 2]
    out[:, 2] = px * w[:, 1] - py * w[:, 0]
    return out


@dataclass(frozen=True, slots=True)
class ContactKinematics:
    """Kinematics of a batch of B samples, from which contact quantities are drawn.

    Attributes:
        joint_jacobian_world: (B, 6, nv) pinocchio's ``data.J`` (linear; angular).
        contact_twist: (B, C, 6) spatial velocity ``[v_O; ω]`` of each contact
            frame's body (``J_w v`` over its supporting joints); None when built
            without rates.
        contact_bias: (B, C, 6) its bias acceleration ``dJ_w v`` (the spatial
            acceleration with every joint acceleration 0); None without rates.
        centre_world: (B, C, 3) contact frame origins [m].
        velocity: (B, nv) the velocities.
        base_origin_world: (B, 3) base link origin [m].
        radius: (C,) ball radius of each contact [m].
        support: (C, nv) bool, the coordinates that move each contact.
        base_terms: With ``dynamics``: the base rows of the dynamics,
            ``tau_b = h + M_b q''`` (`cfest.base_dynamics`), as (B, n) h and
            (B, n, nv) M_b; else None.
    """

    joint_jacobian_world: np.ndarray
    contact_twist: np.ndarray | None
    contact_bias: np.ndarray | None
    centre_world: np.ndarray
    velocity: np.ndarray
    base_origin_world: np.ndarray
    radius: np.ndarray
    support: np.ndarray
    base_terms: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def point_world(self) -> np.ndarray:
        """(B, C, 3) ground contact points [m]."""
        point = self.centre_world.copy()
        point[..., 2] -= self.radius
        return point

    def contact_jacobian(
        self, c: int, idx: np.ndarray | None = None, cols: np.ndarray | None = None
    ) -> np.ndarray:
        """(b, 3, len(cols)) LOCAL_WORLD_ALIGNED Jacobian of contact `c`'s ground point."""
        idx = slice(None) if idx is None else idx
        cols = np.arange(self.support.shape[1]) if cols is None else cols
        jw = _rows_cols(self.joint_jacobian_world, idx, cols) * self.support[c, cols]
        point = self.centre_world[idx, c] - np.array([0.0, 0.0, self.radius[c]])
        return jw[:, :3] - _cross_columns(point, jw[:, 3:])

    def contact_drift(self, c: int, idx: np.ndarray | None = None) -> np.ndarray:
        """(b, 3) drift of contact `c`: ``J a + drift = 0`` while it holds [m/s^2]."""
        if self.contact_twist is None or self.contact_bias is None:
            raise UsageError("contact drift needs kinematics built with rates=True")
        idx = slice(None) if idx is None else idx
        twist, rate = self.contact_twist[idx, c], self.contact_bias[idx, c]
        centre = self.centre_world[idx, c]
        point = centre - np.array([0.0, 0.0, self.radius[c]])
        omega = twist[:, 3:]
        v_centre = twist[:, :3] + np.cross(omega, centre)
        return rate[:, :3] + np.cross(rate[:, 3:], point) + np.cross(omega, v_centre)

    def point_velocity(self, c: int, idx: np.ndarray, v: np.ndarray) -> np.ndarray:
        """(b, 3) velocity ``J v`` of contact `c`'s ground point for velocities v (b, nv).

        Equal to ``contact_jacobian(c, idx) @ v`` without forming the Jacobian:
        with ``(v_O, omega)`` the twist ``J_w v`` at the world origin, the
        point ``p`` moves at ``v_O + omega x p``.
        """
        cols = np.flatnonzero(self.support[c])
        twist = np.einsum(
            "bin,bn->bi", _rows_cols(self.joint_jacobian_world, idx, cols), v[:, cols]
        )
        point = self.centre_world[idx, c] - np.array([0.0, 0.0, self.radius[c]])
        return twist[:, :3] + np.cross(twist[:, 3:], point)

    @property
    def jacobian(self) -> np.ndarray:
        """(B, C, 3, nv) all contact Jacobians."""
        return np.stack([self.contact_jacobian(c) for c in range(len(self.radius))], axis=1)

    @property
    def drift(self) -> np.ndarray:
        """(B, C, 3) all contact drifts."""
        return np.stack([self.contact_drift(c) for c in range(len(self.radius))], axis=1)

    @property
    def point_velocity_world(self) -> np.ndarray:
        """(B, C, 3) no-slip velocity ``J v`` of each ground point [m/s]."""
        return np.einsum("bcin,bn->bci", self.jacobian, self.velocity)


def contact_kinematics(
    robot: RobotModel,
    q: np.ndarray,
    v: np.ndarray,
    data: pin.Data | None = None,
    *,
    rates: bool = True,
    dynamics: BodyTable | None = None,
) -> ContactKinematics:
    """Kinematics of a batch of samples (see the module docstring).

    The world Jacobians, the contact bodies' twists and bias accelerations and
    the contact (and, for a non-free-flyer, base) frame positions come from one
    compiled pass over the kinematic tree (`cfest.world_kinematics`). A model
    with a joint that pass does not cover takes one pinocchio call per sample
    (``computeJointJacobiansTimeVariation``, or ``computeJointJacobians``
    without `rates`, and ``updateFramePlacement``), with the same result.

    Args:
        robot: The model.
        q: (B, nq) configurations; v: (B, nv) velocities.
        data: Pinocchio data to reuse.
        rates: Also compute the contact bodies' twists and bias accelerations
            (needed for `ContactKinematics.contact_drift`); without them those
            fields are None.
        dynamics: The model's bodies: also give the base rows of the dynamics
            (`ContactKinematics.base_terms`), from the same pass; ignored
            without `rates` or where the compiled pass does not cover the model.
    """
    free = robot.is_free_flyer
    frames = [*robot.contact_frames, *([] if free else [robot.base_frame])]
    n_contacts = len(robot.contact_frames)
    terms = None
    tree = robot.tree
    if tree is not None:
        joint = np.array([robot.model.frames[f].parentJoint for f in frames])
        offset = np.array([robot.model.frames[f].placement.translation for f in frames])
        if rates:
            arrays = None if dynamics is None else dynamics.arrays
            jw, placed, twist, bias, terms = frame_motion(tree, q, v, joint, offset, arrays)
            twist, bias = twist[:, :n_contacts], bias[:, :n_contacts]
        else:
            jw, placed = frame_positions_and_jacobian(tree, q, joint, offset)
            twist = bias = None
    else:
        jw, djw, placed = _pinocchio_pass(robot, q, v, data, frames, rates)
        twist, bias = _body_motion(robot, jw, djw, v) if rates else (None, None)
    origin = np.array(q[:, :3], dtype=float) if free else placed[:, n_contacts]
    return ContactKinematics(
        jw,
        twist,
        bias,
        placed[:, :n_contacts],
        np.asarray(v, float),
        origin,
        robot.contact_radius,
        support_masks(robot),
        terms,
    )


def _body_motion(
    robot: RobotModel, jw: np.ndarray, djw: np.ndarray, v: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(B, C, 6) twist ``J_w v`` and bias ``dJ_w v`` of each contact's body, from the Jacobians."""
    support = support_masks(robot)
    twist = np.einsum("bin,cn,bn->bci", jw, support, v)
    bias = np.einsum("bin,cn,bn->bci", djw, support, v)
    return twist, bias


def _pinocchio_pass(robot, q, v, data, frames, rates):
    """`world_kinematics` by one pinocchio call per sample, for joints it does not cover."""
    model, data = robot.model, data if data is not None else robot.data()
    b, nv = len(q), robot.nv
    jw = np.empty((b, 6, nv))
    djw = np.empty((b, 6, nv)) if rates else None
    placed = np.empty((b, len(frames), 3))
    place = pin.updateFramePlacement
    for k in range(b):
        if rates:
            djw[k] = pin.computeJointJacobiansTimeVariation(model, data, q[k], v[k])
            jw[k] = data.J
        else:
            jw[k] = pin.computeJointJacobians(model, data, q[k])
        row = placed[k]
        for i, f in enumerate(frames):
            row[i] = place(model, data, f).translation
    return jw, djw, placed
