r"""Joint-space tracking laws for arms (the paper's R^n case, Section 5).

Ingredients: phi(q, r) = 1/2 e^T Kp e with the identity transport
(:mod:`manitrack.geometry.euclidean`), a dissipation Kd and the *controller's* Pinocchio model.

* :class:`AugmentedPD` -- Theorem 4.1 on R^n, eq. (5.1), with gravity compensated (Remark 7):

      f = -grad phi(q, r) - Kd edot + M(q) r_ddot + C(q, qdot) r_dot + g(q)
        = -Kp e - Kd (qdot - r_dot) + M(q) r_ddot + C(q, qdot) r_dot + g(q).

* :class:`ComputedTorque` -- Remark 11, the feedback transformation (4.1) followed by the same
  design for the transformed system qddot = u:

      f = M(q) u + C(q, qdot) qdot + g(q),   u = r_ddot - Kp e - Kd edot.

* :class:`PDGravity` -- the baseline with no feedforward: f = -Kp e - Kd edot + g(q).

Plant losses (Remark 7: pre-compensate extra terms; docs/adaptive.md). ``compensate_damping``
inverts the plant's implicit-damping step over h = ``damping_step`` (0 for a continuous-time
plant): (M + h D) v+ = M v + h (f - bias), so f = (M + h D) a + bias + D v (the law's model
gets the armature h D). ``compensate_friction`` adds F tanh(qdot / v_s) (the Pinocchio plant's
smooth Coulomb model, v_s = ``friction_velocity`` [rad/s]) or, with ``friction_solver`` = (B,
d0) (:func:`manitrack.plants.mujoco_plant.frictionloss_solver`), the inverse of MuJoCo's
frictionloss constraint clip((a + B qdot) / R, -F, F), R = (1 - d0) / d0 diag(M(q_0)^-1),
a = M^-1 (f - bias) (one ABA call).

Fast kernels (:meth:`bind`, held equal to :meth:`torque`): with C(q, v) w = C(q, w) v =: B(v, w)
and the polarisation identity 4 B(v, w) = B(v + w, v + w) - B(v - w, v - w),

      R(q, v + r_dot, 4 r_ddot + a) - R_0(q, v - r_dot, a) = M r_ddot + C(q, v) r_dot + g - a

with v = qdot, R the RNEA of the model with every inertia / 4 (gravity x 4), R_0 the same
without gravity, armature + 1 (RNEA is affine in the acceleration: M a / 4 cancels); a = -(c_i
- Kp q - Kd v), the feedback's negative, makes it augmented PD's torque. The feedback is one
product [-Kp, -Kd, I] x on x = [q; v; c_i] that the runner fills (``kernel.state_law``).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial

import numpy as np
import pinocchio as pin

from manitrack.controllers.base import TrackingLaw
from manitrack.controllers.gains import UNITS, Gains, positive
from manitrack.errors import GainError
from manitrack.geometry.euclidean import IdentityTransport, JointSpace, JointSpaceError


class JointController(TrackingLaw):
    """Base of the joint-space laws: ingredients, explicit formula (:meth:`torque`, with the
    explicit M(q), C(q, qdot), g(q) [N m]), fast kernel (:meth:`bind`)."""

    #: CLI name
    name: str = ""
    #: unit convention of the gains this law expects ("torque" or "acceleration")
    gain_units: str = "torque"
    #: the law for N runs at once (:mod:`manitrack.sweep.lockstep`), or None: the law has none.
    #: ``batch(robot, R, Rd, Rdd, kp, kd, scale, damping, h_damp, threads)`` -> ``kernel(i, Q,
    #: V)`` -> torques (N, nv). Run j's model is ``robot`` with every inertia x ``scale[j]``
    #: (RNEA is linear in them); references time-major (n, N, nv), diagonal gains ``kp``, ``kd``
    #: (N, nv), losses h D a (``h_damp`` = h D) and D v (``damping``) as in :meth:`bind`.
    batch = None

    def __init__(self, robot, gains: Gains, *, compensate_damping: bool = False,
                 damping_step: float = 0.0, compensate_friction: bool = False,
                 friction_velocity: float = 1e-3, friction_solver=None):
        if gains.units != self.gain_units:
            raise GainError(
                f"{type(self).__name__} takes {self.gain_units} gains "
                f"({', '.join(UNITS[self.gain_units])}), got "
                f"{gains.units} gains; build them with natural_frequency_gains(robot, omega_n, "
                f"zeta, units={self.gain_units!r}) or Gains(..., units={self.gain_units!r})"
            )
        if tuple(gains.joint_names) != tuple(robot.joint_names):
            raise GainError(
                f"gains are for joints {list(gains.joint_names)}, robot has "
                f"{list(robot.joint_names)}"
            )
        if not (np.isfinite(damping_step) and damping_step >= 0):
            raise GainError(f"damping_step must be >= 0 [s] (the plant step), got {damping_step}")
        if friction_solver is not None:
            B, d0 = (float(x) for x in friction_solver)
            if not (np.isfinite(B) and B > 0 and 0 < d0 < 1):
                raise GainError(f"friction_solver must be (B > 0 [1/s], 0 < d0 < 1), got "
                                f"{tuple(friction_solver)}: MuJoCo's frictionloss constants")
            friction_solver = (B, d0)
        self.robot = robot
        self.gains = gains
        self.Kd = gains.kd
        self._kp = gains.kp  # the joint stiffness of the kernels' linear terms
        self.compensate_damping = bool(compensate_damping)
        self.damping_step = float(damping_step) if self.compensate_damping else 0.0
        self.compensate_friction = bool(compensate_friction)
        self.friction_velocity = positive(friction_velocity, "friction_velocity", "[rad/s]")
        self.friction_solver = friction_solver
        self.space = JointSpace(robot)
        self.error_function = JointSpaceError(robot, gains.kp)
        self.transport = IdentityTransport()
        self._model = robot.pin_model
        if self.damping_step and np.any(robot.damping):
            # the inverse of an implicit-damping step: the law's inertia is M + h D
            self._model = self._model.copy()
            self._model.armature = (np.asarray(self._model.armature)
                                    + self.damping_step * robot.damping)
        self._data = self._model.createData()
        self._flat = robot.nq == robot.nv  # e = q - r is the configuration difference
        self._damping = robot.damping if self.compensate_damping else np.zeros(robot.nv)
        self._hD = self.damping_step * self._damping  # h D: times a, the step inverse's term
        self._friction = robot.friction if self.compensate_friction else np.zeros(robot.nv)
        self._losses = self._make_losses()
        # whether a kernel folds the compensated D v into its linear terms (no friction to add)
        self._fold = not np.any(self._friction)

    def _make_losses(self):
        """(q, v, f) -> the compensated plant losses for the law's torque f: D v and the inverse
        of the plant's friction (module docstring); None when there are none."""
        D, F = self._damping.copy(), self._friction.copy()
        if not np.any(F):
            return (lambda q, v, f: D * v) if np.any(D) else None
        if self.friction_solver is None:
            vs = self.friction_velocity
            return lambda q, v, f: D * v + F * np.tanh(v / vs)
        B, d0 = self.friction_solver
        m = self.robot.pin_model  # MuJoCo's M: the URDF's armature, without h D
        data, aba = m.createData(), pin.aba
        # MuJoCo's efc_R of each joint's frictionloss, from diag M^-1 at its reference q (qpos0)
        R = (1.0 - d0) / d0 * np.diag(pin.computeMinverse(m, data, pin.neutral(m))).copy()

        def losses(q, v, f):
            a = aba(m, data, q, v, f)  # what the solver finds with its friction cancelled
            return D * v + np.clip((a + B * v) / R, -F, F)

        return losses

    def _with_losses(self, q, qdot, f) -> np.ndarray:
        """f plus the compensated plant losses (:meth:`_make_losses`)."""
        return f if self._losses is None else f + self._losses(q, qdot, f)

    def error(self, q: np.ndarray, r: np.ndarray) -> np.ndarray:
        """e = q (-) r (nv)."""
        return self.robot.difference(r, q)

    def metric_batch(self, qs: np.ndarray) -> np.ndarray:
        """The metric of W_total at each configuration, M(q), shape (N, nv, nv)."""
        m = self.robot.mass_matrix
        return np.stack([m(q) for q in qs]) if len(qs) else np.zeros((0,) * 3)

    def kinetic_batch(self, qs: np.ndarray, edot: np.ndarray) -> np.ndarray:
        """edot^T M(q) edot at each sample, M(q) edot = RNEA(q, 0, edot) without gravity: one
        ``rneaInParallel`` call for the whole run, no matrix formed."""
        model = self.robot.pin_model.copy()
        model.gravity = pin.Motion.Zero()
        m_edot = rnea_batch(model, 1, edot.shape)(np.ascontiguousarray(qs), np.zeros_like(edot),
                                                 np.ascontiguousarray(edot))
        return np.einsum("ni,ni->n", edot, m_edot)

    def describe(self) -> dict:
        return {"controller": self.name, "gains": self.gains.describe(),
                "compensate_damping": self.compensate_damping, "damping_step_s": self.damping_step,
                "compensate_friction": self.compensate_friction, "model": self.robot.inertia_note}

    def _at_q(self, r):
        """The reference as the kernels' buffer sees it: x[:nv] holds q on R^n (-Kp e =
        Kp r - Kp q), e = q (-) r itself with continuous joints (the reference's part: 0)."""
        return r if self._flat else np.zeros((len(r), self.robot.nv))

    def _linear_terms(self, r, r_dot):
        """Precomputed Kp r + Kd r_dot (N, nv) (Kd r_dot where x[:nv] holds e), so that
        -Kp e - Kd edot = c_i - Kp x[:nv] - Kd qdot."""
        return np.ascontiguousarray(self._at_q(r) @ self._kp.T + r_dot @ self.gains.kd.T)

    def _feedback_kernel(self, r, c, fold: bool, out) -> Callable:
        """The kernel ``out(q, v, c_i - Kp q - Kd v)``, the feedback one product [-Kp, -Kd, I] x
        on x = [q; v; c_i] (``fold``: -Kd - D, adding D v; other losses after ``out``)."""
        nv = self.robot.nv
        kd = self.gains.kd - np.diag(self._damping) if fold else self.gains.kd
        fb = np.hstack([-self._kp, -kd, np.eye(nv)]).dot
        x = np.zeros(3 * nv)
        xc = x[2 * nv:]

        def law(i, q, v):
            xc[...] = c[i]
            return out(q, v, fb(x))

        return self._state_kernel(x, law, r, None if fold else self._losses)

    def _state_kernel(self, x, law, r, losses=None) -> Callable:
        """The kernel of ``law(i, q, v)`` (+ ``losses(q, v, f)``), a law that reads x[:2 nv] =
        [q; v] ([e; v] with continuous joints, e = q (-) r_i): it fills them. On R^n
        ``kernel.state_law = (x, law)``: a runner that fills x itself skips the copies."""
        nv, flat, model, diff = self.robot.nv, self._flat, self._model, pin.difference
        if losses is not None:
            inner = law

            def law(i, q, v):
                f = inner(i, q, v)
                return f + losses(q, v, f)

        def kernel(i, q, v):
            x[:nv] = q if flat else diff(model, r[i], q)
            x[nv:2 * nv] = v
            return law(i, q, v)

        if flat:
            kernel.state_law = (x, law)
        return kernel


