r"""A plant that integrates the robot's own Pinocchio dynamics (ABA).

Equations of motion, per velocity coordinate (nv), with the URDF's <dynamics> entries when
``urdf_dynamics=True``:

    M(q) qddot + C(q, v) v + g(q) = f - D v - F_c(v)          D = diag(damping) [N m s/rad]

with the Coulomb friction ``F_c(v) = F tanh(v / v_s)`` [N m], ``v_s = friction_velocity``
(MuJoCo's frictionloss constraint agrees while joints slide: docs/plants.md). Integrators
(step ``h = dt``):

* ``"semi-implicit-euler"`` (default), MuJoCo's ``euler`` with its implicit damping::

      (M(q) + h D) a = f - C v - g - D v - F_c(v),    v+ = v + h a,    q+ = q (+) h v+

  (``h D`` added to ABA as armature: one ABA call per step).
* ``"rk4"``: classical Runge-Kutta on (q, v) with explicit damping, as MuJoCo's ``rk4``::

      q_i = q (+) h sum_j A_ij v_j,   v_i = v + h sum_j A_ij a_j,   a_i = FD(q_i, v_i, f)
      q+ = q (+) h sum_i b_i v_i,     v+ = v + h sum_i b_i a_i,     b = (1, 2, 2, 1) / 6

Gravity off sets Pinocchio's model gravity to zero (in a private copy of the model).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from types import MappingProxyType
from typing import Any

import numpy as np
import pinocchio as pin

from manitrack.errors import ConfigurationError, positive
from manitrack.geometry.euclidean import JointSpace
from manitrack.model.robot import RobotModel
from manitrack.plants.base import Plant, check_dt, finite_vector

INTEGRATORS = ("semi-implicit-euler", "rk4")


@dataclass(frozen=True)
class AppliedDynamics:
    """What a plant applies beyond M qddot + C v + g = f: the model report shows it.

    Per-joint mappings are keyed by joint name, in the model's joint order.
    """

    engine: str  # "mujoco" or "pinocchio"
    integrator: str
    dt: float  # [s]
    gravity: bool
    urdf_dynamics: bool
    damping: Mapping[str, float]  # viscous D per joint [N m s/rad] (or [N s/m])
    friction: Mapping[str, float]  # Coulomb friction per joint [N m] (MuJoCo: frictionloss)
    armature: Mapping[str, float]  # added rotor inertia per joint [kg m^2]
    joint_limits: bool  # True if the plant enforces position limits
    torque_input: str  # how the torque enters
    notes: tuple[str, ...] = ()
    extra: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("damping", "friction", "armature", "extra"):
            object.__setattr__(self, name, MappingProxyType(dict(getattr(self, name))))

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly copy."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "extra"}
        out.update({k: dict(v) for k, v in out.items() if isinstance(v, Mapping)},
                   notes=list(self.notes), **self.extra)
        return out


class ArmPlant(Plant):
    """What both arm plants share: their options, checked and set here (robot, space, dt,
    integrator, gravity, the URDF's damping and friction: each defaults to ``urdf_dynamics``),
    and the report of what they apply (:class:`AppliedDynamics`)."""

    applied: AppliedDynamics

    def __init__(self, robot: RobotModel, dt, integrator: str, choices, gravity: bool,
                 urdf_dynamics: bool, damping: bool | None, friction: bool | None) -> None:
        if integrator not in choices:
            raise ConfigurationError(f"integrator (--integrator) {integrator!r} is not one of "
                                     f"{type(self).__name__}'s: choose from {', '.join(choices)}")
        self.robot, self.space, self.dt = robot, JointSpace(robot), check_dt(dt)
        self.nq, self.nv, self.integrator, self.gravity_on = robot.nq, robot.nv, integrator, \
            bool(gravity)
        self.damping_on = bool(urdf_dynamics if damping is None else damping)
        self.friction_on = bool(urdf_dynamics if friction is None else friction)
        self.urdf_dynamics = self.damping_on or self.friction_on
        # the model's D and F (typical ones under --realistic) where switched on, else 0
        self._D = robot.damping.copy() if self.damping_on else np.zeros(robot.nv)
        self._F = robot.friction.copy() if self.friction_on else np.zeros(robot.nv)

    def _applied(self, engine: str, damping, friction, armature, **fields) -> AppliedDynamics:
        """This plant's :class:`AppliedDynamics`, the per-joint values given in joint order."""
        per_joint = (dict(zip(self.robot.joint_names, np.asarray(x).tolist(), strict=True))
                     for x in (damping, friction, armature))
        return AppliedDynamics(engine, self.integrator, self.dt, self.gravity_on,
                               self.urdf_dynamics, *per_joint, **fields)

    def report(self) -> dict[str, Any]:
        """What this plant applies (see :class:`AppliedDynamics`), as a dict."""
        return self.applied.as_dict()

    def _check_reset(self, q, v, check_limits: bool = True):
        """q (nq) inside the joint limits (unless ``check_limits=False``), v (nv finite entries;
        ``None``: zero) as float copies."""
        q = self.robot.check_configuration(q, limits=check_limits)
        return q, finite_vector(v, self.nv, "v", f"[rad/s], one velocity per joint of "
                                f"{self.robot.name}, {list(self.robot.joint_names)}")


class PinocchioPlant(ArmPlant):
    """Forward dynamics of the robot's Pinocchio model, integrated with a fixed step (module
    docstring). State: q (nq, Pinocchio's configuration), v (nv)."""

    def __init__(
        self,
        robot: RobotModel,
        dt: float = 1e-3,  # [s]
        integrator: str = "semi-implicit-euler",
        gravity: bool = True,
        urdf_dynamics: bool = True,
        friction_velocity: float = 1e-3,  # [rad/s] v_s of the tanh Coulomb model
        damping: bool | None = None,  # URDF viscous damping (default: urdf_dynamics)
        friction: bool | None = None,  # URDF Coulomb friction (default: urdf_dynamics)
    ):
        super().__init__(robot, dt, integrator, INTEGRATORS, gravity, urdf_dynamics, damping,
                         friction)
        self.friction_velocity = positive(friction_velocity, "friction_velocity", "[rad/s]",
                                          error=ConfigurationError)

        model = robot.pin_model.copy()
        if not gravity:
            model.gravity = pin.Motion.Zero()
        self._has_damping = bool(np.any(self._D != 0.0))
        self._has_friction = bool(np.any(self._F != 0.0))
        notes = [f"Coulomb friction F tanh(v / {self.friction_velocity} rad/s): an approximation "
                 "of MuJoCo's frictionloss constraint"] if self._has_friction else []
        if integrator == "semi-implicit-euler" and self._has_damping:
            model.armature = np.asarray(model.armature) + self.dt * self._D  # (M + h D)
            notes.append("damping integrated implicitly, (M + dt D) a = f - h - D v, as MuJoCo")
        self._model = model
        self._data = model.createData()

        self.applied = self._applied(
            "pinocchio", self._D, self._F, robot.armature, joint_limits=False,
            torque_input="f in M qddot + C v + g = f - D v - F_c(v) (ABA)",
            notes=tuple(notes),
        )

        self._q, self._v = robot.q_home.copy(), np.zeros(self.nv)
        self._hold(self._q, self._v)

    # ------------------------------------------------------------------ dynamics
    def acceleration(self, q: np.ndarray, v: np.ndarray, torque: np.ndarray) -> np.ndarray:
        """qddot = M^-1 (f - C v - g - D v - F_c(v)), explicit (the RK4 stage function)."""
        return pin.aba(self._model, self._data, q, v, torque - self._losses(v)).copy()

    def _losses(self, v: np.ndarray) -> np.ndarray:
        return self._D * v + (self._F * np.tanh(v / self.friction_velocity)
                              if self._has_friction else 0.0)

    def _step(self, torque: np.ndarray) -> None:
        h = self.dt
        m, d = self._model, self._data
        q, v = self._q, self._v
        if self.integrator == "semi-implicit-euler":
            f = torque - self._losses(v) if (self._has_damping or self._has_friction) else torque
            v += h * pin.aba(m, d, q, v, f)
            if self.space.flat:  # q (+) h v = q + h v on R^n: pin.integrate's sum, in place
                q += h * v
            else:
                q[:] = pin.integrate(m, q, h * v)
        else:  # stage i at q (+) k v_(i-1) with v_i = v + k a_(i-1), k = h/2, h/2, h
            vs, acc = [v], [self.acceleration(q, v, torque)]
            for k in (0.5 * h, 0.5 * h, h):
                vs.append(v + k * acc[-1])
                acc.append(self.acceleration(pin.integrate(m, q, k * vs[-2]), vs[-1], torque))
            (v1, v2, v3, v4), (a1, a2, a3, a4) = vs, acc
            q[:] = pin.integrate(m, q, (h / 6.0) * (v1 + 2.0 * v2 + 2.0 * v3 + v4))
            v += (h / 6.0) * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        self._t += h
