"""Cost of a sweep's runs: the lockstep engine against the serial runner and a bare mj_step loop.

UR5, computed torque (and augmented PD), ``--runs`` runs with a random payload (0 to 2 kg) and
controller inertia scale (0.8 to 1.2) drawn by a sweep file's ``[random]`` table, ``--duration`` s
at 1 kHz. Every figure is microseconds per simulated control step of one run, measured in this
one process, so ratios hold on a loaded machine even when absolute times do not; the lockstep
loops are measured ``--repeats`` times, computed torque and augmented PD interleaved, and the
least disturbed (smallest) figure of each is kept:

* ``bare_mj_step_us``: a serial ``mujoco.mj_step`` loop replaying one run's torques (the floor);
* ``serial_ct_us``: the serial runner (``manitrack.simulate``), computed torque, its loop only;
  ``serial_ct_total_us`` with setup, rollout and metrics (what a sweep paid per run before);
* ``batch_ct_us_1thread`` / ``_2threads``, ``batch_apd_us_1thread``: the lockstep loop;
  ``batch_step_us`` / ``batch_rnea_us``: its two kernels alone (``Batch.step`` of every
  simulation, one ``rneaInParallel`` column), 1 thread: augmented PD needs one RNEA column more
  than computed torque (C(q, qdot) r_dot by polarisation), so ``apd_floor`` =
  (step + 2 rnea) / (step + rnea) bounds its ratio from below;
* ``batch_ct_total_us_1thread`` / ``_2threads``: whole chunks (checks, loop, metrics) of the
  default size, as ``manitrack sweep`` runs them;
* ``batch_ct_us_2threads_omp_active``: the 2-thread loop with OpenMP's wait policy left active (a
  subprocess), which is why manitrack sets ``OMP_WAIT_POLICY=passive`` before Pinocchio loads;
* ``ray_ct_us_2workers``: the Ray engine (``run_chunks_on_ray``, the same chunks) on a local
  2-CPU instance in steady state: start-up (``ray.init``, worker processes, imports, the robot)
  excluded by warming both workers first; each chunk is a whole chunk, so it is also compared
  with ``batch_ct_total_us_2threads``;
* ``growth``: the lockstep loop (1 thread) for 16, 64, 256 and 1024 runs (``--growth``).

``targets`` gives each of the issue's ratios, its bound and PASS or MISS.

Run:  python scripts/bench_sweep.py --json   (add --no-ray without Ray; smaller --runs to try)
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

from manitrack.experiment import Experiment, make_plant, prepare, run_experiment
from manitrack.metrics import compute_metrics
from manitrack.sweep.engine import chunks, run_chunk
from manitrack.sweep.lockstep import PAYLOAD_KEY, run_group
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


def lockstep_us(exps, threads: int, omp_threads: int | None = None,
                cpu: bool = False) -> float | tuple[float, float]:
    """The lockstep loop's cost per run-step (RunLog.wall_time_s is the loop's share per run);
    with ``cpu``, also its CPU time per run-step (steadier under load; for one thread only)."""
    logs = run_group(exps, [prepare(e) for e in exps], threads=threads, omp_threads=omp_threads)
    wall = logs[0].wall_time_s / steps(exps[0]) * 1e6
    return (wall, logs[0].cpu_time_s / steps(exps[0]) * 1e6) if cpu else wall


def chunk_total_us(spec: SweepSpec, threads: int) -> float:
    """Whole chunks of ``spec`` run one after another, as the local engine runs them."""
    t0 = time.perf_counter()
    for idx in chunks(spec):
        run_chunk(spec, idx, threads=threads)
    return (time.perf_counter() - t0) / (spec.n_runs * steps(spec.runs()[0].experiment)) * 1e6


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


def bare_and_serial(exps) -> dict[str, float]:
    import mujoco

    n = steps(exps[0])
    loop, total = [], []
    for exp in exps:
        t0 = time.perf_counter()
        ro = run_experiment(exp)[exp.controllers[0]]
        compute_metrics(ro)
        total.append((time.perf_counter() - t0) / n * 1e6)
        loop.append(ro.meta["wall_time_s"] / n * 1e6)
    setup = prepare(exps[0])
    plant = make_plant(exps[0], setup.robot)
    m, d = plant.model, plant.data
    tau = np.ascontiguousarray(ro.torque)
    bare, bare_cpu = [], []
    for _ in range(3):
        mujoco.mj_resetData(m, d)
        d.qpos[:] = setup.q0
        frc = d.qfrc_applied
        t0, c0 = time.perf_counter(), time.process_time()
        for i in range(n):
            frc[:] = tau[i]
            mujoco.mj_step(m, d)
        bare.append((time.perf_counter() - t0) / n * 1e6)
        bare_cpu.append((time.process_time() - c0) / n * 1e6)
    return {"bare_mj_step_us": float(np.min(bare)), "bare_mj_step_cpu_us": float(np.min(bare_cpu)),
            "serial_ct_us": float(np.median(loop)), "serial_ct_total_us": float(np.median(total))}


def ray_us(spec: SweepSpec, workers: int = 2) -> dict[str, float]:
    """The Ray engine on the chunks of ``spec``, start-up excluded (see the docstring)."""
    import ray

    from manitrack.sweep.ray_engine import run_chunks_on_ray

    t0 = time.perf_counter()
    ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False,
             configure_logging=False, runtime_env={"env_vars": {"OMP_WAIT_POLICY": "passive"}})
    try:
        start = time.perf_counter() - t0

        @ray.remote(num_cpus=1)
        def warm(spec):  # both workers busy at once: each one imports, loads and checks
            run_chunk(spec, [0])
            time.sleep(1.0)

        t0 = time.perf_counter()
        ray.get([warm.remote(spec) for _ in range(workers)])
        warm_s = time.perf_counter() - t0
        plan = chunks(spec)
        t0 = time.perf_counter()
        run_chunks_on_ray(spec, plan, list(range(len(plan))), lambda k, rows: None,
                          workers=workers)
        wall = time.perf_counter() - t0
    finally:
        ray.shutdown()
    return {"ray_ct_us_2workers": wall / (spec.n_runs * steps(spec.runs()[0].experiment)) * 1e6,
            "ray_start_s": start, "ray_warm_s": warm_s}


def omp_active_us(runs: int, duration: float) -> float | None:
    """The 2-thread lockstep loop with OpenMP's default (active) policy, in a subprocess."""
    env = dict(os.environ, OMP_WAIT_POLICY="active")
    code = ("import sys; sys.argv[0] = 'bench'; import bench_sweep as b; "
            f"print(b.lockstep_us(b.experiments('computed-torque', {runs}, {duration}), 2, 2))")
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                          cwd=os.path.dirname(os.path.abspath(__file__)), timeout=600)
    if proc.returncode != 0:
        print(proc.stderr[-1000:], file=sys.stderr)
        return None
    return float(proc.stdout.strip().splitlines()[-1])


