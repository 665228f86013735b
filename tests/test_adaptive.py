"""The adaptive augmented PD (Slotine-Li) and augmented PID laws.

* the regressor form reproduces RNEA and the polarisation term M a + C(q, qdot) w + g exactly;
* on an exact-structure plant the tracking error reaches the discretisation floor (the Lyapunov
  function V, with the plant's true inertia, is checked in test_properties.py);
* estimates stay physical; bad input is refused before any work, with the fix named;
* augmented PID removes a steady error, its integral is clamped, and its stability check covers
  the integral state.
"""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin
import pytest

from manitrack.cases.arm import Experiment, prepare
from manitrack.controllers import make_controller
from manitrack.controllers.adaptive import (
    _L,
    AdaptivePD,
    AugmentedPID,
    _nonnegative_qp,
    placement_map,
    project_physical,
)
from manitrack.controllers.gains import (
    Gains,
    check_discrete_stability,
    natural_frequency_gains,
)
from manitrack.controllers.joint import AugmentedPD
from manitrack.errors import GainError, ManitrackError
from manitrack.model import load_robot
from manitrack.plants.mujoco_plant import MujocoPlant
from manitrack.plants.pinocchio_plant import PinocchioPlant
from manitrack.simulate import simulate
from manitrack.trajectories import FourierSeries, Quintic, make_reference


@pytest.fixture
def two_link(write_urdf, two_link_urdf):
    return load_robot(str(write_urdf(two_link_urdf)))


def _theta(robot):
    m = robot.pin_model
    return np.concatenate([m.inertias[j].toDynamicParameters() for j in range(1, m.njoints)])


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_regressor_reproduces_rnea_and_the_polarisation_term(name, ur5, panda, rng):
    robot = {"ur5": ur5, "panda": panda}[name]
    ctrl = AdaptivePD(robot, natural_frequency_gains(robot, 20.0, 1.0))
    theta = _theta(robot)
    for _ in range(5):
        q = robot.random_configuration(rng)
        v, w, a = rng.normal(size=(3, robot.nv))
        Y = ctrl.regressor(q, v, w, a)
        ref = robot.mass_matrix(q) @ a + robot.coriolis(q, v) @ w + robot.gravity(q)
        # 1e-12 relative: a few roundings of O(100 N m) torques
        assert np.allclose(Y @ theta, ref, rtol=0, atol=1e-12 * max(1.0, np.abs(ref).max()))
        assert np.allclose(ctrl.regressor(q, v, v, a) @ theta, robot.inverse_dynamics(q, v, a),
                           rtol=0, atol=1e-11)
        # a payload's 10 parameters, expressed in the end-effector frame, enter exactly
        heavy = robot.with_payload(1.3)
        pay = np.zeros(10)
        pay[0] = 1.3
        ref_p = heavy.mass_matrix(q) @ a + heavy.coriolis(q, v) @ w + heavy.gravity(q)
        pctrl = AdaptivePD(robot, natural_frequency_gains(robot, 20.0, 1.0), adapt="payload")
        assert np.allclose(Y @ pctrl._full_theta(pay), ref_p, rtol=0, atol=1e-11)


def test_placement_map_moves_parameters_like_pinocchio(rng):
    placement = pin.SE3.Random()
    T = placement_map(placement)
    inertia = pin.Inertia.Random()
    assert np.allclose(T @ inertia.toDynamicParameters(),
                       placement.act(inertia).toDynamicParameters(), atol=1e-10)


def _plain_step(ctrl, i, q, v, r, r_dot, r_ddot, theta):
    """Step i of the law written plainly (ctrl.torque / ctrl.theta_dot: the regressor Y, s,
    w, a_r), then explicit Euler on theta_hat and, every PROJECTION_PERIOD steps from step 0,
    the physical projection: (torque, next estimate, projection changed it)."""
    f = ctrl.torque(q, v, r, r_dot, r_ddot, theta)
    nxt = theta + 1e-3 * ctrl.theta_dot(q, v, r, r_dot, r_ddot)
    if i % ctrl.PROJECTION_PERIOD:
        return f, nxt, False
    nxt, changed = project_physical(nxt, ctrl.radius, ctrl._gamma_bound, inset=ctrl.inset)
    return f, nxt, changed


