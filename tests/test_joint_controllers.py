"""The R^n ingredients (Section 5) and the three joint-space laws."""

from __future__ import annotations

import numpy as np
import pytest

from manitrack.controllers import CONTROLLERS, make_controller
from manitrack.controllers.gains import (
    Gains,
    check_discrete_stability,
    enforce_stability,
    natural_frequency_gains,
)
from manitrack.controllers.joint import AugmentedPD, ComputedTorque
from manitrack.errors import GainError
from manitrack.geometry.euclidean import IdentityTransport, JointSpaceError
from manitrack.model import load_robot

ROBOTS = ["ur5", "panda", "double_pendulum_continuous"]  # the last has nq != nv


@pytest.fixture(scope="module", params=ROBOTS)
def any_robot(request):
    return load_robot(request.param)


def _random_state(robot, rng):
    return robot.random_configuration(rng), rng.normal(size=robot.nv)


def test_error_function_is_nonnegative_symmetric_and_zero_on_the_diagonal(any_robot, rng):
    phi = JointSpaceError(any_robot, np.linspace(1.0, 3.0, any_robot.nv))
    for _ in range(20):
        q, r = any_robot.random_configuration(rng), any_robot.random_configuration(rng)
        assert phi.value(q, r) >= 0.0
        assert phi.value(q, q) == 0.0
        # symmetry phi(q, r) = phi(r, q); 1e-12: rounding of the angle difference
        assert abs(phi.value(q, r) - phi.value(r, q)) < 1e-12 * max(1.0, phi.value(q, r))


def test_error_function_refuses_a_gain_that_is_not_spd(any_robot):
    n, first = any_robot.nv, any_robot.joint_names[0]
    with pytest.raises(GainError, match=rf"Kp has {n + 1} entries, expected {n} \(one per joint"):
        JointSpaceError(any_robot, np.ones(n + 1))
    kp = np.ones(n)
    kp[0] = 0.0
    with pytest.raises(GainError, match=rf"Kp is not positive definite: its entry for joint "
                                        rf"'{first}' is 0.0 \(must be > 0\)"):
        JointSpaceError(any_robot, kp)
    kp = np.eye(n)
    kp[0, -1] = 2.0
    with pytest.raises(GainError, match=r"Kp is not symmetric: .* pass a symmetric matrix"):
        JointSpaceError(any_robot, kp)


def test_gradient_matches_finite_differences_on_the_manifold(any_robot, rng):
    kp = np.diag(np.linspace(1.0, 3.0, any_robot.nv))
    kp[0, -1] = kp[-1, 0] = 0.3  # a full (still SPD) matrix gain
    phi = JointSpaceError(any_robot, kp)
    h = 1e-6
    for _ in range(10):
        q, r = any_robot.random_configuration(rng), any_robot.random_configuration(rng)
        grad = phi.gradient(q, r)
        fd = np.empty(any_robot.nv)
        for i in range(any_robot.nv):
            dv = np.zeros(any_robot.nv)
            dv[i] = h
            fd[i] = (phi.value(any_robot.integrate(q, dv), r)
                     - phi.value(any_robot.integrate(q, -dv), r)) / (2 * h)
        # central differences: O(h^2) truncation ~1e-12, rounding ~1e-16/h ~1e-10
        np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-7)


def test_identity_transport_is_compatible_A5_A6(any_robot, rng):
    phi = JointSpaceError(any_robot, np.linspace(1.0, 3.0, any_robot.nv))
    tau = IdentityTransport()
    for _ in range(10):
        q, r = any_robot.random_configuration(rng), any_robot.random_configuration(rng)
        x, y = rng.normal(size=any_robot.nv), rng.normal(size=any_robot.nv)
        # (A5): the transport preserves the inner product
        assert np.isclose(tau.apply(q, r, x) @ tau.apply(q, r, y), x @ y, rtol=1e-14)
        # (A6): tau grad phi(r, q) = -grad phi(q, r); 1e-12 relative: angle wrapping rounding
        np.testing.assert_allclose(tau.apply(q, r, phi.gradient(r, q)), -phi.gradient(q, r),
                                   rtol=1e-12, atol=1e-12)


