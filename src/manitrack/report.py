"""The plots of a results folder (:mod:`manitrack.results`; the files: docs/results.md).

Each law has one colour in every plot and in the replay (:mod:`manitrack.viz.palette`); legends
stand outside the axes, in layouts fixed in advance (no tight-bbox search); lines are drawn from
:func:`decimate`'d series, which keep every extremum. Each file is written atomically, by
processes forked for it (:class:`Forked`): one started before the runs, which imports matplotlib
while they simulate, and a second one for half of the figures where a second CPU is free.
"""

from __future__ import annotations

import contextlib
import ctypes
import io
import os
import pickle
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from manitrack.errors import ResultsError
from manitrack.metrics import quaternion_angle
from manitrack.rollout import write_bytes_atomic
from manitrack.viz.palette import LAW_COLORS, colors_for, hex_color

COLUMNS = 800  # pixel columns of a plot's axes (9 in at 110 dpi, less the margins)
STYLES = ("-", "--", "-.", ":")  # run k's line style
TINY = 1e-16  # log plots: zero would not show


def pyplot():
    """matplotlib.pyplot on the Agg backend (files, no window), as every plot here uses it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_png(fig, path: Path) -> str:
    """Write ``fig`` to ``path`` atomically, close it, and return the file name."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    pyplot().close(fig)
    write_bytes_atomic(path, buf.getvalue())
    return path.name


class Forked(contextlib.AbstractContextManager):
    """``work(payload)`` in a process forked now, which imports matplotlib while the caller goes
    on; :meth:`send` hands it the payload (pickled), :meth:`result` returns what ``work``
    returned or raises what it raised. Leaving the ``with`` block ends the process (a SIGKILL
    after an error: the caller's error stands, and nothing more is written), as does the end of
    the caller (Linux's PR_SET_PDEATHSIG). With ``fork=False`` (nothing to draw), or where
    ``os.fork`` is missing, ``work`` runs in the caller when the payload is sent."""

    def __init__(self, work: Callable[[Any], Any], fork: bool = True):
        if not (fork and hasattr(os, "fork")):
            self.work, self.pid, self.w, self.r = work, 0, None, None
            return
        (r_in, self.w), (self.r, w_out) = os.pipe(), os.pipe()
        parent, self.pid = os.getpid(), os.fork()
        if self.pid:
            os.close(r_in), os.close(w_out)
            return
        try:  # the child: never returns (os._exit), so no caller's cleanup runs twice
            with contextlib.suppress(AttributeError):  # (Linux only)
                ctypes.CDLL(None).prctl(1, 9)  # PR_SET_PDEATHSIG, SIGKILL: ends with its parent
            if os.getppid() != parent:  # (which ended before that)
                return
            os.close(self.w), os.close(self.r)
            pyplot()
            with os.fdopen(r_in, "rb") as fh:
                payload = fh.read()  # b"": nothing sent, the caller gave up
            try:
                data = pickle.dumps((True, work(pickle.loads(payload)))) if payload else b""
            except BaseException as exc:  # noqa: BLE001 - raised in the caller instead
                try:
                    pickle.loads(data := pickle.dumps((False, exc)))
                except Exception:  # an exception that does not survive pickling
                    data = pickle.dumps((False, RuntimeError("".join(
                        traceback.format_exception(exc)))))
            with os.fdopen(w_out, "wb") as fh:
                fh.write(data)
        finally:
            os._exit(0)

    def send(self, payload: Any) -> None:
        if self.w is None:
            self.out = self.work(payload)
            return
        with os.fdopen(self.w, "wb") as fh:
            fh.write(pickle.dumps(payload))
        self.w = None

    def result(self) -> Any:
        if self.r is None:
            return self.out
        with os.fdopen(self.r, "rb") as fh:
            data = fh.read()
        self.r, self.pid, status = None, 0, os.waitpid(self.pid, 0)[1]
        if not data:
            raise ResultsError(f"the plotting process ended without a result (wait status "
                               f"{status}); nothing was saved")
        ok, out = pickle.loads(data)
        if not ok:
            raise out
        return out

    def __exit__(self, *exc) -> None:
        for fd in {self.w, self.r} - {None}:
            os.close(fd)
        if self.pid:
            if exc[0] is not None:
                os.kill(self.pid, 9)  # SIGKILL: nothing more goes into the folder
            os.waitpid(self.pid, 0)


