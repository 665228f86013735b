"""``manitrack pointing``: tracking on the sphere S^2 with Lemma 2's law (Section 7).

Examples::

    manitrack pointing --kp 4 --kd 3 --initial-error-deg 150 --reference tumble
    manitrack pointing --plant mujoco --out results/pointing --json
    manitrack pointing --compare --kp 1,4,16 --initial-error-deg 120

With --compare, every cross term (paper, covariant) runs with every --kp of a comma list, on one
manoeuvre, into one results folder.

Before running, the command reports whether the initial condition satisfies Lemma 2's gain
condition kp > |edot(0)|^2 / (pi^2 - dist(q(0), r(0))^2); q(0) = -r(0) is refused.
"""

from __future__ import annotations

import functools
import sys

import numpy as np

from manitrack.commands._common import add_command, progress_enabled
from manitrack.commands.curved_common import (
    TABLE_COLUMNS,
    add_common_arguments,
    add_reference_arguments,
    check_common,
    compare_runs,
    execute,
    initial_angle,
    parse_vector,
    realism_of,
    unit_vector,
)
from manitrack.errors import ConfigurationError

CROSS_TERMS = ("paper", "covariant")
COLUMNS = (*TABLE_COLUMNS[:-2], ("lemma2_satisfied", "Lemma 2", "{}"), TABLE_COLUMNS[-1])


def register(subparsers) -> None:
    p = add_command(subparsers, "pointing", help="pointing on S^2 (Section 7, Lemma 2)",
                    description=__doc__)
    p.add_argument("--kp", default="4", help="kp [1/s^2] (unit point mass); with --compare a "
                   "comma list")
    p.add_argument("--kd", type=float, default=3.0, help="Kd [1/s]")
    p.add_argument("--cross-term", choices=CROSS_TERMS, default="paper",
                   help="Lemma 2's <<omega,q>>[q,qdot] or the exact covariant [q, tau r_dot]")
    add_reference_arguments(p, {"rest": "a fixed direction", "circle": "a small circle at "
                                "constant speed", "tumble": "the attitude tumble applied to a "
                                "tilted vector"}, initial_error_deg=90.0,
                            help="dist(q(0), r(0)) [deg], in [0, 180)")
    p.add_argument("--direction", default=None,
                   help="tangent direction at r(0) 'x,y,z' along which q(0) is placed "
                        "(random if omitted)")
    p.add_argument("--initial-rate-error", default="0,0,0",
                   help="edot(0) [1/s]; its normal part at q(0) is removed")
    p.add_argument("--compare", action="store_true",
                   help="run both cross terms with every --kp on one manoeuvre")
    add_common_arguments(p, command="pointing")
    p.set_defaults(func=run)


def initial_point(r0: np.ndarray, angle_rad: float, direction: np.ndarray) -> np.ndarray:
    """The point at distance ``angle_rad`` from r0 along the tangent ``direction``."""
    u = direction - float(direction @ r0) * r0
    if np.linalg.norm(u) < 1e-9:
        raise ConfigurationError("--direction is parallel to r(0); pick a direction tangent "
                                 "to the sphere at r(0)")
    u /= np.linalg.norm(u)
    return np.cos(angle_rad) * r0 + np.sin(angle_rad) * u


def run(args) -> int:
    from manitrack.controllers.pointing import PointingController
    from manitrack.plants.sphere import MujocoSphere, NumpySphere
    from manitrack.simulate import simulate
    from manitrack.trajectories.sphere import sphere_reference

    check_common(args)
    angle = initial_angle(args)
    if args.initial_error_deg >= 180 - 1e-9:
        raise ConfigurationError("q(0) = -r(0) (initial error 180 deg): Lemma 2 excludes "
                                 "antipodal initial conditions; use an error below 180 deg")
    if "," in args.kp and not args.compare:
        raise ConfigurationError(f"--kp {args.kp}: one gain per run; add --compare to run each "
                                 "gain of a comma list")
    kps = parse_vector(args.kp, tuple(range(1, 9)) if args.compare else (1,), "--kp")
    ref = sphere_reference(args.reference, args.speed)
    s0 = ref.sample(0.0)
    d = unit_vector(args.direction, "--direction", np.random.default_rng(args.seed))
    q0 = initial_point(s0.r, angle, d)
    de = parse_vector(args.initial_rate_error, (3,), "--initial-rate-error")
    de = de - float(de @ q0) * q0
    plants = {"mujoco": MujocoSphere, "numpy": NumpySphere}
    out = sys.stderr if args.json else sys.stdout
    cases = [(float(kp), ct) for kp in kps
             for ct in (CROSS_TERMS if args.compare else (args.cross_term,))]
    ctrls = {case: PointingController(case[0], args.kd, case[1]) for case in cases}  # checks

    def run_one(kp, cross, progress):
        ctrl = ctrls[kp, cross]
        v0 = ctrl.transport.apply(q0, s0.r, s0.r_dot) + de
        cond = ctrl.check_initial(q0, v0, s0)
        print(f"kp={kp:g}+{cross}: Lemma 2 gain condition kp = {cond.kp:g} "
              f"{'>' if cond.satisfied else '<='} |edot(0)|^2/(pi^2 - dist^2) = "
              f"{cond.kp_min:.4g}: "
              f"{'satisfied' if cond.satisfied else 'NOT satisfied (no guarantee)'}", file=out)
        return simulate(plants[args.plant](args.dt_control), ctrl, ref,
                        duration=args.duration, dt_control=args.dt_control, q0=q0, v0=v0,
                        log_every=args.log_every, progress=progress and progress_enabled(args),
                        **realism_of(args),
                        meta={"reference": args.reference, "seed": args.seed,
                              "cross_term": cross})

    def runs():
        return compare_runs([(f"kp={kp:g}+{ct}", functools.partial(run_one, kp, ct))
                             for kp, ct in cases], _extra, 16)

    return execute(args, command="pointing", case=args.reference, runs=runs, columns=COLUMNS,
                   title=f"pointing ({args.reference}), dist(q(0), r(0)) = "
                   f"{args.initial_error_deg:g} deg")


def _extra(ro) -> dict:
    return {k: ro.meta.get(k) for k in ("initial_error_deg", "lemma2_satisfied", "lemma2_kp_min",
                                         "cross_term")}
