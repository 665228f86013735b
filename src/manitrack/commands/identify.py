"""``manitrack identify``: physically consistent parameters from a torque log, or the design of
the excitation to record one (``--design``). The method is in :mod:`manitrack.identify`."""

from __future__ import annotations

import sys
from dataclasses import fields
from pathlib import Path

import numpy as np

from manitrack.commands import _common as common
from manitrack.errors import ManitrackError


def register(sub) -> None:
    p = common.add_command(
        sub, "identify",
        help="identify the arm's inertial, friction and armature parameters (or a payload) "
        "from a torque log; or design the excitation to record",
        description="Identify physically consistent parameters from a joint torque log (a "
        "results folder with --run LAW, a rollout .npz, or a CSV / Parquet table with t, q_i, "
        "optionally qdot_i, tau_i) and write summary.json, parameters.csv, identified.urdf and "
        "torque_fit.png; with --design, write excitation.csv (t, q_1..q_n), a Fourier "
        "excitation optimised for the regressor's condition number inside the limits.\n\n"
        "  manitrack identify --robot ur5 --design --duration 20 --out exc\n"
        "  manitrack identify --robot ur5 --log results/run-ur5 --out ident\n"
        "  manitrack run --robot ur5 --model-urdf ident/identified.urdf")
    common.add_robot_args(p)
    p.add_argument("--log", type=Path, help="the log: results folder, .npz, .csv or .parquet")
    p.add_argument("--run", help="the run of a results folder that holds several (its label)")
    p.add_argument("--params", choices=("all", "payload"), default="all",
                   help="all: every link's 10 inertial parameters, friction, armature (and "
                   "offsets); payload: the 10 parameters of a payload at --frame, the rest "
                   "from the URDF")
    p.add_argument("--frame", help="the payload's frame (default: the end effector, where "
                   "--payload puts one)")
    p.add_argument("--cutoff", dest="cutoff_hz", type=common.positive_float, default=5.0,
                   help="[Hz] cut-off of the zero-phase low-pass filter")
    p.add_argument("--heldout", type=common.positive_float, default=0.3,
                   help="fraction of the log (its end) held out to test the fit")
    p.add_argument("--regularisation", type=common.nonnegative_float, default=1.0,
                   help="weight of the URDF's values (1: a prior of about their size)")
    p.add_argument("--friction-velocity", type=common.positive_float, default=0.01,
                   help="[rad/s] v_s of the smooth sign tanh(v / v_s) of Coulomb friction")
    p.add_argument("--min-velocity", type=common.nonnegative_float, default=0.2,
                   help="[rad/s] a joint's samples slower than this are not fitted (stiction)")
    p.add_argument("--offset", action="store_true", default=None,
                   help="identify a torque offset per joint (default: on for CSV / Parquet)")
    p.add_argument("--no-offset", dest="offset", action="store_false")
    p.add_argument("--design", action="store_true", help="design an excitation instead")
    p.add_argument("--duration", type=common.positive_float, default=20.0,
                   help="[s] the designed excitation's length (with --design)")
    common.add_seed(p)
    p.add_argument("--out", type=Path, metavar="FOLDER", required=True,
                   help="results folder; an existing one is refused without --overwrite")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    p.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    p.set_defaults(func=main)


def main(args) -> int:
    from manitrack.identify import Options, design_excitation, identify, read_log
    from manitrack.identify import output as out
    from manitrack.model import load_robot
    from manitrack.results import ResultsWriter, to_json

    common.check_one_robot(args)
    options = Options(**{f.name: getattr(args, f.name) for f in fields(Options)})
    if args.duration > 3600:
        raise ManitrackError(f"--duration {args.duration:g} s must be at most 3600 s")
    if args.design == (args.log is not None):
        raise ManitrackError("give either --log LOG (identify) or --design (write an "
                             "excitation), one of the two")
    if not (args.urdf or args.robot):
        raise ManitrackError("name the robot the log was recorded on: --robot NAME or --urdf "
                             "PATH")
    robot = load_robot(args.urdf or args.robot, package_dirs=args.package_dirs or (),
                       fixed_base=bool(args.fixed_base))
    rng = np.random.default_rng(args.seed)
    log = None if args.design else read_log(args.log, robot, run=args.run)
    # --out claimed before the work: one that holds results is refused without --overwrite
    with ResultsWriter(args.out, overwrite=args.overwrite) as w:
        if args.design:
            from manitrack.identify.design import excitation_condition, excitation_table

            series = design_excitation(robot, duration=args.duration, rng=rng)
            header, rows = excitation_table(robot, series)
            w.write_bytes("excitation.csv", out.excitation_csv(header, rows))
            summary = w.commit({"command": "identify", "kind": "excitation",
                                "robot": robot.name, "duration_s": series.duration,
                                "base_frequency_hz": series.base_frequency_hz,
                                "n_harmonics": series.n_harmonics, "center": "home",
                                "condition_number": excitation_condition(robot, series, rng),
                                "a": series.a.tolist(), "b": series.b.tolist(), "runs": []})
        else:
            result = identify(robot, log, options, rng)
            w.write_bytes("parameters.csv", out.parameters_csv(result))
            w.write_bytes("identified.urdf", out.identified_urdf(result))
            w.write_bytes("torque_fit.png", out.torque_fit_png(result))
            summary = w.commit(out.summary(result))
    if args.json:
        print(to_json(summary))
    elif args.design:
        print(f"excitation: {args.out}/excitation.csv ({series.duration:g} s, "
              f"{series.n_harmonics} harmonics of {series.base_frequency_hz:g} Hz, condition "
              f"number {summary['condition_number']:.3g})")
    else:
        rmse = summary["heldout_torque_rmse_Nm"]["overall"]
        nominal = summary["nominal_heldout_torque_rmse_Nm"]["overall"]
        print(f"{robot.name}: held-out torque RMSE {rmse:.3g} N m (URDF model {nominal:.3g} N "
              f"m), condition number {summary['condition_number']:.3g}, physically consistent: "
              f"{summary['physically_consistent']}, cut-off {options.cutoff_hz:g} Hz")
        if "payload_mass_kg" in summary:
            print(f"payload at {summary['payload_frame']}: {summary['payload_mass_kg']:.4g} kg, "
                  f"centre of mass {np.round(summary['payload_com_m'], 4).tolist()} m")
        print(f"results: {args.out}/ (summary.json, parameters.csv, identified.urdf, "
              "torque_fit.png)", file=sys.stderr)
    return 0