def test_lemma1_time_derivative_of_phi(any_robot, rng):
    """d/dt phi(q(t), r(t)) = <grad phi, qdot - tau r_dot> along random smooth curves."""
    phi = JointSpaceError(any_robot, np.linspace(1.0, 3.0, any_robot.nv))
    tau = IdentityTransport()
    q0, r0 = any_robot.random_configuration(rng), any_robot.random_configuration(rng)
    a, b = rng.normal(size=(2, any_robot.nv)), rng.normal(size=(2, any_robot.nv))

    def curve(t, base, c):  # base (+) (c0 t + c1 t^2)
        return any_robot.integrate(base, c[0] * t + c[1] * t * t), c[0] + 2 * c[1] * t

    h = 1e-6
    for t in (0.1, 0.3, 0.7):
        q, qdot = curve(t, q0, a)
        r, r_dot = curve(t, r0, b)
        lhs = (phi.value(curve(t + h, q0, a)[0], curve(t + h, r0, b)[0])
               - phi.value(curve(t - h, q0, a)[0], curve(t - h, r0, b)[0])) / (2 * h)
        rhs = phi.gradient(q, r) @ tau.velocity_error(q, qdot, r, r_dot)
        # central difference in t: error O(h^2) plus rounding ~1e-16 phi / h
        assert abs(lhs - rhs) < 1e-6 * max(1.0, abs(rhs))


@pytest.mark.parametrize("name", list(CONTROLLERS))
@pytest.mark.parametrize("structure", ["diagonal", "full"])
def test_fast_kernel_equals_the_explicit_M_C_g_formula(any_robot, rng, name, structure):
    cls = CONTROLLERS[name]
    gains = natural_frequency_gains(any_robot, 15.0, 0.8, units=cls.gain_units,
                                    structure=structure)
    if getattr(cls, "takes_frame", False) and any_robot.nv < 6:
        # an end-effector pose needs 6 joints at least: refused, saying so
        with pytest.raises(GainError, match="rank 6"):
            make_controller(name, any_robot, gains)
        return
    for damping in (False, True):
        ctrl = make_controller(name, any_robot, gains, compensate_damping=damping)
        n = 6
        r = np.stack([any_robot.random_configuration(rng) for _ in range(n)])
        r_dot, r_ddot = rng.normal(size=(2, n, any_robot.nv))
        for i in range(n):
            # a fresh kernel per sample: the adaptive estimate and the integral (kernel state)
            # start from the law's initial values, which the explicit formula uses
            kernel = ctrl.bind(r, r_dot, r_ddot)
            q, v = _random_state(any_robot, rng)
            explicit = ctrl.torque(q, v, r[i], r_dot[i], r_ddot[i])
            # both evaluate the same dynamics in double precision; 1e-9 relative covers the
            # rounding of the polarisation identity's difference of two RNEA results
            np.testing.assert_allclose(kernel(i, q, v), explicit, rtol=1e-9,
                                       atol=1e-9 * (1 + np.abs(explicit).max()))


def test_augmented_pd_feedforward_is_eq_5_1(ur5, rng):
    """With q = r and qdot = r_dot the feedback vanishes: f = M r_ddot + C(q, qdot) r_dot + g."""
    ctrl = AugmentedPD(ur5, natural_frequency_gains(ur5, 10.0))
    q, v = _random_state(ur5, rng)
    a = rng.normal(size=ur5.nv)
    expected = ur5.mass_matrix(q) @ a + ur5.coriolis(q, v) @ v + ur5.gravity(q)
    np.testing.assert_allclose(ctrl.torque(q, v, q, v, a), expected, rtol=1e-10, atol=1e-10)
    # and at q = r, qdot = r_dot it equals computed torque's value (u = r_ddot)
    ct = ComputedTorque(ur5, natural_frequency_gains(ur5, 10.0, units="acceleration"))
    np.testing.assert_allclose(ct.torque(q, v, q, v, a), expected, rtol=1e-10, atol=1e-10)


