"""Flags of ``manitrack run`` and ``manitrack compare``: one per Experiment field, same name.

Switches come in pairs (``--saturate`` / ``--no-saturate``) so that a flag can turn off what a
``--config`` file turns on. Flags default to None so that a ``--config`` file's value shows
through; the defaults shown in
the help are the Experiment's. To add a flag: add the Experiment field (experiment.py, with its
SPEC row) and one ``add_argument`` here whose dest is the field's name.
"""

from __future__ import annotations

import argparse
import json

from manitrack.commands._common import (
    add_output_args,
    add_robot_args,
    check_one_robot,
    floats,
)
from manitrack.controllers import CONTROLLERS
from manitrack.errors import ConfigurationError
from manitrack.experiment import FIELDS, Experiment, load_experiment_file
from manitrack.trajectories import REFERENCE_KINDS


def _json_object(text: str) -> dict:
    try:
        value = json.loads(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"not JSON ({exc}): {text!r}; write e.g. "
                                         '\'{"amplitude": 0.2}\'') from None
    return value  # its type is checked by Experiment (trajectory_params)


def parse_gains(items: list[str]) -> dict:
    """["augmented-pd:kp=100,80:kd=20,16"] -> {"augmented-pd": {"kp": (100, 80), "kd": ...}}."""
    out: dict = {}
    for item in items:
        law, _, rest = item.partition(":")
        fields = dict(part.partition("=")[::2] for part in rest.split(":") if part)
        if law not in CONTROLLERS or set(fields) != {"kp", "kd"}:
            raise ConfigurationError(
                f"--gains {item!r}: write LAW:kp=VALUES:kd=VALUES with LAW one of "
                f"{', '.join(CONTROLLERS)} and VALUES one number or one per joint, e.g. "
                "--gains computed-torque:kp=400:kd=40"
            )
        if law in out:
            raise ConfigurationError(f"--gains gives {law!r} twice")
        try:
            out[law] = {k: floats(v) for k, v in fields.items()}
        except argparse.ArgumentTypeError as exc:
            raise ConfigurationError(f"--gains {item!r}: {exc}") from None
    return out


