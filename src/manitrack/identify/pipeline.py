r"""From a joint log to identified parameters: :func:`identify`.

Steps: preprocess the log (:mod:`manitrack.identify.log`), split off the held-out part (the
last ``heldout`` fraction of the time), stack the regressor of the fit part
(:mod:`manitrack.identify.regressor`), keep the rows (sample k, joint i) with |v_i(t_k)| >=
``min_velocity`` (slower, a dry friction sticks: Coulomb's F sign(v) does not hold there), check
that they excite every base parameter, estimate the physically consistent parameters
(:mod:`manitrack.identify.estimate`), once more without the rows whose residual exceeds
``OUTLIER_MADS`` robust deviations of their joint's, and predict the held-out torques (every
sample) with the identified model and with the URDF's own:

    RMSE_i = sqrt(mean_k (tau_f,i(t_k) - tau_hat,i(t_k))^2)   over the held-out samples

(tau_f the filtered measured torque; the URDF's model includes its <dynamics> damping,
Coulomb friction and armature, the identified one its own and the offsets).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pinocchio as pin

from manitrack.errors import ManitrackError
from manitrack.identify.estimate import Estimate, consistent, solve
from manitrack.identify.log import JointLog, Samples, log_summary, preprocess
from manitrack.identify.regressor import (
    JOINT_TERMS,
    Layout,
    base_columns,
    payload_map,
    regressor,
    scaled_condition,
    single_threaded,
    urdf_theta,
)
from manitrack.model.robot import RobotModel

#: the scaled condition number above which the log does not determine the base parameters
MAX_CONDITION = 1e5
MIN_DURATION_S = 5.0  # [s] of filtered samples in the fit part
#: a row whose residual is over this many robust deviations (1.4826 median |residual|) of its
#: joint's is refitted without: the stuck phases of a constraint-based Coulomb friction
OUTLIER_MADS = 4.0


@dataclass(frozen=True)
class Options:
    params: str = "all"  # "all" or "payload"
    frame: str | None = None  # payload mode: the frame it is attached to (default: the EE)
    cutoff_hz: float = 5.0  # [Hz] the zero-phase low-pass filter's cut-off (10x 0.5 Hz)
    heldout: float = 0.3  # fraction of the log's time held out (the last part)
    regularisation: float = 1.0  # lambda, the weight of the URDF's values
    friction_velocity: float = 0.01  # [rad/s] v_s of the smooth sign tanh(v / v_s)
    min_velocity: float = 0.2  # [rad/s] a joint's rows slower than this are not fitted
    offset: bool | None = None  # a torque offset per joint; default: for non-manitrack logs

    def __post_init__(self) -> None:
        if self.params not in ("all", "payload"):
            raise ManitrackError(f"--params {self.params!r}: choose all or payload")
        if self.frame is not None and self.params != "payload":
            raise ManitrackError("--frame is the payload's frame: it needs --params payload")
        for name, lo, hi in (("cutoff_hz", 0, np.inf), ("heldout", 0, 0.9),
                             ("friction_velocity", 0, np.inf)):
            value = getattr(self, name)
            if not (np.isfinite(value) and lo < value <= hi):
                raise ManitrackError(f"--{name.replace('_', '-')} {value!r} must be in "
                                     f"({lo}, {hi:g}]")
        for name in ("regularisation", "min_velocity"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ManitrackError(f"--{name.replace('_', '-')} {value!r} must be >= 0")


@dataclass(frozen=True, eq=False)
class Identification:
    """What :func:`identify` found; ``theta`` in ``layout``'s order, ``std`` its std."""

    robot: RobotModel
    layout: Layout
    options: Options
    theta: np.ndarray
    std: np.ndarray
    theta_urdf: np.ndarray
    base: np.ndarray
    condition_number: float
    heldout: Samples
    predicted: np.ndarray  # (N, nv) held-out torque of the identified model [N m]
    nominal: np.ndarray  # (N, nv) of the URDF's model
    info: dict[str, Any] = field(default_factory=dict)

    def bodies(self) -> list[np.ndarray]:
        """The 10 parameters of each body the estimate covers (every joint's, or the payload)."""
        return [self.theta[10 * b:10 * b + 10] for b in range(self.layout.n_bodies)]

    @property
    def physically_consistent(self) -> bool:
        return all(consistent(pi) for pi in self.bodies())

    def rmse(self, predicted: np.ndarray) -> dict[str, Any]:
        err = self.heldout.tau - predicted
        per = np.sqrt(np.mean(err**2, axis=0))
        return {"overall": float(np.sqrt(np.mean(err**2))),
                **{n: float(x) for n, x in zip(self.robot.joint_names, per, strict=True)}}

    def model_theta(self) -> np.ndarray:
        """Every body's 10 parameters, friction and armature of the identified model (payload
        mode: the URDF's bodies with the payload added)."""
        robot = self.robot
        full = Layout(robot, None, ("viscous", "coulomb", "armature"))
        out = urdf_theta(full)
        if self.layout.payload_frame:
            j, A = payload_map(robot, self.layout.payload_frame)
            out[10 * (j - 1):10 * j] += A @ self.theta[:10]
        else:
            out[:10 * robot.nv] = self.theta[:10 * robot.nv]
        for t in ("viscous", "coulomb", "armature"):
            if t in self.layout.terms:
                out[full.term(t)] = self.theta[self.layout.term(t)]
        return out


