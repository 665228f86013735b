"""The plots of a results folder (the folder itself is :mod:`manitrack.results`).

``manitrack run`` / ``compare`` write, beside summary.json and one ``<controller>.npz`` per run::

    joint_error.png        |e(t)| per controller (log scale)
    phi.png                phi(q(t), r(t)) per controller (log scale)
    torque.png             torques per joint, one panel per controller
    ee_error.png           end-effector position error [mm] (and orientation error [deg] for
                           an end-effector reference)
    parameters.png         adaptive-pd's estimates (payload mass and centre of mass)

Each file is written atomically into the folder being built.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from manitrack.rollout import write_bytes_atomic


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

    pose = all("ee_quat_ref" in ro.arrays for ro in rollouts.values())
    fig, axes = plt.subplots(2 if pose else 1, 1, figsize=(8, 6.5 if pose else 4), sharex=True,
                             squeeze=False)
    ax = axes[0, 0]
    for name, ro in rollouts.items():
        ax.semilogy(ro.t, 1e3 * np.linalg.norm(ro.ee_pos - ro.ee_pos_ref, axis=1) + tiny,
                    label=name)
    ax.set(ylabel="|p - p_ref| [mm]", title=title + "end-effector position error")
    if pose:  # an end-effector reference: the orientation error against the target too
        from manitrack.metrics import quaternion_angle

        ax = axes[1, 0]
        for name, ro in rollouts.items():
            ax.semilogy(ro.t, np.degrees(quaternion_angle(ro.ee_quat_ref, ro.ee_quat)) + tiny,
                        label=name)
        ax.set(ylabel="angle(R_ref^T R) [deg]", title="end-effector orientation error")
    for ax in axes[:, 0]:
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    axes[-1, 0].set_xlabel("t [s]")
    files.append(_save_png(fig, out / "ee_error.png"))
    plt.close(fig)
    return files
