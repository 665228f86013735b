"""Cost of a sweep's runs: the lockstep engine against the serial runner and a bare mj_step loop.

UR5, computed torque (and augmented PD), ``--runs`` runs with a random payload (0 to 2 kg) and
controller inertia scale (0.8 to 1.2) drawn by a sweep file's ``[random]`` table, ``--duration`` s
at 1 kHz. Every figure is microseconds per simulated control step of one run, measured in this
one process, so ratios hold on a loaded machine even when absolute times do not. The loops of
all the runs are measured ``--repeats`` times, interleaved (a busy spell hits all alike), and the
least disturbed (smallest) figure of each is kept; ``_cpu_`` figures are the same loops in CPU
time of their one thread (steadier under load: other jobs do not count). Two bases:

*Loop only, one thread* (the engine's cost against the plant's):

* ``bare_mj_step_us``: the issue's floor, a bare serial ``mujoco.mj_step`` loop in Python over
  the same runs one after another (each run's own model, payload included), replaying the
  torques the lockstep loop applied (the trajectory is the lockstep one, bit for bit), timed
  interleaved with the loops it bounds, over the whole runs;
* ``bare_mj_rollout_us``: a stricter floor, the same steps in C (``mujoco.rollout`` on one
  MjData), with no interpreter between steps (as ``Batch.step`` steps every simulation);
* ``batch_ct_us_1thread``, ``batch_apd_us_1thread``: the lockstep loop (``run_group``), 1 thread;
  ``batch_step_us`` / ``batch_rnea_us``: its two kernels alone (``Batch.step`` of every
  simulation, one ``rneaInParallel`` column): augmented PD needs one RNEA column more than
  computed torque (C(q, qdot) r_dot by polarisation), so ``apd_floor`` =
  (step + 2 rnea) / (step + rnea) bounds its ratio from below (target: at most 1.05 x it);
* ``serial_ct_us``: the serial runner (``manitrack.simulate``), its loop only, ``--serial-runs``
  runs; ``serial_ct_total_us`` with setup, rollout and metrics.

*Whole chunks, wall time* (what ``manitrack sweep`` pays: preparing, the loop, metrics, rows; the
same chunks of the runs in every figure, start-up of workers excluded):

* ``batch_ct_chunks_us_1worker``: the local engine, ``--workers 1`` (``run_chunks_local``);
* ``batch_ct_chunks_us_2workers`` = ``batch_ct_us_2threads``: the local engine, ``--workers 2``
  (two forked worker processes, each running whole chunks lockstep on one thread);
* ``batch_ct_chunks_cpu_us_1worker`` / ``_2workers``: the same in CPU time of every process
  (the sweep's and its workers'): the work, whatever cores the machine's other jobs leave;
* ``ray_ct_us_2workers``: the Ray engine (``run_chunks_on_ray``) on a local 2-CPU instance in
  steady state: start-up (``ray.init``, worker processes, imports, the robot) excluded by
  warming both workers first; the instance stays up for all the repeats, and its chunks are
  timed in each repeat, interleaved with the local engine's.

*The same work on one thread and on two workers*: ``batch_ct_us_2threads`` times whole chunks
(preparing, the loop, Rollouts, metrics, rows) while ``batch_ct_us_1thread`` times the loop
alone, so the issue's ratio of the two charges the workers with work the one thread is not
timed doing. ``batch_ct_whole_us_1thread`` is all the runs as one chunk run whole on one thread
(``run_chunk``, references warm): ``targets`` gives the 0.55 bound on both bases.
``chunk_ct_us_1thread`` is the last chunk run whole the same way and
``chunk_loop_ct_us_1thread`` its loop alone: on two free cores 2 workers take about half the
whole-chunk figure (``two_workers_ideal_over_batch``: half of it over the batch loop, CPU time).

And ``batch_ct_loop_us_2threads_omp_passive`` / ``_active``: the lockstep loop on 2 threads
(``Batch.step`` and ``rneaInParallel`` threaded, in a subprocess each, 64 runs of 0.5 s) with
OpenMP's wait policy passive (manitrack's default, see ``manitrack._omp``) or left active;
``growth``: the lockstep loop (1 thread) for 16, 64, 256 and 1024 runs (``--growth``).

``targets`` gives each of the issue's ratios, its bound and PASS or MISS (those of 2 workers in
wall time: only as good as the cores the machine's other jobs leave free).

Run:  python scripts/bench_sweep.py --json   (add --no-ray without Ray; smaller --runs to try)
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import resource
import subprocess
import sys
import time

import numpy as np

from manitrack.cases.arm import Experiment, make_plant, prepare, run_experiment
from manitrack.metrics import compute_metrics
from manitrack.sweep.engine import Sweep, chunks, run_chunk
from manitrack.sweep.lockstep import PAYLOAD_KEY, run_group
from manitrack.sweep.run import run_chunks_local, worker_pool
from manitrack.sweep.spec import DEFAULT_CHUNK, SweepSpec


def bench_spec(law: str, runs: int, duration: float, seed: int = 0,
               chunk_size: int = DEFAULT_CHUNK) -> SweepSpec:
    """The sweep: ``runs`` draws of payload [kg] and inertia scale, one law."""
    return SweepSpec(name="bench", base={"robot": "ur5", "duration": duration}, laws=(law,),
                     grid={}, random={PAYLOAD_KEY: ("uniform", 0.0, 2.0),
                                      "inertia_scale": ("uniform", 0.8, 1.2)},
                     draws=runs, seed=seed, chunk_size=chunk_size)


def experiments(law: str, runs: int, duration: float, seed: int = 0) -> list[Experiment]:
    return [r.experiment for r in bench_spec(law, runs, duration, seed).runs()]


def steps(exp: Experiment) -> int:
    return int(round(exp.duration / exp.dt_control)) + 1


def lockstep_us(exps, threads: int = 1, omp_threads: int | None = None):
    """The lockstep loop of ``exps`` (one group): (wall, CPU) [us] per run-step and the torques
    applied, (runs, steps, nv) (meta wall_time_s / cpu_time_s: the loop's share per run)."""
    logs = run_group(exps, [prepare(e) for e in exps], threads=threads, omp_threads=omp_threads)
    n = steps(exps[0])
    return (logs[0].meta["wall_time_s"] / n * 1e6, logs[0].meta["cpu_time_s"] / n * 1e6,
            np.stack([log.torque for log in logs]))


def bare_us(exps, torques: np.ndarray, batch: int = 16) -> tuple[float, ...]:
    """Serial mj_step of ``exps`` replaying ``torques`` (see the docstring): (wall, CPU) [us]
    stepped in C, then (wall, CPU) [us] stepped by a Python loop."""
    import mujoco
    from mujoco import rollout

    full = mujoco.mjtState.mjSTATE_FULLPHYSICS
    models, start = [], []
    for exp in exps:
        setup = prepare(exp)
        plant = make_plant(exp, setup.robot)  # the run's model, its payload included
        m, d = plant.model, mujoco.MjData(plant.model)
        d.qpos[:], d.qvel[:] = setup.q0, setup.v0
        state = np.empty(mujoco.mj_stateSize(m, full))
        mujoco.mj_getState(m, d, state, full)
        models.append(m)
        start.append(state)
    start, torques = np.array(start), np.ascontiguousarray(torques)
    data = mujoco.MjData(models[0])  # one MjData: one thread, the runs one after another
    out = np.empty((batch, torques.shape[1], start.shape[1]))
    per = 1e6 / (torques.shape[0] * torques.shape[1])
    t0, c0 = time.perf_counter(), time.thread_time()
    for lo in range(0, len(models), batch):
        hi = min(lo + batch, len(models))
        rollout.rollout(models[lo:hi], data, start[lo:hi], torques[lo:hi], state=out[:hi - lo],
                        control_spec=mujoco.mjtState.mjSTATE_QFRC_APPLIED)
    in_c = (time.perf_counter() - t0) * per, (time.thread_time() - c0) * per
    t0, c0 = time.perf_counter(), time.thread_time()
    frc = data.qfrc_applied
    for m, s0, tau in zip(models, start, torques, strict=True):  # the same in a Python loop
        mujoco.mj_setState(m, data, s0, full)
        for row in tau:
            frc[:] = row
            mujoco.mj_step(m, data)
    return (*in_c, (time.perf_counter() - t0) * per, (time.thread_time() - c0) * per)


def _cpu_s() -> float:
    """CPU time [s] of this process and of its children that have ended (pool workers)."""
    return sum(u.ru_utime + u.ru_stime for u in (resource.getrusage(resource.RUSAGE_SELF),
                                                  resource.getrusage(resource.RUSAGE_CHILDREN)))


def chunks_us(spec: SweepSpec, workers: int, sweep: Sweep) -> tuple[float, float]:
    """Whole chunks of ``spec`` (``sweep``: its state, references warm) on the local engine with
    ``workers`` (its workers started first, as ``manitrack sweep`` starts them before the clock
    that gives its runs per second): wall time and CPU time of every process [us] per run-step."""
    plan = chunks(spec)
    c0 = _cpu_s()
    pool = worker_pool(workers, len(plan), sweep)
    try:
        t0 = time.perf_counter()
        run_chunks_local(sweep, plan, list(range(len(plan))), lambda k, rows, counted=False: None,
                         workers=workers, pool=pool)
        wall = time.perf_counter() - t0
    finally:
        if pool is not None:
            pool.shutdown()  # the workers end: their CPU time counts
    per = 1e6 / (spec.n_runs * steps(spec.runs()[0].experiment))
    return wall * per, (_cpu_s() - c0) * per


def kernels_us(exps) -> dict[str, float]:
    """The lockstep loop's two kernels alone, 1 thread: Batch.step and one RNEA column."""
    import pinocchio as pin
    from mujoco import batch as mj_batch

    setup = prepare(exps[0])
    n_sim = len(exps)
    B = mj_batch.Batch(make_plant(exps[0], setup.robot).model, n_sim, 1)
    B.reset()
    B.bind("qpos")[:] = setup.q0
    pool = pin.ModelPool(setup.robot.pin_model, 1)
    rng = np.random.default_rng(0)
    Q = np.asfortranarray(setup.q0[:, None] + 0.1 * rng.normal(size=(len(setup.q0), n_sim)))
    V, A, T = (np.asfortranarray(rng.normal(size=Q.shape)) for _ in range(3))
    best = {"batch_step_us": np.inf, "batch_rnea_us": np.inf}
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(100):
            B.step(None, nstep=1)
        best["batch_step_us"] = min(best["batch_step_us"], (time.perf_counter() - t0) / 100)
        t0 = time.perf_counter()
        for _ in range(100):
            pin.rneaInParallel(1, pool, Q, V, A, T)
        best["batch_rnea_us"] = min(best["batch_rnea_us"], (time.perf_counter() - t0) / 100)
    return {k: v / n_sim * 1e6 for k, v in best.items()}


def serial_us(exps) -> dict[str, float]:
    """The serial runner, one run at a time: its loop, and the whole run with metrics."""
    n = steps(exps[0])
    loop, total = [], []
    for exp in exps:
        t0 = time.perf_counter()
        ro = run_experiment(exp)[exp.controllers[0]]
        compute_metrics(ro)
        total.append((time.perf_counter() - t0) / n * 1e6)
        loop.append(ro.meta["wall_time_s"] / n * 1e6)
    return {"serial_ct_us": float(np.median(loop)), "serial_ct_total_us": float(np.median(total))}


@contextlib.contextmanager
def ray_engine(spec: SweepSpec, workers: int = 2):
    """A local Ray instance with ``workers`` CPUs, warmed (see the docstring); yields
    ``(measure, info)``: ``measure()`` runs the chunks of ``spec`` on it and returns the wall
    time [us] per run-step, so that it can be timed interleaved with the local engine."""
    import ray

    from manitrack.sweep.ray_engine import run_chunks_on_ray

    t0 = time.perf_counter()
    ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False,
             configure_logging=False, runtime_env={"env_vars": {"OMP_WAIT_POLICY": "passive"}})
    try:
        start = time.perf_counter() - t0

        @ray.remote(num_cpus=1)
        def warm(sweep):  # both workers busy at once: each one imports, loads and checks
            run_chunk(sweep, [0])
            time.sleep(1.0)

        t0 = time.perf_counter()
        ray.get([warm.remote(Sweep(spec.name, spec.runs()[:1])) for _ in range(workers)])
        warm_s = time.perf_counter() - t0
        plan, sweep = chunks(spec), Sweep(spec.name, spec.runs())
        per = 1e6 / (spec.n_runs * steps(spec.runs()[0].experiment))

        def measure() -> float:
            t0 = time.perf_counter()
            run_chunks_on_ray(sweep, plan, list(range(len(plan))), lambda k, rows: None,
                              workers=workers)
            return (time.perf_counter() - t0) * per

        yield measure, {"ray_start_s": start, "ray_warm_s": warm_s}
    finally:
        ray.shutdown()


