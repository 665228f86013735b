"""``manitrack run`` (one controller) and ``manitrack compare`` (several) on one robot,
reference, plant and mismatch: the same flags, checks and results folder.

Their flags are the arm Experiment's fields (:mod:`manitrack.cases.arm`), one each, same name;
besides them: ``--config``, the robot options, ``--controller(s)``, ``--gains`` (per law) and
``--realistic``."""

from __future__ import annotations

import argparse
import sys

from manitrack.cases.arm import AD, MR, RG, RP, Experiment, load_experiment_file
from manitrack.commands._common import (
    add_command,
    add_config,
    add_output_args,
    add_robot_args,
    check_one_robot,
    progress_enabled,
    write_results,
)
from manitrack.controllers import CONTROLLERS
from manitrack.errors import ConfigurationError
from manitrack.experiment import add_flags, floats, from_args
from manitrack.rollout import Rollout

#: the metrics table of run / compare: (summary key, title, format)
TABLE_COLUMNS = (
    ("controller", "controller", "{}"),
    ("rms_error_rad", "RMS |e| [rad]", "{:.2e}"),
    ("max_error_after_transient_rad", "max |e| after transient [rad]", "{:.2e}"),
    ("final_error_rad", "final |e| [rad]", "{:.2e}"),
    ("ee_rms_error_m", "EE RMS [mm]", "mm"),
    ("ee_final_position_error_mm", "EE final [mm]", "{:.3g}"),  # end-effector references
    ("ee_final_orientation_error_deg", "EE final [deg]", "{:.3g}"),
    ("exp_rate_per_s", "W rate [1/s]", "{:.2f}"),  # decay rate of W_total (metrics)
    ("torque_rms_Nm", "RMS |tau| [N m]", "{:.2f}"),
    ("torque_peak_Nm", "peak |tau_i| [N m]", "{:.1f}"),
    ("saturated_fraction", "saturated", "{:.1%}"),
    ("diverged", "diverged", "{}"),
)
#: --realistic: a realistic mismatch
REALISTIC = {"payload": 1.0, "inertia_scale": 0.9, "plant_damping": True, "plant_friction": True,
             "typical_losses": True, "saturate": True, "noise_q": 1e-4, "noise_qdot": 1e-3}


def register(sub) -> None:
    p = add_command(sub, "run", help="run one tracking experiment",
                    description="Run one controller on a robot along a reference; print its "
                    "metrics and write a results folder (log .npz, summary.json, plots).")
    p.add_argument("--controller", choices=list(CONTROLLERS),
                   help="the law (default: augmented-pd, or the config file's controller)")
    add_experiment_args(p, command="run")
    p = add_command(sub, "compare", help="compare controllers (augmented PD, computed torque, PD "
                    "+ gravity, adaptive PD, augmented PID, ...) on one robot",
                    description="Run several controllers on the same robot, reference, plant "
                    "and mismatch; print a table of metrics and write a results folder (one .npz "
                    "log per controller, summary.json, PNG plots).")
    p.add_argument("--controllers", metavar="CONTROLLER_LIST",
                   type=lambda text: tuple(c.strip() for c in text.split(",") if c.strip()),
                   help=f"comma list of {', '.join(CONTROLLERS)} (default: "
                   f"{', '.join(Experiment().controllers)})")
    add_experiment_args(p, command="compare")


def add_experiment_args(p: argparse.ArgumentParser, *, command: str) -> None:
    groups = {name: p.add_argument_group(name) for name in (RP, RG, AD, MR)}
    add_config(groups[RP], case="arm")
    add_robot_args(groups[RP], default=Experiment().robot)
    add_flags(p, Experiment, groups=groups)
    groups[RG].add_argument(
        "--gains", dest="gains_flags", action="append", metavar="LAW:kp=..:kd=..",
        help="explicit gains of one law in its own units, e.g. augmented-pd:kp=100:kd=20 or "
        "computed-torque:kp=400:kd=40 (repeatable; default: from --omega-n)")
    groups[MR].add_argument(
        "--realistic", action="store_true", help="shorthand for a realistic mismatch: 1 kg "
        "payload, controller inertias x 0.9, plant damping and friction (typical ones where the "
        "URDF gives none: --no-typical-losses turns them off), saturation, noise 1e-4 rad / "
        "1e-3 rad/s")
    add_output_args(p, command=command)
    p.set_defaults(func=run)