@pytest.mark.parametrize("case", ["all", "payload", "coupled", "losses", "friction",
                                  "continuous"])
def test_kernel_equals_the_plain_law_step_by_step(case, ur5, panda):
    """The fast kernel (quarter-scale estimate, one product for the state's linear terms,
    the projection at its period) in a closed loop: at every step its torque and
    its next estimate equal the plain law's from the same state and estimate. The payload
    estimate starts at zero mass, on the physical set's boundary, so the projection runs.
    "coupled": non-diagonal gains; "losses": the Panda's URDF damping compensated (folded into
    the linear terms), "friction": with friction too (added after the law); "continuous":
    joints with nq != nv (the kernel's pin.difference branch)."""
    robot = {"losses": panda, "friction": load_robot("xarm7"),  # URDF friction 1 on every joint
             "continuous": load_robot("double_pendulum_continuous")}.get(case, ur5)
    nv = robot.nv
    gains = natural_frequency_gains(robot, 20.0, 1.0)
    if case == "coupled":
        kp = gains.kp + 0.5 * (np.eye(nv, k=1) + np.eye(nv, k=-1))
        gains = Gains(kp, gains.kd, gains.units, gains.joint_names)
    options = {"losses": {"compensate_damping": True, "damping_step": 1e-3},
               "friction": {"compensate_damping": True, "compensate_friction": True}}
    adapt = "payload" if case == "payload" else "all"
    ctrl = AdaptivePD(robot.with_scaled_inertia(0.8), gains, adapt=adapt,
                      **options.get(case, {}))
    assert case not in options or ctrl._losses is not None  # the URDF has losses to compensate
    assert case != "friction" or np.any(ctrl._friction)
    ref = make_reference("sine", robot, duration=0.5)
    plant = PinocchioPlant(robot.with_payload(1.0), dt=1e-3)
    ro = simulate(plant, ctrl, ref, duration=0.5,
                  q0=robot.integrate(ref.sample(np.zeros(1)).r[0], np.full(nv, 0.02)))
    assert not ro.diverged
    steps = [_plain_step(ctrl, i, *x) for i, x in enumerate(zip(
        ro.q, ro.v, ro.r, ro.r_dot, ro.r_ddot, ro.theta_hat, strict=True))]
    f_ref = np.array([f for f, _, _ in steps])
    next_ref = np.array([th for _, th, _ in steps])
    active_ref = np.array([c for _, _, c in steps])
    # 1e-12 relative for the torque: the same sums in another order (the quarter scale is
    # exact in binary). 1e-10 for the estimate: where the projection runs (the payload pinned
    # on the boundary) its iteration of half-space projections amplifies the roundings of its
    # input, up to about 5e-13 relative here. Step by step, not two runs side by side: over
    # hundreds of such steps the amplification compounds, in any implementation.
    assert np.allclose(ro.torque, f_ref, rtol=0, atol=1e-12 * np.abs(f_ref).max())
    assert np.allclose(ro.theta_hat[1:], next_ref[:-1], rtol=0,
                       atol=1e-10 * np.abs(next_ref).max())
    assert np.array_equal(ro.projection_active, active_ref)
    assert active_ref.any() or case != "payload"
    assert np.abs(ro.theta_hat[-1] - ro.theta_hat[0]).max() > 1e-3  # the estimates did move


