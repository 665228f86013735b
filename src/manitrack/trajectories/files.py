r"""Trajectory files: a table reader (CSV, Parquet, .npz) and the joint-space file reference.

A joint trajectory file has a column ``t`` [s] (strictly increasing) and one column per joint,
``q_1`` .. ``q_n`` or the joints' names, optionally ``qdot_*`` [rad/s] and ``qddot_*``
[rad/s^2]. :class:`FileTrajectory` is the C2 piecewise quintic matching, at every sample, theta
and the file's derivatives, or those of the not-a-knot cubic spline through the samples (no
rest forced at either end). See docs/trajectories.md.
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from manitrack.arrays import load_npz
from manitrack.errors import TrajectoryError
from manitrack.model.robot import RobotModel, joint_ranges
from manitrack.trajectories.joint import WaypointSpline, knot_times

MAX_BYTES = 200 * 2**20  # a trajectory file larger than this is refused before it is read
MAX_ROWS = 2_000_000


def read_table(path: str | Path, what: str) -> dict[str, np.ndarray]:
    """The columns of a CSV (header line, comma-separated numbers), Parquet or .npz file, by
    lower-case name; refuses a missing, oversized, unreadable or non-numeric file, naming it."""
    path = Path(path)
    if not path.is_file():
        raise TrajectoryError(f"{what} {path} does not exist; pass the file's path as 'path'")
    size = path.stat().st_size
    if size > MAX_BYTES:
        raise TrajectoryError(f"{what} {path.name} has {size / 2**20:.0f} MB, over the limit of "
                              f"{MAX_BYTES // 2**20} MB: resample it to a lower rate")
    suffix = path.suffix.lower()
    try:
        if suffix == ".parquet":
            import pyarrow.parquet as pq

            rows = pq.ParquetFile(path).metadata.num_rows
            cols = {} if rows > MAX_ROWS else {k: np.asarray(v, float) for k, v in
                                               pq.read_table(path).to_pydict().items()}
        elif suffix == ".npz":
            cols = {k: np.asarray(v, float).ravel()
                    for k, v in load_npz(path, TrajectoryError, f"{what} {path.name}").items()}
            rows = max((len(v) for v in cols.values()), default=0)
        else:
            with path.open() as fh:
                header = [c.strip().strip("\"'") for c in fh.readline().split(",")]
                data = np.loadtxt(fh, delimiter=",", ndmin=2, max_rows=MAX_ROWS + 1)
            if data.size and data.shape[1] != len(header):
                raise ValueError(f"{data.shape[1]} cells a row, the header has {len(header)}")
            rows, cols = len(data), dict(zip(header, data.T, strict=False))
    except TrajectoryError:
        raise
    except (OSError, ValueError, TypeError, KeyError, UnicodeDecodeError,
            zipfile.BadZipFile) as exc:
        raise TrajectoryError(f"cannot read {what} {path.name}: {exc}. Give a CSV with a header "
                              "line and numbers only, a Parquet file or an .npz") from exc
    if rows > MAX_ROWS:
        raise TrajectoryError(f"{what} {path.name} has more than {MAX_ROWS:,} rows (the limit): "
                              "resample it to a lower rate or cut it into shorter files")
    cols = {k.strip().lower(): v for k, v in cols.items()}
    for name, v in cols.items():
        if not np.all(np.isfinite(v)):
            k = int(np.flatnonzero(~np.isfinite(v))[0])
            raise TrajectoryError(f"{what} {path.name}: column {name!r} row {k + 1} is "
                                  f"{v[k]} (NaN, inf or empty); every cell must be a number")
    return cols


def _columns(cols: dict, robot: RobotModel, prefix: str, path: Path) -> np.ndarray | None:
    """(K, nv) from the columns ``prefix_1..n`` or ``prefix<joint name>``, or None if absent."""
    names = ([f"{prefix}_{i + 1}" for i in range(robot.nv)],
             [f"{prefix}_{j}".lower() if prefix != "q" else j.lower() for j in robot.joint_names])
    for keys in names:
        if all(k in cols for k in keys):
            return np.stack([cols[k] for k in keys], axis=1)
    if prefix == "q":
        raise TrajectoryError(
            f"joint trajectory file {path.name}: columns {sorted(cols)}; expected t and "
            f"q_1..q_{robot.nv} or the joint names {', '.join(robot.joint_names)} (optionally "
            "qdot_*, qddot_*)"
        )
    return None


class FileTrajectory(WaypointSpline):
    """A recorded joint trajectory (module docstring); ``duration`` is the last sample's time
    (a piecewise quintic held at its ends, as the waypoint spline, with other knot derivatives)."""

    def __init__(self, robot: RobotModel, path: str | Path):
        from scipy.interpolate import CubicSpline

        path = Path(path)
        cols = read_table(path, "joint trajectory file")
        if "t" not in cols:
            raise TrajectoryError(f"joint trajectory file {path.name} has no column 't' [s]; "
                                  f"its columns: {sorted(cols)}")
        t = knot_times(cols["t"], f"joint trajectory file {path.name}: the times", line=2)
        theta = _columns(cols, robot, "q", path)
        for iv, _, mid, half in joint_ranges(robot.pin_model):
            out = np.flatnonzero(np.abs(theta[:, iv] - mid) > half + 1e-9)
            if out.size:
                k = int(out[0])
                raise TrajectoryError(
                    f"joint trajectory file {path.name}: joint {robot.joint_names[iv]!r} is "
                    f"{theta[k, iv]:.4g} at t = {t[k]:g} s (row {k + 1}), outside its limits "
                    f"[{mid - half:.4g}, {mid + half:.4g}]; {out.size} samples are outside"
                )
        cs = CubicSpline(t, theta, axis=0, bc_type="not-a-knot")
        vel = _columns(cols, robot, "qdot", path)
        acc = _columns(cols, robot, "qddot", path)
        if acc is None:
            acc = cs(t, 2) if vel is None else CubicSpline(t, vel, axis=0)(t, 1)
        self._knots_at(robot, t, theta, cs(t, 1) if vel is None else vel, acc, source=path.name)

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "file": self.source, "samples": len(self.times)}