def parse_gains(items: list[str]) -> dict:
    """["augmented-pd:kp=100,80:kd=20,16"] -> {"augmented-pd": {"kp": (100, 80), "kd": ...}};
    the laws and their kp, kd are checked where they are read (Experiment's gains)."""
    out: dict = {}
    for item in items:
        law, _, rest = item.partition(":")
        fields = dict(part.partition("=")[::2] for part in rest.split(":") if part)
        if law in out:
            raise ConfigurationError(f"--gains gives {law!r} twice")
        try:
            out[law] = {k: floats(v) for k, v in fields.items()}
        except argparse.ArgumentTypeError as exc:
            raise ConfigurationError(f"--gains {item!r}: {exc}") from None
    return out


def experiment_from_args(args) -> Experiment:
    """The Experiment of the flags (compare's ``--controllers`` among them; run's
    ``--controller``, default augmented-pd) over ``--realistic`` over the ``--config`` file over
    the defaults."""
    check_one_robot(args)
    values: dict = {"controllers": ("augmented-pd",)} if args.command == "run" else {}
    if args.config:
        values.update(load_experiment_file(args.config, args.command))
    if args.realistic:
        values.update(REALISTIC)
    values.update(from_args(args, Experiment))
    if isinstance(values.get("initial_error"), tuple) and len(values["initial_error"]) == 1:
        values["initial_error"] = values["initial_error"][0]  # one value is the norm
    if args.gains_flags:
        values["gains"] = {**values.get("gains", {}), **parse_gains(args.gains_flags)}
    if getattr(args, "controller", None):
        values["controllers"] = (args.controller,)
    return Experiment(**values)


def run(args) -> int:
    """``run`` (--controller, default augmented-pd) and ``compare`` (--controllers, a comma
    list): check everything, simulate, and write the results folder."""
    from manitrack.cases.arm import each_run, prepare
    from manitrack.metrics import adaptive_summary
    from manitrack.report import plot_results, plot_run
    from manitrack.viz.replay import REPLAYED, write_html

    command, exp = args.command, experiment_from_args(args)
    setup = prepare(exp)  # every check of the inputs happens here, before any simulation
    summary = {"robot": setup.robot.name, "plant": exp.plant,
               "experiment": setup.experiment.as_dict(), "plant_report": None}

    def runs():
        if not args.json:
            print(f"manitrack {command}: {setup.robot.name} on {exp.plant}, {exp.trajectory} "
                  f"reference, {exp.duration:g} s at {1 / exp.dt_control:g} Hz; "
                  f"controllers: {', '.join(exp.controllers)}", file=sys.stderr)
        for label, ro in each_run(exp, progress=progress_enabled(args), setup=setup):
            if "reference" not in summary:  # the first run
                summary["plant_report"] = ro.meta.get("plant_report")
                summary["reference"] = ro.meta.get("reference")  # its durations when retimed
                ee_reference = ro.meta.get("ee_reference")
                if ee_reference is not None:  # an end-effector reference: the IK's accuracy
                    summary.update(ik_max_error_mm=ee_reference.get("ik_max_error_mm"),
                                   ee_reference=ee_reference)
            yield label, ro, {"stability": ro.meta.get("stability"), **adaptive_summary(ro)}
            del ro  # kept by write_results as keep(ro) only

    def keep(ro):  # what the plots and the replay need of a saved run: its log is dropped
        return plot_run(ro, replay=Rollout(
            {k: a for k, a in ro.arrays.items() if k in REPLAYED}, ro.meta)
            if args.html is not None else None)

    return write_results(
        args, name=setup.robot.name, summary=summary, runs=runs, columns=TABLE_COLUMNS, keep=keep,
        write_replay=lambda runs, path: write_html([run.replay for run in runs], path),
        plots=plot_results)
