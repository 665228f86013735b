r"""A free rigid body on SE(3): a numpy RKMK4 integrator and a MuJoCo body on a free joint.

State: q = T_world_body (4x4), v = xi = (v_body, w_body), the body twist, linear then angular
[m/s, rad/s] (``pin.Motion``). Input: a body wrench (force, torque) [N, N m] (``pin.Force``),
applied at the body frame's origin and held over a step (zero-order hold: the force block in the
world frame, the torque block in the body frame, as MuJoCo's free joint). Both plants integrate
the Euler-Newton (Euler-Poincare) equations

    T_dot = T hat(xi),   I xi_dot - ad_xi^T I xi = f       (I xi_dot + xi x* I xi = f),

with I the 6x6 spatial inertia about the body origin (``pin.Inertia.matrix()``; the centre of
mass may be offset). Gravity is off. The two are cross-checked in ``tests/test_pose_control.py``.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin

from manitrack.errors import ConfigurationError, positive
from manitrack.geometry.se3 import SE3, check_pose
from manitrack.geometry.so3 import matrix_to_quat
from manitrack.plants.base import Plant, check_dt, finite_vector
from manitrack.plants.rigid_body import MujocoBody, check_inertia, rkmk4

__all__ = ["MujocoFreeBody", "NumpyFreeBody", "spatial_inertia"]


def spatial_inertia(mass: float, inertia: np.ndarray, com=(0.0, 0.0, 0.0)) -> pin.Inertia:
    """The body's ``pin.Inertia``: mass [kg], rotational inertia about the centre of mass
    [kg m^2] (3 principal moments or a 3x3 tensor, body frame) and the centre of mass [m] in the
    body frame. Refuses non-physical values (MuJoCo's triangle inequality) with the fix."""
    positive(mass, "mass (--mass)", "[kg]", error=ConfigurationError, must="finite and > 0")
    J = check_inertia(inertia)
    return pin.Inertia(float(mass), finite_vector(com, 3, "com", "[m]"), np.array(J))


def check_inertia_object(inertia) -> pin.Inertia:
    if not isinstance(inertia, pin.Inertia):
        raise ConfigurationError("inertia must be a pin.Inertia; build it with "
                                 "manitrack.plants.free_body.spatial_inertia(mass, I, com)")
    return inertia


class _FreeBodyBase(Plant):
    nq = 16  # q is a 4x4 homogeneous matrix
    nv = 6  # body twist (v, w)

    def __init__(self, inertia: pin.Inertia, dt: float = 1e-3,
                 effort_limit: float | np.ndarray = np.inf):
        self.space = SE3(effort_limit)  # [N, N m] per body axis, for Realism(saturate=True)
        self.inertia = check_inertia_object(inertia)
        self.dt = check_dt(dt)  # [s]
        self._T, self._xi = np.eye(4), np.zeros(6)
        self._hold(self._T, self._xi)  # state, q_view, v_view (and hot_loop_io) from Plant

    def _check_reset(self, q, v):
        return check_pose(q, "q (T_world_body)").copy(), finite_vector(
            v, 6, "v (body twist, linear then angular)", "[m/s, rad/s]")


class NumpyFreeBody(_FreeBodyBase):
    r"""Euler-Newton at the centre of mass c (body frame): m p_c_ddot = f_world exactly, and
    J_c w_dot + w x J_c w = tau - c x f_body by :func:`~manitrack.plants.rigid_body.rkmk4`.

    In the frame of R0, over a step h (force held in the world frame, torque in the body frame):
    the com's velocity is u(s) = v_c0 + s f / m (v_c0 = v0 + w0 x c), it moves by
    d_c = h v_c0 + h^2 f / 2m, R(s) = R0 exp(hat(Theta(s))), and with E = exp(hat(Theta(h)))
    T <- T (E, c + d_c - E c), v <- E^T u(h) - w(h) x c: a product of exponentials, so T stays
    a rigid motion to rounding (docs/pose_se3.md, "Plants").
    """

    def __init__(self, inertia: pin.Inertia, dt: float = 1e-3,
                 effort_limit: float | np.ndarray = np.inf):
        super().__init__(inertia, dt, effort_limit)
        J, c, h = inertia.inertia, inertia.lever, self.dt  # [kg m^2] about the com, com [m]
        self._par = (h / inertia.mass, 0.5 * h * h / inertia.mass, tuple(J.ravel().tolist()),
                     tuple(np.linalg.inv(J).ravel().tolist()), tuple(c.tolist()))
        self._G = np.eye(4)  # the step's increment (E, d): T <- T G
        self._views = (self._T[:3], self._G[:3, :3], self._G[:3, 3])

    def _step(self, wrench: np.ndarray) -> None:
        h, (k, hk, J, Ji, c), (T, E, d), xi = self.dt, self._par, self._views, self._xi
        f, x = wrench.tolist(), xi.tolist()
        theta, w = rkmk4(x[3:], f, c, h, J, Ji)
        (cx, cy, cz), (p, q, r) = c, x[3:]
        v0, v1, v2 = x[0] + q * cz - r * cy, x[1] + r * cx - p * cz, x[2] + p * cy - q * cx
        E[...] = pin.exp3(np.array(theta))
        (a, b, e), (g, j, l_), (n, o, s) = E.tolist()
        d0, d1, d2 = h * v0 + hk * f[0], h * v1 + hk * f[1], h * v2 + hk * f[2]  # d_c
        v0, v1, v2 = v0 + k * f[0], v1 + k * f[1], v2 + k * f[2]  # u(h)
        v0, v1, v2 = a * v0 + g * v1 + n * v2, b * v0 + j * v1 + o * v2, e * v0 + l_ * v1 + s * v2
        # d = c + d_c - E c, v = E^T u - w x c
        d[...] = (d0 + cx - a * cx - b * cy - e * cz, d1 + cy - g * cx - j * cy - l_ * cz,
                  d2 + cz - n * cx - o * cy - s * cz)
        p, q, r = w
        T[...] = np.dot(T, self._G)
        xi[...] = (v0 - q * cz + r * cy, v1 - r * cx + p * cz, v2 - p * cy + q * cx, *w)
        self._t += h


class MujocoFreeBody(MujocoBody, _FreeBodyBase):
    """A MuJoCo body on a free joint, gravity off, MuJoCo's RK4 integrator.

    MuJoCo's free-joint conventions differ from the body twist: ``qpos`` is (position, unit
    quaternion w x y z), ``qvel`` is (linear velocity of the body origin in the **world** frame,
    angular velocity in the **body** frame), and the dual ``qfrc_applied`` is (world force,
    body torque). So v_body = R^T qvel[:3] on the way out and qfrc[:3] = R f_body on the way in;
    the torque block passes through. The centre of mass goes in ``<inertial pos>`` and the
    rotational inertia about it in ``fullinertia``.
    """

    def __init__(self, inertia: pin.Inertia, dt: float = 1e-3,
                 effort_limit: float | np.ndarray = np.inf):
        _FreeBodyBase.__init__(self, inertia, dt, effort_limit)
        J = check_inertia(inertia.inertia)  # MuJoCo refuses non-physical tensors
        self._build("free_body", "body", float(inertia.mass), J, self._T, self._xi,
                    com=inertia.lever, free=True)

    def _mujoco_state(self, T, xi):
        R = T[:3, :3]
        return np.concatenate([T[:3, 3], matrix_to_quat(R)]), np.concatenate([R @ xi[:3], xi[3:]])

    def _sync_advance(self):
        """One ``mj_step`` with the held wrench applied, then T and xi refreshed in place."""
        m, d, dot = self.model, self.data, np.dot
        step, q2m = mujoco.mj_step, mujoco.mju_quat2Mat
        R9 = np.empty(9)
        R = R9.reshape(3, 3)
        f_lin, f_ang = d.qfrc_applied[:3], d.qfrc_applied[3:]
        w_lin, w_ang = self._in[:3], self._in[3:]
        pos, quat, v_lin, v_ang = d.qpos[:3], d.qpos[3:], d.qvel[:3], d.qvel[3:]
        x_lin, x_ang = self._xi[:3], self._xi[3:]
        T_rot, T_pos = self._T[:3, :3], self._T[:3, 3]

        def sync() -> None:
            q2m(R9, quat)
            T_rot[...] = R
            T_pos[...] = pos
            dot(v_lin, R, out=x_lin)  # v_body = R^T v_world
            x_ang[...] = v_ang

        def advance() -> None:
            dot(R, w_lin, out=f_lin)  # the force in the world frame, held over the step
            f_ang[...] = w_ang
            step(m, d)
            sync()

        return sync, advance
