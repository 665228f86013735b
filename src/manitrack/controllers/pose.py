r"""Pose tracking for a free rigid body on SE(3) (Theorem 4.1 on the paper's next case).

Body coordinates throughout (geometry/se3.py): xi = (v, w) = q^-1 q_dot, xi_r = r^-1 r_dot,
e = r^-1 q, wrenches f = (force, torque) in the body frame [N, N m], linear then angular. The
metric is the body's 6x6 spatial inertia I (``pin.Inertia.matrix()``), left-invariant; as on
SO(3) (Section 6.1) its connection on se(3) is :func:`~manitrack.controllers.attitude.connection`
(2 nabla_xi eta = [xi, eta] - I^-1 (ad*_xi I eta + ad*_eta I xi), Koszul's formula: docs/laws.md)
with [xi, eta] = ad_xi eta, ad*_xi = (ad_xi)^T, so xi_dot + nabla_xi xi = I^-1 f is the
Euler-Newton equation I xi_dot - ad*_xi I xi = f. With eta = A(q, r) xi_r the transported
reference twist (the transport's body matrix, geometry/se3.py), Theorem 4.1 reads

    f_PD = -grad phi(q, r) - Kd edot,   edot = xi - eta,
    f_FF = I (eta_dot + nabla_xi eta)        (tau_L: I (xi_r_dot + nabla_xi xi_r),
                                              tau_R: I (Ad_{e^-1} xi_r_dot + nabla_eta xi)),

with eta_dot from :meth:`~manitrack.geometry.se3.TauR.transported`, and the kernel's form
I nabla_xi eta = 1/2 (I ad_xi eta - ad_xi^T I eta - ad_eta^T I xi). Appendix B:
W_total = phi + 1/2 edot^T I edot has dW_total/dt = -edot^T Kd edot (tests).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from manitrack.arrays import readonly
from manitrack.controllers.attitude import Certificate, RigidBodyLaw
from manitrack.geometry.se3 import (
    SE3,
    LogError,
    TauR,
    TraceError,
    ad,
    compatibility,
    inverse,
    position_error,
)
from manitrack.plants.free_body import check_inertia_object

__all__ = ["Certificate", "PoseController"]


def _bilinear(f, ny: int, ns: int) -> np.ndarray:
    """T (6 ns, ny) with f(y, s) = (T y).reshape(6, ns) s, for f bilinear in y (ny,) and s (ns,),
    from f on the basis vectors (once per bind)."""
    Ty = np.array([[f(a, b) for b in np.eye(ns)] for a in np.eye(ny)])  # (ny, ns, 6)
    return np.ascontiguousarray(Ty.transpose(2, 1, 0).reshape(6 * ns, ny))


class PoseController(RigidBodyLaw):
    """f = f_PD + f_FF on SE(3) for an error function and a compatible transport map."""

    space = SE3()
    velocity = ("v0 (body twist, linear then angular)", "[m/s, rad/s]")
    angle_key = "initial_rotation_error_deg"
    ad = staticmethod(ad)
    kd_note = " (the dissipation (A4) needs every eigenvalue > 0)"
    inertia_key = "inertia"

    compatibility = staticmethod(compatibility)
    metric_of = staticmethod(lambda inertia: readonly(check_inertia_object(inertia).matrix()))

    @staticmethod
    def group_error(q, r) -> np.ndarray:
        return inverse(r) @ q

    @property
    def name(self) -> str:
        return f"{self.error_function.name}+{self.transport.name}"

    def bind(self, r: np.ndarray, r_dot: np.ndarray, r_ddot: np.ndarray):
        r"""kernel(i, q, v) -> body wrench, equal to :meth:`torque` (the tests hold them equal),
        for r (n, 4, 4), r_dot = xi_r (n, 6), r_ddot = d/dt xi_r (n, 6) on the control grid.
        With z = (eta, eta_dot0), eta_dot = eta_dot0 + G(eta) v (the transport's ``bind``),

            f = Kd eta + I eta_dot0 - grad phi - Kd v + I G(eta) v + I nabla_v eta,

        bilinear in features y of (q, reference) and s of the state: f = (T y) s for a constant
        T (:func:`_bilinear`). Trace error with tau_L x id or tau_R x id: y = X[i] q (per-sample
        rows, one 4x4 product), s = (v, p, 1); tau_R or the log error: y = (z, grad phi, 1),
        s = (v, 1), log + tau_R sharing one e = exp6(log6(r^-1 q)) for Jlog6 and Ad_{e^-1}.
        """
        r, r_dot, r_ddot = (np.asarray(a, dtype=float) for a in (r, r_dot, r_ddot))
        n = len(r)  # shapes checked by the runner (simulate)
        M, Kd, ff = self.metric, np.array(self.Kd), float(self.feedforward_on)
        err, tr, dot = self.error_function, self.transport, np.dot

        def law(z, g, v, one_y, one_s):  # bilinear in (z, g, one_y) and (v, one_s)
            eta, a_v = z[:6], ad(v)
            conn = 0.5 * (M @ (a_v @ eta) - a_v.T @ (M @ eta) - ad(eta).T @ (M @ v))
            return (one_s * (Kd @ eta + ff * M @ z[6:]) - g - one_y * (Kd @ v)
                    + ff * (M @ (tr.G(eta) @ v) + conn))

        if isinstance(err, TraceError) and tr.rows is not None:
            Xt, read_z = tr.rows(r, r_dot, r_ddot)
            Xe, read_g = err.rows(r)
            kt, ke = Xt.shape[1], Xt.shape[1] + Xe.shape[1]
            X = np.concatenate([Xt, Xe, np.broadcast_to(np.eye(4), (n, 4, 4))], axis=1)

            def f(y, s):
                Y = y.reshape(-1, 4)
                return law(read_z(Y[:kt]), read_g(Y[kt:ke], Y[ke:ke + 3, :3], s[6:9], s[9]),
                           s[:6], Y[-1, 3], s[9])

            T, Y, s = _bilinear(f, X.shape[1] * 4, 10), np.empty(X.shape[1:]), np.ones(10)
            y = Y.reshape(-1)

            def kernel(i: int, q: np.ndarray, v: np.ndarray) -> np.ndarray:
                dot(X[i], q, out=Y)
                s[:6] = v
                s[6:] = q[:, 3]
                return dot(dot(T, y).reshape(6, 10), s)

            return kernel

        # y = (z as (eta_k, eta_dot0_k) pairs, grad phi / kg, 1): A (xi_r, xi_r_dot) is one
        # product; kg = k folds a scalar log gain K = k I into T (then y holds Jlog6^T x)
        log_r = isinstance(err, LogError) and isinstance(tr, TauR)
        K = np.array(err.K) if log_r else None
        fold = log_r and np.array_equal(K, K[0, 0] * np.eye(6))
        kg = float(K[0, 0]) if fold else 1.0
        T = _bilinear(lambda y, s: law(y[:12].reshape(6, 2).T.ravel(), kg * s[6] * y[12:18],
                                       s[:6], y[18], s[6]), 19, 7)
        y, buf = np.zeros(19), np.ones(23)  # [q.ravel(), v, 1]: the runner fills q, v in place
        y[18] = 1.0
        Z, g, s = y[:12].reshape(6, 2), y[12:18], buf[16:]
        Ty = np.empty(42)
        F = Ty.reshape(6, 7)  # T y as the 6x7 matrix that multiplies s = (v, 1)
        if log_r:  # one e for log6, Jlog6, Ad
            r_inv = inverse(r)
            S = np.stack([r_dot, r_ddot], axis=2)  # Ad_{e^-1} S[i] = (eta, eta_dot0) columns
            exp6, log6, Jlog6 = pin.exp6, pin.log6, pin.Jlog6

            def fast(i: int, q: np.ndarray, v: np.ndarray) -> np.ndarray:  # v is in s already
                x = log6(dot(r_inv[i], q)).vector
                E = exp6(x)  # e as a pin.SE3: cheaper than pin.SE3(4x4), equal to rounding
                dot(E.actionInverse, S[i], out=Z)
                dot(x if fold else dot(K, x), Jlog6(E), out=g)  # K x, or k folded in T
                dot(T, y, out=Ty)
                return dot(F, s)
        else:
            z_fn, grad = tr.bind(r, r_dot, r_ddot), err.bind_gradient(r)

            def fast(i: int, q: np.ndarray, v: np.ndarray) -> np.ndarray:  # v is in s already
                Z[...] = z_fn(i, q).reshape(2, 6).T
                g[:] = grad(i, q)
                dot(T, y, out=Ty)
                return dot(F, s)

        def kernel(i: int, q: np.ndarray, v: np.ndarray) -> np.ndarray:
            s[:6] = v
            return fast(i, q, v)

        kernel.state_law = (buf, fast)  # the runner keeps q, v in x: no copy (simulate.py)
        return kernel

    def certify(self, q0, v0, r0, r_dot0, r_ddot0) -> dict:
        return {**super().certify(q0, v0, r0, r_dot0, r_ddot0),
                "initial_position_error_m": position_error(q0, r0)}
