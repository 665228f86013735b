r"""SO(3): error functions and transport maps of Section 6 of the paper.

Conventions (all checked numerically in ``tests/test_so3.py``):

* A configuration is a rotation matrix ``R_world_body`` (3x3); a tangent vector is stored as its
  body coordinates xi in R^3 (qdot = q hat(xi)). Section 6's <<A, B>> = 1/2 tr(A B^T) gives
  <<hat(a), hat(b)>> = a . b: the natural metric is the dot product of body coordinates.
* e = r^T q is the configuration error (Section 6), theta(e) its rotation angle in [0, pi].
* grad phi(q, r) is returned in body coordinates at q. Since phi(q, r) = phi(e) and
  q -> q exp(s xi) maps e -> e exp(s xi), it equals the body gradient of phi at e.

grad theta = +TL_e log(e) / theta (Section 6 prints -TL_e log(e); only "parallel to" is used, so
its laws are unaffected: docs/attitude_and_pointing.md, item 1), hence the gradient of
1/2 k(theta)^2 is k(theta) k'(theta) log(e) / theta.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.spatial.transform import Rotation

from manitrack.arrays import as_matrix, readonly
from manitrack.errors import ConfigurationError, GainError, positive
from manitrack.geometry.base import (
    ConfigurationSpace,
    ErrorFunction,
    IdentityTransport,
    TransportMap,
)

__all__ = ["SCALINGS", "SO3", "ScaledAngleError", "TauL", "TauR", "TraceError", "angle",
           "check_rotation", "compatibility", "exp", "hat", "log", "matrix_to_quat",
           "quat_to_matrix", "right_jacobian_inv", "vee"]


# ---------------------------------------------------------------- basic maps


def _sinc(x, m=np):
    """sin(x)/x, accurate at 0: arrays with m = numpy, floats with m = math (the hot loop)."""
    if m is np:
        return np.sinc(np.asarray(x) / np.pi)
    return m.sin(x) / x if abs(x) > 1e-4 else 1.0 - x * x / 6.0


def hat(w: np.ndarray) -> np.ndarray:
    """hat(w) b = w x b (the (a x) of Section 7), a 3x3 matrix (``pin.skew``)."""
    return pin.skew(np.asarray(w, dtype=float))


def vee(A: np.ndarray) -> np.ndarray:
    """Inverse of :func:`hat` applied to skew(A) = (A - A^T)/2, A 3x3 (``pin.unSkew``)."""
    return pin.unSkew(np.asarray(A, dtype=float))


def exp(w: np.ndarray) -> np.ndarray:
    """exp(hat(w)) per row (Rodrigues' formula): ``pin.exp3`` for one vector, scipy for a batch."""
    w = np.asarray(w, dtype=float)
    return pin.exp3(w) if w.shape == (3,) else Rotation.from_rotvec(w).as_matrix()


def angle(R: np.ndarray) -> float | np.ndarray:
    """theta(R) in [0, pi], the Riemannian distance of R from I: |log(R)|, per matrix of R
    (..., 3, 3) (accurate near 0 and near pi, where arccos of the trace loses half the digits)."""
    a = np.linalg.norm(log(R), axis=-1)
    return float(a) if a.ndim == 0 else a


def log(R: np.ndarray) -> np.ndarray:
    """w with exp(hat(w)) = R and |w| = theta(R) in [0, pi] per matrix (principal logarithm;
    at exactly pi one of the two). ``pin.log3`` for one matrix, scipy for a batch: accurate near
    the identity and near pi, where vee(R) = sin(theta) n vanishes."""
    R = np.asarray(R, dtype=float)
    return pin.log3(R) if R.shape == (3, 3) else Rotation.from_matrix(R).as_rotvec()


def quat_to_matrix(quat: np.ndarray) -> np.ndarray:
    """The rotation matrix of each quaternion (..., 4), (qw, qx, qy, qz) as MuJoCo orders it,
    normalised first (``pin.Quaternion`` for one, scipy for a batch)."""
    quat = np.asarray(quat, dtype=float)
    if quat.shape == (4,):
        return pin.Quaternion(*quat).normalized().matrix()
    return Rotation.from_quat(quat, scalar_first=True).as_matrix()


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """(qw, qx, qy, qz) with qw >= 0 of each rotation matrix (..., 3, 3) (scipy's ``Rotation``)."""
    return Rotation.from_matrix(np.asarray(R, dtype=float)).as_quat(canonical=True,
                                                                     scalar_first=True)


def right_jacobian_inv(w, omega) -> tuple[float, float, float]:
    """J_r(w)^-1 omega: if R = R0 exp(hat(w(t))) has body velocity omega then w_dot = J_r^-1 omega.

    J_r^-1 = I + 1/2 W + (1/t^2 - (1 + cos t)/(2 t sin t)) W^2, t = |w| (the coefficient tends
    to 1/12), W = hat(w), on 3 floats (docs/geometry-notes.md). Valid for |w| < pi.
    """
    p, q, r = w
    x, y, z = omega
    n2 = p * p + q * q + r * r
    if n2 < 1e-8:
        c = 1.0 / 12.0 + n2 / 720.0
    else:
        n = math.sqrt(n2)
        c = 1.0 / n2 - (1.0 + math.cos(n)) / (2.0 * n * math.sin(n))
    cx, cy, cz = q * z - r * y, r * x - p * z, p * y - q * x  # w x omega
    return (x + 0.5 * cx + c * (q * cz - r * cy), y + 0.5 * cy + c * (r * cx - p * cz),
            z + 0.5 * cz + c * (p * cy - q * cx))


def check_rotation(R: np.ndarray, name: str = "q", tol: float = 1e-6,
                   fix: str = "build it with manitrack.geometry.so3.exp(axis * angle) or "
                   "re-orthonormalise it") -> np.ndarray:
    """Return R as a float 3x3 array, or raise ConfigurationError (ending in ``fix``) if it is
    not a rotation."""
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3):
        raise ConfigurationError(f"{name} has shape {R.shape}; pass a 3x3 rotation matrix")
    if not np.all(np.isfinite(R)):
        raise ConfigurationError(f"{name} is not finite; pass a 3x3 rotation matrix")
    err = float(np.linalg.norm(R.T @ R - np.eye(3)))
    if err > tol or np.linalg.det(R) < 0:
        raise ConfigurationError(
            f"{name} is not a rotation (|R^T R - I| = {err:.2e}, det = {np.linalg.det(R):.3f}); "
            + fix)
    return R