@single_threaded
def identify(robot: RobotModel, log: JointLog, options: Options, rng: np.random.Generator
             ) -> Identification:
    """Identify ``robot``'s parameters from ``log`` (see the module docstring)."""
    offset = (not log.manitrack) if options.offset is None else options.offset
    frame = (options.frame or robot.ee_frame) if options.params == "payload" else None
    terms = (JOINT_TERMS[:3] if frame is None else ()) + (("offset",) if offset else ())
    layout = Layout(robot, frame, terms)
    vs = options.friction_velocity
    samples = preprocess(log, cutoff_hz=options.cutoff_hz, friction_velocity=vs)
    fit, held = samples.split(options.heldout)
    fit_seconds = len(fit.t) * fit.dt
    if fit_seconds < MIN_DURATION_S or len(held.t) < 10:
        needed = MIN_DURATION_S / (1.0 - options.heldout) + 6.0 / options.cutoff_hz
        raise ManitrackError(
            f"--log {log.source} is too short: {fit_seconds:.1f} s of filtered samples to fit "
            f"(after the held-out {options.heldout:.0%} and the filter's ends), at least "
            f"{MIN_DURATION_S:g} s are needed, i.e. a log of {needed:.1f} s or more; record 20 s "
            "of the designed excitation (manitrack identify --design --duration 20)")
    step = max(1, int(1.0 / (10.0 * options.cutoff_hz * fit.dt)))  # 10 samples per cut-off
    fit = fit.subset(np.arange(len(fit.t)) % step == 0)
    W, known = regressor(layout, fit.q, fit.v, fit.a, friction_velocity=vs, sign=fit.sign)
    moving = np.abs(fit.v).reshape(-1) >= options.min_velocity  # rows of the joints in motion
    W, tau = W[moving], fit.tau.reshape(-1)[moving] - known[moving]
    joint = np.tile(np.arange(robot.nv), len(fit.t))[moving]
    if not moving.any():
        raise ManitrackError(f"--log {log.source}: no joint moves faster than --min-velocity "
                             f"{options.min_velocity:g} rad/s in the part to fit; record an "
                             "excitation that moves every joint, or lower --min-velocity")
    base = base_columns(layout, rng, friction_velocity=vs)
    names = layout.names()
    Wb = W[:, base]
    cond = scaled_condition(Wb)
    if not np.isfinite(cond) or cond > MAX_CONDITION:
        raise ManitrackError(unexcited_message(Wb, [names[k] for k in base], cond,
                                               log.source, fit_seconds))
    theta0 = urdf_theta(layout)
    start = theta0.copy()
    if frame:  # the URDF has no payload: start from a 0.5 kg ball of radius 5 cm at the frame
        start[:10] = pin.Inertia.FromSphere(0.5, 0.05).toDynamicParameters()
    rows = np.ones(len(tau), bool)
    for _ in range(2):  # fit; refit without the rows the fit leaves over OUTLIER_MADS
        est: Estimate = solve(layout, W[rows], tau[rows], theta0, joint=joint[rows], base=base,
                              regularisation=options.regularisation, x0_theta=start)
        res = np.abs(tau - W @ est.theta)
        mad = [np.median(res[joint == j]) if np.any(joint == j) else 0.0
               for j in range(robot.nv)]
        outliers = int(len(tau) - rows.sum())
        rows = res <= OUTLIER_MADS * 1.4826 * np.asarray(mad)[joint]  # 1.4826 MAD: sigma
    Wh, known_h = regressor(layout, held.q, held.v, held.a, friction_velocity=vs,
                            sign=held.sign)
    predicted = (Wh @ est.theta + known_h).reshape(len(held.t), -1)
    nominal = nominal_torque(robot, held, vs)
    info = {"log": log_summary(log), "samples_fit": int(len(fit.t)),
            "samples_heldout": int(len(held.t)), "pieces": samples.pieces,
            "rows_slow": int(np.sum(~moving)), "rows_outliers": outliers,
            "uniform_step_s": samples.dt, "fit_decimation": step, "offset": offset,
            "base_parameters": len(base), "parameters": layout.size,
            "solver_evaluations": est.iterations, "torque_noise_Nm": est.sigma.tolist()}
    return Identification(robot, layout, options, est.theta, est.std, theta0, base, cond, held,
                          predicted, nominal, info)


def nominal_torque(robot: RobotModel, s: Samples, friction_velocity: float) -> np.ndarray:
    """The URDF's model along samples: RNEA + armature a + D v + F LP(tanh(v / v_s)) [N m]."""
    layout = Layout(robot, None, ("viscous", "coulomb", "armature"))
    W, _ = regressor(layout, s.q, s.v, s.a, friction_velocity=friction_velocity, sign=s.sign)
    return (W @ urdf_theta(layout)).reshape(len(s.t), -1)


def unexcited_message(Wb: np.ndarray, names: list[str], cond: float, source: str,
                      seconds: float) -> str:
    """Which base parameters the log leaves undetermined (the weakest right singular
    directions of the scaled base regressor), and what to record instead."""
    Ws = Wb / np.maximum(np.linalg.norm(Wb, axis=0), 1e-300)
    _, s, Vt = np.linalg.svd(Ws, full_matrices=False)
    weak = np.flatnonzero(s < s[0] / MAX_CONDITION)
    leads = sorted({names[int(np.argmax(np.abs(Vt[k])))] for k in weak} or
                   {names[int(np.argmax(np.abs(Vt[-1])))]})
    return (f"--log {source} does not excite the arm enough to identify it ({seconds:.1f} s, "
            f"condition number {cond:.3g} of the scaled base regressor, limit "
            f"{MAX_CONDITION:.0e}; rows of joints slower than --min-velocity are not fitted): "
            f"unidentifiable from it: {', '.join(leads)}. Record at least "
            "20 s of an excitation that moves every joint (manitrack identify --design "
            "--duration 20 writes one), or identify only a payload (--params payload)")
