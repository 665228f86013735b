"""Section 6.1 on a rigid body: connection, plants, Remark 10, convergence, large errors."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from test_properties import so3_pairs

from manitrack.controllers.attitude import AttitudeController, connection
from manitrack.errors import ConfigurationError, GainError
from manitrack.geometry import so3
from manitrack.metrics import compute_metrics
from manitrack.plants.rigid_body import MujocoRigidBody, NumpyRigidBody
from manitrack.simulate import simulate
from manitrack.trajectories.attitude import attitude_reference

J = np.array([[2.0, 0.3, -0.1], [0.3, 1.5, 0.2], [-0.1, 0.2, 1.0]])  # [kg m^2], full tensor
REF = attitude_reference("tumble")


def _run(ctrl, plant, ref, q0, v0, duration):
    """The one runner, with the control period equal to the plant step."""
    return simulate(plant, ctrl, ref, duration=duration, dt_control=plant.dt, q0=q0, v0=v0)
K = 4.0  # linearised stiffness [N m/rad]: every error function is phi ~ 1/2 K theta^2 at I
KD = 3.0  # [N m s/rad]


def _pairs():
    return [pytest.param(e, t, id=f"{e.describe()}-{t.name}") for e, t in so3_pairs()]


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


# ------------------------------------------------------------------ the connection


def test_connection_reproduces_euler_equations():
    rng = np.random.default_rng(1)
    for _ in range(5):
        w, tau = rng.normal(size=3), rng.normal(size=3)
        euler = np.linalg.solve(J, tau - np.cross(w, J @ w))
        # omega_dot + nabla_omega omega = I^-1 torque
        geo = np.linalg.solve(J, tau) - connection(J, w, w)
        assert np.allclose(euler, geo, atol=1e-13)


def test_connection_is_torsion_free_and_metric():
    rng = np.random.default_rng(2)
    for _ in range(5):
        a, b, c = rng.normal(size=(3, 3))
        assert np.allclose(connection(J, a, b) - connection(J, b, a),
                           np.cross(a, b), atol=1e-13)
        # left-invariant fields have constant <<b, c>>_I, so the derivative along a vanishes
        lhs = connection(J, a, b) @ J @ c + b @ J @ connection(J, a, c)
        assert abs(lhs) < 1e-12


def test_tau_R_feedforward_forms_agree():
    rng = np.random.default_rng(3)
    c = AttitudeController(so3.TraceError(2.0), so3.TauR(), KD, J)
    for _ in range(3):
        q = so3.exp(rng.normal(size=3))
        ref = REF.sample(rng.uniform(0, 5))
        w = rng.normal(size=3)
        # the first tau_R expression of Section 6.1, with the bracket [Ad_{e^T} omega_r, omega]
        eT = q.T @ ref.r
        wr = eT @ ref.r_dot
        paper = J @ (eT @ ref.r_ddot + np.cross(wr, w) + connection(J, w, wr))
        assert np.allclose(c.feedforward(q, w, *ref), paper, atol=1e-12)


def test_reference_derivatives_are_analytic_and_right():
    for t in [0.0, 0.7, 3.1]:
        h = 1e-6
        s, sp, sm = REF.sample(t), REF.sample(t + h), REF.sample(t - h)
        omega_fd = so3.vee(s.r.T @ (sp.r - sm.r) / (2 * h))
        # central differences of r and omega: O(h^2) ~ 1e-12 plus rounding eps/h ~ 1e-10
        assert np.allclose(omega_fd, s.r_dot, atol=1e-8)
        assert np.allclose((sp.r_dot - sm.r_dot) / (2 * h), s.r_ddot, atol=1e-8)


# ------------------------------------------------------------------ plants


def _scipy_free_body(R0, w0, tau, T):
    def f(t, y):
        R, w = y[:9].reshape(3, 3), y[9:]
        return np.concatenate([(R @ so3.hat(w)).ravel(),
                               np.linalg.solve(J, tau - np.cross(w, J @ w))])

    sol = solve_ivp(f, [0, T], np.concatenate([R0.ravel(), w0]), rtol=1e-12, atol=1e-12)
    return sol.y[:9, -1].reshape(3, 3), sol.y[9:, -1]


def test_numpy_and_mujoco_rigid_bodies_agree_with_each_other_and_with_scipy():
    R0, w0, tau = so3.exp([0.3, -1.0, 2.0]), np.array([1.0, -2.0, 0.5]), np.array([0.3, 0.5, -0.2])
    R_ref, w_ref = _scipy_free_body(R0, w0, tau, 2.0)
    final = {}
    for P in (NumpyRigidBody, MujocoRigidBody):
        p = P(J, 1e-2)
        p.reset(R0, w0)
        for _ in range(200):
            s = p.step(tau)
        final[P.__name__] = s
        # both are 4th order (RKMK4 and MuJoCo's RK4): at dt = 10 ms over 2 s the global
        # error is measured at 2e-10; 1e-8 leaves margin but fails on a 2nd-order slip
        assert so3.angle(s.q.T @ R_ref) < 1e-8 and np.abs(s.v - w_ref).max() < 1e-8
        assert np.allclose(s.q.T @ s.q, np.eye(3), atol=1e-12)
    a, b = final.values()
    assert so3.angle(a.q.T @ b.q) < 1e-8


def test_plants_agree_in_closed_loop():
    ctrl = AttitudeController(so3.TraceError(np.diag([1.5, 2.0, 2.5])), so3.TauR(), KD, J)
    s0 = REF.sample(0.0)
    q0 = s0.r @ so3.exp(np.radians(120) * _unit([1, 2, -1]))
    runs = [_run(ctrl, P(J, 5e-3), REF, q0, s0.r_dot, 3.0)
            for P in (NumpyRigidBody, MujocoRigidBody)]
    # same zero-order hold, same 4th-order accuracy: the two logs differ by integration error
    # only (measured 1e-12); the closed loop is contracting, so it does not amplify it
    assert np.abs(runs[0].q - runs[1].q).max() < 1e-8
    assert np.abs(runs[0].v - runs[1].v).max() < 1e-8


# ------------------------------------------------------------------ Remark 10: exact tracking


def _continuous_closed_loop(ctrl, q0, w0, T):
    """The closed loop with the controller inside the ODE (no zero-order hold)."""
    def f(t, y):
        R, w = y[:9].reshape(3, 3), y[9:]
        tau = ctrl(t, R, w, REF.sample(t))
        return np.concatenate([(R @ so3.hat(w)).ravel(),
                               np.linalg.solve(J, tau - np.cross(w, J @ w))])

    ts = np.linspace(0, T, 21)
    sol = solve_ivp(f, [0, T], np.concatenate([q0.ravel(), w0]), t_eval=ts, rtol=1e-10,
                    atol=1e-10)
    return [so3.angle(REF.sample(t).r.T @ sol.y[:9, i].reshape(3, 3)) for i, t in enumerate(ts)]


@pytest.mark.parametrize("err,tau", _pairs())
def test_remark10_exact_tracking_from_zero_error(err, tau):
    ctrl = AttitudeController(err, tau, KD, J)
    s0 = REF.sample(0.0)
    errs = _continuous_closed_loop(ctrl, s0.r, s0.r_dot, 2.0)
    # rtol 1e-10 integration: a wrong sign anywhere in f_FF gives errors of order 1e-1
    assert max(errs) < 1e-7
    # without the feedforward the same start drifts away: the test can fail
    ctrl_pd = AttitudeController(err, tau, KD, J, feedforward=False)
    assert max(_continuous_closed_loop(ctrl_pd, s0.r, s0.r_dot, 2.0)) > 1e-2


# ------------------------------------------------------------------ convergence


@pytest.mark.parametrize("err,tau", _pairs())
def test_exponential_convergence_with_a_positive_rate(err, tau):
    ctrl = AttitudeController(err, tau, KD, J)
    s0 = REF.sample(0.0)
    q0 = s0.r @ so3.exp(np.radians(35) * _unit([1.0, -0.5, 0.3]))
    w0 = tau.apply(q0, s0.r, s0.r_dot) + np.array([0.2, -0.1, 0.1])
    ro = _run(ctrl, NumpyRigidBody(J, 1e-2), REF, q0, w0, 8.0)
    assert not ro.diverged
    rate = compute_metrics(ro)["exp_rate_per_s"]
    # with K = 4 N m/rad, Kd = 3 N m s/rad and |I| ~ 2 kg m^2 the slowest linearised mode
    # decays at about 0.5 /s; 0.2 /s only rules out stalling or divergence
    assert rate is not None and rate > 0.2
    assert ro.error[-1] < 0.05 * ro.error[0]
    # Appendix B: W_total is non-increasing for the exact model; the zero-order hold at 10 ms
    # adds O(dt^2) per step, measured below 1e-6
    assert np.diff(ro.W_total).max() < 1e-5


@pytest.mark.parametrize("err", [so3.TraceError(K / 2), so3.ScaledAngleError(np.sqrt(K)),
                                 so3.ScaledAngleError(2 * np.sqrt(K), "gibbs")],
                         ids=lambda e: e.describe())
@pytest.mark.parametrize("tau", [so3.TauL(), so3.TauR()], ids=lambda t: t.name)
def test_170_degrees_about_a_random_axis_converges_where_theory_says(err, tau):
    rng = np.random.default_rng(170)
    ctrl = AttitudeController(err, tau, KD, J)
    s0 = REF.sample(0.0)
    q0 = s0.r @ so3.exp(np.radians(170) * _unit(rng.normal(size=3)))
    w0 = tau.apply(q0, s0.r, s0.r_dot)
    cert = ctrl.check_initial(q0, w0, s0.r, s0.r_dot)
    assert cert.satisfied  # W_total(0) = phi(170 deg) < phi at the boundary of the domain
    # Gibbs: k k' grows like 1/(pi - theta)^3, about 1.1e4 N m at 170 deg, a stiff loop
    # (about 500 rad/s) that the sampled controller only follows with dt = 2 ms (see below)
    dt, T = (2e-3, 8.0) if err.describe().startswith("gibbs") else (1e-2, 12.0)
    ro = _run(ctrl, NumpyRigidBody(J, dt), REF, q0, w0, T)
    assert not ro.diverged and np.all(np.isfinite(ro.torque))
    assert ro.error.max() < np.pi  # never crosses the rotation by pi
    assert ro.error[-1] < 1e-2


def test_gibbs_at_170_degrees_with_a_coarse_step_is_reported_as_diverged():
    """The continuous-time guarantee does not survive a 5 ms zero-order hold at 170 deg: the run
    stops, says why, and keeps its partial log."""
    ctrl = AttitudeController(so3.ScaledAngleError(2 * np.sqrt(K), "gibbs"), so3.TauR(), KD, J)
    s0 = REF.sample(0.0)
    q0 = s0.r @ so3.exp(np.radians(170) * _unit([0.3, -0.2, 1.0]))
    w0 = so3.TauR().apply(q0, s0.r, s0.r_dot)
    assert ctrl.check_initial(q0, w0, s0.r, s0.r_dot).satisfied
    ro = _run(ctrl, NumpyRigidBody(J, 5e-3), REF, q0, w0, 5.0)
    assert ro.diverged and "exceeds speed_bound" in ro.meta["reason"]
    assert 1 < len(ro) < 1000 and np.all(np.isfinite(ro.v))


def test_quaternion_scalings_refuse_170_degrees_and_converge_inside_their_domain():
    s0 = REF.sample(0.0)
    axis = _unit([0.2, 1.0, -0.4])
    for name, kp, bad, good in [("quaternion", np.sqrt(K), 170, 80),
                                ("vector_quaternion", 0.5 * np.sqrt(K), 60, 40)]:
        ctrl = AttitudeController(so3.ScaledAngleError(kp, name), so3.TauR(), KD, J)
        with pytest.raises(ConfigurationError, match="outside the domain"):
            _run(ctrl, NumpyRigidBody(J, 1e-2), REF,
                              s0.r @ so3.exp(np.radians(bad) * axis), s0.r_dot, 1.0)
        q0 = s0.r @ so3.exp(np.radians(good) * axis)
        w0 = so3.TauR().apply(q0, s0.r, s0.r_dot)
        assert ctrl.check_initial(q0, w0, s0.r, s0.r_dot).satisfied
        ro = _run(ctrl, NumpyRigidBody(J, 1e-2), REF, q0, w0, 10.0)
        assert ro.error.max() < ctrl.error_function.max_angle
        assert ro.error[-1] < 2e-2


def test_no_nan_starting_at_a_rotation_by_pi():
    s0 = REF.sample(0.0)
    ctrl = AttitudeController(so3.TraceError(np.diag([1.5, 2.0, 2.5])), so3.TauR(), KD, J)
    q0 = s0.r @ so3.exp(np.pi * _unit([1, 1, 0]))  # exactly pi: not a critical point here
    ro = _run(ctrl, NumpyRigidBody(J, 1e-2), REF, q0, s0.r_dot, 12.0)
    assert np.all(np.isfinite(ro.torque)) and not ro.diverged
    assert ro.error[-1] < 1e-2


def test_tau_L_with_a_matrix_gain_is_rejected_with_the_reason():
    with pytest.raises(GainError, match=r"\(A6\)"):
        AttitudeController(so3.TraceError(np.diag([1.0, 2.0, 3.0])), so3.TauL(), KD, J)
    with pytest.raises(GainError, match="positive definite"):
        AttitudeController(so3.TraceError(1.0), so3.TauR(), -1.0, J)
