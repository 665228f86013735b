"""SO(3) geometry of Section 6: maps, error functions, transport maps, where (A6) fails.

The gradients, (A5), (A6) and Lemma 1 of every error function and transport map are checked once
for every space in ``test_properties.py``."""

import numpy as np
import pytest

from manitrack.errors import ConfigurationError, GainError
from manitrack.geometry import so3

RNG_SEED = 20260


def _unit(rng):
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def _errors():
    return [
        so3.TraceError(2.0),
        so3.TraceError(np.diag([1.0, 2.0, 3.5])),
        so3.TraceError(np.array([[3.0, 0.5, 0.2], [0.5, 2.0, -0.3], [0.2, -0.3, 2.5]])),
    ] + [so3.ScaledAngleError(1.7, s) for s in so3.SCALINGS]


@pytest.fixture
def rng():
    return np.random.default_rng(RNG_SEED)


def test_hat_vee_exp_log_against_pinocchio(rng):
    for th in [0.0, 1e-12, 1e-6, 0.4, 2.0, np.pi - 1e-2, np.pi - 1e-7, np.pi]:
        w = th * _unit(rng)
        R = so3.exp(w)  # one vector: Pinocchio's exp3; a batch: scipy, an independent one
        # 1e-13 is rounding for |w| <= pi
        assert np.allclose(R, so3.exp(w[None])[0], atol=1e-13)
        assert np.allclose(so3.vee(so3.hat(w)), w)
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-14)
        w2 = so3.log(R)
        assert np.all(np.isfinite(w2))
        if th < np.pi:  # one matrix (Pinocchio's log3) and a batch (scipy) agree
            assert np.allclose(w2, so3.log(R[None])[0], atol=1e-9 if th > 3 else 1e-13)
        # exp(log R) = R everywhere; log(exp w) = w below pi (at pi both +-w are logarithms)
        assert np.allclose(so3.exp(w2), R, atol=1e-12)
        if th < np.pi - 1e-6:
            assert np.allclose(w2, w, atol=1e-9 if th > np.pi - 1e-2 else 1e-13)
        assert abs(so3.angle(R) - th) < 1e-12 + 1e-12 * th



def test_quaternions_one_and_batch_agree(rng):
    """One quaternion (pin.Quaternion) and a batch (scipy) give the same rotation, both
    normalising first; matrix_to_quat inverts it (qw >= 0)."""
    quats = rng.normal(size=(50, 4)) * rng.uniform(0.5, 2.0, size=(50, 1))  # not unit
    batch = so3.quat_to_matrix(quats)
    for q, R in zip(quats, batch, strict=True):
        # 1e-14: rounding of two independent formulas on entries of size <= 1
        assert np.allclose(so3.quat_to_matrix(q), R, atol=1e-14)
        unit = q / np.linalg.norm(q) * np.sign(q[0])
        assert np.allclose(so3.matrix_to_quat(R), unit, atol=1e-12)

def test_angle_is_accurate_near_identity_where_arccos_is_not():
    R = so3.exp([1e-10, 0, 0])
    # arccos((tr R - 1)/2) would return 0 here; atan2 keeps full relative precision
    assert abs(so3.angle(R) - 1e-10) < 1e-20


def test_right_jacobian_inverse_by_finite_differences(rng):
    for th in [1e-6, 0.3, 2.5]:
        w = th * _unit(rng)
        om = rng.normal(size=3)
        h = 1e-6
        # R0 exp(w + h J^-1 om) = R0 exp(w) exp(h om) + O(h^2)
        lhs = so3.exp(w + h * np.array(so3.right_jacobian_inv(w, om)))
        rhs = so3.exp(w) @ so3.exp(h * om)
        assert np.linalg.norm(lhs - rhs) < 1e-10


def test_gradient_of_theta_has_the_sign_of_log_not_minus_log(rng):
    """Section 6 writes grad theta = -TL_e log(e); finite differences say +log(e)/theta."""
    e = so3.exp(1.2 * _unit(rng))
    xi = rng.normal(size=3)
    h = 1e-6
    fd = (so3.angle(e @ so3.exp(h * xi)) - so3.angle(e @ so3.exp(-h * xi))) / (2 * h)
    w = so3.log(e)
    assert abs(fd - (w / np.linalg.norm(w)) @ xi) < 1e-8
    assert abs(fd + w @ xi) > 0.1  # the printed sign is wrong (not a tolerance question)


