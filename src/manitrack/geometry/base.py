r"""The two design ingredients of the paper (Section 3), for any configuration manifold Q.

* An :class:`ErrorFunction` phi(q, r) on Q x Q: symmetric, positive definite, phi(q, q) = 0.
  Its gradient with respect to the first argument, grad phi(q, r) in T_q Q, is the proportional
  action of Theorem 4.1: f_PD = -grad phi(q, r) - Kd edot.
* A :class:`TransportMap` tau_(q, r): T_r Q -> T_q Q, compatible with the metric (A5),
  <<X, Y>>_r = <<tau X, tau Y>>_q, and with the error function (A6),
  tau_(q, r) grad phi(r, q) = -grad phi(q, r). It defines the velocity error
  edot = qdot - tau_(q, r) r_dot (Lemma 1: d/dt phi = <<grad phi, edot>>).

Tangent vectors are numpy arrays in each manifold's representation (R^n: Pinocchio's tangent
coordinates; SO(3), SE(3): body coordinates; S^2: vectors of R^3 orthogonal to the point). The
feedforward of Theorem 4.1 depends on the mechanical metric: it lives in the controllers.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np


class ErrorFunction:
    """phi(q, r) >= 0 with phi(q, q) = 0, symmetric in (q, r) (Section 3.1); :meth:`values`
    evaluates it on a batch of configuration errors e = q (-) r after a run."""

    def value(self, q: np.ndarray, r: np.ndarray) -> float:
        """phi(q, r) (by default ``values_at`` on one sample)."""
        return float(self.values_at(np.asarray(q)[None], np.asarray(r)[None])[0])

    def gradient(self, q: np.ndarray, r: np.ndarray) -> np.ndarray:
        """grad phi(q, r) in T_q Q, gradient with respect to the first argument (by default the
        kernels' ``bind_gradient(r)(i, q)`` on the one-sample grid r)."""
        return self.bind_gradient(np.asarray(r, dtype=float)[None])(0, np.asarray(q, dtype=float))

    def values(self, e: np.ndarray) -> np.ndarray:
        """phi for a batch of configuration errors e (N, nv), vectorised."""
        raise NotImplementedError(f"{type(self).__name__} depends on (q, r), not on e = q (-) r "
                                  "alone: evaluate it with values_at(Q, R)")

    def check_initial(self, q: np.ndarray, r: np.ndarray) -> None:
        """Raise ConfigurationError if (q, r) is outside the domain (by default: none)."""


class TransportMap:
    """tau_(q, r): T_r Q -> T_q Q, compatible with (A5) and (A6) (Section 3.2); the rest follows
    from :meth:`matrix` (a map cheaper to apply overrides :meth:`apply`, the batch form)."""

    name = ""

    def matrix(self, q: np.ndarray, r: np.ndarray) -> np.ndarray:
        """tau_(q, r) as a matrix acting on the tangent coordinates (nv, nv)."""
        raise NotImplementedError(f"{type(self).__name__} gives no matrix")

    def apply(self, q: np.ndarray, r: np.ndarray, xi_at_r: np.ndarray) -> np.ndarray:
        """tau_(q, r) xi_at_r, a tangent vector at q."""
        return self.matrix(q, r) @ np.asarray(xi_at_r, dtype=float)

    def velocity_error(
        self, q: np.ndarray, qdot: np.ndarray, r: np.ndarray, r_dot: np.ndarray
    ) -> np.ndarray:
        """edot = qdot - tau_(q, r) r_dot (Lemma 1)."""
        return qdot - self.apply(q, r, r_dot)

    def velocity_error_batch(self, q, qdot, r, r_dot) -> np.ndarray:
        """edot for every row of (q, qdot, r, r_dot) (a loop; vectorised where a map allows it)."""
        qdot = np.asarray(qdot, dtype=float)
        return np.array([self.velocity_error(a, v, b, c) for a, v, b, c
                         in zip(q, qdot, r, r_dot, strict=True)]).reshape(qdot.shape)


class IdentityTransport(TransportMap):
    """tau_(q, r) = id (Section 5 on R^n; tau_L of Section 6 in body coordinates): edot =
    qdot - r_dot, an isometry (A5); compatible with an error function of q - r (A6)."""

    name = "identity"

    def apply(self, q: np.ndarray, r: np.ndarray, xi_at_r: np.ndarray) -> np.ndarray:
        return np.array(xi_at_r, dtype=float, copy=True)

    def velocity_error_batch(self, q, qdot, r, r_dot):
        return np.asarray(qdot, dtype=float) - r_dot


class ConfigurationSpace(ABC):
    r"""A configuration manifold Q as the runner, the metrics and the replay see it (one per case).

    ``difference_batch(R, Q)`` -> e (N, nv) is the configuration error e = q (-) r as a tangent
    vector (R^n: pinocchio.difference(r, q); SO(3): log(r^T q); S^2: log_r(q)); |e| = dist(q, r)
    is logged as ``error`` [rad]. ``name`` identifies the space (controller and plant agree on
    it), ``kind`` is the runs' metadata kind, ``shape`` that of one configuration, ``nv`` the
    dimension; ``effort_limit`` (nv,) [N m] is what ``Realism(saturate=True)`` clips to.
    """

    name: str
    kind: str
    shape: tuple[int, ...]
    nv: int
    effort_limit: np.ndarray
    dof_names: tuple[str, ...]

    def __init__(self, effort_limit: float | np.ndarray = np.inf):
        self.effort_limit = np.broadcast_to(np.asarray(effort_limit, float), (self.nv,)).copy()

    @abstractmethod
    def difference_batch(self, r: np.ndarray, q: np.ndarray) -> np.ndarray:
        """e = q (-) r for every row (N, nv)."""

    @abstractmethod
    def integrate(self, q: np.ndarray, dv: np.ndarray) -> np.ndarray:
        """The configuration reached from q along the tangent vector dv (exp map)."""

    @abstractmethod
    def check_configuration(self, q: np.ndarray, name: str = "q") -> np.ndarray:
        """q as a float array of ``shape``, or a ConfigurationError saying how to fix it."""

    def project_velocity(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The part of v tangent at q (every space but S^2 needs no projection)."""
        return v
