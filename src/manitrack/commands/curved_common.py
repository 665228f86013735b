"""Shared pieces of ``manitrack attitude``, ``pointing`` and ``pose``: their options, vector
parsing, the loop over one run or ``--compare``, and their plots. They write the one results
folder of every command (:func:`manitrack.commands._common.write_results`), by default
``results/<command>-<reference>``, with error.png, phi.png and torque.png."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from manitrack.commands._common import (
    Run,
    add_output_args,
    add_seed,
    nonnegative_float,
    positive_float,
    positive_int,
    results_folder,
    write_results,
)
from manitrack.errors import ConfigurationError, ManitrackError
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


#: the rigid body's default inertia, Ixx,Iyy,Izz,Ixy,Ixz,Iyz [kg m^2] (about the centre of mass)
DEFAULT_INERTIA = "2.0,1.5,1.0,0.3,-0.1,0.2"


def parse_vector(text: str | None, n: tuple[int, ...], name: str) -> np.ndarray | None:
    """'1,2,3' -> array; the number of entries must be one of ``n``."""
    if text is None:
        return None
    try:
        v = np.array([float(x) for x in str(text).split(",") if x.strip() != ""])
    except ValueError as exc:
        raise ConfigurationError(f"{name}: cannot read {text!r} as comma-separated numbers, "
                                 "e.g. 1,0,0") from exc
    if len(v) not in n or not np.all(np.isfinite(v)):
        raise ConfigurationError(f"{name} needs {' or '.join(map(str, n))} finite "
                                 f"comma-separated numbers, got {text!r}")
    return v


def inertia_matrix(text: str) -> np.ndarray:
    """--inertia 'Ixx,Iyy,Izz' or 'Ixx,Iyy,Izz,Ixy,Ixz,Iyz' [kg m^2] -> the symmetric 3x3."""
    v = parse_vector(text, (3, 6), "--inertia")
    if len(v) == 3:
        return np.diag(v)
    ixx, iyy, izz, ixy, ixz, iyz = v
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def unit_vector(text: str | None, name: str, rng: np.random.Generator) -> np.ndarray:
    """The direction 'x,y,z' of option ``name``, normalised; drawn from ``rng`` if not given."""
    v = rng.normal(size=3) if text is None else parse_vector(text, (3,), name)
    if np.linalg.norm(v) < 1e-12:
        raise ConfigurationError(f"{name} must be non-zero")
    return v / np.linalg.norm(v)


def initial_angle(args) -> float:
    """--initial-error-deg, checked to lie in [0, 180] [deg], in [rad]."""
    if not (np.isfinite(args.initial_error_deg) and 0 <= args.initial_error_deg <= 180):
        raise ConfigurationError(f"--initial-error-deg must be in [0, 180], got "
                                 f"{args.initial_error_deg}")
    return float(np.radians(args.initial_error_deg))


def add_reference_arguments(p, references: dict[str, str], *, initial_error_deg: float,
                            help: str) -> None:
    """--reference (``references``: name -> what it is; default tumble), --speed and
    --initial-error-deg (``help``)."""
    p.add_argument("--reference", choices=list(references), default="tumble",
                   help="the reference r(t): " + "; ".join(f"{name}: {what}" for name, what
                                                            in references.items()))
    p.add_argument("--speed", type=float, default=1.0,
                   help="the reference's frequencies and rates x this (1: as listed)")
    p.add_argument("--initial-error-deg", type=float, default=initial_error_deg, help=help)


def add_common_arguments(p, *, command: str) -> None:
    p.add_argument("--duration", type=positive_float, default=10.0, help="simulated time [s]")
    p.add_argument("--dt-control", "--dt", dest="dt_control", type=positive_float,
                   default=1e-3, metavar="DT",
                   help="control period = plant step [s] (1 kHz, as for arms)")
    p.add_argument("--plant", choices=("numpy", "mujoco"), default="numpy",
                   help="numpy geometric integrator or the MuJoCo model")
    add_seed(p, help="seed of the random initial axis / direction")
    p.add_argument("--log-every", type=positive_int, default=1, metavar="N",
                   help="log every N-th control step, for long runs")
    p.add_argument("--no-plot", action="store_true", help="do not write the PNG plots")
    g = p.add_argument_group("realism (off by default; the noise is drawn from --seed + 1)")
    g.add_argument("--noise-q", type=nonnegative_float, default=0.0, help="std of measurement "
                   "noise on q, applied as q exp(noise) [rad; m for a position] (default: 0)")
    g.add_argument("--noise-qdot", type=nonnegative_float, default=0.0, help="std of "
                   "measurement noise on the velocity [rad/s; m/s] (default: 0)")
    g.add_argument("--delay", action="store_true", help="apply the input computed one control "
                   "period earlier")
    add_output_args(p, command=command)


def realism_of(args) -> dict[str, Any]:
    """simulate()'s ``realism`` and ``rng`` from the realism flags."""
    from manitrack.simulate import Realism

    return {"realism": Realism(noise_q=args.noise_q, noise_qdot=args.noise_qdot,
                               delay=args.delay), "rng": np.random.default_rng(args.seed + 1)}


