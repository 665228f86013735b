r"""End-effector references for arms: a pose path X_target(t) in SE(3) (position p [m],
rotation R, in the base frame), turned into joints by IK. Paths: ``ee-circle``
(:class:`CirclePath`), ``ee-line``, ``ee-waypoints`` and ``ee-file`` (:class:`SplinePath`).
:class:`EETrajectory` meets the path at IK knots every ``ik_dt`` [s] (pink ``solve_ik``) and
interpolates them by one quintic spline per joint (scipy, k = 5):

    r(t) = spline(t),   r_dot(t) = spline'(t),   r_ddot(t) = spline''(t),

exact derivatives of one C4 function for the feedforward of eq. (5.1). See docs/ee-tasks.md.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from manitrack.arrays import readonly as _ro
from manitrack.errors import TrajectoryError, positive
from manitrack.geometry.so3 import angle, matrix_to_quat, quat_to_matrix
from manitrack.geometry.so3 import exp as so3_exp
from manitrack.geometry.so3 import log as so3_log
from manitrack.model.robot import RobotModel, joint_ranges
from manitrack.trajectories.files import read_table
from manitrack.trajectories.joint import (
    JointTrajectory,
    _positive_scalar,
    angles_to_configurations,
    held,
    knot_times,
    reference_params,
)

CSV_COLUMNS = ("t", "x", "y", "z", "qw", "qx", "qy", "qz")
REFUSE_MISS = 1e-5  # [m] and [rad]: a knot pose missed by more than this is refused
IK_TOLERANCE = 1e-8  # [m] and [rad]: the IK iterates a knot until its pose error is below this
MAX_ITERATIONS = 20  # pink solves a knot may take (10 times that for the first knot)
QUAT_TOL = 1e-3  # |q| may differ from 1 by this much (rounding in a CSV file); else refused


def _vec3(value: Any, name: str) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TrajectoryError(f"{name} must be 3 numbers [m], got {value!r}") from exc
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise TrajectoryError(f"{name} must be 3 finite numbers (x, y, z) [m], got {value!r}")
    return v


def _quat_to_matrix(quat: Any, name: str) -> np.ndarray:
    """Rotation matrix of a quaternion (qw, qx, qy, qz); refuses non-unit ones."""
    q = np.asarray(quat, dtype=float)
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        raise TrajectoryError(f"{name} must be 4 finite numbers (qw, qx, qy, qz), got {quat!r}")
    n = float(np.linalg.norm(q))
    if abs(n - 1.0) > QUAT_TOL:
        raise TrajectoryError(
            f"{name} = {q.tolist()} has norm {n:.6g}, not 1 (tolerance {QUAT_TOL:g}): give a unit "
            "quaternion (qw, qx, qy, qz), e.g. divide it by its norm"
        )
    return quat_to_matrix(q)  # normalised


# ---------------------------------------------------------------------- paths
class EEPath:
    """An end-effector pose path in the base frame: ``poses(t)`` gives positions (N, 3) [m] and
    rotations (N, 3, 3) on the time grid t [s]; the last pose is held after ``duration`` [s]."""

    duration: float

    def describe(self) -> dict[str, Any]:
        return {"path": type(self).__name__, "duration_s": self.duration}


class CirclePath(EEPath):
    r"""A circle p(t) = c + rho (cos theta u + sin theta v), started smoothly from rest.

    u, v: orthonormal vectors of the plane (n = u x v its normal), rho = ``radius`` [m]. The angle
    theta(t) = theta_0 + omega integral_0^t s(t'/T_r) dt', omega = 2 pi / ``period``, with the
    quintic smoothstep s ramping the rate from 0 to omega over ``ramp_time`` T_r [s]; so
    theta(t) = theta_0 + omega (t - T_r / 2) after the ramp. Rotation: R(t) = R0 (``"hold"``), or
    R(t) = exp((theta - theta_0) n^) R0 (``"follow"``: the tool turns with the path about n).
    """

    def __init__(self, centre, radius: float, u, v, R0, *, period: float, ramp_time: float,
                 duration: float, theta0: float = 0.0, orientation: str = "hold"):
        self.c = _vec3(centre, "centre")
        self.rho = _positive_scalar(radius, "radius", "[m]")
        self.u, self.v = np.asarray(u, float), np.asarray(v, float)
        self.n = np.cross(self.u, self.v)
        self.R0 = np.asarray(R0, float)
        self.period = _positive_scalar(period, "period", "[s]")
        self.ramp = positive(ramp_time, "ramp_time", "[s]", error=TrajectoryError, zero=True)
        if orientation not in ("hold", "follow"):
            raise TrajectoryError(
                f"orientation must be 'hold' (keep the start rotation) or 'follow' (turn with the "
                f"path), got {orientation!r}"
            )
        self.orientation = orientation
        self.theta0 = float(theta0)
        self.duration = _positive_scalar(duration, "duration", "[s]")

    def poses(self, t):
        w = 2 * np.pi / self.period
        t = np.maximum(np.asarray(t, float), 0.0)
        s = np.clip(np.divide(t, self.ramp, out=np.ones_like(t), where=self.ramp > 0), 0.0, 1.0)
        # integral_0^s (10 x^3 - 15 x^4 + 6 x^5) dx = 5/2 s^4 - 3 s^5 + s^6 (0 without a ramp)
        ramp_part = self.ramp * (2.5 * s**4 - 3 * s**5 + s**6)
        th = self.theta0 + w * (ramp_part + np.maximum(t - self.ramp, 0.0))
        p = self.c + self.rho * (np.cos(th)[:, None] * self.u + np.sin(th)[:, None] * self.v)
        R = (np.broadcast_to(self.R0, (len(th), 3, 3)).copy() if self.orientation == "hold"
             else so3_exp(np.outer(th - self.theta0, self.n)) @ self.R0)
        return p, R

    def describe(self):
        return {**super().describe(), "centre": self.c.tolist(), "radius_m": self.rho,
                "normal": self.n.tolist(), "period_s": self.period, "ramp_time_s": self.ramp,
                "orientation": self.orientation}


class SplinePath(EEPath):
    r"""Poses at times, joined by C4 quintic splines at rest (zero velocity and acceleration) at
    both ends: p(t) through p_k, and R(t) = R_0 exp(w(t)) with w through w_k = log(R_0^T R_k)
    (every rotation within 180 deg of the first). Holds the first and last poses outside."""

    def __init__(self, times, positions, rotations, *, source: str = "waypoints"):
        from scipy.interpolate import make_interp_spline

        t = knot_times(times, f"{source}: the pose times")
        P = np.asarray(positions, float)
        Rs = np.asarray(rotations, float)
        self.R_first = Rs[0]
        w = so3_log(self.R_first.T @ Rs)
        if np.any(np.linalg.norm(w, axis=1) > np.pi - 1e-3):
            k = int(np.argmax(np.linalg.norm(w, axis=1)))
            raise TrajectoryError(
                f"{source}: the rotation at t = {t[k]:g} s is "
                f"{np.degrees(np.linalg.norm(w[k])):.1f} deg from the first one; keep every "
                "rotation within 180 deg of the first pose's (add intermediate poses)"
            )
        bc = ([(1, np.zeros(6)), (2, np.zeros(6))], [(1, np.zeros(6)), (2, np.zeros(6))])
        self._spline = make_interp_spline(t, np.hstack([P, w]), k=5, bc_type=bc)
        self.t0, self.duration = float(t[0]), float(t[-1])
        self.n_poses = t.size
        self.source = source

    def poses(self, t):
        tc = np.clip(np.asarray(t, float), self.t0, self.duration)
        y = self._spline(tc)
        R = self.R_first @ so3_exp(y[:, 3:])
        return y[:, :3], R

    def describe(self):
        return {**super().describe(), "n_poses": self.n_poses, "source": self.source}


def read_pose_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Times (K,) [s], positions (K, 3) [m] and rotations (K, 3, 3) of a file of poses (CSV,
    Parquet or .npz: :func:`~manitrack.trajectories.files.read_table`), columns
    ``t,x,y,z,qw,qx,qy,qz`` (any order; line 2 of a CSV is the first pose). Bad columns,
    times or quaternions are refused with the line and the fix."""
    path = Path(path)
    cols = read_table(path, "pose file")
    missing = [c for c in CSV_COLUMNS if c not in cols]
    unknown = [c for c in cols if c not in CSV_COLUMNS]
    if missing or unknown:
        raise TrajectoryError(
            f"pose file {path.name}: columns {list(cols)}; expected exactly "
            f"{','.join(CSV_COLUMNS)} (any order)"
            f"{'; missing ' + ', '.join(missing) if missing else ''}"
            f"{'; unknown ' + ', '.join(unknown) if unknown else ''}. Fix the header line."
        )
    data = np.stack([cols[c] for c in CSV_COLUMNS], axis=1)
    rotations = [_quat_to_matrix(row[4:8], f"pose file {path.name}, line {k + 2}: quaternion")
                 for k, row in enumerate(data)]
    knot_times(data[:, 0], f"pose file {path.name}: times", line=2)
    return data[:, 0], data[:, 1:4], np.stack(rotations)


# ---------------------------------------------------------------------- workspace helpers
def arm_reach(robot: RobotModel, frame: str | None = None) -> float:
    """[m] sum of the distances between consecutive joint origins (and the frame) at home: a
    bound of how far the end effector gets from the first joint, the default paths' scale."""
    m = robot.pin_model
    d = m.createData()
    pin.framesForwardKinematics(m, d, robot.q_home)
    fid = _frame_id(robot, robot.ee_frame if frame is None else frame)
    pts = [d.oMi[j].translation for j in range(1, m.njoints)] + [d.oMf[fid].translation]
    return float(np.sum(np.linalg.norm(np.diff(np.array(pts), axis=0), axis=1)))


def _frame_id(robot: RobotModel, frame: str) -> int:
    return robot._frame_id(frame, TrajectoryError, ". Pass one of them as the 'frame' parameter "
                           f"(default {robot.ee_frame!r})")


def _plane_axes(plane: Any, home_p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal (u, v) spanning the plane of a circle (or the line direction u)."""
    named = {"xy": [0, 1], "yz": [1, 2], "xz": [0, 2]}  # the base frame's axes
    if plane is None or plane == "front":
        # the vertical plane facing the robot: normal = horizontal direction base -> home pose
        d = np.array([home_p[0], home_p[1], 0.0])
        d = d / np.linalg.norm(d) if np.linalg.norm(d) > 1e-6 else np.array([1.0, 0.0, 0.0])
        u = np.cross(np.array([0.0, 0.0, 1.0]), d)
        return u, np.array([0.0, 0.0, 1.0])
    if isinstance(plane, str):
        if plane not in named:
            raise TrajectoryError(
                f"plane {plane!r}: give 'front' (default: vertical, facing the robot), 'xy', "
                "'yz', 'xz', or a normal vector [nx, ny, nz] (base frame)"
            )
        return tuple(np.eye(3)[named[plane]])
    n = _vec3(plane, "plane normal")
    if np.linalg.norm(n) < 1e-9:
        raise TrajectoryError("the plane normal must not be zero")
    n = n / np.linalg.norm(n)
    a = np.eye(3)[int(np.argmin(np.abs(n)))]
    u = np.cross(n, a)
    u /= np.linalg.norm(u)
    return u, np.cross(n, u)


# ---------------------------------------------------------------------- IK
@dataclass(frozen=True)
class IKReport:
    """How well and how fast the IK met the path (on the path, not at the knots only); the
    summary's ``ik_*`` keys (:meth:`EETrajectory.describe`)."""

    max_error_mm: float  # max |p(FK(r(t))) - p_target(t)| on a 2 ms grid [mm]
    max_error_deg: float  # max rotation angle of R_target^T R(FK(r(t))) on that grid [deg]
    knot_error_mm: float  # max position error at the knots (the IK's convergence) [mm]
    time_s: float  # [s] wall time of the IK and the spline
    solves: int  # pink solves in total
    knots: int
    dt_s: float  # [s] knot spacing


def _describe_pose(p: np.ndarray, R: np.ndarray) -> str:
    rpy = np.degrees(pin.rpy.matrixToRpy(R))
    return (f"p = ({p[0]:.4f}, {p[1]:.4f}, {p[2]:.4f}) m, roll-pitch-yaw = "
            f"({rpy[0]:.1f}, {rpy[1]:.1f}, {rpy[2]:.1f}) deg")


class EETrajectory(JointTrajectory):
    """A joint reference that makes the end effector ``frame`` follow ``path`` (see the module).

    ``knots`` from -3 ``ik_dt`` to 3 ``ik_dt`` past the end (why: docs/trajectories.md), each met
    to IK_TOLERANCE by pink (daqp; a frame task, a posture task towards home in the first step
    only, the joint position and velocity limits). ``ee_targets(t)`` gives the path; ``ik`` is
    the :class:`IKReport`. Refused: an unknown frame, a start far from home, an unreachable pose.
    """

    def __init__(self, robot: RobotModel, path: EEPath, *, duration: float, kind: str = "ee",
                 frame: str | None = None, ik_dt: float = 0.01, posture_cost: float = 1e-3,
                 start_tolerance_mm: float = 5.0, start_tolerance_deg: float = 2.0):
        from scipy.interpolate import make_interp_spline

        frame = robot.ee_frame if frame is None else frame
        _frame_id(robot, frame)  # refused with the frames that exist
        T = _positive_scalar(duration, "duration", "[s]")
        h = _positive_scalar(ik_dt, "ik_dt", "[s]")
        if h > 0.05:
            raise TrajectoryError(
                f"ik_dt = {h:g} s is too coarse for a smooth reference: use <= 0.05 s"
            )
        w_post = positive(posture_cost, "posture_cost", error=TrajectoryError, zero=True)
        t_wall = time.perf_counter()
        m, q_home = robot.pin_model, robot.q_home
        (p_home,), (R_home,) = robot.frame_poses(q_home[None], frame)
        p0, R0 = path.poses(np.array([0.0]))  # the arm starts at home: is the path's start there?
        d_pos = float(np.linalg.norm(p0[0] - p_home))
        d_rot = float(np.degrees(np.linalg.norm(pin.log3(R_home.T @ R0[0]))))
        if d_pos > start_tolerance_mm * 1e-3 or d_rot > start_tolerance_deg:
            raise TrajectoryError(
                f"the {kind} path starts {1e3 * d_pos:.1f} mm and {d_rot:.1f} deg from the end "
                f"effector {frame!r} at the robot's home pose "
                f"({_describe_pose(p_home, R_home)}); "
                f"the arm starts at home, so the run would begin with that initial end-effector "
                f"error (tolerance {start_tolerance_mm:g} mm, {start_tolerance_deg:g} deg). Fix: "
                "start the path at the home pose (the default centre/start do), add a first "
                "waypoint at the home pose, or raise start_tolerance_mm / start_tolerance_deg"
            )

        import pink
        from pink.limits import ConfigurationLimit, VelocityLimit
        from pink.tasks import FrameTask, PostureTask

        if T / h > 1e5:
            raise TrajectoryError(f"ik_dt = {h:g} s over {T:g} s is over 100000 IK knots: "
                                  "raise ik_dt or shorten the run")
        knots = h * np.arange(-3, int(np.ceil(T / h)) + 4)
        config = pink.Configuration(m, m.createData(), q_home.copy())
        task = FrameTask(frame, position_cost=1.0, orientation_cost=1.0)
        tasks = [task]
        if w_post > 0:
            tasks.append(PostureTask(cost=w_post))
            tasks[1].set_target(q_home)
        limits = [ConfigurationLimit(m), VelocityLimit(m)]
        Q = np.empty((len(knots), robot.nv))
        knot_err = np.empty(len(knots))
        solves = 0
        for k, (pk, Rk) in enumerate(zip(*path.poses(knots), strict=True)):
            target = pin.SE3(Rk, pk)
            task.set_target(target)
            err = task.compute_error(config)  # body twist log6(X(q)^-1 X_target) [m, rad]
            for it in range(MAX_ITERATIONS if k else 10 * MAX_ITERATIONS):
                if it and max(np.linalg.norm(err[:3]), np.linalg.norm(err[3:])) < IK_TOLERANCE:
                    break
                v = pink.solve_ik(config, tasks if it == 0 else tasks[:1], h, solver="daqp",
                                  limits=limits, safety_break=False)
                config.integrate_inplace(v, h)
                solves += 1
                err = task.compute_error(config)
            knot_err[k] = float(np.linalg.norm(err[:3]))
            if max(np.linalg.norm(err[:3]), np.linalg.norm(err[3:])) > REFUSE_MISS:
                self._refuse(robot, config.q, knots[k], target, err, frame)
            Q[k] = robot.to_angles(config.q)
        self._set(robot=robot, duration=T, path=path, frame=frame, kind=kind,
                  _spline=make_interp_spline(knots, Q, k=5), knots=_ro(knots))
        grid = np.arange(0.0, T + 1e-12, 0.002)  # the accuracy between the knots too
        p_q, R_q = robot.frame_poses(angles_to_configurations(robot, self.angles(grid)[0]), frame)
        p_t, R_t = path.poses(grid)
        self._set(ik=IKReport(
            max_error_mm=1e3 * float(np.linalg.norm(p_q - p_t, axis=1).max()),
            max_error_deg=float(np.degrees(angle(np.swapaxes(R_t, 1, 2) @ R_q).max())),
            knot_error_mm=1e3 * float(knot_err.max()), time_s=time.perf_counter() - t_wall,
            solves=solves, knots=len(knots), dt_s=h))

    @staticmethod
    def _refuse(robot, q, t, target, err, frame) -> None:
        at_limit = [  # within 0.01 rad of a limit: half - |q - mid| < 1e-2
            f"{robot.joint_names[iv]!r} ({q[iq]:.3f} rad, limits [{mid - half:.3f}, "
            f"{mid + half:.3f}])" for iv, iq, mid, half in joint_ranges(robot.pin_model)
            if half - abs(q[iq] - mid) < 1e-2
        ]
        why = (f"the joints {', '.join(at_limit)} are at their limits" if at_limit else
               "the pose is outside the reachable workspace (or through a kinematic singularity)")
        if robot.nv < 6:  # a pose has 6 coordinates: such an arm meets almost no pose path
            why += (f"; {robot.name} has {robot.nv} joints, fewer than a pose's 6: give it a "
                    "joint reference (--trajectory sine, quintic, waypoints, fourier)")
        raise TrajectoryError(
            f"the end-effector path is not reachable: at t = {t:.3f} s the target pose of "
            f"{frame!r} ({_describe_pose(target.translation, target.rotation)}) is missed by "
            f"{1e3 * np.linalg.norm(err[:3]):.3f} mm and {np.degrees(np.linalg.norm(err[3:])):.3g} "
            f"deg: {why}. Fix: make the path smaller (radius, length), move it towards the home "
            "pose, or slow it down (period, move_time)"
        )

    def angles(self, t):
        return held(self._spline, t, self.knots[0], self.knots[-1])

    def ee_targets(self, t: Any) -> tuple[np.ndarray, np.ndarray]:
        """The path: positions (N, 3) [m] and rotations (N, 3, 3) at times t [s]."""
        return self.path.poses(np.atleast_1d(np.asarray(t, float)))

    def task_arrays(self, t: Any, q: Any) -> dict[str, np.ndarray]:
        """``ee_pos`` (N, 3) [m] and ``ee_quat`` (N, 4) (qw, qx, qy, qz) of ``frame`` at the
        logged configurations q (N, nq); ``ee_pos_ref``, ``ee_quat_ref``: the path at the
        logged times t (N,) [s]."""
        pos, R_q = self.robot.frame_poses(np.asarray(q, float), self.frame)
        p_t, R_t = self.ee_targets(t)
        return {"ee_pos": pos, "ee_quat": matrix_to_quat(R_q), "ee_pos_ref": p_t,
                "ee_quat_ref": matrix_to_quat(R_t)}

    def describe(self) -> dict[str, Any]:
        return {"kind": self.kind, "frame": self.frame, **self.path.describe(),
                **{f"ik_{k}": v for k, v in asdict(self.ik).items()}}


# ---------------------------------------------------------------------- factory
_COMMON = {"frame": None, "ik_dt": 0.01, "posture_cost": 1e-3, "start_tolerance_mm": 5.0,
           "start_tolerance_deg": 2.0}

#: the parameters that take text (the others are numbers or lists of numbers)
TEXT_PARAMETERS = frozenset({"frame", "plane", "orientation", "path"})

def _or(value: Any, default: Any, name: str, unit: str = "[m]") -> Any:
    """``default`` when ``value`` is None, else ``value`` as a positive number."""
    return default if value is None else _positive_scalar(value, name, unit)


def _line_path(p, T, ph, Rh, L) -> EEPath:
    u, _ = _plane_axes("front", ph)
    if p["end"] is not None:
        end = _vec3(p["end"], "end")
    else:
        direction = u if p["direction"] is None else _vec3(p["direction"], "direction")
        if np.linalg.norm(direction) < 1e-9:
            raise TrajectoryError("direction must not be zero")
        end = ph + _or(p["length"], 0.15 * L, "length") * direction / np.linalg.norm(direction)
    R1 = Rh if p["end_quat"] is None else _quat_to_matrix(p["end_quat"], "end_quat")
    return SplinePath([0.0, _or(p["move_time"], T / 2, "move_time", "[s]")], [ph, end],
                      [Rh, R1], source="line")


def _circle_path(p, T, ph, Rh, L) -> EEPath:
    u, v = _plane_axes(p["plane"], ph)
    rho = _or(p["radius"], 0.08 * L, "radius")
    if p["centre"] is None:
        c, theta0 = ph - rho * u, 0.0
    else:
        c = _vec3(p["centre"], "centre")
        theta0 = float(np.arctan2((ph - c) @ v, (ph - c) @ u))  # its point nearest home
    return CirclePath(c, rho, u, v, Rh, period=p["period"], ramp_time=p["ramp_time"],
                      duration=T, theta0=theta0, orientation=p["orientation"])


def _waypoints_path(p, T, ph, Rh, L) -> EEPath:
    wps = p["waypoints"]
    if wps is None:  # a square of side 0.1 L in the front plane, from and back to home
        u, v = _plane_axes("front", ph)
        pts = [ph, ph + 0.1 * L * u, ph + 0.1 * L * (u + v), ph + 0.1 * L * v, ph]
        wps = np.hstack([pts, np.tile(matrix_to_quat(Rh), (len(pts), 1))])
    try:
        wps = np.asarray(wps, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TrajectoryError(f"waypoints must be rows [x, y, z, qw, qx, qy, qz]: {exc}") from exc
    if wps.ndim != 2 or wps.shape[1] != 7:
        raise TrajectoryError(
            f"waypoints has shape {wps.shape}: give rows [x, y, z, qw, qx, qy, qz] (m, unit "
            "quaternion) in the base frame"
        )
    times = np.asarray(np.linspace(0.0, 0.8 * T, len(wps)) if p["times"] is None
                       else p["times"], dtype=float)
    if times.shape != (len(wps),):
        raise TrajectoryError(
            f"times has shape {times.shape}: give one time [s] per waypoint ({len(wps)})"
        )
    rots = [_quat_to_matrix(w[3:], f"waypoint {k} quaternion") for k, w in enumerate(wps)]
    return SplinePath(times, wps[:, :3], rots, source="waypoints")


def _file_path(p, T, ph, Rh, L) -> EEPath:
    if p["path"] is None:
        raise TrajectoryError(
            "an 'ee-file' reference needs the CSV file: --trajectory-params "
            "'{\"path\": \"poses.csv\"}' (columns t,x,y,z,qw,qx,qy,qz, base frame)"
        )
    return SplinePath(*read_pose_csv(p["path"]), source=f"pose file {Path(p['path']).name}")


#: kind -> its path builder and default parameters: positions [m] in the base frame, times [s]
_PATHS = {
    "ee-line": (_line_path, {"end": None, "length": None, "direction": None, "end_quat": None,
                             "move_time": None}),
    "ee-circle": (_circle_path, {"centre": None, "radius": None, "plane": "front",
                                 "period": 4.0, "ramp_time": 0.5, "orientation": "hold"}),
    "ee-waypoints": (_waypoints_path, {"waypoints": None, "times": None}),
    "ee-file": (_file_path, {"path": None}),
}
EE_REFERENCE_KINDS: Mapping[str, Mapping[str, Any]] = {
    kind: {**_COMMON, **defaults} for kind, (_, defaults) in _PATHS.items()}


def make_ee_reference(kind: str, robot: RobotModel, *, duration: float,
                      **params: Any) -> EETrajectory:
    """Build an end-effector reference of ``kind`` for ``robot`` (see :data:`EE_REFERENCE_KINDS`).

    Every default path starts at the home pose FK(q_home), in the plane "front" (vertical, facing
    the robot), sized by :func:`arm_reach`; the defaults of each kind: docs/ee-tasks.md.
    """
    p = reference_params(EE_REFERENCE_KINDS, kind, params)
    T = _positive_scalar(duration, "duration", "[s]")
    frame = robot.ee_frame if p["frame"] is None else p["frame"]
    L = arm_reach(robot, frame)  # (an unknown frame is refused here, with the frames that exist)
    (ph,), (Rh,) = robot.frame_poses(robot.q_home[None], frame)
    path = _PATHS[kind][0](p, T, ph, Rh, L)
    return EETrajectory(robot, path, duration=T, kind=kind, frame=frame,
                        **{k: p[k] for k in _COMMON if k != "frame"})
