"""Run a sweep into a folder: claim it, validate every run, run the missing chunks, write results.

:func:`run_sweep` is what ``manitrack sweep`` calls. Chunks are written atomically as they
finish, each with the fingerprint of its sweep and runs, so ``resume=True`` runs only those
missing, damaged or another sweep's, and gives the uninterrupted table. The local engine runs on
``--workers`` forked processes (:func:`worker_pool`); how and why: docs/sweeps.md.
"""

from __future__ import annotations

import gc
import json
import multiprocessing
import os
import shutil
import signal
import sys
import threading
import time
import warnings
from collections import Counter
from collections.abc import Callable
from concurrent.futures import Executor, ProcessPoolExecutor
from pathlib import Path
from typing import Any

from manitrack.errors import ConfigurationError
from manitrack.report import pyplot
from manitrack.results import HOLDER, Claim, claim, write_errors, write_summary
from manitrack.rollout import write_json_atomic
from manitrack.sweep import output
from manitrack.sweep.engine import Sweep, chunks, collect, in_worker, prepare_all, run_chunk
from manitrack.sweep.spec import SweepSpec

FORMAT = "manitrack.sweep/1"
ENGINES = ("local", "ray")


def _start(out: Path, spec: SweepSpec) -> None:
    """Check what ``out`` holds against this sweep (one clear line for a damaged folder)."""
    manifest = out / "sweep.json"
    try:
        old = json.loads(manifest.read_text())
    except FileNotFoundError:
        raise ConfigurationError(f"--resume: {out} holds no sweep (no sweep.json) to resume; "
                                 "run without --resume") from None
    except (OSError, ValueError) as exc:
        raise ConfigurationError(f"--resume: {manifest} is unreadable ({exc}); the folder is "
                                 "damaged: run the sweep again with --overwrite") from exc
    if not isinstance(old, dict) or old.get("format") != FORMAT:
        raise ConfigurationError(f"--resume: {manifest} is not a {FORMAT} manifest (a "
                                 f"{type(old).__name__}); the folder is damaged: run the sweep "
                                 "again with --overwrite")
    if old.get("fingerprint") != spec.fingerprint():
        raise ConfigurationError(
            f"--resume: {out} holds a different sweep ({old.get('name')}, fingerprint "
            f"{old.get('fingerprint')}; this file gives {spec.fingerprint()}): the sweep file "
            "changed since; choose another --out, or --overwrite")


