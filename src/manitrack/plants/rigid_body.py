r"""Rigid body with external torques on SO(3) (Section 6.1): a numpy RKMK4 integrator and MuJoCo.

State: q = R_world_body (3x3 rotation matrix), v = omega_body [rad/s]. Input: a torque in body
coordinates [N m]. Both plants integrate Euler's equations

    R_dot = R hat(omega),   I omega_dot + omega x I omega = torque,

with the torque held constant over a step (zero-order hold), and are checked against each other
in ``tests/test_attitude_control.py``.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin

from manitrack.arrays import readonly
from manitrack.errors import ConfigurationError
from manitrack.geometry.so3 import SO3, check_rotation, matrix_to_quat, right_jacobian_inv
from manitrack.plants.base import MujocoEngine, Plant, check_dt, finite_vector

__all__ = ["MujocoBody", "MujocoRigidBody", "NumpyRigidBody", "check_inertia"]


def check_inertia(inertia: np.ndarray) -> np.ndarray:
    """Validate a body inertia tensor [kg m^2]: symmetric, positive definite, and physical
    (each principal moment at most the sum of the other two, as MuJoCo requires)."""
    J = np.asarray(inertia, dtype=float)
    if J.shape == (3,):
        J = np.diag(J)
    if J.shape != (3, 3) or not np.all(np.isfinite(J)):
        raise ConfigurationError(
            f"inertia must be 3 principal moments or a finite 3x3 tensor [kg m^2], got shape "
            f"{J.shape}"
        )
    if not np.allclose(J, J.T, atol=1e-12):
        raise ConfigurationError("inertia tensor is not symmetric; pass (J + J^T)/2")
    lam = np.linalg.eigvalsh(J)
    if lam.min() < 1e-9:  # [kg m^2] (smaller moments overflow the angular rates of a step)
        raise ConfigurationError(f"inertia tensor must be positive definite, each principal "
                                 f"moment >= 1e-9 kg m^2; its eigenvalues are {lam}")
    if lam.max() > lam.sum() - lam.max() + 1e-12:
        raise ConfigurationError(
            f"inertia tensor is not physical: principal moments {lam} violate the triangle "
            "inequality (largest <= sum of the other two)"
        )
    return readonly(J)


class _RigidBodyBase(Plant):
    nq = 9  # q is a 3x3 rotation matrix
    nv = 3  # body angular velocity [rad/s]

    def __init__(self, inertia: np.ndarray, dt: float = 1e-3,
                 effort_limit: float | np.ndarray = np.inf):
        self.space = SO3(effort_limit)  # [N m] per body axis, for Realism(saturate=True)
        self.dt = check_dt(dt)  # [s]
        self.inertia = check_inertia(inertia)  # [kg m^2], body frame

    def _check_reset(self, q, v):
        return check_rotation(q, "q (R_world_body)"), finite_vector(v, 3, "v (omega_body)",
                                                                      "[rad/s]")


class NumpyRigidBody(_RigidBodyBase):
    r"""Euler's equations integrated by RKMK4 (Runge-Kutta-Munthe-Kaas, order 4).

    Over one step R(t + s) = R(t) exp(hat(Theta(s))), and (Theta, omega) solve
    Theta_dot = J_r(Theta)^-1 omega, omega_dot = I^-1 (torque - omega x I omega) from
    Theta(0) = 0 with classical RK4 (:func:`rkmk4`, c = 0). R stays a rotation to rounding (a
    product of exponentials, ``pin.exp3``); there is no projection.
    """

    def __init__(self, inertia: np.ndarray, dt: float = 1e-3,
                 effort_limit: float | np.ndarray = np.inf):
        super().__init__(inertia, dt, effort_limit)
        self._J = tuple(self.inertia.ravel().tolist())
        self._Ji = tuple(np.linalg.inv(self.inertia).ravel().tolist())
        self._R, self._w = np.eye(3), np.zeros(3)
        self._hold(self._R, self._w)

    def _step(self, torque: np.ndarray) -> None:
        theta, self._w[...] = rkmk4(self._w.tolist(), (0.0, 0.0, 0.0, *torque.tolist()),
                                    (0.0, 0.0, 0.0), self.dt, self._J, self._Ji)
        self._R[...] = self._R @ pin.exp3(np.array(theta))
        self._t += self.dt


def rkmk4(w0, f, c, h, J, Ji):
    """One RKMK4 step on floats of Euler's equations about the centre of mass c (body frame; the
    rigid body: c = 0) for a wrench f = (force, torque) at the body origin, the force held in the
    frame of R0 (``NumpyFreeBody``): classical RK4 from Theta(0) = 0, g(0) = force on

        Theta_dot = J_r(Theta)^-1 w,   w_dot = J_c^-1 (tau - c x g - w x J_c w),   g_dot = g x w,

    with J, Ji = J_c, J_c^-1 as row-major 9-tuples. Returns Theta(h) (R <- R exp(hat(Theta))) and
    w(h) as 3-lists."""
    fx, fy, fz, tx, ty, tz = f
    cx, cy, cz = c
    stages, w, g, a = [], w0, (fx, fy, fz), w0  # stage 1: Theta = 0, so Theta_dot = w0
    for k in (0.5 * h, 0.5 * h, h, 0.0):  # the slopes at the stage, then the next stage's state
        (x, y, z), (gx, gy, gz) = w, g
        p, q, r = J[0] * x + J[1] * y + J[2] * z, J[3] * x + J[4] * y + J[5] * z, \
            J[6] * x + J[7] * y + J[8] * z  # J_c w
        u = tx - (cy * gz - cz * gy) - (y * r - z * q)  # the torque about the com - w x J_c w
        v = ty - (cz * gx - cx * gz) - (z * p - x * r)
        t = tz - (cx * gy - cy * gx) - (x * q - y * p)
        b = (Ji[0] * u + Ji[1] * v + Ji[2] * t, Ji[3] * u + Ji[4] * v + Ji[5] * t,
             Ji[6] * u + Ji[7] * v + Ji[8] * t)
        stages.append((a, b))
        if k:
            w = (w0[0] + k * b[0], w0[1] + k * b[1], w0[2] + k * b[2])
            g = (fx + k * (gy * z - gz * y), fy + k * (gz * x - gx * z),
                 fz + k * (gx * y - gy * x))  # g0 + k g_dot, g_dot = g x w
            a = right_jacobian_inv((k * a[0], k * a[1], k * a[2]), w)
    (a1, b1), (a2, b2), (a3, b3), (a4, b4) = stages
    s = h / 6.0
    return ([s * (a1[i] + 2.0 * (a2[i] + a3[i]) + a4[i]) for i in range(3)],
            [w0[i] + s * (b1[i] + 2.0 * (b2[i] + b3[i]) + b4[i]) for i in range(3)])


class MujocoBody(MujocoEngine, Plant):
    """What MuJoCo's one-body plants share (beyond :class:`MujocoEngine`): one body on a ball
    joint or a free joint, gravity off, MuJoCo's RK4 at ``dt`` (as MuJoCo stores it), and the
    input buffer that ``advance()`` applies over one ``mj_step``. A subclass gives
    :meth:`_mujoco_state` and :meth:`_sync_advance` (``sync()`` refreshes the state buffers)."""

    def _build(self, name: str, body: str, mass: float, inertia: np.ndarray, q, v, *,
               com=(0.0, 0.0, 0.0), free: bool = False) -> None:
        """The body's ``mass`` [kg] and ``inertia`` tensor [kg m^2] about its centre of mass
        ``com`` [m] (body frame; MuJoCo's ``fullinertia``)."""
        spec = mujoco.MjSpec()
        spec.modelname = name
        link = spec.worldbody.add_body(name=body, mass=mass, ipos=com, explicitinertial=True,
                                       fullinertia=[*np.diag(inertia), *inertia[0, 1:],
                                                    inertia[1, 2]])
        kind = mujoco.mjtJoint.mjJNT_FREE if free else mujoco.mjtJoint.mjJNT_BALL
        link.add_joint(name="free" if free else "ball", type=kind)
        self._compile(spec, mujoco.mjtIntegrator.mjINT_RK4, gravity=False)
        self.dt = float(self.model.opt.timestep)
        self._hold(q, v)
        self._in = np.zeros(self.nv)
        self._sync, self._advance = self._sync_advance()

    def _step(self, torque: np.ndarray) -> None:
        self._in[:] = torque
        self._advance()

    def hot_loop_io(self):
        """``(q_view, v_view, input, advance)``, as :meth:`Plant.hot_loop_io`: MuJoCo's step
        and the refresh of the state buffers."""
        return *self._held, self._in, self._advance


class MujocoRigidBody(MujocoBody, _RigidBodyBase):
    """A MuJoCo body on a ball joint, gravity off, its full inertia tensor (``fullinertia``).

    The ball joint's qvel is the angular velocity in the body frame and ``qfrc_applied`` on its
    three dofs is a torque in the body frame, so the input is the body torque directly.
    MuJoCo's RK4 integrator is used (its semi-implicit Euler would be first order).
    """

    def __init__(self, inertia: np.ndarray, dt: float = 1e-3,
                 effort_limit: float | np.ndarray = np.inf):
        _RigidBodyBase.__init__(self, inertia, dt, effort_limit)
        self._build("rigid_body", "body", 1.0, self.inertia, np.eye(3), np.zeros(3))

    def _mujoco_state(self, R, w):
        return matrix_to_quat(R), w

    def _sync_advance(self):
        """R_world_body refreshed from the quaternion by mju_quat2Mat, omega from qvel."""
        m, d, step, q2m = self.model, self.data, mujoco.mj_step, mujoco.mju_quat2Mat
        (R, w), qpos, qvel, qfrc, torque = self._held, d.qpos, d.qvel, d.qfrc_applied, self._in
        R9 = R.reshape(9)

        def sync() -> None:
            q2m(R9, qpos)
            w[...] = qvel

        def advance() -> None:
            qfrc[...] = torque
            step(m, d)
            sync()

        return sync, advance
