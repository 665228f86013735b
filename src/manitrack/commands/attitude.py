"""``manitrack attitude``: attitude tracking of a rigid body on SO(3) (Section 6).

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

import functools

import numpy as np

from manitrack.commands._common import add_command, progress_enabled
from manitrack.commands.curved_common import (
    DEFAULT_INERTIA,
    add_common_arguments,
    add_reference_arguments,
    check_common,
    compare_runs,
    execute,
    inertia_matrix,
    initial_angle,
    parse_vector,
    realism_of,
    unit_vector,
)
from manitrack.errors import GainError

ERRORS = ("trace", "exponential", "gibbs", "quaternion", "vector_quaternion", "quaternion_half")
REFERENCES = {"rest": "constant", "spin": "constant rate about a tilted axis",
              "tumble": "three sinusoidal rotations, a generic manoeuvre"}
#: linearised stiffness K -> paper gain, per error function (module docstring)
_FROM_STIFFNESS = {
    "trace": lambda K: K / 2.0,
    "exponential": np.sqrt,
    "gibbs": lambda K: 2.0 * np.sqrt(K),
    "quaternion": np.sqrt,
    "vector_quaternion": lambda K: 0.5 * np.sqrt(K),
    "quaternion_half": lambda K: 2.0 * np.sqrt(K),
}


def register(subparsers) -> None:
    p = add_command(subparsers, "attitude", description=__doc__,
                    help="attitude tracking of a rigid body on SO(3) (Section 6)")
    p.add_argument("--error", choices=ERRORS, default="trace",
                   help="error function: trace tr(Kp(I - e)) or a Remark 12 scaling")
    p.add_argument("--transport", choices=("L", "R"), default="R", help="tau_L or tau_R")
    p.add_argument("--kp", default=None,
                   help="paper gain: Kp of the trace function [N m/rad] or kp of Remark 12's "
                   "1/2 (kp s(theta))^2 [sqrt(N m)]; scalar, or 'a,b,c' = diag(Kp) (trace with "
                   "tau_R only)")
    p.add_argument("--stiffness", type=float, default=4.0,
                   help="linearised stiffness K [N m/rad] used when --kp is not given")
    p.add_argument("--kd", default="3.0", help="Kd [N m s/rad]: scalar or 'a,b,c'")
    p.add_argument("--inertia", default=DEFAULT_INERTIA,
                   help="body inertia [kg m^2]: 'Ixx,Iyy,Izz' or 'Ixx,Iyy,Izz,Ixy,Ixz,Iyz'")
    add_reference_arguments(p, REFERENCES, initial_error_deg=60.0,
                            help="angle of e(0) = r(0)^T q(0) [deg]")
    p.add_argument("--axis", default=None, help="axis of e(0) 'x,y,z' (random if omitted)")
    p.add_argument("--initial-rate-error", default="0,0,0",
                   help="edot(0) [rad/s], body frame")
    p.add_argument("--compare", action="store_true",
                   help="run every error function with tau_L and tau_R on one manoeuvre")
    add_common_arguments(p, command="attitude")
    p.set_defaults(func=run)


def build_error(name: str, kp_text: str | None, stiffness: float):
    """The error function of ``name`` with the gain from --kp or --stiffness."""
    from manitrack.geometry.so3 import ScaledAngleError, TraceError

    if kp_text is None:
        if not (np.isfinite(stiffness) and stiffness > 0):
            raise GainError(f"--stiffness must be > 0 [N m/rad], got {stiffness}")
        kp = float(_FROM_STIFFNESS[name](stiffness))
        return TraceError(kp) if name == "trace" else ScaledAngleError(kp, name)
    v = parse_vector(kp_text, (1, 3), "--kp")
    if name == "trace":
        return TraceError(float(v[0]) if len(v) == 1 else np.diag(v))
    if len(v) != 1:
        raise GainError(f"--kp {kp_text}: the {name!r} error function takes a scalar gain "
                        "(Remark 12); matrix gains need --error trace --transport R")
    return ScaledAngleError(float(v[0]), name)


def run(args) -> int:
    from manitrack.controllers.attitude import AttitudeController
    from manitrack.geometry.so3 import TauL, TauR, exp
    from manitrack.plants.rigid_body import MujocoRigidBody, NumpyRigidBody, check_inertia
    from manitrack.simulate import simulate
    from manitrack.trajectories.attitude import attitude_reference

    check_common(args)
    J = check_inertia(inertia_matrix(args.inertia))
    Kd = parse_vector(args.kd, (1, 3), "--kd")
    Kd = float(Kd[0]) if len(Kd) == 1 else np.diag(Kd)
    ref = attitude_reference(args.reference, args.speed)
    angle = initial_angle(args)
    axis = unit_vector(args.axis, "--axis", np.random.default_rng(args.seed))
    de = parse_vector(args.initial_rate_error, (3,), "--initial-rate-error")
    s0 = ref.sample(0.0)
    q0 = s0.r @ exp(angle * axis)
    plant_cls = MujocoRigidBody if args.plant == "mujoco" else NumpyRigidBody
    pairs = ([(n, tr) for n in ERRORS for tr in ("L", "R")] if args.compare
             else [(args.error, args.transport)])
    kp = None if args.compare else args.kp  # --compare: every function from --stiffness

    def one(error_name, transport_name, progress: bool):
        err = build_error(error_name, kp, args.stiffness)
        ctrl = AttitudeController(err, TauL() if transport_name == "L" else TauR(), Kd, J)
        omega0 = ctrl.transport.apply(q0, s0.r, s0.r_dot) + de
        meta = {"error_function": err.describe(), "transport": ctrl.transport.name,
                "reference": args.reference, "initial_axis": axis.tolist(), "seed": args.seed,
                "inertia_kg_m2": J.tolist()}
        return simulate(plant_cls(J, args.dt_control), ctrl, ref, duration=args.duration,
                        dt_control=args.dt_control, q0=q0, v0=omega0, meta=meta,
                        progress=progress and progress_enabled(args), log_every=args.log_every,
                        **realism_of(args))

    def runs():
        return compare_runs([(f"{n}+tau_{tr}", functools.partial(one, n, tr))
                             for n, tr in pairs], _extra, 24)

    title = (f"attitude ({args.reference}), e(0) = {args.initial_error_deg:g} deg"
             + (f", K = {args.stiffness:g} N m/rad" if args.compare else ""))
    return execute(args, command="attitude", case=args.reference, title=title, runs=runs)


def _extra(ro) -> dict:
    return {k: ro.meta.get(k) for k in ("initial_error_deg", "transport", "error_function")}