def decimate(t, y, columns: int = COLUMNS) -> tuple[np.ndarray, np.ndarray]:
    """The samples of a line that a plot ``columns`` pixels wide can show: in each of
    ``columns`` runs of consecutive samples, the minimum and the maximum (and the first and
    last samples), in time order; a line of at most ``2 columns`` samples is kept whole.
    Non-finite values are never taken for an extremum unless a run holds nothing else."""
    t, y = np.asarray(t), np.asarray(y, float)
    n = len(y)
    if n <= 2 * columns:
        return t, y
    size = -(-n // columns)  # samples per column
    pad = columns * size - n
    finite = np.isfinite(y)
    lo = np.r_[np.where(finite, y, np.inf), np.full(pad, np.inf)].reshape(columns, size)
    hi = np.r_[np.where(finite, y, -np.inf), np.full(pad, -np.inf)].reshape(columns, size)
    pairs = np.sort(np.c_[lo.argmin(axis=1), hi.argmax(axis=1)], axis=1)  # in time order
    idx = np.r_[0, (pairs + size * np.arange(columns)[:, None]).ravel(), n - 1]
    idx = idx[idx < n]  # (not the padding)
    idx = idx[np.r_[True, np.diff(idx) > 0]]  # each sample once
    return t[idx], y[idx]


def fixed_layout(fig, *, right: float = 2.5, top: float = 0.45, bottom: float = 0.55) -> None:
    """A fixed layout: margins [in] for the labels, the title and a legend at the right."""
    w, h = fig.get_size_inches()
    fig.subplots_adjust(left=0.9 / w, right=1 - right / w, top=1 - top / h, bottom=bottom / h,
                        hspace=0.35)


def legend_right(ax_or_fig, **kw):
    """A legend right of the axes: it covers no curve."""
    return ax_or_fig.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0, **kw)


def _runs(ax, rollouts: dict, values, *, log: bool, lw: float = 1.0, mark: bool = True) -> None:
    """A line of ``values(rollout)`` per run (or its :class:`PlotRun`'s line named ``values``):
    its law's colour (matplotlib's colour cycle when a run is no law), its name, run k of n in
    line style ``STYLES[k % 4]`` and earlier runs drawn wider (``lw`` to 2.5 ``lw``), so that a
    run identical to an earlier one leaves it visible at both edges; on a log scale, y + TINY
    (so that zero shows), minor ticks at 2 and 5."""
    from matplotlib.ticker import LogLocator

    colors = (list(map(hex_color, colors_for(list(rollouts)))) if all(
        name in LAW_COLORS for name in rollouts) else [f"C{k % 10}" for k in range(len(rollouts))])
    n = len(rollouts)
    for k, ((name, ro), color) in enumerate(zip(rollouts.items(), colors, strict=True)):
        t, y = ro.lines[values] if isinstance(values, str) else decimate(ro.t, values(ro))
        (ax.semilogy if log else ax.plot)(
            t, y + TINY if log else y, color=color, ls=STYLES[k % len(STYLES)],
            lw=lw * (1 + 1.5 * (n - 1 - k) / max(1, n - 1)),
            label=name + (" (diverged)" if mark and ro.diverged else ""))
    if log:
        ax.yaxis.set_minor_locator(LogLocator(subs=(2.0, 5.0)))
    ax.grid(True, which="both", alpha=0.3)


def run_lines(rollouts: dict, values, ylabel: str, title: str, *, log: bool = True,
              more: tuple = ()):
    """A figure of :func:`_runs` against time (log scale unless ``log=False``), the legend right
    of the axes, each ``(values, ylabel, title)`` of ``more`` in a panel below."""
    panels = ((values, ylabel, title), *more)
    fig, axes = pyplot().subplots(len(panels), 1, figsize=(9, 4 + 2.5 * len(more)),
                                  sharex=True, squeeze=False)
    for ax, (values, ylabel, title) in zip(axes[:, 0], panels, strict=True):
        _runs(ax, rollouts, values, log=log)
        ax.set_ylabel(ylabel)
        ax.set_title(title, y=1.0)  # y given: matplotlib does not search for its place
    axes[-1, 0].set_xlabel("time t [s]")
    legend_right(axes[0, 0])
    fixed_layout(fig)
    return fig


