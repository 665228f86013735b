r"""Metrics of a finished run in any configuration space, computed only from its Rollout.

On the grid t_0 < ... < t_N-1 (T = t_N-1 - t_0), time averages are trapezoidal:
RMS(x) = sqrt((1/T) int |x|^2 dt). With e = q (-) r and ``error`` = |e| = dist(q, r) [rad]:
``rms_error_rad`` = RMS(|e|), ``max_error_rad`` = max |e|, per dof RMS(e_i) and max |e_i|, the
same after the transient (t >= t_0 + transient, default min(1 s, 0.2 T)); ``final_error_rad``
= RMS(|e|) over the last 5% (at least the last sample), ``last_error_rad`` = |e(t_N-1)|.
End effector: |ee_pos - ee_pos_ref| [m]; along an end-effector reference, against the target
path, that error [mm] and the orientation error, the angle of R_ref^T R [deg]: RMS over the run,
max after the transient and final (``ee_{rms,max_after_transient,final}_{position,orientation}_
error_{mm,deg}``). Convergence rate of W_total (Appendix B: non-increasing):

    lambda = ln(W(t_a) / W(t_b)) / (t_b - t_a),   t_a, t_b the first samples after the peak
    with W <= 10^-1 W_peak and W <= max(10^-5 W_peak, 10 x floor),

floor = median of W over the last 10% of the run (0 if W still halves across that tail);
``exp_rate_fit_r2`` is the R^2 of a line through ln W on [t_a, t_b]; with ``exp_window``, the
least-squares slope of ln W there (docs/metrics.md). Torque: RMS(|tau|), max |tau_i|, per joint;
``saturated_fraction``: steps with some |tau_i| >= effort_limit_i (1 - 1e-9). What cannot be
computed is NaN with a ``*_note`` saying why.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from manitrack.errors import ResultsError
from manitrack.rollout import Rollout

__all__ = ["ExponentialFit", "adaptive_summary", "compute_metrics", "fit_exponential_rate",
           "time_rms"]

SATURATION_RTOL = 1e-9  # |tau| >= limit (1 - 1e-9) counts as saturated
FINAL_FRACTION = 0.05  # final error: RMS over the last 5% of the run
FLOOR_FRACTION = 0.10  # floor of W_total: its median over the last 10% of the run
TOP_DECADES = 1  # the rate is measured from where W_total is 10^-1 of its peak ...
BOTTOM_DECADES = 5  # ... to 10^-5 of its peak ...
FLOOR_FACTOR = 10.0  # ... or to 10 x its floor, whichever comes first


# ---------------------------------------------------------------------- time averages
def _rms(x2: np.ndarray, w: tuple[np.ndarray, float]) -> np.ndarray:
    """sqrt of the time average of x2 (N,) or (k, N), squared, time last, with weights w."""
    return np.sqrt(x2 @ w[0] / w[1])


def _windows(t: np.ndarray, transient: float = 0.0) -> dict[str, tuple]:
    """(samples, weights) of the whole run, of its part after the transient and of its last
    FINAL_FRACTION (at least the last sample), as slices (t is increasing)."""
    out = {}
    for key, start in (("", t[0]), ("_after_transient", t[0] + transient),
                       ("final", t[-1] - FINAL_FRACTION * (t[-1] - t[0]))):
        s = t[int(np.searchsorted(t, start)):]
        out[key] = (slice(t.size - s.size, None), (np.ones(1), 1.0) if s.size == 1 else
                    (np.convolve(np.diff(s), [0.5, 0.5]), float(s[-1] - s[0])))
    return out


def time_rms(t: np.ndarray, x: np.ndarray, *, final: bool = False) -> float:
    """RMS(x) over the run (module docstring), or over its last 5% with ``final``."""
    t, x = np.asarray(t, float), np.asarray(x, float)
    sel, w = _windows(t)["final" if final else ""]
    return float(_rms(x[sel] ** 2, w))


# ---------------------------------------------------------------------- exponential fit
@dataclass(frozen=True)
class ExponentialFit:
    """Result of :func:`fit_exponential_rate`; unpacks as ``rate, r2, window = fit``."""

    rate: float  # lambda [1/s], W ~ W_0 exp(-lambda t) (NaN when nothing could be fitted)
    r2: float  # coefficient of determination of the line through log(W) (NaN likewise)
    window: tuple[float, float]  # (t_a, t_b) [s], first and last sample used (NaNs: none)
    reason: str | None = None  # why rate is NaN (None when it is not)
    note: str | None = None  # how the window was chosen, when that is worth knowing
    floor: float = float("nan")  # floor of W that chose the window (NaN: window given)

    def __iter__(self) -> Iterator[Any]:
        return iter((self.rate, self.r2, self.window))


def _no_fit(reason: str, floor: float = float("nan")) -> ExponentialFit:
    return ExponentialFit(np.nan, np.nan, (np.nan, np.nan), reason, None, floor)


def _line_fit(t: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Least-squares slope of y(t) and the R^2 of the line (0 for a constant y)."""
    dt, dy = t - t.mean(), y - y.mean()
    sxy, syy = float(dt @ dy), float(dy @ dy)
    return sxy / float(dt @ dt), sxy * sxy / (float(dt @ dt) * syy) if syy > 0 else 0.0


