r"""Joint-space reference trajectories r(t), r_dot(t), r_ddot(t) for a robot arm.

A trajectory is defined in joint *angle* coordinates (one coordinate per degree of freedom, ``nv``
of them: the angle of a revolute or continuous joint [rad], the displacement of a prismatic one
[m]) and turned into Pinocchio configurations (``nq`` coordinates) by
:func:`angles_to_configurations`, so robots with continuous joints (a (cos, sin) pair per joint)
work unchanged. Velocities and accelerations are in the velocity coordinates (``nv``), for which
the angle rate *is* the tangent vector, so

    r(t) = from_angles(theta(t)),   r_dot(t) = theta_dot(t),   r_ddot(t) = theta_ddot(t).

Every trajectory is analytic: r, r_dot and r_ddot come from closed-form expressions, evaluated on a
whole time grid at once (no loop over samples). The reference is what the tracking laws of the
paper consume (the curve t -> r(t) of Section 3, and r_dot, r_ddot for the feedforward of
eq. 5.1).

Kinds:

* :class:`Quintic`: rest-to-rest quintic between two configurations.
* :class:`WaypointSpline`: a C2 piecewise quintic through waypoints, at rest at both ends.
* :class:`Sinusoid`: offset + amplitude sin(2 pi f t + phase), per joint.
* :class:`FourierSeries`: the finite Fourier series of identification practice (Swevers et al.).

Quintic and spline hold their end points before their start and after their end; the periodic
ones are defined for all t. :func:`check_limits` checks a sampled reference against the robot's
position, velocity and effort limits; :func:`make_reference` builds one of the kinds with
defaults that stay inside the limits of the UR5 and the Panda.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from manitrack.arrays import readonly as _ro
from manitrack.errors import ConfigurationError, TrajectoryError
from manitrack.model.robot import RobotModel, joint_ranges

__all__ = [
    "JointReference",
    "JointTrajectory",
    "Quintic",
    "WaypointSpline",
    "Sinusoid",
    "FourierSeries",
    "LimitEntry",
    "LimitReport",
    "angles_to_configurations",
    "check_limits",
    "limit_report",
    "make_reference",
    "fit_sine",
    "FIT_MARGIN",
    "REFERENCE_KINDS",
]


# ---------------------------------------------------------------------- configurations
def _joint_layout(robot: RobotModel) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Index maps (idx_v, idx_q) of the 1-coordinate joints and of the (cos, sin) joints: every
    joint of a loaded robot is one of the two (load_robot refuses the others)."""
    joints = list(robot.pin_model.joints)[1:]
    plain = [jm for jm in joints if jm.nq == 1]  # revolute, prismatic
    circ = [jm for jm in joints if jm.nq == 2]  # continuous: (cos, sin)
    return (np.array([jm.idx_v for jm in plain], int), np.array([jm.idx_q for jm in plain], int),
            np.array([jm.idx_v for jm in circ], int), np.array([jm.idx_q for jm in circ], int))


def angles_to_configurations(robot: RobotModel, angles: np.ndarray) -> np.ndarray:
    """Configurations (N, nq) from joint angles (N, nv), vectorised over the rows.

    Row by row this equals ``robot.from_angles``: a revolute or prismatic joint's configuration
    coordinate is its angle [rad] / displacement [m]; a continuous joint's is the pair
    (cos theta, sin theta).
    """
    angles = np.asarray(angles, dtype=float)
    if angles.ndim != 2 or angles.shape[1] != robot.nv:
        raise ConfigurationError(
            f"angles has shape {angles.shape}, expected (N, {robot.nv}) for {robot.name} "
            f"(one angle per joint: {list(robot.joint_names)})"
        )
    plain_v, plain_q, circ_v, circ_q = _joint_layout(robot)
    q = np.empty((angles.shape[0], robot.nq))
    q[:, plain_q] = angles[:, plain_v]
    q[:, circ_q] = np.cos(angles[:, circ_v])
    q[:, circ_q + 1] = np.sin(angles[:, circ_v])
    return q


def _angles_of(robot: RobotModel, q: Any, name: str) -> np.ndarray:
    """Joint angles (nv) of a configuration (nq), validated (size, finiteness, unit pairs)."""
    q = robot.check_configuration(np.asarray(q, dtype=float), name=name, limits=False)
    return robot.to_angles(q)


