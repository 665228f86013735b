"""Cost of the rigid-body (SO(3)) and sphere (S^2) closed loops against a bare ``mj_step`` loop.

For each MuJoCo ball-joint model at 1 kHz with full logging:

* bare:  a plain loop that replays the run's torques (forces) into the model
         (``qfrc_applied`` / ``xfrc_applied`` then ``mujoco.mj_step``);
* loop:  ``manitrack.simulate`` with the attitude law (trace + tau_R, and exponential + tau_L)
         or Lemma 2's pointing law (target: at most 10x bare): its control loop alone
         (``meta['cpu_time_s']``) and the whole call (sampling the reference on the grid,
         the loop, and e, edot, phi, W_total, error derived after the run).

Repeated, interleaved; the median and the minimum per-step CPU times (``time.thread_time``, the
runner's ``meta['cpu_time_s']``: steadier than wall time on a shared machine) are printed. Run:

    python scripts/bench_curved.py [--duration 10] [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import time

import mujoco
import numpy as np

import manitrack as mt

J = np.array([[2.0, 0.3, -0.1], [0.3, 1.5, 0.2], [-0.1, 0.2, 1.0]])  # [kg m^2]


def bare(plant, ro, applied) -> float:
    plant.reset(ro.q[0], ro.v[0])
    m, d, step = plant.model, plant.data, mujoco.mj_step
    t0 = time.thread_time()
    for tau in ro.torque:
        applied[:] = tau
        step(m, d)
    return time.thread_time() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    att_ref = mt.attitude_reference("tumble")
    e0 = mt.geometry.so3.exp(np.radians(60.0) * np.array([0.6, 0.0, 0.8]))
    sph_ref = mt.sphere_reference("tumble")
    r0 = sph_ref.sample(0.0).r
    u = np.cross(r0, [1.0, 0.0, 0.0])
    cases = {
        "attitude trace+tau_R": (mt.MujocoRigidBody(J),
                                 mt.AttitudeController(mt.TraceError(2.0), mt.TauR(), 3.0, J),
                                 att_ref, att_ref.sample(0.0).r @ e0),
        "attitude exponential+tau_L": (
            mt.MujocoRigidBody(J),
            mt.AttitudeController(mt.ScaledAngleError(2.0), mt.TauL(), 3.0, J),
            att_ref, att_ref.sample(0.0).r @ e0),
        "pointing (Lemma 2)": (mt.MujocoSphere(), mt.PointingController(4.0, 3.0), sph_ref,
                               np.cos(1.0) * r0 + np.sin(1.0) * u / np.linalg.norm(u)),
    }
    for name, (plant, ctrl, ref, q0) in cases.items():
        times: dict[str, list[float]] = {"bare": [], "loop": [], "call": []}
        for _ in range(args.repeats):
            t0 = time.thread_time()
            ro = mt.simulate(plant, ctrl, ref, duration=args.duration, q0=q0)
            times["call"].append((time.thread_time() - t0) / len(ro))
            times["loop"].append(ro.meta["cpu_time_s"] / len(ro))
            if isinstance(plant, mt.MujocoSphere):
                # the plant's input: the tip force as MuJoCo's world-frame force on the tip
                applied = plant.data.xfrc_applied[plant._body, :3]
                torques = (1.0 + plant.EPS) * np.asarray(ro.torque)
                ro = mt.Rollout({**ro.arrays, "torque": torques}, ro.meta)
            else:
                applied = plant.data.qfrc_applied
            times["bare"].append(bare(plant, ro, applied) / len(ro))
        for stat_name, stat in (("median", statistics.median), ("minimum", min)):
            st = {k: stat(v) * 1e6 for k, v in times.items()}
            print(f"{name}, MuJoCo ball joint, 1 kHz, {len(ro)} steps, {stat_name} of "
                  f"{args.repeats}: bare mj_step loop {st['bare']:6.2f} us/step, "
                  f"simulate's loop {st['loop']:6.2f} us/step = {st['loop'] / st['bare']:.2f}x "
                  f"bare, the whole simulate call (reference, log, e/phi/W_total) "
                  f"{st['call']:6.2f} us/step = {st['call'] / st['bare']:.2f}x bare")


if __name__ == "__main__":
    main()
