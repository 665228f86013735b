r"""Excitation design: a Fourier excitation that makes the base regressor well conditioned.

The excitation is a :class:`~manitrack.trajectories.joint.FourierSeries` about the robot's
home q0 (Swevers, Ganseman, Tukel, de Schutter and Van Brussel 1997), with L harmonics of
w = 2 pi f_base and f_base = k / T for the duration T (k periods, f_base near 0.1 Hz):

    theta_i(t) = q0_i + sum_l [ a_il/(w l) sin(w l t) - b_il/(w l) cos(w l t) ]

It starts at rest: theta_dot_i(0) = sum_l a_il = 0 and theta_ddot_i(0) = sum_l w l b_il = 0
hold by construction (a_i1 and b_i1 follow from the others), and it returns to rest after
each period. The coefficients minimise

    log cond(W_s(a, b)) + mu sum softplus(20 (rho - 0.85)) / 20

with W_s the column-scaled stacked base regressor on a grid of one period, rho each sample's
fraction of a position, velocity, acceleration or effort limit (effort from RNEA along the
path) and mu = 10; L-BFGS-B with finite differences, from the seeded random start of
:meth:`FourierSeries.random`. The result is scaled about q0 until every limit holds with the
margin of :func:`~manitrack.trajectories.joint.check_limits` (positions and velocities scale
with the factor, accelerations with it too, efforts nearly).

Acceleration limits: URDFs carry none; ``acceleration_limit`` [rad/s^2] (default 10 per
joint) stands in for the arm's. ``max_amplitude`` [rad] (default 1) bounds |theta_i - q0_i| like
a position limit, so that the motion stays near the working posture (the method checks no
collisions, with the arm itself or the floor).
"""

from __future__ import annotations

import numpy as np

from manitrack.errors import ManitrackError
from manitrack.identify.regressor import (
    Layout,
    base_columns,
    regressor,
    scaled_condition,
    single_threaded,
    urdf_theta,
)
from manitrack.model.robot import RobotModel, joint_ranges
from manitrack.trajectories.joint import FourierSeries, check_limits


def _coefficients(free: np.ndarray, nv: int, L: int) -> tuple[np.ndarray, np.ndarray]:
    """a, b (nv, L) from the free ones (harmonics 2..L), so that the motion starts at rest."""
    fa, fb = free.reshape(2, nv, L - 1)
    a = np.concatenate([-fa.sum(axis=1, keepdims=True), fa], axis=1)
    ls = np.arange(2, L + 1)
    b = np.concatenate([-(fb * ls).sum(axis=1, keepdims=True), fb], axis=1)
    return a, b


def _ratios(robot: RobotModel, series: FourierSeries, grid: np.ndarray, acc_limit: np.ndarray,
            theta: np.ndarray, max_amplitude: float, layout: Layout, friction_velocity: float
            ) -> tuple[np.ndarray, np.ndarray]:
    """(W, rho): the regressor of ``layout`` on ``grid`` and each sample's fraction of every
    limit (position about the centre, velocity, acceleration, RNEA effort)."""
    q, v, a = series.angles(grid)
    parts = [np.abs(v) / robot.velocity_limit, np.abs(a) / acc_limit,
             np.abs(q - series.center_angles) / max_amplitude]
    for iv, _, mid, half in joint_ranges(robot.pin_model):
        parts.append(np.abs(q[:, [iv]] - mid) / half)
    W, _ = regressor(layout, q, v, a, friction_velocity=friction_velocity)
    tau = (W[:, :len(theta)] @ theta).reshape(len(grid), -1)
    parts.append(np.abs(tau) / robot.effort_limit)
    return W, np.concatenate([p.reshape(len(grid), -1) for p in parts], axis=1)


