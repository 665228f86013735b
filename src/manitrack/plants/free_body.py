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

import numpy as np
import pinocchio as pin

from manitrack.errors import ConfigurationError
from manitrack.geometry.se3 import SE3, check_pose
from manitrack.plants.base import Plant, PlantState, check_dt
from manitrack.plants.rigid_body import check_inertia, matrix_to_quat, rkmk4_rotation

__all__ = ["MujocoFreeBody", "NumpyFreeBody", "spatial_inertia"]


def spatial_inertia(mass: float, inertia: np.ndarray, com=(0.0, 0.0, 0.0)) -> pin.Inertia:
    """The body's ``pin.Inertia``: mass [kg], rotational inertia about the centre of mass
    [kg m^2] (3 principal moments or a 3x3 tensor, body frame) and the centre of mass [m] in the
    body frame. Refuses non-physical values (MuJoCo's triangle inequality) with the fix."""
    if not (np.isfinite(mass) and mass > 0):
        raise ConfigurationError(f"mass must be finite and > 0 [kg], got {mass}")
    J = check_inertia(inertia)
    c = np.asarray(com, dtype=float)
    if c.shape != (3,) or not np.all(np.isfinite(c)):
        raise ConfigurationError(f"com must be a finite 3-vector [m], got {com!r}")
    return pin.Inertia(float(mass), c, np.array(J))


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
        self._T = np.eye(4)
        self._xi = np.zeros(6)
        self._hold(self._T, self._xi)  # state, q_view, v_view (and hot_loop_io) from Plant

    def _check_reset(self, q, v):
        T = check_pose(q, "q (T_world_body)")
        xi = np.zeros(6) if v is None else np.asarray(v, dtype=float)
        if xi.shape != (6,) or not np.all(np.isfinite(xi)):
            raise ConfigurationError(
                f"v (body twist, linear then angular) must be a finite 6-vector [m/s, rad/s], "
                f"got {np.asarray(v)!r}")
        return T.copy(), xi.copy()


class NumpyFreeBody(_FreeBodyBase):
    r"""Euler-Newton integrated by RKMK4 (Runge-Kutta-Munthe-Kaas, order 4) on SE(3).

    Over one step T(t + s) = T(t) exp(hat(Theta(s))), and (Theta, xi) solve
    Theta_dot = J_r(Theta)^-1 xi = Jlog6(exp6(Theta)) xi, xi_dot = I^-1 (f + ad_xi^T I xi) from
    Theta(0) = 0 with classical RK4. T stays a rigid motion to rounding (a product of
    exponentials); there is no projection. Over a step the force is held constant in the world
    frame and the torque in the body frame (at stage Theta the body force is R(Theta)^T f_v),
    which is what MuJoCo's free joint does with a constant ``qfrc_applied``: the two plants then
    differ by integration error only (a body-frame hold would differ from MuJoCo's by O(dt)).

    With the centre of mass at the body origin, rotation and translation decouple (the angular
    block of ad_xi^T I xi is m v x v + (J w) x w): the step is then the rigid body's RKMK4 for the
    rotation (``rigid_body.rkmk4_rotation``, on floats) and the exact solution for the
    translation under the held world force, v_world(s) = R0 (v0 + s f / m). This is the same
    method (RKMK4 of the rotation block of Jlog6 is Jlog3's), without its error in translation,
    and costs about what an SO(3) step costs.
    """

    def __init__(self, inertia: pin.Inertia, dt: float = 1e-3,
                 effort_limit: float | np.ndarray = np.inf):
        super().__init__(inertia, dt, effort_limit)
        self._I = inertia.matrix()
        self._Iinv = np.linalg.inv(self._I)
        J = inertia.inertia
        self._split = None if np.any(inertia.lever) else (  # centre of mass at the origin
            float(inertia.mass), tuple(J.ravel().tolist()),
            tuple(np.linalg.inv(J).ravel().tolist()))
        self._G = np.eye(4)  # the step's increment (E, d): T <- T G, one 3x4 product
        self._views = (self._T[:3], self._G[:3, :3], self._G[:3, 3])

    def reset(self, q: np.ndarray, v: np.ndarray | None = None) -> PlantState:
        T, xi = self._check_reset(q, v)
        self._T[:] = T
        self._xi[:] = xi
        self._t = 0.0
        return self.state

    def _acc(self, xi, f, R_rel=None):
        if R_rel is not None:  # the force is held in the world frame (class docstring)
            f = np.concatenate([R_rel.T @ f[:3], f[3:]])
        return self._Iinv @ (f + pin.Motion(xi).action.T @ (self._I @ xi))

    def _step_split(self, wrench: np.ndarray) -> None:
        """T <- T (E, d), xi <- (E^T u, w(h)): E = exp(hat(Theta(h))) from the rotation's RKMK4,
        u = v0 + h f / m the world velocity v_world(h) in the frame of R0 and
        d = h v0 + h^2 f / 2m = R0^T (p(h) - p(0)) (class docstring); floats, then one product."""
        h, (m, J, Ji), (T, E, d), xi = self.dt, self._split, self._views, self._xi
        f, x = wrench.tolist(), xi.tolist()
        theta, w = rkmk4_rotation(x[3:], f[3:], h, J, Ji)
        k, hk = h / m, 0.5 * h * h / m
        u0, u1, u2 = x[0] + k * f[0], x[1] + k * f[1], x[2] + k * f[2]
        d[...] = (h * x[0] + hk * f[0], h * x[1] + hk * f[1], h * x[2] + hk * f[2])
        E[...] = pin.exp3(np.array(theta))
        T[...] = np.dot(T, self._G)
        (a, b, c), (e, g, j), (m_, n, o) = E.tolist()
        xi[...] = (a * u0 + e * u1 + m_ * u2, b * u0 + g * u1 + n * u2, c * u0 + j * u1 + o * u2,
                   *w)  # (E^T u, w(h))
        self._t += h

    def _step(self, wrench: np.ndarray) -> None:
        if self._split is not None:
            return self._step_split(wrench)
        h = self.dt
        x0 = self._xi
        b1 = self._acc(x0, wrench)
        a1 = x0  # J_r(0)^-1 = I
        x2 = x0 + 0.5 * h * b1
        E = pin.exp6(0.5 * h * a1)
        a2 = pin.Jlog6(E) @ x2
        b2 = self._acc(x2, wrench, E.rotation)
        x3 = x0 + 0.5 * h * b2
        E = pin.exp6(0.5 * h * a2)
        a3 = pin.Jlog6(E) @ x3
        b3 = self._acc(x3, wrench, E.rotation)
        x4 = x0 + h * b3
        E = pin.exp6(h * a3)
        a4 = pin.Jlog6(E) @ x4
        b4 = self._acc(x4, wrench, E.rotation)
        theta = h / 6.0 * (a1 + 2 * a2 + 2 * a3 + a4)
        self._xi[:] = x0 + h / 6.0 * (b1 + 2 * b2 + 2 * b3 + b4)
        self._T[:] = self._T @ pin.exp6(theta).homogeneous
        self._t += h


