"""``manitrack attitude``, ``pointing`` and ``pose``: one command per curved case.

Each command's flags are its case's Experiment fields (:mod:`manitrack.cases`), and ``--config
FILE`` reads the same keys from a TOML file. They write the one results folder of every
command (:func:`manitrack.commands._common.write_results`, by default
``results/<command>-<reference>``) with error.png, phi.png, torque.png (pose: pose_error.png)."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from manitrack.cases import CASES
from manitrack.commands import _common as common
from manitrack.errors import ManitrackError
from manitrack.experiment import add_flags, from_args, load_config
from manitrack.rollout import Rollout

#: the table of attitude / pointing / pose (the one table style: manitrack.results.format_table)
TABLE_COLUMNS = (
    ("label", "run", "{}"),
    ("status", "status", "{}"),
    ("rms_error_rad", "RMS error [rad]", "{:.2e}"),
    ("final_error_rad", "final error [rad]", "{:.2e}"),
    ("exp_rate_per_s", "rate [1/s]", "{:.2f}"),
    ("torque_rms_Nm", "RMS |tau|", "{:.3g}"),
    ("guaranteed", "guaranteed", "{}"),
    ("note", "note", "{}"),
)
COLUMNS = {
    "attitude": TABLE_COLUMNS,
    "pointing": (*TABLE_COLUMNS[:-2], ("lemma2_satisfied", "Lemma 2", "{}"), TABLE_COLUMNS[-1]),
    "pose": (*TABLE_COLUMNS[:2], ("rms_error", "RMS |log(r^-1 q)|", "{:.2e}"),
             ("final_rotation_error_rad", "final rotation [rad]", "{:.2e}"),
             ("final_position_error_m", "final position [m]", "{:.2e}"), *TABLE_COLUMNS[4:]),
}


def title(case: str, exp) -> str:
    if case == "attitude":
        return (f"attitude ({exp.reference}), e(0) = {exp.initial_error_deg:g} deg"
                + (f", K = {exp.stiffness:g} N m/rad" if exp.compare else ""))
    if case == "pointing":
        return f"pointing ({exp.reference}), dist(q(0), r(0)) = {exp.initial_error_deg:g} deg"
    return (f"pose, e(0) = {exp.initial_error_deg:g} deg and {exp.initial_position_error:g} m, "
            f"stiffness {','.join(f'{k:g}' for k in exp.stiffness)}")


def register(subparsers) -> None:
    for case in ("attitude", "pointing", "pose"):
        doc = CASES[case].__doc__  # its first line: "The <case> case: <help>."
        p = common.add_command(subparsers, case, help=doc.splitlines()[0].partition(": ")[2][:-1],
                        description=doc)
        common.add_config(p, case=case)
        add_flags(p, CASES[case].Experiment)
        p.add_argument("--no-plot", action="store_true", help="do not write the PNG plots")
        common.add_output_args(p, command=case)
        p.set_defaults(func=run)


def run(args) -> int:
    """The case's Experiment of the flags over the ``--config`` file over the defaults, run
    into its results folder."""
    from manitrack.viz.replay import write_html

    name = args.command
    case, cls = CASES[name], CASES[name].Experiment
    values = load_config(args.config, cls, command=name, case=name) if args.config else {}
    exp = cls(**{**values, **from_args(args, cls)})
    plan = case.plan(exp, lambda text: print(text, file=sys.stderr if args.json else sys.stdout))
    heading = title(name, exp)
    return common.write_results(
        args, name=exp.reference, summary={"robot": exp.reference, "plant": exp.plant,
                                           "experiment": exp.as_dict(), "plant_report": None},
        runs=lambda: compare_runs(plan, case.extra, common.progress_enabled(args)),
        plots=lambda folder, ros: plot_curves(folder, ros, heading, name == "pose"),
        columns=COLUMNS[name], replay_all=False, write_replay=write_html)


def compare_runs(plan, extra, progress: bool):
    """Run each ``(label, run(progress) -> Rollout)`` of a plan in turn; yields (label, rollout,
    extra(rollout)) for ``write_results``. One run has a progress bar and its refusal is the
    command's error; several (``--compare``) are each reported on stderr as they end, and a run
    refused before it starts yields (label, reason, {})."""
    width = max(len(label) for label, _ in plan)  # the label column of the lines
    for k, (label, run_one) in enumerate(plan, 1):
        if len(plan) == 1:
            ro = run_one(progress)
            yield label, ro, extra(ro)
            return
        counter = f"[{k:2d}/{len(plan)}] {label:{width}s}"
        t0 = time.perf_counter()
        try:
            ro = run_one(False)
        except ManitrackError as exc:
            print(f"{counter} refused", file=sys.stderr)
            yield label, str(exc), {}
            continue
        print(f"{counter} {'diverged' if ro.diverged else 'ok':8s} "
              f"({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
        yield label, ro, extra(ro)


def plot_curves(folder: Path, rollouts: dict[str, Rollout], title: str, pose: bool) -> list[str]:
    """error.png, phi.png (log scale) and torque.png (|tau|), one line per run, drawn as the
    arm's plots (:func:`manitrack.report.run_lines`); for ``pose``, pose_error.png too: the
    rotation [rad] and position [m] errors on log scales, one panel each."""
    from manitrack.report import run_lines, save_png

    panels = [
        ("error.png", "tracking error [rad]", lambda ro: np.maximum(ro.error, 0.0), True, ()),
        ("phi.png", "error function phi(q, r)", lambda ro: np.maximum(ro.phi, 0.0), True, ()),
        ("torque.png", "|tau| (input norm)", lambda ro: np.linalg.norm(
            np.reshape(ro.torque, (len(ro), -1)), axis=1), False, ()),
    ] + [("pose_error.png", "rotation error [rad]", lambda ro: ro.rotation_error, True,
          ((lambda ro: ro.position_error, "position error [m]", ""),))] * pose
    # inside the folder being built
    return [save_png(run_lines(rollouts, values, ylabel, title, log=log, more=more),
                      folder / name) for name, ylabel, values, log, more in panels]