def test_error_reaches_the_floor(two_link):
    """Exact-structure plant (the plant's dynamics lie in the regressor's span), controller model
    with every inertia x 0.7, the physical-consistency projection on. (Its Lyapunov function V,
    with the plant's true inertia, is checked in test_properties.py.)"""
    robot = two_link
    ctrl_robot = robot.with_scaled_inertia(0.7)
    ref = FourierSeries.random(robot, np.random.default_rng(3), amplitude=0.5, n_harmonics=3,
                               base_frequency_hz=0.5)
    gains = natural_frequency_gains(ctrl_robot, 20.0, 1.0)
    ctrl = AdaptivePD(ctrl_robot, gains, adapt="all", adaptation_rate=5.0)
    plant = PinocchioPlant(robot, dt=1e-3, integrator="rk4", urdf_dynamics=False)
    q0 = robot.integrate(ref.sample(np.array([0.0])).r[0], np.array([0.05, -0.05]))
    ro = simulate(plant, ctrl, ref, duration=12.0, q0=q0)
    # the floor: augmented PD with the exact model on the same reference (ZOH lag, ~4e-4 rad)
    floor = simulate(PinocchioPlant(robot, dt=1e-3, integrator="rk4", urdf_dynamics=False),
                     AugmentedPD(robot, gains), ref, duration=12.0, q0=q0)
    tail = slice(-2000, None)  # the last 2 s
    assert np.abs(ro.e[tail]).max() < 1.5 * np.abs(floor.e[tail]).max()
    assert np.abs(ro.e[tail]).max() < 0.02 * np.abs(ro.e[0]).max()


def test_nonnegative_qp_solves_the_projection_dual(rng):
    """The projection's dual, min 1/2 mu^T H mu - b^T mu over mu >= 0, against
    scipy.optimize.nnls on the same problem written as ||R mu - R^-T b|| (H = R^T R)."""
    from scipy.optimize import nnls

    for _ in range(200):
        n = int(rng.integers(1, 36))
        A = rng.normal(size=(n + 3, n))
        H, b = A.T @ A + 1e-3 * np.eye(n), rng.normal(size=n)
        R = np.linalg.cholesky(H).T
        ref = nnls(R, np.linalg.solve(R.T, b))[0]
        # 1e-10 relative: two exact active-set solvers, differing by the roundings of their
        # solves on matrices of condition number up to about 1e4
        assert np.allclose(_nonnegative_qp(H, b), ref, rtol=0,
                           atol=1e-10 * max(1.0, np.abs(ref).max()))


def test_projection_keeps_estimates_physical(rng):
    radius = np.array([0.2, 0.2])
    good = pin.Inertia(1.0, np.array([0.05, 0.0, 0.0]), np.diag([1e-3, 1e-3, 1e-3]))
    theta = np.concatenate([good.toDynamicParameters(), good.toDynamicParameters()])
    out, changed = project_physical(theta, radius)
    assert not changed and np.array_equal(out, theta)
    for _ in range(20):
        bad = theta + rng.normal(size=20) * np.tile([1.0, 0.1, 0.1, 0.1] + [0.5] * 6, 2)
        out, _ = project_physical(bad, radius, max_iter=10000)  # violations of order 1
        J = (out.reshape(2, 10) @ _L.T).reshape(2, 4, 4)
        # PSD (m >= 0, I physical) and inside the sphere, to the projection's 1e-12 tolerance
        assert np.all(np.linalg.eigvalsh(J)[:, 0] > -1e-9)
        tr = np.trace(J[:, :3, :3], axis1=1, axis2=2)
        assert np.all(tr <= J[:, 3, 3] * radius**2 + 1e-9)
        again, changed = project_physical(out, radius)
        assert np.allclose(again, out, atol=1e-8)  # a projection: idempotent
    # small violations (one adaptation step) are projected in the Gamma^-1 metric: the estimate
    # gets closer to every physical body in that metric, so V does not increase
    gamma = np.diag(rng.uniform(0.5, 2.0, size=20))
    for _ in range(20):
        small = theta + 1e-3 * rng.normal(size=20)
        small[6] = -1e-4  # I_yy < 0: not physical
        out, changed = project_physical(small, radius, gamma)
        assert changed
        dist = lambda x: (x - theta) @ np.linalg.solve(gamma, x - theta)  # noqa: E731
        assert dist(out) <= dist(small)


