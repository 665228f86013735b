"""The plots of a results folder (the folder itself is :mod:`manitrack.results`).

``manitrack run`` / ``compare`` write, beside summary.json and one ``<controller>.npz`` per run::

    joint_error.png            |q - r|(t) per controller (log scale)
    joint_error_per_joint.png  |q_i - r_i|(t), one panel per joint, every controller in each
    phi.png                    phi(q(t), r(t)) per controller (log scale)
    torque.png                 torques per joint, one panel per controller, with the effort
                               limits (dashed)
    ee_error.png               end-effector position error [mm] (and orientation error [deg]
                               for an end-effector reference)
    parameters.png             adaptive-pd's estimates (payload mass and centre of mass)

Each law has one colour in every plot and in the replay (:mod:`manitrack.viz.palette`); legends
stand outside the axes, so they cover no curve. Each file is written atomically into the folder
being built.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from manitrack.metrics import quaternion_angle
from manitrack.rollout import write_bytes_atomic
from manitrack.viz.palette import LAW_COLORS, colors_for, hex_color


def pyplot():
    """matplotlib.pyplot on the Agg backend (files, no window), as every plot here uses it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save_png(fig, path: Path) -> str:
    """Write ``fig`` to ``path`` atomically, close it, and return the file name."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    pyplot().close(fig)
    write_bytes_atomic(path, buf.getvalue())
    return path.name


def _outside(ax_or_fig, **kw):
    """A legend right of the axes: it covers no curve."""
    return ax_or_fig.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0, **kw)


def run_lines(rollouts: dict, values, ylabel: str, title: str, *, log: bool = True):
    """One line per run of ``values(rollout)`` against time (log scale unless ``log=False``):
    a law's run in its colour (:mod:`manitrack.viz.palette`), a diverged run marked so, the
    legend right of the axes. Returns the figure."""
    laws = all(name in LAW_COLORS for name in rollouts)  # else matplotlib's colour cycle
    colors = list(map(hex_color, colors_for(list(rollouts)))) if laws else [None] * len(rollouts)
    fig, ax = pyplot().subplots(figsize=(9, 4))
    for (name, ro), color in zip(rollouts.items(), colors, strict=True):
        y = np.asarray(values(ro), float)
        (ax.semilogy if log else ax.plot)(ro.t, y + 1e-16 if log else y, color=color,
                                          label=name + (" (diverged)" if ro.diverged else ""))
    ax.set(xlabel="time t [s]", ylabel=ylabel, title=title)  # log: + 1e-16, zero would not show
    ax.grid(True, which="both", alpha=0.3)
    _outside(ax)
    return fig


def figures(rollouts: dict) -> dict:
    """The comparison figures (matplotlib, Agg), by file name; the caller closes them."""
    plt = pyplot()

    robot = next(iter(rollouts.values())).meta.get("robot", {}) or {}
    title = f"{robot.get('name', '')}: " if robot.get("name") else ""
    tiny = 1e-16  # log plots: zero would not show
    color = dict(zip(rollouts, map(hex_color, colors_for(list(rollouts))), strict=True))
    names = list(robot.get("joint_names") or [])
    figs = {
        "joint_error.png": run_lines(rollouts, lambda ro: np.linalg.norm(ro.e, axis=1),
                                     "joint error |q - r| [rad]",
                                     title + "joint error (log scale)"),
        "phi.png": run_lines(rollouts, lambda ro: np.maximum(ro.phi, 0.0),
                             "error function phi(q, r)\n(each law's own Kp)",
                             title + "error function phi (log scale): slope = convergence rate"),
    }

    nv = next(iter(rollouts.values())).e.shape[1]
    ncol = 2 if nv > 1 else 1
    nrow = -(-nv // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(9, 1.9 * nrow + 0.6), sharex=True,
                             squeeze=False)
    for ax in axes.flat[nv:]:
        ax.axis("off")
    for j, ax in enumerate(axes.flat[:nv]):
        for name, ro in rollouts.items():
            ax.semilogy(ro.t, np.abs(ro.e[:, j]) + tiny, color=color[name], lw=0.9, label=name)
        ax.set_title(names[j] if j < len(names) else f"joint {j + 1}", fontsize=9)
        ax.set_ylabel("|q_i - r_i| [rad]", fontsize=8)
        ax.grid(True, which="both", alpha=0.3)
        if j // ncol == nrow - 1 or j + ncol >= nv:
            ax.set_xlabel("time t [s]")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", bbox_to_anchor=(0.5, 1.0),
               ncol=len(labels), frameon=False)
    fig.suptitle(title + "joint error per joint (log scale)", y=1.06)
    fig.tight_layout()
    figs["joint_error_per_joint.png"] = fig

    effort = robot.get("effort_limit") or []
    n = len(rollouts)
    fig, axes = plt.subplots(n, 1, figsize=(9, 2.6 * n), sharex=True, squeeze=False)
    cmap = plt.get_cmap("viridis")  # joints: not the laws' colours
    for ax, (name, ro) in zip(axes[:, 0], rollouts.items(), strict=True):
        peak = float(np.max(np.abs(ro.torque))) if ro.torque.size else 1.0
        for j in range(ro.torque.shape[1]):
            c = cmap(0.9 * j / max(1, ro.torque.shape[1] - 1))
            ax.plot(ro.t, ro.torque[:, j], lw=0.8, color=c,
                    label=names[j] if j < len(names) else str(j))
            lim = effort[j] if j < len(effort) else None
            if lim is not None and np.isfinite(lim) and lim < 3 * peak:  # in the plot's range
                ax.axhline(lim, color=c, ls="--", lw=0.7)
                ax.axhline(-lim, color=c, ls="--", lw=0.7)
        ax.set(ylabel="joint torque [N m]")
        ax.set_title(name, color=color[name], fontsize=10)
        ax.grid(True, alpha=0.3)
    _outside(axes[0, 0], fontsize=7, title="joint (dashed:\n+-effort limit)", title_fontsize=7)
    axes[-1, 0].set_xlabel("time t [s]")
    fig.suptitle(title + "joint torques")
    figs["torque.png"] = fig

    pose = all("ee_quat_ref" in ro.arrays for ro in rollouts.values())
    fig, axes = plt.subplots(2 if pose else 1, 1, figsize=(9, 6.5 if pose else 4), sharex=True,
                             squeeze=False)
    ax = axes[0, 0]
    for name, ro in rollouts.items():
        ax.semilogy(ro.t, 1e3 * np.linalg.norm(ro.ee_pos - ro.ee_pos_ref, axis=1) + tiny,
                    label=name, color=color[name])
    ax.set(ylabel="end-effector position error\n|p - p_ref| [mm]",
           title=title + "end-effector position error")
    if pose:  # an end-effector reference: the orientation error against the target too
        ax = axes[1, 0]
        for name, ro in rollouts.items():
            ax.semilogy(ro.t, np.degrees(quaternion_angle(ro.ee_quat_ref, ro.ee_quat)) + tiny,
                        label=name, color=color[name])
        ax.set(ylabel="orientation error\nangle(R_ref^T R) [deg]",
               title="end-effector orientation error")
    for ax in axes[:, 0]:
        ax.grid(True, which="both", alpha=0.3)
    _outside(axes[0, 0])
    axes[-1, 0].set_xlabel("time t [s]")
    figs["ee_error.png"] = fig
    return figs


def plot_results(out: Path, rollouts: dict) -> list[str]:
    """Write the comparison plots (see the module docstring); returns the file names."""
    return [_save_png(fig, Path(out) / name) for name, fig in figures(rollouts).items()]
