"""``manitrack model``: what a robot model is, what each engine applies, and whether they agree.

    manitrack model ROBOT                  # registry name, example-robot-data name, URDF or TOML
    manitrack model --robot ROBOT          # the same, in the form every command takes
    manitrack model --urdf PATH [--package-dir DIR ...]
    manitrack model ROBOT --json [--samples N] [--seed S]

Prints the joints (type, limits, the mass each one carries), what MuJoCo and the Pinocchio plant
apply from the URDF's ``<dynamics>`` (damping, friction, armature), and the consistency figures of
:func:`manitrack.plants.mujoco_plant.consistency` (largest relative M(q) and bias errors between
Pinocchio and MuJoCo over N random states drawn from a generator seeded with S).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from manitrack.commands._common import add_command, add_robot_args, add_seed, positive_int
from manitrack.errors import ManitrackError
from manitrack.model import RobotModel, load_robot
from manitrack.model.registry import registry_dirs
from manitrack.plants.mjcf import cache_dir
from manitrack.plants.mujoco_plant import MujocoPlant, consistency
from manitrack.plants.pinocchio_plant import PinocchioPlant
from manitrack.results import format_table, to_json


def register(subparsers) -> None:
    p = add_command(subparsers, "model",
                    help="describe a robot model and check Pinocchio against MuJoCo",
                    description=__doc__)
    add_robot_args(p, positional=True)
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--samples", type=positive_int, default=50,
                   help="random states for the consistency check")
    add_seed(p, help="seed of the random states")
    p.set_defaults(func=run)


def build_report(robot: RobotModel, samples: int, seed: int) -> dict[str, Any]:
    """The model report as a JSON-friendly dict (``manitrack model --json`` prints it), with
    each joint's type: continuous (nq != nv), prismatic or revolute."""
    report = robot.describe()
    report["joint_types"] = [
        "continuous" if jm.nq != jm.nv else
        "prismatic" if jm.shortname().startswith("JointModelP") else "revolute"
        for jm in list(robot.pin_model.joints)[1:]]
    report["mujoco"] = MujocoPlant(robot).report()
    report["pinocchio"] = PinocchioPlant(robot).report()
    report["consistency"] = {**consistency(robot, samples, np.random.default_rng(seed)),
                             "seed": seed}
    return report


def readable(report: dict[str, Any]) -> dict[str, Any]:
    """The report, its source, URDF and MuJoCo model paths named by the package that provides
    the file (``<example-robot-data>/ur_description/urdf/ur5_robot.urdf``), else the cache, the
    working folder or ``~``, else absolute (this listing only: results keep relative paths)."""
    from example_robot_data.utils import getModelPath

    cache = "$MANITRACK_CACHE" if os.environ.get("MANITRACK_CACHE") else "~/.cache/manitrack"
    roots = [(Path(getModelPath("")).resolve(), "<example-robot-data>"),
             *((d.parent.resolve(), "<manitrack>") for d in registry_dirs()),
             (cache_dir().parent.resolve(), cache), (Path.cwd(), "."), (Path.home(), "~")]

    def shown(text: str) -> str:  # PATH, or registry:PATH, urdf:PATH
        kind, colon, rest = text.rpartition(":")
        if not Path(rest).is_absolute():  # an example-robot-data name
            return text
        path = Path(rest).resolve()
        root, name = next((r for r in roots if path.is_relative_to(r[0])), (Path("/"), "/"))
        return f"{kind}{colon}{Path(name) / path.relative_to(root)}"

    for part in (report, report["mujoco"], report["consistency"]):
        part.update({k: shown(part[k]) for k in ("source", "urdf", "mjcf") if k in part})
    return report


def _table(rows: list[dict]) -> list[str]:
    """The indented table of ``rows``, a column per key: names as they are, numbers to 4 digits."""
    columns = [(k, k, "{}" if k in ("name", "type", "joint", "engine") else "{:.4g}")
               for k in rows[0]]
    return ["  " + line for line in format_table(rows, columns).splitlines()]


