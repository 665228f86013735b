r"""Attitude tracking for a rigid body with external torques (Section 6.1, Theorem 4.1).

Body coordinates throughout: omega = q^T q_dot, omega_r = r^T r_dot, e = r^T q, torques in the
body frame [N m]. The metric is the inertia tensor I, with the connection on left-invariant
fields (Section 6.1; ad*_xi mu = (ad_xi)^T mu = mu x xi, so that omega_dot + nabla_omega omega
= I^-1 torque is Euler's equation I omega_dot + omega x I omega = torque: tests)

    2 nabla_xi eta = [xi, eta] - I^-1 (ad*_xi I eta + ad*_eta I xi).

Control law f = f_PD + f_FF (Theorem 4.1, Section 6.1), f_PD = -grad phi(q, r) - Kd edot,

    tau_L: edot = omega - omega_r,          f_FF = I (omega_r_dot + nabla_omega omega_r),
    tau_R: edot = omega - Ad_{e^T} omega_r, f_FF = I (Ad_{e^T} omega_r_dot
                                                    + nabla_{Ad_{e^T} omega_r} omega)

(the tau_R form, = I (Ad_{e^T} omega_r_dot + [Ad_{e^T} omega_r, omega] + nabla_omega
(Ad_{e^T} omega_r)), re-derived with the paper's signs: docs/laws.md; both are tested).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from manitrack.controllers.base import TrackingLaw
from manitrack.errors import GainError
from manitrack.geometry.base import ErrorFunction, TransportMap
from manitrack.geometry.so3 import SO3, TauL, _check_pd, angle, compatibility, hat
from manitrack.plants.base import finite_vector
from manitrack.plants.rigid_body import check_inertia

__all__ = ["AttitudeController", "Certificate", "CurvedLaw", "RigidBodyLaw", "connection"]


def connection(inertia: np.ndarray, xi: np.ndarray, eta: np.ndarray, ad=hat) -> np.ndarray:
    """nabla_xi eta of the left-invariant metric I (body coordinates) on SO(3) (``ad`` = hat,
    Section 6.1) or SE(3) (``ad`` = :func:`manitrack.geometry.se3.ad`), ad*_x = (ad_x)^T:
    2 nabla_xi eta = [xi, eta] - I^-1 (ad*_xi I eta + ad*_eta I xi)."""
    M, a_xi, a_eta = np.asarray(inertia), ad(xi), ad(eta)
    return 0.5 * (a_xi @ eta - np.linalg.solve(M, a_xi.T @ (M @ eta) + a_eta.T @ (M @ xi)))


@dataclass(frozen=True)
class Certificate:
    """Whether an initial condition is inside the region where the theory guarantees
    convergence: W_total(0) = phi + 1/2 edot^T I edot below the error function's level bound
    (W_total is non-increasing, Appendix B, so theta(t) stays where k is increasing)."""

    W0: float  # [N m]
    level_bound: float  # [N m]
    theta0_rad: float

    @property
    def satisfied(self) -> bool:
        return bool(self.W0 < self.level_bound)


class CurvedLaw(TrackingLaw):
    """The laws of the curved cases (SO(3), S^2, SE(3)): the ingredients given once to the
    constructor, and W_total's metric one constant matrix in the law's velocity coordinates."""

    kd_note = ""  # appended to a refusal of Kd

    def __init__(self, error: ErrorFunction, transport: TransportMap, Kd, metric: np.ndarray,
                 feedforward: bool):
        """After the subclass's type and (A6) refusals: Kd a positive definite gain on the
        space's velocities, the dissipation (A4)."""
        try:
            self.Kd = _check_pd(Kd, "Kd", self.space.nv)
        except GainError as exc:
            raise GainError(f"{exc}{self.kd_note}") from None
        self.error_function = error
        self.transport = transport
        self.metric = metric
        self.feedforward_on = bool(feedforward)

    def metric_batch(self, q: np.ndarray) -> np.ndarray:
        return self.metric