def test_gains_are_validated_with_the_joint_named(ur5):
    names = ur5.joint_names
    with pytest.raises(GainError, match="elbow_joint"):
        Gains([1, 1, -1, 1, 1, 1], np.ones(6), "torque", names)
    with pytest.raises(GainError, match="not finite"):
        Gains([1, 1, np.nan, 1, 1, 1], np.ones(6), "torque", names)
    asym = np.eye(6)
    asym[0, 1] = 0.5
    with pytest.raises(GainError, match="not symmetric"):
        Gains(asym, np.eye(6), "torque", names)
    indefinite = np.eye(6)
    indefinite[0, 1] = indefinite[1, 0] = 2.0
    with pytest.raises(GainError, match="not positive definite"):
        Gains(indefinite, np.eye(6), "torque", names)
    with pytest.raises(GainError, match="6"):
        Gains(np.ones(5), np.ones(6), "torque", names)
    with pytest.raises(GainError, match="acceleration"):
        ComputedTorque(ur5, Gains(np.ones(6), np.ones(6), "torque", names))


def test_uniform_100_20_gains_are_refused_on_the_panda_at_1khz(panda):
    """DESIGN.md: Kp = 100, Kd = 20 diverges on the Panda at 1 kHz (dt Kd / M77 ~ 3)."""
    gains = Gains(np.full(7, 100.0), np.full(7, 20.0), "torque", panda.joint_names)
    report = check_discrete_stability(panda, gains, dt_control=1e-3, dt_plant=1e-3)
    assert not report.stable and report.spectral_radius > 1.0
    assert "panda_joint7" in report.reason
    with pytest.raises(GainError, match="unstable"):
        enforce_stability(report)
    with pytest.warns(RuntimeWarning):
        enforce_stability(report, allow_unstable=True)
    # the inertia-scaled setting is stable on the same arm at the same rate
    scaled = natural_frequency_gains(panda, 20.0, 1.0)
    assert check_discrete_stability(panda, scaled, dt_control=1e-3, dt_plant=1e-3).stable


def test_stability_prediction_matches_simulation(panda):
    """The predicted-unstable gains really diverge on the MuJoCo plant (and the check stops it)."""
    from manitrack.plants.mujoco_plant import MujocoPlant
    from manitrack.simulate import simulate
    from manitrack.trajectories import make_reference

    gains = Gains(np.full(7, 100.0), np.full(7, 20.0), "torque", panda.joint_names)
    ctrl = AugmentedPD(panda, gains)
    ref = make_reference("sine", panda, duration=1.0)
    ro = simulate(MujocoPlant(panda), ctrl, ref, duration=1.0)
    assert ro.diverged and "diverged" in ro.meta["reason"]
    assert len(ro) < 1001  # stopped early, partial log kept
    assert np.all(np.isfinite(ro.q))


def test_computed_torque_stability_accounts_for_the_controller_model(panda):
    """Computed torque applies M_hat u: with an exact model the loop sees Kp, Kd themselves;
    with a controller model twice too heavy it sees M^-1 M_hat Kp = 2 Kp, which at omega_n =
    600 rad/s and 1 kHz crosses the stability boundary (spectral radius 0.72 -> 1.87)."""
    gains = natural_frequency_gains(panda, 600.0, 1.0, units="acceleration")
    exact = check_discrete_stability(panda, gains, dt_control=1e-3, dt_plant=1e-3)
    same = check_discrete_stability(panda, gains, dt_control=1e-3, dt_plant=1e-3,
                                    controller_robot=panda)
    heavy = check_discrete_stability(panda, gains, dt_control=1e-3, dt_plant=1e-3,
                                     controller_robot=panda.with_scaled_inertia(2.0))
    assert exact.stable and np.isclose(exact.spectral_radius, same.spectral_radius, rtol=1e-9)
    assert not heavy.stable


def test_predicted_instability_of_a_mismatched_computed_torque_loop_happens(panda):
    """The prediction above holds in simulation: the exact loop tracks, the heavy one diverges."""
    from manitrack.plants.pinocchio_plant import PinocchioPlant
    from manitrack.simulate import simulate
    from manitrack.trajectories import make_reference

    gains = natural_frequency_gains(panda, 600.0, 1.0, units="acceleration")
    ref = make_reference("sine", panda, duration=0.5)
    plant = PinocchioPlant(panda, urdf_dynamics=False)
    good = simulate(plant, ComputedTorque(panda, gains), ref, duration=0.5)
    bad = simulate(plant, ComputedTorque(panda.with_scaled_inertia(2.0), gains), ref,
                   duration=0.5)
    assert not good.diverged and np.abs(good.e).max() < 1e-3
    assert bad.diverged