#: the components a gain's entries act on and the forms it may take: SO(3)'s axes, SE(3)'s twist
#: (linear then angular)
_GAIN_FORMS = {3: (("x", "y", "z"), "a positive scalar or a finite 3x3 matrix"),
               6: (("vx", "vy", "vz", "wx", "wy", "wz"), "a scalar, (k_lin, k_ang), 6 diagonal "
                   "entries or a finite 6x6 matrix")}


def _check_pd(K: np.ndarray | float, name: str, n: int = 3) -> np.ndarray:
    """K as a read-only symmetric positive definite n x n matrix (a scalar means K I; for SE(3),
    n = 6, also (k_lin, k_ang) or the diagonal), checked by :func:`manitrack.arrays.as_matrix`
    (which names the component at fault)."""
    K = np.asarray(K, dtype=float)
    if n == 6 and K.shape in ((2,), (6,)):  # (k_lin, k_ang) or the diagonal
        K = np.diag(np.repeat(K, 6 // K.size))
    names, forms = _GAIN_FORMS[n]
    if K.shape not in ((), (n, n)):
        raise GainError(f"{name} must be {forms}, got shape {K.shape}")
    return readonly(as_matrix(name, K, names, what="component"))


def _is_scalar(K: np.ndarray) -> bool:
    """True when the square matrix K is k I."""
    return bool(np.allclose(K, K[0, 0] * np.eye(len(K))))


def _describe_gain(K: np.ndarray) -> str:
    """'k' for k I, 'diag(a,b,c)' for a diagonal gain, else every entry '[...]'."""
    d = np.diag(K)
    if np.allclose(K, np.diag(d)):
        if np.allclose(d, d[0]):
            return f"{d[0]:g}"
        return "diag(" + ",".join(f"{x:g}" for x in d) + ")"
    return "[" + ",".join(f"{x:.3g}" for x in K.ravel()) + "]"


class _ErrorOfE(ErrorFunction):
    """An error function of e = r^T q alone (phi(q, r) = phi(e, I)), from its batch forms:
    ``values`` (of log(e)) and ``bind_gradient(r) -> grad(i, q)`` on a grid of references (the
    attitude kernel's, which :meth:`gradient` uses); grad phi in body coordinates (module
    docstring)."""

    def value(self, q: np.ndarray, r: np.ndarray) -> float:
        return float(self.values(log(np.asarray(r).T @ np.asarray(q))[None])[0])


# ---------------------------------------------------------------- error functions


@dataclass(frozen=True)
class TraceError(_ErrorOfE):
    r"""phi(q, r) = tr(Kp (I - e)), e = r^T q (Section 6).

    grad phi = TL_e (Kp e - e^T Kp), i.e. body coordinates vee(Kp e - e^T Kp) = 2 vee(skew(Kp e)).

    With Rodrigues' formula, phi = (1 - cos theta)(tr Kp - n^T Kp n) for e = exp(theta n): it is
    positive definite for symmetric positive definite Kp. Its critical points other than I are
    the rotations by pi about eigenvectors of Kp, where phi = 2 (tr Kp - lambda_i); the lowest of
    them, :attr:`level_bound` = 2 (tr Kp - lambda_max), bounds the sublevel sets of W_total in
    which the closed loop provably converges to e = I. Defined on all of SO(3).
    """

    Kp: np.ndarray  # [N m / rad], 3x3 symmetric positive definite (a scalar is kp I)

    def __post_init__(self) -> None:
        object.__setattr__(self, "Kp", _check_pd(self.Kp, "Kp"))

    #: True when Kp = kp I (the only case tau_L is compatible with, (A6))
    is_scalar = property(lambda self: _is_scalar(self.Kp))

    #: largest initial error angle accepted [rad]: the function is valid on all of SO(3)
    max_angle = float(np.pi)

    @property
    def level_bound(self) -> float:
        """phi at the lowest critical point other than I [N m]: 2 (tr Kp - lambda_max)."""
        return float(2.0 * (np.trace(self.Kp) - np.linalg.eigvalsh(self.Kp).max()))

    def bind_gradient(self, r: np.ndarray):
        """grad(i, q) = 2 vee(Kp r[i]^T q) on the grid r (N, 3, 3), Kp r^T precomputed."""
        KpRT = np.ascontiguousarray(self.Kp @ np.swapaxes(r, 1, 2))
        vee2 = np.zeros((3, 9))  # 2 vee(A) = (A21 - A12, A02 - A20, A10 - A01)
        vee2[[0, 0, 1, 1, 2, 2], [7, 5, 2, 6, 3, 1]] = [1, -1, 1, -1, 1, -1]
        return lambda i, q: vee2 @ (KpRT[i] @ q).ravel()

    def values(self, e: np.ndarray) -> np.ndarray:
        """phi = (1 - cos theta)(tr Kp - n^T Kp n) for e = log(r^T q) = theta n, per row, as
        1/2 sinc(theta/2)^2 (theta^2 tr Kp - e^T Kp e) (exact at theta = 0)."""
        th2 = np.einsum("ni,ni->n", e, e)
        quad = np.einsum("ni,ij,nj->n", e, self.Kp, e)
        return 0.5 * _sinc(0.5 * np.sqrt(th2)) ** 2 * (th2 * np.trace(self.Kp) - quad)

    def describe(self) -> str:
        return f"trace({'kp' if self.is_scalar else 'Kp'}={_describe_gain(self.Kp)})"


#: Remark 12 scalings k(x)/kp: name -> (function of x returning (k, k', k/x), angle where k' = 0
#: or k is singular [rad], literature name); the function's m is numpy (arrays) or math (floats,
#: in the control loop). The first four are the paper's list.
SCALINGS: dict[str, tuple] = {
    "exponential": (lambda x, m=np: (x, 1.0, 1.0), np.pi,
                    "k = kp x, exponential coordinates (Meyer 1971)"),
    "gibbs": (lambda x, m=np: (m.tan(0.5 * x), 0.5 / m.cos(0.5 * x) ** 2,
                               0.5 * _sinc(0.5 * x, m) / m.cos(0.5 * x)), np.pi,
              "k = kp tan(x/2), Gibbs vector (Slotine and Di Benedetto 1990)"),
    "quaternion": (lambda x, m=np: (m.sin(x), m.cos(x), _sinc(x, m)), np.pi / 2,
                   "k = kp sin(x), 'quaternion' as listed in Remark 12"),
    "vector_quaternion": (lambda x, m=np: (m.sin(2 * x), 2.0 * m.cos(2 * x), 2.0 * _sinc(2 * x, m)),
                          np.pi / 4, "k = kp sin(2x), 'vector quaternion' as listed in Remark 12"),
    "quaternion_half": (
        lambda x, m=np: (m.sin(0.5 * x), 0.5 * m.cos(0.5 * x), 0.5 * _sinc(0.5 * x, m)), np.pi,
        "k = kp sin(x/2), the usual quaternion vector-part error (|q_v| = sin(theta/2))"),
}


@dataclass(frozen=True)
class ScaledAngleError(_ErrorOfE):
    r"""phi(q, r) = 1/2 k(theta(e))^2 (Remark 12), with k = kp * scaling.

    grad phi = k(theta) k'(theta) grad theta = k k' log(e)/theta (body coordinates at e; see the
    module docstring for the sign of grad theta). k k'/theta is evaluated through k/theta, which
    is finite at theta = 0, so there is no 0/0 near the identity.

    phi is an error function only where k is increasing (k' > 0): theta < :attr:`max_angle`
    (SCALINGS; Remark 12's two quaternion entries double the usual angle, which shrinks their
    domains: docs/attitude_and_pointing.md). ``quaternion_half`` is the usual form.

    Within the domain, W_total(0) < :attr:`level_bound` = 1/2 k(max_angle)^2 keeps theta(t) in
    the domain (W_total is non-increasing, Appendix B) and the loop converges.
    """

    kp: float  # [sqrt(N m) / rad]: phi = 1/2 (kp s(theta))^2 [N m]
    scaling: str = "exponential"

    def __post_init__(self) -> None:
        if self.scaling not in SCALINGS:
            raise GainError(
                f"unknown scaling {self.scaling!r}; choose one of {sorted(SCALINGS)}"
            )
        positive(self.kp, "kp", "(Remark 12)", error=GainError, must="finite and > 0")

    is_scalar = True

    @property
    def max_angle(self) -> float:
        """Supremum of the angles where k is increasing [rad]."""
        return float(SCALINGS[self.scaling][1])

    @property
    def level_bound(self) -> float:
        """sup of phi over the domain, 1/2 k(max_angle)^2 [N m] (infinite for Gibbs)."""
        if self.scaling == "gibbs":
            return float("inf")
        k, _, _ = SCALINGS[self.scaling][0](self.max_angle)
        return float(0.5 * (self.kp * k) ** 2)

    def bind_gradient(self, r: np.ndarray):
        """grad(i, q) = k k'/theta log(r[i]^T q) on the grid r (N, 3, 3) (``pin.log3``, the
        scaling on floats)."""
        rT = np.ascontiguousarray(np.swapaxes(r, 1, 2))
        k_fn, kp, log3, sqrt = SCALINGS[self.scaling][0], self.kp, pin.log3, math.sqrt

        def grad(i, q):
            w = log3(rT[i] @ q)
            _, dk, k_over_x = k_fn(sqrt(w @ w), math)
            return (kp * kp * dk * k_over_x) * w

        return grad

    def values(self, e: np.ndarray) -> np.ndarray:
        """1/2 k(theta)^2 with theta = |e| per row."""
        k = self.kp * SCALINGS[self.scaling][0](np.linalg.norm(e, axis=1))[0]
        return 0.5 * np.asarray(k) ** 2

    def check_initial(self, q: np.ndarray, r: np.ndarray) -> None:
        """Raise ConfigurationError if theta(r^T q) is outside the domain where k' > 0."""
        th = angle(np.asarray(r).T @ np.asarray(q))
        if th >= self.max_angle:
            raise ConfigurationError(
                f"initial attitude error {np.degrees(th):.1f} deg is outside the domain of the "
                f"{self.scaling!r} scaling (theta < {np.degrees(self.max_angle):.1f} deg, where "
                "k is increasing, Remark 12); use a smaller initial error or the 'exponential', "
                "'gibbs' or trace error function"
            )

    def describe(self) -> str:
        return f"{self.scaling}(kp={self.kp:g})"


# ---------------------------------------------------------------- transport maps


class TauL(IdentityTransport):
    r"""tau_L = TL_{q r^T} (Section 6): in body coordinates, tau_L omega_r = omega_r.

    Velocity error edot = omega - omega_r. Compatible with the error function (A6) only for a
    scalar gain Kp = kp I, which :func:`compatibility` enforces.
    """

    name = "tau_L"

    def transported(self, E, xi_r, xi_r_dot, xi):
        """(eta, eta_dot) = (omega_r, omega_r_dot), for the feedforward (E = r^T q)."""
        return xi_r, xi_r_dot


class TauR(TransportMap):
    r"""tau_R = TR_{r^T q} (Section 6): in body coordinates, tau_R omega_r = Ad_{e^T} omega_r.

    Ad_g is the rotation g acting on R^3, so Ad_{e^T} omega_r = e^T omega_r. Velocity error
    edot = omega - e^T omega_r. Compatible with the trace function for any Kp (A6).
    """

    name = "tau_R"

    def matrix(self, q: np.ndarray, r: np.ndarray) -> np.ndarray:
        """e^T = q^T r."""
        return np.asarray(q).T @ np.asarray(r)

    def transported(self, E, xi_r, xi_r_dot, xi):
        """eta = e^T omega_r and eta_dot = e^T omega_r_dot + eta x omega, for the feedforward
        (E = e = r^T q, xi = omega)."""
        eta = E.T @ xi_r
        return eta, E.T @ xi_r_dot + np.cross(eta, xi)

    def velocity_error_batch(self, q, qdot, r, r_dot):
        # e^T omega_r = q^T r omega_r per row
        return np.asarray(qdot, dtype=float) - np.einsum("nji,njk,nk->ni", q, r, r_dot)


def compatibility(error: ErrorFunction, transport: TransportMap) -> str | None:
    """None if (error, transport) satisfies (A6) (Section 6), else why not and the fix; an
    error function or a transport map not from this module is refused (GainError)."""
    if not isinstance(error, (TraceError, ScaledAngleError)):
        raise GainError("error must be a TraceError or a ScaledAngleError from "
                        "manitrack.geometry.so3")
    if not isinstance(transport, (TauL, TauR)):
        raise GainError("transport must be TauL() or TauR() from manitrack.geometry.so3")
    if isinstance(transport, TauL) and not error.is_scalar:
        return ("tau_L is not compatible with a matrix gain Kp: (A6) requires "
                "Ad_g (Kp e^T - e Kp) = e^T Kp - Kp e, which g = I satisfies only for "
                "Kp = kp I (Section 6). Use TauR() with a matrix Kp, or a scalar Kp with TauL()")
    return None


class SO3(ConfigurationSpace):
    """SO(3) with configurations R_world_body (3x3) and body velocities omega (Section 6).

    e = log(r^T q) (body coordinates), |e| = theta(r^T q), integrate(q, dv) = q exp(hat(dv)).
    ``effort_limit`` [N m] per body axis (inf: none) is what saturation clips to.
    """

    name = "SO(3)"
    kind = "attitude"
    shape = (3, 3)
    nv = 3
    dof_names = ("x", "y", "z")

    def difference_batch(self, r, q):
        return log(np.swapaxes(np.asarray(r, dtype=float), -1, -2) @ q)

    def integrate(self, q, dv):
        return q @ exp(dv)

    def check_configuration(self, q, name="q"):
        return check_rotation(q, name)
