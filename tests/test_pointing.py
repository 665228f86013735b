"""Lemma 2 on S^2: exact tracking, the gain condition, convergence from random conditions."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from manitrack.controllers.pointing import PointingController, lemma2_condition
from manitrack.errors import ConfigurationError
from manitrack.geometry import s2
from manitrack.metrics import compute_metrics
from manitrack.plants.sphere import MujocoSphere, NumpySphere
from manitrack.simulate import simulate
from manitrack.trajectories.sphere import SphereSample, sphere_reference

REF = sphere_reference("tumble")


def _run(ctrl, plant, ref, q0, v0, duration):
    """The one runner, with the control period equal to the plant step."""
    return simulate(plant, ctrl, ref, duration=duration, dt_control=plant.dt, q0=q0, v0=v0)


def test_reference_acceleration_is_the_covariant_one():
    for t in [0.0, 1.3]:
        h = 1e-5
        s, sp, sm = REF.sample(t), REF.sample(t + h), REF.sample(t - h)
        assert np.allclose((sp.r - sm.r) / (2 * h), s.r_dot, atol=1e-8)
        r_ddot = (sp.r_dot - sm.r_dot) / (2 * h)
        # nabla_{r_dot} r_dot = tangent part of r_ddot; central differences O(h^2) ~ 1e-10
        assert np.allclose(r_ddot - (r_ddot @ s.r) * s.r, s.r_ddot, atol=1e-8)
        assert abs(s.r_ddot @ s.r) < 1e-12


def _continuous(ctrl, q0, v0, T):
    def f(t, y):
        q, v = y[:3], y[3:]
        F = ctrl(t, q, v, REF.sample(t))
        return np.concatenate([v, F - (F @ q) * q - (v @ v) * q])

    ts = np.linspace(0, T, 21)
    sol = solve_ivp(f, [0, T], np.concatenate([q0, v0]), t_eval=ts, rtol=1e-10, atol=1e-10)
    return [s2.dist(sol.y[:3, i] / np.linalg.norm(sol.y[:3, i]), REF.sample(t).r)
            for i, t in enumerate(ts)]


@pytest.mark.parametrize("cross", PointingController.CROSS_TERMS)
def test_remark10_exact_tracking_from_zero_error(cross):
    s0 = REF.sample(0.0)
    ctrl = PointingController(4.0, 3.0, cross)
    # rtol 1e-10: any sign slip in f_FF (e.g. the printed <<omega, q>>) gives errors ~1e-2
    assert max(_continuous(ctrl, s0.r, s0.r_dot, 3.0)) < 1e-7
    assert max(_continuous(PointingController(4.0, 3.0, feedforward=False), s0.r, s0.r_dot,
                           3.0)) > 1e-2


def _dW_dt(ctrl, t, q, v, h=1e-5):
    """d/dt W_total along the closed loop, by a central difference of a 2nd-order Taylor step
    of the state (independent of the derivation of f_FF)."""
    def W_at(s):
        F = ctrl(t, q, v, REF.sample(t))
        a = F - (F @ q) * q - (v @ v) * q
        qs = q + s * v + 0.5 * s * s * a
        vs = v + s * a
        qs /= np.linalg.norm(qs)
        ref = REF.sample(t + s)
        return ctrl.lyapunov(qs, vs - (vs @ qs) * qs, ref.r, ref.r_dot)

    return (W_at(h) - W_at(-h)) / (2 * h)


@pytest.mark.parametrize("cross", PointingController.CROSS_TERMS)
def test_lyapunov_identity_holds_and_the_printed_omega_q_sign_breaks_it(cross, monkeypatch):
    """Appendix B: dW_total/dt = -<<edot, Kd edot>>. It holds pointwise with the corrected
    <<omega, q>>; with the paper's +tan(d/2) V it does not. (At zero error the V term vanishes,
    so exact tracking cannot tell the two signs apart: this identity can.)"""
    rng = np.random.default_rng(5)
    ctrl = PointingController(4.0, 3.0, cross)
    t = 0.8
    r = REF.sample(t).r
    q = np.cos(1.7) * r + np.sin(1.7) * _perp(r)
    v = np.cross(q, rng.normal(size=3))
    e = ctrl.velocity_error(q, v, REF.sample(t).r, REF.sample(t).r_dot)
    # central difference, O(h^2) ~ 1e-9 relative; the printed sign is off by ~1e-1
    assert _dW_dt(ctrl, t, q, v) == pytest.approx(-3.0 * e @ e, rel=1e-6)

    def printed(self, q, qdot, r, r_dot):
        tV = (r - (q @ r) * q) / (1.0 + q @ r)
        return float((tV - q) @ (np.cross(qdot, r) + np.cross(q, r_dot)))

    monkeypatch.setattr(s2.SphereTransport, "omega_dot_q", printed)
    assert abs(_dW_dt(ctrl, t, q, v) + 3.0 * e @ e) > 1e-2


def test_gain_condition_is_reported_and_antipode_refused():
    s0 = REF.sample(0.0)
    q0 = np.cos(2.0) * s0.r + np.sin(2.0) * _perp(s0.r)
    big = s2.SphereTransport().apply(q0, s0.r, s0.r_dot) + 5.0 * np.cross(q0, _perp(q0))
    c = lemma2_condition(4.0, q0, big, s0.r, s0.r_dot)
    e = big - s2.SphereTransport().apply(q0, s0.r, s0.r_dot)
    assert c.kp_min == pytest.approx(e @ e / (np.pi**2 - 4.0), rel=1e-12)
    assert c.satisfied == (4.0 > c.kp_min)
    assert not lemma2_condition(1.0, q0, big, s0.r, s0.r_dot).satisfied
    with pytest.raises(ConfigurationError, match=r"q\(0\) = -r\(0\)"):
        lemma2_condition(4.0, -s0.r, np.zeros(3), s0.r, s0.r_dot)
    with pytest.raises(ConfigurationError, match=r"q\(0\) = -r\(0\)"):
        _run(PointingController(4.0, 3.0), NumpySphere(1e-2), REF, -s0.r,
                          np.zeros(3), 1.0)


def _perp(r):
    u = np.cross(r, [0.3, -0.7, 0.2])
    return u / np.linalg.norm(u)


def test_convergence_from_random_initial_conditions_that_satisfy_lemma2():
    rng = np.random.default_rng(2026)
    s0 = REF.sample(0.0)
    tau = s2.SphereTransport()
    kp, kd = 4.0, 3.0
    n_ok = 0
    for _ in range(12):
        d = rng.uniform(0.1, np.pi - 0.05)
        u = np.cross(s0.r, rng.normal(size=3))
        u /= np.linalg.norm(u)
        q0 = np.cos(d) * s0.r + np.sin(d) * u
        de = np.cross(q0, rng.normal(size=3)) * rng.uniform(0, 1.5)
        v0 = tau.apply(q0, s0.r, s0.r_dot) + de
        cond = lemma2_condition(kp, q0, v0, s0.r, s0.r_dot)
        if not cond.satisfied:
            continue
        n_ok += 1
        ro = _run(PointingController(kp, kd), NumpySphere(1e-2), REF, q0, v0, 10.0)
        assert not ro.diverged
        assert ro.error.max() < np.pi - 1e-3  # never reaches the antipode
        # W_total non-increasing up to the zero-order hold (O(dt^2) per step, measured < 1e-6)
        assert np.diff(ro.W_total).max() < 1e-5
        assert ro.error[-1] < 2e-2
        rate = compute_metrics(ro)["exp_rate_per_s"]
        assert rate is not None and rate > 0.2  # slowest linear mode ~0.5 /s for kp=4, kd=3
    assert n_ok >= 8  # the draw must exercise the claim, not skip it


def test_closed_loop_on_mujoco_matches_numpy():
    s0 = REF.sample(0.0)
    q0 = np.cos(2.5) * s0.r + np.sin(2.5) * _perp(s0.r)
    v0 = s2.SphereTransport().apply(q0, s0.r, s0.r_dot)
    ctrl = PointingController(4.0, 3.0)
    a = _run(ctrl, NumpySphere(1e-2), REF, q0, v0, 4.0)
    b = _run(ctrl, MujocoSphere(1e-2), REF, q0, v0, 4.0)
    # same hold, both 4th order, eps compensated: measured 1e-11; the loop is contracting
    assert np.abs(a.q - b.q).max() < 1e-8
    assert b.error[-1] < 0.05


@pytest.mark.parametrize("plant_cls", [NumpySphere, MujocoSphere])
@pytest.mark.parametrize("every, k, rows", [(1, 100, 100), (5, 100, 20), (5, 103, 21)])
def test_a_run_that_reaches_the_antipode_stops_says_why_and_keeps_its_log(plant_cls, every, k,
                                                                          rows):
    """Through the runner: at control step k the reference is made antipodal to the state the
    plant reached there (the run is deterministic, so a first run tells where that is). The
    law is undefined at q = -r; the run stops at step k, says why and keeps the rows logged
    before it (rows of steps 0..k-1, every ``every``-th), equal to the first run's."""
    ctrl = PointingController(4.0, 3.0)
    t = np.arange(201) * 1e-3
    ref = REF.sample(t)
    s0 = REF.sample(0.0)
    q0 = np.cos(1.0) * s0.r + np.sin(1.0) * _perp(s0.r)
    full = simulate(plant_cls(), ctrl, ref, duration=0.2, q0=q0)
    assert not full.diverged
    q_k = full.q[k]
    r, r_dot, r_ddot = (np.array(a) for a in ref)
    r[k], r_dot[k], r_ddot[k] = -q_k / np.linalg.norm(q_k), 0.0, 0.0
    bad = SphereSample(r, r_dot, r_ddot)
    ro = simulate(plant_cls(), ctrl, bad, duration=0.2, q0=q0, log_every=every)
    assert ro.diverged and ro.meta["diverged"] is True
    assert "undefined at antipodal points" in ro.meta["reason"]
    assert f"at t = {t[k]:.4f} s): the run stopped" in ro.meta["reason"]
    assert len(ro) == rows
    np.testing.assert_array_equal(ro.q, full.q[:every * rows:every])  # the same run up to k
    np.testing.assert_array_equal(ro.torque, full.torque[:every * rows:every])
    assert np.all(np.isfinite(ro.W_total))
    with pytest.raises(Exception, match="undefined at antipodal points") as info:
        simulate(plant_cls(), ctrl, bad, duration=0.2, q0=q0, log_every=every,
                 raise_on_divergence=True)
    assert len(info.value.rollout) == rows  # the error carries the partial log
