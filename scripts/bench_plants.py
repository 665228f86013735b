"""Time the plants' step against a bare ``mujoco.mj_step`` loop, in one process.

    python scripts/bench_plants.py [--robot ur5 --robot panda] [--steps 2000] [--repeats 15]

For each robot, on the MujocoPlant's own MjModel / MjData, it times (per step, the median of
``--repeats`` interleaved runs of ``--steps`` steps, each from the home pose with the constant
torque g(q_home), so the arm drifts slowly):

* ``bare mj_step``          ``mujoco.mj_step(model, data)`` in a Python loop
* ``bare write+mj_step``    the same, writing the torque into ``data.qfrc_applied`` first
* ``MujocoPlant.step``      validated torque, state returned as copies
* ``MujocoPlant.step_inplace``  validated torque, no state built (read ``q_view`` / ``v_view``)
* ``PinocchioPlant.step``   semi-implicit Euler (one ABA) and RK4 (four ABA)

and prints the ratios to the bare loop (target for ``MujocoPlant.step``: at most 1.3x). Only
ratios measured in the same run mean anything on a shared machine.
"""

from __future__ import annotations

import argparse
import statistics
import time

import mujoco

from manitrack.model import load_robot
from manitrack.plants import MujocoPlant, PinocchioPlant


def _per_step(loop, reset, n: int) -> float:
    reset()
    t0 = time.thread_time()
    loop(n)
    return (time.thread_time() - t0) / n


def bench(robot_name: str, steps: int, repeats: int) -> dict[str, float]:
    robot = load_robot(robot_name)
    tau = robot.gravity(robot.q_home)  # [N m], holds the home pose at t = 0
    mj = MujocoPlant(robot)
    euler = PinocchioPlant(robot)
    rk4 = PinocchioPlant(robot, integrator="rk4")
    model, data = mj.model, mj.data
    qfrc = data.qfrc_applied

    def bare(n):
        step = mujoco.mj_step
        for _ in range(n):
            step(model, data)

    def bare_write(n):
        step = mujoco.mj_step
        for _ in range(n):
            qfrc[:] = tau
            step(model, data)

    def loop(step):
        def run(n):
            for _ in range(n):
                step(tau)

        return run

    def reset_mj():
        mj.reset(robot.q_home)
        qfrc[:] = tau  # the bare loop applies the same torque as the plant loops

    cases = {
        "bare mj_step": (bare, reset_mj),
        "bare write+mj_step": (bare_write, reset_mj),
        "MujocoPlant.step": (loop(mj.step), reset_mj),
        "MujocoPlant.step_inplace": (loop(mj.step_inplace), reset_mj),
        "PinocchioPlant.step (semi-implicit-euler)": (
            loop(euler.step),
            lambda: euler.reset(robot.q_home),
        ),
        "PinocchioPlant.step (rk4)": (loop(rk4.step), lambda: rk4.reset(robot.q_home)),
    }
    times: dict[str, list[float]] = {k: [] for k in cases}
    for run, reset in cases.values():  # warm-up
        _per_step(run, reset, min(steps, 1000))
    for _ in range(repeats):  # interleaved, so load changes hit every case alike
        for name, (run, reset) in cases.items():
            times[name].append(_per_step(run, reset, steps))
    return {k: statistics.median(v) for k, v in times.items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--robot", action="append", help="robot(s) to time (default ur5, panda)")
    # 2 s of simulated time per run: long enough to time, short enough that the uncontrolled arm
    # stays in a normal regime (no blow-up)
    parser.add_argument("--steps", type=int, default=2000, help="steps per timed run")
    parser.add_argument("--repeats", type=int, default=15, help="timed runs per case (median)")
    args = parser.parse_args(argv)
    for name in args.robot or ["ur5", "panda"]:
        t = bench(name, args.steps, args.repeats)
        base = t["bare mj_step"]
        print(f"{name}: per step (median of {args.repeats} x {args.steps} steps), ratio to bare")
        for case, dt in t.items():
            print(f"  {case:<44}{dt * 1e6:8.2f} us   {dt / base:6.2f}x")
        ratio = t["MujocoPlant.step"] / base
        ratio_w = t["MujocoPlant.step"] / t["bare write+mj_step"]
        verdict = "meets" if ratio <= 1.3 else "misses"
        print(
            f"  MujocoPlant.step / bare mj_step = {ratio:.2f}x ({verdict} the 1.3x target); "
            f"/ bare write+mj_step = {ratio_w:.2f}x"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
