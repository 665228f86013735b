r"""Pointing on S^2: f = f_PD + f_FF of Lemma 2 for nabla_qdot qdot = f (eq. 7.1).

    f_PD = kp dist(q, r) V_(q,r) - Kd (qdot - tau r_dot)     (= -grad phi - Kd edot)
    f_FF = tau nabla_{r_dot} r_dot + <<omega, q>> [q, qdot]   ("paper" cross term)

with tau the transport map of Section 7, d/dt tau = (omega x) tau and <<omega, q>> from
:meth:`manitrack.geometry.s2.SphereTransport.omega_dot_q` (sign: docs/attitude_and_pointing.md).
The exact "covariant" cross term <<omega, q>> [q, tau r_dot] differs from the paper's by a term
orthogonal to edot, so both keep d/dt W_total = -<<edot, Kd edot>> (docs); both are available.

Gain condition of Lemma 2: kp > |edot(0)|^2 / (pi^2 - dist(q(0), r(0))^2), i.e.
W_total(0) = kp/2 dist^2 + 1/2 |edot|^2 < kp pi^2 / 2: the closed loop then never reaches the
antipode, where phi and tau are singular.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from manitrack.arrays import readonly
from manitrack.controllers.attitude import CurvedLaw
from manitrack.errors import ConfigurationError, GainError
from manitrack.geometry.s2 import (
    ANTIPODAL_TOL,
    S2,
    HalfSquaredDistance,
    SphereTransport,
    check_point,
    check_tangent,
    dist,
)

__all__ = ["GainCondition", "PointingController", "lemma2_condition"]


@dataclass(frozen=True)
class GainCondition:
    """The gain condition of Lemma 2 at an initial condition."""

    kp: float  # [1/s^2]
    kp_min: float  # |edot(0)|^2 / (pi^2 - dist^2) [1/s^2]
    dist0_rad: float

    @property
    def satisfied(self) -> bool:
        return bool(self.kp > self.kp_min)


def lemma2_condition(kp: float, q0, v0, r0, r_dot0) -> GainCondition:
    """Report whether (kp, q(0), qdot(0), r(0), r_dot(0)) satisfies Lemma 2's condition.

    q(0) = -r(0) is refused (ConfigurationError): Lemma 2 excludes it, tau is undefined there.
    """
    q0 = check_point(q0, "q0")
    r0 = check_point(r0, "r0")
    v0 = check_tangent(q0, v0, "qdot0")
    r_dot0 = check_tangent(r0, r_dot0, "r_dot0")
    d = dist(q0, r0)
    if d > np.pi - ANTIPODAL_TOL:
        raise ConfigurationError(
            "q(0) = -r(0): Lemma 2 excludes antipodal initial conditions (the geodesic versor "
            "and the transport map are undefined there); perturb q(0) off -r(0)"
        )
    edot = v0 - SphereTransport().apply(q0, r0, r_dot0)
    return GainCondition(float(kp), float(edot @ edot / (np.pi**2 - d**2)), float(d))


class PointingController(CurvedLaw):
    """Lemma 2's tracking law on S^2; the output is the force f in T_q S^2."""

    CROSS_TERMS = ("paper", "covariant")
    space = S2()

    def __init__(self, kp: float, Kd: float | np.ndarray, cross_term: str = "paper",
                 feedforward: bool = True):
        # Kd > 0 (Lemma 2); W_total's metric is the round metric of the unit sphere (unit mass)
        super().__init__(HalfSquaredDistance(kp), SphereTransport(), Kd, readonly(np.eye(3)),
                         feedforward)
        if cross_term not in self.CROSS_TERMS:
            raise GainError(f"cross_term must be one of {self.CROSS_TERMS}, got {cross_term!r}")
        self.kp = float(kp)
        self.cross_term = cross_term

    @property
    def name(self) -> str:
        return f"pointing(kp={self.kp:g},{self.cross_term})"

    def describe(self) -> dict:
        return {"controller": self.name, "kp": self.kp, "Kd": self.Kd.tolist(),
                "cross_term": self.cross_term, "feedforward": self.feedforward_on}

    def dissipation(self, q, edot) -> np.ndarray:
        """P Kd P edot, P = 1 - q q^T the projection on T_q S^2."""
        P = np.eye(3) - np.outer(q, q)
        return P @ self.Kd @ P @ edot

    def feedforward(self, q, v, r, r_dot, r_ddot) -> np.ndarray:
        """f_FF = tau nabla_{r_dot} r_dot + <<omega, q>> [q, qdot] (or [q, tau r_dot]:
        ``cross_term``), for the reference (r, r_dot, nabla_{r_dot} r_dot)."""
        T = self.transport.matrix(q, r)
        wq = self.transport.omega_dot_q(q, v, r, r_dot)
        cross = np.cross(q, v) if self.cross_term == "paper" else np.cross(q, T @ r_dot)
        return T @ r_ddot + wq * cross

    def bind(self, r: np.ndarray, r_dot: np.ndarray, r_ddot: np.ndarray):
        r"""``kernel(i, q, v) -> force``, equal to :meth:`torque` (the tests hold them equal),
        written on floats: with a = r x q, c = q . r, d = atan2(|a|, c),

            tau xi = c xi + a x xi + (a . xi) a / (1 + c)      (Rodrigues; 1 + c = |a|^2 /
                                                                 (1 - c) used for d > 1 rad),
            -grad phi = kp (d / |a|)(r - c q),   <<omega, q>> = (-(r - c q)/(1 + c) - q) .
                                                   (qdot x r + q x r_dot).
        At the antipode (tau undefined) it raises ConfigurationError, which stops the run.
        """
        ref = np.ascontiguousarray(np.hstack([r, r_dot, r_ddot]))
        kp, kd, paper, ff = self.kp, self.Kd.ravel().tolist(), self.cross_term == "paper", \
            self.feedforward_on
        atan2, sqrt, cos1, tiny = math.atan2, math.sqrt, math.cos(1.0), 0.5 * ANTIPODAL_TOL**2
        k00, k01, k02, k10, k11, k12, k20, k21, k22 = kd
        array = np.array

        def kernel(i, q, v):
            r0, r1, r2, s0, s1, s2, u0, u1, u2 = ref[i].tolist()  # r, r_dot, r_ddot
            q0, q1, q2 = q.tolist()
            v0, v1, v2 = v.tolist()
            c = q0 * r0 + q1 * r1 + q2 * r2
            if 1.0 + c < tiny:
                raise ConfigurationError("the transport map is undefined at antipodal points "
                                         "q = -r (Section 7)")
            a0, a1, a2 = r1 * q2 - r2 * q1, r2 * q0 - r0 * q2, r0 * q1 - r1 * q0
            sn = sqrt(a0 * a0 + a1 * a1 + a2 * a2)
            h = 1.0 / (1.0 + c) if c >= cos1 else (1.0 - c) / (sn * sn)
            g = kp * (atan2(sn, c) / sn if sn > 1e-12 else 1.0)  # kp d / sin d
            w0, w1, w2 = r0 - c * q0, r1 - c * q1, r2 - c * q2  # sin(d) V
            ad = h * (a0 * s0 + a1 * s1 + a2 * s2)
            t0 = c * s0 + a1 * s2 - a2 * s1 + ad * a0  # tau r_dot
            t1 = c * s1 + a2 * s0 - a0 * s2 + ad * a1
            t2 = c * s2 + a0 * s1 - a1 * s0 + ad * a2
            e0, e1, e2 = v0 - t0, v1 - t1, v2 - t2  # edot
            pe = q0 * e0 + q1 * e1 + q2 * e2
            e0, e1, e2 = e0 - pe * q0, e1 - pe * q1, e2 - pe * q2  # P edot
            d0 = k00 * e0 + k01 * e1 + k02 * e2
            d1 = k10 * e0 + k11 * e1 + k12 * e2
            d2 = k20 * e0 + k21 * e1 + k22 * e2
            pd = q0 * d0 + q1 * d1 + q2 * d2  # P Kd P edot = d - (q . d) q
            f0 = g * w0 - d0 + pd * q0
            f1 = g * w1 - d1 + pd * q1
            f2 = g * w2 - d2 + pd * q2
            if ff:
                au = h * (a0 * u0 + a1 * u1 + a2 * u2)
                f0 += c * u0 + a1 * u2 - a2 * u1 + au * a0  # tau nabla r_dot
                f1 += c * u1 + a2 * u0 - a0 * u2 + au * a1
                f2 += c * u2 + a0 * u1 - a1 * u0 + au * a2
                b = 1.0 / (1.0 + c)
                x0 = (v1 * r2 - v2 * r1) + (q1 * s2 - q2 * s1)  # qdot x r + q x r_dot
                x1 = (v2 * r0 - v0 * r2) + (q2 * s0 - q0 * s2)
                x2 = (v0 * r1 - v1 * r0) + (q0 * s1 - q1 * s0)
                wq = -(b * w0 + q0) * x0 - (b * w1 + q1) * x1 - (b * w2 + q2) * x2
                y0, y1, y2 = (v0, v1, v2) if paper else (t0, t1, t2)
                f0 += wq * (q1 * y2 - q2 * y1)
                f1 += wq * (q2 * y0 - q0 * y2)
                f2 += wq * (q0 * y1 - q1 * y0)
            return array((f0, f1, f2))

        return kernel

    def check_initial(self, q0, v0, r0, r_dot0) -> GainCondition:
        return lemma2_condition(self.kp, q0, v0, r0, r_dot0)

    def certify(self, q0, v0, r0, r_dot0, r_ddot0) -> dict:
        """The runner's pre-flight check: q(0) = -r(0) refused, Lemma 2's condition reported."""
        c = self.check_initial(q0, v0, r0, r_dot0)
        return {"lemma2_kp": c.kp, "lemma2_kp_min": c.kp_min, "lemma2_satisfied": c.satisfied,
                "initial_error_deg": float(np.degrees(c.dist0_rad))}
