r"""Adaptive augmented PD (``adaptive-pd``) and augmented PD with integral action
(``augmented-pid``). docs/adaptive.md gives the derivations and the measurements.

Adaptive augmented PD (Slotine and Li). The model terms of eq. (5.1) are linear in the inertial
parameters theta (10 per body, Pinocchio's ``toDynamicParameters`` order); with the joint torque
regressor and the polarisation identity of :mod:`manitrack.controllers.joint`,

    Y(q, qdot, w, a) theta := M(q) a + C(q, qdot) w + g(q)
        = 1/4 [Y_4g(q, qdot + w, 4 a) - Y_0(q, qdot - w, 0)] theta

(Y_4g: gravity x 4, Y_0: no gravity). With s = edot + Lambda e, w = r_dot - Lambda e and
a_r = r_ddot - Lambda edot, K_D = Kd / 2 and Lambda = K_D^-1 Kp (augmented PD's bandwidth):

    f = Y(q, qdot, w, a_r) theta_hat - K_D s,         theta_hat' = -Gamma Y(q, qdot, w, a_r)^T s,

    V = 1/2 s^T M(q) s + e^T Kp e + 1/2 theta_err^T Gamma^-1 theta_err
      = 2 phi(q, r) + 1/2 <<s, s>>_M + 1/2 theta_err^T Gamma^-1 theta_err,
    V' = -edot^T K_D edot - e^T Kp K_D^-1 Kp e <= 0      (Mdot = C + C^T, Lambda^T K_D = Kp),

W_total with the Appendix B cross term built in, plus the parameter error: e, edot -> 0
(Barbalat); theta_hat -> theta only on an exciting reference. ``adapt``: ``"all"`` (every
body, from the controller's model) or ``"payload"`` (an unknown body at ``adapt_frame``, in that
frame, from zero). The default Gamma [param^2 / (N m rad)] comes from the rate gamma [1/s]:

    Gamma = gamma U (A_bar + eps lambda_max(A_bar) 1)^-1 U,     eps = 1e-2,

A = mean_k Y_k^T K_D^-1 Y_k over the reference, U = diag(m_b rho_b^n) (n = 0, 1, 2 for mass,
first moments, inertias), A_bar = U A U. theta_hat is integrated by explicit Euler at the control
period h (stable while h lambda_max(Gamma Y^T K_D^-1 Y) < 1), and projected on the physical
set (:func:`project_physical`) every ``PROJECTION_PERIOD`` control steps; the rollout logs
``theta_hat`` and ``projection_active``. Plant damping and friction are compensated as in
:mod:`manitrack.controllers.joint`: + (armature + h D) a_r + D qdot (+ the friction inverse).

Augmented PID: f = eq. (5.1) + g - Kp e - Kd edot - Ki z, z' = e at the control period, Ki
[N m / (rad s)] = ``integral_rate`` [1/s] x Kp by default. Anti-windup: z holds on a joint whose
torque is at its effort limit with the error pushing it further, and |Ki z| <= effort limit.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dgesv

from manitrack.arrays import as_matrix
from manitrack.controllers.gains import Gains, positive
from manitrack.controllers.joint import AugmentedPD, JointController, quarter_model
from manitrack.errors import GainError

ADAPT_MODES = ("all", "payload")
N_BODY = 10  # inertial parameters per body
#: their names, Pinocchio's ``toDynamicParameters`` order
PARAMETERS = ("m", "hx", "hy", "hz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")


#: L (16, 10) with vec(J(theta)) = L theta: the pseudo-inertia is linear in the parameters
_L = np.stack([pin.PseudoInertia.FromDynamicParameters(e).toMatrix().ravel()
               for e in np.eye(N_BODY)], axis=1)
_TRACE_ROW = _L[0] + _L[5] + _L[10]  # tr(Sigma) = _TRACE_ROW @ theta (row sum of J's diagonal)
_LT = np.ascontiguousarray(_L.T)


def _nonnegative_qp(H: np.ndarray, b: np.ndarray, free: np.ndarray | None = None) -> np.ndarray:
    """mu >= 0 minimising 1/2 mu^T H mu - b^T mu (H positive definite): Lawson and Hanson's
    active set (the KKT conditions: H mu - b >= 0 where mu = 0, = 0 where mu > 0). ``free``
    (bools) guesses where mu > 0 and is updated in place to the solution's set: the minimiser
    is unique, so a guess (the last projection's) changes only the work."""
    free = np.zeros(len(b), bool) if free is None else free
    mu = np.zeros(len(b))  # dgesv: np.linalg.solve's LAPACK call, without its wrapper
    tol = 1e-13 * max(float(np.abs(b).max()), 1e-300)
    for _ in range(3 * len(b)):
        while free.any():  # the minimiser on the free face, or back to where one reaches 0
            idx, z = np.flatnonzero(free), np.zeros_like(mu)
            zf, info = dgesv(H[idx[:, None], idx], b[idx])[2:]
            if info:  # what np.linalg.solve raises on a singular block
                raise np.linalg.LinAlgError("Singular matrix")
            z[idx] = zf
            if zf.min() > 0.0:
                mu = z
                break
            out = free & (z <= 0.0)  # (from a guess, mu = 0: back to the empty set)
            mu = mu + (mu[out] / np.maximum(mu[out] - z[out], 1e-300)).min() * (z - mu)
            free &= mu > 0.0
        g = np.where(free, -np.inf, b - H @ mu)  # minus the gradient, off the free set
        j = g.argmax()
        if g[j] <= tol:
            break
        free[j] = True
    return mu


def project_physical(theta: np.ndarray, radius: np.ndarray, gamma: np.ndarray | None = None,
                     max_iter: int = 50, inset: np.ndarray | None = None,
                     active: np.ndarray | None = None, near: dict | None = None
                     ) -> tuple[np.ndarray, bool]:
    """Physically consistent parameters, body by body: (theta_projected, changed).

    ``theta`` (10 k,), ``radius`` (k,) [m], ``gamma`` the adaptation gain (vector or matrix;
    default identity). Consistent: J = [[Sigma, h], [h^T, m]] positive semidefinite and
    tr(Sigma) <= m radius^2. theta moves to its Gamma^-1 projection on the half-spaces
    c^T theta >= a that contain every consistent body (u^T J u >= a for J's eigenvectors u,
    and the sphere gap) at the current estimate: with C their rows, theta <- theta +
    Gamma C^T mu, mu >= 0 minimising 1/2 mu^T (C Gamma C^T) mu - mu^T (a - C theta)
    (:func:`_nonnegative_qp`), repeated (the eigenvectors turn) at most ``max_iter`` times.
    ``inset`` (k, 2) [kg m^2]: a body found outside lands that far inside (done at half of
    it: hysteresis). ``active`` (5 k bools, updated in place): the dual's active set, a warm
    start. A physical theta is returned unchanged (docs/laws.md). ``near`` (a dict the caller
    keeps) certifies it with no decomposition: made at a theta_0 with J_0 = U diag(w) U^T, w > 0,
    sphere gaps d_0 > 0 (``active`` empty), sum_b ||E_b||_F^2 + (d_b / d_0b - 1)^2 < 0.81 with
    E = diag(w)^-1/2 U^T J(theta - theta_0) U diag(w)^-1/2 gives J >= J_0 / 10, d > d_0 / 10."""
    k = len(radius)
    if near and (e := near["K"].dot(theta - near["base"])).dot(e) < 0.81:
        return theta, False
    if not np.isfinite(theta).all():  # a diverging run: the runner stops it, nothing to keep
        return theta, False
    th, changed = theta, False
    rho2, at = radius * radius, np.arange(k)
    gaps = np.empty((k, 2))  # per body [smallest eigenvalue of J, sphere gap]
    for it in range(max_iter + 1):  # the last decomposition checks the last step
        bodies = th.reshape(k, N_BODY)
        w, U = np.linalg.eigh((bodies @ _LT).reshape(k, 4, 4))
        gaps[:, 0] = w[:, 0]
        np.subtract(bodies[:, 0] * rho2, bodies @ _TRACE_ROW, out=gaps[:, 1])
        if it == 0:
            sphere = rho2[:, None] * np.eye(N_BODY)[0] - _TRACE_ROW  # (k, 10): d_b = sphere_b th_b
            if gaps.min() >= 0.0:  # every body inside: nothing below is needed
                if near is not None and gaps.min() > 0 and (active is None or not active.any()):
                    Wb, K = U.transpose(0, 2, 1) / np.sqrt(w)[:, :, None], np.zeros((k, 17, k, 10))
                    K[at, :16, at] = np.einsum("bij,bkl->bikjl", Wb, Wb).reshape(k, 16, 16) @ _L
                    K[at, 16, at] = sphere / gaps[:, 1:]
                    near.update(K=K.reshape(17 * k, k * N_BODY), base=theta.copy())
                return theta, False  # (near's rows above: E_b's, then d_b's change)
            # each gap made relative, (k, 2): by |m| [kg] (at least 1e-6) and |m| rho^2 [kg m^2]
            den = np.maximum(np.abs(bodies[:, :1]), 1e-6) * np.stack([np.ones(k), rho2], axis=1)
            lift = np.zeros((k, 1), bool)  # the bodies found outside: each is lifted to the inset
            rows = np.zeros((5, k, k, N_BODY))  # per body: u_j^T J u_j (j = 1..4), sphere gap
            rows[4, at, at] = sphere
            C = rows.reshape(5 * k, k * N_BODY)
            active = np.zeros(5 * k, bool) if active is None else active
        lift |= (gaps < 0.0).any(axis=1, keepdims=True)
        aim = np.zeros((k, 2)) if inset is None else np.where(lift, inset, 0.0)
        # a lifted body is done at half its inset, the others at 0 (docs/laws.md: hysteresis)
        if ((gaps - 0.5 * aim) / den).min() >= -1e-12 or it == max_iter:
            break
        rows[:4, at, at] = np.einsum("bij,bkj->jbik", U, U).reshape(4, k, 16) @ _L
        GC = C.T if gamma is None else (gamma @ C.T if gamma.ndim == 2 else gamma[:, None] * C.T)
        b = aim.T[[0, 0, 0, 0, 1]].ravel() - C @ th  # the rows' order: u_1..u_4, sphere
        th = th + GC @ _nonnegative_qp(C @ GC, b, active)
        changed = True
    return th, changed


def placement_map(placement: pin.SE3) -> np.ndarray:
    """T (10, 10) with pi_joint = T pi_frame: a body's parameters moved from a frame to its joint.

    The map is linear in the parameters, so its column k is P(pi_0 + e_k) - P(pi_0), P the move
    (``placement.act``) and pi_0 a unit mass with a unit inertia at the frame (with it every
    pi_0 + e_k has a mass, so Pinocchio builds its inertia).
    """
    def move(pi: np.ndarray) -> np.ndarray:
        return placement.act(pin.Inertia.FromDynamicParameters(pi)).toDynamicParameters()

    pi0 = np.array([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 1.0])
    return np.stack([move(pi0 + e) - move(pi0) for e in np.eye(N_BODY)], axis=1)


class AdaptivePD(JointController):
    """Slotine-Li adaptive augmented PD (see the module docstring for the law and V)."""

    name = "adaptive-pd"
    gain_units = "torque"
    #: regularisation of the default Gamma, relative to the best-excited direction
    GAMMA_EPS = 1e-2
    #: where a projection lands, as a fraction of the nominal link's margins (--adapt all)
    INSET = 0.5
    #: the physical projection's period [control steps] (docs/adaptive.md)
    PROJECTION_PERIOD = 50

    def __init__(self, robot, gains: Gains, *, adapt: str = "all", adapt_frame: str | None = None,
                 adaptation_rate: float = 2.0, gamma=None, payload_radius: float = 0.2,
                 dt_control: float = 1e-3, **options):
        super().__init__(robot, gains, **options)
        if adapt not in ADAPT_MODES:
            raise GainError(
                f"unknown adaptation mode {adapt!r}; choose from {', '.join(ADAPT_MODES)} "
                "(--adapt payload: an unknown body at the end effector; --adapt all: every link)"
            )
        self.adapt = adapt
        self.adaptation_rate = positive(adaptation_rate, "adaptation_rate", "[1/s]",
                                        "; try 2 (the default)")
        payload_radius = positive(payload_radius, "payload_radius", "[m]")
        self.dt_control = positive(dt_control, "dt_control", "[s]")
        model = robot.pin_model
        nb = model.njoints - 1
        nominal = np.concatenate([model.inertias[j].toDynamicParameters()
                                  for j in range(1, nb + 1)])
        if adapt == "payload":
            self.adapt_frame = frame = adapt_frame or robot.ee_frame
            fr = model.frames[robot._frame_id(  # refused listing the frames that exist
                frame, GainError, ": name the adapted payload's frame (--adapt-frame)")]
            joint = fr.parentJoint
            self._cols = slice(N_BODY * (joint - 1), N_BODY * joint)
            self._T = placement_map(fr.placement)
            self.theta0 = np.zeros(N_BODY)
            self.radius = np.array([float(payload_radius)])
            self.inset = np.zeros((1, 2))  # a point-mass payload lies on the boundary
            self.parameter_names = tuple(f"payload.{n}" for n in PARAMETERS)
        else:
            self.adapt_frame = self._cols = self._T = None
            self.theta0 = nominal
            bodies = nominal.reshape(nb, N_BODY)
            J = (bodies @ _LT).reshape(nb, 4, 4)  # the links' pseudo-inertias
            # each link's radius [m]: twice the rms distance of its mass from the joint frame,
            # sqrt(tr(Sigma) / m), and at least 0.1 m
            tr_m = np.maximum(np.trace(J[:, :3, :3], axis1=1, axis2=2), 0.0) / np.maximum(
                J[:, 3, 3], 1e-12)
            self.radius = np.maximum(2.0 * np.sqrt(tr_m), 0.1)
            # projections land INSET (half) of the nominal link's own margins inside (hysteresis)
            w0 = np.linalg.eigvalsh(J)[:, 0]
            sphere = bodies[:, 0] * self.radius**2 - bodies @ _TRACE_ROW
            self.inset = self.INSET * np.maximum(np.stack([w0, sphere], axis=1), 0.0)
            self.parameter_names = tuple(f"{model.names[j]}.{n}" for j in range(1, nb + 1)
                                         for n in PARAMETERS)
        # each parameter's physical unit, m_b rho_b^n: n = 0 (mass), 1 (first moment), 2
        # (inertia), rho_b the body's radius of the projection; the mass scale of a lone payload
        # cancels out of the default Gamma (1 kg)
        masses = (np.ones(1) if adapt == "payload"
                  else np.maximum(self.theta0.reshape(-1, N_BODY)[:, 0], 1e-6))
        self.parameter_units = (masses[:, None] * self.radius[:, None]
                                ** np.array([0, 1, 1, 1, 2, 2, 2, 2, 2, 2])).ravel()
        self._theta_known = nominal
        if gamma is not None:  # one value, one per parameter (a vector: elementwise), or SPD
            G = as_matrix("the adaptation gain Gamma", gamma, self.parameter_names,
                          what="parameter", hint="; raise it, or drop Gamma to use adaptation_rate")
            gamma = np.diag(G).copy() if np.ndim(gamma) < 2 else G
        self.gamma = gamma
        self.K_D = 0.5 * np.asarray(gains.kd)
        self.Lambda = np.linalg.solve(self.K_D, np.asarray(gains.kp))
        self._kdinv = np.linalg.inv(self.K_D)
        # regressor models: gravity x 4 and gravity off (the regressor has no inertias)
        self._m4, self._mz = (quarter_model(model, gravity) for gravity in (True, False))
        self._d4, self._dz = self._m4.createData(), self._mz.createData()
        self._armature = np.asarray(self._model.armature).copy()  # incl. h D when compensated

    # ----------------------------------------------------------------- the paper's objects
    def regressor(self, q, qdot, w, a) -> np.ndarray:
        """Y (nv, 10 nb) with Y theta = M(q) a + C(q, qdot) w + g(q) (polarisation identity)."""
        reg = pin.computeJointTorqueRegressor
        return 0.25 * (reg(self._m4, self._d4, q, qdot + w, 4.0 * a)
                       - reg(self._mz, self._dz, q, qdot - w, np.zeros(self.robot.nv)))

    def _adapted_regressor(self, Y: np.ndarray) -> np.ndarray:
        return Y if self._cols is None else Y[:, self._cols] @ self._T

    def _full_theta(self, theta_hat: np.ndarray) -> np.ndarray:
        if self._cols is None:
            return theta_hat
        full = self._theta_known.copy()
        full[self._cols] += self._T @ theta_hat
        return full

    def sliding(self, q, qdot, r, r_dot, r_ddot):
        """(s, w, a_r): s = edot + Lambda e, w = r_dot - Lambda e, a_r = r_ddot - Lambda edot."""
        e = self.error(q, r)
        edot = qdot - r_dot
        return edot + self.Lambda @ e, r_dot - self.Lambda @ e, r_ddot - self.Lambda @ edot

    def torque(self, q, qdot, r, r_dot, r_ddot, theta_hat=None):
        """The law for one sample with the estimate ``theta_hat`` (default: the initial one)."""
        theta_hat = self.theta0 if theta_hat is None else theta_hat
        s, w, a_r = self.sliding(q, qdot, r, r_dot, r_ddot)
        Y = self.regressor(q, qdot, w, a_r)
        return self._with_losses(q, qdot, Y @ self._full_theta(theta_hat)
                                 + self._armature * a_r - self.K_D @ s)

    def theta_dot(self, q, qdot, r, r_dot, r_ddot) -> np.ndarray:
        """theta_hat' = -Gamma Y^T s (Gamma explicit, or the default of the last bind)."""
        s, w, a_r = self.sliding(q, qdot, r, r_dot, r_ddot)
        g = self.gamma if self.gamma is not None else self._gamma_bound
        Ys = self._adapted_regressor(self.regressor(q, qdot, w, a_r)).T @ s
        return -(g @ Ys if g.ndim == 2 else g * Ys)

    def lyapunov_adaptive(self, q, qdot, r, r_dot, theta_hat, theta_true, *, model) -> float:
        """V (module docstring) with M = M(q) + diag(armature) of ``model``, the plant's true
        RobotModel (parameters theta_true; the controller's model is only its estimate)."""
        e = self.error(q, r)
        s = (qdot - r_dot) + self.Lambda @ e
        M = model.mass_matrix(q) + np.diag(model.armature)
        g = self.gamma if self.gamma is not None else self._gamma_bound
        err = np.asarray(theta_hat) - np.asarray(theta_true)
        pe = err @ np.linalg.solve(g, err) if g.ndim == 2 else float(err @ (err / g))
        return float(0.5 * s @ M @ s + e @ self.gains.kp @ e + 0.5 * pe)

    def default_gamma(self, r, r_dot, r_ddot, samples: int = 50) -> np.ndarray:
        """The default Gamma of the module docstring, A from ``samples`` points of the
        reference, U = diag(parameter_units)."""
        n = len(r)
        idx = np.unique(np.linspace(0, n - 1, min(samples, n)).round().astype(int))
        A = np.zeros((self.theta0.size,) * 2)
        for k in idx:
            Y = self._adapted_regressor(self.regressor(r[k], r_dot[k], r_dot[k], r_ddot[k]))
            A += Y.T @ self._kdinv @ Y
        A /= len(idx)
        u = self.parameter_units
        A_bar = A * np.outer(u, u)
        lam_max = max(float(np.linalg.eigvalsh(A_bar)[-1]), 1e-300)
        reg = np.linalg.inv(A_bar + self.GAMMA_EPS * lam_max * np.eye(len(u)))
        G = self.adaptation_rate * reg * np.outer(u, u)
        return 0.5 * (G + G.T)

    def describe(self) -> dict:
        return {**super().describe(), "adapt": self.adapt, "adapt_frame": self.adapt_frame,
                "adaptation_rate_per_s": self.adaptation_rate,
                "gamma": "default" if self.gamma is None else self.gamma.tolist(),
                "parameters": list(self.parameter_names)}

    # ----------------------------------------------------------------- fast kernel
    def bind(self, r, r_dot, r_ddot):
        """The law and its adaptation as a kernel, the estimate at a quarter scale (theta_q =
        theta_hat / 4, exact): f = Y4 theta_q - K_D s (+ known terms), Y4 = Y_4g(q, qdot + w,
        4 a_r) - Y_0(q, s, 0), theta_q+ = theta_q - (h Gamma / 16) Y4^T s; one product
        u = P [q; qdot; c_i] gives qdot + w, 4 a_r, s and the state's linear terms. The
        estimate is projected (:func:`project_physical`) every ``PROJECTION_PERIOD`` steps."""
        r, rd, rdd = (np.ascontiguousarray(a) for a in (r, r_dot, r_ddot))
        n = len(rd)
        G = self.gamma if self.gamma is not None else self.default_gamma(r, rd, rdd)
        self._gamma_bound = G
        cols, T = self._cols, self._T
        payload = cols is not None
        # explicit Euler on theta_hat' = -Gamma Y^T s (Y^T s = T^T Y[:, cols]^T s for a payload)
        hG16 = (self.dt_control / 16.0) * (G if G.ndim == 2 else np.diag(G))
        hG16 = hG16 @ T.T if payload else hG16
        p, ny = self.theta0.size, len(hG16.T)
        # buf = [the estimate / 4 of this step; Y^T s]; [1, -h Gamma / 16] buf: theta_q+, log[i+1]
        buf = np.concatenate([0.25 * self.theta0, np.zeros(ny)])
        th, ys, log = buf[:p], buf[p:], np.empty((n + 1, p))
        log[0] = th
        active = np.zeros(n, dtype=bool)
        nv, period = self.robot.nv, self.PROJECTION_PERIOD
        m4, d4, mz, dz = self._m4, self._d4, self._mz, self._dz
        reg = pin.computeJointTorqueRegressor
        zero = np.zeros(nv)
        thf = 0.25 * self._full_theta(self.theta0)  # the whole model's parameters / 4
        known4, thf_c = (0.25 * self._theta_known[cols], thf[cols]) if payload else (None, None)
        radius, inset, Tdot = self.radius, self.inset, T.dot if payload else None
        warm, near = np.zeros(5 * len(radius), bool), {}  # the projection's warm starts
        # u = [qdot + w; 4 a_r; s; the terms linear in the state] (4 nv), per step
        u = np.empty(4 * nv)
        vw, a4, s, lin = u[:nv], u[nv:2 * nv], u[2 * nv:3 * nv], u[3 * nv:]
        fold = self._fold  # + D qdot folded into the linear terms
        D = np.diag(self._damping) if fold else np.zeros((nv, nv))
        arm4 = np.diag(0.25 * self._armature)
        lam, K_D = self.Lambda, self.K_D
        # w = cw_i - Lambda q, 4 a_r = ca4_i - 4 Lambda qdot: u = P [q; v; cw_i; ca4_i]
        x = np.zeros(4 * nv)
        xz = x[2 * nv:]
        z = np.ascontiguousarray(np.hstack([rd + self._at_q(r) @ lam.T,
                                            4.0 * (rdd + rd @ lam.T)]))
        one, nil = np.eye(nv), np.zeros((nv, nv))
        rows = [np.hstack([-lam, one, one, nil]), np.hstack([nil, -4.0 * lam, nil, one]),
                np.hstack([lam, one, -one, nil])]
        rows.append(-K_D @ rows[2] + arm4 @ rows[1] + np.hstack([nil, D, nil, nil]))
        Pdot, sdot = np.ascontiguousarray(np.vstack(rows)).dot, s.dot
        Adot = np.hstack([np.eye(p), -hG16]).dot

        def law(i, q, v):
            xz[...] = z[i]
            Pdot(x, out=u)
            Y4 = reg(m4, d4, q, vw, a4)
            Y4 -= reg(mz, dz, q, s, zero)
            nxt = log[i + 1]
            f = Y4.dot(thf if payload else th)
            f += lin
            sdot(Y4[:, cols] if payload else Y4, out=ys)
            Adot(buf, out=nxt)
            if i % period == 0:
                out, changed = project_physical(4.0 * nxt, radius, G, inset=inset,
                                                active=warm, near=near)
                if changed:
                    nxt[:] = 0.25 * out
                active[i] = changed
            th[...] = nxt
            if payload:
                np.add(known4, Tdot(nxt), out=thf_c)
            return f

        kernel = self._state_kernel(x, law, r, None if fold else self._losses)
        # once, after the run: the estimate's columns x 4 in place
        kernel.extras = lambda m: {"theta_hat": np.multiply(log[:m], 4.0, out=log[:m]),
                                   "projection_active": active[:m].copy()}
        return kernel


class AugmentedPID(AugmentedPD):
    """Augmented PD (eq. 5.1) + g - Ki z with z the integral of e, anti-windup (module doc)."""

    name = "augmented-pid"
    gain_units = "torque"
    batch = None  # no batch kernel (augmented PD's is not this law)

    def __init__(self, robot, gains: Gains, *, ki=None, integral_rate: float = 4.0,
                 dt_control: float = 1e-3, **options):
        super().__init__(robot, gains, **options)
        self.dt_control = positive(dt_control, "dt_control", "[s]")
        if ki is None:
            self.ki = positive(integral_rate, "integral_rate", "[1/s] (Ki = integral_rate Kp)",
                               "; try 4 (the default)") * np.asarray(gains.kp)
        else:
            self.ki = as_matrix("Ki [N m / (rad s)]", ki, robot.joint_names, semidefinite=True)
        self.integral_rate = float(integral_rate)

    def describe(self) -> dict:
        return {**super().describe(), "ki": self.ki.tolist(), "ki_unit": "N m/(rad s)"}
