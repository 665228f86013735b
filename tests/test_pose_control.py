"""Theorem 4.1 on SE(3): the inertia connection, the plants, Lemma 1, Remark 10, Appendix B."""

import itertools
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp

from manitrack.controllers.attitude import connection
from manitrack.controllers.pose import PoseController
from manitrack.errors import ConfigurationError, GainError
from manitrack.geometry import se3, so3
from manitrack.plants.free_body import MujocoFreeBody, NumpyFreeBody, spatial_inertia
from manitrack.plants.rigid_body import NumpyRigidBody
from manitrack.simulate import simulate
from manitrack.trajectories.pose import pose_reference

J = np.array([[2.0, 0.3, -0.1], [0.3, 1.5, 0.2], [-0.1, 0.2, 1.0]])  # [kg m^2] about the com
INERTIA = spatial_inertia(3.0, J, com=[0.05, -0.02, 0.1])  # [kg], offset com [m]
M6 = INERTIA.matrix()
REF = pose_reference("tumble")
KD = [6.0, 3.0]  # [N s/m, N m s/rad]


def _compatible_pairs():
    errs = [se3.TraceError(2.0, 4.0), se3.TraceError(np.diag([1.5, 2.0, 2.5]), 4.0),
            se3.TraceError(2.0, np.diag([3.0, 4.0, 5.0])), se3.LogError([4.0, 4.0])]
    out = []
    for e in errs:
        for T in se3.TRANSPORTS.values():
            t = T()
            if se3.compatibility(e, t) is None:
                out.append(pytest.param(e, t, id=f"{e.describe()}-{t.name}"))
    return out


def _grid(duration, dt):
    t = np.arange(int(round(duration / dt)) + 1) * dt
    return t, REF.sample(t)


def _run(ctrl, plant, duration, q0=None, v0=None):
    """The one runner, control period = plant step."""
    return simulate(plant, ctrl, REF, duration=duration, dt_control=plant.dt, q0=q0, v0=v0)


def _start(ref, rot_deg=120.0, pos_m=0.5, seed=0):
    rng = np.random.default_rng(seed)
    a, d = rng.normal(size=3), rng.normal(size=3)
    e0 = se3.pose(so3.exp(np.radians(rot_deg) * a / np.linalg.norm(a)),
                  pos_m * d / np.linalg.norm(d))
    return ref.r[0] @ e0


# ------------------------------------------------------------------ the connection


def test_connection_reproduces_euler_newton_and_pinocchio_rnea():
    model = pin.Model()
    jid = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "free")
    model.appendBodyToJoint(jid, INERTIA, pin.SE3.Identity())
    model.gravity = pin.Motion.Zero()  # the plants have gravity off
    data = model.createData()
    rng = np.random.default_rng(1)
    for _ in range(5):
        xi, f = rng.normal(size=6), rng.normal(size=6)
        # xi_dot + nabla_xi xi = I^-1 f
        acc = np.linalg.solve(M6, f) - connection(M6, xi, xi, se3.ad)
        # Pinocchio's free-flyer velocity is the body twist, linear first: RNEA gives f back
        tau = pin.rnea(model, data, pin.neutral(model), xi, acc)
        assert np.allclose(tau, f, atol=1e-12)
        assert np.allclose(M6 @ acc + INERTIA.vxiv(pin.Motion(xi)).vector, f, atol=1e-12)


def test_connection_is_torsion_free_and_metric():
    rng = np.random.default_rng(2)
    for _ in range(5):
        a, b, c = rng.normal(size=(3, 6))
        assert np.allclose(connection(M6, a, b, se3.ad) - connection(M6, b, a, se3.ad),
                           se3.ad(a) @ b, atol=1e-12)
        # left-invariant fields have constant <<b, c>>_I, so the derivative along a vanishes
        lhs = connection(M6, a, b, se3.ad) @ M6 @ c + b @ M6 @ connection(M6, a, c, se3.ad)
        assert abs(lhs) < 1e-12


