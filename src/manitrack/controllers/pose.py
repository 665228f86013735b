r"""Pose tracking for a free rigid body on SE(3) (Theorem 4.1 on the paper's next case).

Body coordinates throughout (geometry/se3.py): xi = (v, w) = q^-1 q_dot, xi_r = r^-1 r_dot,
e = r^-1 q, wrenches f = (force, torque) in the body frame [N, N m], linear then angular.

The metric: the body's 6x6 spatial inertia I about its origin (``pin.Inertia.matrix()``), a
left-invariant metric M_q = T*L_{q^-1} I TL_{q^-1} on SE(3). Exactly as on SO(3) (Section 6.1,
Helgason), its Levi-Civita connection maps left-invariant fields to left-invariant fields, and
on se(3)

    2 nabla_xi eta = [xi, eta] - I^-1 (ad*_xi I eta + ad*_eta I xi),

with [xi, eta] = ad_xi eta = (w x v' + v x w', w x w') and ad*_xi = (ad_xi)^T. Derivation
(Koszul's formula on left-invariant X, Y, Z, whose I-products are constant):
2 <<nabla_X Y, Z>> = <<[X, Y], Z>> - <<[Y, Z], X>> + <<[Z, X], Y>>, and
<<[Y, Z], X>> = (I X)^T ad_Y Z = <<I^-1 ad*_Y I X, Z>>, <<[Z, X], Y>> = -<<I^-1 ad*_X I Y, Z>>.
For a field along a curve with body twist xi, Y = TL_q eta(t), the covariant derivative is
TL_q (eta_dot + nabla_xi eta). So the equations of motion xi_dot + nabla_xi xi = I^-1 f read

    I xi_dot - ad*_xi I xi = f,     i.e. I xi_dot + xi x* I xi = f,

the Euler-Newton equations (Pinocchio's RNEA of a free-flyer joint; both are tests, with
torsion-freeness nabla_xi eta - nabla_eta xi = [xi, eta] and compatibility with <<., .>>_I).

Control law f = f_PD + f_FF (Theorem 4.1), with eta = A(q, r) xi_r the transported reference
twist (A is the transport's body matrix, geometry/se3.py):

    f_PD = -grad phi(q, r) - Kd edot,   edot = xi - eta,
    f_FF = I (eta_dot + nabla_xi eta),

since M^-1 f_FF = (nabla-bar_(q_dot, r_dot) tau) r_dot + tau nabla_{r_dot} r_dot is the
covariant derivative, along q, of the field tau r_dot = TL_q eta (Section 3.3: the cross
Christoffel symbols of nabla-bar vanish, so the r-part of the connection cancels). eta_dot for
each transport is in :meth:`~manitrack.geometry.se3.TauR.transported`; for tau_L it is
f_FF = I (xi_r_dot + nabla_xi xi_r), for tau_R f_FF = I (Ad_{e^-1} xi_r_dot + nabla_eta xi)
(the SO(3) forms of Section 6.1, by torsion-freeness). Fast form used by the kernel:

    I nabla_xi eta = 1/2 (I ad_xi eta - ad_xi^T I eta - ad_eta^T I xi).

Appendix B: W_total = phi + 1/2 edot^T I edot has dW_total/dt = -edot^T Kd edot (tests).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from manitrack.controllers.attitude import Certificate
from manitrack.errors import ConfigurationError, GainError
from manitrack.geometry.base import ErrorFunction, TransportMap
from manitrack.geometry.se3 import (
    SE3,
    LogError,
    TauR,
    TraceError,
    _check_pd6,
    _inverse_batch,
    _SE3Transport,
    ad,
    check_pose,
    compatibility,
    inverse,
    position_error,
    rotation_error,
)
from manitrack.arrays import readonly
from manitrack.plants.base import finite_vector
from manitrack.plants.free_body import check_inertia_object

__all__ = ["Certificate", "PoseController", "spatial_connection"]


def spatial_connection(inertia: np.ndarray, xi: np.ndarray, eta: np.ndarray) -> np.ndarray:
    """nabla_xi eta of the left-invariant metric I (6x6) on SE(3), body coordinates."""
    M = np.asarray(inertia)
    a_xi, a_eta = pin.Motion(xi).action, pin.Motion(eta).action
    return 0.5 * (a_xi @ eta - np.linalg.solve(M, a_xi.T @ (M @ eta) + a_eta.T @ (M @ xi)))


def _bilinear(f, ny: int, ns: int) -> np.ndarray:
    """T (6 ns, ny) with f(y, s) = (T y).reshape(6, ns) s, for f bilinear in y (ny,) and s (ns,),
    from f on the basis vectors (once per bind)."""
    Ty = np.array([[f(a, b) for b in np.eye(ns)] for a in np.eye(ny)])  # (ny, ns, 6)
    return np.ascontiguousarray(Ty.transpose(2, 1, 0).reshape(6 * ns, ny))


class PoseController:
    """f = f_PD + f_FF on SE(3) for an error function and a compatible transport map."""

    space = SE3()

    def __init__(
        self,
        error: ErrorFunction,
        transport: TransportMap,
        Kd,  # [N s/m on the linear block, N m s/rad on the angular]: scalar, (k_v, k_w), 6 or 6x6
        inertia: pin.Inertia,  # the controller's model of the body
        feedforward: bool = True,
    ):
        if not isinstance(error, (TraceError, LogError)):
            raise GainError("error must be a TraceError or a LogError from "
                            "manitrack.geometry.se3")
        if not isinstance(transport, _SE3Transport):
            raise GainError("transport must be TauL(), TauR(), TauLxId() or TauRxId() from "
                            "manitrack.geometry.se3")
        why = compatibility(error, transport)
        if why is not None:
            raise GainError(why)
        try:
            self.Kd = _check_pd6(Kd, "Kd")
        except GainError as exc:
            raise GainError(f"{exc} (the dissipation (A4) needs every eigenvalue > 0)") from None
        self.error_function = error
        self.transport = transport
        self.inertia = inertia
        self._I = readonly(check_inertia_object(inertia).matrix())
        self.feedforward = bool(feedforward)

    @property
    def name(self) -> str:
        return f"{self.error_function.name}+{self.transport.name}"

    def describe(self) -> dict:
        return {"error_function": self.error_function.describe(), "transport": self.transport.name,
                "Kd": np.asarray(self.Kd).tolist(), "inertia": self._I.tolist(),
                "feedforward": self.feedforward}

    # -------------------------------------------------------------- the law, one sample

    def velocity_error(self, q, xi, r, xi_r) -> np.ndarray:
        """edot = xi - A(q, r) xi_r in body coordinates [m/s, rad/s]."""
        return np.asarray(xi, dtype=float) - self.transport.apply(q, r, xi_r)

    def feedforward_wrench(self, q, xi, r, xi_r, xi_r_dot) -> np.ndarray:
        """f_FF = I (eta_dot + nabla_xi eta) [N, N m]."""
        eta, eta_dot = self.transport.transported(inverse(r) @ q, xi_r, xi_r_dot, xi)
        return self._I @ (eta_dot + spatial_connection(self._I, xi, eta))

    def wrench(self, q, xi, r, xi_r, xi_r_dot) -> np.ndarray:
        """Body wrench f_PD + f_FF [N, N m] (Theorem 4.1)."""
        f = -self.error_function.gradient(q, r) - self.Kd @ self.velocity_error(q, xi, r, xi_r)
        if self.feedforward:
            f = f + self.feedforward_wrench(q, xi, r, xi_r, xi_r_dot)
        return f

    def lyapunov(self, q, xi, r, xi_r) -> float:
        """W_total = phi(q, r) + 1/2 edot^T I edot (Appendix B) [J]."""
        edot = self.velocity_error(q, xi, r, xi_r)
        return float(self.error_function.value(q, r) + 0.5 * edot @ self._I @ edot)

    def check_initial(self, q0, xi0, r0, xi_r0) -> Certificate:
        """Refuse initial poses outside the error function's domain (ConfigurationError);
        return the convergence certificate (W_total(0) against the level bound) otherwise."""
        q0 = check_pose(q0, "q0")
        x0 = finite_vector(xi0, 6, "v0 (body twist, linear then angular)", "[m/s, rad/s]")
        self.error_function.check_initial(q0, r0)
        return Certificate(self.lyapunov(q0, x0, r0, xi_r0), float(self.error_function.level_bound),
                           rotation_error(q0, r0))

    # -------------------------------------------------------------- the runner's contract

    def bind(self, r: np.ndarray, r_dot: np.ndarray, r_ddot: np.ndarray):
        r"""kernel(i, q, v) -> body wrench, equal to :meth:`wrench` (the tests hold them equal),
        for reference arrays on the control grid: r (n, 4, 4), r_dot = xi_r (n, 6), r_ddot =
        d/dt xi_r (n, 6). With z = (eta, eta_dot0), eta_dot = eta_dot0 + G(eta) v (the
        transport's ``bind``) and I nabla_v eta = 1/2 (I ad_v eta - ad_v^T I eta - ad_eta^T I v),

            f = Kd eta + I eta_dot0 - grad phi - Kd v + I G(eta) v + I nabla_v eta,

        which is bilinear in features y of (q, reference) and s of the state: f = (T y) s for a
        constant tensor T (:func:`_bilinear`), so a step costs the features and two products:

        * trace error with tau_L x id or tau_R x id: everything is linear in q through per-sample
          rows, y = X[i] q (one 4x4 product: the transport's and the error's ``rows`` and the
          identity, which gives R, p and 1), s = (v, p, 1) (p for R^T Kp_pos p);
        * tau_R or the log error: y = (z, grad phi, 1), s = (v, 1); log + tau_R share one
          e = exp6(log6(r^-1 q)) for Jlog6 and Ad_{e^-1}.
        """
        r = np.asarray(r, dtype=float)
        r_dot = np.asarray(r_dot, dtype=float)
        r_ddot = np.asarray(r_ddot, dtype=float)
        n = len(r)
        if r.shape != (n, 4, 4) or r_dot.shape != (n, 6) or r_ddot.shape != (n, 6):
            raise ConfigurationError(
                f"reference arrays have shapes {r.shape}, {r_dot.shape}, {r_ddot.shape}; "
                f"expected ({n}, 4, 4), ({n}, 6), ({n}, 6) on the control grid")
        M, Kd, ff = self._I, np.array(self.Kd), float(self.feedforward)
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
            r_inv = _inverse_batch(r)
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

    def metric_batch(self, q: np.ndarray) -> np.ndarray:
        """The metric of W_total: the controller's spatial inertia I (left-invariant, the same
        6x6 in body coordinates at every q; Appendix B)."""
        return self._I

    def certify(self, q0, v0, r0, r_dot0, r_ddot0) -> dict:
        """The runner's pre-flight check: the domain refusal of the log error function (raised
        before the run) and the convergence certificate, as metadata."""
        c = self.check_initial(q0, v0, r0, r_dot0)
        return {"theory_W0": c.W0, "theory_level_bound": c.level_bound,
                "theory_guarantees_convergence": c.satisfied,
                "initial_rotation_error_deg": float(np.degrees(c.theta0_rad)),
                "initial_position_error_m": position_error(np.asarray(q0), np.asarray(r0))}
