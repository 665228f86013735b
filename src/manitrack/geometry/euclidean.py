r"""The R^n case of the paper (Section 5): joint-space error function and identity transport.

For an arm whose configuration space is a product of R (revolute with limits, prismatic) and
SO(2) (continuous joints, stored by Pinocchio as (cos, sin)), the configuration error is the
tangent vector

    e = q (-) r = pinocchio.difference(r, q)  in T_q Q = R^nv,

which is q - r for 1-coordinate joints and the wrapped angle difference for continuous ones.

Error function (Section 5):   phi(q, r) = 1/2 e^T Kp e,     grad phi(q, r) = Kp e.
Transport map (Section 5):    tau_(q, r) = id,              edot = qdot - r_dot.

Both joint types are flat (their natural metric has zero Christoffel symbols), so the identity is
the parallel transport and (A5), (A6) hold exactly: grad phi(r, q) = -Kp e = -grad phi(q, r).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from manitrack.arrays import as_matrix, readonly
from manitrack.geometry.base import ConfigurationSpace, ErrorFunction, IdentityTransport

__all__ = ["IdentityTransport", "JointSpace", "JointSpaceError"]


class JointSpace(ConfigurationSpace):
    """The configuration space of an arm: revolute/prismatic joints (R) and continuous ones
    (SO(2), Pinocchio's (cos, sin) pair), with e = pinocchio.difference(r, q)."""

    kind = "joint"

    def __init__(self, robot):
        self.robot = robot
        self.name = f"joint space of {robot.name} ({', '.join(robot.joint_names)})"
        self.shape = (robot.nq,)
        self.nv = robot.nv
        self.effort_limit = np.asarray(robot.effort_limit, dtype=float)
        self.dof_names = tuple(robot.joint_names)
        self.flat = robot.nq == robot.nv  # e = q - r

    def difference_batch(self, r, q):
        if self.flat:
            return np.asarray(q, dtype=float) - r
        diff, m = pin.difference, self.robot.pin_model
        return np.array([diff(m, ri, qi) for ri, qi in zip(r, q, strict=True)]).reshape(
            len(q), self.nv)

    def integrate(self, q, dv):
        return q + dv if self.flat else pin.integrate(self.robot.pin_model, q, dv)

    def check_configuration(self, q, name="q"):
        return self.robot.check_configuration(q, name=name)


class JointSpaceError(ErrorFunction):
    """phi(q, r) = 1/2 e^T Kp e with e = difference(r, q) (Section 5). Kp [N m / rad]."""

    def __init__(self, robot, kp: np.ndarray):
        self.robot = robot
        self.kp = readonly(as_matrix("Kp", kp, tuple(robot.joint_names)))

    def value(self, q: np.ndarray, r: np.ndarray) -> float:
        e = self.robot.difference(r, q)
        return float(0.5 * e @ self.kp @ e)

    def gradient(self, q: np.ndarray, r: np.ndarray) -> np.ndarray:
        """grad phi(q, r) = Kp e (the metric of R^n is the identity, (A1))."""
        return self.kp @ self.robot.difference(r, q)

    def values(self, e: np.ndarray) -> np.ndarray:
        return 0.5 * np.einsum("ni,ni->n", e @ self.kp, e)