def fit_exponential_rate(
    t: np.ndarray,
    W: np.ndarray,
    window: Sequence[float] | None = None,
) -> ExponentialFit:
    r"""The convergence rate lambda [1/s] of a decaying positive signal (W_total), its R^2 and
    window (module docstring), or with ``window=(t_a, t_b)`` [s] the least-squares slope of ln W
    over the samples there with W > 0. NaN with a ``reason`` when there is nothing to measure
    (fewer than 3 samples, no decade of decay before the floor, a growing W); bad input raises
    :class:`~manitrack.errors.ResultsError`.
    """
    t, W = np.asarray(t, dtype=float), np.asarray(W, dtype=float)
    if t.ndim != 1 or W.shape != t.shape:
        raise ResultsError(f"t {t.shape} and W {W.shape} must be 1-D arrays of the same length")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ResultsError("t must be finite and strictly increasing [s]")
    if t.size < 3:
        return _no_fit(f"only {t.size} samples: an exponential fit needs at least 3")
    if window is not None:
        try:
            ta, tb = (float(x) for x in window)
        except (TypeError, ValueError) as exc:
            raise ResultsError(f"window must be (t_start, t_end) [s], got {window!r}") from exc
        if not (np.isfinite(ta) and np.isfinite(tb) and ta < tb):
            raise ResultsError(f"window must be finite with t_start < t_end [s], got {window!r}")
        if tb < t[0] or ta > t[-1]:
            raise ResultsError(
                f"window [{ta:g}, {tb:g}] s does not overlap the run [{t[0]:g}, {t[-1]:g}] s")
        sel = (t >= ta) & (t <= tb) & np.isfinite(W) & (W > 0)
        if np.count_nonzero(sel) < 3:
            return _no_fit(
                f"fewer than 3 samples with W > 0 in the window [{ta:g}, {tb:g}] s: "
                "widen the window"
            )
        slope, r2 = _line_fit(t[sel], np.log(W[sel]))
        return ExponentialFit(-slope, r2, (float(t[sel][0]), float(t[sel][-1])), None,
                              "window given by the user")

    finite = np.isfinite(W)
    if not finite.any():
        return _no_fit("W_total is not finite anywhere")
    tail = t >= t[-1] - FLOOR_FRACTION * (t[-1] - t[0])
    tail_vals = W[tail & finite]
    floor = float(np.median(tail_vals)) if tail_vals.size else float("nan")
    if not np.isfinite(floor):
        return _no_fit("W_total is not finite at the end of the run (diverged?)")
    half = tail_vals.size // 2
    if half and np.median(tail_vals[:half]) > 2.0 * np.median(tail_vals[half:]):
        floor = 0.0  # still falling by 2x within the tail: no floor reached yet
    k0 = int(np.nanargmax(np.where(finite, W, -np.inf)))
    peak = float(W[k0])
    if peak <= 0:
        return _no_fit("W_total is zero throughout: exact tracking, nothing to measure", floor)
    first = float(W[finite][0])
    if tail[k0] and peak >= 10.0 * first:
        return _no_fit(
            f"W_total grows from {first:.3g} to {peak:.3g} at t = {t[k0]:.4g} s, near the end "
            "of the run: not converging (diverging?), nothing to measure", floor)
    top = peak * 10.0**-TOP_DECADES
    bottom = max(peak * 10.0**-BOTTOM_DECADES, FLOOR_FACTOR * floor)
    if bottom > 0.1 * top:
        return _no_fit(
            f"W_total falls less than a decade below {top:.3g} (10% of its peak) before its "
            f"floor {floor:.3g} (median of the last 10% of the run): it starts at its floor "
            "(e.g. exact tracking, Remark 10) or the run ends before it decays; run longer or "
            "pass a window", floor)
    after = W[k0:]
    ka = k0 + int(np.argmax(~(after > top)))
    below = np.flatnonzero(~(W[ka:] > bottom))
    note = (f"ln(W(t_a)/W(t_b))/(t_b - t_a): W_total from {TOP_DECADES} to {BOTTOM_DECADES} "
            f"decades below its peak (or {FLOOR_FACTOR:g} x its floor)")
    if not after[ka - k0] <= top:
        return _no_fit(f"W_total does not decay after its peak at t = {t[k0]:.4g} s "
                       "(growing: diverging run?)", floor)
    if below.size == 0:
        return _no_fit(
            f"W_total falls to {W[-1] / peak:.3g} of its peak by the end of the run, not to "
            f"{bottom / peak:.3g}: run longer or pass a window", floor)
    kb = ka + int(below[0])
    if kb - ka < 2 or not W[kb] > 0:
        return _no_fit(
            f"W_total falls from {top:.3g} to {bottom:.3g} within {kb - ka} samples: too fast "
            "to measure on this grid (log at a finer step, or pass a window)", floor)
    rate = float(np.log(W[ka] / W[kb]) / (t[kb] - t[ka]))
    _, r2 = _line_fit(t[ka:kb + 1], np.log(np.maximum(W[ka:kb + 1], 1e-300)))
    return ExponentialFit(rate, r2, (float(t[ka]), float(t[kb])), None, note, floor)


