"""Print the figures behind "MuJoCo agrees with Pinocchio" and Remark 10, for every registry robot.

* M(q) and bias consistency at 50 random states (``consistency``, as ``manitrack model``);
* 1 s open-loop rollouts (zero torque from home, 1 kHz), largest |q_mj - q_pin| per scheme pair;
* the Remark 10 floor: computed torque and augmented PD started on the default reference,
  1.5 s, on each plant at 1 kHz and 2 kHz (the floor is O(dt): the ratio should be 2).

Run:  python scripts/cross_engine_report.py
"""

from __future__ import annotations

import numpy as np

from manitrack.controllers import make_controller
from manitrack.controllers.gains import natural_frequency_gains
from manitrack.model import load_robot, registry_names
from manitrack.plants.mujoco_plant import MujocoPlant, consistency
from manitrack.plants.pinocchio_plant import PinocchioPlant
from manitrack.simulate import simulate
from manitrack.trajectories import make_reference

PAIRS = [("euler", "semi-implicit-euler"), ("rk4", "rk4")]


def rollout(plant, q0, n=1000):
    plant.reset(q0)
    zero = np.zeros(plant.nv)
    return np.array([plant.step(zero).q for _ in range(n)])


def floor(robot, plant_cls, law, dt):
    units = "acceleration" if law == "computed-torque" else "torque"
    ctrl = make_controller(law, robot, natural_frequency_gains(robot, 20.0, 1.0, units=units),
                           compensate_damping=True)
    ref = make_reference("sine", robot, duration=1.5)
    ro = simulate(plant_cls(robot, dt=dt), ctrl, ref, duration=1.5, dt_control=dt)
    return float(np.abs(ro.e).max())


def main() -> None:
    for name in registry_names():
        robot = load_robot(name)
        c = consistency(robot, 50, np.random.default_rng(0))
        print(f"\n{name}: M rel. err {c['mass_matrix_rel_err']:.2e}, bias rel. err "
              f"{c['bias_rel_err']:.2e} (50 states)")
        for mj, pn in PAIRS:
            qm = rollout(MujocoPlant(robot, integrator=mj), robot.q_home)
            qp = rollout(PinocchioPlant(robot, integrator=pn), robot.q_home)
            print(f"  open loop 1 s, MuJoCo {mj} vs Pinocchio {pn}: "
                  f"max |dq| = {np.abs(qm - qp).max():.1e} rad")
        for plant_cls in (MujocoPlant, PinocchioPlant):
            for law in ("computed-torque", "augmented-pd"):
                a, b = floor(robot, plant_cls, law, 1e-3), floor(robot, plant_cls, law, 5e-4)
                print(f"  Remark 10 floor, {plant_cls.__name__:14s} {law:16s} "
                      f"1 kHz {a:.2e} rad, 2 kHz {b:.2e} rad, ratio {a / b:.2f}")


if __name__ == "__main__":
    main()
