"""The robot model: pinocchio from the URDF, with the configured base and contacts.

`load_model` builds a pinocchio model from a `RobotConfig`. The base is either
a free-flyer root joint (6-DoF, ``n = 6``) added by cfest, or URDF joints that
form a planar or partial base (``n`` = their count), which must come first in
the model's joint order. The actuated joints are every other 1-DoF joint.

Conventions (pinocchio's): for a free-flyer, ``q[:7]`` is the base position in
the world and its orientation quaternion (x, y, z, w); ``v[:6]`` the base's
linear and angular velocity in the base frame; ``a[:6]`` its spatial
acceleration in the base frame, ``[R^T x_ddot - omega x v_lin, omega_dot]``.

Contacts are point feet or ball feet. A ball rolls on the ground: the contact
point is `radius` below the ball's centre along world -z, and the no-slip
constraint holds at that point. See `contact_point_kinematics`.
"""

from __future__ import annotations

import os
import sys
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pinocchio as pin

from cfest.config import RobotConfig, load_config
from cfest.errors import ConfigError, ModelMismatch, closest
from cfest.world_kinematics import KinematicTree, kinematic_tree

WORLD_ALIGNED = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
GRAVITY = np.array([0.0, 0.0, -9.81])


@dataclass(frozen=True)
class RobotModel:
    """A pinocchio model with cfest's view of it.

    Attributes:
        config: The robot config it was built from.
        model: The pinocchio model.
        n_base: Base velocity coordinates ``n`` (6 for a free-flyer).
        nq_base: Base configuration coordinates (7 for a free-flyer).
        joint_names: Actuated joints (URDF names), model order.
        joint_idx_q: (J,) index of each actuated joint in q.
        joint_idx_v: (J,) index of each actuated joint in v.
        contact_frames: (C,) pinocchio frame id of each contact, config order.
        contact_radius: (C,) ball radius of each contact [m] (0 for a point).
        base_frame: Frame id of the base link.
        imu_frame: Frame id of the IMU's parent frame.
        imu_placement: The IMU's pose in `imu_frame`.
    """

    config: RobotConfig
    model: pin.Model
    n_base: int
    nq_base: int
    joint_names: tuple[str, ...]
    joint_idx_q: np.ndarray
    joint_idx_v: np.ndarray
    contact_frames: tuple[int, ...]
    contact_radius: np.ndarray
    base_frame: int
    imu_frame: int
    imu_placement: pin.SE3

    @property
    def is_free_flyer(self) -> bool:
        return self.config.base.kind == "free_flyer"

    @property
    def nq(self) -> int:
        return int(self.model.nq)

    @property
    def nv(self) -> int:
        return int(self.model.nv)

    @cached_property
    def tree(self) -> KinematicTree | None:
        """`cfest.world_kinematics.kinematic_tree` of the model (None: a joint it does not cover)."""
        return kinematic_tree(self.model)

    @cached_property
    def contact_support(self) -> np.ndarray:
        """(C, nv) bool: the velocity coordinates that move each contact frame."""
        model = self.model
        mask = np.zeros((len(self.contact_frames), self.nv), dtype=bool)
        for i, frame in enumerate(self.contact_frames):
            for joint in model.supports[model.frames[frame].parentJoint]:
                jm = model.joints[joint]
                if joint > 0:
                    mask[i, jm.idx_v : jm.idx_v + jm.nv] = True
        return mask

    @cached_property
    def mass(self) -> float:
        """Total mass [kg]."""
        return float(sum(inertia.mass for inertia in self.model.inertias))

    @cached_property
    def weight(self) -> float:
        """Body weight, mass times |g| [N]."""
        return self.mass * float(np.linalg.norm(self.model.gravity.linear))

    @cached_property
    def contact_joint_v(self) -> tuple[np.ndarray, ...]:
        """Per contact, the v indices of the actuated joints that move it (its limb)."""
        limbs = []
        for frame_id in self.contact_frames:
            joint = self.model.frames[frame_id].parentJoint
            idx = []
            while joint > 0:
                jm = self.model.joints[joint]
                if jm.idx_v >= self.n_base:
                    idx.extend(range(jm.idx_v, jm.idx_v + jm.nv))
                joint = self.model.parents[joint]
            limbs.append(np.array(sorted(idx), dtype=int))
        return tuple(limbs)

    def data(self) -> pin.Data:
        """A fresh pinocchio data for this model."""
        return self.model.createData()

    def configuration(self, base_q: np.ndarray, joint_position: np.ndarray) -> np.ndarray:
        """Assemble pinocchio configurations from base coordinates and joint positions.

        Args:
            base_q: (T, nq_base) base coordinates (free-flyer: xyz + quaternion xyzw).
            joint_position: (T, J) actuated joint positions, `joint_names` order.

        Returns:
            (T, nq) configurations.
        """
        q = np.zeros((len(joint_position), self.nq))
        return self.fill_configuration(q, base_q, joint_position)

    def velocity(self, base_v: np.ndarray, joint_velocity: np.ndarray) -> np.ndarray:
        """Assemble (T, nv) velocities (or accelerations) from base and joint parts."""
        v = np.zeros((len(joint_velocity), self.nv))
        return self.fill_velocity(v, base_v, joint_velocity)

    def fill_configuration(self, q: np.ndarray, base_q, joint_position) -> np.ndarray:
        """`configuration` written into the (T, nq) array `q` (parts may broadcast)."""
        q[:, : self.nq_base] = base_q
        q[:, columns(self.joint_idx_q)] = joint_position
        return q

    def fill_velocity(self, v: np.ndarray, base_v, joint_velocity) -> np.ndarray:
        """`velocity` written into the (T, nv) array `v` (parts may broadcast)."""
        v[:, : self.n_base] = base_v
        v[:, columns(self.joint_idx_v)] = joint_velocity
        return v