def _per_joint(value: Any, nv: int, name: str, joint_names, *,
               nonnegative: bool = False) -> np.ndarray:
    """Broadcast a scalar or an (nv,) array to (nv,), checking it is finite (and its sign)."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(nv, float(arr))
    if arr.shape != (nv,):
        raise TrajectoryError(
            f"{name} has shape {arr.shape}: give one number, or one per joint ({nv}: "
            f"{list(joint_names)})"
        )
    if not np.all(np.isfinite(arr)):
        raise TrajectoryError(f"{name} must be finite, got {arr}")
    if nonnegative and np.any(arr < 0):
        raise TrajectoryError(f"{name} must be >= 0 for every joint, got {arr}")
    return arr


def _positive_scalar(value: Any, name: str, unit: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise TrajectoryError(f"{name} must be a number {unit}, got {value!r}") from exc
    if not (np.isfinite(x) and x > 0):
        raise TrajectoryError(f"{name} must be finite and > 0 {unit}, got {value!r}")
    return x


def knot_times(times: Any, what: str) -> np.ndarray:
    """Times (K,) [s] of waypoints or poses: at least 2, finite, >= 0, strictly increasing."""
    t = np.asarray(times, dtype=float)
    if t.ndim != 1 or t.size < 2 or not np.all(np.isfinite(t)):
        raise TrajectoryError(f"{what} must be a 1-D array of at least 2 finite times [s], got "
                              f"{t.tolist()}")
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        k = int(bad[0])
        raise TrajectoryError(
            f"{what} must be strictly increasing: t[{k}] = {t[k]:g} s, t[{k + 1}] = "
            f"{t[k + 1]:g} s; sort them by time and drop duplicates"
        )
    if t[0] < 0:
        raise TrajectoryError(f"{what}: the first time must be >= 0 s, got {t[0]:g}")
    return t


def _time_grid(t: Any) -> np.ndarray:
    t = np.atleast_1d(np.asarray(t, dtype=float))
    if t.ndim != 1:
        raise TrajectoryError(f"sample times must be a 1-D array [s], got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise TrajectoryError("sample times must be finite [s]; got NaN or inf")
    return t


# ---------------------------------------------------------------------- the reference value
@dataclass(frozen=True, eq=False)
class JointReference:
    """A reference sampled on a time grid; all arrays read-only.

    t:      (N,)     [s]
    r:      (N, nq)  Pinocchio configurations
    r_dot:  (N, nv)  [rad/s] (or [m/s] for prismatic joints)
    r_ddot: (N, nv)  [rad/s^2]
    """

    t: np.ndarray
    r: np.ndarray
    r_dot: np.ndarray
    r_ddot: np.ndarray

    def __post_init__(self) -> None:
        for k in ("t", "r", "r_dot", "r_ddot"):
            object.__setattr__(self, k, _ro(getattr(self, k)))
        if self.t.ndim != 1:  # (before reading its length: a 0-d t has none)
            raise TrajectoryError(f"reference t must be 1-D, got shape {self.t.shape}")
        n = self.t.shape[0]
        for k in ("r", "r_dot", "r_ddot"):
            a = getattr(self, k)
            if a.ndim != 2 or a.shape[0] != n:
                raise TrajectoryError(
                    f"reference {k} has shape {a.shape}, expected ({n}, ...) to match t"
                )
        if self.r_dot.shape != self.r_ddot.shape:
            raise TrajectoryError(
                f"reference r_dot {self.r_dot.shape} and r_ddot {self.r_ddot.shape} differ"
            )

    def __len__(self) -> int:
        return self.t.shape[0]

    @property
    def nq(self) -> int:
        return self.r.shape[1]

    @property
    def nv(self) -> int:
        return self.r_dot.shape[1]


# ---------------------------------------------------------------------- the interface
class JointTrajectory(ABC):
    """A joint-space reference: ``sample(t)`` evaluates r, r_dot, r_ddot on a time grid.

    Subclasses implement :meth:`angles`, the trajectory in joint angle coordinates, vectorised
    over the samples. Instances are immutable.
    """

    robot: RobotModel
    _duration: float

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"{type(self).__name__} is immutable; build a new one")

    def _set(self, **kw: Any) -> None:
        for k, v in kw.items():
            object.__setattr__(self, k, v)

    @property
    def duration(self) -> float:
        """[s] the end of the motion (quintic, spline) or the nominal run length (periodic)."""
        return self._duration

    @abstractmethod
    def angles(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """theta, theta_dot, theta_ddot, each (N, nv), on the (validated, 1-D) grid ``t``."""

    def sample(self, t: Any) -> JointReference:
        """The reference on the time grid ``t`` [s] (1-D; a scalar gives one sample)."""
        t = _time_grid(t)
        theta, theta_dot, theta_ddot = self.angles(t)
        return JointReference(
            t=t,
            r=angles_to_configurations(self.robot, theta),
            r_dot=theta_dot,
            r_ddot=theta_ddot,
        )

    def __repr__(self) -> str:
        return f"{type(self).__name__}(robot={self.robot.name!r}, duration={self.duration:g} s)"


# ---------------------------------------------------------------------- piecewise quintics
def held(spline, t: np.ndarray, t_first: float, t_last: float):
    """theta, theta_dot, theta_ddot of a spline (``spline(t, nu)``) on [t_first, t_last], holding
    its end points (at rest) outside."""
    tc = np.clip(t, t_first, t_last)
    theta, vel, acc = (spline(tc, nu) for nu in range(3))
    outside = (t < t_first) | (t > t_last)
    vel[outside] = 0.0
    acc[outside] = 0.0
    return theta, vel, acc


class WaypointSpline(JointTrajectory):
    r"""A C2 piecewise-quintic path through waypoints (K, nq) at times (K,) [s], rest at the ends.

    Each segment [t_k, t_k+1] is the quintic that matches position, velocity and acceleration
    at both of its knots, so the path is C2 by construction (r, r_dot, r_ddot continuous at every
    waypoint). The knot velocities and accelerations are those of the *clamped cubic spline*
    through the waypoints (the C2 cubic with zero end velocities, which minimises
    integral |theta_ddot|^2 dt among C2 interpolants with those end velocities), except at the two
    ends where the acceleration is set to zero as well: the motion starts and stops at rest
    (theta_dot = theta_ddot = 0), and holds the first waypoint for t < t_0 and the last for
    t > t_K-1. Continuous joints go the short way round between consecutive waypoints.
    ``duration`` is the last waypoint time.
    """

    def __init__(self, robot: RobotModel, waypoints: Any, times: Any):
        from scipy.interpolate import BPoly, CubicSpline

        times = knot_times(times, "waypoint times")
        try:
            wp = np.asarray(waypoints, dtype=float)
        except (TypeError, ValueError) as exc:
            raise TrajectoryError(f"waypoints must be an array (K, nq) of numbers: {exc}") from exc
        if wp.ndim != 2 or wp.shape != (times.size, robot.nq):
            raise TrajectoryError(
                f"waypoints has shape {wp.shape}, expected ({times.size}, {robot.nq}): one "
                f"configuration (nq = {robot.nq}) per waypoint time"
                + (" (use from_angles() for continuous joints)" if robot.nq != robot.nv else "")
            )
        theta = np.empty((times.size, robot.nv))
        theta[0] = _angles_of(robot, wp[0], "waypoints[0]")
        for k in range(1, times.size):  # loop over waypoints (construction), not samples
            _angles_of(robot, wp[k], f"waypoints[{k}]")
            theta[k] = theta[k - 1] + robot.difference(wp[k - 1], wp[k])
        cs = CubicSpline(times, theta, axis=0, bc_type="clamped")
        vel, acc = cs(times, 1), cs(times, 2)
        vel[[0, -1]], acc[[0, -1]] = 0.0, 0.0
        # the piecewise quintic matching theta, theta_dot, theta_ddot at the knots (scipy's
        # Hermite BPoly.from_derivatives): C2 at every knot by construction
        self._set(robot=robot, _duration=float(times[-1]), times=_ro(times),
                  waypoint_angles=_ro(theta), _knots=_ro(times),
                  _pieces=BPoly.from_derivatives(times, np.stack([theta, vel, acc], axis=1)))

    def angles(self, t):
        return held(self._pieces, t, self.times[0], self._duration)


class Quintic(WaypointSpline):
    r"""Rest-to-rest quintic from ``q_start`` to ``q_end`` (configurations, nq) over ``duration``.

    With tau = clip(t / T, 0, 1) and the joint displacement d = difference(q_start, q_end)
    (the short way round for continuous joints):

        theta(t)      = theta_start + d (10 tau^3 - 15 tau^4 + 6 tau^5)
        theta_dot(t)  = d (30 tau^2 - 60 tau^3 + 30 tau^4) / T
        theta_ddot(t) = d (60 tau - 180 tau^2 + 120 tau^3) / T^2

    Velocity and acceleration are zero at both ends; the peaks are 1.875 |d| / T [rad/s] at
    t = T/2 and 5.77 |d| / T^2 [rad/s^2] at t = T (1/2 -+ sqrt(3)/6). Holds q_start for t < 0
    and q_end for t > T. It is the :class:`WaypointSpline` through its two end points (its knot
    velocities and accelerations are all zero).
    """

    def __init__(self, robot: RobotModel, q_start: Any, q_end: Any, duration: float):
        _angles_of(robot, q_start, "q_start")
        _angles_of(robot, q_end, "q_end")
        T = _positive_scalar(duration, "duration", "[s]")
        super().__init__(robot, [q_start, q_end], [0.0, T])
        self._set(theta_start=self.waypoint_angles[0], theta_end=self.waypoint_angles[1])


# ---------------------------------------------------------------------- periodic
class Sinusoid(JointTrajectory):
    r"""theta_i(t) = offset_i + A_i sin(2 pi f_i t + phase_i), per joint i, for all t.

    theta_dot_i  = A_i w_i cos(w_i t + phase_i),  theta_ddot_i = -A_i w_i^2 sin(w_i t + phase_i),
    w_i = 2 pi f_i. ``offset`` is a configuration (nq); ``amplitude`` [rad], ``frequency_hz``
    [Hz] (>= 0) and ``phase`` [rad] are one number or one per joint. ``duration`` [s] is the
    nominal run length (default: one period of the slowest non-zero frequency).
    """

    def __init__(self, robot: RobotModel, offset: Any, amplitude: Any, frequency_hz: Any,
                 phase: Any = 0.0, duration: float | None = None):
        names = robot.joint_names
        theta0 = _angles_of(robot, offset, "offset")
        A = _per_joint(amplitude, robot.nv, "amplitude [rad]", names)
        f = _per_joint(frequency_hz, robot.nv, "frequency_hz [Hz]", names, nonnegative=True)
        ph = _per_joint(phase, robot.nv, "phase [rad]", names)
        if duration is None:
            fpos = f[(f > 0) & (A != 0)]
            duration = 1.0 / fpos.min() if fpos.size else 1.0
        T = _positive_scalar(duration, "duration", "[s]")
        self._set(robot=robot, _duration=T, offset_angles=_ro(theta0), amplitude=_ro(A),
                  frequency_hz=_ro(f), phase=_ro(ph))

    def angles(self, t):
        w = 2 * np.pi * self.frequency_hz
        arg = t[:, None] * w + self.phase
        s, c = np.sin(arg), np.cos(arg)
        return (self.offset_angles + self.amplitude * s, self.amplitude * w * c,
                -self.amplitude * w**2 * s)


class FourierSeries(JointTrajectory):
    r"""Finite Fourier series per joint (Swevers et al. excitation trajectories), for all t.

    With w = 2 pi f_base and l = 1..L harmonics:

        theta_i(t)      = q0_i + sum_l [ a_il/(w l) sin(w l t) - b_il/(w l) cos(w l t) ]
        theta_dot_i(t)  = sum_l [ a_il cos(w l t) + b_il sin(w l t) ]
        theta_ddot_i(t) = sum_l w l [ -a_il sin(w l t) + b_il cos(w l t) ]

    ``center`` q0 is a configuration (nq), the mean of the motion; ``a``, ``b`` are (nv, L)
    [rad/s]. Periodic with period 1/f_base, which is the default ``duration`` [s].
    Use :meth:`random` for seeded random coefficients of a given amplitude.
    """

    def __init__(self, robot: RobotModel, center: Any, a: Any, b: Any,
                 base_frequency_hz: float, duration: float | None = None):
        theta0 = _angles_of(robot, center, "center")
        a = np.asarray(a, dtype=float)
        b = np.asarray(b, dtype=float)
        if a.ndim != 2 or a.shape[0] != robot.nv or a.shape[1] < 1 or a.shape != b.shape:
            raise TrajectoryError(
                f"Fourier coefficients a {a.shape} and b {b.shape} must both be (nv, L) = "
                f"({robot.nv}, number of harmonics >= 1), one row per joint "
                f"{list(robot.joint_names)}"
            )
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            raise TrajectoryError("Fourier coefficients a, b must be finite")
        f = _positive_scalar(base_frequency_hz, "base_frequency_hz", "[Hz]")
        T = _positive_scalar(1.0 / f if duration is None else duration, "duration", "[s]")
        self._set(robot=robot, _duration=T, center_angles=_ro(theta0), a=_ro(a), b=_ro(b),
                  base_frequency_hz=f)

    @property
    def n_harmonics(self) -> int:
        return self.a.shape[1]

    @classmethod
    def random(cls, robot: RobotModel, rng: np.random.Generator, *, center: Any = None,
               amplitude: Any = 0.3, n_harmonics: int = 5, base_frequency_hz: float = 0.1,
               duration: float | None = None) -> FourierSeries:
        r"""Random coefficients from ``rng``, scaled so that |theta_i(t) - q0_i| <= amplitude_i.

        a_il, b_il are drawn uniform in [-1, 1], then joint i's row is scaled so that the bound
        sum_l sqrt(a_il^2 + b_il^2) / (w l) equals ``amplitude_i`` [rad] (the actual peak is at
        most that). It follows |theta_dot_i| <= amplitude_i w L and
        |theta_ddot_i| <= amplitude_i (w L)^2. ``center`` defaults to ``robot.q_home``.
        """
        if not isinstance(rng, np.random.Generator):
            raise TrajectoryError(
                f"rng must be a numpy Generator (np.random.default_rng(seed)), got {type(rng)}"
            )
        if int(n_harmonics) != n_harmonics or n_harmonics < 1:
            raise TrajectoryError(f"n_harmonics must be an integer >= 1, got {n_harmonics!r}")
        L = int(n_harmonics)
        A = _per_joint(amplitude, robot.nv, "amplitude [rad]", robot.joint_names,
                       nonnegative=True)
        f = _positive_scalar(base_frequency_hz, "base_frequency_hz", "[Hz]")
        w = 2 * np.pi * f
        a = rng.uniform(-1.0, 1.0, size=(robot.nv, L))
        b = rng.uniform(-1.0, 1.0, size=(robot.nv, L))
        bound = (np.hypot(a, b) / (w * np.arange(1, L + 1))).sum(axis=1)
        scale = np.where(bound > 0, A / np.where(bound > 0, bound, 1.0), 0.0)[:, None]
        return cls(robot, robot.q_home if center is None else center, a * scale, b * scale,
                   f, duration)

    def angles(self, t):
        w = 2 * np.pi * self.base_frequency_hz
        wl = w * np.arange(1, self.n_harmonics + 1)  # (L,)
        arg = t[:, None] * wl  # (N, L)
        s, c = np.sin(arg), np.cos(arg)
        theta = self.center_angles + s @ (self.a / wl).T - c @ (self.b / wl).T
        theta_dot = c @ self.a.T + s @ self.b.T
        theta_ddot = -s @ (self.a * wl).T + c @ (self.b * wl).T
        return theta, theta_dot, theta_ddot


# ---------------------------------------------------------------------- limits
@dataclass(frozen=True)
class LimitEntry:
    """The worst sample of one joint for one kind of limit.

    ``ratio`` is the fraction of the limit used: |v| / v_max for velocity, |tau| / tau_max for
    effort, and |q - q_mid| / (half range) for position (1 at either limit); 0 when unlimited.
    """

    kind: str  # "position" | "velocity" | "effort"
    joint: str
    ratio: float
    t: float  # [s], time of the worst sample
    value: float  # q [rad], v [rad/s] or tau [N m] at that time
    limit: float  # the bound approached (signed, for position: the lower or upper limit)
    unit: str

    mid: float = 0.0  # [rad] middle of the range (position only)

    def describe(self) -> str:
        """One sentence whose percentage is measured the way it reads."""
        at = f"at t = {self.t:.4g} s"
        if self.kind == "position":
            return (
                f"joint {self.joint!r} position {self.value:.4g} {self.unit} {at} is "
                f"{100 * self.ratio:.1f}% of the way from mid-range ({self.mid:.4g} {self.unit}) "
                f"to its limit {self.limit:.4g} {self.unit}"
            )
        return (
            f"joint {self.joint!r} {self.kind} {self.value:.4g} {self.unit} {at}: its magnitude "
            f"is {100 * self.ratio:.1f}% of its limit {abs(self.limit):.4g} {self.unit}"
        )


@dataclass(frozen=True)
class LimitReport:
    """Worst limit usage per joint along a reference (see :class:`LimitEntry`)."""

    joint_names: tuple[str, ...]
    entries: tuple[LimitEntry, ...]

    def ratios(self, kind: str) -> np.ndarray:
        """Worst ratio per joint (nv,) for ``kind``; NaN if that kind was not checked."""
        out = np.full(len(self.joint_names), np.nan)
        for e in self.entries:
            if e.kind == kind:
                out[self.joint_names.index(e.joint)] = e.ratio
        return _ro(out)

    @property
    def worst(self) -> LimitEntry:
        return max(self.entries, key=lambda e: e.ratio)

    def violations(self, margin: float = 0.0) -> tuple[LimitEntry, ...]:
        """Entries whose ratio exceeds 1 - margin, worst first."""
        bad = [e for e in self.entries if e.ratio > 1.0 - margin]
        return tuple(sorted(bad, key=lambda e: -e.ratio))


def _check_reference(robot: RobotModel, reference: JointReference) -> None:
    if not isinstance(reference, JointReference):
        raise TrajectoryError(
            f"expected a JointReference (trajectory.sample(t)), got {type(reference).__name__}"
        )
    if reference.nq != robot.nq or reference.nv != robot.nv:
        raise TrajectoryError(
            f"reference has nq = {reference.nq}, nv = {reference.nv} but {robot.name} has "
            f"nq = {robot.nq}, nv = {robot.nv}: sample a trajectory built for this robot"
        )
    if len(reference) == 0:
        raise TrajectoryError("the reference has no samples; sample it on a non-empty grid")
    for k in ("r", "r_dot", "r_ddot"):
        if not np.all(np.isfinite(getattr(reference, k))):
            raise TrajectoryError(f"reference {k} is not finite (NaN or inf)")


def _worst(kind, names, t, values, ratios, limits, unit, mids=None) -> list[LimitEntry]:
    worst = np.argmax(ratios, axis=0)  # each joint's worst sample
    return [LimitEntry(kind, name, float(ratios[k, i]), float(t[k]), float(values[k, i]),
                       float(limits[k, i]), unit, 0.0 if mids is None else float(mids[i]))
            for i, (name, k) in enumerate(zip(names, worst, strict=True))]


def limit_report(robot: RobotModel, reference: JointReference, *,
                 effort: bool = True) -> LimitReport:
    r"""The worst fraction of each joint's position, velocity and effort limit used; no raising.

    Efforts are the rigid-body inverse dynamics along the reference,
    tau(t) = M(r) r_ddot + C(r, r_dot) r_dot + g(r) [N m] (RNEA per sample; no joint damping or
    friction). Unlimited quantities (infinite limits, continuous joints' positions) have ratio 0.
    """
    _check_reference(robot, reference)
    names = robot.joint_names
    t = reference.t
    n = len(reference)
    plain_v, plain_q, _, _ = _joint_layout(robot)
    # position: ratio |q - mid| / half-range on the 1-coordinate joints that have finite limits
    qv = np.zeros((n, robot.nv))
    pos_ratio = np.zeros((n, robot.nv))
    pos_limit = np.full((n, robot.nv), np.inf)
    mids = np.zeros(robot.nv)
    qv[:, plain_v] = reference.r[:, plain_q]
    for iv, iq, mid, half in joint_ranges(robot.pin_model):
        mids[iv] = mid
        x = reference.r[:, iq]
        pos_ratio[:, iv] = np.abs(x - mid) / half if half > 0 else np.where(x == mid, 0, np.inf)
        pos_limit[:, iv] = np.where(x >= mid, mid + half, mid - half)
    entries = _worst("position", names, t, qv, pos_ratio, pos_limit, "rad", mids)

    def ratio_of(values: np.ndarray, lim: np.ndarray) -> np.ndarray:
        lim = np.broadcast_to(lim, values.shape)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(np.isfinite(lim), np.abs(values) / lim, 0.0)

    vlim = robot.velocity_limit
    entries += _worst("velocity", names, t, reference.r_dot, ratio_of(reference.r_dot, vlim),
                      np.broadcast_to(vlim, reference.r_dot.shape), "rad/s")
    if effort:
        tau = np.empty((n, robot.nv))
        for k in range(n):  # RNEA per sample (about 1 us each)
            tau[k] = robot.inverse_dynamics(reference.r[k], reference.r_dot[k],
                                            reference.r_ddot[k])
        elim = robot.effort_limit
        entries += _worst("effort", names, t, tau, ratio_of(tau, elim),
                          np.broadcast_to(elim, tau.shape), "N m")
    return LimitReport(joint_names=tuple(names), entries=tuple(entries))


def check_limits(robot: RobotModel, reference: JointReference, *, effort: bool = True,
                 margin: float = 0.05) -> LimitReport:
    """Raise :class:`TrajectoryError` if the reference uses more than (1 - margin) of a limit.

    ``margin`` is a fraction of each limit (0.05: keep 5% of every velocity and effort limit,
    and 5% of each half range of positions, in reserve for the feedback). Returns the
    :func:`limit_report` when everything is inside.
    """
    m = float(margin)
    if not (np.isfinite(m) and 0.0 <= m < 1.0):
        raise TrajectoryError(f"margin must be a fraction in [0, 1), got {margin!r}")
    report = limit_report(robot, reference, effort=effort)
    bad = report.violations(m)
    if bad:
        kinds = {e.kind for e in bad}
        fixes = []
        if kinds & {"velocity", "effort"}:
            fixes.append("make it slower (a lower frequency_hz / base_frequency_hz for a sine or "
                         "Fourier reference; a longer move_time or later waypoint times for a "
                         "quintic or spline; a longer period / ramp_time, move_time or later "
                         "times for an end-effector path)")
        fixes.append("make it smaller (smaller amplitude or offset, waypoints closer together; "
                     "a smaller radius or length for an end-effector path)")
        if "position" in kinds:
            fixes.append("move the centre / waypoints away from the joint limits")
        details = "; ".join(e.describe() for e in bad)
        raise TrajectoryError(
            f"the reference exceeds {100 * (1 - m):.0f}% of the limits of {robot.name} "
            f"(margin {m:g}): {details}. Fix: {', or '.join(fixes)}."
        )
    return report


# ---------------------------------------------------------------------- fitted default
#: fraction of every limit the fitted default reference keeps in reserve (for the feedback, the
#: initial error and the 5% margin of :func:`check_limits`)
FIT_MARGIN = 0.2
_SINE_AMPLITUDE = 0.3  # [rad] (or [m]) the default amplitude, where the limits allow it
_SINE_FREQUENCY = 0.5  # [Hz] the default frequency, where the limits allow it


def fit_sine(robot: RobotModel, *, amplitude: Any = None, frequency_hz: Any = None,
             offset: Any = None, margin: float = FIT_MARGIN
             ) -> tuple[np.ndarray, np.ndarray, float]:
    r"""Centre (nq), amplitudes (nv) and one frequency [Hz] of a sine that fits ``robot``.

    Whatever is not given is chosen so that the whole motion uses at most (1 - ``margin``) of
    each limit (``margin`` = :data:`FIT_MARGIN` = 0.2: 80 %):

    * position: with the range [lo_i, hi_i], mid m_i and half range h_i, the motion stays in
      [m_i - (1 - margin) h_i, m_i + (1 - margin) h_i]: A_i = min(0.3, (1 - margin) h_i)
      [rad], and the centre is q_home moved the least distance that keeps c_i +- A_i inside
      (so it is q_home itself wherever q_home is far enough from its limits);
    * velocity: one frequency for all joints, f = min(0.5, min_i (1 - margin) v_max,i /
      (2 pi A_i)) [Hz], since |theta_dot_i| peaks at 2 pi f A_i;
    * effort: the rigid-body torque M(r) r_ddot + C(r, r_dot) r_dot + g(r) over one period
      (RNEA, 64 samples) within (1 - margin) tau_max,i: f shrinks by 0.8 until it is (the
      dynamic part falls as f^2), then the amplitudes, while the gravity at the centre leaves
      room.

    Where the defaults already fit (the UR5 and the Panda at their registry homes), they are
    returned unchanged: centre q_home, A_i = 0.3 rad, f = 0.5 Hz. Raises TrajectoryError when
    even a still robot at the centre needs more than (1 - margin) of an effort limit.
    """
    m = float(margin)
    if not (np.isfinite(m) and 0.0 <= m < 1.0):
        raise TrajectoryError(f"margin must be a fraction in [0, 1), got {margin!r}")
    names, nv = robot.joint_names, robot.nv
    keep = 1.0 - m
    home = robot.to_angles(robot.q_home if offset is None else
                           robot.check_configuration(np.asarray(offset, float), name="offset",
                                                     limits=False))
    A = (np.full(nv, _SINE_AMPLITUDE) if amplitude is None
         else np.abs(_per_joint(amplitude, nv, "amplitude [rad]", names)))
    box = np.array([np.full(nv, -np.inf), np.full(nv, np.inf)])  # centres: +-A inside keep
    for iv, _, mid, half in joint_ranges(robot.pin_model):
        if amplitude is None:
            A[iv] = min(A[iv], keep * half)
        box[:, iv] = np.sort([mid - keep * half + A[iv], mid + keep * half - A[iv]])
    centre = home if offset is not None else np.clip(home, *box)
    q_centre = robot.from_angles(centre)
    if frequency_hz is not None:
        return q_centre, A, _positive_scalar(frequency_hz, "frequency_hz", "[Hz]")
    vmax = robot.velocity_limit
    moving = (A > 0) & np.isfinite(vmax)
    f = _SINE_FREQUENCY
    if np.any(moving):
        f = min(f, float(np.min(keep * vmax[moving] / (2 * np.pi * A[moving]))))
    tmax = robot.effort_limit
    if not np.any(np.isfinite(tmax)):
        return q_centre, A, f
    g0 = np.abs(robot.gravity(q_centre))  # > keep * tmax is False where tmax is inf
    if offset is None and np.any(g0 > keep * tmax):
        centre = _low_gravity_centre(robot, centre, box)
        q_centre = robot.from_angles(centre)
        g0 = np.abs(robot.gravity(q_centre))
    if np.any(g0 > keep * tmax):
        i = int(np.flatnonzero(g0 > keep * tmax)[0])
        raise TrajectoryError(
            f"{robot.name}: holding still at the reference centre needs {g0[i]:.4g} N m on "
            f"joint {names[i]!r}, over {100 * keep:.0f}% of its effort limit {tmax[i]:.4g} N m; "
            "give a home configuration (TOML [joints] home) or an offset where gravity leaves "
            "room"
        )
    for _ in range(60):
        ref = Sinusoid(robot, q_centre, A, f, 0.0, 1.0 / f).sample(
            np.linspace(0.0, 1.0 / f, 64, endpoint=False))
        if np.max(limit_report(robot, ref).ratios("effort")) <= keep:  # unlimited: ratio 0
            return q_centre, A, f
        if f > 0.05 or amplitude is not None:
            f *= 0.8
        else:
            A = A * 0.8
    raise TrajectoryError(  # pragma: no cover - gravity was checked to leave room
        f"{robot.name}: no sine around the centre fits the effort limits; give amplitude and "
        "frequency_hz explicitly"
    )


def _low_gravity_centre(robot: RobotModel, centre: np.ndarray, box: np.ndarray) -> np.ndarray:
    """The centre nearest ``centre`` in ``box`` (2, nv) (the lowest and highest centres that leave
    +-A inside ``keep`` of each range) whose gravity torque uses the least of the effort limits:
    minimises sum_i (g_i(c) / tau_max,i)^2 (L-BFGS-B, bounded)."""
    from scipy.optimize import Bounds, minimize

    tmax = np.where(np.isfinite(robot.effort_limit), robot.effort_limit, np.inf)

    def cost(c):
        return float(np.sum((robot.gravity(robot.from_angles(c)) / tmax) ** 2))

    return np.asarray(minimize(cost, centre, method="L-BFGS-B", bounds=Bounds(*box)).x)


# ---------------------------------------------------------------------- factory
REFERENCE_KINDS: Mapping[str, Mapping[str, Any]] = {
    # kind -> default parameters (angles [rad], frequencies [Hz], times [s]); None: built from
    # the robot's fitted sine (make_reference)
    "quintic": {"offset": None, "target": None, "move_time": None},
    "waypoints": {"amplitude": None, "waypoints": None, "times": None},
    "sine": {"amplitude": None, "frequency_hz": None, "phase": 0.0, "offset": None},
    "fourier": {"amplitude": None, "n_harmonics": 5, "base_frequency_hz": None, "center": None},
}
#: a rest-to-rest quintic over A in tau [s] peaks at 10 / sqrt(3) A / tau^2 [rad/s^2]; over
#: tau = this / f it peaks no higher than the sine A sin(2 pi f t), (2 pi f)^2 A (velocity too:
#: 15/8 A / tau < 2 pi f A)
_QUINTIC_PERIODS = float(np.sqrt(10 / np.sqrt(3)) / (2 * np.pi))


def reference_params(kinds: Mapping[str, Mapping[str, Any]], kind: str,
                     params: Mapping[str, Any]) -> dict[str, Any]:
    """The parameters of a ``kind`` reference: its defaults ``kinds[kind]`` overridden by
    ``params``; an unknown kind or parameter is refused, naming those that exist."""
    if kind not in kinds:
        raise TrajectoryError(f"unknown reference kind {kind!r}; kinds are {', '.join(kinds)}")
    unknown = set(params) - set(kinds[kind])
    if unknown:
        raise TrajectoryError(f"unknown parameters {sorted(unknown)} for a {kind!r} reference; "
                              f"it takes {', '.join(kinds[kind])}")
    return {**kinds[kind], **params}


def make_reference(kind: str, robot: RobotModel, *, duration: float,
                   rng: np.random.Generator | None = None, **params: Any) -> JointTrajectory:
    """Build a reference of ``kind`` for ``robot`` (used by the CLI), around ``robot.q_home``.

    What is not given is built from the sine :func:`fit_sine` fits to the robot's limits
    (centre c, amplitudes A_i, frequency f; on the UR5 and the Panda q_home, 0.3 rad, 0.5 Hz):

    * ``"quintic"``: rest-to-rest to ``target`` (a configuration) from q_home, or to q_home +
      ``offset`` [rad]; by default from c to c + A over ``move_time`` = max(duration / 2,
      0.38 / f) [s] (its acceleration then peaks no higher than the sine's), then held.
    * ``"waypoints"``: through ``waypoints`` (default c, c + d, c - d, c with d_i = (-1)^i
      ``amplitude``, min(0.25 rad, A_i)) at ``times`` (default evenly over the run, spaced
      further where the spline would pass 80 % of a velocity limit).
    * ``"sine"``: ``offset`` + ``amplitude`` sin(2 pi ``frequency_hz`` t + ``phase`` (0)), the
      fit itself for what is not given.
    * ``"fourier"``: :meth:`FourierSeries.random` with ``rng``, ``n_harmonics`` 5, centred at c,
      ``amplitude`` min(0.3 rad, A_i), ``base_frequency_hz`` min(0.1, f / n_harmonics) (its
      velocity and acceleration bounds then stay below the sine's peaks).

    * ``"ee-line"``, ``"ee-circle"``, ``"ee-waypoints"``, ``"ee-file"``: an end-effector path
      turned into joints by IK (:func:`manitrack.trajectories.ee.make_ee_reference`).

    ``duration`` [s] is the run length. The defaults keep :func:`check_limits` (5% margin)
    satisfied on every fixed-base arm of example-robot-data for runs of 2 s or more (the sine
    fit itself: 80 % of each limit).
    """
    p = reference_params(REFERENCE_KINDS, kind, params)
    if kind in EE_REFERENCE_KINDS:  # an end-effector path, turned into joints by IK
        return make_ee_reference(kind, robot, duration=duration, **params)
    T = _positive_scalar(duration, "duration", "[s]")
    home = robot.to_angles(robot.q_home)
    nv, names = robot.nv, robot.joint_names
    # what is not given comes from the sine fitted to the limits (its centre, amplitudes and
    # frequency), on the UR5 and the Panda q_home, 0.3 rad and 0.5 Hz
    if kind == "quintic":
        start, move = robot.q_home, p["move_time"]
        if p["target"] is not None:
            target = p["target"]
        elif p["offset"] is not None:
            target = robot.from_angles(home + _per_joint(p["offset"], nv, "offset [rad]", names))
        else:  # the fitted sine's centre to its crest, no faster than the sine
            start, A, f = fit_sine(robot)
            target = robot.from_angles(robot.to_angles(start) + A)
            move = max(T / 2, _QUINTIC_PERIODS / f) if move is None else move
        return Quintic(robot, start, target, T / 2 if move is None else move)
    if kind == "waypoints":
        wp = p["waypoints"]
        if wp is None:  # +-d about the fitted centre, d_i = (-1)^i min(0.25, A_i)
            centre, A, _ = fit_sine(robot, amplitude=p["amplitude"])
            c = robot.to_angles(centre)
            d = (np.minimum(0.25, A) if p["amplitude"] is None else _per_joint(
                p["amplitude"], nv, "amplitude [rad]", names)) * (-1.0) ** np.arange(nv)
            wp = [centre, robot.from_angles(c + d), robot.from_angles(c - d), centre]
        wp, times = np.asarray(wp, dtype=float), p["times"]
        if times is None:  # T / 3 a segment, longer where 80% of a velocity limit needs it
            unit = WaypointSpline(robot, wp, np.arange(len(wp), dtype=float))  # 1 s a segment
            peak = np.abs(unit.sample(np.linspace(0.0, len(wp) - 1, 301)).r_dot).max(axis=0)
            seg = max(T / (len(wp) - 1), np.max(peak / ((1 - FIT_MARGIN) * robot.velocity_limit)))
            times = seg * np.arange(len(wp))
        return WaypointSpline(robot, wp, times)
    if kind == "sine":
        offset, amplitude, frequency = fit_sine(robot, amplitude=p["amplitude"],
                                                frequency_hz=p["frequency_hz"],
                                                offset=p["offset"])
        if p["amplitude"] is not None:
            amplitude = p["amplitude"]  # keep its signs
        return Sinusoid(robot, offset, amplitude, frequency, p["phase"], T)
    if rng is None:
        raise TrajectoryError(
            "a 'fourier' reference draws random coefficients: pass rng=np.random.default_rng(seed)"
        )
    centre, amplitude, base = p["center"], p["amplitude"], p["base_frequency_hz"]
    if centre is None or amplitude is None or base is None:
        # |theta_i - c_i| <= min(0.3, A_i); |theta_dot|, |theta_ddot| no higher than the fitted
        # sine's with the top harmonic at its frequency f (at most 0.1 Hz x n_harmonics)
        c, A, f = fit_sine(robot, amplitude=amplitude)
        L = p["n_harmonics"]
        top = f / L if isinstance(L, int | np.integer) and L >= 1 else f  # random() refuses L
        centre = c if centre is None else centre
        amplitude = np.minimum(0.3, A) if amplitude is None else amplitude
        base = min(0.1, top) if base is None else base
    return FourierSeries.random(robot, rng, center=centre, amplitude=amplitude,
                                n_harmonics=p["n_harmonics"], base_frequency_hz=base, duration=T)


# The end-effector kinds build on this module (EETrajectory is a JointTrajectory), so they are
# imported last; the package's __init__ imports this module first, which keeps the order.
from manitrack.trajectories.ee import EE_REFERENCE_KINDS, make_ee_reference  # noqa: E402

REFERENCE_KINDS = {**REFERENCE_KINDS, **EE_REFERENCE_KINDS}