def add_experiment_args(p: argparse.ArgumentParser, *, command: str) -> None:
    d = Experiment()
    g = p.add_argument_group("robot and plant")
    g.add_argument("--config", help="TOML experiment file; its keys are these flags' names "
                   "(payload, plant_damping, ...), flags win")
    add_robot_args(g, default=d.robot)
    g.add_argument("--plant", choices=["mujoco", "pinocchio"], help="the simulated robot: MuJoCo "
                   f"(an independent engine) or Pinocchio's ABA (default: {d.plant})")
    g.add_argument("--integrator", help="plant integrator (mujoco: euler, implicitfast, rk4; "
                   "pinocchio: semi-implicit-euler, rk4; default euler / semi-implicit-euler)")
    g = p.add_argument_group("reference and gains")
    g.add_argument("--trajectory", choices=list(REFERENCE_KINDS),
                   help="a joint reference, or an end-effector path (ee-*) turned into joints by "
                   f"IK (default: {d.trajectory})")
    g.add_argument("--trajectory-params", type=_json_object,
                   help='JSON object of reference parameters, e.g. \'{"amplitude": 0.2}\' '
                   "(default: the reference's own)")
    g.add_argument("--retime", action="store_true", default=None,
                   help="time the reference's path to 90%% of the URDF's velocity and effort "
                   "limits (TOPP-RA); the run lasts the retimed duration")
    # numbers are checked by Experiment (one message naming the key, for flags and TOML alike)
    g.add_argument("--duration", type=float, help=f"simulated time [s] (default: {d.duration:g})")
    g.add_argument("--dt-control", type=float,
                   help=f"control period [s] (default: {d.dt_control:g})")
    g.add_argument("--dt-plant", type=float,
                   help="plant step [s] (default: the control period)")
    g.add_argument("--omega-n", type=float,
                   help="natural frequency of the error dynamics [rad/s] (default: 20; not "
                   "with --kp/--kd)")
    g.add_argument("--zeta", type=float, help="damping ratio (default: 1)")
    g.add_argument("--kp", type=floats, help="explicit Kp for every law: one value or one per "
                   "joint, in the law's units (torque [N m/rad] for augmented-pd, pd-gravity; "
                   "acceleration [1/s^2] for computed-torque) (default: from --omega-n)")
    g.add_argument("--kd", type=floats, help="explicit Kd, as --kp ([N m s/rad] or [1/s]) "
                   "(default: from --omega-n and --zeta)")
    g.add_argument("--gains", dest="gains_flags", action="append", metavar="LAW:kp=..:kd=..",
                   help="explicit gains of one law in its own units, e.g. "
                   "augmented-pd:kp=100:kd=20 or computed-torque:kp=400:kd=40 (repeatable; "
                   "default: from --omega-n)")
    g.add_argument("--compensate-damping", action=argparse.BooleanOptionalAction,
                   help="cancel the URDF's joint damping D qdot in the laws (default: iff "
                   "--plant-damping)")
    g.add_argument("--no-damping-compensation", dest="compensate_damping", action="store_const",
                   const=False, help=argparse.SUPPRESS)  # the 0.1.0 spelling
    g.add_argument("--compensate-friction", action=argparse.BooleanOptionalAction,
                   help="cancel the plant's Coulomb friction as it applies it (MuJoCo: the inverse "
                        "of its frictionloss constraint; Pinocchio: F tanh(qdot / 1e-3 rad/s))")
    g.add_argument("--initial-error", type=floats,
                   help="e(0) [rad]: one value = its norm, in a random direction drawn from "
                   f"--seed; or one value per joint (default: {d.initial_error})")
    g.add_argument("--initial-velocity", type=floats,
                   help="qdot(0) [rad/s], one value or one per joint (default: r_dot(0))")
    g.add_argument("--seed", type=int, help="seed of every random draw, an integer >= 0 "
                   "(default: 0)")
    g.add_argument("--log-every", type=int, metavar="N",
                   help="log every N-th control step, for long runs (default: 1: every step)")
    g.add_argument("--allow-unstable", action=argparse.BooleanOptionalAction,
                   help="run even if the sampled closed loop is predicted unstable")
    g = p.add_argument_group("adaptive-pd and augmented-pid")
    g.add_argument("--adapt", choices=["all", "payload"],
                   help="adaptive-pd: adapt every link's inertial parameters or only those of an "
                   "unknown payload at --adapt-frame (default: all)")
    g.add_argument("--adapt-frame", help="frame the adapted payload is attached to "
                   "(default: the end-effector frame)")
    g.add_argument("--adaptation-rate", type=float, help="[1/s] decay rate of the fastest "
                   "parameter mode under the default Gamma (default: 2)")
    g.add_argument("--adaptation-gain", type=floats, help="explicit diagonal Gamma: one value "
                   "or one per adapted parameter [param^2 / (N m rad)] (default: set from "
                   "--adaptation-rate)")
    g.add_argument("--payload-radius", type=float, help="[m] the adapted payload's mass lies "
                   "within this sphere about its frame (default: 0.2)")
    g.add_argument("--ki", type=floats, help="augmented-pid: explicit per-joint integral gain "
                   "[N m / (rad s)] (default: --integral-rate x Kp)")
    g.add_argument("--integral-rate", type=float, help="augmented-pid: Ki = this x Kp [1/s] "
                   "(default: 4, or half the largest stable rate where 4 is unstable)")
    g = p.add_argument_group("mismatch and realism (all off by default)")
    g.add_argument("--payload", type=float, help="[kg] point mass at the end effector, plant "
                   "only (default: 0)")
    g.add_argument("--inertia-scale", type=float,
                   help="controller's model: link masses and inertias x this (default: 1)")
    g.add_argument("--plant-damping", action=argparse.BooleanOptionalAction,
                   help="plant applies the URDF's viscous joint damping (the laws cancel it as "
                   "the plant integrates it, unless --no-compensate-damping)")
    g.add_argument("--plant-friction", action=argparse.BooleanOptionalAction,
                   help="plant applies the URDF's Coulomb joint friction")
    g.add_argument("--saturate", action=argparse.BooleanOptionalAction,
                   help="clip torques at the effort limits")
    g.add_argument("--noise-q", type=float, help="[rad] std of measurement noise on q "
                   "(default: 0)")
    g.add_argument("--noise-qdot", type=float, help="[rad/s] std of measurement noise on qdot "
                   "(default: 0)")
    g.add_argument("--delay", action=argparse.BooleanOptionalAction, help="one-period torque delay")
    g.add_argument("--model-urdf", help="the controllers' model (e.g. manitrack identify's "
                   "identified.urdf); the plant stays the robot's, --inertia-scale is ignored "
                   "(default: the robot's own model)")
    g.add_argument("--realistic", action="store_true",
                   help="shorthand for a realistic mismatch: 1 kg payload, controller inertias "
                   "x 0.9, plant damping and friction, saturation, noise 1e-4 rad / 1e-3 rad/s")
    add_output_args(p, command=command)


REALISTIC = {
    "payload": 1.0,
    "inertia_scale": 0.9,
    "plant_damping": True,
    "plant_friction": True,
    "typical_losses": True,  # the same on every arm: typical values where the URDF has none
    "saturate": True,
    "noise_q": 1e-4,
    "noise_qdot": 1e-3,
}


def experiment_from_args(args, *, controllers: tuple[str, ...] | None, command: str,
                         default_controllers: tuple[str, ...] | None = None) -> Experiment:
    """The Experiment of the flags over the ``--config`` file over the defaults."""
    check_one_robot(args)
    values: dict = {} if default_controllers is None else {"controllers": default_controllers}
    if args.config:
        values.update(load_experiment_file(args.config, command))
    if getattr(args, "realistic", False):
        values.update(REALISTIC)
    for key, value in vars(args).items():
        if key in FIELDS and value is not None:
            values[key] = tuple(value) if isinstance(value, list) else value
    if isinstance(values.get("initial_error"), tuple) and len(values["initial_error"]) == 1:
        values["initial_error"] = values["initial_error"][0]  # one value is the norm
    if getattr(args, "gains_flags", None):
        values["gains"] = {**values.get("gains", {}), **parse_gains(args.gains_flags)}
    if controllers is not None:
        values["controllers"] = controllers
    return Experiment(**values)
