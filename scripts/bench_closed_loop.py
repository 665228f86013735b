"""Closed-loop cost, measured as ratios in one process (the machine is noisy: compare ratios).

UR5, 1 kHz, full logging, MuJoCo and Pinocchio plants: every arm law through ``simulate`` on the
exact model against a bare loop and the printed floors, then every law as users run it
(``Experiment`` + ``run_experiment``, exact and ``--realistic``), with PASS / MISS against issue
23's targets (docs/laws.md says what each figure is). Run:

    python scripts/bench_closed_loop.py [--duration 5] [--repeats 5]

adaptive-pd's floor is issue 23's "computed torque with its RNEA replaced by the two regressor
calls", run as a closed loop (:class:`RegressorFloor`) beside the others: computed torque's
kernel (its c_i copy, its feedback product, its state buffer) whose RNEA(q, qdot, u) is
adaptive-pd's two calls on their own models and buffers, Y4 = Y_4g(q, qdot + w, 4 a) -
Y_0(q, qdot - w, 0), with w = qdot and a = u (then Y_0 is at rest), and f = Y4 theta / 4 for the
model's fixed theta: M u + C(q, qdot) qdot + g by the polarisation identity. The least work to
form that torque: the feedback product's nv more rows give 2 qdot beside 4 u (no other op), the
subtraction and the product with theta; none of adaptive-pd's own (Y^T s, the Euler step, the
projection). The floor printed beside it is the older arithmetic one: CT's loop - one RNEA + the
two regressor calls, each timed alone in a loop of its own (cache-warm).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import pinocchio as pin

from manitrack.cases.arm import Experiment, run_experiment
from manitrack.commands.compare import REALISTIC
from manitrack.controllers import make_controller
from manitrack.controllers.gains import natural_frequency_gains
from manitrack.controllers.joint import ComputedTorque, quarter_model
from manitrack.model import load_robot
from manitrack.plants.mujoco_plant import MujocoPlant
from manitrack.plants.pinocchio_plant import PinocchioPlant
from manitrack.simulate import simulate
from manitrack.trajectories import make_reference

LAWS = ("computed-torque", "augmented-pd", "pd-gravity", "adaptive-pd", "augmented-pid")
TARGETS = {"realistic adaptive-pd / exact adaptive-pd": 1.5,
           "augmented-pid / computed-torque": 1.5,
           "augmented-pd / its floor": 1.05, "adaptive-pd / its floor (the loop)": 1.3,
           "adaptive-pd / its floor (arithmetic)": 1.3}
FLOOR = "adaptive-pd floor"


class RegressorFloor(ComputedTorque):
    """Computed torque with its RNEA replaced by adaptive-pd's two regressor calls (the module
    docstring): the same torque on a model with no armature and no losses (the exact UR5)."""

    name = FLOOR

    def bind(self, r, r_dot, r_ddot):
        nv, model = self.robot.nv, self.robot.pin_model
        c = np.ascontiguousarray(r_ddot + self._linear_terms(r, r_dot))  # as computed torque
        (m4, d4), (mz, dz) = ((m, m.createData()) for m in (quarter_model(model, g)
                                                            for g in (True, False)))
        theta_q = 0.25 * np.concatenate([model.inertias[j].toDynamicParameters()
                                         for j in range(1, model.njoints)])
        reg, zero, u, x = pin.computeJointTorqueRegressor, np.zeros(nv), *np.zeros((2, 3 * nv))
        fb = np.hstack([-self._kp, -self.gains.kd, np.eye(nv)])  # computed torque's u = fb x
        Pdot = np.ascontiguousarray(np.vstack([np.eye(nv, 3 * nv, nv) * 2.0, 4.0 * fb])).dot
        vw, a4, s, va, xc = u[:nv], u[nv:2 * nv], u[2 * nv:], u[:2 * nv], x[2 * nv:]  # [2v; 4u; 0]

        def law(i, q, v):
            xc[...] = c[i]
            Pdot(x, out=va)
            Y4 = reg(m4, d4, q, vw, a4)
            Y4 -= reg(mz, dz, q, s, zero)
            return Y4.dot(theta_q)

        return self._state_kernel(x, law, r, self._losses)


def bare_loop(plant, q0, v0, torques) -> float:
    """CPU time [s] of replaying ``torques`` into the plant with no law, stepped as the runner
    steps it (``hot_loop_io``)."""
    plant.reset(q0, v0)
    torque_in, advance = plant.hot_loop_io()[2:]
    t0 = time.thread_time()
    for tau in torques:
        torque_in[...] = tau
        advance()
    return time.thread_time() - t0


def model_calls(robot, qs, vs) -> tuple[float, float]:
    """Per-step CPU time [s] of one RNEA call and of adaptive-pd's two regressor calls."""
    model = robot.pin_model
    data, d2 = model.createData(), model.createData()
    reg, rnea, zero = pin.computeJointTorqueRegressor, pin.rnea, np.zeros(robot.nv)
    t0 = time.thread_time()
    for q, v in zip(qs, vs, strict=True):
        rnea(model, data, q, v, v)
    t1 = time.thread_time()
    for q, v in zip(qs, vs, strict=True):
        reg(model, data, q, v, v)
        reg(model, d2, q, v, zero)
    return (t1 - t0) / len(qs), (time.thread_time() - t1) / len(qs)