def test_tau_L_violates_A6_with_a_matrix_gain(rng):
    err = so3.TraceError(np.diag([1.0, 2.0, 3.5]))
    r = so3.exp(rng.normal(size=3))
    q = r @ so3.exp(1.0 * _unit(rng))
    lhs = so3.TauL().apply(q, r, err.gradient(r, q))
    assert np.linalg.norm(lhs + err.gradient(q, r)) > 0.1


def test_scaling_domains_are_where_k_is_increasing():
    for name, (kfun, top, _) in so3.SCALINGS.items():
        x = np.linspace(1e-6, top - 1e-6, 2001)
        k = np.array([kfun(xi)[0] for xi in x])
        assert np.all(np.diff(k) > 0), name
        dk = np.array([kfun(xi)[1] for xi in x])
        assert np.all(dk > 0), name
        if top < np.pi:  # the boundary is a maximum of k: k' changes sign there
            assert kfun(top + 1e-3)[1] < 0 < kfun(top - 1e-3)[1], name
        k_over_x = np.array([kfun(xi)[2] for xi in x])
        assert np.allclose(k_over_x, k / x, rtol=1e-9), name


def test_refuses_initial_errors_outside_the_domain():
    r = np.eye(3)
    with pytest.raises(ConfigurationError, match="outside the domain"):
        so3.ScaledAngleError(1.0, "quaternion").check_initial(so3.exp([np.radians(100), 0, 0]), r)
    with pytest.raises(ConfigurationError, match="45.0 deg"):
        so3.ScaledAngleError(1.0, "vector_quaternion").check_initial(
            so3.exp([0, np.radians(50), 0]), r)
    so3.ScaledAngleError(1.0, "exponential").check_initial(so3.exp([np.radians(179), 0, 0]), r)
    so3.TraceError(1.0).check_initial(so3.exp([np.pi, 0, 0]), r)


def test_trace_level_bound_is_the_lowest_saddle():
    Kp = np.array([[3.0, 0.5, 0.2], [0.5, 2.0, -0.3], [0.2, -0.3, 2.5]])
    err = so3.TraceError(Kp)
    lam, V = np.linalg.eigh(Kp)
    saddle = so3.exp(np.pi * V[:, -1])
    assert np.linalg.norm(err.gradient(saddle, np.eye(3))) < 1e-12  # a critical point
    assert err.value(saddle, np.eye(3)) == pytest.approx(err.level_bound, rel=1e-12)
    for j in range(2):
        assert err.value(so3.exp(np.pi * V[:, j]), np.eye(3)) > err.level_bound


def test_quaternion_half_is_the_trace_function_up_to_the_gain():
    # 1/2 (2 sqrt(K) sin(theta/2))^2 = K (1 - cos theta) = tr((K/2)(I - e))
    e = so3.exp([0.3, -1.1, 0.7])
    K = 3.0
    a = so3.ScaledAngleError(2 * np.sqrt(K), "quaternion_half")
    b = so3.TraceError(K / 2)
    assert a.value(e, np.eye(3)) == pytest.approx(b.value(e, np.eye(3)), rel=1e-12)
    assert np.allclose(a.gradient(e, np.eye(3)), b.gradient(e, np.eye(3)), atol=1e-12)


def test_no_nan_at_identity_and_near_pi(rng):
    for err in _errors():
        for th in [0.0, 1e-15, 1e-8]:
            assert np.all(np.isfinite(err.gradient(so3.exp(th * _unit(rng)), np.eye(3))))
    trace = so3.TraceError(2.0)
    for th in [np.pi - 1e-12, np.pi]:
        e = so3.exp(th * _unit(rng))
        assert np.all(np.isfinite(trace.gradient(e, np.eye(3))))
        assert np.all(np.isfinite(so3.ScaledAngleError(1.0, "exponential").gradient(e, np.eye(3))))


def test_bad_gains_are_refused_with_the_fix():
    with pytest.raises(GainError, match="not positive definite"):
        so3.TraceError(np.diag([1.0, -1.0, 2.0]))
    with pytest.raises(GainError, match="not symmetric"):
        so3.TraceError(np.array([[1.0, 0.5, 0], [0, 1, 0], [0, 0, 1]]))
    with pytest.raises(GainError, match="choose one of"):
        so3.ScaledAngleError(1.0, "rodrigues")
    with pytest.raises(GainError, match="> 0"):
        so3.ScaledAngleError(-1.0)
    with pytest.raises(ConfigurationError, match="not a rotation"):
        so3.check_rotation(np.diag([1.0, 1.0, -1.0]))
