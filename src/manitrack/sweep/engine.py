"""Running the runs of a sweep: chunks, the lockstep engine with its serial fallback, rows.

A *chunk* is at most ``chunk_size`` runs of one lockstep group (:func:`group_key`) in table
order: the cut depends only on the sweep file, so a resumed or a Ray sweep runs the same chunks.
:func:`run_chunk` returns one row per run: its inputs and the metrics of
:func:`manitrack.metrics.compute_metrics`, or its error.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Executor, as_completed
from pathlib import Path
from typing import Any

import numpy as np

from manitrack.cases import CASES
from manitrack.cases.arm import Setup, prepare, run_experiment
from manitrack.errors import ConfigurationError, DivergenceError, ManitrackError
from manitrack.metrics import compute_metrics
from manitrack.results import save_portable, to_json
from manitrack.sweep.lockstep import group_key, lockstep_reason, run_group
from manitrack.sweep.spec import Run, SweepSpec, describe_point


@dataclasses.dataclass
class Sweep:
    """What the runs of one sweep share in one process, made for it and passed down (never kept
    at module level): ``runs`` by index (a Ray task's: its chunk's) and ``shared``, prepare()'s
    dict of their robots and checked references (one per setting, across this process's chunks)."""

    name: str
    runs: Sequence[Run] | Mapping[int, Run]
    shared: dict = dataclasses.field(default_factory=dict)

    def keep_in_worker(self) -> None:
        """Keep this sweep for :func:`in_worker` (a local worker, as its pool forks); one thread."""
        _forked_for[:] = [self]
        one_thread()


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


def _row(run: Run, engine: str, note: str | None, metrics: dict | None,
         error: str | None) -> dict[str, Any]:
    """A run's row: index, law, every experiment field, the swept values, then its outcome."""
    exp = {f.name: getattr(run.experiment, f.name) for f in dataclasses.fields(run.experiment)}
    row = {"run": run.index, "law": run.law,
           **{k: _cell(v) for k, v in {**exp, **run.point}.items() if k != "controllers"},
           "engine": engine, "engine_note": note}
    if metrics is None:
        return {**row, "status": "failed", "error": error}
    return {**row, "status": "diverged" if metrics.get("diverged") else "ok", "error": None,
            **{k: _cell(v) for k, v in metrics.items() if k not in ("controller", "label")}}


def run_chunk(sweep: Sweep, indices: list[int], *, threads: int = 1,
              logs_dir: str | None = None, pool: Executor | None = None,
              progress: Callable[[int], None] | None = None) -> list[dict[str, Any]]:
    """The rows of the runs ``indices`` of ``sweep`` (one chunk), in that order.

    Lockstep runs are stepped together on ``threads`` threads; the others run on the serial
    runner (on the ``pool``'s workers if given), their rows saying why (``engine_note``). A run
    that fails records its error. ``progress(n)`` is called as runs finish.
    """
    progress = progress or (lambda n: None)
    rows: dict[int, dict] = {}
    lock: list[tuple[Run, Setup]] = []
    serial: list[tuple[Run, Setup | None, str | None]] = []
    for run in (sweep.runs[i] for i in indices):
        if run.case != "arm":  # the other cases run serially, on their own runner
            serial.append((run, None, None))
            continue
        try:
            setup = prepare(run.experiment, sweep.shared)
        except (ManitrackError, ValueError) as exc:
            rows[run.index] = _row(run, "serial", None, None, f"{exc}")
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
                             threads=threads, progress=progress)
        except (ManitrackError, ValueError) as exc:  # the whole group falls back
            serial.extend((r, s, f"lockstep refused the group: {exc}") for r, s in lock)
            lock, logs = [], []
        for (run, _), rollout in zip(lock, logs, strict=True):
            rows[run.index] = _outcome(run, "lockstep", None, logs_dir, lambda r=rollout: r)
    if pool is not None and len(serial) > 1:  # on the local engine's worker processes
        futures = {pool.submit(in_worker, _serial_row, run, None, why, logs_dir): run
                   for run, _, why in serial}
        for fut in as_completed(futures):
            rows[futures[fut].index] = fut.result()
            progress(1)
        serial = []
    for run, setup, why in serial:
        rows[run.index] = _serial_row(sweep, run, setup, why, logs_dir)
        progress(1)
    return [rows[i] for i in indices]


def _outcome(run: Run, engine: str, note: str | None, logs_dir: str | None,
             rollout_of: Callable) -> dict:
    """The row of the run ``rollout_of()`` gives, its log saved; its error if that fails."""
    try:
        ro = rollout_of()
        if logs_dir is not None:
            save_portable(ro, Path(logs_dir) / log_name(run.index), Path(logs_dir))
        return _row(run, engine, note, compute_metrics(ro), None)
    except DivergenceError as exc:
        return _row(run, engine, note, None, f"diverged: {exc}")
    except (ManitrackError, ValueError, FloatingPointError) as exc:
        return _row(run, engine, note, None, f"{exc}")


def _serial_row(sweep: Sweep, run: Run, setup: Setup | None, why: str | None,
                logs_dir: str | None) -> dict:
    """One run on the serial runner, as a row; an arm run without its ``setup`` (on a worker
    process) is prepared here."""
    try:
        setup = setup or (prepare(run.experiment, sweep.shared) if run.case == "arm" else None)
    except (ManitrackError, ValueError) as exc:
        return _row(run, "serial", None, None, f"{exc}")
    return _outcome(run, "serial", why, logs_dir, lambda: (
        run_experiment(run.experiment, setup=setup) if run.case == "arm"
        else CASES[run.case].run_experiment(run.experiment))[run.law])


_forked_for: list[Sweep] = []  # in a local worker process only: the sweep it was forked for


def in_worker(fn: Callable, *args, **kwargs):
    """``fn(sweep, *args, **kwargs)`` on a local worker (a task of its pool): the sweep it was
    forked with, the parent's runs (not derived again) and the worker's own ``shared`` dict."""
    return fn(_forked_for[0], *args, **kwargs)


def collect(futures: dict, finished: Callable[[int, list[dict]], None]) -> None:
    """``finished(k, rows)`` as each future (``futures``: future -> chunk k) ends."""
    for fut in as_completed(futures):
        finished(futures.pop(fut), fut.result())  # popped: rows are not kept here


def one_thread() -> None:
    """One BLAS and one OpenMP thread in this worker process: the workers share the cores."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)


def log_name(index: int) -> str:
    return f"run-{index:06d}.npz"


def prepare_all(sweep: Sweep, indices: list[int] | None = None) -> None:
    """Check every run (or runs ``indices``) as its command would before simulating (limits,
    gains, stability, the initial state); name the first bad one. Only ``sweep.shared`` keeps."""
    for run in sweep.runs if indices is None else [sweep.runs[i] for i in indices]:
        try:
            if run.case != "arm":
                CASES[run.case].plan(run.experiment)
                continue
            setup = prepare(run.experiment, sweep.shared)
            setup.robot.check_configuration(setup.q0, name="q0 (the reference's start plus "
                                            "initial_error)")
        except ManitrackError as exc:
            law = f", {run.law}" if run.case == "arm" else ""
            raise ConfigurationError(f"{sweep.name}: run {run.index} ({describe_point(run.point)}"
                                     f"{law}) would fail before simulating: {exc}") from exc
