r"""Smooth attitude references r(t) in SO(3) with analytic body angular velocity and acceleration.

A reference is a product of exponentials about fixed unit axes,

    r(t) = R0 exp(alpha_1(t) a_1) ... exp(alpha_m(t) a_m),
    alpha_i(t) = A_i sin(w_i t + p_i) + c_i t,

whose body velocity omega_r = r^T r_dot and acceleration omega_r_dot are computed in closed form
(no finite differences): with C_i = exp(alpha_{i+1} a_{i+1}) ... exp(alpha_m a_m) and
Omega_i = sum_{j > i} C_j^T alpha_j_dot a_j the body velocity of C_i,

    omega_r     = sum_i C_i^T alpha_i_dot a_i,
    omega_r_dot = sum_i C_i^T alpha_i_ddot a_i - Omega_i x (C_i^T alpha_i_dot a_i).

With the natural (bi-invariant) metric of Section 6, nabla_{r_dot} r_dot = TL_r omega_r_dot, since
the bi-invariant connection on left-invariant fields is 1/2 [xi, eta] and [omega_r, omega_r] = 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from manitrack.arrays import readonly as _ro  # also trajectories/pose's
from manitrack.errors import TrajectoryError, positive
from manitrack.geometry.so3 import check_rotation, exp


class AttitudeSample(NamedTuple):
    """r = R_world_ref, r_dot = omega_r [rad/s] and r_ddot = omega_r_dot [rad/s^2] (body
    coordinates), at one time or stacked over a time grid (leading axis)."""

    r: np.ndarray
    r_dot: np.ndarray
    r_ddot: np.ndarray


@dataclass(frozen=True)
class AttitudeReference:
    """r(t) = R0 prod_i exp(alpha_i(t) a_i), alpha_i = A_i sin(w_i t + p_i) + c_i t."""

    axes: np.ndarray  # (m, 3) unit axes, body frame of the preceding factor
    amplitude: np.ndarray  # (m,) [rad]
    frequency: np.ndarray  # (m,) [rad/s]
    phase: np.ndarray  # (m,) [rad]
    rate: np.ndarray  # (m,) [rad/s]
    R0: np.ndarray = field(default_factory=lambda: np.eye(3))

    def __post_init__(self) -> None:
        axes = np.atleast_2d(np.asarray(self.axes, dtype=float))
        m = len(axes)
        if axes.shape != (m, 3) or m == 0:
            raise TrajectoryError(f"axes must have shape (m, 3), got {axes.shape}")
        n = np.linalg.norm(axes, axis=1)
        if np.any(n < 1e-12):
            raise TrajectoryError("every axis must be non-zero; pass unit vectors")
        object.__setattr__(self, "axes", _ro(axes / n[:, None]))
        for name in ("amplitude", "frequency", "phase", "rate"):
            v = np.broadcast_to(np.asarray(getattr(self, name), dtype=float), (m,))
            if not np.all(np.isfinite(v)):
                raise TrajectoryError(f"{name} must be finite, got {v}")
            object.__setattr__(self, name, _ro(v))
        object.__setattr__(self, "R0", _ro(check_rotation(self.R0, "R0")))

    def sample(self, t) -> AttitudeSample:
        """r(t), omega_r(t), omega_r_dot(t) (module docstring); ``t`` a time or a 1-D grid [s],
        evaluated vectorised over the grid."""
        t = np.asarray(t, dtype=float)
        ts = np.atleast_1d(t)[:, None]
        ph = self.frequency * ts + self.phase
        al = self.amplitude * np.sin(ph) + self.rate * ts
        ad = self.amplitude * self.frequency * np.cos(ph) + self.rate
        add = -self.amplitude * self.frequency**2 * np.sin(ph)
        n = len(ts)
        C = np.broadcast_to(np.eye(3), (n, 3, 3))  # product of the factors to the right of i
        Om = np.zeros((n, 3))  # body velocity of C
        w = np.zeros((n, 3))
        wd = np.zeros((n, 3))
        for i in range(len(self.axes) - 1, -1, -1):
            u = np.einsum("nji,j->ni", C, self.axes[i])  # C^T a_i
            w += ad[:, i, None] * u
            wd += add[:, i, None] * u - ad[:, i, None] * np.cross(Om, u)
            # C <- exp(alpha_i a_i) C ; the body velocity of E C is C^T (alpha_i_dot a_i) + Om
            Om = ad[:, i, None] * u + Om
            C = exp(al[:, i, None] * self.axes[i]) @ C
        out = AttitudeSample(self.R0 @ C, w, wd)
        return AttitudeSample(*(x[0] for x in out)) if t.ndim == 0 else out


#: name -> axes, amplitudes [rad], frequencies [rad/s] and rates [rad/s] at speed 1, phases [rad]
_NAMED = {
    "rest": ([[0, 0, 1]], [0], [0], [0], [0]),
    "spin": ([[0.3, -0.2, 1.0]], [0], [0], [0], [0.8]),
    "tumble": ([[0, 0, 1], [0, 1, 0], [1, 0, 0]], [0.8, 0.6, 1.0], [0.7, 1.1, 0.5],
               [0.0, 0.4, 1.3], [0.3, 0.0, 0.0]),
}


def attitude_reference(name: str, speed: float = 1.0) -> AttitudeReference:
    """Named references: 'rest' (constant), 'spin' (constant rate about a tilted axis),
    'tumble' (three sinusoidal exponentials, a generic manoeuvre). ``speed`` scales the
    frequencies and rates."""
    positive(speed, "speed (--speed)", error=TrajectoryError, must="a finite number >= 0",
             zero=True)
    if name not in _NAMED:
        raise TrajectoryError(f"unknown attitude reference {name!r}; choose 'rest', 'spin' or "
                              "'tumble'")
    axes, amplitude, frequency, phase, rate = _NAMED[name]
    return AttitudeReference(axes=axes, amplitude=amplitude, phase=phase,
                             frequency=speed * np.asarray(frequency, float),
                             rate=speed * np.asarray(rate, float))