_FREE_BODY_MJCF = """
<mujoco model="free_body">
  <option timestep="{dt!r}" gravity="0 0 0" integrator="RK4"/>
  <worldbody>
    <body name="body" pos="0 0 0">
      <freejoint name="free"/>
      <inertial pos="{cx!r} {cy!r} {cz!r}" mass="{m!r}"
                fullinertia="{ixx!r} {iyy!r} {izz!r} {ixy!r} {ixz!r} {iyz!r}"/>
    </body>
  </worldbody>
</mujoco>
"""


class MujocoFreeBody(_FreeBodyBase):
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
        import mujoco

        super().__init__(inertia, dt, effort_limit)
        J = check_inertia(inertia.inertia)  # MuJoCo refuses non-physical tensors
        c = inertia.lever
        xml = _FREE_BODY_MJCF.format(
            dt=float(dt), m=float(inertia.mass), cx=float(c[0]), cy=float(c[1]), cz=float(c[2]),
            ixx=float(J[0, 0]), iyy=float(J[1, 1]), izz=float(J[2, 2]),
            ixy=float(J[0, 1]), ixz=float(J[0, 2]), iyz=float(J[1, 2]))
        self._mj = mujoco
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.data = mujoco.MjData(self.model)
        self.dt = float(self.model.opt.timestep)
        self._w = np.zeros(6)  # the wrench held over the next step
        self._advance = self._make_advance()

    def _make_advance(self):
        """One ``mj_step`` with ``self._w`` applied, then T and xi refreshed in place: one
        ``mju_quat2Mat``, the frame changes as ``np.dot`` into contiguous views (cheaper per call
        than MuJoCo's 3x3 helpers), no temporaries."""
        m, d, dot = self.model, self.data, np.dot
        step, q2m = self._mj.mj_step, self._mj.mju_quat2Mat
        R9 = np.empty(9)
        R = R9.reshape(3, 3)
        f_lin, f_ang = d.qfrc_applied[:3], d.qfrc_applied[3:]
        w_lin, w_ang = self._w[:3], self._w[3:]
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

        self._sync = sync
        return advance

    def reset(self, q: np.ndarray, v: np.ndarray | None = None) -> PlantState:
        T, xi = self._check_reset(q, v)
        self._mj.mj_resetData(self.model, self.data)
        R = T[:3, :3]
        self.data.qpos[:3] = T[:3, 3]
        self.data.qpos[3:] = matrix_to_quat(R)
        self.data.qvel[:3] = R @ xi[:3]
        self.data.qvel[3:] = xi[3:]
        self._mj.mj_forward(self.model, self.data)
        self._sync()
        return self.state

    def _step(self, wrench: np.ndarray) -> None:
        self._w[:] = wrench
        self._advance()

    def hot_loop_io(self):
        """``(q_view, v_view, wrench_in, advance)``, as :meth:`Plant.hot_loop_io`, with
        MuJoCo's step and the frame changes."""
        return self._T, self._xi, self._w, self._advance

    @property
    def state(self) -> PlantState:
        return PlantState(float(self.data.time), self._T.copy(), self._xi.copy())
