"""The fast kernels of augmented PID and adaptive PD against their plain formulas, step by step,
in the configurations a user runs (``--realistic``: noise, saturation, damping compensation)."""

import numpy as np

from manitrack.controllers import make_controller
from manitrack.controllers.adaptive import AugmentedPID
from manitrack.controllers.gains import natural_frequency_gains
from manitrack.controllers.joint import AugmentedPD
from manitrack.plants.pinocchio_plant import PinocchioPlant
from manitrack.trajectories import make_reference


def test_augmented_pid_kernel_equals_the_plain_law_at_the_limits(ur5):
    """Closed loop from a 0.4 rad error with the torque clipped at the effort limits (the wrist
    joints saturate): at every step the kernel's torque is augmented PD's explicit formula
    minus Ki z, and z follows the documented rule (conditional integration, clamp)."""
    gains = natural_frequency_gains(ur5, 20.0, 1.0)
    ctrl = AugmentedPID(ur5, gains, integral_rate=20.0)
    plain = AugmentedPD(ur5, gains)
    n = 600
    ref = make_reference("sine", ur5, duration=1.0).sample(np.arange(n) * 1e-3)
    kernel = ctrl.bind(ref.r, ref.r_dot, ref.r_ddot)
    plant = PinocchioPlant(ur5, urdf_dynamics=False)
    plant.reset(ur5.integrate(ref.r[0], np.full(6, 0.4)), ref.r_dot[0])
    lim = np.asarray(ur5.effort_limit)
    z, h, kid = np.zeros(6), 1e-3, np.diag(ctrl.ki)
    saturated, zs = 0, []
    for i in range(n):
        q, v = plant.q_view.copy(), plant.v_view.copy()
        f = kernel(i, q, v)
        f_plain = plain.torque(q, v, ref.r[i], ref.r_dot[i], ref.r_ddot[i]) - kid * z
        # 1e-9 relative: two RNEA orderings of torques up to 150 N m, and z built from sums
        assert np.allclose(f, f_plain, rtol=0, atol=1e-9 * np.abs(f_plain).max()), i
        zs.append(z)
        e = q - ref.r[i]
        hold = (np.abs(f_plain) >= lim) & (np.sign(f_plain) == -np.sign(e))
        z = np.clip(z + h * np.where(hold, 0.0, e), -lim / kid, lim / kid)
        saturated += bool(hold.any())
        plant.step(np.clip(f, -lim, lim))
    assert saturated > 0  # the anti-windup branch ran
    # the logged integral state is the z each step used (1e-12 [rad s]: sums of 600 steps)
    assert np.allclose(kernel.extras(n)["integral_state"], zs, rtol=0, atol=1e-12)


def test_adaptive_pd_realistic_runs_its_fast_kernel_with_projections_at_the_period(ur5):
    """Under --realistic's noise, saturation and damping compensation, adaptive PD's kernel
    projects its estimate at the documented period only, and every estimate a projection
    returns is physical (the full check on the logged estimates)."""
    from manitrack.cases.arm import Experiment, run_experiment
    from manitrack.controllers.adaptive import AdaptivePD, project_physical

    exp = Experiment(robot="ur5", controllers=("adaptive-pd",), duration=2.0, payload=1.0,
                     inertia_scale=0.9, plant_damping=True, plant_friction=True, saturate=True,
                     noise_q=1e-4, noise_qdot=1e-3)
    ro = run_experiment(exp)["adaptive-pd"]
    assert not ro.meta["diverged"]
    ctrl = make_controller("adaptive-pd", ur5.with_scaled_inertia(0.9), natural_frequency_gains(
        ur5, 20.0, 1.0))
    period = AdaptivePD.PROJECTION_PERIOD
    theta = np.asarray(ro.arrays["theta_hat"])  # row i: the estimate step i used
    assert not any(project_physical(th, ctrl.radius)[1] for th in theta[1::period])
    active = np.asarray(ro.arrays["projection_active"])
    assert active.any()  # the noise does push the estimate out of the set
    assert not active[np.arange(len(active)) % period != 0].any()  # at the period only