# ---------------------------------------------------------------------- rollout checks
def _effort_limits(rollout: Rollout, nv: int, effort_limit: Any) -> tuple[np.ndarray | None, str]:
    raw = rollout.meta.get("effort_limit") or (rollout.meta.get("robot") or {}).get(
        "effort_limit")
    if effort_limit is None and raw is None:
        return None, "no effort limits (none in rollout.meta, none passed)"
    source = "parameter" if effort_limit is not None else "rollout.meta (the plant's effort limits)"
    lim = (np.asarray(effort_limit, dtype=float) if effort_limit is not None
           else np.array([np.inf if x is None else float(x) for x in raw], dtype=float))
    lim = np.full(nv, float(lim)) if lim.ndim == 0 else lim
    if lim.shape != (nv,):
        raise ResultsError(f"effort limits have shape {lim.shape}, expected ({nv},): one per "
                           f"joint ({source})")
    if np.any(np.isnan(lim)) or np.any(lim <= 0):
        raise ResultsError(f"effort limits must be > 0 [N m] (inf: unlimited), got {lim} "
                           f"({source})")
    return lim, source


def _floats(a: np.ndarray) -> list[float]:
    return [float(x) for x in np.asarray(a).ravel()]


# ---------------------------------------------------------------------- the metrics
def compute_metrics(
    rollout: Rollout,
    *,
    transient: float | None = None,  # [s]; default min(1 s, 20% of the run)
    effort_limit: float | Sequence[float] | None = None,  # [N m]; default from rollout.meta
    exp_window: Sequence[float] | None = None,  # [s] (t_a, t_b); default chosen automatically
) -> dict[str, Any]:
    """A flat, JSON-serialisable dict of metrics of a run in any space (module docstring).

    Raises :class:`~manitrack.errors.ResultsError` for a rollout that lacks the arrays of the
    schema or is inconsistent, and for a transient that does not leave part of the run.
    """
    if not isinstance(rollout, Rollout):
        raise ResultsError(f"compute_metrics needs a Rollout, got {type(rollout).__name__}")
    missing = [k for k in ("t", "e", "phi", "torque") if k not in rollout.arrays]
    if missing:
        raise ResultsError(
            f"the rollout lacks arrays {missing} (it has {sorted(rollout.arrays)}): was it "
            "written by manitrack.simulate?")
    t, e, phi, tau = (np.asarray(rollout.arrays[k], float) for k in ("t", "e", "phi", "torque"))
    if t.ndim != 1 or t.size < 2:
        raise ResultsError(f"the rollout needs at least 2 time samples, it has {t.size}")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ResultsError("rollout t must be finite and strictly increasing [s]")
    if e.ndim != 2 or tau.shape != e.shape or phi.shape != t.shape:
        raise ResultsError(
            f"inconsistent rollout shapes: e {e.shape}, torque {tau.shape} (both (N, nv)), "
            f"phi {phi.shape} (N,)")
    nv = e.shape[1]
    T = float(t[-1] - t[0])
    transient = min(1.0, 0.2 * T) if transient is None else transient
    try:
        transient = float(transient)
    except (TypeError, ValueError) as exc:
        raise ResultsError(f"transient must be a time [s], got {transient!r}") from exc
    if not (np.isfinite(transient) and 0.0 <= transient < T):
        raise ResultsError(
            f"transient {transient!r} s must be >= 0 and shorter than the run ({T:g} s): pass a "
            "smaller transient")
    lim, lim_source = _effort_limits(rollout, nv, effort_limit)

    meta = rollout.meta
    robot_meta = meta.get("robot") or {}
    names = meta.get("dof_names") or robot_meta.get("joint_names") or [f"dof{i}"
                                                                        for i in range(nv)]
    out: dict[str, Any] = {
        "kind": meta.get("kind", "joint"), "controller": meta.get("controller"),
        "label": meta.get("label"), "robot": robot_meta.get("name"), "dof_names": list(names),
        "n_samples": int(t.size), "duration_s": T, "transient_s": transient,
        "diverged": rollout.diverged, "diverged_reason": meta.get("reason")}

    # errors: |e| = dist(q, r), the logged ``error``
    e_norm = (np.asarray(rollout.error, dtype=float) if "error" in rollout.arrays
              else np.linalg.norm(e, axis=1))
    win = _windows(t, transient)
    (after, w_after), (final, w_final), w = win["_after_transient"], win["final"], win[""][1]
    abs_e, tau = np.abs(e.T, order="C"), tau.T.copy()  # (nv, N): reductions along rows
    for window, (sel, ws) in list(win.items())[:2]:
        for unit, x, number in (("rad", e_norm, float), ("per_dof_rad", abs_e, _floats)):
            out[f"rms_error{window}_{unit}"] = number(_rms(x[..., sel] ** 2, ws))
            out[f"max_error{window}_{unit}"] = number(np.max(x[..., sel], axis=-1))
    out["final_error_rad"] = float(_rms(e_norm[final] ** 2, w_final))
    out["final_window_s"] = [float(t[final][0]), float(t[-1])]
    out["last_error_rad"] = float(e_norm[-1])

    # end effector (the difference time last: a sum over its 3 rows)
    a = rollout.arrays
    has_ee = "ee_pos" in a and "ee_pos_ref" in a
    d = (np.sqrt(np.sum((np.asarray(a["ee_pos"]) - a["ee_pos_ref"]).T ** 2, axis=0))
         if has_ee else np.full(t.size, np.nan))
    out.update(ee_rms_error_m=float(_rms(d**2, w)), ee_max_error_m=float(np.max(d)),
               ee_rms_error_after_transient_m=float(_rms(d[after] ** 2, w_after)),
               ee_note=None if has_ee else "the rollout has no ee_pos / ee_pos_ref arrays")
    if "ee_quat_ref" in a:  # a run along an end-effector reference: its pose errors
        missing = [k for k in ("ee_pos", "ee_pos_ref", "ee_quat") if k not in a]
        if missing:
            raise ResultsError(f"end-effector pose metrics need arrays {missing} in the rollout")
        rot = np.degrees(quaternion_angle(np.asarray(a["ee_quat_ref"], float),
                                          np.asarray(a["ee_quat"], float)))
        for name, x, unit in (("position", 1e3 * d, "mm"), ("orientation", rot, "deg")):
            out[f"ee_rms_{name}_error_{unit}"] = float(_rms(x**2, w))
            out[f"ee_max_{name}_error_after_transient_{unit}"] = float(np.max(x[after]))
            out[f"ee_final_{name}_error_{unit}"] = float(_rms(x[final] ** 2, w_final))

    # convergence rate of W_total (phi where a rollout has no W_total)
    W = np.asarray(rollout.W_total, dtype=float) if "W_total" in rollout.arrays else phi
    fit = fit_exponential_rate(t, W, exp_window)
    out.update(exp_rate_per_s=float(fit.rate), exp_rate_fit_r2=float(fit.r2),
               exp_rate_window_s=_floats(fit.window),
               exp_rate_note=fit.reason if fit.reason is not None else fit.note,
               W_total_floor=float(fit.floor), phi_initial=float(phi[0]))

    # torques
    tau2, abs_tau = tau**2, np.abs(tau)
    out["torque_rms_Nm"] = float(_rms(np.sum(tau2, axis=0), w))
    out["torque_peak_Nm"] = float(np.max(abs_tau))
    out["torque_rms_per_joint_Nm"] = _floats(_rms(tau2, w))
    out["torque_peak_per_joint_Nm"] = _floats(np.max(abs_tau, axis=1))
    if lim is None:
        out["saturated_fraction"] = float("nan")
        out["saturated_fraction_per_joint"] = [float("nan")] * nv
        out["saturation_note"] = lim_source
    else:
        sat = abs_tau >= lim[:, None] * (1.0 - SATURATION_RTOL)
        out["saturated_fraction"] = float(np.mean(np.any(sat, axis=0)))
        out["saturated_fraction_per_joint"] = _floats(np.mean(sat, axis=1))
        out["saturation_note"] = f"effort limits from {lim_source}"
    return out