def test_kernel_matches_the_sample_form():
    rng = np.random.default_rng(3)
    t, ref = _grid(1.0, 0.1)
    B = rng.normal(size=(6, 6))
    coupled = (se3.LogError(B @ B.T + 6.0 * np.eye(6)), se3.TauR())  # K not diagonal
    diagonal = (se3.LogError([3.0, 5.0]), se3.TauR())  # K diagonal, not a scalar (not folded)
    pairs = [p.values for p in _compatible_pairs()] + [coupled, diagonal]
    for (e, tr), ff in itertools.product(pairs, (True, False)):
        c = PoseController(e, tr, KD, INERTIA, feedforward=ff)
        k = c.bind(ref.r, ref.r_dot, ref.r_ddot)
        x, law = getattr(k, "state_law", (None, None))
        for i in (0, 4, 9):
            q = ref.r[i] @ se3.exp(rng.normal(size=6))
            xi = rng.normal(size=6)
            want = c.torque(q, xi, ref.r[i], ref.r_dot[i], ref.r_ddot[i])
            assert np.allclose(k(i, q, xi), want, atol=1e-10)  # rounding: wrenches ~10 N
            if law is not None:  # the runner's path: q and v written into the kernel's buffer
                x[:16], x[16:22] = q.ravel(), xi
                assert np.allclose(law(i, x[:16].reshape(4, 4), x[16:22]), want, atol=1e-10)


# ------------------------------------------------------------------ the plants


@pytest.mark.parametrize("com", [(0.0, 0.0, 0.0), (0.05, -0.02, 0.1)])
def test_numpy_and_mujoco_free_bodies_agree(com):
    I6 = spatial_inertia(3.0, J, com)
    q0 = se3.exp([0.1, 0.2, 0.3, 0.5, -0.4, 0.3])
    v0 = np.array([0.3, -0.2, 0.1, 1.0, -0.5, 0.8])
    rng = np.random.default_rng(4)
    a, b = NumpyFreeBody(I6, 1e-3), MujocoFreeBody(I6, 1e-3)
    sa, sb = a.reset(q0, v0), b.reset(q0, v0)
    assert np.allclose(sa.q, sb.q, atol=1e-15) and np.allclose(sa.v, sb.v, atol=1e-14)
    for k in range(1500):
        f = np.sin(0.01 * k + np.arange(6)) + 0.1 * rng.normal(size=6)
        sa, sb = a.step(f), b.step(f)
    # both are 4th-order RK with the force held in the world frame over a step, both at the
    # centre of mass (MuJoCo's free joint too): 1e-14 measured at 1 ms over 1.5 s, a bound of
    # 1e-12 for rounding across platforms (a body-frame hold would differ by O(dt), the coupled
    # SE(3) RKMK4 at the body origin differed by 7e-13)
    assert np.abs(sa.q - sb.q).max() < 1e-12
    assert np.abs(sa.v - sb.v).max() < 1e-12
    assert sa.t == pytest.approx(sb.t)


def _euler_newton_step(T, xi, f, h, inertia):
    """One step of T_dot = T hat(xi), I xi_dot = f_body + ad_xi^T I xi with the force held in
    the world frame (the plants' hold), by scipy's DOP853 at 1e-13: an independent reference."""
    M = inertia.matrix()
    f_world = T[:3, :3] @ f[:3]

    def rhs(t, y):
        R, x = y[:9].reshape(3, 3), y[12:]
        fb = np.concatenate([R.T @ f_world, f[3:]])
        return np.concatenate([(R @ pin.skew(x[3:])).ravel(), R @ x[:3],
                               np.linalg.solve(M, fb + pin.Motion(x).action.T @ (M @ x))])

    y = solve_ivp(rhs, (0.0, h), np.concatenate([T[:3, :3].ravel(), T[:3, 3], xi]),
                  method="DOP853", rtol=1e-13, atol=1e-13).y[:, -1]
    return se3.pose(y[:9].reshape(3, 3), y[9:12]), y[12:]


@pytest.mark.parametrize("com", [(0.0, 0.0, 0.0), (0.05, -0.02, 0.1)])
def test_numpy_free_body_is_fourth_order_against_an_independent_integrator(com):
    I6 = spatial_inertia(3.0, J, com)
    T = se3.exp([0.1, 0.2, 0.3, 0.5, -0.4, 0.3])
    xi = np.array([0.3, -0.2, 0.1, 1.0, -0.5, 0.8])
    p = NumpyFreeBody(I6, 1e-2)
    s = p.reset(T, xi)
    rng = np.random.default_rng(5)
    for k in range(50):
        f = np.sin(0.05 * k + np.arange(6)) + 0.1 * rng.normal(size=6)
        s = p.step(f)
        T, xi = _euler_newton_step(T, xi, f, 1e-2, I6)
    # RKMK4's global error at h = 10 ms over 0.5 s: 5e-11 measured (1e-12 at 5 ms, 7e-10 at
    # 20 ms: order 4); 1e-9 leaves a factor 25, and a first-order slip would be ~1e-4
    assert np.abs(s.q - T).max() < 1e-9 and np.abs(s.v - xi).max() < 1e-9