def columns(idx: np.ndarray) -> slice | np.ndarray:
    """`idx` as a slice when it is a run of consecutive columns (a copy-free assignment)."""
    if len(idx) and np.array_equal(idx, np.arange(idx[0], idx[0] + len(idx))):
        return slice(int(idx[0]), int(idx[0]) + len(idx))
    return idx


def load_model(config: RobotConfig | str | os.PathLike[str]) -> RobotModel:
    """Build the `RobotModel` a config describes.

    Args:
        config: The config, or the path of its ``robot.toml`` or of the folder
            holding it (read with `cfest.config.load_config`).

    Raises:
        ConfigError: The config or the URDF does not parse.
        ModelMismatch: A frame, joint or base the config names is not in the URDF.
    """
    if not isinstance(config, RobotConfig):
        config = load_config(config)
    model = _build_pinocchio(config)
    n_base, nq_base = _base_dims(config, model)
    names, idx_q, idx_v = _actuated_joints(config, model, n_base)
    frames = tuple(_frame_id(model, c.frame, f"contact '{c.name}'") for c in config.contacts)
    radius = np.array([c.radius for c in config.contacts])
    base_frame = _frame_id(model, config.base.link, "base.link")
    imu_frame, imu_placement = _imu(config, model, base_frame)
    return RobotModel(
        config=config,
        model=model,
        n_base=n_base,
        nq_base=nq_base,
        joint_names=names,
        joint_idx_q=idx_q,
        joint_idx_v=idx_v,
        contact_frames=frames,
        contact_radius=radius,
        base_frame=base_frame,
        imu_frame=imu_frame,
        imu_placement=imu_placement,
    )


def _build_pinocchio(config: RobotConfig) -> pin.Model:
    """The URDF's model; a free-flyer base gets its 6-DoF root joint, unless the URDF
    declares it (a ``floating`` joint from a world link to the base link).

    urdfdom reports some faults only on stderr and goes on without the part it
    could not read (a mass that is not a number leaves its link without
    inertia): its complaints are caught and made an error.
    """
    complaints = _stderr_of_c()
    try:
        with complaints as said:
            model = pin.buildModelFromUrdf(str(config.urdf))
            if config.base.kind == "free_flyer" and not _floats(model, config.base.link):
                model = pin.buildModelFromUrdf(str(config.urdf), pin.JointModelFreeFlyer())
    except (RuntimeError, ValueError) as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise ConfigError(
            f"{config.path}: URDF '{config.urdf}' does not parse: {_errors(said()) or first}"
        ) from err
    errors = _errors(said())
    if errors:
        raise ConfigError(f"{config.path}: URDF '{config.urdf}' does not parse: {errors}")
    return model


def _errors(lines: list[str]) -> str:
    """urdfdom's ``Error: ...`` lines, joined (where in its sources is left out)."""
    return "; ".join(line.split("Error:", 1)[1].strip() for line in lines if "Error:" in line)


@contextmanager
def _stderr_of_c() -> Iterator[Callable[[], list[str]]]:
    """The lines C code writes to file descriptor 2 in the block, kept from the terminal."""
    lines: list[str] = []
    try:
        saved = os.dup(2)
    except OSError:  # no stderr to take over
        yield lambda: lines
        return
    with tempfile.TemporaryFile() as caught:
        sys.stderr.flush()
        os.dup2(caught.fileno(), 2)
        try:
            yield lambda: lines
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            caught.seek(0)
            lines.extend(caught.read().decode(errors="replace").splitlines())


def _floats(model: pin.Model, link: str) -> bool:
    """Whether `link` hangs from the model's first joint and that joint is a free-flyer."""
    if model.njoints < 2 or model.joints[1].shortname() != "JointModelFreeFlyer":
        return False
    return model.existFrame(link) and model.frames[model.getFrameId(link)].parentJoint == 1