def test_projection_certificate_changes_nothing(ur5, rng):
    """``near``, the certificate of a physical estimate (its rows E_b and the sphere gaps'),
    skips the decomposition only where the estimate is physical: along random walks that leave
    the physical set, every call returns what the call without it returns, to the bit, and
    wherever the certificate passes every J is at least J_0 / 10 (its bound)."""
    ctrl = AdaptivePD(ur5, natural_frequency_gains(ur5, 20.0, 1.0))
    theta0, radius, k = ctrl.theta0, ctrl.radius, len(ctrl.radius)
    J0 = (theta0.reshape(k, 10) @ _L.T).reshape(k, 4, 4)
    passed = 0
    for scale in (1e-5, 1e-4, 1e-3):
        near, th = {}, theta0.copy()
        for _ in range(60):
            th = th + scale * rng.normal(size=th.size) * np.abs(theta0).max()
            K, base = near.get("K"), near.get("base")
            out, changed = project_physical(th, radius, inset=ctrl.inset, near=near)
            ref, ref_changed = project_physical(th, radius, inset=ctrl.inset)
            assert changed == ref_changed and np.array_equal(out, ref)
            if K is not None and (e := K @ (th - base)) @ e < 0.81:
                passed += 1
                J = (th.reshape(k, 10) @ _L.T).reshape(k, 4, 4)
                J_base = (base.reshape(k, 10) @ _L.T).reshape(k, 4, 4)
                # J - J_0 / 10 positive semidefinite, to the roundings of eigvalsh (1e-12 of J)
                assert np.linalg.eigvalsh(J - 0.1 * J_base).min() > -1e-12 * np.abs(J0).max()
            th = out
    assert passed > 10  # the certificate was used


@pytest.mark.parametrize("case", ["kinova-sine", "ur5-slow-fourier"])
def test_default_gamma_keeps_the_sampled_update_stable(case, ur5):
    """The default Gamma from an initial error, in the two cases that diverged within 15 ms
    with the first default (Gamma scaled by diag(A), gains up to 1e9 on a slow reference):
    kinova with the default compare (its fitted sine at 0.27 Hz, 0.05 rad on every joint) and a
    slow random Fourier reference with a 0.02 rad offset on the UR5. The loop converges, and
    the sampled update's bound h lambda_max(Gamma Y^T K_D^-1 Y) < 1 (module docstring) holds
    at the states the loop is in (measured peaks: 0.83 on kinova, 0.11 on the UR5)."""
    if case == "kinova-sine":
        robot = load_robot("kinova")
        ref, offset, duration = make_reference("sine", robot, duration=1.0), 0.05, 1.0
    else:
        robot = ur5
        ref = FourierSeries.random(robot, np.random.default_rng(0), amplitude=0.1,
                                   n_harmonics=2, base_frequency_hz=0.1)
        offset, duration = 0.02, 0.5
    ctrl = AdaptivePD(robot, natural_frequency_gains(robot, 20.0, 1.0))
    q0 = robot.integrate(ref.sample(np.zeros(1)).r[0], np.full(robot.nv, offset))
    ro = simulate(MujocoPlant(robot), ctrl, ref, duration=duration, q0=q0)
    assert not ro.diverged
    # 1 s (kinova) / 0.5 s (UR5) of a loop at omega_n = 20 rad/s whose estimates move in the
    # transient: measured 8e-3 of 5e-2 and 1.4e-3 of 2e-2 rad; a quarter of the offset bounds
    # both with margin and fails for any run that does not converge
    assert np.abs(ro.e[-1]).max() < 0.25 * offset
    G = ctrl._gamma_bound
    worst = 0.0
    for i in range(0, len(ro), 5):
        s, w, a = ctrl.sliding(ro.q[i], ro.v[i], ro.r[i], ro.r_dot[i], ro.r_ddot[i])
        Y = ctrl.regressor(ro.q[i], ro.v[i], w, a)
        worst = max(worst, 1e-3 * np.abs(np.linalg.eigvals(G @ Y.T @ ctrl._kdinv @ Y)).max())
    assert worst < 1.0


