"""Results folders: logs, summary.json, a metrics table and PNG plots.

A results folder written by ``manitrack run`` / ``compare`` holds::

    summary.json           experiment, per-controller metrics, stability checks, plant report
    <controller>.npz       the full rollout of each controller (Rollout.load)
    joint_error.png        |e(t)| per controller (log scale)
    phi.png                phi(q(t), r(t)) per controller (log scale)
    torque.png             torques per joint, one panel per controller
    ee_error.png           end-effector position error [mm]

Everything is written atomically, so an interrupted run leaves no half-written file; a diverged
run is saved like any other, with ``diverged: true`` and the reason.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from manitrack.rollout import write_bytes_atomic, write_json_atomic

TABLE_COLUMNS = (
    ("controller", "controller", "{}"),
    ("rms_error_rad", "RMS |e| [rad]", "{:.2e}"),
    ("max_error_after_transient_rad", "max |e| after transient [rad]", "{:.2e}"),
    ("final_error_rad", "final |e| [rad]", "{:.2e}"),
    ("ee_rms_error_m", "EE RMS [mm]", "mm"),
    ("exp_rate_per_s", "phi rate [1/s]", "{:.2f}"),
    ("torque_rms_Nm", "RMS |tau| [N m]", "{:.2f}"),
    ("torque_peak_Nm", "peak |tau_i| [N m]", "{:.1f}"),
    ("saturated_fraction", "saturated", "{:.1%}"),
    ("diverged", "diverged", "{}"),
)


def _fmt(value, fmt: str) -> str:
    if value is None:
        return "-"
    if fmt == "mm":
        return f"{1e3 * value:.3f}"
    try:
        if isinstance(value, float) and not np.isfinite(value):
            return "n/a"
        return fmt.format(value)
    except (ValueError, TypeError):
        return str(value)


def format_table(summary: dict) -> str:
    """A fixed-width table of the main metrics, one row per controller."""
    rows = [[title for _, title, _ in TABLE_COLUMNS]]
    for run in summary["runs"]:
        rows.append([_fmt(run.get(key), fmt) for key, _, fmt in TABLE_COLUMNS])
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = []
    for k, row in enumerate(rows):
        lines.append("  ".join(c.rjust(w) if i else c.ljust(w)
                               for i, (c, w) in enumerate(zip(row, widths, strict=True))))
        if k == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)


def format_markdown(summary: dict) -> str:
    """The same table in Markdown (for the README)."""
    head = [title.replace("|", "\\|") for _, title, _ in TABLE_COLUMNS]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for run in summary["runs"]:
        out.append("| " + " | ".join(_fmt(run.get(k), f) for k, _, f in TABLE_COLUMNS) + " |")
    return "\n".join(out)


def write_results(out: Path, rollouts: dict, experiment, setup=None) -> dict:
    """Save every rollout, compute metrics, write summary.json and the plots; return summary."""
    from manitrack.metrics import compute_metrics

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    runs = []
    for name, rollout in rollouts.items():
        path = rollout.save(out / f"{name}.npz")
        metrics = compute_metrics(rollout)
        metrics["file"] = path.name
        metrics["reason"] = rollout.meta.get("reason")
        metrics["wall_time_s"] = rollout.meta.get("wall_time_s")
        metrics["stability"] = rollout.meta.get("stability")
        runs.append(metrics)
    first = next(iter(rollouts.values()))
    summary = {
        "robot": first.meta.get("robot", {}).get("name"),
        "plant": first.meta.get("plant"),
        "experiment": experiment.as_dict() if hasattr(experiment, "as_dict") else experiment,
        "plant_report": first.meta.get("plant_report"),
        "runs": runs,
        "plots": [],
    }
    summary["plots"] = plot_results(out, rollouts)
    write_json_atomic(out / "summary.json", summary)
    return summary


def _save_png(fig, path: Path) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    write_bytes_atomic(path, buf.getvalue())
    return path.name


def plot_results(out: Path, rollouts: dict) -> list[str]:
    """The comparison plots (see the module docstring); returns the file names."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    robot = next(iter(rollouts.values())).meta.get("robot", {})
    title = f"{robot.get('name', '')}: " if robot else ""
    tiny = 1e-16  # log plots: zero would not show
    files = []

    fig, ax = plt.subplots(figsize=(8, 4))
    for name, ro in rollouts.items():
        ax.semilogy(ro.t, np.linalg.norm(ro.e, axis=1) + tiny, label=name)
    ax.set(xlabel="t [s]", ylabel="|e| = |q (-) r| [rad]", title=title + "joint error")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    files.append(_save_png(fig, out / "joint_error.png"))
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(8, 4))
    for name, ro in rollouts.items():
        ax.semilogy(ro.t, np.maximum(ro.phi, tiny), label=name)
    ax.set(xlabel="t [s]", ylabel="phi(q, r) (each law's own Kp)",
           title=title + "error function phi (log scale): slope = convergence rate")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    files.append(_save_png(fig, out / "phi.png"))
    plt.close(fig)

    n = len(rollouts)
    fig, axes = plt.subplots(n, 1, figsize=(8, 2.6 * n), sharex=True, squeeze=False)
    names = robot.get("joint_names") or []
    for ax, (name, ro) in zip(axes[:, 0], rollouts.items(), strict=True):
        for j in range(ro.torque.shape[1]):
            ax.plot(ro.t, ro.torque[:, j], lw=0.8, label=names[j] if j < len(names) else str(j))
        ax.set(ylabel="torque [N m]", title=name)
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(fontsize=7, ncol=4, loc="upper right")
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(title + "joint torques")
    files.append(_save_png(fig, out / "torque.png"))
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(8, 4))
    for name, ro in rollouts.items():
        ax.semilogy(ro.t, 1e3 * np.linalg.norm(ro.ee_pos - ro.ee_pos_ref, axis=1) + tiny,
                    label=name)
    ax.set(xlabel="t [s]", ylabel="|p - p_ref| [mm]", title=title + "end-effector position error")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    files.append(_save_png(fig, out / "ee_error.png"))
    plt.close(fig)
    return files
