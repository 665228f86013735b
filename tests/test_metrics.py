"""Run metrics on synthetic rollouts whose answers follow from their construction."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from manitrack.errors import ResultsError
from manitrack.metrics import compute_metrics, fit_exponential_rate
from manitrack.rollout import Rollout

DT = 1e-3  # [s]
NV = 3
EFFORT = np.array([100.0, 50.0, 10.0])  # [N m]


def make_rollout(t, *, e=None, phi=None, torque=None, ee_offset=None, meta=None):
    """A rollout with the full joint-space contract; unspecified arrays are zeros."""
    n = t.size
    zeros = np.zeros((n, NV))
    e = zeros if e is None else e
    ee_ref = np.tile([0.4, 0.1, 0.6], (n, 1))
    arrays = {
        "t": t, "q": e, "v": zeros, "r": zeros, "r_dot": zeros, "r_ddot": zeros,
        "torque": zeros if torque is None else torque, "e": e, "edot": zeros,
        "phi": np.zeros(n) if phi is None else phi,
        "W_total": np.zeros(n) if phi is None else phi,  # the rate is measured on W_total
        "ee_pos": ee_ref + (0.0 if ee_offset is None else ee_offset), "ee_pos_ref": ee_ref,
    }
    base = {
        "kind": "joint", "controller": "augmented_pd", "label": "test",
        "robot": {"spec": "toy", "name": "toy", "joint_names": ["a", "b", "c"], "nq": NV,
                  "nv": NV, "effort_limit": EFFORT.tolist()},
        "plant": "none", "dt_control": DT, "diverged": False, "reason": None,
    }
    base.update(meta or {})
    return Rollout(arrays=arrays, meta=base)


def grid(T):
    return np.arange(int(round(T / DT)) + 1) * DT


REQUIRED = [
    "kind", "controller", "rms_error_rad", "max_error_rad", "final_error_rad",
    "rms_error_after_transient_rad", "max_error_after_transient_rad",
    "ee_rms_error_m", "ee_max_error_m", "exp_rate_per_s", "exp_rate_fit_r2",
    "exp_rate_window_s", "torque_rms_Nm", "torque_peak_Nm", "saturated_fraction", "diverged",
    "duration_s",
]


# ------------------------------------------------------------------ joint errors
def test_sinusoidal_error_rms_and_max():
    T = 4.0
    t = grid(T)
    A = np.array([0.1, 0.05, 0.02])  # [rad]
    f = np.array([1.0, 2.0, 3.0])  # [Hz], whole periods in [0, 4] and [1, 4]
    e = A * np.sin(2 * np.pi * f * t[:, None])
    m = compute_metrics(make_rollout(t, e=e), transient=1.0)
    # The trapezoidal rule is exact (to rounding) for trigonometric polynomials sampled
    # uniformly over whole periods with more than 2 samples per period: |e|^2 averages to
    # sum A_i^2 / 2, each e_i^2 to A_i^2 / 2.
    np.testing.assert_allclose(m["rms_error_rad"], np.sqrt(np.sum(A**2) / 2), rtol=1e-12)
    np.testing.assert_allclose(m["rms_error_per_dof_rad"], A / np.sqrt(2), rtol=1e-12)
    np.testing.assert_allclose(m["rms_error_after_transient_rad"],
                               np.sqrt(np.sum(A**2) / 2), rtol=1e-12)
    # max |e_i| = A_i, up to the grid missing the crest by at most DT/2:
    # A (1 - cos(2 pi f DT / 2)) <= A (pi f DT)^2 / 2
    tol = A * (np.pi * f * DT) ** 2 / 2 + 1e-15
    assert np.all(np.abs(np.array(m["max_error_per_dof_rad"]) - A) <= tol)
    # the norm is at most |A| and at least the largest single amplitude
    assert A[0] - tol[0] <= m["max_error_rad"] <= np.linalg.norm(A)
    assert m["duration_s"] == pytest.approx(T, abs=1e-12)


def test_default_transient_and_after_transient_window():
    T = 4.0
    t = grid(T)
    # a large error during the first 0.5 s, a small sinusoid afterwards
    e = np.where(t[:, None] < 0.5, 1.0, 0.0) + 0.01 * np.sin(2 * np.pi * t[:, None]) * [1, 0, 0]
    m = compute_metrics(make_rollout(t, e=e))
    assert m["transient_s"] == pytest.approx(min(1.0, 0.2 * T))  # the documented default
    # after the transient only the 0.01 rad sinusoid remains (max within the crest error)
    assert m["max_error_after_transient_rad"] == pytest.approx(0.01, rel=1e-4)
    assert m["max_error_rad"] > 1.0  # the transient is in the whole-run max
    assert m["rms_error_rad"] > 10 * m["rms_error_after_transient_rad"]


def test_final_error_is_rms_over_last_five_percent():
    T = 4.0
    t = grid(T)
    c = np.array([0.003, -0.004, 0.0])
    e = np.where(t[:, None] >= 3.5, c, 0.2)  # constant c over the last 0.5 s (> 5% = 0.2 s)
    m = compute_metrics(make_rollout(t, e=e))
    assert m["final_error_rad"] == pytest.approx(np.linalg.norm(c), rel=1e-12)
    assert m["last_error_rad"] == pytest.approx(np.linalg.norm(c), rel=1e-12)
    assert m["final_window_s"][0] == pytest.approx(T - 0.05 * T, abs=DT)


def test_end_effector_error():
    t = grid(3.0)
    s = np.abs(np.sin(2 * np.pi * t))[:, None]
    offset = s * [0.003, 0.004, 0.0]  # |offset| = 0.005 |sin| [m]
    m = compute_metrics(make_rollout(t, ee_offset=offset))
    # |sin| sampled over whole periods: mean of sin^2 = 1/2 exactly (trapezoid, periodic)
    assert m["ee_rms_error_m"] == pytest.approx(0.005 / np.sqrt(2), rel=1e-12)
    assert m["ee_max_error_m"] == pytest.approx(0.005, rel=1e-12)  # crest at t = 0.25 s


# ------------------------------------------------------------------ exponential rate
@pytest.mark.parametrize("rate", [0.5, 2.0, 8.0])
def test_exponential_rate_of_decay_plus_floor(rate):
    T = 10.0
    t = grid(T)
    floor = 1e-8
    W = 3.0 * np.exp(-rate * t) + floor
    fit = fit_exponential_rate(t, W)
    if rate == 0.5:
        # W falls only to 0.02 in 10 s: less than a decade below 10% of its peak before the
        # end of the run; nothing is extrapolated (that would depend on the run's length)
        assert math.isnan(fit.rate) and "run longer" in fit.reason
        return
    lam, r2, window = fit  # unpacks as (rate, r2, window)
    # from 10^-1 to 10^-5 of the peak: W(t_a)/W(t_b) of a pure exponential gives the rate
    # exactly; the floor 1e-8 adds at most 1e-8 / 3e-5 to W(t_b), i.e. 3e-4 / ln(1e4) relative
    assert abs(lam - rate) <= 1e-4 * rate
    assert r2 > 0.999999
    assert abs(window[0] - np.log(10.0) / rate) <= 2 * DT  # first crossings, one sample either
    assert abs(window[1] - np.log(1e5) / rate) <= 2 * DT  # way of the exact time
    assert fit.reason is None


def test_exponential_rate_starts_after_the_peak():
    t = grid(6.0)
    # W rises (a start with a velocity error only) until 0.2 s, then decays at rate 3
    W = np.where(t < 0.2, t / 0.2, np.exp(-3.0 * (t - 0.2))) + 1e-10
    fit = fit_exponential_rate(t, W)
    assert fit.window[0] == pytest.approx(0.2 + np.log(10.0) / 3.0, abs=2 * DT)
    assert fit.rate == pytest.approx(3.0, rel=1e-4)  # exact but for the floor 1e-10


def test_rate_of_the_critically_damped_linear_loop_is_the_documented_figure():
    """e'' + 40 e' + 400 e = 0 from rest at e(0) = 1: W = 200 (1 + 40 t + 800 t^2) exp(-40 t).
    The asymptotic rate is 40 1/s; the metric, the mean rate from 10^-1 to 10^-5 of the peak,
    is the value computed here from the closed form, 32.80 1/s, as documented."""
    from scipy.optimize import brentq

    def w(x):
        return (1.0 + 40.0 * x + 800.0 * x * x) * np.exp(-40.0 * x)

    ta, tb = brentq(lambda x: w(x) - 1e-1, 0.0, 1.0), brentq(lambda x: w(x) - 1e-5, 0.0, 1.0)
    expected = np.log(1e4) / (tb - ta)
    assert expected == pytest.approx(32.80, abs=0.01)
    t = np.arange(0.0, 2.0, 1e-5)
    fit = fit_exponential_rate(t, 200.0 * w(t))
    # sampled at 10 us: the first crossings are late by < 1e-5 s, the slope there is ~35 1/s,
    # so W(t_a) and W(t_b) are off by < 4e-4 relative: ln(W_a / W_b) changes by < 1e-4 / 9.2
    assert fit.rate == pytest.approx(expected, rel=1e-4)


def test_exponential_rate_on_a_given_window():
    t = grid(4.0)
    phi = np.where(t <= 2.0, np.exp(-t), np.exp(-2.0 - 5.0 * (t - 2.0)))
    lam, r2, window = fit_exponential_rate(t, phi, window=(0.0, 1.9))
    # log phi is exactly linear there: the slope is exact up to rounding (~1e-13)
    assert lam == pytest.approx(1.0, abs=1e-9)
    assert r2 == pytest.approx(1.0, abs=1e-12)
    assert window[0] == 0.0 and window[1] == pytest.approx(1.9, abs=DT)
    lam2, _, _ = fit_exponential_rate(t, phi, window=(2.1, 3.0))
    assert lam2 == pytest.approx(5.0, abs=1e-9)
    m = compute_metrics(make_rollout(t, phi=phi), exp_window=(2.1, 3.0))
    assert m["exp_rate_per_s"] == pytest.approx(5.0, abs=1e-9)


@pytest.mark.parametrize("phi_value", [0.0, 1e-30])
def test_flat_phi_gives_nan_with_reason(phi_value):
    t = grid(2.0)
    phi = np.full(t.size, phi_value)  # exact tracking from a matched start (Remark 10)
    fit = fit_exponential_rate(t, phi)
    assert math.isnan(fit.rate) and math.isnan(fit.r2)
    assert all(math.isnan(x) for x in fit.window)
    assert fit.reason and ("floor" in fit.reason or "zero" in fit.reason)
    m = compute_metrics(make_rollout(t, phi=phi))
    assert math.isnan(m["exp_rate_per_s"])
    assert m["exp_rate_note"] == fit.reason


def test_noisy_floor_only_gives_nan():
    t = grid(2.0)
    rng = np.random.default_rng(0)
    phi = 1e-12 * (1 + 0.5 * rng.random(t.size))  # a floor with noise, no decay
    fit = fit_exponential_rate(t, phi)
    assert math.isnan(fit.rate) and "floor" in fit.reason


def test_growing_phi_gives_nan_with_reason():
    t = grid(2.0)
    fit = fit_exponential_rate(t, 1e-3 * np.exp(3 * t))
    assert math.isnan(fit.rate)
    assert "grows" in fit.reason


# ------------------------------------------------------------------ torques
def test_torque_rms_peak_and_saturation():
    t = grid(0.999)  # 1000 samples
    n = t.size
    tau = np.tile([10.0, -20.0, 2.0], (n, 1))
    tau[100:400, 1] = -EFFORT[1]  # clipped at the limit on joint b for 300 samples
    tau[600:700, 2] = EFFORT[2] * (1 - 1e-12)  # at the limit to rounding: saturated
    tau[800:900, 0] = 0.999 * EFFORT[0]  # close but below: not saturated
    m = compute_metrics(make_rollout(t, torque=tau))
    assert m["saturated_fraction"] == pytest.approx(400 / n, abs=1e-15)
    np.testing.assert_allclose(m["saturated_fraction_per_joint"], [0.0, 300 / n, 100 / n],
                               atol=1e-15)
    assert m["torque_peak_Nm"] == pytest.approx(0.999 * EFFORT[0])
    np.testing.assert_allclose(m["torque_peak_per_joint_Nm"],
                               [0.999 * EFFORT[0], EFFORT[1], EFFORT[2]], rtol=1e-12)
    # RMS of a constant vector is its norm (trapezoid of a constant is exact)
    const = compute_metrics(make_rollout(t, torque=np.tile([3.0, 4.0, 0.0], (n, 1))))
    assert const["torque_rms_Nm"] == pytest.approx(5.0, rel=1e-12)
    np.testing.assert_allclose(const["torque_rms_per_joint_Nm"], [3, 4, 0], rtol=1e-12)
    assert const["saturated_fraction"] == 0.0


def test_effort_limits_from_parameter_and_unlimited_joints():
    t = grid(0.999)
    tau = np.tile([5.0, 5.0, 5.0], (t.size, 1))
    # a parameter overrides the meta: 5 N m limits saturate every joint all the time
    m = compute_metrics(make_rollout(t, torque=tau), effort_limit=5.0)
    assert m["saturated_fraction"] == 1.0
    # None in the meta (how the runner writes an infinite limit) never saturates
    meta = {"robot": {"name": "toy", "joint_names": ["a", "b", "c"], "effort_limit": [None] * 3}}
    assert compute_metrics(make_rollout(t, torque=tau, meta=meta))["saturated_fraction"] == 0.0
    # no limits anywhere: NaN with a note
    m = compute_metrics(make_rollout(t, torque=tau, meta={"robot": {"name": "toy"}}))
    assert math.isnan(m["saturated_fraction"]) and "no effort limits" in m["saturation_note"]


# ------------------------------------------------------------------ metadata, format
def test_diverged_flag_and_reason_pass_through():
    t = grid(1.0)
    reason = "joint error 3.2 rad exceeded the bound 3.14 rad at t = 0.9 s: diverged"
    m = compute_metrics(make_rollout(t, meta={"diverged": True, "reason": reason}))
    assert m["diverged"] is True and m["diverged_reason"] == reason
    assert compute_metrics(make_rollout(t))["diverged"] is False


def test_result_is_flat_json_with_required_keys():
    t = grid(2.0)
    m = compute_metrics(make_rollout(t, phi=np.exp(-2 * t) + 1e-9))
    for key in REQUIRED:
        assert key in m
    assert m["controller"] == "augmented_pd"
    back = json.loads(json.dumps(m))
    assert set(back) == set(m)
    for v in m.values():
        assert v is None or isinstance(v, (bool, int, float, str, list))


# ------------------------------------------------------------------ bad input
def test_bad_inputs_raise_results_errors():
    t = grid(1.0)
    good = make_rollout(t)
    with pytest.raises(ResultsError, match="shorter than the run"):
        compute_metrics(good, transient=2.0)
    with pytest.raises(ResultsError, match="transient"):
        compute_metrics(good, transient=-1.0)
    # one metrics function for every space: an attitude rollout is measured, not refused
    assert compute_metrics(make_rollout(t, meta={"kind": "attitude"}))["kind"] == "attitude"
    with pytest.raises(ResultsError, match=r"lacks arrays \['e'"):
        compute_metrics(Rollout(arrays={"t": t, "phi": np.zeros(t.size)}, meta={}))
    with pytest.raises(ResultsError, match="one per joint"):
        compute_metrics(good, effort_limit=[1.0, 2.0])
    with pytest.raises(ResultsError, match="> 0"):
        compute_metrics(good, effort_limit=0.0)
    with pytest.raises(ResultsError, match="window"):
        compute_metrics(good, exp_window=(1.0, 0.5))
    with pytest.raises(ResultsError, match="does not overlap"):
        compute_metrics(good, exp_window=(5.0, 6.0))
    with pytest.raises(ResultsError, match="strictly increasing"):
        fit_exponential_rate(np.array([0.0, 1.0, 1.0]), np.ones(3))
    with pytest.raises(ResultsError, match="same length"):
        fit_exponential_rate(t, np.ones(3))
    with pytest.raises(ResultsError, match="Rollout"):
        compute_metrics({"t": t})


def test_a_run_that_ends_before_w_total_falls_four_decades_says_run_longer():
    """W still falls fast at the end (no floor in the tail: it more than halves across it) but
    stops at 9e-4 of its peak, short of the 1e-5 the rate is measured to: not a divergence."""
    t = np.linspace(0.0, 10.0, 2001)
    W = np.exp(-0.5 * t - 0.5 * np.maximum(t - 8.0, 0.0) ** 2)
    fit = fit_exponential_rate(t, W)
    assert math.isnan(fit.rate)
    assert "run longer" in fit.reason and "diverging" not in fit.reason
