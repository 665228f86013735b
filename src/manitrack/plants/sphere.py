r"""A unit point mass on S^2 (Section 7, eq. 7.1: nabla_qdot qdot = f): numpy and MuJoCo.

State: q in S^2 (unit 3-vector), v = qdot in T_q S^2 [1/s]. Input: a force f in T_q S^2 (a
3-vector; its normal part is removed, as the constraint force of the sphere would). With the
Levi-Civita connection of the round sphere, nabla_qdot qdot = qddot + |qdot|^2 q, so

    qddot = f_tangent - |qdot|^2 q.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from manitrack.geometry.s2 import S2, check_point, check_tangent
from manitrack.geometry.so3 import matrix_to_quat
from manitrack.plants.base import Plant, check_dt
from manitrack.plants.rigid_body import MujocoBody

__all__ = ["MujocoSphere", "NumpySphere"]


class _SphereBase(Plant):
    nq = 3
    nv = 3

    def __init__(self, dt: float = 1e-3, effort_limit: float | np.ndarray = np.inf):
        self.space = S2(effort_limit)  # [N] per component, for Realism(saturate=True)
        self.dt = check_dt(dt)  # [s]
        self._q, self._v = np.array([0.0, 0.0, 1.0]), np.zeros(3)
        self._hold(self._q, self._v)

    def _check_reset(self, q, v):
        q = check_point(q, "q")
        q = q / np.linalg.norm(q)
        v = np.zeros(3) if v is None else check_tangent(q, v, "v")
        return q, v - float(q @ v) * q


def _sphere_rhs(y, f):
    """(qdot, qddot) = (v, f - ((q . f) + |v|^2) q / |q|^2) for y = (q, v): 6 floats."""
    q0, q1, q2, v0, v1, v2 = y
    s = (q0 * f[0] + q1 * f[1] + q2 * f[2] + v0 * v0 + v1 * v1 + v2 * v2) / (
        q0 * q0 + q1 * q1 + q2 * q2)
    return v0, v1, v2, f[0] - s * q0, f[1] - s * q1, f[2] - s * q2


class NumpySphere(_SphereBase):
    r"""Classical RK4 on (q, v) in R^6 for qddot = f - (q.f) q - |v|^2 q, then a projection
    (q <- q/|q|, v <- v - (q.v) q) that keeps |q| = 1 and q . v = 0 to rounding; it moves the
    state by O(dt^5) per step, the size of RK4's own local error."""

    def _step(self, torque: np.ndarray) -> None:
        h, f = self.dt, torque.tolist()
        y0 = self._q.tolist() + self._v.tolist()
        k1 = _sphere_rhs(y0, f)
        k2 = _sphere_rhs([y + 0.5 * h * k for y, k in zip(y0, k1, strict=True)], f)
        k3 = _sphere_rhs([y + 0.5 * h * k for y, k in zip(y0, k2, strict=True)], f)
        k4 = _sphere_rhs([y + h * k for y, k in zip(y0, k3, strict=True)], f)
        y = [y0[i] + h / 6.0 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]) for i in range(6)]
        n = math.sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2])
        q = [y[0] / n, y[1] / n, y[2] / n]
        d = q[0] * y[3] + q[1] * y[4] + q[2] * y[5]
        self._q[...] = q
        self._v[...] = [y[3] - d * q[0], y[4] - d * q[1], y[5] - d * q[2]]
        self._t += h


class MujocoSphere(MujocoBody, _SphereBase):
    r"""A massless rod of length 1 on a ball joint with a unit point mass at its tip, gravity off.

    The pointing vector is q = R e_z. The tip carries eps = 1e-6 kg m^2 (MuJoCo needs a positive
    inertia), so a tip force f is applied as the world-frame force (1 + eps) f at the tip
    (``xfrc_applied``, held over a step): over the joint inertia 1 + eps about any axis normal
    to the rod it gives exactly d/dt (q x qdot) = q x f (docs/attitude_and_pointing.md).
    """

    EPS = 1e-6  # [kg m^2]

    def __init__(self, dt: float = 1e-3, effort_limit: float | np.ndarray = np.inf):
        _SphereBase.__init__(self, dt, effort_limit)
        self._build("point_on_sphere", "rod", 1.0, self.EPS * np.eye(3), np.empty(9)[2::3],
                    np.zeros(3), com=(0.0, 0.0, 1.0))

    def _mujoco_state(self, q, v):
        R = Rotation.align_vectors(q, [0.0, 0.0, 1.0])[0].as_matrix()  # the least, about e_z x q
        return matrix_to_quat(R), R.T @ np.cross(q, v)  # omega_world = q x v, no spin about q

    def _sync_advance(self):
        """After each ``mj_step``: R from the quaternion (mju_quat2Mat), q = R e_z (a live view
        of R), v = (R omega_body) x q with its normal part removed."""
        m, d, step, q2m = self.model, self.data, mujoco.mj_step, mujoco.mju_quat2Mat
        body = self._body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "rod")
        (q, v), f = self._held, self._in
        R = q.base  # the 9 entries of R, of which q is the last column
        qpos, qvel, xf, scale = d.qpos, d.qvel, d.xfrc_applied[body, :3], 1.0 + self.EPS

        def sync() -> None:
            q2m(R, qpos)
            R0, R1, q0, R3, R4, q1, R6, R7, q2 = R.tolist()
            b0, b1, b2 = qvel.tolist()
            w0, w1, w2 = R0 * b0 + R1 * b1 + q0 * b2, R3 * b0 + R4 * b1 + q1 * b2, \
                R6 * b0 + R7 * b1 + q2 * b2
            v0, v1, v2 = w1 * q2 - w2 * q1, w2 * q0 - w0 * q2, w0 * q1 - w1 * q0
            n = q0 * v0 + q1 * v1 + q2 * v2
            v[:] = (v0 - n * q0, v1 - n * q1, v2 - n * q2)

        def advance() -> None:
            np.multiply(f, scale, out=xf)
            step(m, d)
            sync()

        return sync, advance
