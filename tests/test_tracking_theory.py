"""Theory checks of the closed loops on the real arms, on both plants (Remark 10, Thm 4.1).

W_total along a closed loop (Appendix B) and the Remark 10 floor on every space are checked once
in ``test_properties.py``; these are the checks on the registry arms and MuJoCo.

Runs are short (1.5 s at 1 kHz) to keep the suite fast; every figure below was measured with
these settings and the bounds leave a margin of about 3x over it.
"""

from __future__ import annotations

import numpy as np
import pytest

from manitrack.controllers.gains import natural_frequency_gains
from manitrack.controllers.joint import AugmentedPD, ComputedTorque, make_controller
from manitrack.metrics import compute_metrics
from manitrack.plants.mujoco_plant import MujocoPlant
from manitrack.plants.pinocchio_plant import PinocchioPlant
from manitrack.simulate import simulate
from manitrack.trajectories.joint import make_reference

PLANTS = {"mujoco": MujocoPlant, "pinocchio": PinocchioPlant}
LAWS = {"augmented-pd": AugmentedPD, "computed-torque": ComputedTorque}


def _controller(robot, name, omega_n=20.0):
    cls = LAWS[name]
    gains = natural_frequency_gains(robot, omega_n, 1.0, units=cls.gain_units)
    # the plants apply the URDF damping (Panda: 0.003 N m s/rad): the laws cancel it
    return make_controller(name, robot, gains, compensate_damping=True)


def _floor(robot, plant_cls, name, dt):
    ref = make_reference("sine", robot, duration=1.5)
    ro = simulate(plant_cls(robot, dt=dt), _controller(robot, name), ref, duration=1.5,
                  dt_control=dt)
    assert not ro.diverged
    return float(np.abs(ro.e).max())


@pytest.mark.parametrize("law", list(LAWS))
def test_remark10_exact_tracking_from_zero_error_on_mujoco(robot, law):
    """Started on the reference, the error stays at the discretisation floor, on the real arms
    with MuJoCo as the plant (its integrator, the URDF damping the laws compensate); the same
    check on every space with the Pinocchio plant is in test_properties.py.

    The feedforward is exact in continuous time; the only error source is the zero-order hold
    and the plant's first-order integrator, so the floor is O(dt). Measured at 1 kHz on the
    default reference (0.3 rad, 0.5 Hz sine): 1.44e-4 to 1.52e-4 rad on UR5 and Panda, both
    plants, both laws; the ratio to the 2 kHz floor is 2.00 in every case.
    """
    plant = "mujoco"
    floor_1ms = _floor(robot, PLANTS[plant], law, 1e-3)
    assert floor_1ms < 5e-4  # about 3x the measured floor
    floor_half = _floor(robot, PLANTS[plant], law, 5e-4)
    # first order in dt: halving the step halves the floor (2.00 measured, 1.8-2.2 allowed);
    # a wrong feedforward would leave an O(1) error that does not shrink with dt
    assert 1.8 < floor_1ms / floor_half < 2.2


@pytest.mark.parametrize("plant", list(PLANTS))
@pytest.mark.parametrize("law", list(LAWS))
def test_exponential_convergence_from_a_small_error(robot, plant, law, rng):
    """phi decays exponentially (fitted rate > 0) by several orders of magnitude."""
    ref = make_reference("sine", robot, duration=1.5)
    r0 = ref.sample(np.array([0.0]))
    direction = rng.normal(size=robot.nv)
    q0 = robot.integrate(r0.r[0], 0.05 * direction / np.linalg.norm(direction))
    ro = simulate(PLANTS[plant](robot), _controller(robot, law), ref, duration=1.5, q0=q0,
                  v0=r0.r_dot[0])
    m = compute_metrics(ro)
    assert m["exp_rate_per_s"] > 5.0  # omega_n = 20 rad/s, critically damped: rate ~ 2*20/e
    assert m["exp_rate_fit_r2"] > 0.9
    drop = ro.phi[0] / np.median(ro.phi[-100:])
    assert drop > 1e4, f"phi dropped only by {drop:.3g}"


def test_feedforward_laws_beat_pd_gravity_with_the_exact_model(ur5):
    """The feedforward (eq. 5.1 / Remark 11) is what PD + gravity lacks: with the exact model
    both feedforward laws track the moving reference at the discretisation floor, PD + gravity
    lags by the whole inertial torque over Kp (measured on the UR5: about 85x larger error)."""
    from manitrack.experiment import Experiment, run_experiment

    exp = Experiment(robot="ur5", duration=2.0, initial_error=0.0)
    runs = run_experiment(exp)
    rms = {k: compute_metrics(v)["rms_error_after_transient_rad"] for k, v in runs.items()}
    assert rms["augmented-pd"] < 0.05 * rms["pd-gravity"]
    assert rms["computed-torque"] < 0.05 * rms["pd-gravity"]


def test_inertia_mismatch_keeps_the_loops_bounded(ur5):
    """A controller model with 20% lighter links (gravity included) leaves a steady error of the
    order of the gravity error over Kp, for every law, and nothing diverges."""
    from manitrack.experiment import Experiment, run_experiment

    exp = Experiment(robot="ur5", duration=2.0, inertia_scale=0.8, initial_error=0.0)
    runs = run_experiment(exp)
    for name, ro in runs.items():
        m = compute_metrics(ro)
        assert not m["diverged"], name
        # 20% of the UR5's ~40 N m shoulder gravity torque over Kp ~ 1e3 N m/rad is ~1e-2 rad
        assert 1e-3 < m["max_error_after_transient_rad"] < 0.1, name