def _base_dims(config: RobotConfig, model: pin.Model) -> tuple[int, int]:
    if config.base.kind == "free_flyer":
        root = (
            model.frames[model.getFrameId(config.base.link)]
            if model.existFrame(config.base.link)
            else None
        )
        if root is None or root.parentJoint != 1:
            raise ModelMismatch(
                f"base.link '{config.base.link}' is not the URDF's root link, which a free-flyer "
                f"base needs; root link: '{_root_link(model)}'"
            )
        return 6, 7
    urdf_joints = list(model.names)[1:]
    for i, name in enumerate(config.base.joints):
        if name not in urdf_joints:
            raise ModelMismatch(
                f"base joint '{name}' is not in the URDF{closest(name, urdf_joints)}; "
                f"URDF joints: {', '.join(urdf_joints)}"
            )
        joint = model.joints[model.getJointId(name)]
        if joint.nv != 1 or joint.idx_v != i:
            raise ModelMismatch(
                f"base joint '{name}' must be a 1-DoF joint at position {i} of the URDF's "
                f"joint order (base joints first); it is at velocity index {joint.idx_v}"
            )
    n = len(config.base.joints)
    return n, n


def _root_link(model: pin.Model) -> str:
    for frame in model.frames:
        if frame.type == pin.FrameType.BODY and frame.parentJoint == 1:
            return frame.name
    return "?"


def _actuated_joints(
    config: RobotConfig, model: pin.Model, n_base: int
) -> tuple[tuple[str, ...], np.ndarray, np.ndarray]:
    names, idx_q, idx_v = [], [], []
    for joint_id in range(1, model.njoints):
        joint = model.joints[joint_id]
        if joint.idx_v < n_base:
            continue
        if joint.nq != 1 or joint.nv != 1:
            raise ModelMismatch(
                f"joint '{model.names[joint_id]}' has nq={joint.nq}, nv={joint.nv}; cfest supports "
                "1-DoF revolute and prismatic actuated joints (declare continuous joints as revolute)"
            )
        names.append(model.names[joint_id])
        idx_q.append(joint.idx_q)
        idx_v.append(joint.idx_v)
    return tuple(names), np.array(idx_q, dtype=int), np.array(idx_v, dtype=int)


def _frame_id(model: pin.Model, name: str, what: str) -> int:
    if not model.existFrame(name):
        frames = [f.name for f in model.frames]
        raise ModelMismatch(
            f"{what}: frame '{name}' is not in the URDF{closest(name, frames)}; "
            f"URDF frames: {', '.join(frames[1:])}"
        )
    return int(model.getFrameId(name))


def _imu(config: RobotConfig, model: pin.Model, base_frame: int) -> tuple[int, pin.SE3]:
    if config.imu.frame is not None:
        return _frame_id(model, config.imu.frame, "imu.frame"), pin.SE3.Identity()
    rotation = pin.rpy.rpyToMatrix(*config.imu.rpy)
    return base_frame, pin.SE3(rotation, np.array(config.imu.xyz))


def contact_point_kinematics(
    robot: RobotModel, data: pin.Data, contact: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, Jacobian and acceleration drift of a contact's ground point.

    Call after ``pin.computeJointJacobians``, ``pin.forwardKinematics(model,
    data, q, v, 0)`` and ``pin.updateFramePlacements`` at the sample.

    For a ball foot of radius r the point is ``c + d`` with ``d = -r e_z``
    (world), fixed in the world while the ball rolls. No slip means the
    material point at ``c + d`` does not move: ``v_c + omega x d = 0``, so
    ``J = J_c - [d]x J_omega``. Differentiating with ``d`` constant in the
    world gives ``a_c + omega_dot x d = 0``: the drift is the classical
    acceleration drift of the centre plus ``(J_omega_dot v) x d``. It is not
    the material point's classical acceleration, which adds a centripetal term.
    A point foot is the case r = 0 (EQUATIONS.md: LOCAL_WORLD_ALIGNED frames,
    classical drift).

    Returns:
        point (3,) in the world [m], J (3, nv) world-aligned, drift (3,) such
        that the constraint is ``J a + drift = 0`` [m/s^2].
    """
    frame = robot.contact_frames[contact]
    model = robot.model
    centre = data.oMf[frame].translation
    jac6 = pin.getFrameJacobian(model, data, frame, WORLD_ALIGNED)  # (6, nv)
    drift6 = pin.getFrameClassicalAcceleration(model, data, frame, WORLD_ALIGNED)
    d = np.array([0.0, 0.0, -robot.contact_radius[contact]])
    jac = jac6[:3] - pin.skew(d) @ jac6[3:]
    drift = drift6.linear + np.cross(drift6.angular, d)
    return centre + d, jac, drift
