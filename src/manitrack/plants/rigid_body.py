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

from manitrack.errors import ConfigurationError
from manitrack.geometry.so3 import SO3, check_rotation, exp, hat, right_jacobian_inv
from manitrack.plants.base import Plant, PlantState

__all__ = ["MujocoRigidBody", "NumpyRigidBody", "check_inertia", "quat_to_matrix",
           "matrix_to_quat"]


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
    if lam.min() <= 0:
        raise ConfigurationError(f"inertia tensor is not positive definite (eigenvalues {lam})")
    if lam.max() > lam.sum() - lam.max() + 1e-12:
        raise ConfigurationError(
            f"inertia tensor is not physical: principal moments {lam} violate the triangle "
            "inequality (largest <= sum of the other two)"
        )
    J = J.copy()
    J.setflags(write=False)
    return J


def quat_to_matrix(quat_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion (w, x, y, z), MuJoCo's order (mju_quat2Mat)."""
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, np.asarray(quat_wxyz, dtype=float))
    return R.reshape(3, 3)


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix (mju_mat2Quat)."""
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(R, dtype=float).ravel())
    return quat


class _RigidBodyBase(Plant):
    nq = 9  # q is a 3x3 rotation matrix
    nv = 3  # body angular velocity [rad/s]

    def _check_reset(self, q, v):
        R = check_rotation(q, "q (R_world_body)")
        w = np.zeros(3) if v is None else np.asarray(v, dtype=float)
        if w.shape != (3,) or not np.all(np.isfinite(w)):
            raise ConfigurationError(
                f"v (omega_body) must be a finite 3-vector [rad/s], got {np.asarray(v)!r}"
            )
        return R, w


class NumpyRigidBody(_RigidBodyBase):
    r"""Euler's equations integrated by RKMK4 (Runge-Kutta-Munthe-Kaas, order 4).

    Over one step R(t + s) = R(t) exp(hat(Theta(s))), and (Theta, omega) solve
    Theta_dot = J_r(Theta)^-1 omega, omega_dot = I^-1 (torque - omega x I omega) from
    Theta(0) = 0 with classical RK4. R stays a rotation to rounding (it is a product of
    exponentials); there is no projection.
    """

    def __init__(self, inertia: np.ndarray, dt: float = 1e-3,
                 effort_limit: float | np.ndarray = np.inf):
        self.space = SO3(effort_limit)  # [N m] per body axis, for Realism(saturate=True)
        if not (np.isfinite(dt) and dt > 0):
            raise ConfigurationError(f"dt must be > 0 [s], got {dt}")
        self.inertia = check_inertia(inertia)  # [kg m^2], body frame
        self._inertia_inv = np.linalg.inv(self.inertia)
        self.dt = float(dt)  # [s]
        self._R = np.eye(3)
        self._w = np.zeros(3)
        self._t = 0.0

    def reset(self, q: np.ndarray, v: np.ndarray | None = None) -> PlantState:
        self._R, self._w = self._check_reset(q, v)
        self._R = self._R.copy()
        self._w = self._w.copy()
        self._t = 0.0
        return self.state

    def _rhs(self, theta, w, tau):
        J = self.inertia
        return right_jacobian_inv(theta) @ w, self._inertia_inv @ (tau - hat(w) @ (J @ w))

    def _step(self, torque: np.ndarray) -> None:
        h = self.dt
        th0, w0 = np.zeros(3), self._w
        a1, b1 = self._rhs(th0, w0, torque)
        a2, b2 = self._rhs(th0 + 0.5 * h * a1, w0 + 0.5 * h * b1, torque)
        a3, b3 = self._rhs(th0 + 0.5 * h * a2, w0 + 0.5 * h * b2, torque)
        a4, b4 = self._rhs(th0 + h * a3, w0 + h * b3, torque)
        theta = h / 6.0 * (a1 + 2 * a2 + 2 * a3 + a4)
        self._w = w0 + h / 6.0 * (b1 + 2 * b2 + 2 * b3 + b4)
        self._R = self._R @ exp(theta)
        self._t += h

    @property
    def state(self) -> PlantState:
        return PlantState(self._t, self._R.copy(), self._w.copy())


_RIGID_BODY_MJCF = """
<mujoco model="rigid_body">
  <option timestep="{dt!r}" gravity="0 0 0" integrator="RK4"/>
  <worldbody>
    <body name="body" pos="0 0 0">
      <joint name="ball" type="ball" damping="0" armature="0"/>
      <inertial pos="0 0 0" mass="1" fullinertia="{ixx!r} {iyy!r} {izz!r} {ixy!r} {ixz!r} {iyz!r}"/>
    </body>
  </worldbody>
</mujoco>
"""


class MujocoRigidBody(_RigidBodyBase):
    """A MuJoCo body on a ball joint, gravity off, full inertia tensor via ``fullinertia``.

    The ball joint's qvel is the angular velocity in the body frame and ``qfrc_applied`` on its
    three dofs is a torque in the body frame, so the input is the body torque directly.
    MuJoCo's RK4 integrator is used (its semi-implicit Euler would be first order).
    """

    def __init__(self, inertia: np.ndarray, dt: float = 1e-3,
                 effort_limit: float | np.ndarray = np.inf):
        self.space = SO3(effort_limit)  # [N m] per body axis, for Realism(saturate=True)
        if not (np.isfinite(dt) and dt > 0):
            raise ConfigurationError(f"dt must be > 0 [s], got {dt}")
        self.inertia = check_inertia(inertia)
        J = self.inertia
        xml = _RIGID_BODY_MJCF.format(
            dt=float(dt), ixx=float(J[0, 0]), iyy=float(J[1, 1]), izz=float(J[2, 2]),
            ixy=float(J[0, 1]), ixz=float(J[0, 2]), iyz=float(J[1, 2]),
        )
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.data = mujoco.MjData(self.model)
        self.dt = float(self.model.opt.timestep)

    def reset(self, q: np.ndarray, v: np.ndarray | None = None) -> PlantState:
        R, w = self._check_reset(q, v)
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = matrix_to_quat(R)
        self.data.qvel[:] = w
        mujoco.mj_forward(self.model, self.data)
        return self.state

    def _step(self, torque: np.ndarray) -> None:
        self.data.qfrc_applied[:] = torque
        mujoco.mj_step(self.model, self.data)

    @property
    def state(self) -> PlantState:
        return PlantState(float(self.data.time), quat_to_matrix(self.data.qpos),
                          np.array(self.data.qvel, dtype=float))

    def hot_loop_io(self):
        """``(q_view, v_view, torque_in, advance)`` for the runner's loop (no torque check: the
        runner checks): R_world_body in a buffer refreshed from the quaternion by mju_quat2Mat
        after each ``mj_step``, ``qvel`` and ``qfrc_applied`` live."""
        m, d, step, q2m = self.model, self.data, mujoco.mj_step, mujoco.mju_quat2Mat
        R, qpos = np.empty(9), d.qpos
        q2m(R, qpos)

        def advance() -> None:
            step(m, d)
            q2m(R, qpos)

        return R.reshape(3, 3), d.qvel, d.qfrc_applied, advance
