"""Running the runs of a sweep: chunks, the lockstep engine with its serial fallback, rows.

A sweep is cut into *chunks*: the runs of one lockstep group (see
:func:`manitrack.sweep.lockstep.group_key`) in table order, at most ``chunk_size`` at a time.
The cut depends only on the sweep file, so a resumed sweep and a Ray sweep run the very same
chunks. :func:`run_chunk` runs one chunk (on this machine, or on a Ray worker) and returns one
row per run: every input (the experiment's keys and the swept values) and every metric of
:func:`manitrack.metrics.compute_metrics`, or the error of a run that failed.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import os
import time
from collections.abc import Callable
from concurrent.futures import Executor, as_completed
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from manitrack.cases import CASES
from manitrack.cases.arm import Setup, prepare, run_experiment
from manitrack.controllers.joint import make_controller
from manitrack.errors import ConfigurationError, DivergenceError, ManitrackError
from manitrack.metrics import compute_metrics
from manitrack.results import save_portable
from manitrack.rollout import Rollout
from manitrack.simulate import control_grid, finish_rollout, robot_meta
from manitrack.sweep.lockstep import group_key, lockstep_reason, run_group
from manitrack.sweep.spec import Run, SweepSpec, describe_point
from manitrack.trajectories.joint import check_limits

ENGINE_LOCKSTEP = "lockstep"
ENGINE_SERIAL = "serial"
#: tests only: a folder; the first chunk to reach the middle of its work there waits to be killed
TEST_HOLD_ENV = "MANITRACK_SWEEP_TEST_HOLD"
TEST_HOLD_S = 60.0  # [s] the longest a held chunk waits before it goes on


def chunks(spec: SweepSpec) -> list[list[int]]:
    """Run indices of each chunk, in a fixed order that depends only on the sweep file."""
    groups: dict[tuple, list[int]] = {}
    for run in spec.runs():
        key = group_key(run.experiment) if run.case == "arm" else (run.case,)
        groups.setdefault(key, []).append(run.index)
    size = spec.chunk_size
    return [idx[k:k + size] for idx in groups.values() for k in range(0, len(idx), size)]


def _cell(v: Any) -> Any:
    """A table cell: scalars as they are, anything else as JSON text."""
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    if isinstance(v, np.generic):
        return v.item()
    return json.dumps(v, default=float)


def input_columns(run: Run) -> dict[str, Any]:
    """The inputs of a run: index, law, every experiment key, the swept values."""
    exp = run.experiment.as_dict()
    exp.pop("controllers", None)
    return {"run": run.index, "law": run.law,
            **{key: _cell(value) for key, value in {**exp, **run.point}.items()}}


def _lockstep_rollout(run: Run, setup: Setup, log, ee_ref: np.ndarray) -> Rollout:
    """The arrays compute_metrics reads, from a lockstep log (as finish_rollout derives them).

    W_total = phi + 1/2 edot^T G edot (Appendix B) with the law's metric G: the identity for
    computed torque (after the feedback transformation), else the controller model's M(q) =
    s M_nominal(q), evaluated for the whole log at once as s RNEA_0(q, 0, edot) (no gravity).
    """
    law = run.law
    kp = setup.gains[law].kp
    e = log.q - log.r
    edot = log.v - log.r_dot
    phi = 0.5 * np.einsum("ni,ij,nj->n", e, kp, e)  # phi = 1/2 e^T Kp e (JointSpaceError)
    if law == "computed-torque":
        kinetic = np.einsum("ni,ni->n", edot, edot)
    else:
        m_edot = np.empty_like(edot)
        pin.rneaInParallel(1, _pool0(setup.robot), np.ascontiguousarray(log.q).T,
                           np.zeros_like(edot).T, np.ascontiguousarray(edot).T, m_edot.T)
        kinetic = run.experiment.inertia_scale * np.einsum("ni,ni->n", edot, m_edot)
    return Rollout(
        arrays={"t": log.t, "e": e, "phi": phi, "W_total": phi + 0.5 * kinetic,
                "torque": log.torque, "ee_pos": log.ee_pos, "ee_pos_ref": ee_ref[:len(log.t)]},
        meta={"kind": "joint", "controller": law, "label": law, "robot": robot_meta(setup.robot),
              "diverged": log.reason is not None, "reason": log.reason},
    )


_POOLS: dict[str, pin.ModelPool] = {}


def _pool0(robot) -> pin.ModelPool:
    """A one-data pool of the robot's nominal model without gravity: RNEA_0(q, 0, a) = M(q) a."""
    key = robot.source
    if key not in _POOLS:
        model = robot.pin_model.copy()
        model.gravity = pin.Motion.Zero()
        _POOLS[key] = pin.ModelPool(model, 1)
    return _POOLS[key]


