"""Shared pieces of ``manitrack attitude`` and ``manitrack pointing``: their options, parsing
vectors, and the results folder they write (the same layout and summary keys as ``compare``).

Both commands write ``results/<command>-<reference>`` by default (``--out`` to choose): one
``<label>.npz`` per run, summary.json (``runs``: one entry per run with the metrics of
:func:`manitrack.metrics.compute_metrics`, its ``label``, ``status`` and ``file``; a refused
run has ``status: refused`` and no file), error.png, phi.png, torque.png, and replay.html with a
bare ``--html``. See :mod:`manitrack.results` for how the folder stays whole.
"""

from __future__ import annotations

import io
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from manitrack.commands._common import (
    add_duration,
    add_output_args,
    add_seed,
    html_target,
    positive_float,
    positive_int,
    results_folder,
)
from manitrack.errors import ConfigurationError, ManitrackError
from manitrack.rollout import Rollout

#: the table of attitude / pointing (the one table style: manitrack.results.format_table)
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


def add_common_arguments(p, *, command: str) -> None:
    add_duration(p, default=10.0)
    p.add_argument("--dt-control", "--dt", dest="dt", type=positive_float, default=1e-3,
                   help="control period = plant step [s] (1 kHz, as for arms)")
    p.add_argument("--plant", choices=("numpy", "mujoco"), default="numpy",
                   help="numpy geometric integrator or the MuJoCo model")
    add_seed(p, help="seed of the random initial axis / direction")
    p.add_argument("--log-every", type=positive_int, default=1, metavar="N",
                   help="log every N-th control step, for long runs")
    p.add_argument("--no-plot", action="store_true", help="do not write the PNG plots")
    add_output_args(p, command=command)


def check_common(args) -> None:
    if not args.dt <= args.duration:
        raise ConfigurationError(f"--dt-control must be at most --duration [s], got {args.dt}")
    if args.duration / args.dt > 5e6:
        raise ConfigurationError(
            f"{args.duration} s at {args.dt} s per step is over 5 million steps; shorten the "
            "run or lower the control rate"
        )


def experiment_of(args) -> dict[str, Any]:
    """The command's options as plain values, for summary.json."""
    skip = {"func", "command", "out", "json", "html", "progress", "no_plot"}
    return {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()
            if k not in skip}


def plot_curves(folder: Path, rollouts: dict[str, Rollout], title: str) -> list[str]:
    """error.png, phi.png (log scale) and torque.png (|tau|), one line per run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tiny = 1e-16  # log plots: zero would not show
    panels = (
        ("error.png", "tracking error [rad]", lambda ro: np.maximum(ro.error, tiny), True),
        ("phi.png", "error function phi(q, r)", lambda ro: np.maximum(ro.phi, tiny), True),
        ("torque.png", "|tau| (input norm)", lambda ro: np.linalg.norm(
            np.reshape(ro.torque, (len(ro), -1)), axis=1), False),
    )
    files = []
    for name, ylabel, values, log in panels:
        fig, ax = plt.subplots(figsize=(7, 4.2))
        for label, ro in rollouts.items():
            (ax.semilogy if log else ax.plot)(
                ro.t, values(ro), label=label + (" (diverged)" if ro.diverged else ""))
        ax.set(xlabel="t [s]", ylabel=ylabel, title=title)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110)
        plt.close(fig)
        files.append(name)
        (folder / name).write_bytes(buf.getvalue())  # inside the folder being built
    return files


def _short(message: str, width: int = 72) -> str:
    first = message.split(";")[0]
    return first if len(first) <= width else first[: width - 3] + "..."


#: one run: (label, the rollout or the refusal message, extra summary fields)
Run = tuple[str, "Rollout | str", dict]


def execute(args, *, command: str, case: str, title: str,
            runs: Callable[[], Iterable[Run]], columns=TABLE_COLUMNS,
            plots: Callable[[Path, dict, str], list[str]] | None = None) -> int:
    """Check the destination, simulate ``runs()``, write the results folder, print the table.

    ``plots(folder, rollouts, title)`` adds the command's own plots to the common ones.

    Returns 3 if a run diverged (its partial log is saved like any other), else 0.
    """
    from manitrack.metrics import compute_metrics
    from manitrack.results import ResultsWriter, check_writable_file, format_table, to_json
    from manitrack.viz.attitude import rollout_html

    out = results_folder(args, command, case)
    html = html_target(args, out)
    external = html is not None and html != out / "replay.html"
    if external:
        check_writable_file(html)
    with ResultsWriter(out) as writer:  # checks and reserves the folder before simulating
        entries, rollouts = [], {}
        for label, ro, extra in runs():
            if isinstance(ro, str):
                entries.append({"label": label, "status": "refused", "file": None,
                                "note": _short(ro), "refused": ro, **extra})
                continue
            m = compute_metrics(ro)
            m.update(label=label, status="diverged" if ro.diverged else "ok",
                     file=writer.save_rollout(label, ro), reason=ro.meta.get("reason"),
                     wall_time_s=ro.meta.get("wall_time_s"),
                     guaranteed=ro.meta.get("theory_guarantees_convergence"), **extra)
            entries.append(m)
            rollouts[label] = ro
        summary = {"command": command, "robot": case, "plant": args.plant,
                   "experiment": experiment_of(args), "plant_report": None, "runs": entries,
                   "plots": []}
        if rollouts and not args.no_plot:
            summary["plots"] = plot_curves(writer.folder, rollouts, title)
            if plots is not None:
                summary["plots"] += plots(writer.folder, rollouts, title)
        first = next(iter(rollouts.values()), None)
        if html is not None and first is not None:
            if external:
                summary["html"] = str(html.absolute())
            else:
                (writer.folder / "replay.html").write_text(rollout_html(first))
                summary["html"] = "replay.html"
        summary = writer.commit(summary)
    if external and first is not None:
        from manitrack.rollout import write_bytes_atomic

        write_bytes_atomic(html, rollout_html(first).encode())  # the folder is already whole
    if args.json:
        print(to_json(summary))
    else:
        print(format_table(summary["runs"], columns))
        print(f"\nresults: {out}/ (summary.json, one .npz per run, plots)")
        if html is not None and first is not None:
            shown = "" if len(rollouts) == 1 else f" (shows {next(iter(rollouts))})"
            print(f"replay:  {html}{shown}")
    diverged = [e for e in summary["runs"] if e["status"] == "diverged"]
    for e in diverged:
        print(f"manitrack {command}: diverged: {e['label']}: {e['reason']}; partial log in "
              f"{out / e['file']}", file=sys.stderr)
    return 3 if diverged else 0


def compare_runs(pairs: list[tuple[str, str]], run_one: Callable, extra: Callable,
                 width: int):
    """``--compare``: run each (error function, transport) pair in turn, reporting each on stderr
    as it ends; yields (label, rollout, extra) for ``execute``, or (label, reason, {}) for a pair
    refused before its run."""
    for k, (name, tr) in enumerate(pairs, 1):
        label = f"{name}+tau_{tr}"
        counter = f"[{k:2d}/{len(pairs)}] {label:{width}s}"
        t0 = time.perf_counter()
        try:
            ro = run_one(name, tr)
        except ManitrackError as exc:
            print(f"{counter} refused", file=sys.stderr)
            yield label, str(exc), {}
            continue
        print(f"{counter} {'diverged' if ro.diverged else 'ok':8s} "
              f"({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
        yield label, ro, extra(ro)
