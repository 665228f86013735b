"""Per-step CPU cost of SE(3) pose runs against SO(3) attitude runs on the one runner (ratios).

Like with like: the same runner (``manitrack.simulate``), dt = 1 ms, the same duration, full
logging, the same plant kind (numpy RKMK4 or MuJoCo RK4), the same tumble reference and 120 deg
initial rotation error (plus 0.5 m on SE(3)), and the same family of error function:

* trace: SO(3) trace + tau_R (``manitrack attitude``'s default) against SE(3) trace + tau_RxId
  (``manitrack pose``'s default);
* log: SO(3) 1/2 kp^2 |log(r^T q)|^2 (``ScaledAngleError``, exponential) + tau_R against SE(3)
  1/2 log(r^-1 q)^T K log(r^-1 q) + tau_R;
* trace-com: the trace pair again, the free body's centre of mass 0.11 m off its origin (the
  numpy free body then integrates the rotation about the com with the force's turn, an extra
  3-vector per RK stage; MuJoCo's step is unchanged).

A step is one call of the law's kernel (SO(3): a 3-vector torque; SE(3): a 6-vector wrench), one
plant step (MuJoCo: one ``mj_step`` of a ball joint, resp. a free joint with its frame changes;
numpy: one RKMK4 step) and the runner's logging. The headline is the loop's CPU time per step
(``meta["cpu_time_s"]``, the runner's ``time.thread_time``: the loop is single-threaded, so it
is its process CPU time), wall time beside it; runs are interleaved, repeated, and their median
and minimum are printed, with SE(3) / SO(3) of the medians and PASS (<= 1) or MISS. Run:

    python scripts/bench_pose.py [--duration 5] [--repeats 7] [--json]
"""

from __future__ import annotations

import argparse
import json

import numpy as np

import manitrack as mt
from manitrack.geometry import se3, so3

J = np.array([[2.0, 0.3, -0.1], [0.3, 1.5, 0.2], [-0.1, 0.2, 1.0]])  # [kg m^2]
DT = 1e-3  # [s]
COM = (0.05, -0.02, 0.1)  # [m] the offset centre of mass of trace-com, body frame
PAIRS = {"trace": ("so3_trace", "se3_trace"), "log": ("so3_log", "se3_log"),
         "trace-com": ("so3_trace", "se3_trace_com")}


def _cases(plant: str) -> dict:
    inertia = mt.spatial_inertia(3.0, J)
    a_ref, p_ref = mt.attitude_reference("tumble"), mt.pose_reference("tumble")
    e0 = so3.exp(np.radians(120.0) * np.array([1.0, 2.0, -1.0]) / np.sqrt(6.0))
    q0_so3 = a_ref.sample(0.0).r @ e0
    q0_se3 = p_ref.sample(0.0).r @ se3.pose(e0, [0.5, 0.0, 0.0])
    body = mt.MujocoRigidBody if plant == "mujoco" else mt.NumpyRigidBody
    free = mt.MujocoFreeBody if plant == "mujoco" else mt.NumpyFreeBody

    def so3_run(err):
        return lambda: (body(J, DT), mt.AttitudeController(err, so3.TauR(), 3.0, J), a_ref,
                        q0_so3)

    def se3_run(err, tr, inertia=inertia):
        return lambda: (free(inertia, DT), mt.PoseController(err, tr, [10.0, 5.0], inertia),
                        p_ref, q0_se3)

    return {"so3_trace": so3_run(so3.TraceError(2.0)),
            "se3_trace": se3_run(se3.TraceError(4.0, 8.0), se3.TauRxId()),
            "so3_log": so3_run(so3.ScaledAngleError(2.0)),
            "se3_log": se3_run(se3.LogError([8.0, 8.0]), se3.TauR()),
            "se3_trace_com": se3_run(se3.TraceError(4.0, 8.0), se3.TauRxId(),
                                     mt.spatial_inertia(3.0, J, COM))}


def measure(duration: float, repeats: int) -> dict:
    out = {}
    n = int(round(duration / DT)) + 1  # control steps
    for plant in ("numpy", "mujoco"):
        cases = _cases(plant)
        cpu = {k: [] for k in cases}
        wall = {k: [] for k in cases}
        for _ in range(repeats):  # interleaved: load on the machine hits every case alike
            for k, make in cases.items():
                p, c, ref, q0 = make()
                ro = mt.simulate(p, c, ref, duration=duration, dt_control=DT, q0=q0)
                cpu[k].append(ro.meta["cpu_time_s"] / n * 1e6)
                wall[k].append(ro.meta["wall_time_s"] / n * 1e6)
        res = {k: {"cpu_us_median": float(np.median(cpu[k])), "cpu_us_min": float(min(cpu[k])),
                   "wall_us_median": float(np.median(wall[k])), "wall_us_min": float(min(wall[k]))}
               for k in cases}
        for fam, (a, b) in PAIRS.items():
            ratio = res[b]["cpu_us_median"] / res[a]["cpu_us_median"]
            res[f"ratio_{fam}"] = ratio
            res[f"ratio_{fam}_min"] = res[b]["cpu_us_min"] / res[a]["cpu_us_min"]
            res[f"pass_{fam}"] = bool(ratio <= 1.0)
        out[plant] = res
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=5.0, help="simulated time per run [s]")
    ap.add_argument("--repeats", type=int, default=7, help="interleaved repetitions")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args(argv)
    res = measure(args.duration, args.repeats)
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    print("| plant | family | SO(3) CPU us/step (median, min) | SE(3) CPU us/step (median, min) "
          "| SE(3)/SO(3) CPU (median, min) | wall SO(3), SE(3) (median) | target <= 1 |")
    print("|---|---|---|---|---|---|---|")
    for plant, r in res.items():
        for fam, (a, b) in PAIRS.items():
            print(f"| {plant} | {fam} | {r[a]['cpu_us_median']:.1f}, {r[a]['cpu_us_min']:.1f} | "
                  f"{r[b]['cpu_us_median']:.1f}, {r[b]['cpu_us_min']:.1f} | "
                  f"{r[f'ratio_{fam}']:.2f}, {r[f'ratio_{fam}_min']:.2f} | "
                  f"{r[a]['wall_us_median']:.1f}, {r[b]['wall_us_median']:.1f} | "
                  f"{'PASS' if r[f'pass_{fam}'] else 'MISS'} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
