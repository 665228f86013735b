"""The reference factory: every kind of joint and end-effector reference by name, with defaults
fitted to the robot (:func:`make_reference`), optionally retimed to its limits."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from manitrack.errors import TrajectoryError
from manitrack.model.robot import RobotModel
from manitrack.trajectories.ee import EE_REFERENCE_KINDS, make_ee_reference
from manitrack.trajectories.files import FileTrajectory
from manitrack.trajectories.joint import (
    FIT_MARGIN,
    FourierSeries,
    JointTrajectory,
    Quintic,
    Sinusoid,
    WaypointSpline,
    _per_joint,
    _positive_scalar,
    fit_sine,
    reference_params,
)

REFERENCE_KINDS: Mapping[str, Mapping[str, Any]] = {
    # kind -> default parameters (angles [rad], frequencies [Hz], times [s]); None: built from
    # the robot's fitted sine (make_reference)
    "quintic": {"offset": None, "target": None, "move_time": None},
    "waypoints": {"amplitude": None, "waypoints": None, "times": None},
    "sine": {"amplitude": None, "frequency_hz": None, "phase": 0.0, "offset": None},
    "fourier": {"amplitude": None, "n_harmonics": 5, "base_frequency_hz": None, "center": None},
    "file": {"path": None},
    **EE_REFERENCE_KINDS,
}
#: the quintic over A in this / f [s] peaks no higher than A sin(2 pi f t) (docs/trajectories.md)
_QUINTIC_PERIODS = float(np.sqrt(10 / np.sqrt(3)) / (2 * np.pi))


def make_reference(kind: str, robot: RobotModel, *, duration: float,
                   rng: np.random.Generator | None = None, retime: bool = False,
                   **params: Any) -> JointTrajectory:
    """Build a reference of ``kind`` (:data:`REFERENCE_KINDS`) for ``robot``, around
    ``robot.q_home``, over the run length ``duration`` [s]; what is not given comes from the sine
    :func:`fit_sine` fits to the limits (the defaults of each kind: docs/trajectories.md).
    ``rng`` draws a ``fourier`` reference's coefficients; with ``retime``, the same path as fast
    as 90 % of the velocity and effort limits allow (:class:`RetimedTrajectory`).
    """
    reference = _make(kind, robot, duration, rng, params)
    if not retime:
        return reference
    from manitrack.trajectories.retime import RetimedTrajectory

    return RetimedTrajectory(reference)


def _make(kind, robot, duration, rng, params) -> JointTrajectory:
    if kind in EE_REFERENCE_KINDS:  # an end-effector path, turned into joints by IK
        return make_ee_reference(kind, robot, duration=duration, **params)
    p = reference_params(REFERENCE_KINDS, kind, params)
    T = _positive_scalar(duration, "duration", "[s]")
    if kind == "file":
        if p["path"] is None:
            raise TrajectoryError(
                "a 'file' reference needs the joint trajectory file: --trajectory-params "
                "'{\"path\": \"joints.csv\"}' (columns t, q_1..q_n or the joint names)")
        ref = FileTrajectory(robot, p["path"])
        if T > ref.duration + 1e-9:
            raise TrajectoryError(
                f"the joint trajectory file {ref.source} ends at t = {ref.duration:g} s, before "
                f"the run's end ({T:g} s): pass --duration {ref.duration:g} or less")
        return ref
    home = robot.to_angles(robot.q_home)
    if kind == "quintic":
        start, move = robot.q_home, p["move_time"]
        if p["target"] is not None:
            target = p["target"]
        elif p["offset"] is not None:
            target = robot.from_angles(home + _per_joint(p["offset"], robot, "offset [rad]"))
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
                p["amplitude"], robot, "amplitude [rad]")) * (-1.0) ** np.arange(robot.nv)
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
        c, A, f = fit_sine(robot, amplitude=amplitude)
        L = p["n_harmonics"]
        top = f / L if isinstance(L, int | np.integer) and L >= 1 else f  # random() refuses L
        centre = c if centre is None else centre
        amplitude = np.minimum(0.3, A) if amplitude is None else amplitude
        base = min(0.1, top) if base is None else base
    return FourierSeries.random(robot, rng, center=centre, amplitude=amplitude,
                                n_harmonics=p["n_harmonics"], base_frequency_hz=base, duration=T)
