"""The base rows of the dynamics from the tree walk of the contact kinematics.

Eq. (25) needs ``tau_b = RNEA(q, qdot, q''*)[:n]``, which is affine in the
accelerations: ``tau_b = h(q, qdot) + M_b(q) q''*``, with ``h`` the base rows of RNEA at
zero acceleration (velocity and gravity terms) and ``M_b`` the base rows of the mass
matrix. The compiled walk that gives the contact Jacobians (`cfest.world_kinematics`)
also gives both, before ``q''*`` is known: ``h`` from each massive body's wrench at its
bias acceleration, ``M_b`` from the composite inertias (CRBA), in
`cfest.world_kinematics._base_terms`; `cfest.contact_kinematics.contact_kinematics` asks
for them with ``dynamics=``. Then ``tau_b`` costs one small product per sample. The
tests check ``h``, ``M_b`` and ``tau_b`` against pinocchio's RNEA and CRBA. Models the
walk does not cover use pinocchio's RNEA.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin


@dataclass(frozen=True, slots=True)
class BodyTable:
    """The model's bodies with mass, as arrays for the walk's base terms.

    Attributes:
        joint: (M,) the joint carrying each body. mass: (M,) [kg]. com: (M, 3)
            centre of mass in that joint's frame [m]. inertia: (M, 3, 3) about
            the centre of mass, joint axes [kg m^2].
        deeper: (n, nv) for base row r and coordinate c, the deeper of their two
            joints when one carries the other (whose composite inertia couples
            them), else 0; ``deeper[r, r]`` is row r's own joint.
        gravity: (3,) [m/s^2].
    """

    joint: np.ndarray
    mass: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    deeper: np.ndarray
    gravity: np.ndarray

    @property
    def arrays(self) -> tuple[np.ndarray, ...]:
        """The fields in the order the compiled walk takes them."""
        return (self.joint, self.mass, self.com, self.inertia, self.deeper, self.gravity)


def body_table(model: pin.Model, n: int) -> BodyTable:
    """`BodyTable` of a pinocchio model (one body per joint, as pinocchio merges them),
    for its first `n` velocity coordinates (the base)."""
    joints = [i for i in range(1, model.njoints) if model.inertias[i].mass > 0.0]
    joint_of_v = np.zeros(model.nv, dtype=np.int64)
    for i in range(1, model.njoints):
        jm = model.joints[i]
        joint_of_v[jm.idx_v : jm.idx_v + jm.nv] = i
    deeper = np.zeros((n, model.nv), dtype=np.int64)
    for r in range(n):
        for c in range(model.nv):
            jr, jc = int(joint_of_v[r]), int(joint_of_v[c])
            if jr in model.supports[jc]:
                deeper[r, c] = jc
            elif jc in model.supports[jr]:
                deeper[r, c] = jr
    return BodyTable(
        joint=np.array(joints, dtype=np.int64),
        mass=np.array([model.inertias[i].mass for i in joints]),
        com=np.array([model.inertias[i].lever for i in joints]).reshape(-1, 3),
        inertia=np.array([model.inertias[i].inertia for i in joints]).reshape(-1, 3, 3),
        deeper=deeper,
        gravity=np.array(model.gravity.linear, dtype=float),
    )


def base_rows(h: np.ndarray, M: np.ndarray, a: np.ndarray) -> np.ndarray:
    """(B, n) ``tau_b = h + M_b a`` from the walk's terms (B, n), (B, n, nv) and a (B, nv)."""
    return h + np.einsum("brc,bc->br", M, a)
