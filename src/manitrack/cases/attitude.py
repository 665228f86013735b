"""The attitude case: attitude tracking of a rigid body on SO(3) (Section 6).

Examples::

    manitrack attitude --error trace --transport R --kp 3,4,5 --initial-error-deg 170
    manitrack attitude --error gibbs --transport L --plant mujoco --out results/gibbs --json
    manitrack attitude --compare --initial-error-deg 40 --out results/attitude-compare

Gains: ``--kp`` is the paper's gain of the chosen error function (Kp of the trace function,
scalar or diagonal "a,b,c"; kp of Remark 12's 1/2 (kp s(theta))^2). Without ``--kp``,
``--stiffness K`` [N m/rad] picks for every error function the gain whose linearisation at the
identity is phi ~ 1/2 K theta^2, so that a comparison is fair near zero error: trace Kp = K/2,
exponential and quaternion kp = sqrt(K), gibbs and quaternion_half kp = 2 sqrt(K),
vector_quaternion kp = sqrt(K)/2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from manitrack.cases import _common as common
from manitrack.errors import GainError
from manitrack.experiment import param

ERRORS = ("trace", "exponential", "gibbs", "quaternion", "vector_quaternion", "quaternion_half")
REFERENCES = {"rest": "constant", "spin": "constant rate about a tilted axis",
              "tumble": "three sinusoidal rotations, a generic manoeuvre"}
#: linearised stiffness K -> paper gain kp = c sqrt(K): c per Remark 12 scaling (module docstring;
#: trace: Kp = K/2)
_SQRT_K = {"exponential": 1.0, "gibbs": 2.0, "quaternion": 1.0, "vector_quaternion": 0.5,
           "quaternion_half": 2.0}

LAW_KEYS = ("error", "transport")

@dataclass(frozen=True)
class Experiment(common.CurvedExperiment):
    """An attitude run (or, with ``compare``, every error function with tau_L and tau_R)."""

    error: str = param("trace", "error function: trace tr(Kp(I - e)) or a Remark 12 scaling",
                       choices=ERRORS, what="error function")
    transport: str = param("R", "tau_L or tau_R", choices=("L", "R"), what="transport")
    kp: tuple[float, ...] | None = param(
        None, "paper gain: Kp of the trace function [N m/rad] or kp of Remark 12's 1/2 (kp "
        "s(theta))^2 [sqrt(N m)]; scalar, or 'a,b,c' = diag(Kp) (trace with tau_R only) "
        "(default: from --stiffness)", sizes=(1, 3), range=(0.0, 1e9, "open"))
    stiffness: float = param(4.0, "linearised stiffness K [N m/rad] used when --kp is not given",
                             unit="N m/rad", range=common.POSITIVE)
    kd: tuple[float, ...] = param((3.0,), "Kd [N m s/rad]: scalar or 'a,b,c'", sizes=(1, 3),
                                  range=(0.0, 1e9, "open"))
    inertia: tuple[float, ...] = param(
        common.DEFAULT_INERTIA, "body inertia [kg m^2]: 'Ixx,Iyy,Izz' or 'Ixx,Iyy,Izz,Ixy,Ixz,Iyz'",
        sizes=(3, 6), range=(-1e6, 1e6))
    reference: str = common.reference_field(REFERENCES)
    initial_error_deg: float = param(60.0, "angle of e(0) = r(0)^T q(0) [deg]", unit="deg",
                                     range=(0.0, 180.0))
    axis: tuple[float, ...] | None = param(None, "axis of e(0) 'x,y,z' (random if omitted)",
                                           sizes=(3,))
    initial_rate_error: tuple[float, ...] = param((0.0, 0.0, 0.0), "edot(0) [rad/s], body frame",
                                                  sizes=(3,), unit="rad/s", range=(-1e3, 1e3))
    compare: bool = param(False, "run every error function with tau_L and tau_R on one "
                          "manoeuvre")

    def laws(self) -> list[tuple[str, str]]:
        """(error function, transport) of each run."""
        return ([(n, tr) for n in ERRORS for tr in ("L", "R")] if self.compare
                else [(self.error, self.transport)])


def build_error(name: str, kp: tuple[float, ...] | None, stiffness: float):
    """The error function of ``name`` with the gain ``kp``, or the one of ``stiffness``."""
    from manitrack.geometry.so3 import ScaledAngleError, TraceError

    if kp is None:
        k = stiffness / 2.0 if name == "trace" else float(_SQRT_K[name] * np.sqrt(stiffness))
        return TraceError(k) if name == "trace" else ScaledAngleError(k, name)
    if name == "trace":
        return TraceError(common.gain(kp))
    if len(kp) != 1:
        raise GainError(f"--kp {','.join(f'{k:g}' for k in kp)}: the {name!r} error function "
                        "takes a scalar gain (Remark 12); matrix gains need --error trace "
                        "--transport R")
    return ScaledAngleError(float(kp[0]), name)


def plan(exp: Experiment, say=None) -> common.Plan:
    """Each run of ``exp`` as (label, run(progress) -> Rollout), checked as far as can be
    before simulating."""
    from manitrack.controllers.attitude import AttitudeController
    from manitrack.geometry import so3
    from manitrack.plants.rigid_body import MujocoRigidBody, NumpyRigidBody, check_inertia
    from manitrack.trajectories.attitude import attitude_reference

    J = check_inertia(common.inertia_matrix(exp.inertia))
    Kd = common.gain(exp.kd)
    ref = attitude_reference(exp.reference, exp.speed)
    axis = common.unit_vector(exp.axis, "--axis", np.random.default_rng(exp.seed))
    s0 = ref.sample(0.0)
    q0 = s0.r @ so3.exp(np.radians(exp.initial_error_deg) * axis)
    plant_cls = MujocoRigidBody if exp.plant == "mujoco" else NumpyRigidBody
    kp = None if exp.compare else exp.kp  # compare: every function from the stiffness

    def one(law, label, progress: bool):
        err = build_error(law[0], kp, exp.stiffness)
        ctrl = AttitudeController(err, so3.TauL() if law[1] == "L" else so3.TauR(), Kd, J)
        omega0 = ctrl.transport.apply(q0, s0.r, s0.r_dot) + np.asarray(exp.initial_rate_error)
        return common.simulate_run(exp, plant_cls(J, exp.dt_control), ctrl, ref, q0, omega0,
                                   progress, error_function=err.describe(), label=label,
                                   transport=ctrl.transport.name, initial_axis=axis.tolist(),
                                   inertia_kg_m2=J.tolist())

    return common.plan_of(exp, one)


labels = common.labels
run_experiment = common.runner(plan)
extra = common.meta_fields("initial_error_deg", "transport", "error_function")
__all__ = ["Experiment", "LAW_KEYS", "extra", "labels", "plan", "run_experiment"]
