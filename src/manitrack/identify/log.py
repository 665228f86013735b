r"""Reading a joint log and turning it into the samples an identification needs.

A log is (t, q, optionally v, tau) per joint, from a manitrack results folder (one run of it),
a rollout ``.npz``, or a CSV / Parquet table with a ``t`` column and, per joint i (from 1, in
the model's joint order), ``q_i``, optionally ``qdot_i``, and ``tau_i`` (the joint's name may
stand for i: ``q_shoulder_pan_joint``).

Preprocessing (:func:`preprocess`): the log is cut at its gaps (a step over ``gap_factor``
times the median step), each piece is interpolated linearly onto a uniform grid of the median
step, filtered by a zero-phase Butterworth low-pass (``scipy.signal.sosfiltfilt``, order 4,
cut-off f_c) and differentiated by central differences of the filtered signal:

    q_f = LP(q),   v = d/dt q_f,   a = d/dt v,   tau_f = LP(tau),   s = LP(tanh(v / v_s))

(the torque passes the same filter, and so does the smooth sign of the Coulomb term, the one
regressor column that is not smooth: filtered apart, the step of the measured Coulomb torque
would become a ramp, which the viscous term absorbs). The ends of every piece (3 / f_c seconds,
the filter's transient) are dropped.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from manitrack.errors import ManitrackError
from manitrack.model.robot import RobotModel
from manitrack.trajectories.files import MAX_ROWS


@dataclass(frozen=True, eq=False)
class JointLog:
    """A raw log: t (N,) [s], q (N, nv) joint angles [rad], v (N, nv) or None [rad/s],
    tau (N, nv) [N m]; ``manitrack`` is True for a log manitrack wrote (no torque sensor bias),
    ``plant`` what its plant applied (``plant_damping``, ``plant_friction``, ``payload``)."""

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray | None
    tau: np.ndarray
    source: str
    manitrack: bool = False
    plant: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class Samples:
    """Filtered samples on uniform pieces: q (angles), v, a, tau, each (N, nv); t (N,) [s];
    ``sign`` LP(tanh(v / v_s)), the smooth sign passed through the same filter."""

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    tau: np.ndarray
    sign: np.ndarray
    cutoff_hz: float
    dt: float  # [s] the uniform step of the pieces
    pieces: int

    def split(self, heldout: float) -> tuple[Samples, Samples]:
        """(fit, held-out): the held-out part is the last ``heldout`` fraction of the time."""
        t_cut = self.t[0] + (1.0 - heldout) * (self.t[-1] - self.t[0])
        first = self.t < t_cut
        return self.subset(first), self.subset(~first)

    def subset(self, keep: np.ndarray) -> Samples:
        return Samples(self.t[keep], self.q[keep], self.v[keep], self.a[keep], self.tau[keep],
                       self.sign[keep], self.cutoff_hz, self.dt, self.pieces)


# ----------------------------------------------------------------------------- reading
def read_log(path: str | Path, robot: RobotModel, *, run: str | None = None) -> JointLog:
    """Read ``path`` (results folder, .npz, .csv, .parquet) for ``robot``; refuse bad input."""
    path = Path(path)
    if not path.exists():
        raise ManitrackError(f"--log {path} does not exist; pass a results folder, an .npz "
                             "rollout, or a CSV / Parquet table")
    if path.is_dir():
        log = _read_results(path, robot, run)
    elif path.suffix.lower() == ".npz":
        log = _read_rollout(path, robot)
    elif path.suffix.lower() in (".csv", ".parquet", ".pq"):
        log = _read_table(path, robot)
    else:
        raise ManitrackError(f"--log {path}: unknown kind of file (expected a results folder, "
                             ".npz, .csv or .parquet)")
    check_log(log, robot)
    return log


def _read_results(folder: Path, robot: RobotModel, run: str | None) -> JointLog:
    from manitrack.results import load_summary

    runs = [r for r in load_summary(folder)["runs"] if r.get("file")]
    labels = [r.get("label") or r.get("controller") or Path(r["file"]).stem for r in runs]
    if not runs:
        raise ManitrackError(f"--log {folder} holds no saved run; record one with manitrack run")
    if run is None and len(runs) > 1:
        raise ManitrackError(f"--log {folder} holds {len(runs)} runs ({', '.join(labels)}): "
                             "pick one with --run LAW")
    if run is not None and run not in labels:
        raise ManitrackError(f"--run {run!r} is not in {folder}; its runs are "
                             f"{', '.join(labels)}")
    chosen = runs[0] if run is None else runs[labels.index(run)]
    return _read_rollout(folder / chosen["file"], robot)


def _read_rollout(path: Path, robot: RobotModel) -> JointLog:
    from manitrack.rollout import Rollout

    ro = Rollout.load(path)
    for key in ("q", "v", "torque"):
        if key not in ro.arrays:
            raise ManitrackError(f"--log {path} has no {key!r} array; it is not a joint log")
    q = np.asarray(ro.q, float)
    if q.ndim != 2 or q.shape[1] != robot.nq:
        raise ManitrackError(f"--log {path} has q of shape {q.shape}, but {robot.name} has "
                             f"{robot.nq} coordinates (joints {list(robot.joint_names)}); "
                             "pass the robot the log was recorded on (--robot / --urdf)")
    angles = np.array([robot.to_angles(x) for x in q]) if robot.nq != robot.nv else q
    exp = dict(ro.meta.get("experiment") or {})
    plant = {k: exp.get(k) for k in ("plant_damping", "plant_friction", "payload")}
    return JointLog(np.asarray(ro.t, float), angles, np.asarray(ro.v, float),
                    np.asarray(ro.torque, float), str(path.name), manitrack=True, plant=plant)


def _read_table(path: Path, robot: RobotModel) -> JointLog:
    import pyarrow as pa

    try:  # one pass: rows counted as the batches stream in, or from Parquet's metadata
        if path.suffix.lower() == ".csv":
            from pyarrow import csv

            # the types are inferred from the first block: read integer columns as floats, so
            # that a later block's 0.5 in them parses
            first = csv.open_csv(path).schema
            floats = {n: pa.float64() for n, t in zip(first.names, first.types, strict=True)
                      if pa.types.is_integer(t)}
            reader = csv.open_csv(path, convert_options=csv.ConvertOptions(column_types=floats))
            batches, rows = [], 0
            for batch in reader:
                rows += batch.num_rows
                if rows > MAX_ROWS:
                    break
                batches.append(batch)
            table = pa.Table.from_batches(batches, schema=reader.schema)
        else:
            import pyarrow.parquet as pq

            rows = pq.ParquetFile(path).metadata.num_rows
            table = pq.read_table(path) if rows <= MAX_ROWS else None
    except Exception as exc:  # pyarrow's errors (ArrowInvalid, OSError) name the problem
        raise ManitrackError(f"cannot read --log {path}: {exc}") from exc
    if rows > MAX_ROWS:
        raise ManitrackError(f"--log {path} has more than {MAX_ROWS:,} rows (the limit): resample "
                             "it to a lower rate or cut it into shorter logs")
    columns = {name: np.asarray(c.to_numpy(zero_copy_only=False), float)
               for name, c in zip(table.column_names, table.columns, strict=True)
               if pa.types.is_integer(c.type) or pa.types.is_floating(c.type)}
    names = robot.joint_names
    if "t" not in columns:
        raise ManitrackError(f"--log {path} has no numeric 't' column [s]; columns: "
                             f"{', '.join(table.column_names)}")

    def joint_columns(prefix: str, required: bool) -> np.ndarray | None:
        found = [next((columns[k] for k in (f"{prefix}_{i}", f"{prefix}_{name}") if k in columns),
                      None) for i, name in enumerate(names, start=1)]
        if all(c is None for c in found) and not required:
            return None
        missing = [f"{prefix}_{i} ({n})"
                   for i, (n, c) in enumerate(zip(names, found, strict=True), 1) if c is None]
        if missing:
            extra = sorted(k for k in columns if k.startswith(prefix + "_")
                           and k[len(prefix) + 1:] not in {*map(str, range(1, len(names) + 1)),
                                                           *names})
            raise ManitrackError(
                f"--log {path} lacks {', '.join(missing)}: {robot.name} has {len(names)} joints "
                f"{list(names)}" + (f"; the table has {', '.join(extra)}, which match none"
                                    if extra else "")
                + f". Name the columns {prefix}_1..{prefix}_{len(names)} or {prefix}_<joint>")
        return np.stack(found, axis=1)

    q = joint_columns("q", True)
    tau = joint_columns("tau", True)
    v = joint_columns("qdot", False)
    surplus = [k for k in columns if k.startswith("q_") and k[2:].isdigit()
               and int(k[2:]) > len(names)]
    if surplus:
        raise ManitrackError(f"--log {path} has {len(names) + len(surplus)} joints' columns "
                             f"(up to {max(surplus, key=lambda k: int(k[2:]))}) but "
                             f"{robot.name} has {len(names)}: pass the robot it was recorded on")
    return JointLog(columns["t"], q, v, tau, path.name)


def check_log(log: JointLog, robot: RobotModel) -> None:
    """Refuse a log with NaN / Inf, a time that does not increase, or the wrong joint count."""
    for name, a in (("t", log.t), ("q", log.q), ("qdot", log.v), ("tau", log.tau)):
        if a is None:
            continue
        if a.shape[0] != log.t.shape[0] or (a.ndim == 2 and a.shape[1] != robot.nv):
            raise ManitrackError(f"--log {log.source}: {name} has shape {a.shape}, expected "
                                 f"({log.t.shape[0]}, {robot.nv}) for {robot.name}")
        bad = ~np.isfinite(a)
        if bad.any():
            k = int(np.flatnonzero(bad.reshape(len(a), -1).any(axis=1))[0])
            raise ManitrackError(f"--log {log.source}: {name} is not finite (NaN or Inf) at "
                                 f"sample {k} (t = {log.t[k]:g} s); drop or repair those rows")
    steps = np.diff(log.t)
    if np.any(steps <= 0):
        k = int(np.flatnonzero(steps <= 0)[0])
        raise ManitrackError(f"--log {log.source}: time does not increase at sample {k + 1} "
                             f"(t = {log.t[k]:g} s then {log.t[k + 1]:g} s); sort the rows by "
                             "time and drop duplicates")


# ----------------------------------------------------------------------------- filtering
def preprocess(log: JointLog, *, cutoff_hz: float, friction_velocity: float,
               gap_factor: float = 5.0) -> Samples:
    """Uniform, filtered and differentiated pieces of ``log`` (see the module docstring)."""
    from scipy.signal import butter, sosfiltfilt

    dt = float(np.median(np.diff(log.t)))
    nyquist = 0.5 / dt
    if not 0 < cutoff_hz < 0.8 * nyquist:
        raise ManitrackError(f"--cutoff {cutoff_hz:g} Hz must be in (0, {0.8 * nyquist:g}) Hz "
                             f"(0.8 of the log's Nyquist frequency at a {dt:g} s step)")
    sos = butter(4, cutoff_hz / nyquist, output="sos")
    edge = int(np.ceil(3.0 / cutoff_hz / dt))  # the filter's transient at each end [samples]
    cuts = np.flatnonzero(np.diff(log.t) > gap_factor * dt) + 1
    parts = []
    for idx in np.split(np.arange(len(log.t)), cuts):
        t0, t1 = log.t[idx[0]], log.t[idx[-1]]
        grid = t0 + dt * np.arange(int(np.floor((t1 - t0) / dt + 1e-9)) + 1)
        if len(grid) <= 2 * edge + 3 * 12:  # (sosfiltfilt's pad length is 3 x its 12 taps)
            continue
        q = sosfiltfilt(sos, _interp(grid, log.t[idx], log.q[idx]), axis=0)
        tau = sosfiltfilt(sos, _interp(grid, log.t[idx], log.tau[idx]), axis=0)
        v = np.gradient(q, dt, axis=0)
        a = np.gradient(v, dt, axis=0)
        sign = sosfiltfilt(sos, np.tanh(v / friction_velocity), axis=0)
        keep = slice(edge, len(grid) - edge)
        parts.append((grid[keep], q[keep], v[keep], a[keep], tau[keep], sign[keep]))
    if not parts:
        raise ManitrackError(f"--log {log.source}: no stretch of the log is longer than "
                             f"{2 * edge * dt + 36 * dt:g} s without a gap (over {gap_factor:g} "
                             "steps); record a longer, continuous excitation")
    t, q, v, a, tau, sign = (np.concatenate(x) for x in zip(*parts, strict=True))
    return Samples(t, q, v, a, tau, sign, float(cutoff_hz), dt, len(parts))


def _interp(grid: np.ndarray, t: np.ndarray, x: np.ndarray) -> np.ndarray:
    return np.stack([np.interp(grid, t, x[:, i]) for i in range(x.shape[1])], axis=1)


def log_summary(log: JointLog) -> dict[str, Any]:
    steps = np.diff(log.t)
    return {"source": log.source, "samples": int(len(log.t)),
            "duration_s": float(log.t[-1] - log.t[0]), "median_step_s": float(np.median(steps)),
            "uniform": bool(np.ptp(steps) <= 1e-6 * np.median(steps)),
            "plant": json.loads(json.dumps(log.plant))}
