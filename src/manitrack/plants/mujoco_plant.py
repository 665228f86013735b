r"""An independent plant: MuJoCo, built from the same URDF as the Pinocchio model
(:func:`manitrack.plants.mjcf.build_mjcf`). MuJoCo integrates

    M(q) qddot + C(q, v) v + g(q) = f - D v + f_frictionloss + f_limits

with ``f`` written into ``mjData.qfrc_applied`` (no actuator, no effort limit), D the URDF's
damping and frictionloss its friction (``urdf_dynamics``, or ``damping`` / ``friction`` each),
joint limits off unless ``joint_limits=True``. Joints are matched to Pinocchio's by name; a
continuous joint's (cos theta, sin theta) is MuJoCo's hinge angle theta. Integrators ``"euler"``
(damping implicit), ``"implicitfast"``, ``"rk4"``. See docs/plants.md.
"""

from __future__ import annotations

import functools
from typing import Any

import mujoco
import numpy as np
import pinocchio as pin

from manitrack.errors import ConfigurationError, URDFError, positive
from manitrack.geometry.so3 import matrix_to_quat, quat_to_matrix
from manitrack.model.robot import RobotModel
from manitrack.plants.base import MujocoEngine
from manitrack.plants.mjcf import MjcfBuild, build_mjcf
from manitrack.plants.pinocchio_plant import ArmPlant

INTEGRATORS = {
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    "rk4": mujoco.mjtIntegrator.mjINT_RK4,
}

# MuJoCo's warnings go to the console only, not to MUJOCO_LOG.TXT in the user's folder
_log = mujoco.MjLogConfig.get()
_log.logto_file = False
_log.set()


def frictionloss_solver(dt: float) -> tuple[float, float]:
    """(B [1/s], d0) of the soft constraint MuJoCo makes of a joint's frictionloss F, with the
    solver defaults this plant's joints keep (solref, solimp) and the step ``dt`` [s]: the force
    it finds is f = -clip((qacc + B v) / R, -F, F), R = (1 - d0) / d0 dof_invweight0, with
    B = 2 / (d_max max(t_c, 2 dt)) (solref's time constant t_c, floored at two steps by MuJoCo;
    solimp = (d0, d_max, ...), d0 the impedance at zero violation). The laws' friction
    compensation inverts it (:mod:`manitrack.controllers.joint`)."""
    m = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><joint/><geom size='0.1'/></body></worldbody></mujoco>")
    (t_c, _), (d0, d_max) = m.dof_solref[0], m.dof_solimp[0][:2]
    return 2.0 / (float(d_max) * max(float(t_c), 2.0 * dt)), float(d0)


mj_step = mujoco.mj_step