def test_free_body_step_turns_as_the_rigid_body_and_moves_its_com_exactly():
    # centred: the rotation is the rigid body's RKMK4 under the same torque (to rounding)
    a, b = NumpyFreeBody(spatial_inertia(3.0, J), 1e-3), NumpyRigidBody(J, 1e-3)
    q0 = se3.exp([0.1, 0.2, 0.3, 0.5, -0.4, 0.3])
    v0 = np.array([0.3, -0.2, 0.1, 1.0, -0.5, 0.8])
    sa, sb = a.reset(q0, v0), b.reset(q0[:3, :3], v0[3:])
    rng = np.random.default_rng(6)
    for _ in range(500):
        f = rng.normal(size=6)
        sa, sb = a.step(f), b.step(f[3:])
    assert np.abs(sa.q[:3, :3] - sb.q).max() < 1e-13 and np.abs(sa.v[3:] - sb.v).max() < 1e-13
    # offset com, spinning, under a torque and a constant world force: the com follows
    # p_c0 + v_c0 t + f t^2 / 2m exactly (rounding only, 100 steps), whatever the rotation does
    c = np.array([0.05, -0.02, 0.1])
    p = NumpyFreeBody(spatial_inertia(3.0, J, c), 1e-2)
    s = p.reset(q0, v0)
    R0, f_world = q0[:3, :3], np.array([1.0, -2.0, 0.5])
    pc0 = q0[:3, 3] + R0 @ c
    vc0 = R0 @ (v0[:3] + np.cross(v0[3:], c))
    for _ in range(100):
        s = p.step(np.concatenate([s.q[:3, :3].T @ f_world, [0.3, -0.1, 0.2]]))
    t = 1.0
    assert np.abs(s.q[:3, 3] + s.q[:3, :3] @ c - (pc0 + vc0 * t + f_world * t**2 / 6.0)).max() \
        < 1e-12
    assert np.abs(s.v[3:]).max() > 0.5  # it did spin


def test_numpy_free_body_conserves_energy_and_momentum():
    p = NumpyFreeBody(INERTIA, 1e-3)
    q0 = se3.exp([0.1, 0.2, 0.3, 0.5, -0.4, 0.3])
    v0 = np.array([0.3, -0.2, 0.1, 1.0, -0.5, 0.8])
    st = p.reset(q0, v0)
    E0 = 0.5 * v0 @ M6 @ v0
    # spatial momentum in the world frame: Ad*_{q^-1} I xi is conserved without wrench
    h0 = pin.SE3(q0).dualAction @ (M6 @ v0)
    for _ in range(2000):
        st = p.step(np.zeros(6))
    assert 0.5 * st.v @ M6 @ st.v == pytest.approx(E0, rel=1e-12)
    assert np.allclose(pin.SE3(st.q).dualAction @ (M6 @ st.v), h0, atol=1e-10)
    assert np.allclose(st.q[:3, :3].T @ st.q[:3, :3], np.eye(3), atol=1e-13)


def test_plants_refuse_bad_input():
    p = NumpyFreeBody(INERTIA, 1e-3)
    with pytest.raises(ConfigurationError, match="4x4"):
        p.reset(np.eye(3))
    with pytest.raises(ConfigurationError, match="6-vector"):
        p.reset(np.eye(4), np.zeros(3))
    p.reset(np.eye(4))
    with pytest.raises(ConfigurationError, match="not finite"):
        p.step(np.array([np.nan, 0, 0, 0, 0, 0]))
    with pytest.raises(ConfigurationError, match="triangle"):
        spatial_inertia(1.0, [1.0, 1.0, 3.0])
    with pytest.raises(ConfigurationError, match="mass"):
        spatial_inertia(0.0, J)


# ------------------------------------------------------------------ Lemma 1, Remark 10, App. B


