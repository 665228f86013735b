"""``manitrack run`` (one controller) and ``manitrack compare`` (several) on one robot,
reference, plant and mismatch: the same flags, checks and results folder."""

from __future__ import annotations

import sys

from manitrack.commands._common import (
    add_command,
    progress_enabled,
    results_folder,
    write_results,
)
from manitrack.commands._experiment_args import add_experiment_args, experiment_from_args
from manitrack.controllers import CONTROLLERS
from manitrack.experiment import Experiment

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


def register(sub) -> None:
    p = add_command(
        sub, "run",
        help="run one tracking experiment",
        description="Run one controller on a robot along a reference; print its metrics and "
        "write a results folder (log .npz, summary.json, plots).",
    )
    p.add_argument("--controller", choices=list(CONTROLLERS),
                   help="the law (default: augmented-pd, or the config file's controller)")
    add_experiment_args(p, command="run")
    p.set_defaults(func=run)
    p = add_command(
        sub, "compare",
        help="compare controllers (augmented PD, computed torque, PD + gravity, adaptive PD, "
        "augmented PID, ...) on one robot",
        description="Run several controllers on the same robot, reference, plant and mismatch; "
        "print a table of metrics and write a results folder (one .npz log per controller, "
        "summary.json, PNG plots).",
    )
    p.add_argument("--controllers", help=f"comma list of {', '.join(CONTROLLERS)} (default: "
                   f"{', '.join(Experiment().controllers)})")
    add_experiment_args(p, command="compare")
    p.set_defaults(func=main)


def run(args) -> int:
    controllers = (args.controller,) if args.controller else None
    exp = experiment_from_args(args, controllers=controllers, command="run",
                               default_controllers=("augmented-pd",))
    return execute(exp, args, command="run")


def main(args) -> int:
    controllers = (tuple(c.strip() for c in args.controllers.split(",") if c.strip())
                   if args.controllers else None)
    exp = experiment_from_args(args, controllers=controllers, command="compare")
    return execute(exp, args, command="compare")


def execute(exp, args, *, command: str) -> int:
    """Check everything, simulate, and write the results folder (shared by run and compare)."""
    from manitrack.adaptive_report import adaptive_summary, plot_parameters
    from manitrack.experiment import prepare, run_experiment
    from manitrack.report import plot_results
    from manitrack.viz.replay import write_html

    setup = prepare(exp)  # every check of the inputs happens here, before any simulation
    summary = {"command": command, "robot": setup.robot.name, "plant": exp.plant,
               "experiment": setup.experiment.as_dict(), "plant_report": None}

    def runs():
        if not args.json:
            print(f"manitrack {command}: {setup.robot.name} on {exp.plant}, {exp.trajectory} "
                  f"reference, {exp.duration:g} s at {1 / exp.dt_control:g} Hz; "
                  f"controllers: {', '.join(exp.controllers)}", file=sys.stderr)
        rollouts = run_experiment(exp, progress=progress_enabled(args), setup=setup)
        first = next(iter(rollouts.values()))
        summary["plant_report"] = first.meta.get("plant_report")
        summary["reference"] = first.meta.get("reference")  # its durations when retimed
        ee_reference = first.meta.get("ee_reference")
        if ee_reference is not None:  # an end-effector reference: the IK's accuracy and cost
            summary.update(ik_max_error_mm=ee_reference.get("ik_max_error_mm"),
                           ee_reference=ee_reference)
        for label, ro in rollouts.items():
            yield label, ro, {"stability": ro.meta.get("stability"), **adaptive_summary(ro)}

    return write_results(
        args, command=command, out=results_folder(args, command, setup.robot.name),
        summary=summary, runs=runs, columns=TABLE_COLUMNS, write_replay=write_html,
        plots=lambda folder, ros: plot_results(folder, ros) + plot_parameters(folder, ros))
