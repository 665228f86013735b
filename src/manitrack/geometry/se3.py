r"""SE(3): error functions and transport maps for a rigid body's pose (Sections 3, 4, 6 again).

* q = ``T_world_body`` (4x4), rotation R, position p [m]; a tangent vector is its body twist
  xi = (v, w), **linear then angular** as ``pin.Motion`` (qdot = q hat(xi), v = R^T p_dot);
  wrenches are body-frame (force, torque) [N, N m]. The natural metric (A1) is the dot product
  of body twists; grad phi(q, r) is in body coordinates at q.
* e = r^-1 q, R_e = R_r^T R, p_e = R_r^T (p - p_r). A transport is stored by its body matrix
  A(q, r): edot = xi - A xi_r.

No inner product on se(3) is Ad-invariant, so tau_R breaks (A5); Lemma 1 uses only

    A^T grad phi(q, r) = -grad phi(r, q)                                        (A5.A6)

which :func:`compatibility` checks (derivations and tables: docs/pose_se3.md):

=============  ======================  ========================  =========================
transport      A(q, r)                 trace (a) accepted        log (b) accepted
=============  ======================  ========================  =========================
tau_L          I_6                     no                        no
tau_R          Ad_{e^-1}               scalar Kp_pos             yes
tau_L x id     diag(R_e^T, I_3)        scalar Kp_rot             K = diag(k_v I, k_w I)
tau_R x id     diag(R_e^T, R_e^T)      yes                       no
=============  ======================  ========================  =========================
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from manitrack.errors import ConfigurationError, GainError
from manitrack.geometry.base import ConfigurationSpace, ErrorFunction, TransportMap
from manitrack.geometry.so3 import _check_pd, _describe_gain, _is_scalar, angle, check_rotation, vee

__all__ = ["SE3", "TRANSPORTS", "LogError", "TauL", "TauLxId", "TauR", "TauRxId", "TraceError",
           "ad", "check_pose", "compatibility", "exp", "inverse", "log", "pose", "position_error",
           "rotation_error"]


# ---------------------------------------------------------------- basic maps (Pinocchio)


def pose(R: np.ndarray, p: np.ndarray = (0.0, 0.0, 0.0)) -> np.ndarray:
    """The 4x4 homogeneous matrix of rotation R and position p [m] (default: the origin), or
    one per row of R (..., 3, 3) and p (..., 3)."""
    R = np.asarray(R, dtype=float)
    T = np.zeros(R.shape[:-2] + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = p
    T[..., 3, 3] = 1.0
    return T


def exp(xi: np.ndarray) -> np.ndarray:
    """exp(hat(xi)) as a 4x4 matrix, xi = (v, w) (``pin.exp6``)."""
    return pin.exp6(np.asarray(xi, dtype=float)).homogeneous


def log(T: np.ndarray) -> np.ndarray:
    """The twist x = (v, w) with exp(hat(x)) = T and |w| <= pi (``pin.log6``)."""
    return pin.log6(np.asarray(T, dtype=float)).vector


def inverse(T: np.ndarray) -> np.ndarray:
    """T^-1 = (R^T, -R^T p), per pose of T (..., 4, 4)."""
    T = np.asarray(T, dtype=float)
    RT = np.swapaxes(T[..., :3, :3], -1, -2)
    return pose(RT, -np.einsum("...ij,...j->...i", RT, T[..., :3, 3]))


def ad(xi: np.ndarray) -> np.ndarray:
    """ad_xi (6x6): ad_xi eta = [xi, eta] = (w x v' + v x w', w x w') (``pin.Motion.action``)."""
    return pin.Motion(np.asarray(xi, dtype=float)).action


def rotation_error(q: np.ndarray, r: np.ndarray) -> float | np.ndarray:
    """Rotation angle of R_r^T R in [0, pi] [rad], per pose of q and r (..., 4, 4)."""
    q, r = np.asarray(q, dtype=float), np.asarray(r, dtype=float)
    return angle(np.einsum("...ji,...jk->...ik", r[..., :3, :3], q[..., :3, :3]))


def position_error(q: np.ndarray, r: np.ndarray) -> float | np.ndarray:
    """|p - p_r| [m], per pose of q and r (..., 4, 4)."""
    d = np.linalg.norm(np.asarray(q, dtype=float)[..., :3, 3] - np.asarray(r)[..., :3, 3], axis=-1)
    return float(d) if d.ndim == 0 else d


def check_pose(T: np.ndarray, name: str = "q", tol: float = 1e-6) -> np.ndarray:
    """Return T as a float 4x4 array, or raise ConfigurationError if it is not a rigid motion."""
    T = np.asarray(T, dtype=float)
    fix = ("build it with manitrack.geometry.se3.pose(R, p), R a rotation matrix, or with "
           "manitrack.geometry.se3.exp(twist)")
    if T.shape != (4, 4):
        raise ConfigurationError(f"{name} has shape {T.shape}; pass a 4x4 homogeneous matrix; "
                                 + fix)
    if not np.all(np.isfinite(T)):
        raise ConfigurationError(f"{name} is not finite; " + fix)
    if np.abs(T[3] - [0.0, 0.0, 0.0, 1.0]).max() > tol:
        raise ConfigurationError(f"{name}: the last row must be (0, 0, 0, 1), got {T[3]}; "
                                 + fix)
    check_rotation(T[:3, :3], f"{name}: the rotation block", tol, fix)
    return T


def _rotate_batch(r: np.ndarray, x: np.ndarray) -> np.ndarray:
    """R_r x for every row (N, 3)."""
    return np.einsum("nij,nj->ni", r[:, :3, :3], x)


class SE3(ConfigurationSpace):
    """SE(3) as the runner sees it: configurations T_world_body (4x4), body twists (v, w).

    e = log(r^-1 q) in body coordinates (linear then angular), integrate(q, dv) = q exp(dv).
    |e| mixes metres and radians (the natural metric's units); the pose command reports the
    rotation angle [rad] and the position error [m] separately. ``effort_limit`` [N, N m] per
    body axis (inf: none) is what saturation clips to.
    """

    name = "SE(3)"
    kind = "pose"
    shape = (4, 4)
    nv = 6
    dof_names = ("x", "y", "z", "rx", "ry", "rz")

    def difference_batch(self, r: np.ndarray, q: np.ndarray) -> np.ndarray:
        r, q = np.asarray(r, dtype=float), np.asarray(q, dtype=float)
        E = inverse(r) @ q
        return np.array([pin.log6(x).vector for x in E]).reshape(-1, 6)

    def integrate(self, q: np.ndarray, dv: np.ndarray) -> np.ndarray:
        return q @ exp(dv)

    def check_configuration(self, q: np.ndarray, name: str = "q") -> np.ndarray:
        return check_pose(q, name)


# ---------------------------------------------------------------- error functions


@dataclass(frozen=True)
class TraceError(ErrorFunction):
    r"""(a) phi(q, r) = tr(Kp_rot (I - R_e)) + 1/2 (p - p_r)^T Kp_pos (p - p_r).

    Section 6's trace function on the rotation plus Section 5's on the world-frame position.
    q -> q exp(s xi) moves R -> R exp(s hat(w)) and p -> p + s R v, so (body coordinates)

        grad phi = (R^T Kp_pos (p - p_r),  2 vee(Kp_rot R_e))    [N, N m].

    Defined on all of SE(3); :attr:`level_bound` is phi at the lowest other critical point (p =
    p_r, R_e a half turn about an eigenvector of Kp_rot), the basin of W_total (Appendix B).
    """

    Kp_rot: np.ndarray  # [N m / rad], 3x3 symmetric positive definite (scalar: kp I)
    Kp_pos: np.ndarray  # [N / m], 3x3 symmetric positive definite, world frame

    def __post_init__(self) -> None:
        object.__setattr__(self, "Kp_rot", _check_pd(self.Kp_rot, "Kp_rot"))
        object.__setattr__(self, "Kp_pos", _check_pd(self.Kp_pos, "Kp_pos"))

    name = "trace"

    scalar_rotation_gain = property(lambda self: _is_scalar(self.Kp_rot))
    #: True when phi depends on r^-1 q alone (a scalar Kp_pos)
    left_invariant = property(lambda self: _is_scalar(self.Kp_pos))

    @property
    def level_bound(self) -> float:
        """phi at the lowest critical point other than q = r [J]."""
        return float(2.0 * (np.trace(self.Kp_rot) - np.linalg.eigvalsh(self.Kp_rot).max()))

    def rows(self, r: np.ndarray):
        """(X, read) with grad phi(q, r[i]) = read(X[i] q, R, p, 1): X[i] q holds Kp_rot R_r^T R
        and R^T Kp_pos p_r, linear in q (the pose kernel's bilinear form)."""
        X = np.zeros((len(r), 4, 4))
        X[:, :3, :3] = self.Kp_rot @ np.swapaxes(r[:, :3, :3], 1, 2)
        X[:, 3, :3] = r[:, :3, 3] @ self.Kp_pos.T
        Kpp = np.array(self.Kp_pos)

        def read(Y, R, p, one):
            return np.concatenate([R.T @ (Kpp @ p) - one * Y[3, :3], 2.0 * one * vee(Y[:3, :3])])

        return X, read

    def bind_gradient(self, r: np.ndarray):
        """grad(i, q) = :meth:`gradient` (q, r[i]) from :meth:`rows`."""
        X, read = self.rows(r)
        return lambda i, q: read(X[i] @ q, q[:3, :3], q[:3, 3], 1.0)

    def values_at(self, q: np.ndarray, r: np.ndarray) -> np.ndarray:
        """phi(q_k, r_k) for batches of poses (N, 4, 4), vectorised (with a matrix Kp_pos phi
        weighs the world-frame position error: it is not a function of e = log(r^-1 q))."""
        Re = np.einsum("nji,njk->nik", r[:, :3, :3], q[:, :3, :3])
        dp = q[:, :3, 3] - r[:, :3, 3]
        rot = np.einsum("ij,nji->n", self.Kp_rot, np.eye(3) - Re)
        return rot + 0.5 * np.einsum("ni,ij,nj->n", dp, self.Kp_pos, dp)

    def linear_stiffness(self, r: np.ndarray) -> np.ndarray:
        """The Hessian of phi at q = r in body coordinates [6x6]:
        diag(R_r^T Kp_pos R_r, tr(Kp_rot) I - Kp_rot)."""
        H = np.zeros((6, 6))
        H[:3, :3] = r[:3, :3].T @ self.Kp_pos @ r[:3, :3]
        H[3:, 3:] = np.trace(self.Kp_rot) * np.eye(3) - self.Kp_rot
        return H

    def describe(self) -> str:
        return f"trace(rot={_describe_gain(self.Kp_rot)},pos={_describe_gain(self.Kp_pos)})"


@dataclass(frozen=True)
class LogError(ErrorFunction):
    r"""(b) phi(q, r) = 1/2 x^T K x, x = log(r^-1 q) = (x_v, x_w) in R^6 (``pin.log6``).

    e -> e exp(s xi) and d/ds log(e exp(s xi)) = Jlog6(e) xi (J_r(x)^-1), so (body coordinates)

        grad phi = Jlog6(e)^T K x     [N, N m],

    not K x (docs/pose_se3.md). Domain: rotation angle of e below pi (log smooth, q = r the only
    critical point); W_total(0) < :attr:`level_bound` = pi^2/2 lambda_min(K_ww - K_wv K_vv^-1
    K_vw), the least phi on |x_w| = pi, keeps it there.
    """

    K: np.ndarray  # 6x6 symmetric positive definite [N/m on the linear, N m/rad^2 angular]

    def __post_init__(self) -> None:
        object.__setattr__(self, "K", _check_pd(self.K, "K", 6))

    name = "log"
    left_invariant = True

    @property
    def block_scalar(self) -> bool:
        """True when K = diag(k_v I_3, k_w I_3) (the case tau_L x id is compatible with)."""
        return bool(np.allclose(self.K, np.diag(np.repeat(np.diag(self.K)[[0, 3]], 3))))

    #: largest initial rotation error accepted [rad]
    max_angle = float(np.pi)

    @property
    def level_bound(self) -> float:
        """inf of phi on the boundary of the domain (rotation angle pi) [J]."""
        K = self.K
        S = K[3:, 3:] - K[3:, :3] @ np.linalg.solve(K[:3, :3], K[:3, 3:])
        return float(0.5 * np.pi**2 * np.linalg.eigvalsh(S).min())

    def bind_gradient(self, r: np.ndarray):
        """grad(i, q) = Jlog6(E)^T K log6(E), E = r[i]^-1 q, with r^-1 computed once on the grid."""
        r_inv, K, SE3_, Jlog6, log6 = inverse(r), self.K, pin.SE3, pin.Jlog6, pin.log6

        def grad(i, q):
            E = SE3_(r_inv[i] @ q)
            return Jlog6(E).T @ (K @ log6(E).vector)

        return grad

    def values(self, e: np.ndarray) -> np.ndarray:
        """1/2 e^T K e for a batch of e = log(r^-1 q) (N, 6)."""
        return 0.5 * np.einsum("ni,ij,nj->n", e, self.K, e)

    def values_at(self, q: np.ndarray, r: np.ndarray) -> np.ndarray:
        """phi(q_k, r_k) for batches of poses (N, 4, 4)."""
        return self.values(SE3().difference_batch(r, q))

    def check_initial(self, q: np.ndarray, r: np.ndarray) -> None:
        """Raise ConfigurationError if the rotation error is at or beyond pi (log not smooth)."""
        th = rotation_error(q, r)
        if th >= self.max_angle - 1e-6:
            raise ConfigurationError(
                f"initial rotation error {np.degrees(th):.2f} deg is outside the domain of the "
                "log error function (angle < 180 deg, where log(r^-1 q) is smooth and "
                "symmetric); use a smaller initial error or --error trace")

    def linear_stiffness(self, r: np.ndarray) -> np.ndarray:
        """The Hessian of phi at q = r in body coordinates: K [6x6] (any r)."""
        return np.array(self.K)

    def describe(self) -> str:
        return f"log(K={_describe_gain(self.K)})"


# ---------------------------------------------------------------- transport maps


class _SE3Transport(TransportMap):
    """tau_(q, r) = TL_q A(q, r) TL_{r^-1}; subclasses give A and the derivative of A xi_r.

    For the kernel (controllers/pose.py): eta = A xi_r and eta_dot = eta_dot0 + G(eta) xi along
    the loop, G linear; ``bind`` gives z(i, q) = (eta, eta_dot0) on the control grid, and the
    transports linear in q (tau_L x id, tau_R x id) give it as ``rows``: z = read(X[i] q).
    """

    def matrix(self, q: np.ndarray, r: np.ndarray) -> np.ndarray:
        """A(q, r), 6x6 (module docstring), from :meth:`matrix_e` (E = r^-1 q)."""
        return self.matrix_e(inverse(r) @ q)

    def transported(self, E, xi_r, xi_r_dot, xi):
        r"""(eta, eta_dot): eta = A xi_r and its time derivative along the loop (E = r^-1 q, xi
        the body twist of q), for M^-1 f_FF = eta_dot + nabla_xi eta: :meth:`bind` on the
        one-sample grid r = I, q = E (docs/geometry-notes.md)."""
        one = (np.eye(4)[None], np.asarray(xi_r, float)[None], np.asarray(xi_r_dot, float)[None])
        z = self.bind(*one)(0, np.asarray(E, dtype=float))
        return z[:6], z[6:] + self.G(z[:6]) @ xi

    rows = None  # (r, r_dot, r_ddot) -> (X (n, k, 4), read) for the transports linear in q

    def bind(self, r, r_dot, r_ddot):
        """z(i, q) = (eta, eta_dot0) (12,) on the grid, from :attr:`rows`."""
        X, read = self.rows(r, r_dot, r_ddot)
        return lambda i, q: read(X[i] @ q)


class TauL(_SE3Transport):
    r"""tau_L = TL_{q r^-1}: A = I, edot = xi - xi_r; eta_dot = xi_r_dot (compatible with neither
    error function: refused by :func:`compatibility`)."""

    name = "tau_L"

    def matrix_e(self, E):
        return np.eye(6)

    def transported(self, E, xi_r, xi_r_dot, xi):
        return xi_r, xi_r_dot


class TauR(_SE3Transport):
    r"""tau_R = TR_{r^-1 q}: A = Ad_{e^-1}, edot = e^-1 e_dot (the "second order property").

    With eta = Ad_{e^-1} xi_r: eta_dot = Ad_{e^-1} xi_r_dot + [eta, xi] (as on SO(3)), so
    G(eta) = ad_eta. Breaks (A5) on SE(3); satisfies (A5.A6) for every left-invariant error
    function.
    """

    name = "tau_R"
    G = staticmethod(ad)

    def matrix_e(self, E):
        return pin.SE3(E).actionInverse

    def bind(self, r, r_dot, r_ddot):
        """Ad_{e^-1} = Ad_{q^-1} Ad_r, with the reference's world twists Ad_r xi_r and
        Ad_r xi_r_dot computed once on the grid (not linear in q: no rows). With the log error
        function the controller shares e = r^-1 q instead."""
        def world(x):  # Ad_r x = (R x_v + p x R x_w, R x_w) per row
            w = _rotate_batch(r, x[:, 3:])
            return np.concatenate([_rotate_batch(r, x[:, :3]) + np.cross(r[:, :3, 3], w), w], 1)

        S = np.ascontiguousarray(np.stack([world(r_dot), world(r_ddot)], axis=1))  # (n, 2, 6)
        SE3_ = pin.SE3
        return lambda i, q: (S[i] @ SE3_(q).actionInverse.T).ravel()


class TauLxId(_SE3Transport):
    r"""tau_L on the rotation, the identity of R^3 (world frame) on the position.

    A = diag(R_e^T, I): eta = (R_e^T v_r, w_r), eta_dot = (R_e^T v_r_dot - (w - R_e^T w_r) x
    R_e^T v_r, w_r_dot). An isometry; compatible with the trace error with a scalar Kp_rot.
    """

    name = "tau_LxId"
    _turn_w = False  # tau_R x id turns the angular block by R_e^T as well

    def matrix_e(self, E):
        A = np.eye(6)
        A[:3, :3] = E[:3, :3].T
        if self._turn_w:
            A[3:, 3:] = E[:3, :3].T
        return A

    def G(self, eta):
        out = np.zeros((6, 6))
        out[:3, 3:] = pin.skew(eta[:3])
        if self._turn_w:
            out[3:, 3:] = pin.skew(eta[3:])
        return out

    def rows(self, r, r_dot, r_ddot):
        """Rows (x, 0) give R^T x: x = a = R_r v_r (eta_v), c + b x a (eta_dot0_v, with
        c = R_r v_r_dot, b = R_r w_r: (R^T b) x (R^T a) = R^T (b x a)) and, for tau_R x id,
        b (eta_w) and R_r w_r_dot; for tau_L x id rows (0, 0, 0, w) give the constants w_r
        and w_r_dot. G(eta) = [[0, hat(eta_v)], [0, 0 or hat(eta_w)]]."""
        a, b = _rotate_batch(r, r_dot[:, :3]), _rotate_batch(r, r_dot[:, 3:])
        c = _rotate_batch(r, r_ddot[:, :3]) + np.cross(b, a)
        if self._turn_w:
            X = np.zeros((len(r), 4, 4))
            X[:, 0, :3], X[:, 1, :3], X[:, 2, :3] = a, b, c
            X[:, 3, :3] = _rotate_batch(r, r_ddot[:, 3:])
            return X, lambda Y: Y[:, :3].ravel()
        X = np.zeros((len(r), 8, 4))
        X[:, 0, :3], X[:, 1, :3] = a, c
        X[:, 2:5, 3], X[:, 5:, 3] = r_dot[:, 3:], r_ddot[:, 3:]
        return X, lambda Y: np.concatenate([Y[0, :3], Y[2:5, 3], Y[1, :3], Y[5:, 3]])


class TauRxId(TauLxId):
    r"""tau_R on the rotation, the identity of R^3 (world frame) on the position.

    A = diag(R_e^T, R_e^T): eta = R_e^T xi_r blockwise, eta_dot = R_e^T xi_r_dot -
    hat(w - eta_w) eta blockwise (angular part: R_e^T w_r_dot - w x eta_w). An isometry;
    compatible with the trace error for any gains.
    """

    name = "tau_RxId"
    _turn_w = True


#: CLI name -> transport class
TRANSPORTS: dict[str, type[_SE3Transport]] = {"L": TauL, "R": TauR, "LxId": TauLxId,
                                              "RxId": TauRxId}


# ---------------------------------------------------------------- compatibility


#: (error, transport) -> (refused when, why and the fix) for the pairs that break (A5.A6): the
#: module docstring's table, each entry derived in docs/pose_se3.md ("Why each pair is or is not
#: compatible") and checked numerically in tests/test_se3.py
_REFUSED = {
    ("trace", "tau_L"): (lambda e: True, "tau_L is not compatible with the trace error function: "
                         "(A6) fails, since the position error p - p_r is a world-frame vector and "
                         "tau_L compares body frames; use --transport RxId (any gains), LxId "
                         "(scalar rotation gain) or R (scalar position gain)"),
    ("trace", "tau_R"): (lambda e: not e.left_invariant, "tau_R needs an error function of "
                         "r^-1 q alone (Lemma 1): a matrix Kp_pos makes the trace error depend on "
                         "the world frame; use a scalar position gain or --transport RxId"),
    ("trace", "tau_LxId"): (lambda e: not e.scalar_rotation_gain, "tau_L x id is not compatible "
                            "with a matrix Kp_rot: (A6) on the rotation requires Kp_rot = kp I "
                            "(Section 6); use --transport RxId with a matrix rotation gain"),
    ("log", "tau_L"): (lambda e: True, "tau_L is not compatible with the log error function: (A6) "
                       "requires ad_x^T K x = 0 (x = log(r^-1 q)), which fails unless the "
                       "translation error is parallel to the rotation axis; use --transport R"),
    ("log", "tau_LxId"): (lambda e: not e.block_scalar, "tau_L x id is compatible with the log "
                          "error function only for K = diag(k_lin I, k_ang I) ((A6) on the "
                          "position block); pass two gains 'k_lin,k_ang' or use --transport R"),
    ("log", "tau_RxId"): (lambda e: True, "tau_RxId is not compatible with the log error function: "
                          "(A6) fails (the rotation block of grad phi is not along the rotation "
                          "axis when there is a position error); use --transport R or LxId"),
}


def compatibility(error: ErrorFunction, transport: TransportMap) -> str | None:
    """None if (error, transport) satisfies (A5.A6) (module docstring), else why not and the fix;
    an error function or a transport map not from this module is refused (GainError)."""
    if not isinstance(error, (TraceError, LogError)):
        raise GainError("error must be a TraceError or a LogError from manitrack.geometry.se3")
    if not isinstance(transport, _SE3Transport):
        raise GainError("transport must be TauL(), TauR(), TauLxId() or TauRxId() from "
                        "manitrack.geometry.se3")
    refused, why = _REFUSED.get((error.name, transport.name), (lambda e: False, None))
    return why if refused(error) else None
