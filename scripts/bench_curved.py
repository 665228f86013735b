"""Cost of the rigid-body (SO(3)) and sphere (S^2) closed loops against a bare ``mj_step`` loop.

At 1 kHz with full logging, on the MuJoCo ball-joint plants and on the numpy ones (the
``attitude`` and ``pointing`` commands' default):

* bare:  a plain loop that replays the run's torques (forces) into the MuJoCo ball-joint model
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


TARGET = 10.0  # simulate's loop / bare ball-joint mj_step loop (issue 8)


def bare(plant, ro) -> float:
    """The run's torques (forces) replayed into the MuJoCo ball-joint model of ``plant``."""
    torques = np.asarray(ro.torque)
    if isinstance(plant, mt.MujocoSphere):  # the tip force as MuJoCo's world force on the tip
        applied, torques = plant.data.xfrc_applied[plant._body, :3], (1.0 + plant.EPS) * torques
    else:
        applied = plant.data.qfrc_applied
    plant.reset(ro.q[0], ro.v[0])
    m, d, step = plant.model, plant.data, mujoco.mj_step
    t0 = time.thread_time()
    for tau in torques:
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
    trace = mt.AttitudeController(mt.TraceError(2.0), mt.TauR(), 3.0, J)
    expo = mt.AttitudeController(mt.ScaledAngleError(2.0), mt.TauL(), 3.0, J)
    pointing = mt.PointingController(4.0, 3.0)
    q_att = att_ref.sample(0.0).r @ e0
    q_sph = np.cos(1.0) * r0 + np.sin(1.0) * u / np.linalg.norm(u)
    body, sphere = mt.MujocoRigidBody(J), mt.MujocoSphere()
    cases = {  # name: (plant, the MuJoCo model of the bare loop, law, reference, q0)
        "attitude trace+tau_R, MuJoCo": (body, body, trace, att_ref, q_att),
        "attitude exponential+tau_L, MuJoCo": (body, body, expo, att_ref, q_att),
        "attitude trace+tau_R, numpy RKMK4": (mt.NumpyRigidBody(J), body, trace, att_ref, q_att),
        "pointing (Lemma 2), MuJoCo": (sphere, sphere, pointing, sph_ref, q_sph),
        "pointing (Lemma 2), numpy RK4": (mt.NumpySphere(), sphere, pointing, sph_ref, q_sph),
    }
    worst = 0.0
    for name, (plant, model, ctrl, ref, q0) in cases.items():
        times: dict[str, list[float]] = {"bare": [], "loop": [], "call": []}
        for _ in range(args.repeats):
            t0 = time.thread_time()
            ro = mt.simulate(plant, ctrl, ref, duration=args.duration, q0=q0)
            times["call"].append((time.thread_time() - t0) / len(ro))
            times["loop"].append(ro.meta["cpu_time_s"] / len(ro))
            times["bare"].append(bare(model, ro) / len(ro))
        for stat_name, stat in (("median", statistics.median), ("minimum", min)):
            st = {k: stat(v) * 1e6 for k, v in times.items()}
            worst = max(worst, st["loop"] / st["bare"])
            print(f"{name}, 1 kHz, {len(ro)} steps, {stat_name} of {args.repeats}: bare "
                  f"ball-joint mj_step loop {st['bare']:6.2f} us/step, simulate's loop "
                  f"{st['loop']:6.2f} us/step = {st['loop'] / st['bare']:.2f}x bare, the whole "
                  f"simulate call (reference, log, e/phi/W_total) {st['call']:6.2f} us/step = "
                  f"{st['call'] / st['bare']:.2f}x bare")
    print(f"{'PASS' if worst <= TARGET else 'MISS'}: the slowest loop is {worst:.2f}x the bare "
          f"mj_step loop (median or minimum); target <= {TARGET:g}x")


if __name__ == "__main__":
    main()
