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
from collections.abc import Callable
from concurrent.futures import Executor, as_completed
from pathlib import Path
from typing import Any

import numpy as np

from manitrack.cases import CASES
from manitrack.cases.arm import Setup, prepare, run_experiment
from manitrack.errors import ConfigurationError, DivergenceError, ManitrackError
from manitrack.metrics import compute_metrics
from manitrack.results import save_portable, to_json
from manitrack.simulate import control_grid
from manitrack.sweep.lockstep import group_key, lockstep_reason, run_group
from manitrack.sweep.spec import Run, SweepSpec, describe_point
from manitrack.trajectories.joint import check_limits

ENGINE_LOCKSTEP = "lockstep"
ENGINE_SERIAL = "serial"


def chunks(spec: SweepSpec) -> list[list[int]]:
    """Run indices of each chunk, in a fixed order that depends only on the sweep file."""
    groups: dict[tuple, list[int]] = {}
    for run in spec.runs():
        key = group_key(run.experiment) if run.case == "arm" else (run.case,)
        groups.setdefault(key, []).append(run.index)
    size = spec.chunk_size
    return [idx[k:k + size] for idx in groups.values() for k in range(0, len(idx), size)]


def _cell(v: Any) -> Any:
    """A table cell: scalars as they are, anything else as strict JSON text ("[null, 0.1]")."""
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    if isinstance(v, np.generic):
        return v.item()
    return to_json(v, indent=None)


def input_columns(run: Run) -> dict[str, Any]:
    """The inputs of a run: index, law, every experiment key, the swept values."""
    exp = run.experiment.as_dict()
    exp.pop("controllers", None)
    return {"run": run.index, "law": run.law,
            **{key: _cell(value) for key, value in {**exp, **run.point}.items()}}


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
        for (run, _), rollout in zip(lock, logs, strict=True):
            try:
                metrics = compute_metrics(rollout)
                if logs_dir is not None:
                    save_portable(rollout, Path(logs_dir) / log_name(run.index), Path(logs_dir))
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


def prepare_all(spec: SweepSpec, indices: list[int] | None = None) -> int:
    """prepare() every run (or runs ``indices``: limits, gains, stability) before anything
    runs; name the bad one.

    Returns the number of control steps the serial runner will take (runs the lockstep engine
    cannot express). Nothing else is kept (memory does not grow with the runs): each chunk
    prepares its runs again."""
    prep = _preparer()  # a worker that checks a chunk finds its references checked later
    serial_steps = 0
    for run in runs_of(spec) if indices is None else [runs_of(spec)[i] for i in indices]:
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
