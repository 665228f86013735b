"""Per-step cost of SE(3) pose runs against SO(3) attitude runs on the same runner (ratios).

For each plant kind (numpy geometric integrator, MuJoCo), ``manitrack.simulate`` at 1 kHz with
full logging runs

* SO(3): the trace error with tau_R on the tumble attitude reference (``manitrack attitude``'s
  default), and
* SE(3): the trace error with tau_RxId and the log error with tau_R on the tumble pose
  reference (``manitrack pose``'s), from the same 120 deg rotation error (and 0.5 m).

Runs are interleaved and repeated; the minimum per-step time of each is reported (the least
disturbed by other load on the machine) and the ratio SE(3) / SO(3) (the slower of the two SE(3)
laws). Run:

    python scripts/bench_pose.py [--duration 5] [--repeats 5] [--json]
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from manitrack.controllers.attitude import AttitudeController
from manitrack.controllers.pose import PoseController
from manitrack.geometry import se3, so3
from manitrack.plants.free_body import MujocoFreeBody, NumpyFreeBody, spatial_inertia
from manitrack.plants.rigid_body import MujocoRigidBody, NumpyRigidBody
from manitrack.simulate import simulate
from manitrack.trajectories.attitude import attitude_reference
from manitrack.trajectories.pose import pose_reference

J = np.array([[2.0, 0.3, -0.1], [0.3, 1.5, 0.2], [-0.1, 0.2, 1.0]])  # [kg m^2]
DT = 1e-3  # [s]


def _cases(plant: str):
    inertia = spatial_inertia(3.0, J)
    a_ref, p_ref = attitude_reference("tumble"), pose_reference("tumble")
    e0 = so3.exp(np.radians(120.0) * np.array([1.0, 2.0, -1.0]) / np.sqrt(6.0))
    q0_so3 = a_ref.sample(0.0).r @ e0
    q0_se3 = p_ref.sample(0.0).r @ se3.pose(e0, [0.5, 0.0, 0.0])
    body = MujocoRigidBody if plant == "mujoco" else NumpyRigidBody
    free = MujocoFreeBody if plant == "mujoco" else NumpyFreeBody
    return {
        "so3": lambda: (body(J, DT), AttitudeController(so3.TraceError(2.0), so3.TauR(), 3.0, J),
                        a_ref, q0_so3),
        "se3_trace": lambda: (free(inertia, DT), PoseController(
            se3.TraceError(4.0, 8.0), se3.TauRxId(), [10.0, 5.0], inertia), p_ref, q0_se3),
        "se3_log": lambda: (free(inertia, DT), PoseController(
            se3.LogError([8.0, 8.0]), se3.TauR(), [10.0, 5.0], inertia), p_ref, q0_se3),
    }


def measure(duration: float, repeats: int) -> dict:
    out = {}
    n = int(round(duration / DT))
    for plant in ("numpy", "mujoco"):
        cases = _cases(plant)
        best = {k: np.inf for k in cases}
        for _ in range(repeats):
            for k, make in cases.items():
                p, c, ref, q0 = make()
                ro = simulate(p, c, ref, duration=duration, dt_control=DT, q0=q0)
                best[k] = min(best[k], ro.meta["wall_time_s"] / (n + 1) * 1e6)
        se3_us = max(best["se3_trace"], best["se3_log"])
        out[plant] = {"so3_us_per_step": best["so3"], "se3_trace_us_per_step": best["se3_trace"],
                      "se3_log_us_per_step": best["se3_log"], "se3_us_per_step": se3_us,
                      "ratio_se3_over_so3": se3_us / best["so3"]}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=5.0, help="simulated time per run [s]")
    ap.add_argument("--repeats", type=int, default=5, help="interleaved repetitions")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args(argv)
    res = measure(args.duration, args.repeats)
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    print("| plant | SO(3) us/step | SE(3) trace us/step | SE(3) log us/step | SE(3)/SO(3) |")
    print("|---|---|---|---|---|")
    for plant, r in res.items():
        print(f"| {plant} | {r['so3_us_per_step']:.1f} | {r['se3_trace_us_per_step']:.1f} | "
              f"{r['se3_log_us_per_step']:.1f} | {r['ratio_se3_over_so3']:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
