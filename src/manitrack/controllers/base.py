r"""Theorem 4.1 once: the base of every tracking law, on any configuration space.

On a configuration space Q with an error function phi(q, r), a compatible transport map
tau_(q, r) and a dissipation K_d (positive definite, (A4)), Theorem 4.1's law is

    f = -grad_1 phi(q, r) - K_d edot + f_FF,      edot = v - tau_(q, r) r_dot   (Lemma 1),

with f_FF the feedforward that makes the covariant derivative of edot along q exact (eq. 4.3:
M(q) r_ddot + C(q, qdot) r_dot on R^n, eq. 5.1), and its Lyapunov function is
W_total = phi + 1/2 <<edot, edot>> (Appendix B). A law gives its ingredients (``space``,
``error_function``, ``transport``, :meth:`dissipation`, :meth:`feedforward`,
:meth:`metric_batch`) and its fast kernel ``bind(r, r_dot, r_ddot) -> kernel(i, q, v)`` (what
:func:`manitrack.simulate` runs, held equal to :meth:`torque` by the tests); the base writes
the rest once.
"""

from __future__ import annotations

import numpy as np


class TrackingLaw:
    """f = -grad_1 phi - K_d edot + f_FF over the law's space (module docstring)."""

    #: whether f_FF is applied (False: the PD part alone)
    feedforward_on: bool = True

    def velocity_error(self, q, v, r, r_dot) -> np.ndarray:
        """edot = v - tau_(q, r) r_dot (Lemma 1), in the space's velocity coordinates."""
        return np.asarray(v, dtype=float) - self.transport.apply(q, r, r_dot)

    def phi(self, q, r) -> float:
        return float(self.error_function.value(q, r))

    def dissipation(self, q, edot) -> np.ndarray:
        """K_d edot."""
        return self.Kd @ edot

    def feedforward(self, q, v, r, r_dot, r_ddot) -> np.ndarray:
        """f_FF at (q, v) for the reference (r, r_dot, r_ddot)."""
        raise NotImplementedError

    def pd(self, q, v, r, r_dot) -> np.ndarray:
        """f_PD = -grad_1 phi(q, r) - K_d edot, for one sample."""
        return (-self.error_function.gradient(q, r)
                - self.dissipation(q, self.velocity_error(q, v, r, r_dot)))

    def torque(self, q, v, r, r_dot, r_ddot) -> np.ndarray:
        """The law for one sample: f_PD (+ f_FF)."""
        f = self.pd(q, v, r, r_dot)
        return f + self.feedforward(q, v, r, r_dot, r_ddot) if self.feedforward_on else f

    def bind(self, r: np.ndarray, r_dot: np.ndarray, r_ddot: np.ndarray):
        """The fast kernel ``kernel(i, q, v) -> torque`` for the reference sampled on the control
        grid, reference-only terms precomputed once, vectorised over the grid."""
        raise NotImplementedError

    def __call__(self, t: float, q, v, ref) -> np.ndarray:
        """The law at time t for a reference sample ``ref`` = (r, r_dot, r_ddot)."""
        return self.torque(q, v, *ref)

    def metric_batch(self, qs: np.ndarray) -> np.ndarray:
        """The metric of W_total at each configuration (N, nv, nv), or one (nv, nv) matrix
        when it is the same everywhere (left-invariant, or after a feedback transformation)."""
        raise NotImplementedError

    def kinetic_batch(self, qs: np.ndarray, edot: np.ndarray) -> np.ndarray:
        """<<edot_k, edot_k>> at each sample (N,): twice W_total's kinetic part."""
        G = np.asarray(self.metric_batch(qs))
        return (np.einsum("ni,ni->n", edot @ G, edot) if G.ndim == 2
                else np.einsum("ni,nij,nj->n", edot, G, edot))

    def lyapunov(self, q, v, r, r_dot) -> float:
        """W_total = phi(q, r) + 1/2 <<edot, edot>> (Appendix B), with this law's metric."""
        edot = self.velocity_error(q, v, r, r_dot)
        return self.phi(q, r) + 0.5 * float(self.kinetic_batch(np.asarray(q)[None], edot[None])[0])
