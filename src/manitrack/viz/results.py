"""Reading and checking saved runs for replay (a results folder, one ``.npz`` log, Rollouts):
``t``, ``q``, ``r`` of any case and an arm's robot; each problem a ResultsError with its fix.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from manitrack.errors import ManitrackError, ResultsError
from manitrack.model import RobotModel, load_robot
from manitrack.results import SUMMARY, load_summary, resolve_robot_meta
from manitrack.rollout import Rollout

#: what :func:`load_runs` accepts
Results = str | os.PathLike | Rollout | Sequence[Rollout | str | os.PathLike]
KINDS = ("joint", "attitude", "pointing", "pose")  # the cases replay shows (a hook each)


@dataclass(frozen=True, eq=False)
class ReplayRun:
    """One run ready to replay: its finite prefix, its case, its robot (arms) and a label."""

    rollout: Rollout  # the leading samples whose t, q and r are finite (all arrays cut there)
    robot: RobotModel | None  # the arm it was logged for; None for the other cases
    label: str  # e.g. "computed-torque"; "(diverged at 2.31 s)" is appended when it diverged
    kind: str = "joint"  # the case: "joint" (arms), "attitude", "pointing" or "pose"

    t = property(lambda self: self.rollout.t, doc="[s]")
    q = property(lambda self: self.rollout.q)
    r = property(lambda self: self.rollout.r)

    def ee_paths(self) -> tuple[np.ndarray, np.ndarray]:
        """Actual and reference end-effector positions (n, 3) [m], logged or recomputed."""
        return tuple(np.asarray(self.rollout.arrays[k], float)
                     if k in self.rollout.arrays and self.rollout.arrays[k].shape[1:] == (3,)
                     else self.robot.ee_positions(x)
                     for k, x in (("ee_pos", self.q), ("ee_pos_ref", self.r)))


def result_files(path: str | os.PathLike, *, complete: bool = False) -> list[Path]:
    """The rollout files of a results folder (in summary.json order, checked by
    :func:`manitrack.results.load_summary`), every ``*.npz`` of a folder without summary.json
    (sorted by name; refused if ``complete``), or the single file given."""
    path = Path(path)
    if not path.exists():
        raise ResultsError(
            f"no results at {path}: pass a results folder written by 'manitrack run' or "
            "'manitrack compare', or one of its .npz logs"
        )
    if path.is_file():
        return [path]
    if complete or (path / SUMMARY).is_file():  # a refused run has no log
        files = [path / run["file"] for run in load_summary(path)["runs"]
                 if isinstance(run, dict) and run.get("file")]
    else:
        files = sorted(path.glob("*.npz"))
    if not files:
        raise ResultsError(
            f"{path} holds no runs (no summary.json and no .npz logs); pass the folder written by "
            "'manitrack run' or 'manitrack compare'"
        )
    return files


def load_runs(results: Results, *, robot: RobotModel | None = None) -> list[ReplayRun]:
    """Load and validate runs for replay.

    ``results`` is a results folder, one ``.npz`` log, a Rollout, or a list of Rollouts / log
    paths. The robot of each arm run is loaded from its metadata (``meta["robot"]``: ``spec``,
    ``package_dirs``, ``locked_joints``), unless ``robot`` is given, which then serves every run.
    Raises :class:`ResultsError` for a missing or corrupt file, a case replay cannot show, runs
    of several cases, or a log whose joint count does not match the robot.
    """
    single = isinstance(results, (Rollout, str, os.PathLike))
    items: list[tuple[Rollout, str]] = []
    for i, item in enumerate([results] if single else results):
        if isinstance(item, Rollout):
            items.append((item, "<Rollout>" if single else f"<Rollout {i}>"))
        elif isinstance(item, (str, os.PathLike)):
            items.extend((Rollout.load(f), str(f)) for f in result_files(item))
        else:
            raise ResultsError(
                f"cannot replay a {type(item).__name__}: pass Rollout objects, .npz paths "
                "or a results folder"
            )
    if not items:
        raise ResultsError("nothing to replay: the list of runs is empty")
    loaded: dict[str, RobotModel] = {}  # each robot of these runs loaded once
    runs = [_validate(rollout, source, robot, loaded) for rollout, source in items]
    kinds = sorted({run.kind for run in runs})
    if len(kinds) > 1:
        raise ResultsError(f"cannot replay runs of several cases ({kinds}) in one scene; replay "
                           "each results folder on its own")
    if robot is not None and kinds != ["joint"]:
        raise ResultsError(f"--robot/--urdf: for arm results only; these are {kinds[0]} runs")
    return runs


def _robot_for(meta: dict, source: str, loaded: dict[str, RobotModel]) -> RobotModel:
    info = meta.get("robot")
    if not isinstance(info, dict) or not info.get("spec"):
        raise ResultsError(
            f"{source}: the log does not say which robot it was run on (meta['robot']['spec'] "
            "is missing); pass the robot explicitly (manitrack replay --robot SPEC)"
        )
    if Path(source).is_file():  # a portable log's paths are relative to its folder
        info = resolve_robot_meta(info, Path(source).parent)
    key = repr([info.get(k) for k in ("spec", "package_dirs", "locked_joints")])  # the load's
    try:
        if key not in loaded:
            loaded[key] = load_robot(info["spec"], package_dirs=info.get("package_dirs") or (),
                                     locked_joints=info.get("locked_joints"),
                                     fixed_base=True)  # a logged run: a fixed (welded) base
        return loaded[key]
    except ManitrackError as exc:
        raise ResultsError(
            f"{source}: cannot load the robot {info['spec']!r} the run was logged for: {exc}"
        ) from exc


def _validate(rollout: Rollout, source: str, robot: RobotModel | None, loaded: dict) -> ReplayRun:
    meta = dict(rollout.meta)
    kind = meta.get("kind", "joint")
    if kind not in KINDS:
        raise ResultsError(f"{source} is a {kind!r} run; replay shows the cases {list(KINDS)} "
                           "(written by run / compare, attitude, pointing and pose)")
    missing = [k for k in ("t", "q", "r") if k not in rollout.arrays]
    if missing:
        raise ResultsError(
            f"{source} lacks the arrays {missing} that replay needs (it has "
            f"{sorted(rollout.arrays)}); re-run it with the current 'manitrack run'"
        )
    model = None
    if kind == "joint":
        model = robot if robot is not None else _robot_for(meta, source, loaded)
        for key in ("q", "r"):
            arr = rollout.arrays[key]
            if arr.ndim != 2 or arr.shape[1] != model.nq:
                raise ResultsError(
                    f"{source}: {key} has shape {arr.shape}, but robot {model.name!r} has nq = "
                    f"{model.nq} configuration coordinates (joints {list(model.joint_names)}). "
                    "The log was written for a different robot (or different locked joints): "
                    "replay it with the robot it was run on (--robot SPEC), or re-run it")
        info = meta.get("robot")
        logged = info.get("joint_names") if isinstance(info, dict) else None
        if logged is not None and list(logged) != list(model.joint_names):
            raise ResultsError(
                f"{source}: the log's joints {list(logged)} are not robot {model.name!r}'s "
                f"joints {list(model.joint_names)}; replay it with the robot it was run on "
                "(--robot SPEC)")
    t = np.asarray(rollout.t, float)
    if len(t) == 0:
        raise ResultsError(f"{source} is empty (no samples); re-run it")
    finite = np.isfinite(t) & np.all([np.isfinite(np.reshape(rollout.arrays[k], (len(t), -1)))
                                      .all(axis=1) for k in ("q", "r")], axis=0)
    n_valid = len(t) if finite.all() else int(np.argmin(finite))
    if n_valid == 0:
        raise ResultsError(
            f"{source}: the first sample of t, q or r is not finite: nothing to show"
        )
    if n_valid > 1 and not np.all(np.diff(t[:n_valid]) > 0):
        raise ResultsError(f"{source}: the time array t is not strictly increasing; re-run it")
    label = str(meta.get("label") or meta.get("controller") or Path(source).stem)
    if meta.get("diverged") or n_valid < len(t):
        label += f" (diverged at {t[n_valid - 1]:.2f} s)"
    rollout = Rollout({k: a[:n_valid] for k, a in rollout.arrays.items()}, rollout.meta)
    return ReplayRun(rollout=rollout, robot=model, label=label, kind=kind)

