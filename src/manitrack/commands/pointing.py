"""``manitrack pointing``: tracking on the sphere S^2 with Lemma 2's law (Section 7).

Examples::

    manitrack pointing --kp 4 --kd 3 --initial-error-deg 150 --reference tumble
    manitrack pointing --plant mujoco --out results/pointing --json

Before running, the command reports whether the initial condition satisfies Lemma 2's gain
condition kp > |edot(0)|^2 / (pi^2 - dist(q(0), r(0))^2); q(0) = -r(0) is refused.
"""

from __future__ import annotations

import sys

import numpy as np

from manitrack.commands._common import HelpFormatter
from manitrack.commands.curved_common import (
    add_common_arguments,
    check_common,
    finish_run,
    parse_vector,
    replay_saved,
    summarize,
)
from manitrack.errors import ConfigurationError


def register(subparsers) -> None:
    p = subparsers.add_parser("pointing", help="pointing on S^2 (Section 7, Lemma 2)",
                              description=__doc__,
                              formatter_class=HelpFormatter)
    p.add_argument("--kp", type=float, default=4.0, help="kp [1/s^2] (unit point mass)")
    p.add_argument("--kd", type=float, default=3.0, help="Kd [1/s]")
    p.add_argument("--cross-term", choices=("paper", "covariant"), default="paper",
                   help="Lemma 2's <<omega,q>>[q,qdot] or the exact covariant [q, tau r_dot]")
    p.add_argument("--reference", choices=("rest", "circle", "tumble"), default="tumble")
    p.add_argument("--speed", type=float, default=1.0, help="reference speed scale")
    p.add_argument("--initial-error-deg", type=float, default=90.0,
                   help="dist(q(0), r(0)) [deg], in [0, 180)")
    p.add_argument("--direction", default=None,
                   help="tangent direction at r(0) 'x,y,z' along which q(0) is placed "
                        "(random if omitted)")
    p.add_argument("--initial-rate-error", default="0,0,0",
                   help="edot(0) [1/s]; its normal part at q(0) is removed")
    add_common_arguments(p)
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

    if args.replay is not None:
        return replay_saved(args)
    check_common(args)
    if not (np.isfinite(args.initial_error_deg) and 0 <= args.initial_error_deg <= 180):
        raise ConfigurationError(f"--initial-error-deg must be in [0, 180), got "
                                 f"{args.initial_error_deg}")
    if args.initial_error_deg >= 180 - 1e-9:
        raise ConfigurationError("q(0) = -r(0) (initial error 180 deg): Lemma 2 excludes "
                                 "antipodal initial conditions; use an error below 180 deg")
    ctrl = PointingController(args.kp, args.kd, args.cross_term)
    ref = sphere_reference(args.reference, args.speed)
    s0 = ref.sample(0.0)
    d = parse_vector(args.direction, (3,), "--direction")
    if d is None:
        d = np.random.default_rng(args.seed).normal(size=3)
    q0 = initial_point(s0.r, np.radians(args.initial_error_deg), d)
    de = parse_vector(args.initial_rate_error, (3,), "--initial-rate-error")
    de = de - float(de @ q0) * q0
    v0 = ctrl.transport.apply(q0, s0.r, s0.r_dot) + de
    cond = ctrl.check_initial(q0, v0, s0)
    print(f"Lemma 2 gain condition: kp = {cond.kp:g} {'>' if cond.satisfied else '<='} "
          f"|edot(0)|^2/(pi^2 - dist^2) = {cond.kp_min:.4g}: "
          f"{'satisfied' if cond.satisfied else 'NOT satisfied (no guarantee)'}",
          file=sys.stderr if args.json else sys.stdout)
    plant = (MujocoSphere if args.plant == "mujoco" else NumpySphere)(args.dt)
    ro = simulate(plant, ctrl, ref, duration=args.duration, dt_control=args.dt, q0=q0, v0=v0,
                  progress=args.progress, meta={"reference": args.reference, "seed": args.seed})
    summary = summarize(ro)
    summary.update(controller=ro.meta["controller"], plant=ro.meta["plant"],
                   initial_error_deg=ro.meta["initial_error_deg"],
                   lemma2_satisfied=cond.satisfied, lemma2_kp_min=cond.kp_min)
    return finish_run(args, ro, summary)
