r"""Retiming a joint reference to the arm's limits with TOPP-RA (the ``toppra`` package).

The path theta(s), s in [0, S] (the original's own time), is kept; TOPP-RA (Pham and Pham 2018)
finds the fastest s_dot(s) with |theta'(s) s_dot| <= keep v_max,
|M theta' s_ddot + (M theta'' + C(theta') theta') s_dot^2 + g| <= keep tau_max and s_dot <= 1
(never faster than the original), from rest to rest. s_ddot is constant between grid points,
t_k = t_{k-1} + 2 (s_k - s_{k-1}) / (s_dot_{k-1} + s_dot_k), and

    r(t) = theta(s(t)),  r_dot = theta'(s) s_dot,  r_ddot = theta''(s) s_dot^2 + theta'(s) s_ddot,

exactly on the original path. See docs/trajectories.md.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from manitrack.errors import TrajectoryError
from manitrack.trajectories.joint import JointTrajectory, held

#: fraction of every velocity and effort limit the retimed reference may use (the rest is left
#: for the feedback; check_limits refuses above 95 %)
RETIME_KEEP = 0.9


class RetimedTrajectory(JointTrajectory):
    """``original`` played along s(t) (module docstring); an end-effector reference's frame,
    path and task arrays are those of the original, at the path time s(t)."""

    def __init__(self, original: JointTrajectory, *, keep: float = RETIME_KEEP,
                 gridpoints: int = 1000):
        import toppra
        import toppra.algorithm
        import toppra.constraint
        from scipy.interpolate import PPoly

        robot, S = original.robot, original.duration

        class Path(toppra.interpolator.AbstractGeometricPath):  # (theta(s), s): see below
            dof, path_interval = robot.nv + 1, np.array([0.0, S])

            def __call__(self, ss, order=0):
                ss = np.atleast_1d(np.asarray(ss, float))
                last = (ss, np.ones_like(ss), np.zeros_like(ss))[order]
                return np.column_stack([original.angles(ss)[order], last])

        def inv_dyn(theta, v, a):
            return np.r_[robot.inverse_dynamics(robot.from_angles(theta[:-1]), v[:-1], a[:-1]), 0]

        def bounds(limit, last):  # toppra wants finite (dof, 2) bounds
            lim = np.r_[keep * np.where(np.isfinite(limit), limit, 1e9), last]
            return np.stack([-lim, lim], axis=1)

        # the extra coordinate s: its "velocity" s_dot <= 1 (never faster than the original)
        constraints = [
            toppra.constraint.JointVelocityConstraint(bounds(robot.velocity_limit, 1.0)),
            toppra.constraint.JointTorqueConstraint(inv_dyn, bounds(robot.effort_limit, 1.0),
                                                    np.zeros(robot.nv + 1))]
        for c in constraints:
            c.set_discretization_type(toppra.constraint.DiscretizationType.Interpolation)
        algo = toppra.algorithm.TOPPRA(constraints, Path(),
                                       gridpoints=np.linspace(0.0, S, gridpoints + 1))
        algo.compute_parameterization(0.0, 0.0)
        data = algo.problem_data
        if data.sd_vec is None or not np.all(np.isfinite(data.sd_vec)):
            raise TrajectoryError(
                f"--retime: TOPP-RA finds no timing of this path within {100 * keep:.0f}% of the "
                f"limits of {robot.name} ({data.return_code}): holding some point of the path "
                "needs more than the effort limits; make the path smaller or move it"
            )
        s, sd = np.asarray(data.gridpoints, float), np.maximum(np.asarray(data.sd_vec), 0.0)
        t = np.concatenate([[0.0], np.cumsum(2 * np.diff(s) / (sd[:-1] + sd[1:]))])
        sdd = np.diff(sd) / np.diff(t)  # s(t): a quadratic between grid points
        self._set(robot=robot, original=original, duration=float(t[-1]),
                  _s=PPoly(np.stack([0.5 * sdd, sd[:-1], s[:-1]]), t))

    def path_time(self, t: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """s(t), s_dot(t), s_ddot(t) [s, 1, 1/s]; s holds its ends outside [0, duration]."""
        return held(self._s, np.asarray(t, float), 0.0, self.duration)

    def angles(self, t):
        s, sd, sdd = self.path_time(t)
        theta, th_s, th_ss = self.original.angles(s)
        return theta, th_s * sd[:, None], th_ss * sd[:, None] ** 2 + th_s * sdd[:, None]

    def __getattr__(self, name: str) -> Any:  # the original's frame, path, ik, ...
        if name.startswith("_") or name == "original":
            raise AttributeError(name)
        value = getattr(self.original, name)
        if name in ("task_arrays", "ee_targets"):  # the path at the path time s(t)
            return lambda t, *q: value(self.path_time(np.atleast_1d(t))[0], *q)
        return value

    def describe(self) -> dict[str, Any]:
        return {**self.original.describe(), "retimed": True, "duration_s": self.duration,
                "original_duration_s": self.original.duration}
