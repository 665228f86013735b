"""``manitrack compare``: several controllers on one robot, reference, plant and mismatch."""

from __future__ import annotations

import sys

from manitrack.commands._common import (
    add_command,
    html_target,
    progress_enabled,
    results_folder,
)
from manitrack.commands._experiment_args import add_experiment_args, experiment_from_args
from manitrack.controllers.joint import CONTROLLERS

#: the metrics table of run / compare: (summary key, title, format)
TABLE_COLUMNS = (
    ("controller", "controller", "{}"),
    ("rms_error_rad", "RMS |e| [rad]", "{:.2e}"),
    ("max_error_after_transient_rad", "max |e| after transient [rad]", "{:.2e}"),
    ("final_error_rad", "final |e| [rad]", "{:.2e}"),
    ("ee_rms_error_m", "EE RMS [mm]", "mm"),
    ("ee_final_position_error_mm", "EE final [mm]", "{:.3g}"),  # end-effector references
    ("ee_final_orientation_error_deg", "EE final [deg]", "{:.3g}"),
    ("exp_rate_per_s", "phi rate [1/s]", "{:.2f}"),
    ("torque_rms_Nm", "RMS |tau| [N m]", "{:.2f}"),
    ("torque_peak_Nm", "peak |tau_i| [N m]", "{:.1f}"),
    ("saturated_fraction", "saturated", "{:.1%}"),
    ("diverged", "diverged", "{}"),
)


def register(sub) -> None:
    p = add_command(
        sub, "compare",
        help="compare controllers (augmented PD, computed torque, PD + gravity) on one robot",
        description="Run several controllers on the same robot, reference, plant and mismatch; "
        "print a table of metrics and write a results folder (one .npz log per controller, "
        "summary.json, PNG plots).",
    )
    p.add_argument("--controllers", help=f"comma list of {', '.join(CONTROLLERS)} (default: "
                   "augmented-pd, computed-torque, pd-gravity)")
    add_experiment_args(p, command="compare")
    p.set_defaults(func=main)


def main(args) -> int:
    controllers = None
    if args.controllers:
        controllers = tuple(c.strip() for c in args.controllers.split(",") if c.strip())
    exp = experiment_from_args(args, controllers=controllers, command="compare")
    return execute(exp, args, command="compare")


def execute(exp, args, *, command: str) -> int:
    """Check everything, simulate, and write the results folder (shared by run and compare)."""
    from manitrack.experiment import prepare, run_experiment
    from manitrack.results import ResultsWriter, check_writable_file

    setup = prepare(exp)  # every check of the inputs happens here, before any simulation
    out = results_folder(args, command, setup.robot.name)
    html_file = args.html if getattr(args, "html", None) else None
    if html_file:
        check_writable_file(html_file)
    with ResultsWriter(out) as writer:  # checks and reserves the folder before simulating
        if not args.json:
            print(f"manitrack {command}: {setup.robot.name} on {exp.plant}, {exp.trajectory} "
                  f"reference, {exp.duration:g} s at {1 / exp.dt_control:g} Hz; "
                  f"controllers: {', '.join(exp.controllers)}", file=sys.stderr)
        rollouts = run_experiment(exp, progress=progress_enabled(args), setup=setup)
        summary = write_runs(writer, rollouts, command=command, experiment=exp.as_dict())
        return finish(writer, summary, rollouts, args, TABLE_COLUMNS)


def write_runs(writer, rollouts: dict, *, command: str, experiment: dict, **extra) -> dict:
    """Save each rollout and its metrics and the plots into the writer; return the summary."""
    from manitrack.adaptive_report import adaptive_summary, plot_parameters
    from manitrack.metrics import compute_metrics
    from manitrack.report import plot_results

    runs = []
    for label, rollout in rollouts.items():
        metrics = compute_metrics(rollout)
        metrics["label"] = label
        metrics["file"] = writer.save_rollout(label, rollout)
        metrics["reason"] = rollout.meta.get("reason")
        metrics["wall_time_s"] = rollout.meta.get("wall_time_s")
        metrics["stability"] = rollout.meta.get("stability")
        metrics.update(adaptive_summary(rollout))
        runs.append(metrics)
    first = next(iter(rollouts.values()))
    ee_reference = first.meta.get("ee_reference")
    if ee_reference is not None:  # an end-effector reference: the IK's accuracy and cost, once
        extra = {"ik_max_error_mm": ee_reference.get("ik_max_error_mm"),
                 "ee_reference": ee_reference, **extra}
    return {
        "command": command,
        "robot": first.meta.get("robot", {}).get("name"),
        "plant": first.meta.get("plant"),
        "experiment": experiment,
        "plant_report": first.meta.get("plant_report"),
        **extra,
        "runs": runs,
        "plots": plot_results(writer.folder, rollouts) + plot_parameters(writer.folder, rollouts),
    }


def finish(writer, summary: dict, rollouts: dict, args, columns) -> int:
    """The --html replay, summary.json, the move into place, then the table or --json."""
    from manitrack.results import format_table, to_json

    html = html_target(args, writer.dest)
    if html is not None:
        from manitrack.viz.replay import write_html

        if html == writer.dest / "replay.html":
            write_html(list(rollouts.values()), writer.folder / "replay.html")
            summary["html"] = "replay.html"
        else:
            summary["html"] = str(html.absolute())
    summary = writer.commit(summary)
    if html is not None and summary["html"] != "replay.html":
        write_html(list(rollouts.values()), html)  # atomic; the folder is already whole
    if args.json:
        print(to_json(summary))
    else:
        print(format_table(summary["runs"], columns))
        print(f"\nresults: {writer.dest}/ (summary.json, one .npz per run, plots)")
        if html is not None:
            print(f"replay:  {html} ({html.stat().st_size / 1e6:.1f} MB, open it in any "
                  "browser)")
    diverged = [r for r in summary["runs"] if r.get("diverged")]
    for r in diverged:
        print(f"manitrack {summary['command']}: diverged: {r['label']}: {r.get('reason')}; "
              f"partial log in {writer.dest / r['file']}", file=sys.stderr)
    return 3 if diverged else 0