TARGETS = (  # the bounds: (name, numerator, denominator, bound)
    ("batch_ct_1thread / bare", "batch_ct_us_1thread", "bare_mj_step_us", 1.6),
    ("batch_ct_2threads / batch_ct_1thread", "batch_ct_us_2threads", "batch_ct_us_1thread", 0.6),
    ("batch_apd_1thread / batch_ct_1thread", "batch_apd_us_1thread", "batch_ct_us_1thread", 1.2),
    ("ray_2workers / batch_ct_2threads", "ray_ct_us_2workers", "batch_ct_us_2threads", 1.2),
    # the 1-thread ratios again in CPU time (the loaded machine's other jobs do not count)
    ("CPU time: batch_ct_1thread / bare", "batch_ct_cpu_us_1thread", "bare_mj_step_cpu_us", 1.6),
    ("CPU time: batch_apd_1thread / batch_ct_1thread", "batch_apd_cpu_us_1thread",
     "batch_ct_cpu_us_1thread", 1.2),
)
OTHER_RATIOS = (  # measured, no target
    ("serial_ct / bare", "serial_ct_us", "bare_mj_step_us"),
    ("serial_ct_total / batch_ct_total_1thread", "serial_ct_total_us",
     "batch_ct_total_us_1thread"),
    ("ray_2workers / batch_ct_total_2threads (same whole chunks)", "ray_ct_us_2workers",
     "batch_ct_total_us_2threads"),
    ("batch_apd_1thread / batch_ct_1thread floor: (step + 2 rnea) / (step + rnea)", None, None),
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=256)
    ap.add_argument("--duration", type=float, default=5.0, help="[s] per run")
    ap.add_argument("--serial-runs", type=int, default=4, help="runs timed on the serial runner")
    ap.add_argument("--repeats", type=int, default=3, help="times each lockstep loop is timed")
    ap.add_argument("--growth", default="16,64,256,1024", help="run counts for the growth table")
    ap.add_argument("--growth-duration", type=float, default=1.0, help="[s] per growth run")
    ap.add_argument("--no-ray", action="store_true", help="skip the Ray figure")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = ap.parse_args()

    ct_spec = bench_spec("computed-torque", args.runs, args.duration)
    ct = [r.experiment for r in ct_spec.runs()]
    apd = experiments("augmented-pd", args.runs, args.duration)
    fig: dict = {"robot": "ur5", "runs": args.runs, "duration_s": args.duration,
                 "dt_control_s": 1e-3, "cpus": os.cpu_count(), "repeats": args.repeats,
                 "load_average_1min": os.getloadavg()[0]}
    fig.update(bare_and_serial(ct[:args.serial_runs]))
    loops = {"batch_ct_us_1thread": (ct, 1), "batch_apd_us_1thread": (apd, 1),
             "batch_ct_us_2threads": (ct, 2)}
    times: dict[str, list[float]] = {k: [] for k in loops}
    cpu: dict[str, list[float]] = {k: [] for k in loops}
    for _ in range(max(1, args.repeats)):  # interleaved, so that a busy spell hits all alike
        for key, (exps, threads) in loops.items():
            wall, cpu_us = lockstep_us(exps, threads, cpu=True)
            times[key].append(wall)
            cpu[key].append(cpu_us)
    fig.update({k: min(v) for k, v in times.items()})
    fig.update({k.replace("_us_", "_cpu_us_"): min(v) for k, v in cpu.items()
                if k.endswith("1thread")})
    fig["lockstep_repeats_us"] = times
    fig.update(kernels_us(ct))
    fig["apd_floor"] = ((fig["batch_step_us"] + 2 * fig["batch_rnea_us"])
                        / (fig["batch_step_us"] + fig["batch_rnea_us"]))
    fig["batch_ct_total_us_1thread"] = chunk_total_us(ct_spec, 1)
    fig["batch_ct_total_us_2threads"] = chunk_total_us(ct_spec, 2)
    fig["batch_ct_us_2threads_omp_active"] = omp_active_us(min(args.runs, 64),
                                                           min(args.duration, 0.5))
    if not args.no_ray:
        fig.update(ray_us(ct_spec))
    growth = []
    for n in (int(x) for x in args.growth.split(",")):
        exps = experiments("computed-torque", n, args.growth_duration, seed=1)
        growth.append({"runs": n, "batch_ct_us_1thread": lockstep_us(exps, 1)})
    fig["growth"] = growth
    fig["targets"] = [
        {"ratio": name, "value": fig[a] / fig[b], "target": f"<= {bound}",
         "verdict": "PASS" if fig[a] / fig[b] <= bound else "MISS"}
        for name, a, b, bound in TARGETS if a in fig and b in fig]
    fig["ratios"] = {name: (fig[a] / fig[b] if a else fig["apd_floor"])
                     for name, a, b in OTHER_RATIOS if a is None or (a in fig and b in fig)}
    if args.json:
        print(json.dumps(fig, indent=2))
        return
    for key, value in fig.items():
        if key == "growth":
            for g in value:
                print(f"  {g['runs']:5d} runs: {g['batch_ct_us_1thread']:.2f} us per run-step")
        elif key == "targets":
            for t in value:
                print(f"{t['ratio']:48s} {t['value']:6.2f}x  target {t['target']:6s} "
                      f"{t['verdict']}")
        elif key == "ratios":
            for name, r in value.items():
                print(f"{name:48s} {r:6.2f}x")
        else:
            print(f"{key:36s} {value}")


if __name__ == "__main__":
    main()