def _full_rollout(run: Run, setup: Setup, log) -> Rollout:
    """The runner's whole log (finish_rollout) for --keep-logs."""
    exp = run.experiment
    controller = make_controller(run.law, setup.controller_robot, setup.gains[run.law],
                                 compensate_damping=exp.compensate_damping)
    return finish_rollout(
        controller, log.t, log.q, log.v, log.r, log.r_dot, log.r_ddot, log.torque,
        meta={"experiment": exp.as_dict(), "plant": exp.plant, "controller": run.law,
              "label": run.law, "diverged": log.reason is not None, "reason": log.reason,
              "engine": ENGINE_LOCKSTEP, "dt_control": exp.dt_control,
              "realism": exp.realism().describe(), "robot": robot_meta(setup.robot)},
    )


def _row(run: Run, engine: str, note: str | None, metrics: dict | None,
         error: str | None) -> dict[str, Any]:
    row = {**input_columns(run), "engine": engine, "engine_note": note}
    if metrics is None:
        return {**row, "status": "failed", "error": error}
    return {**row, "status": "diverged" if metrics.get("diverged") else "ok", "error": None,
            **{k: _cell(v) for k, v in metrics.items() if k not in ("controller", "label")}}


class Preparer:
    """prepare() with the reference's limit check done once per distinct reference.

    The limit check (position, velocity and effort limits along the reference, an inverse
    dynamics per sample) costs more than the rest of prepare() and depends only on the robot and
    the reference, which most runs of a sweep share: it is run here, on the same grid as
    :func:`manitrack.experiment.prepare` uses, once per distinct (robot, reference samples).
    Runs with the same reference also get the same reference object, so that the lockstep
    engine and the end-effector path sample it once per chunk, not once per run.
    """

    KEEP = 256  # distinct references remembered

    def __init__(self) -> None:
        self._refs: dict[tuple, Any] = {}  # one reference object per distinct reference
        self._checked: set[tuple] = set()

    def __call__(self, exp):
        setup = prepare(exp.replace(check_limits=False))
        grid = np.linspace(0.0, exp.duration, min(2001, int(exp.duration / exp.dt_control) + 1))
        samples = setup.reference.sample(grid)
        key = (setup.robot.source, exp.trajectory, repr(exp.trajectory_params), exp.duration,
               _digest(samples.r, samples.r_dot, samples.r_ddot))
        if exp.check_limits and key not in self._checked:
            check_limits(setup.robot, samples)
            self._checked.add(key)
        if len(self._refs) >= self.KEEP:  # memory does not grow with the runs
            self._refs.clear()
            self._checked &= {key}
        reference = self._refs.setdefault(key, setup.reference)
        return dataclasses.replace(setup, experiment=exp, reference=reference)


def _digest(*arrays: np.ndarray) -> str:
    return hashlib.sha1(b"".join(np.ascontiguousarray(a).tobytes() for a in arrays)).hexdigest()


