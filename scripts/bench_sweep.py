"""Cost of a sweep's runs: the lockstep engine against the serial runner and a bare mj_step loop.

UR5, computed torque (and augmented PD), ``--runs`` runs with a random payload (0 to 2 kg) and
controller inertia scale (0.8 to 1.2), ``--duration`` s at 1 kHz. Every figure is microseconds per
simulated control step of one run, measured in this one process, so ratios hold on a loaded
machine even when absolute times do not:

* ``bare_mj_step_us``: a serial ``mujoco.mj_step`` loop replaying one run's torques (the floor);
* ``serial_ct_us``: the serial runner (``manitrack.simulate``), computed torque, its loop only;
  ``serial_ct_total_us`` with setup, rollout and metrics (what a sweep paid per run before);
* ``batch_ct_us_1thread`` / ``_2threads``, ``batch_apd_us_1thread``: the lockstep loop;
  ``*_total_us``: a whole chunk (checks, loop, metrics), as ``manitrack sweep`` runs it;
* ``batch_ct_us_2threads_omp_active``: the same with OpenMP's wait policy left active (a
  subprocess), which is why manitrack sets ``OMP_WAIT_POLICY=passive`` before Pinocchio loads;
* ``ray_ct_us_2workers``: the Ray engine on a local 2-CPU instance, start-up excluded (chunks of
  ``runs / 2``; it runs whole chunks, so compare it with ``batch_ct_total_us_2threads``);
* ``growth``: the lockstep loop (1 thread) for 16, 64, 256 and 1024 runs (``--growth``).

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
from manitrack.sweep.engine import run_chunk
from manitrack.sweep.lockstep import PAYLOAD_KEY, run_group
from manitrack.sweep.spec import Run, SweepSpec


def experiments(law: str, runs: int, duration: float, seed: int = 0) -> list[Experiment]:
    rng = np.random.default_rng(seed)
    base = Experiment(robot="ur5", controllers=(law,), duration=duration)
    return [base.replace(**{PAYLOAD_KEY: float(rng.uniform(0.0, 2.0)),
                            "inertia_scale": float(rng.uniform(0.8, 1.2)), "seed": j})
            for j in range(runs)]


def steps(exp: Experiment) -> int:
    return int(round(exp.duration / exp.dt_control)) + 1


def lockstep_us(exps, threads: int, omp_threads: int | None = None) -> float:
    """The lockstep loop's cost per run-step (RunLog.wall_time_s is the loop's share per run)."""
    logs = run_group(exps, [prepare(e) for e in exps], threads=threads, omp_threads=omp_threads)
    return logs[0].wall_time_s / steps(exps[0]) * 1e6


def spec_of(exps) -> SweepSpec:
    """A SweepSpec whose runs are exactly ``exps`` (for run_chunk, as the command runs them)."""
    spec = SweepSpec(name="bench", base={}, laws=(exps[0].controllers[0],), grid={}, random={},
                     draws=len(exps), seed=0, chunk_size=len(exps))
    spec._runs.extend(Run(i, e.controllers[0], {"seed": e.seed}, e) for i, e in enumerate(exps))
    return spec


def chunk_total_us(exps, threads: int) -> float:
    spec = spec_of(exps)
    t0 = time.perf_counter()
    run_chunk(spec, list(range(len(exps))), threads=threads)
    return (time.perf_counter() - t0) / (len(exps) * steps(exps[0])) * 1e6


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
    bare = []
    for _ in range(3):
        mujoco.mj_resetData(m, d)
        d.qpos[:] = setup.q0
        frc = d.qfrc_applied
        t0 = time.perf_counter()
        for i in range(n):
            frc[:] = tau[i]
            mujoco.mj_step(m, d)
        bare.append((time.perf_counter() - t0) / n * 1e6)
    return {"bare_mj_step_us": float(np.median(bare)), "serial_ct_us": float(np.median(loop)),
            "serial_ct_total_us": float(np.median(total))}


def ray_us(exps, workers: int = 2) -> dict[str, float]:
    import ray

    from manitrack.sweep.ray_engine import _chunk_task

    t0 = time.perf_counter()
    ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False,
             configure_logging=False, runtime_env={"env_vars": {"OMP_WAIT_POLICY": "passive"}})
    try:
        start = time.perf_counter() - t0
        task = ray.remote(num_cpus=1, max_retries=3)(_chunk_task)
        spec = spec_of(exps)
        # warm up: one tiny chunk per worker (process start and imports are start-up)
        ray.get([task.remote(spec_of(exps[:1]), [0], None) for _ in range(workers)])
        ref = ray.put(spec)
        size = -(-len(exps) // workers)
        t0 = time.perf_counter()
        ray.get([task.remote(ref, list(range(k, min(k + size, len(exps)))), None)
                 for k in range(0, len(exps), size)])
        wall = time.perf_counter() - t0
    finally:
        ray.shutdown()
    return {"ray_ct_us_2workers": wall / (len(exps) * steps(exps[0])) * 1e6,
            "ray_start_s": start}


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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=256)
    ap.add_argument("--duration", type=float, default=5.0, help="[s] per run")
    ap.add_argument("--serial-runs", type=int, default=4, help="runs timed on the serial runner")
    ap.add_argument("--growth", default="16,64,256,1024", help="run counts for the growth table")
    ap.add_argument("--growth-duration", type=float, default=1.0, help="[s] per growth run")
    ap.add_argument("--no-ray", action="store_true", help="skip the Ray figure")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = ap.parse_args()

    ct = experiments("computed-torque", args.runs, args.duration)
    apd = experiments("augmented-pd", args.runs, args.duration)
    fig: dict = {"robot": "ur5", "runs": args.runs, "duration_s": args.duration,
                 "dt_control_s": 1e-3, "cpus": os.cpu_count()}
    fig.update(bare_and_serial(ct[:args.serial_runs]))
    fig["batch_ct_us_1thread"] = lockstep_us(ct, 1)
    fig["batch_ct_us_2threads"] = lockstep_us(ct, 2)
    fig["batch_apd_us_1thread"] = lockstep_us(apd, 1)
    fig["batch_ct_total_us_1thread"] = chunk_total_us(ct, 1)
    fig["batch_ct_total_us_2threads"] = chunk_total_us(ct, 2)
    fig["batch_ct_us_2threads_omp_active"] = omp_active_us(min(args.runs, 64),
                                                           min(args.duration, 0.5))
    if not args.no_ray:
        fig.update(ray_us(ct))
    growth = []
    for n in (int(x) for x in args.growth.split(",")):
        exps = experiments("computed-torque", n, args.growth_duration, seed=1)
        growth.append({"runs": n, "batch_ct_us_1thread": lockstep_us(exps, 1)})
    fig["growth"] = growth
    bare = fig["bare_mj_step_us"]
    fig["ratios"] = {
        "batch_ct_1thread / bare (target <= 1.6)": fig["batch_ct_us_1thread"] / bare,
        "batch_ct_2threads / batch_ct_1thread (target <= 0.6)":
            fig["batch_ct_us_2threads"] / fig["batch_ct_us_1thread"],
        "batch_apd_1thread / batch_ct_1thread (target <= 1.2)":
            fig["batch_apd_us_1thread"] / fig["batch_ct_us_1thread"],
        "serial_ct / bare": fig["serial_ct_us"] / bare,
        "serial_ct_total / batch_ct_total_1thread":
            fig["serial_ct_total_us"] / fig["batch_ct_total_us_1thread"],
    }
    if "ray_ct_us_2workers" in fig:
        fig["ratios"]["ray_2workers / batch_ct_2threads (target <= 1.2)"] = (
            fig["ray_ct_us_2workers"] / fig["batch_ct_us_2threads"])
        fig["ratios"]["ray_2workers / batch_ct_total_2threads"] = (
            fig["ray_ct_us_2workers"] / fig["batch_ct_total_us_2threads"])
    if args.json:
        print(json.dumps(fig, indent=2))
        return
    for key, value in fig.items():
        if key == "growth":
            for g in value:
                print(f"  {g['runs']:5d} runs: {g['batch_ct_us_1thread']:.2f} us per run-step")
        elif key == "ratios":
            for name, r in value.items():
                print(f"{name:58s} {r:.2f}x")
        else:
            print(f"{key:36s} {value}")


if __name__ == "__main__":
    main()