# ---------------------------------------------------------------------- rotations
def quaternion_angle(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Rotation angle [rad] of q1^-1 q2 for unit quaternions (N, 4), (qw, qx, qy, qz).

    scipy's ``Rotation.magnitude``, 2 atan2(|vec(q1^* q2)|, |w(q1^* q2)|): accurate near zero
    (where 2 acos(w) is not), and the same for q and -q.
    """
    R1, R2 = (Rotation.from_quat(q, scalar_first=True) for q in (q1, q2))
    return (R1.inv() * R2).magnitude()


# ---------------------------------------------------------------------- adaptive-pd
def adaptive_summary(rollout: Rollout) -> dict[str, Any]:
    """Summary keys of one adaptive run (empty for the other laws), from its ``theta_hat``,
    ``projection_active`` and the controller's description in the metadata.

    ``payload_mass_estimate_kg`` and ``payload_com_estimate_m`` (final values, in the
    adaptation frame) for ``--adapt payload`` (and ``payload_mass_true_kg``, the plant's, when the
    experiment says it); ``link_mass_estimates_kg`` for ``--adapt all``; and, for both, whether
    the physical-consistency projection was active and how often.
    """
    if "theta_hat" not in rollout.arrays or len(rollout) == 0:
        return {}
    cfg = rollout.meta.get("controller_config") or {}
    theta = rollout.theta_hat[-1]
    active = rollout.arrays.get("projection_active")
    out: dict = {"adapt": cfg.get("adapt"),
                 "projection_active": None if active is None else bool(active.any()),
                 "projection_active_steps": None if active is None else int(active.sum())}
    if cfg.get("adapt") == "payload":
        m = float(theta[0])
        out["payload_mass_estimate_kg"] = m
        out["payload_com_estimate_m"] = (theta[1:4] / m).tolist() if m > 1e-9 else None
        out["adapt_frame"] = cfg.get("adapt_frame")
        true = (rollout.meta.get("experiment") or {}).get("payload")  # [kg] at the EE
        if true is not None:
            out["payload_mass_true_kg"] = float(true)
    else:
        names = cfg.get("parameters") or []
        out["link_mass_estimates_kg"] = {names[k].rsplit(".", 1)[0]: float(theta[k])
                                         for k in range(0, min(len(theta), len(names)), 10)}
    return out