def _test_hold() -> None:
    """Tests only (``MANITRACK_SWEEP_TEST_HOLD=DIR``): lose a worker mid-chunk, for certain.

    The first chunk to get here (after its lockstep group ran, before its rows exist) claims
    ``DIR/held`` atomically (a hard link, which fails if it exists), writes its process id there
    and waits; a test kills that pid. Every later chunk, the re-run of the killed one included,
    finds the claim taken and goes on. Without the variable this does nothing.
    """
    folder = os.environ.get(TEST_HOLD_ENV)
    if not folder:
        return
    tmp = os.path.join(folder, f"held-{os.getpid()}.tmp")
    with open(tmp, "w") as f:
        f.write(str(os.getpid()))
    try:
        os.link(tmp, os.path.join(folder, "held"))
    except FileExistsError:
        return
    finally:
        os.unlink(tmp)
    time.sleep(TEST_HOLD_S)


def run_chunk(spec: SweepSpec, indices: list[int], *, threads: int = 1,
              logs_dir: str | None = None, setups: dict[int, Setup] | None = None,
              omp_threads: int | None = None, pool: Executor | None = None,
              progress: Callable[[int], None] | None = None) -> list[dict[str, Any]]:
    """Run the runs ``indices`` of ``spec`` (one chunk) and return their rows, in that order.

    Runs the lockstep engine can express are stepped together on ``threads`` threads; the
    others run on :func:`manitrack.experiment.run_experiment`, one at a time or, given a
    process ``pool``, on its workers, and their rows say why (``engine_note``). A run that fails
    records its error in its row. ``progress(n)`` is called as runs finish (a lockstep group's
    runs as its steps advance).
    """
    progress = progress or (lambda n: None)
    all_runs = runs_of(spec)
    runs = [all_runs[i] for i in indices]
    rows: dict[int, dict] = {}
    prep = _preparer()
    lock: list[tuple[Run, Setup]] = []
    serial: list[tuple[Run, Setup | None, str | None]] = []
    for run in runs:
        if run.case != "arm":  # the other cases run serially, on their own runner
            serial.append((run, None, None))
            continue
        try:
            setup = (setups or {}).get(run.index) or prep(run.experiment)
        except (ManitrackError, ValueError) as exc:
            rows[run.index] = _row(run, ENGINE_SERIAL, None, None, f"{exc}")
            progress(1)
            continue
        why = lockstep_reason(run.experiment, setup)
        if why is None:
            lock.append((run, setup))
        else:
            serial.append((run, setup, why))
    if lock:
        try:
            logs = run_group([r.experiment for r, _ in lock], [s for _, s in lock],
                             threads=threads, omp_threads=omp_threads, progress=progress)
        except (ManitrackError, ValueError) as exc:  # the whole group falls back
            serial.extend((r, s, f"lockstep refused the group: {exc}") for r, s in lock)
            lock, logs = [], []
        _test_hold()
        ee_ref: dict[int, np.ndarray] = {}  # per reference object (see Preparer)
        for (run, setup), log in zip(lock, logs, strict=True):
            key = id(setup.reference)
            if key not in ee_ref:
                ee_ref[key] = setup.robot.ee_positions(setup.reference.sample(_grid(run)).r)
            try:
                metrics = compute_metrics(_lockstep_rollout(run, setup, log, ee_ref[key]))
                if logs_dir is not None:
                    save_portable(_full_rollout(run, setup, log),
                                  Path(logs_dir) / log_name(run.index), Path(logs_dir))
                rows[run.index] = _row(run, ENGINE_LOCKSTEP, None, metrics, None)
            except ManitrackError as exc:
                rows[run.index] = _row(run, ENGINE_LOCKSTEP, None, None, f"{exc}")
    futures = {}
    if pool is not None and len(serial) > 1:  # on the local engine's worker processes
        futures = {pool.submit(_serial_in_worker, to_ship(spec), run.index, why, logs_dir): run
                   for run, _, why in serial}
        serial = []
    for run, setup, why in serial:
        rows[run.index] = _serial_row(run, setup, why, logs_dir)
        progress(1)
    for fut in as_completed(futures):
        run = futures[fut]
        rows[run.index] = fut.result()
        progress(1)
    return [rows[i] for i in indices]