def test_lemma1_fails_for_a_refused_pair():
    """The identity is what compatibility buys: trace + tau_L breaks it (so it is refused)."""
    err, tr = se3.TraceError(2.0, 4.0), se3.TauL()
    rng = np.random.default_rng(6)
    r, xi_r = REF.sample(0.4).r, REF.sample(0.4).r_dot
    q = r @ se3.exp(rng.normal(size=6))
    # d/dt phi with q frozen and r moving, against -<<grad, A xi_r>>
    h = 1e-6
    lhs = (err.value(q, REF.sample(0.4 + h).r) - err.value(q, REF.sample(0.4 - h).r)) / (2 * h)
    rhs = -err.gradient(q, r) @ (tr.matrix(q, r) @ xi_r)
    assert abs(lhs - rhs) > 1e-2
    with pytest.raises(GainError, match="tau_L is not compatible.*--transport"):
        PoseController(err, tr, KD, INERTIA)


def _continuous_closed_loop(ctrl, q0, xi0, T):
    """The closed loop with the law inside the ODE (no zero-order hold): max rotation [rad] and
    position [m] errors over [0, T]."""
    def f(t, y):
        q, xi = y[:16].reshape(4, 4), y[16:]
        s = REF.sample(t)
        w = ctrl.torque(q, xi, s.r, s.r_dot, s.r_ddot)
        hat = np.zeros((4, 4))
        hat[:3, :3], hat[:3, 3] = so3.hat(xi[3:]), xi[:3]
        return np.concatenate([(q @ hat).ravel(),
                               np.linalg.solve(M6, w + se3.ad(xi).T @ (M6 @ xi))])

    ts = np.linspace(0, T, 21)
    sol = solve_ivp(f, [0, T], np.concatenate([q0.ravel(), xi0]), t_eval=ts, rtol=1e-10,
                    atol=1e-10)
    Q = sol.y[:16].T.reshape(-1, 4, 4)
    R = REF.sample(ts).r
    return (max(se3.rotation_error(q, r) for q, r in zip(Q, R, strict=True)),
            max(se3.position_error(q, r) for q, r in zip(Q, R, strict=True)))


@pytest.mark.parametrize("err,tr", _compatible_pairs())
def test_exact_tracking_from_zero_error(err, tr):
    """Remark 10: from q(0) = r(0), xi(0) = xi_r(0) the feedforward alone keeps zero error."""
    s0 = REF.sample(0.0)
    rot, pos = _continuous_closed_loop(PoseController(err, tr, KD, INERTIA), s0.r, s0.r_dot,
                                       2.0)
    # rtol 1e-10 integration: a wrong term anywhere in f_FF gives errors of order 1e-2 or more
    assert rot < 1e-7 and pos < 1e-7
    rot0, pos0 = _continuous_closed_loop(
        PoseController(err, tr, KD, INERTIA, feedforward=False), s0.r, s0.r_dot, 2.0)
    assert max(rot0, pos0) > 1e-2  # without the feedforward the same start drifts visibly


@pytest.mark.parametrize("err,tr", _compatible_pairs())
def test_W_total_decreases_as_appendix_B_says(err, tr):
    """dW_total/dt = -edot^T Kd edot along the closed loop (Appendix B)."""
    dt = 1e-3
    ctrl = PoseController(err, tr, KD, INERTIA)
    _, ref = _grid(0.0, dt)
    q0 = _start(ref, 60.0, 0.3)
    v0 = tr.apply(q0, ref.r[0], ref.r_dot[0]) + [0.2, -0.1, 0.1, 0.3, 0.2, -0.2]  # edot(0) != 0
    ro = _run(ctrl, NumpyFreeBody(INERTIA, dt), 2.0, q0=q0, v0=v0)
    assert not ro.diverged
    W = ro.W_total
    # the runner's vectorised W_total is the controller's, sample by sample
    for i in (0, 700, 2000):
        assert W[i] == pytest.approx(ctrl.lyapunov(ro.q[i], ro.v[i], ro.r[i], ro.r_dot[i]),
                                     rel=1e-10)
    P = np.einsum("ni,ij,nj->n", ro.edot, ctrl.Kd, ro.edot)
    # non-increasing, up to the zero-order hold's O(dt^2) per step where edot passes through 0
    assert np.all(np.diff(W) < 1e-8)
    dW = (W[2:] - W[:-2]) / (2 * dt)
    # central differences of W on a 1 ms grid with a zero-order-hold wrench: the ZOH makes the
    # applied law lag by up to one step, an O(dt) relative error; 2% of the dissipation + 1e-6
    assert np.allclose(dW, -P[1:-1], atol=1e-6 + 0.02 * np.abs(P).max())
    assert W[-1] < 0.5 * W[0]