@single_threaded
def design_excitation(robot: RobotModel, *, duration: float, rng: np.random.Generator,
                      n_harmonics: int = 5, acceleration_limit: float = 10.0,
                      max_amplitude: float = 1.0,
                      friction_velocity: float = 0.01, iterations: int = 40) -> FourierSeries:
    """The optimised excitation of ``duration`` [s] for ``robot`` (see the module docstring).

    Raises ManitrackError if no excitation of that duration fits the limits."""
    if not (np.isfinite(duration) and duration >= 5.0):
        raise ManitrackError(f"--duration {duration:g} s is too short for an excitation: give "
                             "at least 5 s (20 s is usual)")
    vel_ok = np.isfinite(robot.velocity_limit)  # the design scales motions to these
    if not vel_ok.all():
        missing = [n for n, ok in zip(robot.joint_names, vel_ok, strict=True) if not ok]
        raise ManitrackError(f"{robot.name}: joints without a velocity limit {missing}; "
                             "give [limits] velocity in the robot's TOML file")
    from scipy.optimize import minimize

    nv, L = robot.nv, int(n_harmonics)
    periods = max(1, round(duration * 0.1))
    f_base = periods / duration
    acc = np.full(nv, float(acceleration_limit))
    layout = Layout(robot, None, ("viscous", "coulomb", "armature"))
    base = base_columns(layout, rng, friction_velocity=friction_velocity)
    theta = urdf_theta(Layout(robot, None, ()))
    grid = np.linspace(0.0, 1.0 / f_base, 100, endpoint=False)
    start = FourierSeries.random(robot, rng, amplitude=0.5, n_harmonics=L,
                                 base_frequency_hz=f_base)
    free0 = np.concatenate([start.a[:, 1:].ravel(), start.b[:, 1:].ravel()])

    def series_of(free, scale=1.0):
        a, b = _coefficients(free * scale, nv, L)
        return FourierSeries(robot, robot.q_home, a, b, f_base, duration)

    def cost(free):
        W, rho = _ratios(robot, series_of(free), grid, acc, theta, max_amplitude, layout,
                         friction_velocity)
        Ws = W[:, base]
        Ws = Ws / np.maximum(np.linalg.norm(Ws, axis=0), 1e-12)
        s = np.linalg.svd(Ws, compute_uv=False)
        penalty = np.sum(np.logaddexp(0.0, 20.0 * (rho - 0.85))) / 20.0
        return float(np.log(s[0] / max(s[-1], 1e-12)) + 10.0 * penalty)

    res = minimize(cost, free0, method="L-BFGS-B", options={"maxiter": iterations,
                                                             "maxfun": iterations * 200})
    free = res.x if res.fun < cost(free0) else free0
    fine = np.linspace(0.0, duration, max(2001, int(duration * 100) + 1))
    for scale in 0.9 ** np.arange(40):
        series = series_of(free, scale)
        rho = _ratios(robot, series, fine[::4], acc, theta, max_amplitude, layout,
                      friction_velocity)[1]
        if rho.max() < 0.9:
            try:
                check_limits(robot, series.sample(fine))
            except ManitrackError:
                continue
            return series
    raise ManitrackError(f"no excitation of {duration:g} s fits {robot.name}'s limits from "
                         "its home configuration; check the limits in the robot's TOML file")


def excitation_table(robot: RobotModel, series: FourierSeries, rate_hz: float = 100.0
                     ) -> tuple[list[str], np.ndarray]:
    """(header, rows) of ``excitation.csv``: t, q_1..q_n (joint angles [rad]) at ``rate_hz``."""
    t = np.arange(int(round(series.duration * rate_hz)) + 1) / rate_hz
    theta = series.angles(t)[0]
    return ["t", *(f"q_{i}" for i in range(1, robot.nv + 1))], np.column_stack([t, theta])


def excitation_condition(robot: RobotModel, series: FourierSeries, rng: np.random.Generator,
                         friction_velocity: float = 0.01) -> float:
    """The scaled condition number of the stacked base regressor along the excitation (0.05 s
    grid), the figure the design minimises."""
    layout = Layout(robot, None, ("viscous", "coulomb", "armature"))
    base = base_columns(layout, rng, friction_velocity=friction_velocity)
    grid = np.arange(0.0, series.duration, 0.05)
    W, _ = regressor(layout, *series.angles(grid), friction_velocity=friction_velocity)
    return scaled_condition(W[:, base])