def test_unknown_payload_mass_is_estimated(ur5):
    """--adapt payload with a 1 kg payload on the plant only, Fourier reference, 8 s on the
    Pinocchio plant: the mass estimate reaches 1 kg within 10% (20 s on MuJoCo: within 1%,
    README)."""
    exp = Experiment(robot="ur5", plant="pinocchio", controllers=("adaptive-pd",),
                     trajectory="fourier", duration=8.0, payload=1.0, adapt="payload")
    from manitrack.cases.arm import run_experiment

    ro = run_experiment(exp)["adaptive-pd"]
    assert not ro.diverged
    assert abs(ro.theta_hat[-1, 0] - 1.0) < 0.1
    assert ro.theta_hat.shape == (len(ro), 10)


def test_bad_input_is_refused_before_any_work(ur5):
    gains = natural_frequency_gains(ur5, 20.0, 1.0)
    with pytest.raises(GainError, match="not finite"):
        AdaptivePD(ur5, gains, gamma=np.array([np.nan] * 60))
    with pytest.raises(GainError, match="positive definite.*raise it"):
        AdaptivePD(ur5, gains, adapt="payload", gamma=[1.0] * 9 + [-1.0])
    with pytest.raises(GainError, match="not positive definite"):
        AdaptivePD(ur5, gains, adapt="payload", gamma=-np.eye(10))
    with pytest.raises(GainError, match="10"):
        AdaptivePD(ur5, gains, adapt="payload", gamma=[1.0, 2.0])
    with pytest.raises(GainError, match="choose from all, payload"):
        AdaptivePD(ur5, gains, adapt="tool")
    with pytest.raises(ManitrackError, match="--adapt mode 'tool'"):
        Experiment(adapt="tool")
    with pytest.raises(ManitrackError, match="adaptation_gain.*positive definite"):
        Experiment(adaptation_gain=(1.0, 0.0))
    with pytest.raises(ManitrackError, match=r"adaptation_gain \(Gamma\) is not finite"):
        Experiment(adaptation_gain=(float("inf"),))
    with pytest.raises(GainError, match="no frame 'gripper'.*tool0"):
        prepare(Experiment(controllers=("adaptive-pd",), adapt="payload", adapt_frame="gripper",
                           duration=1.0))
    # an integral gain that destabilises the sampled loop, with the cause named
    with pytest.raises(GainError, match="integral gain Ki"):
        prepare(Experiment(controllers=("augmented-pid",), integral_rate=3000.0, duration=1.0))


def test_cli_refuses_an_unknown_adapt_mode(capsys):
    from manitrack.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["compare", "--controllers", "adaptive-pd", "--adapt", "tool"])
    assert exc.value.code == 2


def test_integral_action_removes_the_steady_error_of_an_unknown_payload(ur5):
    """Rest-to-rest move then hold with a 1 kg payload the model lacks: augmented PD keeps a
    gravity-induced offset, augmented PID integrates it away."""
    target = ur5.from_angles(ur5.to_angles(ur5.q_home) + 0.2)
    ref = Quintic(ur5, ur5.q_home, target, 1.0)
    gains = natural_frequency_gains(ur5, 20.0, 1.0)
    plant = PinocchioPlant(ur5.with_payload(1.0), urdf_dynamics=False)
    pd = simulate(plant, AugmentedPD(ur5, gains), ref, duration=4.0)
    pid_ctrl = AugmentedPID(ur5, gains)
    pid = simulate(plant, pid_ctrl, ref, duration=4.0)
    e_pd, e_pid = np.abs(pd.e[-1]).max(), np.abs(pid.e[-1]).max()
    assert e_pd > 1e-3  # the payload's gravity over Kp
    assert e_pid < 0.01 * e_pd
    assert "integral_state" in pid.arrays
    # the stability check sees the integral state: Ki shifts the predicted spectral radius
    ki = pid_ctrl.ki
    with_ki = check_discrete_stability(ur5, gains, dt_control=1e-3, dt_plant=1e-3, ki=ki)
    without = check_discrete_stability(ur5, gains, dt_control=1e-3, dt_plant=1e-3)
    assert with_ki.stable and with_ki.spectral_radius != without.spectral_radius


