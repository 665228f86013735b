r"""Smooth pose references r(t) in SE(3) with analytic body twist and its derivative.

r(t) = (R_r(t), p_r(t)): the rotation is an :class:`~manitrack.trajectories.attitude.
AttitudeReference` (a product of exponentials), the position a Lissajous curve in the world frame,

    p_r(t) = c + a * sin(w t + phi)      (per axis) [m].

The body twist xi_r = (v_r, w_r) (linear then angular, as ``pin.Motion``) and its derivative are
closed-form (no finite differences): with p_dot and p_ddot the curve's derivatives,

    v_r = R_r^T p_dot,    v_r_dot = R_r^T p_ddot - w_r x v_r,

and w_r, w_r_dot from the attitude reference. ``r_ddot`` is d/dt of the body-twist coordinates,
what the feedforward of Theorem 4.1 needs (docs/pose_se3.md, "Feedforward").
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from manitrack.errors import TrajectoryError
from manitrack.geometry.se3 import pose
from manitrack.trajectories.attitude import (
    AttitudeReference,
    AttitudeSample,
    _ro,
    attitude_reference,
)

#: (r, r_dot, r_ddot) as for attitude: r 4x4 (or (n, 4, 4) on a grid), r_dot = xi_r
#: [m/s, rad/s], r_ddot = d/dt xi_r (body coordinates)
PoseSample = AttitudeSample


@dataclass(frozen=True)
class PoseReference:
    """The attitude reference and a Lissajous position curve (module docstring)."""

    attitude: AttitudeReference
    center: np.ndarray = field(default_factory=lambda: np.zeros(3))  # [m]
    amplitude: np.ndarray = field(default_factory=lambda: np.zeros(3))  # [m]
    frequency: np.ndarray = field(default_factory=lambda: np.zeros(3))  # [rad/s]
    phase: np.ndarray = field(default_factory=lambda: np.zeros(3))  # [rad]

    def __post_init__(self) -> None:
        if not isinstance(self.attitude, AttitudeReference):
            raise TrajectoryError("attitude must be an AttitudeReference "
                                  "(manitrack.trajectories.attitude.attitude_reference)")
        for name in ("center", "amplitude", "frequency", "phase"):
            v = np.broadcast_to(np.asarray(getattr(self, name), dtype=float), (3,))
            if not np.all(np.isfinite(v)):
                raise TrajectoryError(f"{name} must be 3 finite numbers, got {v}")
            object.__setattr__(self, name, _ro(v))

    def sample(self, t) -> PoseSample:
        """r(t), xi_r(t), xi_r_dot(t) at a time or on a grid of times [s]."""
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        if not np.all(np.isfinite(tt)):
            raise TrajectoryError("sample times must be finite")
        R, w, wd = self.attitude.sample(tt)
        ph = self.frequency * tt[:, None] + self.phase  # p_r = c + a sin(ph), per axis
        pd = self.amplitude * self.frequency * np.cos(ph)
        pdd = -self.amplitude * self.frequency**2 * np.sin(ph)
        v = np.einsum("nji,nj->ni", R, pd)
        vd = np.einsum("nji,nj->ni", R, pdd) - np.cross(w, v)
        out = PoseSample(pose(R, self.center + self.amplitude * np.sin(ph)),
                         np.concatenate([v, w], axis=1), np.concatenate([vd, wd], axis=1))
        return PoseSample(*(x[0] for x in out)) if np.ndim(t) == 0 else out


#: name -> centre [m], amplitudes [m], frequencies [rad/s] at speed 1 and phases [rad] of p_r
_NAMED = {"rest": ([0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]),
          "spin": ([0, 0, 0], [0.3, 0.3, 0], [0.5, 0.5, 0], [np.pi / 2, 0, 0]),
          "tumble": ([0, 0, 0.5], [0.4, 0.3, 0.2], [0.6, 0.9, 1.3], [0, 0.8, 1.7])}


def pose_reference(name: str, speed: float = 1.0) -> PoseReference:
    """Named references: 'rest' (constant pose), 'spin' (a constant-rate spin about a tilted axis
    on a circle of radius 0.3 m in the horizontal plane), 'tumble' (the attitude tumble on a
    Lissajous curve of amplitude 0.2 to 0.4 m). ``speed`` scales every frequency and rate."""
    att = attitude_reference(name, speed)  # validates name and speed
    centre, amplitude, frequency, phase = _NAMED[name]
    return PoseReference(att, centre, amplitude, speed * np.asarray(frequency, float), phase)