def _serial_row(run: Run, setup: Setup, why: str | None, logs_dir: str | None) -> dict:
    """One run on the serial runner, as a row (its error in the row if it fails)."""
    try:
        ro = (run_experiment(run.experiment, setup=setup) if run.case == "arm"
              else CASES[run.case].run_experiment(run.experiment))[run.law]
        if logs_dir is not None:
            save_portable(ro, Path(logs_dir) / log_name(run.index), Path(logs_dir))
        return _row(run, ENGINE_SERIAL, why, compute_metrics(ro), None)
    except DivergenceError as exc:
        return _row(run, ENGINE_SERIAL, why, None, f"diverged: {exc}")
    except (ManitrackError, ValueError, FloatingPointError) as exc:
        return _row(run, ENGINE_SERIAL, why, None, f"{exc}")


_SPECS: dict[str, SweepSpec] = {}  # per process: a sweep file's runs, derived once


@functools.cache
def _preparer() -> Preparer:
    """This process's one Preparer: on a Ray worker or a pool worker, every chunk after the
    first finds its references checked and sampled already."""
    return Preparer()


def to_ship(spec: SweepSpec) -> SweepSpec:
    """``spec`` without its expanded runs (the file's values only): what a worker process or a
    Ray task is sent; :func:`runs_of` derives the runs there, once per process."""
    return dataclasses.replace(spec, _runs=[])


def runs_of(spec: SweepSpec) -> list[Run]:
    """``spec.runs()``, derived once per process: a Ray task or a worker process gets the
    sweep's values without its runs, and many chunks of it (a forked worker finds the runs its
    parent derived)."""
    return _SPECS.setdefault(spec.fingerprint(), spec).runs()


def _serial_in_worker(spec: SweepSpec, index: int, why: str | None,
                      logs_dir: str | None) -> dict:
    """A serial run on a worker process of the local engine (prepared there again)."""
    run = runs_of(spec)[index]
    try:
        setup = _preparer()(run.experiment) if run.case == "arm" else None
    except (ManitrackError, ValueError) as exc:
        return _row(run, ENGINE_SERIAL, None, None, f"{exc}")
    return _serial_row(run, setup, why, logs_dir)


def _grid(run: Run) -> np.ndarray:
    return control_grid(run.experiment.duration, run.experiment.dt_control)


def log_name(index: int) -> str:
    return f"run-{index:06d}.npz"


def prepare_all(spec: SweepSpec) -> int:
    """prepare() every run (limits, gains, stability) before anything runs; name the bad one.

    Returns the number of control steps the serial runner will take (runs the lockstep engine
    cannot express). Nothing else is kept (memory does not grow with the runs): each chunk
    prepares its runs again."""
    prep = Preparer()
    serial_steps = 0
    for run in runs_of(spec):
        if run.case != "arm":  # checked as its case's command does, before simulating
            try:
                CASES[run.case].plan(run.experiment)
            except ManitrackError as exc:
                where = f"{spec.name}: run {run.index} ({describe_point(run.point)})"
                raise ConfigurationError(f"{where} would fail before simulating: {exc}") from exc
            serial_steps += len(_grid(run))
            continue
        try:
            setup = prep(run.experiment)
            setup.robot.check_configuration(setup.q0, name="q0 (the reference's start plus "
                                            "initial_error)")
        except ManitrackError as exc:
            raise ConfigurationError(
                f"{spec.name}: run {run.index} ({describe_point(run.point)}, {run.law}) would "
                f"fail before simulating: {exc}"
            ) from exc
        if lockstep_reason(run.experiment, setup) is not None:
            serial_steps += len(_grid(run))
    return serial_steps
