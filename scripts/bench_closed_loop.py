"""Closed-loop cost, measured as ratios in one process (the machine is noisy: compare ratios).

For each plant (MuJoCo, Pinocchio) on the UR5 at 1 kHz with full logging:

* bare:   a plain loop that replays the computed-torque run's torques into the plant
          (``mujoco.mj_step`` with qfrc_applied for MuJoCo; ``step_inplace`` for Pinocchio);
* CT:     ``manitrack.simulate`` with computed torque (target <= 2.5x bare, MuJoCo plant);
* APD:    ``manitrack.simulate`` with augmented PD (two RNEA calls a step);
* PD+g:   ``manitrack.simulate`` with PD + gravity;
* adaptive-pd (``--adapt all``, every link's 10 parameters adapted at every step) and
  augmented-pid;
* the adaptive-pd floor: computed torque's step with its RNEA call replaced by the two joint
  torque regressor calls adaptive-pd needs (the polarisation identity), timed on the run's own
  states: what adaptive-pd would cost with all of its other algebra free.

The bare loop runs just before every controller's run (interleaved, so slow phases of the
machine hit both); the median and the minimum per-step times over all runs are reported, with
the ratios of medians and of minima, and a PASS / MISS line for the computed-torque target on
both. Times are CPU time of the measuring thread (``time.thread_time``; the runner's
``meta['cpu_time_s']``), which other load on a shared machine disturbs far less than wall time.
Run:

    python scripts/bench_closed_loop.py [--duration 5] [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import time

import mujoco
import numpy as np
import pinocchio as pin

from manitrack.controllers.gains import natural_frequency_gains
from manitrack.controllers import make_controller
from manitrack.model import load_robot
from manitrack.plants.mujoco_plant import MujocoPlant
from manitrack.plants.pinocchio_plant import PinocchioPlant
from manitrack.simulate import simulate
from manitrack.trajectories.joint import make_reference

TARGET = 2.5  # computed-torque loop / bare mj_step loop, MuJoCo plant (issue 8)


def bare_mujoco(plant: MujocoPlant, q0, v0, torques) -> float:
    plant.reset(q0, v0)
    m, d = plant.model, plant.data
    qfrc = d.qfrc_applied
    step = mujoco.mj_step
    t0 = time.thread_time()
    for tau in torques:
        qfrc[:] = tau
        step(m, d)
    return time.thread_time() - t0


def bare_plant(plant, q0, v0, torques) -> float:
    plant.reset(q0, v0)
    step = plant.step_inplace
    t0 = time.thread_time()
    for tau in torques:
        step(tau)
    return time.thread_time() - t0


def model_calls(robot, qs, vs, repeats: int) -> tuple[float, float]:
    """Per-step CPU time [s] of one RNEA call and of adaptive-pd's two regressor calls."""
    model = robot.pin_model
    data, d2 = model.createData(), model.createData()
    reg, rnea, zero = pin.computeJointTorqueRegressor, pin.rnea, np.zeros(robot.nv)
    best = [float("inf")] * 2
    for _ in range(repeats):
        t0 = time.thread_time()
        for q, v in zip(qs, vs, strict=True):
            rnea(model, data, q, v, v)
        t1 = time.thread_time()
        for q, v in zip(qs, vs, strict=True):
            reg(model, data, q, v, v)
            reg(model, d2, q, v, zero)
        t2 = time.thread_time()
        best = [min(best[0], (t1 - t0) / len(qs)), min(best[1], (t2 - t1) / len(qs))]
    return best[0], best[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="ur5")
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    robot = load_robot(args.robot)
    ref = make_reference("sine", robot, duration=args.duration)
    controllers = {
        name: make_controller(
            name, robot,
            natural_frequency_gains(robot, 20.0, 1.0,
                                    units="acceleration" if name == "computed-torque"
                                    else "torque"),
        )
        for name in ("computed-torque", "augmented-pd", "pd-gravity", "adaptive-pd",
                     "augmented-pid")
    }
    for plant_name, plant in (("mujoco", MujocoPlant(robot, dt=1e-3, urdf_dynamics=False)),
                              ("pinocchio", PinocchioPlant(robot, dt=1e-3, urdf_dynamics=False))):
        bare = bare_mujoco if plant_name == "mujoco" else bare_plant
        ro = simulate(plant, controllers["computed-torque"], ref, duration=args.duration)
        n, torques, q0, v0 = len(ro), np.array(ro.torque), ro.q[0], ro.v[0]
        t_rnea, t_reg = model_calls(robot, np.array(ro.q), np.array(ro.v), args.repeats)
        times: dict[str, list[float]] = {k: [] for k in ("bare", *controllers)}
        for _ in range(args.repeats):
            for name, ctrl in controllers.items():
                times["bare"].append(bare(plant, q0, v0, torques) / n)
                ro = simulate(plant, ctrl, ref, duration=args.duration)
                times[name].append(ro.meta["cpu_time_s"] / len(ro))
        label = "bare mj_step loop" if plant_name == "mujoco" else "bare step_inplace loop"
        ratio = {}
        for stat_name, stat in (("median", statistics.median), ("minimum", min)):
            st = {k: stat(v) * 1e6 for k, v in times.items()}
            ratio[stat_name] = st["computed-torque"] / st["bare"]
            print(f"\n{robot.name}, {plant_name} plant, 1 kHz, {n} steps, {stat_name} of "
                  f"{args.repeats} runs ({len(times['bare'])} bare):")
            print(f"  {label:24s} {st['bare']:6.2f} us/step")
            for k in controllers:
                print(f"  {k:24s} {st[k]:6.2f} us/step  = {st[k] / st['bare']:.2f}x bare")
            for k, target in (("augmented-pd", 1.3), ("adaptive-pd", 2.0), ("augmented-pid", None)):
                r = st[k] / st["computed-torque"]
                verdict = "" if target is None else (
                    f"  {'PASS' if r <= target else 'MISS'} (target <= {target}x)")
                print(f"  {k} / computed-torque = {r:.2f}x{verdict}")
            ct = st["computed-torque"]
            print(f"  adaptive-pd floor: two regressor calls {t_reg * 1e6:.2f} us against one "
                  f"RNEA {t_rnea * 1e6:.2f} us: (CT - RNEA + 2 regressors) / CT = "
                  f"{(ct + (t_reg - t_rnea) * 1e6) / ct:.2f}x before any other algebra")
        if plant_name == "mujoco":
            ok = max(ratio.values()) <= TARGET
            print(f"\n{'PASS' if ok else 'MISS'}: computed-torque loop / bare mj_step loop = "
                  f"{ratio['median']:.2f}x (median), {ratio['minimum']:.2f}x (minimum); "
                  f"target <= {TARGET}x on both")


if __name__ == "__main__":
    main()