def format_report(r: dict[str, Any]) -> str:
    lines = [
        f"robot {r['name']}  ({r['source']})",
        f"  urdf       {r['urdf']}",
        f"  nq = {r['nq']}, nv = {r['nv']}, end-effector frame {r['ee_frame']!r}, "
        f"total mass {r['total_mass_kg']:.4g} [kg], inertia {r['inertia']}",
    ]
    if r["locked_joints"]:
        lines.append(f"  locked     {r['locked_joints']}")
    lines += ["", "joints (revolute / prismatic: limits [rad] / [m], velocity [rad/s] / [m/s], "
              "effort [N m] / [N]; mass [kg])"]
    rows, k = [], 0  # lower/upper are per configuration coordinate: walk them with each nq
    for i, (name, typ) in enumerate(zip(r["joints"], r["joint_types"], strict=True)):
        rows.append({"name": name, "type": typ, "lower": r["lower_limit"][k],
                     "upper": r["upper_limit"][k], "vel": r["velocity_limit"][i],
                     "effort": r["effort_limit"][i], "mass": r["link_masses_kg"][name]})
        k += 2 if typ == "continuous" else 1
    lines += _table(rows)
    lines += ["", "applied from the URDF <dynamics> (damping [N m s/rad], friction [N m], "
              "armature [kg m^2]),", "and the plant's under --realistic (typical values where "
              "the URDF gives none)"]
    lines += _table([{"joint": name, "engine": engine,
                      **{key: r[engine][key][name] for key in ("damping", "friction", "armature")},
                      "realistic damping": r["realistic_damping"][i],
                      "realistic friction": r["realistic_friction"][i]}
                     for i, name in enumerate(r["joints"]) for engine in ("mujoco", "pinocchio")])
    for engine in ("mujoco", "pinocchio"):
        a = r[engine]
        lines.append(
            f"  {engine}: integrator {a['integrator']}, dt {a['dt']} [s], torque via "
            f"{a['torque_input']}, joint limits {'on' if a['joint_limits'] else 'off'}"
        )
        lines += [f"    note: {n}" for n in a["notes"]]
    c = r["consistency"]
    lines += [
        "",
        f"Pinocchio vs MuJoCo {c['mujoco_version']} at {c['n_samples']} random states "
        f"(seed {c['seed']}), largest relative error",
    ]
    for key, what in (("mass_matrix_rel_err", "||M_pin - M_mj||_F / ||M_pin||_F"),
                      ("bias_rel_err", "||h_pin - h_mj|| / ||h_pin||, h = C v + g"),
                      ("coriolis_rel_err", "(C v alone)"),
                      ("damping_rel_err", "MuJoCo passive force vs -D v")):
        if c[key] is not None:  # no damping: no damping check
            lines.append(f"  {key:<21}{c[key]:.3e}   {what}")
    lines.append(f"  MuJoCo model: {c['mjcf']}")
    if r["notes"]:
        lines += ["", "notes"] + [f"  {n}" for n in r["notes"]]
    return "\n".join(lines)


def run(args) -> int:
    if args.samples > 100_000:  # (each state costs both engines' M(q) and bias)
        raise ManitrackError(f"--samples {args.samples}: at most 100000 random states")
    if args.robot_positional and args.robot and args.robot_positional != args.robot:
        raise ManitrackError(f"two robots given ({args.robot_positional!r} and --robot "
                             f"{args.robot!r}); give one")
    name = args.robot or args.robot_positional
    if (name is None) == (args.urdf is None):
        raise ManitrackError("give one robot: ROBOT or --urdf PATH (ROBOT may also be given as "
                             "--robot ROBOT)" + ("" if name is None else ", not both"))
    # --urdf is always a file path (absolute, so it is never mistaken for a robot name)
    spec = str(Path(args.urdf).expanduser().absolute()) if args.urdf is not None else name
    robot = load_robot(spec, package_dirs=args.package_dirs or (),
                       fixed_base=bool(args.fixed_base))
    report = readable(build_report(robot, args.samples, args.seed))
    print(to_json(report) if args.json else format_report(report))
    return 0