class MujocoPlant(MujocoEngine, ArmPlant):
    """MuJoCo simulation of ``robot``, built from its URDF (see the module docstring).
    ``applied`` / :meth:`report` say what MuJoCo applies; ``mjcf`` is the cached conversion;
    :meth:`to_xml` the simulated model (with this plant's options) as MJCF."""

    def __init__(
        self,
        robot: RobotModel,
        dt: float = 1e-3,  # [s]
        integrator: str = "euler",
        gravity: bool = True,
        urdf_dynamics: bool = True,
        joint_limits: bool = False,
        payload_kg: float = 0.0,  # [kg] point mass at the end-effector frame (model mismatch)
        damping: bool | None = None,  # URDF viscous damping (default: urdf_dynamics)
        friction: bool | None = None,  # URDF Coulomb friction as frictionloss (default: same)
    ):
        super().__init__(robot, dt, integrator, INTEGRATORS, gravity, urdf_dynamics, damping,
                         friction)
        self.joint_limits = bool(joint_limits)
        self.mjcf: MjcfBuild = build_mjcf(robot)

        spec = self.mjcf.spec()
        # no contacts (no geoms), no auto-reset: a diverging run keeps its non-finite state
        bits = mujoco.mjtDisableBit
        spec.option.disableflags |= int(bits.mjDSBL_CONTACT) | int(bits.mjDSBL_AUTORESET)
        off = mujoco.mjtLimited.mjLIMITED_FALSE
        for joint in spec.joints:
            joint.actfrclimited = off  # only actuators are clamped; we use qfrc_applied anyway
            if joint.name in robot.joint_names:  # (another joint: refused below)
                i = robot.joint_names.index(joint.name)
                joint.damping = np.r_[self._D[i], np.zeros(np.size(joint.damping) - 1)]
                joint.frictionloss = float(self._F[i])
            if not joint_limits:
                joint.limited = off
        self.payload_kg, self._spec = float(payload_kg), spec
        self._compile(spec, INTEGRATORS[integrator], gravity)
        m = self.model
        if self.payload_kg:
            add_payload(m, robot, self.payload_kg)
            mujoco.mj_setConst(m, self.data)
        self._scratch: mujoco.MjData | None = None
        # joints matched by name
        pm = robot.pin_model
        mj_names = [m.joint(i).name for i in range(m.njnt)]
        missing = [n for n in robot.joint_names if n not in mj_names]
        extra = [n for n in mj_names if n not in robot.joint_names]
        if missing or extra or m.nv != robot.nv:
            raise URDFError(
                f"MuJoCo's model of {robot.urdf_path} does not match Pinocchio's: joints missing "
                f"in MuJoCo {missing}, extra in MuJoCo {extra} (MuJoCo nv = {m.nv}, Pinocchio "
                f"nv = {robot.nv}). Check locked joints and joint types in the URDF."
            )
        joints = [(pm.joints[j], mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, pm.names[j]))
                  for j in range(1, pm.njoints)]
        self._dof = np.array([m.jnt_dofadr[jid] for _, jid in joints], dtype=np.intp)
        # (Pinocchio's q index, MuJoCo's qpos index) of the revolute / prismatic joints and of
        # the continuous ones ((cos, sin) in Pinocchio, an angle in MuJoCo)
        self._rev_q, self._rev_adr, self._cont_q, self._cont_adr = (
            np.array([(jm.idx_q, m.jnt_qposadr[jid]) for jm, jid in joints
                      if (jm.nq == jm.nv) == revolute], dtype=np.intp).reshape(-1, 2).T[k]
            for revolute in (True, False) for k in (0, 1))
        # fast path: same order, no continuous joints, so q = qpos and v = qvel
        self._identity = not self._cont_q.size and m.nq == robot.nq and all(
            np.array_equal(a, np.arange(self.nv)) for a in (self._dof, self._rev_adr, self._rev_q))
        d = self.data
        self._qpos, self._qvel, self._qfrc = d.qpos, d.qvel, d.qfrc_applied
        self._hold(*((d.qpos, d.qvel) if self._identity  # else: Pinocchio's order (_sync)
                     else (np.zeros(self.nq), np.zeros(self.nv))))

        notes = list(self.mjcf.notes)
        if self.payload_kg:
            notes.append(f"payload: {self.payload_kg} kg point mass at {robot.ee_frame!r}")
        notes.append("URDF effort limits are not applied (torques enter through qfrc_applied)")
        if robot.inertia_note != "as in the URDF":
            notes.append(f"built from the URDF file, so the model's modified inertias "
                         f"({robot.inertia_note}) are NOT in this plant: it simulates the URDF's "
                         "robot")
        if not joint_limits:
            notes.append("joint position limits off (joint_limits=False), as in PinocchioPlant")
        self.applied = self._applied(
            "mujoco", m.dof_damping[self._dof], m.dof_frictionloss[self._dof],
            m.dof_armature[self._dof], joint_limits=self.joint_limits,
            torque_input="mjData.qfrc_applied (generalised force, by joint name)",
            notes=tuple(notes),
            extra={"mjcf": str(self.mjcf.path), "mujoco_version": mujoco.__version__},
        )

    def _mujoco_state(self, q: np.ndarray, v: np.ndarray):
        """(qpos, qvel) of a Pinocchio state (continuous joints: the angle atan2(sin, cos))."""
        qpos, qvel, c = np.zeros(self.model.nq), np.zeros(self.model.nv), self._cont_q
        qpos[self._rev_adr], qvel[self._dof] = q[self._rev_q], v
        qpos[self._cont_adr] = np.arctan2(q[c + 1], q[c])
        return qpos, qvel

    # ------------------------------------------------------------------ interface
    def to_xml(self) -> str:
        """The simulated model, with this plant's options, as MJCF text."""
        return self._spec.to_xml()

    def _sync(self) -> None:
        if not self._identity:  # Pinocchio's q of MuJoCo's qpos (continuous joints: cos, sin)
            (q, v), qpos, c = self._held, self._qpos, self._cont_q
            q[self._rev_q] = qpos[self._rev_adr]
            q[c], q[c + 1] = np.cos(qpos[self._cont_adr]), np.sin(qpos[self._cont_adr])
            v[:] = self._qvel[self._dof]

    def _step(self, torque: np.ndarray) -> None:
        self._qfrc[self._dof] = torque
        mj_step(self.model, self.data)
        self._sync()

    def hot_loop_io(self):
        """As :meth:`Plant.hot_loop_io`; when the joint orders agree the torque buffer is
        ``qfrc_applied`` itself and ``advance`` is ``mj_step`` (auto-reset off)."""
        if self._identity:
            return (*self._live, self._qfrc, functools.partial(mj_step, self.model, self.data))
        return super().hot_loop_io()

    # ------------------------------------------------------------------ MuJoCo's dynamics terms
    def _scratch_at(self, q: np.ndarray, v: np.ndarray) -> mujoco.MjData:
        if self._scratch is None:
            self._scratch = mujoco.MjData(self.model)
        d = self._scratch
        d.qpos[:], d.qvel[:] = self._mujoco_state(np.asarray(q, float), np.asarray(v, float))
        mujoco.mj_forward(self.model, d)
        return d

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """MuJoCo's M(q) (with armature) in the model's joint order [kg m^2]. State untouched."""
        full = np.zeros((self.model.nv, self.model.nv))
        mujoco.mj_fullM(self.model, self._scratch_at(q, np.zeros(self.nv)), full)
        return full[np.ix_(self._dof, self._dof)]

    def bias(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """MuJoCo's C(q, v) v + g(q) (``qfrc_bias``) in the model's joint order [N m]."""
        return self._scratch_at(q, v).qfrc_bias[self._dof].copy()

    def passive_force(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """MuJoCo's passive force (``qfrc_passive``, here -D v) in the model's order [N m]."""
        return self._scratch_at(q, v).qfrc_passive[self._dof].copy()


def consistency(
    robot: RobotModel,
    n_samples: int,
    rng: np.random.Generator,
    speed: float = 2.0,  # [rad/s] velocities drawn uniformly in [-speed, speed]
) -> dict[str, Any]:
    r"""Pinocchio against MuJoCo at ``n_samples`` random states (q inside the limits, v random).

    Relative errors, largest over the samples:

        mass_matrix_rel_err = max ||M_pin(q) - M_mj(q)||_F / ||M_pin(q)||_F
        bias_rel_err        = max ||h_pin(q, v) - h_mj(q, v)||_2 / ||h_pin(q, v)||_2

    with h = C(q, v) v + g(q). Also the gravity-free bias (Coriolis only) and, when the URDF has
    damping, the damping force (MuJoCo's ``qfrc_passive`` against -D v).
    """
    if int(n_samples) < 1:
        raise ConfigurationError(f"n_samples must be >= 1, got {n_samples}")
    plant, D = MujocoPlant(robot, urdf_dynamics=True), robot.damping
    err = dict.fromkeys(("mass_matrix", "bias", "coriolis", "damping"), 0.0)

    def rel(key: str, x, ref, floor=0.0) -> None:
        scale = max(np.linalg.norm(ref), floor, np.finfo(float).tiny)
        err[key] = max(err[key], float(np.linalg.norm(x - ref) / scale))

    for _ in range(int(n_samples)):
        q = robot.random_configuration(rng)
        v = rng.uniform(-speed, speed, robot.nv)
        rel("mass_matrix", plant.mass_matrix(q), robot.mass_matrix(q))
        h_pin, h_mj = robot.bias(q, v), plant.bias(q, v)
        rel("bias", h_mj, h_pin)
        # Coriolis alone: subtract each engine's gravity (bias at v = 0)
        # (against 1e-6 |h| where C v vanishes: a 1-dof arm has none, 1e-15 / 1e-308 is noise)
        rel("coriolis", h_mj - plant.bias(q, np.zeros(robot.nv)), h_pin - robot.gravity(q),
            1e-6 * np.linalg.norm(h_pin))
        if np.any(D != 0):
            rel("damping", plant.passive_force(q, v), -D * v)
    err["damping"] = err["damping"] if np.any(D != 0) else None
    return {"n_samples": int(n_samples), **{f"{k}_rel_err": e for k, e in err.items()},
            "mujoco_version": mujoco.__version__, "mjcf": str(plant.mjcf.path)}


def ee_body(model: mujoco.MjModel, robot: RobotModel) -> tuple[int, np.ndarray]:
    """The MuJoCo body holding the robot's end-effector frame, and the frame's position in it [m].

    The end-effector frame sits at ``frame.placement`` in the frame of its parent joint, which is
    the frame of the MuJoCo body holding the joint of the same name (URDF link frames).
    """
    pm = robot.pin_model
    frame = pm.frames[pm.getFrameId(robot.ee_frame)]
    joint_name = pm.names[frame.parentJoint]
    jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, joint_name)
    if jid < 0:
        raise ConfigurationError(f"MuJoCo model has no joint {joint_name!r} for the end effector")
    return int(model.jnt_bodyid[jid]), np.asarray(frame.placement.translation, float)


def add_payload(model: mujoco.MjModel, robot: RobotModel, mass: float) -> None:
    """Add a point mass ``mass`` [kg] at the robot's end-effector frame (:func:`ee_body`) to the
    compiled model.

    The body's mass, centre of mass and inertia tensor are combined with the point mass
    (``pin.Inertia``'s sum: the parallel-axis theorem) and re-diagonalised into MuJoCo's
    principal-axes form. The caller runs ``mj_setConst`` (the lockstep engine: once per batch).
    """
    positive(mass, "payload", "[kg]", error=ConfigurationError)
    b, p = ee_body(model, robot)
    R1 = quat_to_matrix(model.body_iquat[b])
    body = (pin.Inertia(float(model.body_mass[b]), np.array(model.body_ipos[b]),
                        R1 @ np.diag(model.body_inertia[b]) @ R1.T)
            + pin.Inertia(float(mass), p, np.zeros((3, 3))))
    w, R = np.linalg.eigh(body.inertia)
    if np.linalg.det(R) < 0:
        R[:, 0] = -R[:, 0]
    model.body_mass[b] = body.mass
    model.body_ipos[b] = body.lever
    model.body_inertia[b] = w
    model.body_iquat[b] = matrix_to_quat(R)