def check_common(args) -> None:
    from manitrack.experiment import check_step_count

    check_step_count(args.duration, args.dt_control, args.log_every)


def experiment_of(args) -> dict[str, Any]:
    """The command's options as plain values, for summary.json."""
    skip = {"func", "command", "out", "json", "html", "progress", "no_plot", "unsaved"}
    return {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()
            if k not in skip}


def plot_curves(folder: Path, rollouts: dict[str, Rollout], title: str) -> list[str]:
    """error.png, phi.png (log scale) and torque.png (|tau|), one line per run, drawn as the
    arm's plots (:func:`manitrack.report.run_lines`)."""
    from manitrack.report import _save_png, run_lines

    panels = (
        ("error.png", "tracking error [rad]", lambda ro: np.maximum(ro.error, 0.0), True),
        ("phi.png", "error function phi(q, r)", lambda ro: np.maximum(ro.phi, 0.0), True),
        ("torque.png", "|tau| (input norm)", lambda ro: np.linalg.norm(
            np.reshape(ro.torque, (len(ro), -1)), axis=1), False),
    )
    # inside the folder being built
    return [_save_png(run_lines(rollouts, values, ylabel, title, log=log), folder / name)
            for name, ylabel, values, log in panels]


def execute(args, *, command: str, case: str, title: str,
            runs: Callable[[], Iterable[Run]], columns=TABLE_COLUMNS,
            plots: Callable[[Path, dict, str], list[str]] | None = None) -> int:
    """Simulate ``runs()`` into the one results folder (:func:`~._common.write_results`);
    ``plots(folder, rollouts, title)`` adds the command's own plots to the common ones, and
    ``--html`` replays the first run."""
    from manitrack.viz.replay import write_html

    def all_plots(folder, rollouts):
        extra = plots(folder, rollouts, title) if plots is not None else []
        return plot_curves(folder, rollouts, title) + extra

    summary = {"command": command, "robot": case, "plant": args.plant,
               "experiment": experiment_of(args), "plant_report": None}
    return write_results(
        args, command=command, out=results_folder(args, command, case), summary=summary,
        runs=runs, plots=all_plots, columns=columns, replay_all=False,
        write_replay=lambda ros, path: write_html(ros[:1], path))


def compare_runs(cases: list[tuple[str, Callable]], extra: Callable, width: int):
    """Run each case ``(label, run(progress) -> Rollout)`` in turn; yields (label, rollout,
    extra(rollout)) for ``execute``. One case runs with a progress bar and its refusal is the
    command's error; with several (``--compare``) each is reported on stderr as it ends, and a
    case refused before its run yields (label, reason, {})."""
    if len(cases) == 1:
        (label, run_one), = cases
        ro = run_one(True)
        yield label, ro, extra(ro)
        return
    for k, (label, run_one) in enumerate(cases, 1):
        counter = f"[{k:2d}/{len(cases)}] {label:{width}s}"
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