def per_step(rollout) -> float:
    return rollout.meta["cpu_time_s"] / len(rollout)


def verdict(name: str, ratio: float) -> str:
    target = TARGETS[name]
    return f"  {name} = {ratio:.2f}x  {'PASS' if ratio <= target else 'MISS'} (<= {target}x)"


def exact_model(robot, args) -> None:
    ref = make_reference("sine", robot, duration=args.duration)
    controllers = {name: make_controller(name, robot, natural_frequency_gains(
        robot, 20.0, 1.0, units="acceleration" if name == "computed-torque" else "torque"))
        for name in LAWS}
    controllers[FLOOR] = RegressorFloor(robot, natural_frequency_gains(robot, 20.0, 1.0,
                                                                       units="acceleration"))
    for plant in (MujocoPlant(robot, dt=1e-3, urdf_dynamics=False),
                  PinocchioPlant(robot, dt=1e-3, urdf_dynamics=False)):
        ro = simulate(plant, controllers["computed-torque"], ref, duration=args.duration)
        n, torques, q0, v0 = len(ro), np.array(ro.torque), ro.q[0], ro.v[0]
        qs, vs = np.array(ro.q), np.array(ro.v)
        gap = np.abs(np.array(simulate(plant, controllers[FLOOR], ref, duration=args.duration).q)
                     - qs).max()
        times: dict[str, list[float]] = {k: [] for k in ("bare", "rnea", "reg", *controllers)}
        for _ in range(args.repeats):  # the floor's calls timed in the same minutes as the loops
            for k, t in zip(("rnea", "reg"), model_calls(robot, qs, vs), strict=True):
                times[k].append(t)
            for name, ctrl in controllers.items():
                times["bare"].append(bare_loop(plant, q0, v0, torques) / n)
                times[name].append(per_step(simulate(plant, ctrl, ref, duration=args.duration)))
        for stat_name, stat in (("median", statistics.median), ("minimum", min)):
            st = {k: stat(v) * 1e6 for k, v in times.items() if k not in ("rnea", "reg")}
            rnea, reg = (min(times[k]) * 1e6 for k in ("rnea", "reg"))  # the calls: best run
            print(f"\n{robot.name}, {type(plant).__name__}, exact model, 1 kHz, {n} steps, "
                  f"{stat_name} of {args.repeats} runs:")
            for k, us in st.items():
                print(f"  {k:24s} {us:6.2f} us/step = {us / st['bare']:.2f}x bare")
            ct, bare = st["computed-torque"], st["bare"]
            apd_floor = (bare + 2 * rnea) / (bare + rnea)
            floor, arith = st[FLOOR], ct - rnea + reg
            print(f"  floors: augmented-pd (step + 2 RNEA) / (step + RNEA) = {apd_floor:.2f}x "
                  f"CT; adaptive-pd: the loop {floor:.2f} us = {floor / ct:.2f}x CT (its q "
                  f"{gap:.1e} rad from CT's), arithmetic (CT - RNEA {rnea:.2f} + 2 regressors "
                  f"{reg:.2f} us) {arith:.2f} us = {arith / ct:.2f}x CT")
            print(verdict("augmented-pd / its floor", st["augmented-pd"] / ct / apd_floor))
            for name, us in (("the loop", floor), ("arithmetic", arith)):
                print(verdict(f"adaptive-pd / its floor ({name})", st["adaptive-pd"] / us))
            print(verdict("augmented-pid / computed-torque", st["augmented-pid"] / ct))


def as_users_run_it(robot, args) -> None:
    times: dict[tuple[str, bool], list[float]] = {}
    for _ in range(args.repeats):
        for realistic in (False, True):
            exp = Experiment(robot=robot.name, controllers=LAWS, duration=args.duration,
                             **(REALISTIC if realistic else {}))
            for name, ro in run_experiment(exp).items():
                times.setdefault((name, realistic), []).append(per_step(ro))
    for stat_name, stat in (("median", statistics.median), ("minimum", min)):
        st = {k: stat(v) * 1e6 for k, v in times.items()}
        print(f"\n{robot.name}, MujocoPlant, Experiment + run_experiment, {stat_name} of "
              f"{args.repeats} runs [us/step]:  exact  --realistic")
        for name in LAWS:
            print(f"  {name:24s} {st[name, False]:6.2f}  {st[name, True]:6.2f}")
        print(verdict("realistic adaptive-pd / exact adaptive-pd",
                      st["adaptive-pd", True] / st["adaptive-pd", False]))
        for realistic in (False, True):
            print(f"  ({'--realistic' if realistic else 'exact'})", end="")
            print(verdict("augmented-pid / computed-torque",
                          st["augmented-pid", realistic] / st["computed-torque", realistic]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="ur5")
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    robot = load_robot(args.robot)
    exact_model(robot, args)
    as_users_run_it(robot, args)


if __name__ == "__main__":
    main()