def omp_loop_us(policy: str, runs: int, duration: float) -> float | None:
    """The 2-thread lockstep loop with OpenMP's wait policy ``policy``, in a subprocess."""
    env = dict(os.environ, OMP_WAIT_POLICY=policy)
    code = ("import sys; sys.argv[0] = 'bench'; import bench_sweep as b; print(b.lockstep_us("
            f"b.experiments('computed-torque', {runs}, {duration}), 2, 2)[0])")
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                          cwd=os.path.dirname(os.path.abspath(__file__)), timeout=600)
    if proc.returncode != 0:
        print(proc.stderr[-1000:], file=sys.stderr)
        return None
    return float(proc.stdout.strip().splitlines()[-1])


TARGETS = (  # the bounds: (name, numerator, denominator, bound), one basis each
    ("loop: batch_ct_1thread / bare", "batch_ct_us_1thread", "bare_mj_step_us", 1.6),
    # augmented PD's loop over its floor (issue 23: replaces "at most 1.2 x computed torque's")
    ("loop: batch_apd_1thread / its floor (batch_ct_1thread x apd_floor)", "batch_apd_us_1thread",
     "batch_apd_floor_us", 1.05),
    ("loop, CPU time: batch_ct_1thread / bare", "batch_ct_cpu_us_1thread", "bare_mj_step_cpu_us",
     1.6),
    ("loop, CPU time: batch_apd_1thread / its floor", "batch_apd_cpu_us_1thread",
     "batch_apd_floor_cpu_us", 1.05),
    ("chunks: batch_ct_2threads (2 workers) / 1 worker", "batch_ct_us_2threads",
     "batch_ct_chunks_us_1worker", 0.6),
    ("chunks: ray_2workers / batch_ct_2threads (2 workers)", "ray_ct_us_2workers",
     "batch_ct_us_2threads", 1.2),
    ("2 workers / batch_ct_1thread (whole chunks / the loop alone)", "batch_ct_us_2threads",
     "batch_ct_us_1thread", 0.55),
    ("2 workers / batch_ct_whole_1thread (the same work)", "batch_ct_us_2threads",
     "batch_ct_whole_us_1thread", 0.55),
)
OTHER_RATIOS = (  # measured, no target
    ("loop: serial_ct / bare", "serial_ct_us", "bare_mj_step_us"),
    ("loop, CPU time: bare (Python loop) / the same steps in C", "bare_mj_step_cpu_us",
     "bare_mj_rollout_cpu_us"),
    ("loop: batch_ct_1thread / the same steps in C", "batch_ct_us_1thread", "bare_mj_rollout_us"),
    ("loop, CPU time: batch_ct_1thread / the same steps in C", "batch_ct_cpu_us_1thread",
     "bare_mj_rollout_cpu_us"),
    ("serial_ct_total / batch_ct_chunks_1worker", "serial_ct_total_us",
     "batch_ct_chunks_us_1worker"),
    ("one chunk whole / the batch loop, 1 thread (<= 1.1 for 2 workers at 0.55x)",
     "chunk_ct_us_1thread", "batch_ct_us_1thread"),
    ("one chunk whole / the batch loop, 1 thread, CPU time", "chunk_ct_cpu_us_1thread",
     "batch_ct_cpu_us_1thread"),
    ("one chunk's loop / the batch loop, 1 thread, CPU time", "chunk_loop_ct_cpu_us_1thread",
     "batch_ct_cpu_us_1thread"),
    ("loop, 2 threads: OpenMP active / passive", "batch_ct_loop_us_2threads_omp_active",
     "batch_ct_loop_us_2threads_omp_passive"),
    ("loop: batch_apd_1thread / batch_ct_1thread floor: (step + 2 rnea) / (step + rnea)", None,
     None),
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=256)
    ap.add_argument("--duration", type=float, default=5.0, help="[s] per run")
    ap.add_argument("--serial-runs", type=int, default=4, help="runs timed on the serial runner")
    ap.add_argument("--repeats", type=int, default=3, help="times each loop is timed")
    ap.add_argument("--growth", default="16,64,256,1024", help="run counts for the growth table")
    ap.add_argument("--growth-duration", type=float, default=1.0, help="[s] per growth run")
    ap.add_argument("--no-ray", action="store_true", help="skip the Ray figure")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = ap.parse_args()

    ct_spec = bench_spec("computed-torque", args.runs, args.duration)
    ct, ct_sweep = [r.experiment for r in ct_spec.runs()], Sweep(ct_spec.name, ct_spec.runs())
    apd = experiments("augmented-pd", args.runs, args.duration)
    fig: dict = {"robot": "ur5", "runs": args.runs, "duration_s": args.duration,
                 "dt_control_s": 1e-3, "chunk_size": ct_spec.chunk_size,
                 "cpus": os.cpu_count(), "repeats": args.repeats,
                 "load_average_1min": os.getloadavg()[0]}
    fig.update(serial_us(ct[:args.serial_runs]))
    keys = ("batch_ct_us_1thread", "batch_apd_us_1thread", "bare_mj_step_us",
            "bare_mj_rollout_us", "batch_ct_chunks_us_1worker", "batch_ct_chunks_us_2workers",
            "chunk_ct_us_1thread", "chunk_loop_ct_us_1thread", "batch_ct_whole_us_1thread")
    times: dict[str, list[float]] = {k: [] for k in keys}
    cpu: dict[str, list[float]] = {k: [] for k in keys}
    torques = None
    ray_ctx = contextlib.nullcontext((None, {})) if args.no_ray else ray_engine(ct_spec)
    with ray_ctx as (ray_measure, ray_info):
        fig.update(ray_info)
        if ray_measure is not None:
            times["ray_ct_us_2workers"] = []
        for _ in range(max(1, args.repeats)):  # interleaved: a busy spell hits all alike
            wall, cpu_us, tau = lockstep_us(ct)
            torques = tau if torques is None else torques
            times["batch_ct_us_1thread"].append(wall)
            cpu["batch_ct_us_1thread"].append(cpu_us)
            wall, cpu_us, _ = lockstep_us(apd)
            times["batch_apd_us_1thread"].append(wall)
            cpu["batch_apd_us_1thread"].append(cpu_us)
            c_wall, c_cpu, wall, cpu_us = bare_us(ct, torques)
            times["bare_mj_step_us"].append(wall)
            cpu["bare_mj_step_us"].append(cpu_us)
            times["bare_mj_rollout_us"].append(c_wall)
            cpu["bare_mj_rollout_us"].append(c_cpu)
            last = chunks(ct_spec)[-1]  # run whole, then its loop alone
            for key, idx in (("chunk_ct_us_1thread", last),
                             ("batch_ct_whole_us_1thread", list(range(args.runs)))):
                t0, c0 = time.perf_counter(), time.thread_time()
                run_chunk(ct_sweep, idx)
                per = 1e6 / (len(idx) * steps(ct[0]))
                times[key].append((time.perf_counter() - t0) * per)
                cpu[key].append((time.thread_time() - c0) * per)
            wall, cpu_us, _ = lockstep_us([ct[i] for i in last])
            times["chunk_loop_ct_us_1thread"].append(wall)
            cpu["chunk_loop_ct_us_1thread"].append(cpu_us)
            for w in (1, 2):
                wall, cpu_us = chunks_us(ct_spec, w, ct_sweep)
                times[f"batch_ct_chunks_us_{w}worker{'s' * (w > 1)}"].append(wall)
                cpu[f"batch_ct_chunks_us_{w}worker{'s' * (w > 1)}"].append(cpu_us)
            if ray_measure is not None:
                times["ray_ct_us_2workers"].append(ray_measure())
    del torques
    fig.update({k: min(v) for k, v in times.items()})
    fig.update({k.replace("_us", "_cpu_us", 1): min(v) for k, v in cpu.items()})
    fig["batch_ct_us_2threads"] = fig["batch_ct_chunks_us_2workers"]
    fig["repeats_us"] = times
    fig.update(kernels_us(ct))
    fig["apd_floor"] = ((fig["batch_step_us"] + 2 * fig["batch_rnea_us"])
                        / (fig["batch_step_us"] + fig["batch_rnea_us"]))
    for k in ("", "_cpu"):  # augmented PD's floor [us per run-step]: computed torque's x apd_floor
        fig[f"batch_apd_floor{k}_us"] = fig[f"batch_ct{k}_us_1thread"] * fig["apd_floor"]
    for policy in ("passive", "active"):
        fig[f"batch_ct_loop_us_2threads_omp_{policy}"] = omp_loop_us(
            policy, min(args.runs, 64), min(args.duration, 0.5))
    growth = []
    for n in (int(x) for x in args.growth.split(",")):
        exps = experiments("computed-torque", n, args.growth_duration, seed=1)
        growth.append({"runs": n, "batch_ct_us_1thread": lockstep_us(exps)[0]})
    fig["growth"] = growth
    fig["targets"] = [
        {"ratio": name, "value": fig[a] / fig[b], "target": f"<= {bound}",
         "verdict": "PASS" if fig[a] / fig[b] <= bound else "MISS"}
        for name, a, b, bound in TARGETS if fig.get(a) and fig.get(b)]
    fig["ratios"] = {name: (fig[a] / fig[b] if a else fig["apd_floor"])
                     for name, a, b in OTHER_RATIOS if a is None or (fig.get(a) and fig.get(b))}
    fig["two_workers_ideal_over_batch"] = (fig["chunk_ct_cpu_us_1thread"] / 2
                                           / fig["batch_ct_cpu_us_1thread"])  # target <= 0.55
    fig["load_average_1min_end"] = os.getloadavg()[0]
    if args.json:
        print(json.dumps(fig, indent=2))
        return
    for key, value in fig.items():
        if key == "growth":
            for g in value:
                print(f"  {g['runs']:5d} runs: {g['batch_ct_us_1thread']:.2f} us per run-step")
        elif key == "targets":
            for t in value:
                print(f"{t['ratio']:56s} {t['value']:6.2f}x  target {t['target']:6s} "
                      f"{t['verdict']}")
        elif key == "ratios":
            for name, r in value.items():
                print(f"{name:56s} {r:6.2f}x")
        else:
            print(f"{key:36s} {value}")


if __name__ == "__main__":
    main()
