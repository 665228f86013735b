"""``manitrack sweep SWEEP.toml``: many runs over axes of an experiment, in lockstep or on Ray."""

from __future__ import annotations

import contextlib
import os
import sys
from pathlib import Path

from manitrack.commands._common import add_command, add_output_args, positive_int, progress_enabled
from manitrack.errors import ConfigurationError


def register(sub) -> None:
    p = add_command(
        sub, "sweep",
        help="run a sweep: a base experiment and axes over its keys (grids, random draws)",
        description="Run every point of a sweep file (a base experiment plus grid and random "
        "axes over its keys; see examples/robustness_sweep.toml) and write one table (Parquet "
        "and CSV, a row per run with every input and metric), plots and report.md. Runs of one "
        "robot, law and plant are stepped in lockstep (mujoco.batch + pinocchio.rneaInParallel); "
        "--engine ray spreads the chunks over a Ray cluster.",
    )
    p.add_argument("sweep", metavar="SWEEP.toml", help="the sweep file")
    p.add_argument("--engine", choices=("local", "ray"), default="local",
                   help="local: this machine, no server; ray: a Ray cluster")
    p.add_argument("--address", help="Ray cluster address (default: start a local instance)")
    p.add_argument("--workers", type=positive_int, default=None, metavar="N",
                   help="local: worker processes, each running whole chunks (a single chunk "
                   "runs on N threads); ray: CPUs of the local instance. At most the cores, "
                   "and the chunks when there are several (default: cores)")
    p.add_argument("--resume", action="store_true",
                   help="finish a killed sweep in --out: run only the missing chunks")
    p.add_argument("--keep-logs", action="store_true",
                   help="also save every run's full log (logs/run-NNNNNN.npz)")
    add_output_args(p, command="sweep", html=False,
                    existing="one that holds results is refused, unless --resume or --overwrite")
    p.set_defaults(func=main)


def main(args) -> int:
    from manitrack.results import claim, to_json
    from manitrack.sweep.run import run_sweep
    from manitrack.sweep.spec import load_sweep

    spec = load_sweep(args.sweep)
    if args.address and args.engine != "ray":
        raise ConfigurationError("--address is for --engine ray")
    wanted = Path(args.out or f"results/sweep-{spec.name}")
    with claim(wanted, keep=args.overwrite or args.resume,
               default=not args.out and not args.resume) as taken:  # locked while it runs
        out = taken.path
        args.unsaved = (f"the chunks done are kept in {out}/: finish them with manitrack sweep "
                        f"{args.sweep} --out {out} --resume")
        if not args.json:
            print(f"manitrack sweep: {spec.name}: {spec.n_runs} runs ({len(spec.laws)} law"
                  f"{'s' * (len(spec.laws) != 1)}), "
                  f"engine {args.engine}, into {out}/"
                  + (f" ({wanted} holds results)" if out != wanted else ""), file=sys.stderr)
        with _stdout_to_stderr() if args.json else contextlib.nullcontext():
            summary = run_sweep(spec, taken, engine=args.engine, workers=args.workers,
                                address=args.address, resume=args.resume,
                                keep_logs=args.keep_logs, progress=progress_enabled(args))
    if args.json:
        print(to_json(summary))
    else:
        print(f"{summary['runs']} runs: {summary['ok']} ok, {summary['diverged']} diverged, "
              f"{summary['failed']} failed; {summary['ran_now']} run now in "
              f"{summary['wall_time_s']:.1f} s, set-up included ({summary['run_time_s']:.1f} s "
              "running them)")
        print(f"results: {out}/ (table.parquet, table.csv, report.md, plots/)")
    return 0


@contextlib.contextmanager
def _stdout_to_stderr():
    """stdout (``sys.stdout`` and file descriptor 1: Ray's driver and raylet print there) to
    stderr while the sweep runs, so that ``--json`` prints exactly one JSON document."""
    sys.stdout.flush()
    saved = os.dup(1)
    os.dup2(2, 1)
    try:
        with contextlib.redirect_stdout(sys.stderr):
            yield
    finally:
        sys.stdout.flush()  # anything buffered meanwhile still goes to stderr
        os.dup2(saved, 1)
        os.close(saved)
