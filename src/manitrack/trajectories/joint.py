r"""Joint-space reference trajectories r(t), r_dot(t), r_ddot(t) for a robot arm.

A trajectory is defined in joint angles theta (nv: [rad] per revolute or continuous joint, [m]
per prismatic one) and turned into configurations (nq: a (cos, sin) pair per continuous joint):

    r(t) = from_angles(theta(t)),   r_dot(t) = theta_dot(t),   r_ddot(t) = theta_ddot(t),

the curve of Section 3 and the derivatives the feedforward of eq. (5.1) consumes, in closed form
on a whole time grid. :func:`check_limits` checks a sampled reference against the position,
velocity and effort limits. See docs/trajectories.md.
"""

from __future__ import annotations

import functools
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from manitrack.arrays import readonly as _ro
from manitrack.errors import ConfigurationError, TrajectoryError, positive
from manitrack.model.robot import RobotModel, joint_ranges


# ---------------------------------------------------------------------- configurations
def _joint_layout(robot: RobotModel) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Index maps (idx_v, idx_q) of the 1-coordinate joints and of the (cos, sin) joints: every
    joint of a loaded robot is one of the two (load_robot refuses the others)."""
    joints = list(robot.pin_model.joints)[1:]  # nq = 1: revolute, prismatic; 2: (cos, sin)
    return tuple(np.array([getattr(jm, f"idx_{c}") for jm in joints if jm.nq == nq], int)
                 for nq in (1, 2) for c in "vq")


def angles_to_configurations(robot: RobotModel, angles: np.ndarray) -> np.ndarray:
    """Configurations (N, nq) from joint angles (N, nv): ``robot.from_angles`` row by row
    (angle or displacement as is; (cos theta, sin theta) for a continuous joint)."""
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


def _per_joint(value: Any, robot: RobotModel, name: str, nonnegative: bool = False
               ) -> np.ndarray:
    """Broadcast a scalar or an (nv,) array to (nv,), checking it is finite (and its sign)."""
    nv, arr = robot.nv, np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(nv, float(arr))
    if arr.shape != (nv,):
        raise TrajectoryError(f"{name} has shape {arr.shape}: give one number, or one per joint "
                              f"({nv}: {list(robot.joint_names)})")
    if not np.all(np.isfinite(arr)):
        raise TrajectoryError(f"{name} must be finite, got {arr}")
    if nonnegative and np.any(arr < 0):
        raise TrajectoryError(f"{name} must be >= 0 for every joint, got {arr}")
    return arr


#: a finite number > 0 in ``unit``, else a TrajectoryError naming it
_positive_scalar = functools.partial(positive, error=TrajectoryError, must="finite and > 0")


def knot_times(times: Any, what: str, line: int | None = None) -> np.ndarray:
    """Times (K,) [s] of waypoints or poses: at least 2, finite, >= 0, strictly increasing
    (a file's ``t[k]`` is named as its ``line`` + k)."""
    t = np.asarray(times, dtype=float)
    if t.ndim != 1 or t.size < 2 or not np.all(np.isfinite(t)):
        raise TrajectoryError(f"{what} must be a 1-D array of at least 2 finite times [s], got "
                              f"{t.tolist()}")
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        k = int(bad[0])
        at = [f"t[{i}] =" if line is None else f"line {i + line} has t =" for i in (k, k + 1)]
        raise TrajectoryError(
            f"{what} must be strictly increasing, but {at[0]} {t[k]:g} s and {at[1]} "
            f"{t[k + 1]:g} s; sort them by time and drop duplicates"
        )
    if t[0] < 0:
        raise TrajectoryError(f"{what}: the first time must be >= 0 s, got {t[0]:g}")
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
            raise TrajectoryError(f"reference r_dot {self.r_dot.shape} and r_ddot "
                                  f"{self.r_ddot.shape} differ")

    def __len__(self) -> int:
        return self.t.shape[0]


# ---------------------------------------------------------------------- the interface
class JointTrajectory(ABC):
    """A joint-space reference: ``sample(t)`` evaluates r, r_dot, r_ddot on a time grid.

    Subclasses implement :meth:`angles`, the trajectory in joint angle coordinates, vectorised
    over the samples. Instances are immutable.
    """

    robot: RobotModel
    duration: float  # [s] the end of the motion (quintic, spline) or the nominal run length

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"{type(self).__name__} is immutable; build a new one")

    def _set(self, **kw: Any) -> None:
        for k, v in kw.items():
            object.__setattr__(self, k, v)

    @abstractmethod
    def angles(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """theta, theta_dot, theta_ddot, each (N, nv), on the (validated, 1-D) grid ``t``."""

    def sample(self, t: Any) -> JointReference:
        """The reference on the time grid ``t`` [s] (1-D; a scalar gives one sample)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if t.ndim != 1:
            raise TrajectoryError(f"sample times must be a 1-D array [s], got shape {t.shape}")
        if not np.all(np.isfinite(t)):
            raise TrajectoryError("sample times must be finite [s]; got NaN or inf")
        theta, theta_dot, theta_ddot = self.angles(t)
        return JointReference(t=t, r=angles_to_configurations(self.robot, theta),
                              r_dot=theta_dot, r_ddot=theta_ddot)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(robot={self.robot.name!r}, duration={self.duration:g} s)"

    def describe(self) -> dict[str, Any]:
        return {"kind": type(self).__name__, "duration_s": self.duration}


# ---------------------------------------------------------------------- piecewise quintics
def held(spline, t: np.ndarray, t_first: float, t_last: float):
    """theta, theta_dot, theta_ddot of a spline (``spline(t, nu)``) on [t_first, t_last], holding
    its end points (at rest) outside."""
    tc = np.clip(t, t_first, t_last)
    theta, vel, acc = (spline(tc, nu) for nu in range(3))
    outside = (t < t_first) | (t > t_last)
    vel[outside] = acc[outside] = 0.0
    return theta, vel, acc


class WaypointSpline(JointTrajectory):
    r"""A C2 piecewise-quintic path through waypoints (K, nq) at times (K,) [s], rest at the ends.

    Segment [t_k, t_k+1] is the quintic matching theta, theta_dot, theta_ddot at both knots
    (scipy ``BPoly.from_derivatives``); the knot derivatives are those of the clamped cubic
    spline through the waypoints, except theta_dot = theta_ddot = 0 at both ends. Holds the
    first waypoint before t_0 and the last after t_K-1; continuous joints go the short way
    round. ``duration`` is the last waypoint time.
    """

    def __init__(self, robot: RobotModel, waypoints: Any, times: Any):
        from scipy.interpolate import CubicSpline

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
        self._knots_at(robot, times, theta, vel, acc, waypoint_angles=_ro(theta))

    def _knots_at(self, robot, times, theta, vel, acc, **more) -> None:
        """The piecewise quintic matching theta, vel, acc (K, nv) at the knots ``times``."""
        from scipy.interpolate import BPoly

        self._set(robot=robot, duration=float(times[-1]), times=_ro(times), **more,
                  _pieces=BPoly.from_derivatives(times, np.stack([theta, vel, acc], axis=1)))

    def angles(self, t):
        return held(self._pieces, t, self.times[0], self.duration)


class Quintic(WaypointSpline):
    r"""Rest-to-rest quintic from ``q_start`` to ``q_end`` (configurations, nq) over ``duration``.

    With tau = clip(t / T, 0, 1) and d = difference(q_start, q_end) (the short way round):

        theta(t)      = theta_start + d (10 tau^3 - 15 tau^4 + 6 tau^5)
        theta_dot(t)  = d (30 tau^2 - 60 tau^3 + 30 tau^4) / T
        theta_ddot(t) = d (60 tau - 180 tau^2 + 120 tau^3) / T^2

    peaking at 1.875 |d| / T [rad/s] (t = T/2) and 5.77 |d| / T^2 [rad/s^2] (tau = 1/2 -+
    sqrt(3)/6): the :class:`WaypointSpline` through its two end points.
    """

    def __init__(self, robot: RobotModel, q_start: Any, q_end: Any, duration: float):
        _angles_of(robot, q_start, "q_start")
        _angles_of(robot, q_end, "q_end")
        T = _positive_scalar(duration, "duration", "[s]")
        super().__init__(robot, [q_start, q_end], [0.0, T])
        self._set(theta_start=self.waypoint_angles[0], theta_end=self.waypoint_angles[1])


# ---------------------------------------------------------------------- periodic
class Sinusoid(JointTrajectory):
    r"""theta_i(t) = offset_i + A_i sin(w_i t + phase_i), w_i = 2 pi f_i, per joint i, for all t.

    theta_dot_i = A_i w_i cos(w_i t + phase_i), theta_ddot_i = -A_i w_i^2 sin(w_i t + phase_i).
    ``offset`` is a configuration (nq); ``amplitude`` [rad], ``frequency_hz`` [Hz] (>= 0) and
    ``phase`` [rad] are one number or one per joint. ``duration`` [s] is the nominal run length
    (default: one period of the slowest non-zero frequency).
    """

    def __init__(self, robot: RobotModel, offset: Any, amplitude: Any, frequency_hz: Any,
                 phase: Any = 0.0, duration: float | None = None):
        theta0 = _angles_of(robot, offset, "offset")
        A = _per_joint(amplitude, robot, "amplitude [rad]")
        f = _per_joint(frequency_hz, robot, "frequency_hz [Hz]", nonnegative=True)
        ph = _per_joint(phase, robot, "phase [rad]")
        if duration is None:
            fpos = f[(f > 0) & (A != 0)]
            duration = 1.0 / fpos.min() if fpos.size else 1.0
        T = _positive_scalar(duration, "duration", "[s]")
        self._set(robot=robot, duration=T, offset_angles=_ro(theta0), amplitude=_ro(A),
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

    ``center`` q0 is a configuration (nq); ``a``, ``b`` are (nv, L) [rad/s]. Periodic with
    period 1/f_base, the default ``duration`` [s]. :meth:`random` draws seeded coefficients.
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
        self._set(robot=robot, duration=T, center_angles=_ro(theta0), a=_ro(a), b=_ro(b),
                  base_frequency_hz=f)

    @property
    def n_harmonics(self) -> int:
        return self.a.shape[1]

    @classmethod
    def random(cls, robot: RobotModel, rng: np.random.Generator, *, center: Any = None,
               amplitude: Any = 0.3, n_harmonics: int = 5, base_frequency_hz: float = 0.1,
               duration: float | None = None) -> FourierSeries:
        r"""Random coefficients from ``rng``, scaled so that |theta_i(t) - q0_i| <= amplitude_i.

        a_il, b_il are drawn uniform in [-1, 1], then row i is scaled so that the bound
        sum_l sqrt(a_il^2 + b_il^2) / (w l) equals ``amplitude_i`` [rad]; so
        |theta_dot_i| <= amplitude_i w L, |theta_ddot_i| <= amplitude_i (w L)^2. ``center``
        defaults to ``robot.q_home``.
        """
        if not isinstance(rng, np.random.Generator):
            raise TrajectoryError(
                f"rng must be a numpy Generator (np.random.default_rng(seed)), got {type(rng)}"
            )
        if int(n_harmonics) != n_harmonics or n_harmonics < 1:
            raise TrajectoryError(f"n_harmonics must be an integer >= 1, got {n_harmonics!r}")
        L = int(n_harmonics)
        A = _per_joint(amplitude, robot, "amplitude [rad]", nonnegative=True)
        f = _positive_scalar(base_frequency_hz, "base_frequency_hz", "[Hz]")
        w = 2 * np.pi * f
        a = rng.uniform(-1.0, 1.0, size=(robot.nv, L))
        b = rng.uniform(-1.0, 1.0, size=(robot.nv, L))
        bound = (np.hypot(a, b) / (w * np.arange(1, L + 1))).sum(axis=1)
        scale = np.where(bound > 0, A / np.where(bound > 0, bound, 1.0), 0.0)[:, None]
        return cls(robot, robot.q_home if center is None else center, a * scale, b * scale,
                   f, duration)

    def angles(self, t):
        wl = 2 * np.pi * self.base_frequency_hz * np.arange(1, self.n_harmonics + 1)  # (L,)
        s, c = np.sin(t[:, None] * wl), np.cos(t[:, None] * wl)  # (N, L)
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


def _magnitude_ratio(values: np.ndarray, limit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """|values| / limit (0 where the limit is infinite), and the limit on the samples' grid."""
    lim = np.broadcast_to(limit, values.shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(np.isfinite(lim), np.abs(values) / lim, 0.0), lim


def limit_report(robot: RobotModel, reference: JointReference, *,
                 effort: bool = True) -> LimitReport:
    r"""The worst fraction of each joint's position, velocity and effort limit used; no raising.

    Efforts are the rigid-body inverse dynamics along the reference,
    tau(t) = M(r) r_ddot + C(r, r_dot) r_dot + g(r) [N m] (RNEA per sample; no joint damping or
    friction). Unlimited quantities (infinite limits, continuous joints' positions) have ratio 0.
    """
    if not isinstance(reference, JointReference):
        raise TrajectoryError("expected a JointReference (trajectory.sample(t)), got "
                              f"{type(reference).__name__}")
    nq, nv = reference.r.shape[1], reference.r_dot.shape[1]
    if (nq, nv) != (robot.nq, robot.nv):
        raise TrajectoryError(f"reference has nq = {nq}, nv = {nv} but {robot.name} has nq = "
                              f"{robot.nq}, nv = {robot.nv}: sample a trajectory built for this "
                              "robot")
    if len(reference) == 0:
        raise TrajectoryError("the reference has no samples; sample it on a non-empty grid")
    for k in ("r", "r_dot", "r_ddot"):
        if not np.all(np.isfinite(getattr(reference, k))):
            raise TrajectoryError(f"reference {k} is not finite (NaN or inf)")
    n = len(reference)
    r = reference.r
    plain_v, plain_q, _, _ = _joint_layout(robot)
    # position: ratio |q - mid| / half-range on the 1-coordinate joints that have finite limits
    qv = np.zeros((n, robot.nv))
    pos_ratio = np.zeros((n, robot.nv))
    pos_limit = np.full((n, robot.nv), np.inf)
    mids = np.zeros(robot.nv)
    qv[:, plain_v] = r[:, plain_q]
    for iv, iq, mid, half in joint_ranges(robot.pin_model):
        mids[iv] = mid
        pos_ratio[:, iv] = (np.abs(r[:, iq] - mid) / half if half > 0
                            else np.where(r[:, iq] == mid, 0, np.inf))
        pos_limit[:, iv] = np.where(r[:, iq] >= mid, mid + half, mid - half)
    table = [("position", qv, pos_ratio, pos_limit, "rad"),
             ("velocity", reference.r_dot,
              *_magnitude_ratio(reference.r_dot, robot.velocity_limit), "rad/s")]
    if effort:
        tau = np.empty((n, robot.nv))  # RNEA of every sample (a column each), in one call
        pin.rneaInParallel(1, pin.ModelPool(robot.pin_model, 1), *(np.ascontiguousarray(x).T
                           for x in (r, reference.r_dot, reference.r_ddot)), tau.T)
        table.append(("effort", tau, *_magnitude_ratio(tau, robot.effort_limit), "N m"))
    entries = []
    for kind, values, ratios, limits, unit in table:
        worst = np.argmax(ratios, axis=0)  # each joint's worst sample
        entries += [LimitEntry(kind, name, float(ratios[k, i]), float(reference.t[k]),
                               float(values[k, i]), float(limits[k, i]), unit,
                               float(mids[i]) if kind == "position" else 0.0)
                    for i, (name, k) in enumerate(zip(robot.joint_names, worst, strict=True))]
    return LimitReport(joint_names=tuple(robot.joint_names), entries=tuple(entries))


def _fraction(margin: Any) -> float:
    m = float(margin)
    if not (np.isfinite(m) and 0.0 <= m < 1.0):
        raise TrajectoryError(f"margin must be a fraction in [0, 1), got {margin!r}")
    return m


def check_limits(robot: RobotModel, reference: JointReference, *, effort: bool = True,
                 margin: float = 0.05) -> LimitReport:
    """Raise :class:`TrajectoryError` if the reference uses more than (1 - margin) of a limit.

    ``margin`` is a fraction of each limit (0.05: keep 5% of every velocity and effort limit,
    and 5% of each half range of positions, in reserve for the feedback). Returns the
    :func:`limit_report` when everything is inside.
    """
    m = _fraction(margin)
    report = limit_report(robot, reference, effort=effort)
    bad = report.violations(m)
    if bad:
        kinds = {e.kind for e in bad}
        fixes = []
        if kinds & {"velocity", "effort"}:
            fixes.append("make it slower (a lower frequency_hz / base_frequency_hz for a sine or "
                         "Fourier reference; a longer move_time or later waypoint times for a "
                         "quintic or spline; a longer period / ramp_time, move_time or later "
                         "times for an end-effector path, or --retime: the same path timed to "
                         "the limits)")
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
    r"""Centre (nq), amplitudes (nv) and one frequency [Hz] of a sine that uses at most
    keep = 1 - ``margin`` of each limit (what is given is kept): A_i = min(0.3, keep h_i) [rad]
    for the half range h_i, the centre q_home moved the least to keep c_i +- A_i in range,
    f = min(0.5, min_i keep v_max,i / (2 pi A_i)) [Hz], then f (then A) shrunk by 0.8 until the
    RNEA torque fits keep tau_max (docs/trajectories.md). Raises when holding still at the
    centre needs more than keep of an effort limit.
    """
    keep = 1.0 - _fraction(margin)
    names, nv = robot.joint_names, robot.nv
    home = _angles_of(robot, robot.q_home if offset is None else offset, "offset")
    A = (np.full(nv, _SINE_AMPLITUDE) if amplitude is None
         else np.abs(_per_joint(amplitude, robot, "amplitude [rad]")))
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
    f = float(np.min(keep * vmax[moving] / (2 * np.pi * A[moving]), initial=_SINE_FREQUENCY))
    tmax = robot.effort_limit
    g0 = np.abs(robot.gravity(q_centre))  # > keep * tmax is False where tmax is inf
    if offset is None and np.any(g0 > keep * tmax):  # the centre in the box whose gravity
        from scipy.optimize import Bounds, minimize  # uses the least of the effort limits

        def cost(c):  # sum_i (g_i(c) / tau_max,i)^2: an infinite limit adds 0
            return float(np.sum((robot.gravity(robot.from_angles(c)) / tmax) ** 2))

        centre = minimize(cost, centre, method="L-BFGS-B", bounds=Bounds(*box)).x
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