def joint_panels(rollouts: dict, names: list, values, ylabel: str, title: str, *,
                 log: bool, limits=None):
    """One panel per joint j (titled by its name): each :class:`PlotRun`'s line ``values + str(j)``
    and ``limits[j]`` (if given and finite) dashed at +-limit; a title, then the legend above."""
    nv = len(names)
    ncol = 2 if nv > 1 else 1
    nrow = -(-nv // ncol)
    fig, axes = pyplot().subplots(nrow, ncol, figsize=(9, 1.9 * nrow + 1.3), sharex=True,
                                  squeeze=False)
    for ax in axes.flat[nv:]:
        ax.axis("off")
    for j, ax in enumerate(axes.flat[:nv]):
        _runs(ax, rollouts, f"{values}{j}", log=log, lw=0.8, mark=False)
        lim = limits[j] if limits is not None and j < len(limits) else None
        if lim is not None and np.isfinite(lim):
            for sign in (1, -1):
                ax.axhline(sign * lim, color="k", ls="--", lw=0.7,
                           label="effort limit" if sign > 0 else None)
        ax.set_title(names[j], fontsize=9, y=1.0)
        ax.set_ylabel(ylabel, fontsize=8)
        if j + ncol >= nv:
            ax.set_xlabel("time t [s]")
    h = fig.get_size_inches()[1]
    fig.suptitle(title, y=1 - 0.12 / h, va="top")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="center", bbox_to_anchor=(0.5, 1 - 0.6 / h),
               ncol=len(labels), frameon=False, fontsize=9)
    fixed_layout(fig, right=0.3, top=0.95)
    return fig


@dataclass(frozen=True, eq=False)
class PlotRun:
    """What the plots (and the replay) keep of a run once its log is saved: its metadata and
    its :func:`decimate`'d lines by name, so that the runs of a comparison need not all be held
    at full resolution. Pickled (for a plotting process) without its replay."""

    meta: dict
    nv: int  # joints
    lines: dict  # name -> (t, y), decimated; "parameters": adaptive-pd's (see plot_run)
    replay: object = None  # what the replay needs of the run (a Rollout), if asked

    diverged = property(lambda self: bool(self.meta.get("diverged", False)))

    def __reduce__(self):
        return PlotRun, (self.meta, self.nv, self.lines)


