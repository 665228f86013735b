r"""S^2: the error function, geodesic versor and transport map of Section 7 of the paper.

A point is a unit vector q in R^3; a tangent vector at q is a vector of R^3 orthogonal to q, and
the metric is the dot product (Section 7).

With the geodesic versor V_(q,r) pointing from q toward r,

    grad phi(q, r) = -dist(q, r) V_(q,r)

(Section 7 and Appendix A print +; Lemma 2's law f_PD = +kp dist V - Kd edot is right: the
derivation is in docs/attitude_and_pointing.md, item 3; finite differences in tests/test_s2.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from manitrack.errors import ConfigurationError, GainError, positive
from manitrack.geometry.base import ConfigurationSpace, ErrorFunction, TransportMap
from manitrack.geometry.so3 import exp as so3_exp

__all__ = ["ANTIPODAL_TOL", "HalfSquaredDistance", "S2", "SphereTransport", "check_point",
           "check_tangent", "dist", "geodesic_versor"]

#: points with dist(q, r) > pi - ANTIPODAL_TOL are treated as antipodal [rad]
ANTIPODAL_TOL = 1e-6


def check_point(q: np.ndarray, name: str = "q", tol: float = 1e-6) -> np.ndarray:
    """Return q as a float 3-vector, or raise ConfigurationError if it is not a unit vector."""
    q = np.asarray(q, dtype=float)
    if q.shape != (3,) or not np.all(np.isfinite(q)):
        raise ConfigurationError(f"{name} must be a finite 3-vector on the unit sphere, got {q!r}")
    n = float(np.linalg.norm(q))
    if abs(n - 1.0) > tol:
        raise ConfigurationError(f"{name} has norm {n:.6g}, not 1; pass {name} / |{name}|")
    return q


def check_tangent(q: np.ndarray, v: np.ndarray, name: str = "v", tol: float = 1e-6) -> np.ndarray:
    """Return v as a float 3-vector orthogonal to q, or raise ConfigurationError."""
    v = np.asarray(v, dtype=float)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ConfigurationError(f"{name} must be a finite 3-vector, got {v!r}")
    if abs(float(q @ v)) > tol * max(1.0, float(np.linalg.norm(v))):
        raise ConfigurationError(
            f"{name} is not tangent to the sphere at q (q . {name} = {float(q @ v):.3g}); "
            f"remove its normal part: {name} - (q . {name}) q"
        )
    return v


def dist(q: np.ndarray, r: np.ndarray) -> float:
    """Great-circle distance [rad] = atan2(|q x r|, q . r), accurate near 0 and near pi."""
    return float(np.arctan2(np.linalg.norm(np.cross(q, r)), float(q @ r)))


def geodesic_versor(q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """V_(q,r) = [vers([q, r]), q] = (r - (q.r) q)/|q x r|: unit, at q, pointing toward r.

    Undefined for q = r and q = -r: raises ConfigurationError there.
    """
    w = r - float(q @ r) * q
    n = float(np.linalg.norm(w))
    if n < 1e-12:
        raise ConfigurationError(
            "the geodesic versor is undefined for q = r or q = -r (Section 7); "
            "move q off the line through r"
        )
    return w / n


@dataclass(frozen=True)
class HalfSquaredDistance(ErrorFunction):
    r"""phi(q, r) = kp/2 dist(q, r)^2 (Section 7; kp = 1 in the paper, which scales f_PD).

    grad phi(q, r) = -kp dist(q, r) V_(q,r) = -kp (d / sin d)(r - (q . r) q) (see the module
    docstring for the sign). d/sin d is finite at d = 0, so the gradient is smooth at q = r;
    it is undefined at q = -r.
    """

    kp: float = 1.0  # [N / rad] for the unit point mass

    def __post_init__(self) -> None:
        positive(self.kp, "kp", "(Lemma 2)", error=GainError, must="finite and > 0")

    def value(self, q: np.ndarray, r: np.ndarray) -> float:
        return float(0.5 * self.kp * dist(q, r) ** 2)

    def gradient(self, q: np.ndarray, r: np.ndarray) -> np.ndarray:
        d = dist(q, r)
        if d > np.pi - ANTIPODAL_TOL:
            raise ConfigurationError(
                "grad phi is undefined at antipodal points q = -r (Section 7); start from "
                "q(0) != -r(0)"
            )
        return -self.kp / float(np.sinc(d / np.pi)) * (r - float(q @ r) * q)  # d / sin d

    def values(self, e: np.ndarray) -> np.ndarray:
        """kp/2 |e|^2 per row, e = log_r(q) (|e| = dist(q, r))."""
        return 0.5 * self.kp * np.einsum("ni,ni->n", e, e)


def _rotation_vector(q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """w = (d / sin d) r x q per row, d = dist(q, r) (atan2: accurate near 0 and near the
    antipode; d / sin d -> 1 at q = r): exp(hat(w)) is the rotation by d about r x q, taking r
    to q, and log_r(q) = w x r, grad phi(q, r) = kp w x q (module docstring)."""
    a = np.cross(r, q)
    s = np.linalg.norm(a, axis=-1)
    d = np.arctan2(s, np.einsum("...i,...i->...", q, r))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(s > 0, d / s, 1.0)[..., None] * a


class SphereTransport(TransportMap):
    r"""tau_(q,r): the rotation about [q, r] taking r to q (Section 7).

        tau = I + ([r, q] x) + (1 - cos d)/sin(d)^2 ([q, r] x)^2,

    evaluated as exp(hat(w)), the rotation by d about [r, q] (:func:`_rotation_vector`).

    It is undefined at q = -r. (A5) holds because tau is a rotation; (A6) because it rotates the
    great circle through r and q along itself.
    """

    name = "tau"

    def matrix(self, q: np.ndarray, r: np.ndarray) -> np.ndarray:
        if 1.0 + float(q @ r) < 0.5 * ANTIPODAL_TOL**2:
            raise ConfigurationError(
                "the transport map is undefined at antipodal points q = -r (Section 7); "
                "start from q(0) != -r(0)"
            )
        return so3_exp(_rotation_vector(q, r))

    def velocity_error_batch(self, q, qdot, r, r_dot):
        tau = so3_exp(_rotation_vector(np.asarray(q, dtype=float), r))  # (N, 3, 3)
        return np.asarray(qdot, dtype=float) - np.einsum("nij,nj->ni", tau, r_dot)

    def omega_dot_q(
        self, q: np.ndarray, qdot: np.ndarray, r: np.ndarray, r_dot: np.ndarray
    ) -> float:
        r"""<<omega, q>>, where d/dt tau = (omega x) tau (Section 7, from Bullo et al. 1995):

            <<omega, q>> = <<-tan(d/2) V - q, [qdot, r] + [q, r_dot]>>,

        the opposite sign of the V term to the paper's (derivation: docs/attitude_and_pointing.md,
        item 4; finite differences of tau in tests/test_s2.py). At d = 0 tan(d/2) V -> 0.
        """
        w = r - float(q @ r) * q  # sin(d) V
        # tan(d/2) / sin(d) = 1 / (1 + cos d)
        tV = w / (1.0 + float(q @ r))
        return float((-tV - q) @ (np.cross(qdot, r) + np.cross(q, r_dot)))


class S2(ConfigurationSpace):
    """The unit sphere: configurations are unit 3-vectors, velocities are tangent 3-vectors.

    e = log_r(q) = dist(q, r) (q - (q . r) r)/|q - (q . r) r| (tangent at r, |e| = dist),
    integrate(q, dv) = the rotation exp(q x dv) applied to q (the geodesic from q along dv).
    ``effort_limit`` [N] per component (inf: none) is what saturation clips to.
    """

    name = "S^2"
    kind = "pointing"
    shape = (3,)
    nv = 3
    dof_names = ("x", "y", "z")

    def difference_batch(self, r, q):
        return np.cross(_rotation_vector(np.asarray(q, dtype=float), r), r)

    def integrate(self, q, dv):
        return so3_exp(np.cross(q, dv)) @ q  # q x dv: dv's normal part drops out

    def project_velocity(self, q, v):
        return v - float(q @ v) * q

    def check_configuration(self, q, name="q"):
        return check_point(q, name)
