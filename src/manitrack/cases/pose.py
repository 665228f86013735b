"""The pose case: pose tracking of a free rigid body on SE(3) (Theorem 4.1, Sections 5-6).

Examples::

    manitrack pose --error trace --transport RxId --initial-error-deg 170 --kp-rot 3,4,5
    manitrack pose --error log --transport R --plant mujoco --out results/pose-log --json
    manitrack pose --compare --json

Error functions (geometry/se3.py): ``trace`` = tr(Kp_rot (I - R_r^T R)) + 1/2 (p - p_r)^T
Kp_pos (p - p_r) (valid on all of SE(3)); ``log`` = 1/2 x^T K x, x = log(r^-1 q), K =
diag(Kp_pos, Kp_rot) (rotation error below 180 deg). Transports: ``L`` (edot = xi - xi_r),
``R`` (edot = xi - Ad_{e^-1} xi_r), ``LxId`` / ``RxId`` (SO(3)'s tau_L / tau_R on the rotation,
the identity of R^3 on the world-frame position). Pairs that break Lemma 1's compatibility
condition are refused with the reason and the fix (``--compare`` lists them as refused).

Gains: ``--kp-rot`` / ``--kp-pos`` are the error function's gains (scalar or 'a,b,c' = a
diagonal). Without them, ``--stiffness k_pos,k_rot`` [N/m, N m/rad] picks for both error
functions the gains whose linearisation at zero error is phi ~ 1/2 (k_pos |dp|^2 + k_rot
theta^2), so that a comparison is fair near zero error: trace Kp_rot = k_rot/2, Kp_pos = k_pos;
log K = diag(k_pos I, k_rot I). Body twists and wrenches are linear then angular, body frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from manitrack.cases import _common as common
from manitrack.experiment import param
from manitrack.rollout import Rollout

ERRORS = ("trace", "log")
TRANSPORT_NAMES = ("L", "R", "LxId", "RxId")
DEFAULT_TRANSPORT = {"trace": "RxId", "log": "R"}  # each compatible with any gains
REFERENCES = {"rest": "constant", "spin": "constant-rate spin about a tilted axis along a 0.3 m "
              "circle", "tumble": "the attitude tumble along a Lissajous curve of 0.2 to 0.4 m"}

LAW_KEYS = ("error", "transport")

@dataclass(frozen=True)
class Experiment(common.CurvedExperiment):
    """A pose run (or, with ``compare``, every error function with every transport)."""

    error: str = param("trace", "error function: trace (rotation trace + position quadratic) "
                       "or log", choices=ERRORS, what="error function")
    transport: str | None = param(
        None, "tau_L, tau_R, or SO(3)'s tau_L / tau_R with the identity on position (default: "
        "RxId for trace, R for log, each compatible with any gains)", choices=TRANSPORT_NAMES,
        what="transport")
    kp_rot: tuple[float, ...] | None = param(
        None, "rotation gain [N m/rad]: Kp_rot of trace / K_ww of log, scalar or 'a,b,c' "
        "(default: from --stiffness)", sizes=(1, 3), range=(0.0, 1e9, "open"))
    kp_pos: tuple[float, ...] | None = param(
        None, "position gain [N/m]: Kp_pos of trace / K_vv of log, scalar or 'a,b,c' (default: "
        "from --stiffness)", sizes=(1, 3), range=(0.0, 1e9, "open"))
    stiffness: tuple[float, ...] = param(
        (8.0, 8.0), "linearised stiffness 'k_pos,k_rot' [N/m, N m/rad] when --kp-* are not "
        "given", sizes=(2,), range=(0.0, 1e9, "open"))
    kd: tuple[float, ...] = param((10.0, 5.0), "Kd: scalar, 'k_lin,k_ang' [N s/m, N m s/rad] "
                                  "or 6 diagonal entries", sizes=(1, 2, 6),
                                  range=(-1e9, 1e9))  # (the sign: the law's (A4) check)
    mass: float = param(3.0, "body mass [kg]", unit="kg", range=(0.0, 1e6, "open"))
    inertia: tuple[float, ...] = param(
        common.DEFAULT_INERTIA, "rotational inertia about the centre of mass [kg m^2]: "
        "'Ixx,Iyy,Izz' or 'Ixx,Iyy,Izz,Ixy,Ixz,Iyz'", sizes=(3, 6), range=(-1e6, 1e6))
    com: tuple[float, ...] = param((0.0, 0.0, 0.0), "centre of mass in the body frame [m]",
                                   sizes=(3,), unit="m", range=(-1e3, 1e3))
    reference: str = common.reference_field(REFERENCES)
    initial_error_deg: float = param(120.0, "rotation angle of e(0) = r(0)^-1 q(0) [deg]",
                                     unit="deg", range=(0.0, 180.0))
    initial_position_error: float = param(0.5, "|p(0) - p_r(0)| [m]", unit="m", range=(0.0, 1e3))
    axis: tuple[float, ...] | None = param(
        None, "rotation axis of e(0) 'x,y,z' (random from --seed if omitted)", sizes=(3,))
    direction: tuple[float, ...] | None = param(
        None, "direction of the position error 'x,y,z' in the reference's body frame (random "
        "from --seed if omitted)", sizes=(3,))
    initial_twist_error: tuple[float, ...] = param(
        (0.0,) * 6, "edot(0), body frame, linear then angular [m/s, rad/s]", sizes=(6,))
    compare: bool = param(False, "run every error function with every transport on one "
                          "manoeuvre")

    def laws(self) -> list[tuple[str, str]]:
        """(error function, transport) of each run."""
        if self.compare:
            return [(n, tr) for n in ERRORS for tr in TRANSPORT_NAMES]
        return [(self.error, self.transport or DEFAULT_TRANSPORT[self.error])]


def _gain3(v: tuple[float, ...] | None, default: float) -> np.ndarray:
    """The 3x3 gain of ``v`` (scalar or diagonal), ``default`` x I if None."""
    return np.eye(3) * (default if v is None else common.gain(v))


def build_error(name: str, exp: Experiment):
    """The error function ``name`` with the gains kp_rot / kp_pos, or those of the stiffness."""
    from scipy.linalg import block_diag

    from manitrack.geometry.se3 import LogError, TraceError

    k_pos, k_rot = exp.stiffness
    if name == "trace":
        return TraceError(_gain3(exp.kp_rot, k_rot / 2.0), _gain3(exp.kp_pos, k_pos))
    return LogError(block_diag(_gain3(exp.kp_pos, k_pos), _gain3(exp.kp_rot, k_rot)))


def plan(exp: Experiment, say=None) -> common.Plan:
    """Each run of ``exp`` as (label, run(progress) -> Rollout), the shared pieces validated
    before any run starts."""
    from manitrack.controllers.pose import PoseController
    from manitrack.geometry import se3, so3
    from manitrack.plants.free_body import MujocoFreeBody, NumpyFreeBody, spatial_inertia
    from manitrack.trajectories.pose import pose_reference

    inertia = spatial_inertia(exp.mass, common.inertia_matrix(exp.inertia), np.asarray(exp.com))
    Kd = float(exp.kd[0]) if len(exp.kd) == 1 else np.asarray(exp.kd)
    PoseController(se3.TraceError(1.0, 1.0), se3.TauRxId(), Kd, inertia)  # validates Kd, inertia
    ref = pose_reference(exp.reference, exp.speed)
    rng = np.random.default_rng(exp.seed)
    axis = common.unit_vector(exp.axis, "--axis", rng)
    direction = common.unit_vector(exp.direction, "--direction", rng)
    s0 = ref.sample(0.0)
    q0 = s0.r @ se3.pose(so3.exp(np.radians(exp.initial_error_deg) * axis),
                     exp.initial_position_error * direction)
    plant_cls = MujocoFreeBody if exp.plant == "mujoco" else NumpyFreeBody

    def one(law: tuple[str, str], label: str, progress: bool) -> Rollout:
        err = build_error(law[0], exp)
        ctrl = PoseController(err, se3.TRANSPORTS[law[1]](), Kd, inertia)
        v0 = ctrl.transport.apply(q0, s0.r, s0.r_dot) + np.asarray(exp.initial_twist_error)
        ro = common.simulate_run(
            exp, plant_cls(inertia, exp.dt_control), ctrl, ref, q0, v0, progress,
            error_function=err.describe(), transport=ctrl.transport.name, label=label,
            initial_axis=axis.tolist(), initial_direction=direction.tolist(),
            mass_kg=float(inertia.mass), spatial_inertia=ctrl.metric_batch(q0).tolist())
        return Rollout(arrays={**ro.arrays,
                               "rotation_error": se3.rotation_error(ro.q, ro.r),
                               "position_error": se3.position_error(ro.q, ro.r)},
                       meta=ro.meta)

    return common.plan_of(exp, one)


labels = common.labels
run_experiment = common.runner(plan)


def extra(ro: Rollout) -> dict:
    """The pose keys beside compute_metrics': ``rms_error`` (RMS of |log(r^-1 q)|, metres and
    radians combined), the final rotation [rad] and position [m] errors (RMS over the last 5% of
    the run, as ``final_error_rad``), the last ones, and the initial ones."""
    from manitrack.metrics import time_rms

    return {"rms_error": time_rms(ro.t, ro.error),
            "final_rotation_error_rad": time_rms(ro.t, ro.rotation_error, final=True),
            "final_position_error_m": time_rms(ro.t, ro.position_error, final=True),
            "last_rotation_error_rad": float(ro.rotation_error[-1]),
            "last_position_error_m": float(ro.position_error[-1]),
            **{k: ro.meta[k] for k in ("initial_rotation_error_deg", "initial_position_error_m")}}


__all__ = ["Experiment", "LAW_KEYS", "extra", "labels", "plan", "run_experiment"]
