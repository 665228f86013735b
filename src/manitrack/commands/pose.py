"""``manitrack pose``: pose tracking of a free rigid body on SE(3) (Theorem 4.1, Sections 5-6).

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

import functools
from pathlib import Path

import numpy as np

from manitrack.commands._common import add_command, progress_enabled
from manitrack.commands.curved_common import (
    DEFAULT_INERTIA,
    TABLE_COLUMNS,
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
from manitrack.errors import ConfigurationError, GainError
from manitrack.rollout import Rollout

ERRORS = ("trace", "log")
TRANSPORT_NAMES = ("L", "R", "LxId", "RxId")
REFERENCES = {"rest": "constant", "spin": "constant-rate spin about a tilted axis along a 0.3 m "
              "circle", "tumble": "the attitude tumble along a Lissajous curve of 0.2 to 0.4 m"}
COLUMNS = (
    *TABLE_COLUMNS[:2],
    ("rms_error", "RMS |log(r^-1 q)|", "{:.2e}"),
    ("final_rotation_error_rad", "final rotation [rad]", "{:.2e}"),
    ("final_position_error_m", "final position [m]", "{:.2e}"),
    *TABLE_COLUMNS[4:],
)


def register(subparsers) -> None:
    p = add_command(subparsers, "pose", description=__doc__,
                    help="pose tracking of a free rigid body on SE(3) (Theorem 4.1)")
    p.add_argument("--error", choices=ERRORS, default="trace",
                   help="error function: trace (rotation trace + position quadratic) or log")
    p.add_argument("--transport", choices=TRANSPORT_NAMES, default=None,
                   help="tau_L, tau_R, or SO(3)'s tau_L / tau_R with the identity on position "
                        "(default: RxId for trace, R for log, each compatible with any gains)")
    p.add_argument("--kp-rot", default=None,
                   help="rotation gain [N m/rad]: Kp_rot of trace / K_ww of log, scalar or "
                   "'a,b,c'")
    p.add_argument("--kp-pos", default=None,
                   help="position gain [N/m]: Kp_pos of trace / K_vv of log, scalar or 'a,b,c'")
    p.add_argument("--stiffness", default="8,8",
                   help="linearised stiffness 'k_pos,k_rot' [N/m, N m/rad] when --kp-* are not "
                        "given")
    p.add_argument("--kd", default="10,5",
                   help="Kd: scalar, 'k_lin,k_ang' [N s/m, N m s/rad] or 6 diagonal entries")
    p.add_argument("--mass", type=float, default=3.0, help="body mass [kg]")
    p.add_argument("--inertia", default=DEFAULT_INERTIA,
                   help="rotational inertia about the centre of mass [kg m^2]: 'Ixx,Iyy,Izz' or "
                        "'Ixx,Iyy,Izz,Ixy,Ixz,Iyz'")
    p.add_argument("--com", default="0,0,0", help="centre of mass in the body frame [m]")
    add_reference_arguments(p, REFERENCES, initial_error_deg=120.0,
                            help="rotation angle of e(0) = r(0)^-1 q(0) [deg]")
    p.add_argument("--initial-position-error", type=float, default=0.5,
                   help="|p(0) - p_r(0)| [m]")
    p.add_argument("--axis", default=None,
                   help="rotation axis of e(0) 'x,y,z' (random from --seed if omitted)")
    p.add_argument("--direction", default=None,
                   help="direction of the position error 'x,y,z' in the reference's body frame "
                        "(random from --seed if omitted)")
    p.add_argument("--initial-twist-error", default="0,0,0,0,0,0",
                   help="edot(0), body frame, linear then angular [m/s, rad/s]")
    p.add_argument("--compare", action="store_true",
                   help="run every error function with every transport on one manoeuvre")
    add_common_arguments(p, command="pose")
    p.set_defaults(func=run)


def _gain3(text: str | None, default: float, name: str) -> np.ndarray:
    if text is None:
        return default * np.eye(3)
    v = parse_vector(text, (1, 3), name)
    return float(v[0]) * np.eye(3) if len(v) == 1 else np.diag(v)


def build_error(name: str, args):
    """The error function ``name`` with the gains of --kp-rot / --kp-pos or --stiffness."""
    from scipy.linalg import block_diag

    from manitrack.geometry.se3 import LogError, TraceError

    k = parse_vector(args.stiffness, (2,), "--stiffness")
    if np.any(k <= 0):
        raise GainError(f"--stiffness must be two numbers > 0 'k_pos,k_rot' [N/m, N m/rad], "
                        f"got {args.stiffness!r}")
    k_pos, k_rot = float(k[0]), float(k[1])
    if name == "trace":
        return TraceError(_gain3(args.kp_rot, k_rot / 2.0, "--kp-rot"),
                          _gain3(args.kp_pos, k_pos, "--kp-pos"))
    return LogError(block_diag(_gain3(args.kp_pos, k_pos, "--kp-pos"),
                               _gain3(args.kp_rot, k_rot, "--kp-rot")))


def _setup(args) -> dict:
    """Everything the runs share, validated before any run starts."""
    from manitrack.controllers.pose import PoseController
    from manitrack.geometry.se3 import TauRxId, TraceError, pose
    from manitrack.geometry.so3 import exp
    from manitrack.plants.free_body import MujocoFreeBody, NumpyFreeBody, spatial_inertia
    from manitrack.trajectories.pose import pose_reference

    check_common(args)
    inertia = spatial_inertia(args.mass, inertia_matrix(args.inertia),
                              parse_vector(args.com, (3,), "--com"))
    Kd = parse_vector(args.kd, (1, 2, 6), "--kd")
    Kd = float(Kd[0]) if len(Kd) == 1 else Kd
    PoseController(TraceError(1.0, 1.0), TauRxId(), Kd, inertia)  # validates Kd, inertia
    ref = pose_reference(args.reference, args.speed)
    angle = initial_angle(args)
    if not (np.isfinite(args.initial_position_error) and args.initial_position_error >= 0):
        raise ConfigurationError(f"--initial-position-error must be >= 0 [m], got "
                                 f"{args.initial_position_error}")
    rng = np.random.default_rng(args.seed)
    axis = unit_vector(args.axis, "--axis", rng)
    direction = unit_vector(args.direction, "--direction", rng)
    de = parse_vector(args.initial_twist_error, (6,), "--initial-twist-error")
    s0 = ref.sample(0.0)
    e0 = pose(exp(angle * axis), args.initial_position_error * direction)
    plant_cls = MujocoFreeBody if args.plant == "mujoco" else NumpyFreeBody
    return {"inertia": inertia, "Kd": Kd, "ref": ref, "s0": s0, "q0": s0.r @ e0, "de": de,
            "plant_cls": plant_cls, "axis": axis, "direction": direction}


def _one(args, error_name: str, transport_name: str, setup: dict, progress: bool) -> Rollout:
    from manitrack.controllers.pose import PoseController
    from manitrack.geometry.se3 import TRANSPORTS
    from manitrack.simulate import simulate

    err = build_error(error_name, args)
    ctrl = PoseController(err, TRANSPORTS[transport_name](), setup["Kd"], setup["inertia"])
    s0, q0 = setup["s0"], setup["q0"]
    v0 = ctrl.transport.apply(q0, s0.r, s0.r_dot) + setup["de"]
    meta = {"error_function": err.describe(), "transport": ctrl.transport.name,
            "reference": args.reference, "initial_axis": setup["axis"].tolist(),
            "initial_direction": setup["direction"].tolist(), "seed": args.seed,
            "mass_kg": float(setup["inertia"].mass), "spatial_inertia": ctrl.metric_batch(
                q0).tolist()}
    ro = simulate(setup["plant_cls"](setup["inertia"], args.dt_control), ctrl, setup["ref"],
                  duration=args.duration, dt_control=args.dt_control, q0=q0, v0=v0,
                  progress=progress and progress_enabled(args), meta=meta,
                  log_every=args.log_every, **realism_of(args))
    return Rollout(arrays={**ro.arrays,
                           "rotation_error": ctrl.space.rotation_error_batch(ro.r, ro.q),
                           "position_error": ctrl.space.position_error_batch(ro.r, ro.q)},
                   meta=ro.meta)


def plot_pose_errors(folder: Path, curves: dict[str, Rollout], title: str) -> list[str]:
    """pose_error.png: rotation [rad] and position [m] errors against time on log scales."""
    from manitrack.report import _save_png, pyplot

    plt = pyplot()

    fig, axes = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for ax, key, ylabel in zip(axes, ("rotation_error", "position_error"),
                               ("rotation error [rad]", "position error [m]"), strict=True):
        for name, ro in curves.items():
            ax.semilogy(ro.t, np.maximum(ro.arrays[key], 1e-16),
                        label=name + (" (diverged)" if ro.diverged else ""))
        ax.set_ylabel(ylabel)
        ax.grid(True, which="both", alpha=0.3)
    axes[1].set_xlabel("t [s]")
    axes[0].set_title(title)
    axes[0].legend(fontsize=7)
    return [_save_png(fig, folder / "pose_error.png")]  # inside the folder being built


def run(args) -> int:
    setup = _setup(args)
    pairs = ([(n, tr) for n in ERRORS for tr in TRANSPORT_NAMES] if args.compare
             else [(args.error, args.transport or {"trace": "RxId", "log": "R"}[args.error])])

    def runs():
        return compare_runs([(f"{n}+tau_{tr}", functools.partial(_one, args, n, tr, setup))
                             for n, tr in pairs], _extra, 16)

    title = (f"pose, e(0) = {args.initial_error_deg:g} deg and {args.initial_position_error:g} "
             f"m, stiffness {args.stiffness}")
    return execute(args, command="pose", case=args.reference, title=title, runs=runs,
                   columns=COLUMNS, plots=plot_pose_errors)


def _extra(ro: Rollout) -> dict:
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