def plot_run(ro, name: str | None = None, *, replay: object = None) -> PlotRun:
    """The :class:`PlotRun` of a Rollout (a PlotRun is returned as it is): the lines of
    :func:`figures`, and under "parameters" adaptive-pd's estimates (none for the other laws):
    (panel 0 (mass) or 1 (centre of mass), label ``name: ...`` (default its meta's label),
    line options, t, y)."""
    if isinstance(ro, PlotRun):
        return ro
    e, t = ro.e, ro.t
    ys = {"joint_error": np.linalg.norm(e, axis=1), "phi": np.maximum(ro.phi, 0.0),
          "ee_position": 1e3 * np.linalg.norm(ro.ee_pos - ro.ee_pos_ref, axis=1)}
    if "ee_quat_ref" in ro.arrays:  # an end-effector reference: its orientation error
        ys["ee_orientation"] = np.degrees(quaternion_angle(ro.ee_quat_ref, ro.ee_quat))
    for j in range(e.shape[1]):
        ys[f"abs_e{j}"], ys[f"torque{j}"] = np.abs(e[:, j]), ro.torque[:, j]
    lines = {key: decimate(t, y) for key, y in ys.items()}
    name, cfg, params = name or ro.meta.get("label"), ro.meta.get("controller_config") or {}, []
    th = ro.arrays.get("theta_hat") if len(ro) else None
    if th is not None and cfg.get("adapt") == "payload":
        m = th[:, 0]
        # c = h / m is meaningless while the mass estimate is still near zero
        ok = np.abs(m) > 0.05 * max(float(np.abs(m).max()), 1e-12)
        c = np.where(ok[:, None], th[:, 1:4] / np.where(ok, m, 1.0)[:, None], np.nan)
        params = [(0, f"{name}: payload mass", {}, m)]
        params += [(1, f"{name}: c_{axis}", {}, 1e3 * c[:, k]) for k, axis in enumerate("xyz")]
    elif th is not None:
        names = cfg.get("parameters") or []
        for k in range(0, th.shape[1], 10):  # each link's m, h (3), I (6)
            label = f"{name}: " + (names[k].rsplit(".", 1)[0] if k < len(names) else str(k // 10))
            m = th[:, k]
            ok = np.abs(m) > 1e-6
            cn = np.where(ok, np.linalg.norm(th[:, k + 1:k + 4], axis=1) / np.where(ok, m, 1.0),
                          np.nan)
            params += [(0, label, {"lw": 0.9}, m), (1, label, {"lw": 0.9}, 1e3 * cn)]
    lines["parameters"] = [(panel, label, kw, *decimate(t, y)) for panel, label, kw, y in params]
    return PlotRun(dict(ro.meta), e.shape[1], lines, replay)


def parameters_figure(runs: list[PlotRun]):
    """adaptive-pd's estimated inertial parameters against time: the payload mass and centre of
    mass (true value dashed when the plant's is known), or each link's mass and |centre of
    mass| for ``--adapt all``."""
    fig, (ax_m, ax_c) = pyplot().subplots(2, 1, figsize=(9, 6), sharex=True)
    for ro in runs:
        cfg = ro.meta.get("controller_config") or {}
        for panel, label, kw, t, y in ro.lines["parameters"]:
            (ax_m, ax_c)[panel].plot(t, y, label=label, **kw)
        if cfg.get("adapt") == "payload":
            true = (ro.meta.get("experiment") or {}).get("payload")
            if true is not None:  # a point mass at the frame origin
                ax_m.axhline(float(true), ls="--", color="k", lw=1,
                             label=f"true payload {float(true):g} kg")
                ax_c.axhline(0.0, ls="--", color="k", lw=1, label="true centre of mass")
            ax_c.set_ylabel(f"payload centre of mass in {cfg.get('adapt_frame')} [mm]")
            continue
        ax_c.set_ylabel("|centre of mass| from the joint [mm]")
    ax_m.set_ylabel("mass estimate [kg]")
    ax_m.set_title("adaptive-pd: estimated inertial parameters", y=1.0)  # no place search
    ax_c.set_xlabel("time t [s]")
    for ax in (ax_m, ax_c):
        ax.grid(True, alpha=0.3)
        legend_right(ax, fontsize=7)
    fixed_layout(fig, right=2.9)
    return fig


def figures(rollouts: dict) -> dict:
    """The comparison figures (matplotlib, Agg) of Rollouts or :class:`PlotRun` objects, by file
    name, each drawn when called (``parameters.png`` if a run is adaptive-pd's); the caller
    closes them."""
    rollouts = {n: plot_run(ro, n) for n, ro in rollouts.items()}
    robot = next(iter(rollouts.values())).meta.get("robot", {}) or {}
    title = f"{robot.get('name', '')}: " if robot.get("name") else ""
    nv = next(iter(rollouts.values())).nv
    names = [*(robot.get("joint_names") or [])[:nv]]
    names += [f"joint {j + 1}" for j in range(len(names), nv)]
    pose = all("ee_orientation" in ro.lines for ro in rollouts.values())
    adaptive = [ro for ro in rollouts.values() if ro.lines["parameters"]]
    return {
        "joint_error.png": lambda: run_lines(rollouts, "joint_error", "joint error |q - r| [rad]",
                                             title + "joint error (log scale)"),
        "phi.png": lambda: run_lines(
            rollouts, "phi", "error function phi(q, r)\n(each law's own Kp)",
            title + "error function phi (log scale): slope = convergence rate"),
        "joint_error_per_joint.png": lambda: joint_panels(
            rollouts, names, "abs_e", "|q_i - r_i| [rad]",
            title + "joint error per joint (log scale)", log=True),
        "torque.png": lambda: joint_panels(
            rollouts, names, "torque", "torque [N m]",
            title + "joint torques (dashed: the joint's effort limits)", log=False,
            limits=robot.get("effort_limit") or None),
        "ee_error.png": lambda: run_lines(
            rollouts, "ee_position", "end-effector position error\n|p - p_ref| [mm]",
            title + "end-effector position error",
            more=(("ee_orientation", "orientation error\nangle(R_ref^T R) [deg]",
                   "end-effector orientation error"),)
            if pose else ()),  # an end-effector reference: the orientation error against the target
        **({"parameters.png": lambda: parameters_figure(adaptive)} if adaptive else {}),
    }


def plot_results(out: Path, rollouts: dict) -> list[str]:
    """Write the :func:`figures` of Rollouts or :class:`PlotRun` objects, each atomically, every
    second one by a forked process where a second CPU is free; returns the file names."""
    jobs = figures(rollouts)

    def draw(names):
        return [save_png(jobs[name](), Path(out) / name) for name in names]

    if len(jobs) < 2 or (os.cpu_count() or 1) < 2:
        return draw(list(jobs))
    with Forked(draw) as other:
        other.send(list(jobs)[1::2])
        mine, theirs = draw(list(jobs)[::2]), other.result()
    return [name for name in jobs if name in mine + theirs]