class RigidBodyLaw(CurvedLaw):
    """What the SO(3) and SE(3) laws share: the constructor, W_total's metric, the controller's
    inertia ``metric`` (left-invariant: the same matrix in body coordinates at every q,
    Appendix B), and the certificate of W_total(0) against the error function's level bound."""

    #: the initial velocity's name and unit in refusals, the initial angle's summary key
    velocity, angle_key = ("omega0", "[rad/s]"), "initial_error_deg"
    ad = staticmethod(hat)  # the group's ad_x (the bracket of its Lie algebra)
    inertia_key = "inertia_kg_m2"  # the key of the controller's inertia in describe()
    compatibility = staticmethod(compatibility)  # the space's (A6) table, refusing other types
    metric_of = staticmethod(check_inertia)  # the inertia, checked, as W_total's metric

    def __init__(
        self,
        error: ErrorFunction,
        transport: TransportMap,
        Kd,  # [N m s / rad]; SE(3): [N s/m] linear: scalar, (k_v, k_w), 6 entries or 6x6
        inertia,  # the controller's model of the body: [kg m^2] on SO(3), a pin.Inertia on SE(3)
        feedforward: bool = True,
    ):
        why = self.compatibility(error, transport)
        if why is not None:
            raise GainError(why)
        self.inertia = inertia
        super().__init__(error, transport, Kd, self.metric_of(inertia), feedforward)

    def describe(self) -> dict:
        return {"error_function": self.error_function.describe(), "transport": self.transport.name,
                "Kd": self.Kd.tolist(), self.inertia_key: self.metric.tolist(),
                "feedforward": self.feedforward_on}

    @staticmethod
    def group_error(q, r) -> np.ndarray:
        """e = r^-1 q (r^T q on SO(3))."""
        return np.asarray(r).T @ q

    def rotation_angle(self, q, r) -> float:
        """theta of e's rotation [rad]."""
        return angle(self.group_error(q, r)[:3, :3])

    def feedforward(self, q, v, r, r_dot, r_ddot) -> np.ndarray:
        """f_FF = I (eta_dot + nabla_v eta) (Theorem 4.1), eta = A(q, r) r_dot the transported
        reference velocity and eta_dot its derivative along the loop (the transport's
        ``transported``); for tau_R on SO(3) it equals I (e^T omega_r_dot + nabla_eta omega)."""
        eta, eta_dot = self.transport.transported(self.group_error(q, r), r_dot, r_ddot, v)
        return self.metric @ (eta_dot + connection(self.metric, v, eta, self.ad))

    def check_initial(self, q0, v0, r0, r_dot0) -> Certificate:
        """Refuse initial errors outside the error function's domain (ConfigurationError);
        return the convergence certificate otherwise."""
        q0 = self.space.check_configuration(q0, "q0")
        v0 = finite_vector(v0, self.space.nv, *self.velocity)
        self.error_function.check_initial(q0, r0)
        return Certificate(self.lyapunov(q0, v0, r0, r_dot0),
                           float(self.error_function.level_bound), self.rotation_angle(q0, r0))

    def certify(self, q0, v0, r0, r_dot0, r_ddot0) -> dict:
        """The runner's pre-flight check: the domain refusals (raised before the run) and the
        convergence certificate, as metadata (W_total(0), the bound, whether it holds, theta0)."""
        c = self.check_initial(q0, v0, r0, r_dot0)
        return {"theory_W0": c.W0, "theory_level_bound": c.level_bound,
                "theory_guarantees_convergence": c.satisfied,
                self.angle_key: float(np.degrees(c.theta0_rad))}


class AttitudeController(RigidBodyLaw):
    """f = f_PD + f_FF on SO(3) for a given error function and transport map (Section 6.1)."""

    space = SO3()

    @property
    def name(self) -> str:
        return f"{self.error_function.describe()}+{self.transport.name}"

    def describe(self) -> dict:
        return {"controller": self.name, **super().describe()}

    def bind(self, r: np.ndarray, r_dot: np.ndarray, r_ddot: np.ndarray):
        r"""``kernel(i, q, omega) -> torque``, equal to :meth:`torque` (the tests hold them equal)
        with the reference-only terms computed once on the grid:

        * I conn(xi, eta) = 1/2 (I (xi x eta) - (I eta) x xi - (I xi) x eta) = B(eta) xi with
          B(eta) = 1/2 (-I hat(eta) - hat(I eta) + hat(eta) I), linear in eta:
          B(eta) = (C eta).reshape(3, 3) for a constant C (9, 3);
        * tau_L: f = Kd omega_r + I omega_r_dot - grad phi - (Kd - B(omega_r)) omega;
        * tau_R: e^T omega_r = q^T (r omega_r) and e^T omega_r_dot = q^T (r omega_r_dot) (world-
          frame reference velocities precomputed), f = Kd w + I e^T omega_r_dot - grad phi
          - Kd omega + B(omega) w;
        * grad phi: the error function's ``bind_gradient`` (trace: 2 vee(Kp r^T q), Kp r^T
          precomputed; Remark 12: k k'/theta log(r^T q) with Pinocchio's log3).
        """
        J, Kd, err = self.metric, self.Kd, self.error_function
        # C[:, k] = vec(B(e_k)), B(eta) = 1/2 (-I hat(eta) - hat(I eta) + hat(eta) I)
        C = np.stack([0.5 * (-J @ hat(x) - hat(J @ x) + hat(x) @ J).ravel() for x in np.eye(3)], 1)
        ff = 1.0 if self.feedforward_on else 0.0
        grad = err.bind_gradient(r)
        if isinstance(self.transport, TauL):
            c = np.ascontiguousarray(r_dot @ Kd.T + ff * r_ddot @ J.T)
            L = np.ascontiguousarray(Kd - ff * (r_dot @ C.T).reshape(-1, 3, 3))
            return lambda i, q, v: c[i] - grad(i, q) - L[i] @ v
        S = np.ascontiguousarray(np.stack([np.einsum("nij,nj->ni", r, r_dot),
                                           np.einsum("nij,nj->ni", r, r_ddot)], 1))
        KJ = np.hstack([Kd, ff * J])

        def kernel(i, q, v):
            x = (S[i] @ q).ravel()  # (e^T omega_r, e^T omega_r_dot)
            f = KJ @ x - grad(i, q) - Kd @ v
            if ff:
                f += (C @ v).reshape(3, 3) @ x[:3]
            return f

        return kernel