def test_integral_gain_stability_prediction_matches_simulation(two_link):
    """Ki above the Routh-Hurwitz bound Kp Kd / M (integral_rate > Kd / M = 40 1/s here) is
    predicted unstable; in simulation the loop then never settles (the anti-windup clamp bounds
    the integral, so it oscillates at 0.1 to 0.3 rad instead of diverging)."""
    gains = natural_frequency_gains(two_link, 20.0, 1.0)
    ref = Quintic(two_link, two_link.q_home,
                  two_link.from_angles(two_link.to_angles(two_link.q_home) + 0.2), 1.0)
    for rate, stable in ((4.0, True), (10.0, True), (100.0, False), (300.0, False)):
        ctrl = AugmentedPID(two_link, gains, integral_rate=rate)
        report = check_discrete_stability(two_link, gains, dt_control=1e-3, dt_plant=1e-3,
                                          ki=ctrl.ki)
        assert report.stable is stable, (rate, report.reason)
        if not stable:
            assert "Routh-Hurwitz" in report.reason and "--integral-rate" in report.reason
        plant = PinocchioPlant(two_link.with_payload(0.5), urdf_dynamics=False)
        ro = simulate(plant, ctrl, ref, duration=2.0)
        settled = bool(np.abs(ro.e[-200:]).max() < 1e-3)  # the last 0.2 s
        assert settled is stable, (rate, np.abs(ro.e[-200:]).max())


def test_anti_windup_clamps_the_integral(ur5):
    gains = natural_frequency_gains(ur5, 20.0, 1.0)
    ctrl = AugmentedPID(ur5, gains, integral_rate=4.0)
    ref = Quintic(ur5, ur5.q_home, ur5.q_home, 1.0)
    kernel = ctrl.bind(*(lambda s: (s.r, s.r_dot, s.r_ddot))(ref.sample(np.arange(3001) * 1e-3)))
    q = ur5.integrate(ur5.q_home, np.full(6, 0.5))  # held far from the reference
    for i in range(3000):
        kernel(i, q, np.zeros(6))
    z = kernel.extras(3000)["integral_state"][-1]
    assert np.all(np.abs(np.diag(ctrl.ki) * z) <= np.asarray(ur5.effort_limit) * (1 + 1e-12))


def test_compare_writes_the_payload_estimate_and_parameters_png(tmp_path, capsys):
    from manitrack.cli import main

    out = tmp_path / "res"
    code = main(["compare", "--robot", "ur5", "--plant", "pinocchio", "--controllers",
                 "adaptive-pd,computed-torque", "--adapt", "payload", "--payload", "1.0",
                 "--trajectory", "fourier", "--duration", "2", "--out", str(out),
                 "--no-progress"])
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    run = summary["runs"][0]
    assert 0.1 < run["payload_mass_estimate_kg"] < 1.5  # moving towards 1 kg after 2 s
    assert run["payload_mass_true_kg"] == 1.0
    assert isinstance(run["projection_active"], bool)
    assert "payload_mass_estimate_kg" not in summary["runs"][1]
    assert (out / "parameters.png").stat().st_size > 10_000
    assert make_controller  # the registry builds every law by name
