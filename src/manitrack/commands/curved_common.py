"""Shared pieces of ``manitrack attitude`` and ``manitrack pointing``: parsing vectors, the
results folder, the log-scale error plot."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from manitrack.commands._common import add_progress, nonnegative_int
from manitrack.errors import ConfigurationError
from manitrack.rollout import Rollout, write_bytes_atomic, write_json_atomic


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


def add_common_arguments(p) -> None:
    p.add_argument("--duration", type=float, default=10.0, help="simulated time [s]")
    p.add_argument("--dt", type=float, default=1e-3,
                   help="control period = plant step [s] (1 kHz, as for arms)")
    p.add_argument("--plant", choices=("numpy", "mujoco"), default="numpy",
                   help="numpy geometric integrator or the MuJoCo model")
    p.add_argument("--seed", type=nonnegative_int, default=0,
                   help="seed of the random initial axis")
    p.add_argument("--out", type=Path, default=None,
                   help="results folder (log.npz, summary.json, error.png)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--no-plot", action="store_true", help="do not write error.png")
    p.add_argument("--html", type=Path, default=None,
                   help="write a self-contained meshcat replay (static HTML) to this file")
    add_progress(p)
    p.add_argument("--replay", type=Path, default=None, metavar="LOG",
                   help="do not simulate: replay a saved log.npz (or its results folder) into "
                        "the --html file")


def replay_saved(args) -> int:
    """--replay LOG --html FILE: write the static meshcat replay of a saved run."""
    from manitrack.viz.attitude import rollout_html

    if args.html is None:
        raise ConfigurationError("--replay needs --html FILE (the page to write)")
    if args.html.suffix.lower() not in (".html", ".htm"):
        raise ConfigurationError(f"--html {args.html}: the file name must end in .html")
    path = args.replay / "log.npz" if args.replay.is_dir() else args.replay
    ro = Rollout.load(path)
    write_bytes_atomic(args.html, rollout_html(ro).encode())
    print(f"wrote {args.html}")
    return 0


def check_common(args) -> None:
    if not (np.isfinite(args.duration) and args.duration > 0):
        raise ConfigurationError(f"--duration must be > 0 [s], got {args.duration}")
    if not (np.isfinite(args.dt) and 0 < args.dt <= args.duration):
        raise ConfigurationError(f"--dt must be in (0, duration] [s], got {args.dt}")
    if args.html is not None and args.html.suffix.lower() not in (".html", ".htm"):
        raise ConfigurationError(f"--html {args.html}: the file name must end in .html")


def plot_errors(path: Path, curves: dict[str, Rollout], title: str) -> Path:
    """Error [rad] against time on a log scale, one line per run; written atomically."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2))
    for name, ro in curves.items():
        err = np.maximum(np.asarray(ro.error), 1e-16)
        ax.semilogy(ro.t, err, label=name + (" (diverged)" if ro.diverged else ""))
    ax.set_xlabel("t [s]")
    ax.set_ylabel("tracking error [rad]")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    plt.close(fig)
    return write_bytes_atomic(path, buf.getvalue())


def write_results(out: Path, rollout: Rollout, summary: dict, plot: bool, title: str) -> None:
    rollout.save(out / "log.npz")
    write_json_atomic(out / "summary.json", summary)
    if plot and len(rollout):
        plot_errors(out / "error.png", {rollout.meta.get("controller", "run"): rollout}, title)


def finish_run(args, ro: Rollout, summary: dict) -> int:
    """Write the results folder and the --html replay, print the summary; raise on divergence.

    A diverged run is saved like any other (with its partial log) before the error is raised.
    """
    from manitrack.errors import DivergenceError
    from manitrack.viz.attitude import rollout_html

    if args.out is not None:
        write_results(args.out, ro, summary, not args.no_plot,
                      f"{ro.meta['kind']}: {ro.meta['controller']}")
    if args.html is not None:
        write_bytes_atomic(args.html, rollout_html(ro).encode())
    print_summary(summary, args.json)
    if ro.diverged:
        raise DivergenceError(ro.meta["reason"] +
                              (f"; partial log in {args.out}" if args.out else ""), ro)
    return 0


def summarize(rollout: Rollout) -> dict:
    """The metrics of :func:`manitrack.metrics.compute_metrics` (the same for every space), with
    the reason of a divergence as ``divergence_reason``."""
    from manitrack.metrics import compute_metrics

    out = compute_metrics(rollout)
    if rollout.meta.get("reason"):
        out["divergence_reason"] = rollout.meta["reason"]
    return out


def print_summary(summary: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(summary, indent=2))
        return
    for k, v in summary.items():
        if isinstance(v, float):
            print(f"{k:>22}: {v:.6g}")
        elif not isinstance(v, (dict, list)):
            print(f"{k:>22}: {v}")


def format_table(rows: list[dict], cols: list[str]) -> str:
    """A plain-text (Markdown) table."""
    def fmt(v):
        if v is None:
            return "-"
        if isinstance(v, float):
            return f"{v:.4g}"
        return str(v)

    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for r in rows:
        lines.append("| " + " | ".join(fmt(r.get(c)) for c in cols) + " |")
    return "\n".join(lines)