class AugmentedPD(JointController):
    """Theorem 4.1 on R^n with gravity compensation: eq. (5.1) + g(q) (Remark 7)."""

    name = "augmented-pd"
    gain_units = "torque"
    #: the integral gain [N m / (rad s)] of augmented-pid (None: no integral state)
    ki = None

    def torque(self, q, qdot, r, r_dot, r_ddot):
        robot = self.robot
        f_ff = robot.mass_matrix(q) @ r_ddot + robot.coriolis(q, qdot) @ r_dot  # eq. (5.1)
        return self._with_losses(q, qdot, self.pd(q, qdot, r, r_dot) + f_ff + robot.gravity(q)
                                 + self._hD * r_ddot)

    def bind(self, r, r_dot, r_ddot):
        """The polarised RNEA pair, the feedback in its accelerations (module docstring), its
        inputs one product w = P x, x = [q; v; (f_i-1;) table row i]; with ``ki`` the integral
        state rides in the table (docs/laws.md). The losses come last (the friction inverse)."""
        nv, ki, fold = self.robot.nv, self.ki, self._fold
        mq, mq0 = (quarter_model(self._model, gravity) for gravity in (True, False))
        mq0.armature = np.asarray(mq0.armature) + 1.0  # R_0 keeps its acceleration a
        dq, dq0 = mq.createData(), mq0.createData()
        rnea, extra, losses = pin.rnea, self._extra_term(r), None if fold else self._losses
        one, nil = np.eye(nv), np.zeros((nv, nv))
        kd = self.gains.kd - np.diag(self._damping) if fold else self.gains.kd  # + D v folded
        # P's rows by column block: v + r_dot_i, 4 r_ddot_i + a, v - r_dot_i, a (+ Ki z with ki)
        a, cols, rows = {"q": self._kp, "v": kd, "c": -one}, ["q", "v", "c", "r_dot", "a4"], []
        ref = {"c": self._linear_terms(r, r_dot), "r_dot": r_dot, "a4": 4.0 * r_ddot}
        if ki is not None:
            h = self.dt_control
            # the effort limits [N m] and the clamp of the integral state, |Ki z| <= limit: the
            # kernel keeps zeta = z / s, s = zmax (2^40 where it is unbounded: no clamp)
            lim, kid = np.asarray(self.robot.effort_limit, dtype=float), np.diag(ki)
            zmax = np.where(kid > 0, lim / np.where(kid > 0, kid, 1.0), np.inf)
            s, cap = (np.where(np.isfinite(zmax), b, c) for b, c in ((zmax, 2.0**40), (1, np.inf)))
            a["zeta"], cols = ki * s, ["q", "v", "f", "c", "r", "r_dot", "a4", "zeta"]
            ref.update(zeta=np.zeros_like(r_dot), r=-h * self._at_q(r) / s)
            # f_i-1 / lim, and zeta+ = zeta + h (q - r_i) / s
            rows = [{"f": np.diag(1.0 / lim)}, {"q": np.diag(h / s), "zeta": one, "r": one}]
        rows += [{"v": one, "r_dot": one}, {**a, "a4": one}, {"v": one, "r_dot": -one}, a]
        P = np.vstack([np.hstack([row.get(k, nil) for k in cols]) for row in rows])
        tab = np.pad(np.hstack([ref[k] for k in cols if k in ref]), ((0, 1), (0, 0)))
        buf, Pdot = np.zeros(sum(P.shape)), P.dot  # [x; w]
        x, w, xref = buf[:P.shape[1]], buf[P.shape[1]:], buf[P.shape[1] - tab.shape[1]:P.shape[1]]
        w_plus, a_plus, w_minus, a_minus = np.split(w[-4 * nv:], 4)

        def law(i, q, v):
            xref[...] = tab[i]
            Pdot(x, out=w)
            f = rnea(mq, dq, q, w_plus, a_plus) - rnea(mq0, dq0, q, w_minus, a_minus)
            return f if extra is None else f + extra(i, q)

        if ki is None:
            return self._state_kernel(x, law, r, losses)
        y = buf[len(x) - nv:len(x) + nv]  # [zeta_i; f_i-1 / lim]: x's last block, w's first
        f, zeta, zeta_next = x[2 * nv:3 * nv], x[-nv:], w[nv:2 * nv]
        ydot, zs, s0, sub = y.dot, list(tab[1:, -nv:]), np.empty(()), np.subtract

        def pid(i, q, v):
            xref[...] = tab[i]
            Pdot(x, out=w)
            # any |y| >= 1 (a limit reached)? A sum of squares < 1 clears them all in one product
            if ydot(y, s0) >= 1.0 and max(map(abs, y.tolist())) >= 1.0:
                # step i - 1's rule on zeta_i before its use: hold it where |f| is at its limit and
                # e (the sign of zeta_i - zeta_i-1, to rounding) pushes further out; clamp
                before = tab[i - 1, -nv:] if i else zeta
                hold = (np.abs(f) >= lim) & (np.sign(f) * (zeta - before) < 0)
                zeta[hold] = before[hold]
                tab[i, -nv:] = np.minimum(np.maximum(zeta, -cap, out=zeta), cap, out=zeta)
                Pdot(x, out=w)
            sub(rnea(mq, dq, q, w_plus, a_plus), rnea(mq0, dq0, q, w_minus, a_minus), f)
            if losses is not None:
                np.add(f, losses(q, v, f), f)
            zs[i][...] = zeta_next
            return f

        kernel = self._state_kernel(x, pid, r)
        kernel.extras = lambda m: {"integral_state": tab[:m, -nv:] * s}
        return kernel

    def _extra_term(self, r):
        """A term (i, q) -> torque the kernel adds at step i (task-space-pd's), or None."""
        return None

    @staticmethod
    def batch(robot, R, Rd, Rdd, kp, kd, scale, damping, h_damp, threads):
        # s [RNEA_q(q, v + r_dot, 4 r_ddot) - RNEA_q0(q, v - r_dot, 0)] - Kp e - Kd edot + h D
        # r_ddot + D v: C(q, v) r_dot is a bilinear form RNEA gives only as a quadratic one
        rq, rq0 = (rnea_batch(quarter_model(robot.pin_model, g), threads, kp.shape)
                   for g in (True, False))
        c, rdd4, zeros = kp * R + kd * Rd + h_damp * Rdd, 4.0 * Rdd, np.zeros(kp.shape)
        kdD = kd - damping  # - Kd v + D v
        return lambda i, Q, V: ((rq(Q, V + Rd[i], rdd4[i]) - rq0(Q, V - Rd[i], zeros)) * scale
                                + (c[i] - kp * Q - kdD * V))


