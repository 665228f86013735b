"""S^2 geometry of Section 7: gradient sign, transport map, (A5), (A6), omega . q, plants."""

import numpy as np
import pytest

from manitrack.errors import ConfigurationError
from manitrack.geometry import s2, so3
from manitrack.plants.sphere import MujocoSphere, NumpySphere


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def _pair(rng, d):
    """(q, r) at distance d [rad]."""
    r = _unit(rng.normal(size=3))
    u = _unit(np.cross(r, rng.normal(size=3)))
    return np.cos(d) * r + np.sin(d) * u, r


def _tangent(rng, q):
    return np.cross(q, rng.normal(size=3))


def _move(q, v, s):
    """exp_q(s v) on the sphere: rotate q about q x v."""
    return so3.exp(s * np.cross(q, v)) @ q


DISTANCES = [0.0, 1e-9, 1e-4, 0.5, 2.0, np.pi - 1e-3]


@pytest.mark.parametrize("d", DISTANCES)
def test_gradient_is_minus_dist_times_versor(d):
    """The sign the paper gets wrong (module docstring of geometry/s2.py); the gradient itself
    is checked by finite differences in test_properties.py."""
    rng = np.random.default_rng(7)
    err = s2.HalfSquaredDistance(1.5)
    q, r = _pair(rng, d)
    g = err.gradient(q, r)
    assert np.all(np.isfinite(g)) and abs(g @ q) < 1e-12
    if d > 1e-6:
        V = s2.geodesic_versor(q, r)
        assert np.allclose(g, -1.5 * d * V, atol=1e-10)
        # the paper's "grad phi = dist V" is an ascent... of -phi: moving along V lowers phi
        assert err.value(_move(q, V, 1e-4), r) < err.value(q, r)


def test_geodesic_versor_matches_the_paper_formula():
    rng = np.random.default_rng(8)
    q, r = _pair(rng, 1.1)
    paper = np.cross(_unit(np.cross(q, r)), q)  # V = [vers([q, r]), q]
    assert np.allclose(s2.geodesic_versor(q, r), paper, atol=1e-14)
    with pytest.raises(ConfigurationError, match="undefined"):
        s2.geodesic_versor(r, r)


@pytest.mark.parametrize("d", DISTANCES)
def test_transport_map_is_the_rotation_about_q_cross_r(d):
    """(A5) and (A6) are checked in test_properties.py."""
    rng = np.random.default_rng(9)
    tau = s2.SphereTransport()
    q, r = _pair(rng, d)
    T = tau.matrix(q, r)
    assert np.allclose(T.T @ T, np.eye(3), atol=1e-12) and np.linalg.det(T) == pytest.approx(1)
    assert np.allclose(T @ r, q, atol=1e-12)
    assert np.allclose(T @ np.cross(r, q), np.cross(r, q), atol=1e-12)
    assert abs(T @ _tangent(rng, r) @ q) < 1e-12  # maps T_r S^2 to T_q S^2


@pytest.mark.parametrize("d", [1e-7, 0.4, 1.5, 2.8])
def test_omega_dot_q_by_finite_differences_and_the_papers_sign(d):
    rng = np.random.default_rng(11)
    tau = s2.SphereTransport()
    q, r = _pair(rng, d)
    v, w = _tangent(rng, q), _tangent(rng, r)
    h = 1e-6
    Tp = tau.matrix(_move(q, v, h), _move(r, w, h))
    Tm = tau.matrix(_move(q, v, -h), _move(r, w, -h))
    Omega = (Tp - Tm) / (2 * h) @ tau.matrix(q, r).T
    assert np.allclose(Omega, -Omega.T, atol=1e-8)  # d/dt tau = (omega x) tau
    omega_q = so3.vee(Omega) @ q
    assert tau.omega_dot_q(q, v, r, w) == pytest.approx(omega_q, abs=1e-7)
    if d > 0.1:  # the printed +tan(d/2) V sign gives a different number
        Vt = np.tan(d / 2) * s2.geodesic_versor(q, r)
        printed = (Vt - q) @ (np.cross(v, r) + np.cross(q, w))
        assert abs(printed - omega_q) > 1e-3


def test_antipodal_points_are_refused():
    r = np.array([0.0, 0.0, 1.0])
    with pytest.raises(ConfigurationError, match="antipodal"):
        s2.HalfSquaredDistance().gradient(-r, r)
    with pytest.raises(ConfigurationError, match="antipodal"):
        s2.SphereTransport().matrix(-r, r)
    # close to, but not at, the antipode everything is finite
    q = _unit([1e-4, 0, -1])
    assert np.all(np.isfinite(s2.SphereTransport().matrix(q, r)))
    assert np.all(np.isfinite(s2.HalfSquaredDistance().gradient(q, r)))


def test_bad_points_are_refused():
    with pytest.raises(ConfigurationError, match="norm"):
        s2.check_point([1.0, 1.0, 0.0])
    with pytest.raises(ConfigurationError, match="not tangent"):
        s2.check_tangent(np.array([0, 0, 1.0]), np.array([0, 0, 1.0]))


def test_sphere_plants_keep_the_constraint_and_agree_with_mujoco():
    q0, v0 = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.5, 1.0])
    res = {}
    for P in (NumpySphere, MujocoSphere):
        p = P(1e-2)
        p.reset(q0, v0)
        for k in range(300):
            t = k * 1e-2
            s = p.step(np.array([np.sin(t), 0.5, -np.cos(2 * t)]))
            assert abs(np.linalg.norm(s.q) - 1) < 1e-12 and abs(s.q @ s.v) < 1e-10
        res[P.__name__] = s
    a, b = res["NumpySphere"], res["MujocoSphere"]
    # Both are 4th order with the same zero-order hold of a world-frame force; MuJoCo's tip
    # inertia eps is compensated exactly (force scaled by 1 + eps). Measured: 3e-11 at
    # dt = 10 ms over 3 s, so 1e-8 fails on any modelling slip (an uncompensated eps would
    # give 1e-6, a body-frame hold 3e-3).
    assert np.abs(a.q - b.q).max() < 1e-8 and np.abs(a.v - b.v).max() < 1e-8
