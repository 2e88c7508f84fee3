"""The contact force regulator for a position-controlled robot (Zhang et al., eqs. 27, 35).

The regulator turns a desired overall contact force into stance-joint
accelerations (eq. 27), and those into joint position commands a stiff
position servo can follow (eq. 35). Its feedback is the torque-free estimate
of eq. (25), so no joint torque or force sensing is needed.

Notation (EQUATIONS.md): ``Lambda, Phi, eta`` from eq. (14); ``J_pC`` and
``J_thetaC`` the base and stance-joint columns of the stacked stance contact
Jacobians; ``H`` maps contact forces to the overall contact forces
``f_G = H f_C`` (eq. 15). cfest takes ``H = U^T`` with ``U`` an orthonormal
basis of the range of ``J_pC``: then ``H H^T = I`` and ``J_pC = H^T J_G``
with ``J_G = H J_pC`` (eq. 18), and in single stance ``f_G`` is the contact
force in the directions the base can feel (x, z for a planar biped).

    Pi      = (J_G Lambda^-1 J_G^T)^-1 (H H^T)^-1 H
    Upsilon = (J_G Lambda^-1 J_G^T)^-1 J_G Lambda^-1
    thetaC_dd_d = -(Pi J_thetaC)^+ (f_G_d + k_I sum (f_G_d - f_G_hat) dt
                                    - Upsilon (Phi thetaS_dd_d + eta))        (eq. 27)
    thetaC_d(t+dt) = thetaC(t) + k_theta (thetaC_dot(t) dt + thetaC_dd_d dt^2 / 2)  (eq. 35)

`contact_force_estimate` is eq. (25) from the same terms, for an online loop;
`velocity_command` is the servo's velocity feed-forward that goes with eq. (35).

Velocity terms are deliberately not compensated (the paper, after eq. 34):
with the commanded accelerations applied exactly, the force obeys eq. (33),
``(f_d - f) + k_I sum (f_d - f_hat) dt = epsilon`` with
``epsilon = Pi Jdot_C qdot - Upsilon Omega qdot`` (eq. 34).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from cfest.errors import UsageError
from cfest.estimate import ContactSpaceTerms


@dataclass(frozen=True, slots=True)
class RegulatorTerms:
    """The matrices of eq. (27) at one sample.

    Attributes:
        H: (g, 3k) overall-force map, ``f_G = H f_C``.
        J_G: (g, n) overall contact Jacobian, eq. (18).
        Pi: (g, 3k) ``(J_G Lambda^-1 J_G^T)^-1 H`` (``H H^T = I``).
        Upsilon: (g, n) ``(J_G Lambda^-1 J_G^T)^-1 J_G Lambda^-1``.
    """

    H: np.ndarray
    J_G: np.ndarray
    Pi: np.ndarray
    Upsilon: np.ndarray


def overall_force_map(J_pC: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """``H = U^T``, U an orthonormal basis of range(J_pC) (eqs. 15-18), signs fixed.

    Each basis vector is oriented so that its largest entry is positive, which
    makes single-stance ``f_G`` the contact force components themselves for a
    planar or point-foot model.
    """
    u, s, _ = np.linalg.svd(J_pC, full_matrices=False)
    basis = u[:, s > tol * max(s[0], 1.0)]  # (3k, g)
    signs = np.sign(basis[np.argmax(np.abs(basis), axis=0), np.arange(basis.shape[1])])
    basis = basis * signs
    order = np.argsort(np.argmax(np.abs(basis), axis=0), kind="stable")
    return basis[:, order].T


def regulator_terms(terms: ContactSpaceTerms) -> RegulatorTerms:
    """Pi and Upsilon of eq. (27) from the contact-space terms of eq. (14)."""
    H = overall_force_map(terms.J_pC)
    J_G = H @ terms.J_pC  # Zhang et al., eq. (18) with H H^T = I
    Lambda_inv = np.linalg.inv(terms.Lambda)
    inertia = np.linalg.inv(J_G @ Lambda_inv @ J_G.T)  # (g, g)
    return RegulatorTerms(H=H, J_G=J_G, Pi=inertia @ H, Upsilon=inertia @ J_G @ Lambda_inv)


def stance_acceleration(
    terms: ContactSpaceTerms,
    reg: RegulatorTerms,
    force_desired: np.ndarray,
    integral: np.ndarray,
    swing_acceleration_desired: np.ndarray,
) -> np.ndarray:
    """The stance-joint accelerations that drive the overall force to the desired one.

    Args:
        terms: Eq. (14) terms at time t.
        reg: Eq. (27) matrices at time t.
        force_desired: (g,) desired overall force at t + dt [N].
        integral: (g,) ``k_I sum (f_d - f_hat) dt`` including this step [N].
        swing_acceleration_desired: (s,) commanded swing-joint accelerations.

    Returns:
        (c,) desired stance-joint accelerations, `joint_partition` stance order.
    """
    feedforward = reg.Upsilon @ (terms.Phi @ swing_acceleration_desired + terms.eta)
    gain = reg.Pi @ terms.J_thetaC  # (g, c)
    return -np.linalg.pinv(gain) @ (
        force_desired + integral - feedforward
    )  # Zhang et al., eq. (27)


def position_command(
    position: np.ndarray,
    velocity: np.ndarray,
    acceleration_desired: np.ndarray,
    k_theta: np.ndarray,
    dt: float,
) -> np.ndarray:
    """Joint position commands that realise desired accelerations on a position servo.

    Args:
        position: (c,) measured stance-joint positions at t.
        velocity: (c,) their velocities at t.
        acceleration_desired: (c,) eq. (27)'s accelerations for t + dt.
        k_theta: (c,) diagonal of the hand-tuned gain matrix.
        dt: Control period [s].
    """
    return position + k_theta * (velocity * dt + 0.5 * acceleration_desired * dt * dt)  # eq. (35)


def velocity_command(
    velocity: np.ndarray,
    acceleration_desired: np.ndarray,
    k_omega: np.ndarray,
    dt: float,
) -> np.ndarray:
    """The servo's velocity feed-forward for eq. (35)'s position command.

    ``thetaC_dot_d = thetaC_dot(t) + k_omega thetaC_dd_d dt``: with ``k_omega = 1``
    the rate the joint has after one step at the desired acceleration. On a PD
    servo, ``kv (thetaC_dot_d - thetaC_dot) = kv k_omega dt thetaC_dd_d`` is a
    torque proportional to the desired acceleration with no velocity feedback,
    unlike eq. (35)'s ``kp k_theta thetaC_dot dt``.

    Args:
        velocity: (c,) measured stance-joint rates at t [rad/s].
        acceleration_desired: (c,) eq. (27)'s accelerations for t + dt [rad/s^2].
        k_omega: (c,) diagonal gain (1 is the one-step prediction).
        dt: Control period [s].
    """
    return velocity + k_omega * acceleration_desired * dt


def contact_force_estimate(
    terms: ContactSpaceTerms,
    base_acceleration: np.ndarray,
    swing_acceleration: np.ndarray,
) -> np.ndarray:
    """Eq. (25) at one sample from the explicit terms of eq. (14).

    ``f_hat = (J_pC^T)^+ (Lambda p'' + Phi thetaS'' + Omega qdot + eta)``, the
    minimum-norm split where only the total is observable (eq. 16).

    Args:
        terms: Eq. (14) at the sample.
        base_acceleration: (n,) measured base acceleration ``p''``.
        swing_acceleration: (s,) swing-joint accelerations (the references, eq. 24).

    Returns:
        (3k,) contact forces on the robot, world frame [N].
    """
    tau_b = terms.Lambda @ base_acceleration + terms.Phi @ swing_acceleration
    tau_b = tau_b + terms.Omega_qd_plus_eta
    return np.linalg.pinv(terms.J_pC.T, rcond=1e-9) @ tau_b  # Zhang et al., eq. (25)


def force_from_stance_acceleration(
    terms: ContactSpaceTerms,
    reg: RegulatorTerms,
    stance_acceleration_actual: np.ndarray,
    swing_acceleration_actual: np.ndarray,
    drift: np.ndarray,
) -> np.ndarray:
    """The overall force the stance accelerations produce, eq. (30).

    ``f_G = -Pi J_thetaC thetaC_dd - Pi Jdot_C qdot + Upsilon (Omega qdot + eta + Phi thetaS_dd)``.
    """
    return -reg.Pi @ (terms.J_thetaC @ stance_acceleration_actual + drift) + reg.Upsilon @ (
        terms.Omega_qd_plus_eta + terms.Phi @ swing_acceleration_actual
    )  # Zhang et al., eq. (30)


@dataclass
class ForceRegulator:
    """The integral state of eq. (27) and the gains, for one controller.

    Attributes:
        k_I: (g,) or scalar integral gains [1/s].
        k_theta: (c,) or scalar diagonal of eq. (35)'s gain.
        dt: Control period [s].
        integral: The running ``k_I sum (f_d - f_hat) dt`` [N]; reset when the
            stance set changes (its dimension changes with it).
    """

    k_I: float | np.ndarray
    k_theta: float | np.ndarray
    dt: float
    integral: np.ndarray = field(default_factory=lambda: np.zeros(0))
    _stance: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        """Refuse a period or gains the control law cannot run with.

        Raises:
            UsageError: `dt` is not a finite positive period, or a gain is
                negative or not finite.
        """
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise UsageError(f"dt {self.dt!r}: expected the control period in seconds, > 0")
        for name in ("k_I", "k_theta"):
            gain = np.asarray(getattr(self, name), dtype=float)
            if not np.all(np.isfinite(gain) & (gain >= 0)):
                raise UsageError(f"{name} {getattr(self, name)!r}: expected finite gains >= 0")

    def reset(self) -> None:
        """Forget the integral (at touchdown)."""
        self.integral = np.zeros(0)
        self._stance = ()

    def step(
        self,
        terms: ContactSpaceTerms,
        stance: tuple[int, ...],
        force_desired_contacts: np.ndarray,
        force_estimate_contacts: np.ndarray,
        swing_acceleration_desired: np.ndarray,
        stance_position: np.ndarray,
        stance_velocity: np.ndarray,
        integrate: bool = True,
    ) -> tuple[np.ndarray, np.ndarray]:
        """One control cycle: eq. (27) then eq. (35).

        Args:
            terms: Eq. (14) at t for this stance set.
            stance: The contacts in stance.
            force_desired_contacts: (3k,) desired stance contact forces at t + dt, world [N].
            force_estimate_contacts: (3k,) eq. (25) estimate at t (any split: only
                ``H f`` is used, which every split shares) [N].
            swing_acceleration_desired: (s,) commanded swing accelerations.
            stance_position, stance_velocity: (c,) measured stance joints at t.
            integrate: False holds the integral (the estimate is not valid this
                step, e.g. a foot was in the air over the last step).

        Returns:
            Stance-joint position commands (c,) for t + dt and the accelerations (c,).
        """
        reg = regulator_terms(terms)
        f_d = reg.H @ force_desired_contacts
        f_hat = reg.H @ force_estimate_contacts
        if stance != self._stance or self.integral.shape != f_d.shape:
            self.integral, self._stance = np.zeros_like(f_d), stance
        if integrate:
            self.integral = self.integral + self.k_I * (f_d - f_hat) * self.dt
        accel = stance_acceleration(terms, reg, f_d, self.integral, swing_acceleration_desired)
        k_theta = np.broadcast_to(self.k_theta, accel.shape)
        return position_command(stance_position, stance_velocity, accel, k_theta, self.dt), accel
