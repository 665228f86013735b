r"""One property suite, written once against the spaces' common interface, run over every case.

Each :class:`Case` is a configuration space (:class:`~manitrack.geometry.base.ConfigurationSpace`)
with an error function phi and a compatible transport map tau: R^n joint space (revolute joints,
and continuous ones where e = pinocchio.difference(r, q)), SO(3) with every error function and
both tau_L and tau_R, S^2, and SE(3) with every accepted pair. Every check below uses only
``space.integrate``, ``space.difference_batch``, ``phi.value / gradient / values`` and
``tau.apply / velocity_error / velocity_error_batch``, and the natural metric of every space's
tangent representation is the dot product (joint velocities, body coordinates, vectors of R^3):

* grad phi against finite differences (five-point stencil) of phi along integrate(q, s xi);
* phi(q, q) = 0, phi > 0 elsewhere, phi symmetric; ``values`` (the runner's vectorised phi) and
  ``velocity_error_batch`` agree with the one-sample forms;
* (A5) <<tau X, tau Y>>_q = <<X, Y>>_r and (A6) tau grad phi(r, q) = -grad phi(q, r) (for the
  isometries), and (A5.A6) <<grad phi(q, r), tau X>> = -<<grad phi(r, q), X>> (every accepted
  pair: what Lemma 1 uses; SE(3)'s tau_R breaks (A5) but keeps it, :mod:`manitrack.geometry.se3`);
* Lemma 1: d/dt phi(q(t), r(t)) = <<grad phi, edot>>, edot = qdot - tau r_dot;
* Appendix B: W_total is non-increasing along a closed loop with the exact model (a short loop on
  each space's cheap plant);
* Remark 10: from zero error the sampled loop's error floor is O(dt): halving dt halves it;
* the adaptive law's Slotine-Li function V, with the plant's true inertia, is non-increasing and
  V' <= -edot^T K_D edot - e^T Kp K_D^-1 Kp e (up to the zero-order hold).

Configurations are drawn by hypothesis (derandomised: the same draws on every run, profile in
``conftest.py``) as (q, r) pairs at a distance d, with explicit examples at the hard places:
the identity (d = 0, 3e-9 and 3e-4 rad), 1e-4 and 1e-3 of the domain inside its boundary (a
rotation by pi, the antipode of S^2, pi/2 and pi/4 for the quaternion scalings) and, on
continuous joints, a reference angle next to the +-pi wrap of Pinocchio's (cos, sin) pair.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from manitrack.controllers import CONTROLLERS, make_controller
from manitrack.controllers.adaptive import AdaptivePD
from manitrack.controllers.attitude import AttitudeController
from manitrack.controllers.gains import natural_frequency_gains
from manitrack.controllers.pointing import PointingController
from manitrack.controllers.pose import PoseController
from manitrack.geometry import s2, se3, so3
from manitrack.geometry.euclidean import IdentityTransport, JointSpace, JointSpaceError
from manitrack.model import load_robot
from manitrack.plants.free_body import NumpyFreeBody, spatial_inertia
from manitrack.plants.pinocchio_plant import PinocchioPlant
from manitrack.plants.rigid_body import NumpyRigidBody
from manitrack.plants.sphere import NumpySphere
from manitrack.simulate import simulate
from manitrack.trajectories import FourierSeries, make_reference
from manitrack.trajectories.attitude import attitude_reference
from manitrack.trajectories.pose import pose_reference
from manitrack.trajectories.sphere import sphere_reference

J = np.array([[2.0, 0.3, -0.1], [0.3, 1.5, 0.2], [-0.1, 0.2, 1.0]])  # [kg m^2], full tensor
INERTIA = spatial_inertia(3.0, J, com=[0.05, -0.02, 0.1])  # [kg], offset com [m]
K = 4.0  # linearised stiffness of the SO(3) error functions [N m/rad]: phi ~ 1/2 K theta^2


def _unit(v):
    return v / np.linalg.norm(v)


# ------------------------------------------------------------------ the cases


@dataclass(frozen=True, repr=False)
class Case:
    """A space, an error function and a compatible transport map, and how to draw from them.

    ``pair(rng, d, wrap)`` gives (q, r) at distance d [rad] (the rotation part on SE(3)), with
    r next to a continuous joint's wrap when ``wrap``; ``tangent(rng, q)`` a tangent vector at q.
    ``top`` is the supremum of the distances drawn (phi's domain); ``singular_top`` says that
    phi or the level sets of the distance are singular there (not for the trace functions,
    smooth on all of SO(3), nor for the quaternion scalings' bounds). ``loop()`` builds
    (plant factory dt -> plant, controller, reference) for the closed-loop checks; ``rtol(q, r)``
    is the relative accuracy of the analytic gradient (1e-6: the finite differences' own).
    """

    id: str
    space: Any = field(repr=False)
    error: Any = field(repr=False)
    transport: Any = field(repr=False)
    pair: Callable = field(repr=False)
    tangent: Callable = field(repr=False)
    top: float = np.pi
    singular_top: bool = True
    isometry: bool = True
    loop: Callable | None = field(default=None, repr=False)
    rtol: Callable = field(default=lambda q, r: 1e-6, repr=False)

    def __repr__(self) -> str:
        return self.id


def _rotation_pair(rng, d):
    r = so3.exp(rng.normal(size=3))
    return r @ so3.exp(d * _unit(rng.normal(size=3))), r


def _sphere_pair(rng, d):
    r = _unit(rng.normal(size=3))
    u = _unit(np.cross(r, rng.normal(size=3)))
    return np.cos(d) * r + np.sin(d) * u, r


def _pose_pair(rng, d):
    r = se3.exp(rng.normal(size=6))
    return r @ se3.exp(np.r_[rng.normal(size=3), d * _unit(rng.normal(size=3))]), r


#: the two joint spaces: example-robot-data's double pendulum with revolute joints (e = q - r)
#: and with continuous ones (nq = 4, nv = 2: e = pinocchio.difference(r, q))
ROBOTS = {"revolute": load_robot("double_pendulum"),
          "continuous": load_robot("double_pendulum_continuous")}


def _joint_pair_fn(robot):
    def pair(rng, d, wrap=False):
        angles = rng.uniform(-1.0, 1.0, size=robot.nv)
        if wrap:  # a continuous joint's reference angle just below +pi: q crosses the wrap
            angles = np.where(robot.continuous, np.pi - 1e-3 * rng.uniform(0, 1, robot.nv),
                              angles)
        r = robot.integrate(robot.neutral(), angles)
        return robot.integrate(r, d * _unit(rng.normal(size=robot.nv))), r

    return pair


def _joint_loop(robot, law):
    def loop():
        gains = natural_frequency_gains(robot, 15.0, 1.0, units=CONTROLLERS[law].gain_units)
        ctrl = make_controller(law, robot, gains, compensate_damping=False)
        ref = make_reference("sine", robot, duration=2.0)
        return (lambda dt: PinocchioPlant(robot, dt=dt, integrator="rk4", urdf_dynamics=False),
                ctrl, ref)

    return loop


def _joint_cases():
    out = []
    for kind, robot in ROBOTS.items():
        kp = natural_frequency_gains(robot, 15.0, 1.0).kp
        for law in ("augmented-pd", "computed-torque"):
            out.append(Case(
                f"joint-{kind}-{law}", JointSpace(robot), JointSpaceError(robot, kp),
                IdentityTransport(), _joint_pair_fn(robot),
                lambda rng, q, n=robot.nv: rng.normal(size=n), loop=_joint_loop(robot, law)))
    return out


def so3_pairs() -> list[tuple[Any, Any]]:
    """Every SO(3) error function with each transport the controller accepts (also the pair list
    of test_attitude_control.py)."""
    errs = [so3.TraceError(K / 2), so3.TraceError(np.diag([1.5, 2.0, 2.5])),
            so3.TraceError(np.array([[3.0, 0.5, 0.2], [0.5, 2.0, -0.3], [0.2, -0.3, 2.5]])),
            so3.ScaledAngleError(np.sqrt(K), "exponential"),
            so3.ScaledAngleError(2 * np.sqrt(K), "gibbs"),
            so3.ScaledAngleError(np.sqrt(K), "quaternion"),
            so3.ScaledAngleError(0.5 * np.sqrt(K), "vector_quaternion"),
            so3.ScaledAngleError(2 * np.sqrt(K), "quaternion_half")]
    # tau_L with a matrix gain is refused by the controller: (A6) fails (test_so3.py checks it)
    return [(err, tau) for err in errs for tau in (so3.TauL(), so3.TauR())
            if err.is_scalar or not isinstance(tau, so3.TauL)]


def _so3_cases():
    out = []
    for err, tau in so3_pairs():
        def loop(err=err, tau=tau):
            return (lambda dt: NumpyRigidBody(J, dt), AttitudeController(err, tau, 3.0, J),
                    attitude_reference("tumble"))

        out.append(Case(f"so3-{err.describe()}-{tau.name}", so3.SO3(), err, tau,
                        lambda rng, d, wrap=False: _rotation_pair(rng, d),
                        lambda rng, q: rng.normal(size=3), top=err.max_angle,
                        singular_top=getattr(err, "scaling", "") in ("exponential", "gibbs"),
                        loop=loop))
    return out


def _s2_cases():
    out = []
    for cross in PointingController.CROSS_TERMS:
        ctrl = PointingController(4.0, 3.0, cross)

        def loop(ctrl=ctrl):
            return (lambda dt: NumpySphere(dt), ctrl, sphere_reference("tumble"))

        out.append(Case(f"s2-{cross}", s2.S2(), ctrl.error_function, ctrl.transport,
                        lambda rng, d, wrap=False: _sphere_pair(rng, d),
                        lambda rng, q: np.cross(q, rng.normal(size=3)), loop=loop))
    return out


def _jlog6_rtol(q, r):
    """Pinocchio 4.1's Jlog6 (the log error's gradient) loses digits for rotation errors of
    1e-4 to 2e-3 rad, just above its Taylor threshold: measured 7e-6 on entries of order 1
    against inv(Jexp6), where Jlog3 keeps 3e-9. There, 1e-4; elsewhere 1e-6."""
    return 1e-4 if 1e-4 < se3.rotation_error(q, r) < 2e-3 else 1e-6


def _se3_cases():
    B = np.random.default_rng(3).normal(size=(6, 6))
    errs = [se3.TraceError(2.0, 4.0), se3.TraceError(np.diag([1.5, 2.0, 2.5]), 4.0),
            se3.TraceError(2.0, np.diag([3.0, 4.0, 5.0])), se3.LogError([4.0, 4.0]),
            se3.LogError(B @ B.T + np.eye(6))]
    out = []
    for err in errs:
        for T in se3.TRANSPORTS.values():
            tau = T()
            if se3.compatibility(err, tau) is not None:
                continue  # refused (test_se3.py checks that refused pairs break (A5.A6))

            def loop(err=err, tau=tau):
                return (lambda dt: NumpyFreeBody(INERTIA, dt),
                        PoseController(err, tau, [6.0, 3.0], INERTIA), pose_reference("tumble"))

            out.append(Case(f"se3-{err.describe()}-{tau.name}", se3.SE3(), err, tau,
                            lambda rng, d, wrap=False: _pose_pair(rng, d),
                            lambda rng, q: rng.normal(size=6),
                            singular_top=isinstance(err, se3.LogError),
                            **({"rtol": _jlog6_rtol} if isinstance(err, se3.LogError) else {}),
                            isometry=not isinstance(tau, se3.TauR), loop=loop))
    return out


CASES = _joint_cases() + _so3_cases() + _s2_cases() + _se3_cases()
#: the geometry does not depend on the law: the joint cases' second law adds only a loop
GEOMETRY = [c for c in CASES if not c.id.endswith("computed-torque")]


def _ids(cases):
    return [c.id for c in cases]


# ------------------------------------------------------------------ the draws

#: (seed, at_boundary, fraction): d = fraction * top from the identity, or top (1 - fraction)
#: from the boundary (never on it: 1e-5 top at the closest); the explicit examples are the hard
#: places (module docstring)
DRAW = dict(seed=st.integers(0, 2**32 - 1), at_boundary=st.booleans(),
            fraction=st.floats(1e-5, 1.0, exclude_max=True))
HARD = [(0, False, 0.0), (1, False, 1e-9), (2, False, 1e-4), (3, True, 1e-4), (4, True, 1e-3)]


def hard_places(test):
    for seed, at_boundary, fraction in HARD:
        test = example(seed=seed, at_boundary=at_boundary, fraction=fraction)(test)
    return test


def _draw(case, seed, at_boundary, fraction):
    """(rng, q, r, d): a pair at distance d (never beyond (1 - 1e-5) top); r next to a
    continuous joint's wrap when the draw is at the boundary (the joint spaces have none)."""
    rng = np.random.default_rng(seed)
    d = case.top * min(1.0 - fraction if at_boundary else fraction, 1.0 - 1e-5)
    if case.space.kind == "joint":
        d = min(d, 2.0)  # keep every joint inside (-pi, pi) from r
    q, r = case.pair(rng, d, wrap=at_boundary)
    return rng, q, r, d


def _step(case, d, speed):
    """The finite-difference step [s] for a curve along which the distance changes at most at
    ``speed`` (the tangents' norms) [rad/s]: 1e-3 / speed, and near a singular boundary, where
    phi's derivatives grow like 1/(top - d)^k (Gibbs' phi like 1/(top - d)^2; the level sets of
    the angle curve like 1/(top - d)), 1e-2 (top - d) / speed."""
    h = min(1e-3, 1e-2 * (case.top - d)) if case.singular_top else 1e-3
    return h / max(1.0, speed)


def _derivative(f, h):
    """d/ds f(s) at 0 by the five-point stencil (f(-2h) - 8 f(-h) + 8 f(h) - f(2h)) / 12 h:
    truncation O(h^4 f^(5)), relatively (1e-2)^4 with the step above."""
    return (f(-2 * h) - 8 * f(-h) + 8 * f(h) - f(2 * h)) / (12 * h)


def _fd_tolerance(case, q, r, h, slope_bound):
    """|finite difference - analytic| allowed: ``case.rtol(q, r)`` (1e-6) of |grad phi|
    |tangent| (``slope_bound``; the truncation, measured below 1e-7 of it), plus the rounding of
    phi's values amplified by the stencil (weights 18/12 h): phi is accurate to 1e-10 rad of
    angle times |grad phi| (Pinocchio's log3 near a rotation by pi: measured 3e-11 rad at
    pi - 4e-3) plus 1e-14 (1 + phi)."""
    g = np.linalg.norm(case.error.gradient(q, r))
    noise = 1e-10 * g + 1e-14 * (1.0 + case.error.value(q, r))
    return case.rtol(q, r) * slope_bound + 2.0 * noise / h


# ------------------------------------------------------------------ the error function


@pytest.mark.parametrize("case", GEOMETRY, ids=_ids(GEOMETRY))
@given(**DRAW)
@hard_places
def test_gradient_matches_finite_differences_through_integrate(case, seed, at_boundary,
                                                               fraction):
    rng, q, r, d = _draw(case, seed, at_boundary, fraction)
    g = case.error.gradient(q, r)
    assert np.all(np.isfinite(g))
    for _ in range(2):
        xi = case.tangent(rng, q)
        h = _step(case, d, np.linalg.norm(xi))
        fd = _derivative(lambda s, xi=xi: case.error.value(case.space.integrate(q, s * xi), r), h)
        tol = _fd_tolerance(case, q, r, h, np.linalg.norm(g) * np.linalg.norm(xi))
        assert abs(fd - g @ xi) <= tol, (d, fd, g @ xi, tol)


@pytest.mark.parametrize("case", GEOMETRY, ids=_ids(GEOMETRY))
@given(**DRAW)
@hard_places
def test_error_function_is_an_error_function_and_the_batch_forms_agree(case, seed, at_boundary,
                                                                       fraction):
    rng, q, r, d = _draw(case, seed, at_boundary, fraction)
    phi = case.error.value(q, r)
    assert case.error.value(r, r) == pytest.approx(0.0, abs=1e-14)
    assert np.allclose(case.error.gradient(r, r), 0.0, atol=1e-12)  # q = r is critical
    # symmetric; positive away from q = r (phi ~ d^2: 1e-9 rad gives 1e-18, below rounding)
    assert phi == pytest.approx(case.error.value(r, q), rel=1e-9, abs=1e-14)
    if d > 1e-6:
        assert phi > 0
    # the runner's vectorised forms (simulate.finish_rollout) are the one-sample ones;
    # 1e-9 relative: log and atan2 near pi lose a few digits between scipy and Pinocchio
    e = case.space.difference_batch(r[None], q[None])
    assert np.linalg.norm(e) == pytest.approx(d, rel=1e-9, abs=1e-12) or case.space.nv == 6
    values = (case.error.values_at(q[None], r[None]) if hasattr(case.error, "values_at")
              else case.error.values(e))
    assert values[0] == pytest.approx(phi, rel=1e-9, abs=1e-14)
    v, r_dot = case.tangent(rng, q), case.tangent(rng, r)
    edot = case.transport.velocity_error_batch(q[None], v[None], r[None], r_dot[None])[0]
    assert np.allclose(edot, case.transport.velocity_error(q, v, r, r_dot), atol=1e-12)


# ------------------------------------------------------------------ the transport map


@pytest.mark.parametrize("case", GEOMETRY, ids=_ids(GEOMETRY))
@given(**DRAW)
@hard_places
def test_compatibility_conditions_A5_A6(case, seed, at_boundary, fraction):
    rng, q, r, d = _draw(case, seed, at_boundary, fraction)
    tau, err = case.transport, case.error
    x, y = case.tangent(rng, r), case.tangent(rng, r)
    g, g_r = err.gradient(q, r), err.gradient(r, q)
    # 1e-9 of the gradients' size (up to ~1e9: Gibbs near pi) is the rounding of log and
    # Jlog near pi; 1e-7 where Pinocchio's Jlog6 loses digits (case.rtol, _jlog6_rtol)
    scale = 1e-3 * case.rtol(q, r) * (1.0 + np.abs(g).max())
    # (A5.A6), what Lemma 1 uses: <<grad phi(q, r), tau X>>_q = -<<grad phi(r, q), X>>_r
    assert g @ tau.apply(q, r, x) == pytest.approx(-(g_r @ x), abs=scale * (1 + x @ x))
    if case.isometry:
        # (A5): tau preserves the metric
        assert tau.apply(q, r, x) @ tau.apply(q, r, y) == pytest.approx(x @ y, rel=1e-12,
                                                                          abs=1e-14)
        # (A6): tau grad phi(r, q) = -grad phi(q, r)
        assert np.allclose(tau.apply(q, r, g_r), -g, atol=scale)


@pytest.mark.parametrize("case", GEOMETRY, ids=_ids(GEOMETRY))
@given(**DRAW)
@hard_places
def test_lemma1_time_derivative_of_phi_is_grad_phi_dot_edot(case, seed, at_boundary, fraction):
    """q(s) = integrate(q, s v), r(s) = integrate(r, s r_dot): d/ds phi = <<grad phi, edot>>."""
    rng, q, r, d = _draw(case, seed, at_boundary, fraction)
    v, r_dot = case.tangent(rng, q), case.tangent(rng, r)
    sp = case.space
    h = _step(case, d, np.linalg.norm(v) + np.linalg.norm(r_dot))
    fd = _derivative(lambda s: case.error.value(sp.integrate(q, s * v), sp.integrate(r, s * r_dot)),
                     h)
    g, edot = case.error.gradient(q, r), case.transport.velocity_error(q, v, r, r_dot)
    tol = _fd_tolerance(case, q, r, h, np.linalg.norm(g) * np.linalg.norm(edot))
    assert abs(fd - g @ edot) <= tol, (d, fd, g @ edot, tol)


# ------------------------------------------------------------------ closed loops

LOOP_CASES = [c for c in CASES if c.loop is not None]


def _loop_dt(case):
    """The plant step of each space's cheap closed loop [s]: RK4 (joint space, a 1 kHz ZOH,
    the arm's fastest mode ~ 15 rad/s) and 10 ms for the rigid bodies (modes ~ 1 rad/s)."""
    return 1e-3 if case.space.kind == "joint" else 1e-2


@pytest.mark.parametrize("case", LOOP_CASES, ids=_ids(LOOP_CASES))
def test_W_total_is_nonincreasing_along_a_closed_loop(case):
    """Appendix B: dW_total/dt = -<<edot, Kd edot>> <= 0 with the exact model. The zero-order
    hold adds O(dt^2) per step where edot passes through 0."""
    plant, ctrl, ref = case.loop()
    rng = np.random.default_rng(7)
    dt = _loop_dt(case)
    s0 = ref.sample(np.array([0.0]))
    r0, r_dot0 = s0.r[0], s0.r_dot[0]
    # an initial error of 0.3 rad (0.3 m too on SE(3)) and a velocity error
    q0 = case.space.integrate(r0, 0.3 * _unit(case.tangent(rng, r0)))
    v0 = case.transport.apply(q0, r0, r_dot0) + 0.2 * case.tangent(rng, q0) / np.sqrt(3)
    ro = simulate(plant(dt), ctrl, ref, duration=2.0, dt_control=dt, q0=q0,
                  v0=case.space.project_velocity(q0, v0))
    assert not ro.diverged
    W = ro.W_total
    # the ZOH's increments, measured: at most 8.6e-9 W(0) (joint spaces; the rigid bodies'
    # W falls at every step); without the feedforward (PD + gravity on the arms) the largest
    # step rises by 8.5e-5 W(0) (joint spaces) to 7.7e-3 W(0)
    assert np.diff(W).max() <= 1e-6 * W[0], np.diff(W).max() / W[0]
    assert W[-1] < 0.5 * W[0]  # measured 2e-6 (joint spaces) to 0.15 W(0)


@pytest.mark.parametrize("case", LOOP_CASES, ids=_ids(LOOP_CASES))
def test_remark10_error_floor_halves_with_dt(case):
    """From zero error (q(0) = r(0), qdot(0) = tau r_dot(0)) the feedforward is exact in
    continuous time: the only error is the zero-order hold's, O(dt). A wrong feedforward leaves
    an O(1) error that does not shrink with dt."""
    plant, ctrl, ref = case.loop()
    dt = 2 * _loop_dt(case)
    floors = [float(simulate(plant(h), ctrl, ref, duration=2.0, dt_control=h).error.max())
              for h in (dt, dt / 2)]
    # the floor, measured: 3.9e-4 rad (joint spaces, 1 ms) to 1.5e-3 (SE(3), 10 ms); without
    # the feedforward the error is 0.04 rad (arms, PD + gravity) to 0.34 and does not shrink
    assert floors[1] < 5e-3
    # first order in dt: the ratio is 1.99 to 2.00 measured (1.00 without the feedforward)
    assert 1.8 < floors[0] / floors[1] < 2.2, floors


def test_adaptive_lyapunov_with_the_true_inertia_never_increases():
    """Slotine and Li: V = 1/2 s^T M(q) s + e^T Kp e + 1/2 theta_err^T Gamma^-1 theta_err, with
    M the plant's TRUE inertia, has V' = -edot^T K_D edot - e^T Kp K_D^-1 Kp e (and the
    projection only lowers V), on an exact-structure plant (its dynamics lie in the regressor's
    span) with a controller whose initial estimate is every inertia x 0.8."""
    robot = ROBOTS["revolute"]
    dt = 5e-4  # the identity below is checked to O(dt) (ZOH): 0.5 ms keeps it sharp
    ctrl = AdaptivePD(robot.with_scaled_inertia(0.8), natural_frequency_gains(robot, 20.0, 1.0),
                      adapt="all", adaptation_rate=5.0, dt_control=dt)
    ref = FourierSeries.random(robot, np.random.default_rng(3), amplitude=0.5, n_harmonics=3,
                               base_frequency_hz=0.5)
    plant = PinocchioPlant(robot, dt=dt, integrator="rk4", urdf_dynamics=False)
    q0 = robot.integrate(ref.sample(np.array([0.0])).r[0], np.array([0.05, -0.05]))
    ro = simulate(plant, ctrl, ref, duration=2.0, dt_control=dt, q0=q0)
    m = robot.pin_model
    theta = np.concatenate([m.inertias[j].toDynamicParameters() for j in range(1, m.njoints)])
    V = np.array([ctrl.lyapunov_adaptive(q, v, r, rd, th, theta, model=robot)
                  for q, v, r, rd, th in zip(ro.q, ro.v, ro.r, ro.r_dot, ro.theta_hat,
                                             strict=True)])
    # non-increasing: every step falls (measured: the largest step is -4.5e-8 V(0))
    assert np.diff(V).max() <= 0.0
    assert V[-1] < 0.05 * V[0]  # measured 0.014 after 2 s
    # the derivative identity, by central differences of V on the control grid
    kp, kd = np.asarray(ctrl.gains.kp), ctrl.K_D
    P = (np.einsum("ni,ij,nj->n", ro.edot, kd, ro.edot)
         + np.einsum("ni,ij,nj->n", ro.e, kp @ np.linalg.inv(kd) @ kp, ro.e))
    excess = (V[2:] - V[:-2]) / (2 * dt) + P[1:-1]
    # V' <= -P up to the ZOH's O(dt): measured 6.2e-4 max P; with the controller's (0.8) model
    # in V instead of the plant's, V falls slower than the identity says, by 5.7e-2 max P
    assert excess.max() < 5e-3 * P.max(), excess.max() / P.max()