@pytest.mark.parametrize("err,tr", _compatible_pairs())
def test_converges_from_120_deg_and_half_a_metre(err, tr):
    dt = 5e-3
    _, ref = _grid(0.0, dt)
    # twice the stiffness of _compatible_pairs (8 N/m, 8 N m/rad linearised) and Kd = (10, 5):
    # every mode decays at 1.25/s or faster, 0.5 m e^-12.5 is far below 1e-3
    err = type(err)(**{k: 2 * np.asarray(v) for k, v in vars(err).items()})
    ctrl = PoseController(err, tr, [10.0, 5.0], INERTIA)
    ro = _run(ctrl, NumpyFreeBody(INERTIA, dt), 10.0, q0=_start(ref))
    assert se3.rotation_error(ro.q[-1], ro.r[-1]) < 1e-3
    assert se3.position_error(ro.q[-1], ro.r[-1]) < 1e-3
    assert ro.meta["initial_rotation_error_deg"] == pytest.approx(120.0)
    assert ro.meta["initial_position_error_m"] == pytest.approx(0.5)


def test_realism_options_and_space_checks_on_SE3():
    """Noise enters through SE3.integrate (q exp(noise)), saturation clips at the plant's
    effort limits, and an SO(3) law on the free body is refused before any step."""
    from manitrack.controllers.attitude import AttitudeController
    from manitrack.simulate import Realism

    ctrl = PoseController(se3.LogError(4.0), se3.TauR(), KD, INERTIA)
    _, ref = _grid(0.0, 1e-2)
    plant = MujocoFreeBody(INERTIA, 1e-2, effort_limit=[1.0, 1.0, 1.0, 0.5, 0.5, 0.5])
    ro = simulate(plant, ctrl, REF, duration=1.0, dt_control=1e-2, q0=_start(ref),
                  realism=Realism(noise_q=1e-3, noise_qdot=1e-3, saturate=True),
                  rng=np.random.default_rng(0))
    assert not ro.diverged
    assert np.abs(ro.torque[:, :3]).max() <= 1.0 and np.abs(ro.torque[:, 3:]).max() <= 0.5
    assert np.isclose(np.abs(ro.torque[:, 3:]).max(), 0.5)  # the 120 deg start saturates
    with pytest.raises(ConfigurationError, match="SO\\(3\\).*SE\\(3\\)"):
        simulate(plant, AttitudeController(so3.TraceError(2.0), so3.TauR(), 3.0, J), REF,
                 duration=0.1, dt_control=1e-2)


def test_controller_refuses_bad_input():
    with pytest.raises(GainError, match="positive definite.*A4"):
        PoseController(se3.TraceError(2.0, 4.0), se3.TauRxId(), [1.0, -1.0], INERTIA)
    with pytest.raises(GainError, match="matrix Kp_rot.*RxId"):
        PoseController(se3.TraceError(np.diag([1.0, 2.0, 3.0]), 4.0), se3.TauLxId(), KD,
                       INERTIA)
    with pytest.raises(GainError, match="scalar position gain"):
        PoseController(se3.TraceError(2.0, np.diag([1.0, 2.0, 3.0])), se3.TauR(), KD, INERTIA)
    with pytest.raises(GainError, match="--transport R"):
        PoseController(se3.LogError(np.diag([1.0, 2.0, 3.0, 4.0, 4.0, 4.0])), se3.TauLxId(),
                       KD, INERTIA)
    with pytest.raises(ConfigurationError, match="pin.Inertia"):
        PoseController(se3.TraceError(2.0, 4.0), se3.TauRxId(), KD, M6)
    c = PoseController(se3.LogError(4.0), se3.TauR(), KD, INERTIA)
    with pytest.raises(ConfigurationError, match="outside the domain"):
        c.check_initial(se3.exp([0, 0, 0, np.pi, 0, 0]), np.zeros(6), np.eye(4), np.zeros(6))
    # a reference of the wrong shape is refused by the runner, before the law binds it
    bad = SimpleNamespace(r=np.zeros((11, 3, 3)), r_dot=np.zeros((11, 6)), r_ddot=np.zeros((11, 6)))
    with pytest.raises(ConfigurationError, match="shapes"):
        simulate(NumpyFreeBody(INERTIA, 1e-2), c, bad, duration=0.1, dt_control=1e-2)