def rnea_batch(model: pin.Model, threads: int, shape) -> Callable:
    """RNEA of ``model`` for N runs at once, (Q, V, A) (N, nq), (N, nv), (N, nv) -> tau (N, nv)
    (one buffer, overwritten per call): ``pin.rneaInParallel`` on a ``pin.ModelPool``."""
    pool, tau, par = pin.ModelPool(model, threads), np.zeros(shape), pin.rneaInParallel

    def rnea(Q, V, A):
        par(threads, pool, Q.T, V.T, A.T, tau.T)  # fills tau.T's columns in place
        return tau

    return rnea


def quarter_model(model: pin.Model, gravity: bool) -> pin.Model:
    """The model with every inertia (and armature) / 4 and gravity x 4 (or none): the
    polarisation identity's R and R_0 (module docstring)."""
    mq = model.copy()
    for j in range(1, mq.njoints):
        inertia = mq.inertias[j]
        mq.inertias[j] = pin.Inertia(0.25 * inertia.mass, inertia.lever, 0.25 * inertia.inertia)
    mq.armature = 0.25 * np.asarray(mq.armature)
    mq.gravity = pin.Motion(4.0 * model.gravity.vector) if gravity else pin.Motion.Zero()
    return mq


class ComputedTorque(JointController):
    """Remark 11: f = M(q) u + C(q, qdot) qdot + g(q), u = r_ddot - Kp e - Kd edot."""

    name = "computed-torque"
    gain_units = "acceleration"

    def metric_batch(self, qs: np.ndarray) -> np.ndarray:
        """The identity at every configuration, as one (nv, nv) matrix: after the feedback
        transformation (4.1) the system is qddot = u."""
        return np.eye(self.robot.nv)

    kinetic_batch = TrackingLaw.kinetic_batch  # from the identity metric, not M(q)

    def torque(self, q, qdot, r, r_dot, r_ddot):
        u = r_ddot + self.pd(q, qdot, r, r_dot)
        robot = self.robot
        return self._with_losses(q, qdot, robot.mass_matrix(q) @ u + robot.gravity(q)
                                 + robot.coriolis(q, qdot) @ qdot + self._hD * u)

    def bind(self, r, r_dot, r_ddot):
        # the law's model carries the armature h D when the plant's damping is implicit, so
        # RNEA gives (M + h D) u + bias: the inverse of the step (module docstring);
        # u = r_ddot + Kp r + Kd r_dot - [Kp Kd] [q; v], the reference part precomputed
        ff = np.ascontiguousarray(r_ddot + self._linear_terms(r, r_dot))
        return self._feedback_kernel(r, ff, False, partial(pin.rnea, self._model, self._data))

    @staticmethod
    def batch(robot, R, Rd, Rdd, kp, kd, scale, damping, h_damp, threads):
        # s RNEA(q, v, u) + h D u + D v, u = r_ddot + Kp r + Kd r_dot - Kp q - Kd v
        rnea, ff = rnea_batch(robot.pin_model, threads, kp.shape), Rdd + kp * R + kd * Rd
        lossy = bool(np.any(h_damp) or np.any(damping))

        def law(i, Q, V):
            a = ff[i] - kp * Q - kd * V
            tau = rnea(Q, V, a) * scale
            return tau + (h_damp * a + damping * V) if lossy else tau

        return law


class PDGravity(JointController):
    """Baseline: f = -Kp e - Kd edot + g(q) (no feedforward)."""

    name = "pd-gravity"
    gain_units = "torque"

    def torque(self, q, qdot, r, r_dot, r_ddot):
        return self._with_losses(q, qdot, self.pd(q, qdot, r, r_dot) + self.robot.gravity(q))

    def bind(self, r, r_dot, r_ddot):
        grav, m, d = pin.computeGeneralizedGravity, self._model, self._data
        return self._feedback_kernel(r, self._linear_terms(r, r_dot), self._fold,
                                     lambda q, v, fb: grav(m, d, q) + fb)

    @staticmethod
    def batch(robot, R, Rd, Rdd, kp, kd, scale, damping, h_damp, threads):
        # s g(q) - Kp e - Kd edot + D v: g(q) = RNEA(q, 0, 0)
        rnea = rnea_batch(robot.pin_model, threads, kp.shape)
        c, zeros, kdD = kp * R + kd * Rd, np.zeros(kp.shape), kd - damping
        return lambda i, Q, V: rnea(Q, zeros, zeros) * scale + (c[i] - kp * Q - kdD * V)
