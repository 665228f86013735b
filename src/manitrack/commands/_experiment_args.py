"""Flags shared by ``manitrack run`` and ``manitrack compare`` (they mirror Experiment fields)."""

from __future__ import annotations

import argparse
import json

from manitrack.experiment import FIELDS, Experiment, load_experiment_file


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated numbers, got {text!r}"
        ) from None


def add_experiment_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("robot and plant")
    g.add_argument("--config", help="TOML experiment file; its keys mirror these flags, flags win")
    g.add_argument("--robot", help="registry name or example-robot-data name (default ur5)")
    g.add_argument("--urdf", help="a URDF file path instead of --robot")
    g.add_argument("--package-dir", dest="package_dirs", action="append",
                   help="folder that holds the URDF's package:// meshes (repeatable)")
    g.add_argument("--plant", choices=["mujoco", "pinocchio"])
    g.add_argument("--integrator", help="plant integrator (mujoco: euler, implicitfast, rk4; "
                   "pinocchio: semi-implicit-euler, rk4)")
    g = p.add_argument_group("reference and gains")
    g.add_argument("--trajectory", choices=["quintic", "waypoints", "sine", "fourier"])
    g.add_argument("--trajectory-params", type=json.loads,
                   help='JSON object of reference parameters, e.g. \'{"amplitude": 0.2}\'')
    g.add_argument("--duration", type=float, help="[s] (default 5)")
    g.add_argument("--dt-control", type=float, help="control period [s] (default 0.001)")
    g.add_argument("--dt-plant", type=float, help="plant step [s] (default: the control period)")
    g.add_argument("--omega-n", type=float, help="natural frequency of the error dynamics "
                   "[rad/s] (default 20)")
    g.add_argument("--zeta", type=float, help="damping ratio (default 1)")
    g.add_argument("--kp", type=_floats, help="explicit per-joint Kp, comma list, law's units")
    g.add_argument("--kd", type=_floats, help="explicit per-joint Kd, comma list, law's units")
    g.add_argument("--no-damping-compensation", dest="compensate_damping", action="store_const",
                   const=False, help="do not cancel the URDF's joint damping D qdot")
    g.add_argument("--compensate-friction", action="store_const", const=True,
                   help="add the smooth Coulomb model F tanh(qdot / 1e-3 rad/s) to the laws")
    g.add_argument("--initial-error", type=float, help="[rad] norm of the initial joint error "
                   "(random direction from --seed; default 0.05)")
    g.add_argument("--seed", type=int, help="seed of every random draw (default 0)")
    g.add_argument("--allow-unstable", action="store_const", const=True,
                   help="run even if the sampled closed loop is predicted unstable")
    g = p.add_argument_group("mismatch and realism (all off by default)")
    g.add_argument("--payload", dest="payload_kg", type=float,
                   help="[kg] point mass at the end effector, plant only")
    g.add_argument("--inertia-scale", type=float,
                   help="controller's model: link masses and inertias x this")
    g.add_argument("--plant-damping", action="store_const", const=True,
                   help="plant applies the URDF's viscous joint damping (the laws cancel it as "
                   "the plant integrates it, unless --no-damping-compensation)")
    g.add_argument("--plant-friction", action="store_const", const=True,
                   help="plant applies the URDF's Coulomb joint friction")
    g.add_argument("--saturate", action="store_const", const=True,
                   help="clip torques at the effort limits")
    g.add_argument("--noise-q", type=float, help="[rad] std of measurement noise on q")
    g.add_argument("--noise-qdot", type=float, help="[rad/s] std of measurement noise on qdot")
    g.add_argument("--delay", action="store_const", const=True, help="one-period torque delay")
    g.add_argument("--realistic", action="store_true",
                   help="shorthand for a realistic mismatch: 1 kg payload, controller inertias "
                   "x 0.9, plant damping and friction, saturation, noise 1e-4 rad / 1e-3 rad/s")
    g = p.add_argument_group("output")
    g.add_argument("--out", help="results folder (default results/<command>-<robot>)")
    g.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    g.add_argument("--no-progress", action="store_true", help="no progress bar")


REALISTIC = {
    "payload_kg": 1.0,
    "inertia_scale": 0.9,
    "plant_damping": True,
    "plant_friction": True,
    "saturate": True,
    "noise_q": 1e-4,
    "noise_qdot": 1e-3,
}


def experiment_from_args(args, *, controllers: tuple[str, ...] | None) -> Experiment:
    values: dict = {}
    if args.config:
        values.update(load_experiment_file(args.config))
    if getattr(args, "realistic", False):
        values.update(REALISTIC)
    for key, value in vars(args).items():
        if key in FIELDS and value is not None:
            values[key] = tuple(value) if isinstance(value, list) else value
    if controllers is not None:
        values["controllers"] = controllers
    return Experiment(**values)