def cap_workers(workers: int | None, n_chunks: int) -> int:
    """``--workers``, at most the cores, and at most the chunks when there are several."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    asked = int(workers or cores or 1)
    if asked < 1:
        raise ConfigurationError(f"--workers must be >= 1, got {asked}")
    capped = min(asked, cores or 1, n_chunks if n_chunks > 1 else asked)
    if workers and capped < asked:
        warnings.warn(f"--workers {asked} capped to {capped} ({cores} cores, {n_chunks} chunks "
                      "to run)", stacklevel=2)
    return capped


def run_sweep(spec: SweepSpec, out: str | Path | Claim, *, engine: str = "local",
              workers: int | None = None, address: str | None = None, resume: bool = False,
              keep_logs: bool = False, progress: bool = True, overwrite: bool = False,
              default: bool = False) -> dict[str, Any]:
    """Run ``spec`` into ``out`` (see the module docstring); return the sweep's summary.

    ``out`` is a folder (claimed here: ``overwrite``, ``default`` as in
    :func:`manitrack.results.claim`) or a :class:`~manitrack.results.Claim` taken already.
    """
    t_start = time.perf_counter()
    if engine not in ENGINES:
        raise ConfigurationError(f"unknown engine {engine!r}; choose from {', '.join(ENGINES)}")
    taken = out if isinstance(out, Claim) else claim(out, keep=overwrite or resume,
                                                     default=default and not resume)
    with taken, write_errors(taken.path, "the chunks written are kept (finish with --resume)"):
        return _run(spec, taken.path, engine, workers, address, resume, keep_logs, progress,
                    t_start)


def _run(spec, out: Path, engine, workers, address, resume, keep_logs, progress, t_start):
    if resume:
        _start(out, spec)
    if engine == "ray":
        from manitrack.sweep.ray_engine import require_ray

        require_ray()
    plan, sweep = chunks(spec), Sweep(spec.name, spec.runs())  # this sweep's state (engine)
    done, redo = set(), []
    for k in range(len(plan)) if resume else ():
        rows, why = output.read_chunk(out, k, output.chunk_fingerprint(spec, plan[k]))
        if rows is not None:
            done.add(k)
        elif why:
            redo.append(f"chunk {k} {why}")
    if redo:
        warnings.warn(f"{len(redo)} chunks in {out} are run again ({redo[0]}"
                      f"{', ...' if len(redo) > 1 else ''})", stacklevel=2)
    todo = [k for k in range(len(plan)) if k not in done]
    workers = workers if address else cap_workers(workers, len(todo))  # a cluster: its CPUs
    # before any thread of ours exists (progress bar, MuJoCo's and OpenMP's pools): see worker_pool
    pool = worker_pool(workers, spec.n_runs, sweep) if engine == "local" else None
    bar = None
    try:  # every run's checks first, on the workers if any (setups are rebuilt per chunk)
        if pool is None:
            prepare_all(sweep)
        else:
            for fut in [pool.submit(in_worker, prepare_all, c) for c in plan]:
                fut.result()  # the first bad run in run order is named
        t_check = time.perf_counter() - t_start
        for name in set(os.listdir(out)) - {HOLDER} if not resume else ():  # --overwrite
            path = out / name
            shutil.rmtree(path) if path.is_dir() and not path.is_symlink() else path.unlink()
        write_summary(out, "sweep", {"name": spec.name, "complete": False})  # replaced at the end
        write_json_atomic(out / "sweep.json", {
            "format": FORMAT, "name": spec.name, "fingerprint": spec.fingerprint(),
            "runs": spec.n_runs, "chunks": len(plan), "chunk_size": spec.chunk_size})
        logs = str(out / "logs") if keep_logs else None
        if logs:
            os.makedirs(logs, exist_ok=True)
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=spec.n_runs, initial=sum(len(plan[k]) for k in done), unit="run",
                       desc=f"sweep {spec.name}", file=sys.stderr, smoothing=0.1)

        def finished(k: int, rows: list[dict], counted: bool = False) -> None:
            output.write_chunk(out, k, rows, output.chunk_fingerprint(spec, plan[k]))
            if bar is not None and not counted:
                bar.update(len(rows))

        t0 = time.perf_counter()
        if engine == "local":
            run_chunks_local(sweep, plan, todo, finished, workers=workers, pool=pool,
                             progress=None if bar is None else bar.update, logs_dir=logs)
        else:
            from manitrack.sweep.ray_engine import run_chunks_on_ray

            run_chunks_on_ray(sweep, plan, todo, finished, workers=workers, address=address,
                              logs_dir=logs)
        run_time, ran = time.perf_counter() - t0, sum(len(plan[k]) for k in todo)
        rows = [r for k in range(len(plan)) for r in
                output.read_chunk(out, k, output.chunk_fingerprint(spec, plan[k]))[0] or []]
        output.write_table(out, rows)
        plots = output.write_plots(out, spec, rows, pool)  # the figures on the workers
    except BaseException:
        if pool is not None:  # a bad run, a chunk failed, or Ctrl-C: stop the workers now
            for proc in list(pool._processes.values()):  # noqa: SLF001 - public only in 3.14
                proc.kill()
        raise
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
        if bar is not None:
            bar.close()
    summary = {
        "name": spec.name, "engine": engine, "workers": workers, **output.summary_counts(rows),
        "ran_now": ran, "resumed_chunks": len(plan) - len(todo), "chunks": len(plan),
        "run_time_s": run_time, "check_time_s": t_check,
        "engines": dict(Counter(r["engine"] for r in rows)),
        "serial_reasons": dict(Counter(r["engine_note"] for r in rows if r.get("engine_note"))),
        "table": "table.parquet", "csv": "table.csv", "report": "report.md", "plots": plots,
        "logs": "logs/" if keep_logs else None,
    }
    summary["wall_time_s"] = time.perf_counter() - t_start  # set-up and this report included
    summary["runs_per_s"] = ran / summary["wall_time_s"]
    output.write_report(out, spec, rows, summary, plots)
    return write_summary(out, "sweep", summary)


WATCH_PARENT_S = 0.5  # [s] how often a worker checks that the sweep that forked it still runs


def worker_pool(workers: int, n_tasks: int, sweep: Sweep):
    """The local engine's worker processes, or None (one worker, or one task to share out):
    forked at once with ``sweep`` (for ``in_worker``), before the sweep starts any thread; they
    ignore Ctrl-C and exit when the sweep's process is gone (docs/sweeps.md)."""
    if workers < 2 or n_tasks < 2:
        return None
    gc.collect()  # a worker inherits no garbage (a Ray client's, freed in a fork, crashes it)
    pyplot()  # imported once, here: the workers that draw the sweep's plots inherit it
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("fork"),
                               initializer=_worker_init, initargs=(os.getpid(), sweep))
    pool.submit(int).result()  # a forking pool starts all its workers on the first task
    return pool


def _worker_init(parent: int, sweep: Sweep) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(WATCH_PARENT_S)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="watch-sweep").start()
    sweep.keep_in_worker()


def run_chunks_local(sweep: Sweep, plan: list[list[int]], todo: list[int],
                     finished: Callable[..., None], *, workers: int, pool: Executor | None = None,
                     progress: Callable[[int], None] | None = None,
                     logs_dir: str | None = None) -> None:
    """Run chunks ``todo`` of ``plan`` on this machine; call ``finished(k, rows)`` as each ends.

    With a ``pool`` and two or more chunks, each runs whole on a worker; otherwise here, one
    after another, lockstep on ``workers`` threads, the pool taking the serial runs, with
    ``progress(n)`` per run and ``finished(k, rows, counted=True)``."""
    if pool is not None and len(todo) > 1:
        collect({pool.submit(in_worker, run_chunk, plan[k], logs_dir=logs_dir): k for k in todo},
                finished)
        return
    for k in todo:
        finished(k, run_chunk(sweep, plan[k], threads=workers, pool=pool, progress=progress,
                              logs_dir=logs_dir), counted=True)
