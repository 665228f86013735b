r"""Gains for the joint-space laws, their validation, and a discrete-time stability check.

Two unit conventions, because the two laws place the gains differently:

* ``"torque"`` gains (augmented PD, PD + gravity): f_PD = -Kp e - Kd edot, with Kp [N m / rad]
  and Kd [N m s / rad] (Theorem 4.1, eq. 5.1).
* ``"acceleration"`` gains (computed torque, Remark 11): u = r_ddot - Kp e - Kd edot, with
  Kp [1/s^2] and Kd [1/s]; the torque is M(q) u + C(q, qdot) qdot + g(q).
"""

from __future__ import annotations

import functools
import warnings
from dataclasses import dataclass

import numpy as np

from manitrack.arrays import as_matrix
from manitrack.arrays import readonly as _ro
from manitrack.errors import GainError
from manitrack.errors import positive as _positive

#: a finite number > 0, else a GainError naming it, its unit and a hint
positive = functools.partial(_positive, error=GainError)
UNITS = {"torque": ("N m/rad", "N m s/rad"), "acceleration": ("1/s^2", "1/s")}


@dataclass(frozen=True)
class Gains:
    """Symmetric positive definite Kp and Kd, in ``units`` ("torque" or "acceleration")."""

    kp: np.ndarray
    kd: np.ndarray
    units: str
    joint_names: tuple[str, ...]

    def __post_init__(self) -> None:
        if self.units not in UNITS:
            raise GainError(f"gain units must be one of {sorted(UNITS)}, got {self.units!r}")
        names = tuple(self.joint_names)
        object.__setattr__(self, "joint_names", names)
        object.__setattr__(self, "kp", _ro(as_matrix("Kp", self.kp, names)))
        object.__setattr__(self, "kd", _ro(as_matrix("Kd", self.kd, names)))

    @property
    def diagonal(self) -> bool:
        return all(np.array_equal(K, np.diag(np.diag(K))) for K in (self.kp, self.kd))

    def describe(self) -> dict:
        kp_u, kd_u = UNITS[self.units]
        return {"units": self.units, "kp": self.kp.tolist(), "kd": self.kd.tolist(),
                "kp_unit": kp_u, "kd_unit": kd_u}


def natural_frequency_gains(
    robot,
    omega_n: float,  # [rad/s]
    zeta: float = 1.0,
    *,
    units: str = "torque",
    q_nominal: np.ndarray | None = None,
    structure: str = "diagonal",
    armature: np.ndarray | float = 0.0,  # [kg m^2] per joint, added to M
) -> Gains:
    """Gains from a natural frequency and damping ratio.

    Acceleration gains: Kp = omega_n^2 I, Kd = 2 zeta omega_n I. Torque gains: Kp = omega_n^2 S,
    Kd = 2 zeta omega_n S, S = M(q_nom) + diag(armature) at ``q_nominal`` (default the home):
    its diagonal (``structure="diagonal"``, independent joint gains, the fastest kernels) or the
    full matrix (``"full"``: the linearised error dynamics at q_nom are then exactly
    e'' + 2 zeta omega_n e' + omega_n^2 e = 0). ``armature``: the inertia h D that the laws add
    when they invert an implicit-damping step (:mod:`manitrack.controllers.joint`).
    """
    if structure not in ("diagonal", "full"):
        raise GainError(f"structure must be 'diagonal' or 'full', got {structure!r}")
    positive(omega_n, "natural frequency", "[rad/s]")
    positive(zeta, "damping ratio")
    n = robot.nv
    scale = np.eye(n)  # acceleration gains (Gains refuses an unknown unit)
    if units == "torque":
        q_nom = robot.q_home if q_nominal is None else robot.check_configuration(q_nominal)
        scale = robot.mass_matrix(q_nom) + np.diag(np.broadcast_to(armature, (n,)))
        if structure == "diagonal":
            scale = np.diag(np.diag(scale))
    return Gains(omega_n**2 * scale, 2 * zeta * omega_n * scale, units, robot.joint_names)


# ---------------------------------------------------------------------------------- stability


#: plant integrator name -> the scheme the stability check models (damping implicit or not)
SCHEMES = {
    None: "implicit-euler",  # both plants' default
    "euler": "implicit-euler",  # MuJoCo's Euler with eulerdamp (on by default)
    "implicitfast": "implicit-euler",  # same update here: the only velocity derivative is -D
    "semi-implicit-euler": "implicit-euler",  # PinocchioPlant, damping as armature h D
    "rk4": "rk4",
}


def integration_scheme(integrator: str | None) -> str:
    """The scheme a plant integrator uses for the linearised loop ("implicit-euler" or "rk4")."""
    try:
        return SCHEMES[integrator]
    except KeyError:
        raise GainError(f"unknown integrator {integrator!r}; choose from "
                        f"{', '.join(k for k in SCHEMES if k)}") from None


def _blocks(rows) -> np.ndarray:
    """``np.block`` over a stack: each block (..., a, b), the stack axes broadcast."""
    stack = np.broadcast_shapes(*(b.shape[:-2] for row in rows for b in row))
    return np.concatenate([np.concatenate([np.broadcast_to(b, stack + b.shape[-2:]) for b in row],
                                          axis=-1) for row in rows], axis=-2)


def closed_loop_matrix(
    mass: np.ndarray,
    kp: np.ndarray,
    kd: np.ndarray,
    *,
    dt_plant: float,
    steps_per_control: int = 1,
    damping: np.ndarray | None = None,
    delay: bool = False,
    scheme: str = "implicit-euler",
    ki: np.ndarray | None = None,
) -> np.ndarray:
    r"""Transition matrix of the linearised error dynamics over one control period.

    Plant step h = ``dt_plant`` as the plant integrates it (``scheme``): ``"implicit-euler"``
    (MuJoCo's Euler and implicitfast, PinocchioPlant): (M + h D) v+ = M v + h f, e+ = e + h v+;
    ``"rk4"``: classical Runge-Kutta on M v' = f - D v, e' = v. The feedback
    f = -Kp e - Kd v (- Ki z) (torque gains; Kd - D for a law cancelling D v) is held over
    T = ``steps_per_control`` h (zero-order hold); with ``ki`` the state has z+ = z + T e, with
    ``delay`` the torque applied is the one of the previous period (the feedforward cancels in
    the linearisation). The loop is stable iff the spectral radius is < 1. ``mass``, ``kp``,
    ``kd`` (and ``ki``) may be stacks (..., n, n): one matrix per configuration.
    """
    n, h = mass.shape[-1], dt_plant
    D = np.zeros((n, n)) if damping is None else np.asarray(damping, float)
    D = np.diag(D) if D.ndim == 1 else D
    eye, zero = np.eye(n), np.zeros((n, n))
    if scheme == "implicit-euler":  # (M + h D) v+ = M v + h f,  e+ = e + h v+
        Meff_inv = np.linalg.inv(mass + h * D)
        Avv = Meff_inv @ mass
        Phi, Gam = _blocks([[eye, h * Avv], [zero, Avv]]), _blocks([[h * h * Meff_inv],
                                                                    [h * Meff_inv]])
    elif scheme == "rk4":  # classical RK4 on x' = A x + B f, f constant over the step
        Minv = np.linalg.inv(mass)
        A, B = _blocks([[zero, eye], [zero, -Minv @ D]]), _blocks([[zero], [Minv]])
        terms = [np.eye(2 * n)]  # (h A)^k / k!, k = 0 .. 4
        for k in range(1, 5):
            terms.append(terms[-1] @ (h * A) / k)
        Phi, Gam = sum(terms), h * sum(t / (k + 1) for k, t in enumerate(terms[:4])) @ B
    else:
        raise GainError(f"unknown integration scheme {scheme!r}; choose implicit-euler or rk4")
    Phi_k, Gam_k = Phi, Gam  # one plant step, then the period's other steps
    for _ in range(steps_per_control - 1):
        Gam_k = Phi @ Gam_k + Gam
        Phi_k = Phi @ Phi_k
    K = _blocks([[kp, kd]])
    if ki is not None:
        # x = [e, v, z]: z+ = z + T e
        Phi_k = _blocks([[Phi_k, np.zeros((2 * n, n))], [steps_per_control * h * eye, zero, eye]])
        Gam_k = _blocks([[Gam_k], [zero]])
        K = _blocks([[K, np.asarray(ki, float)]])
    if not delay:
        return Phi_k - Gam_k @ K
    # augmented state [x, f_prev]: x+ = Phi_k x + Gam_k f_prev ; f_prev+ = -K x
    return _blocks([[Phi_k, Gam_k], [-K, zero]])


@dataclass(frozen=True)
class StabilityReport:
    stable: bool
    spectral_radius: float  # worst over the checked configurations; < 1 is stable
    worst_configuration: np.ndarray
    reason: str
    #: the largest scale of the integral gain that keeps the loop stable, when it is the cause
    ki_scale_max: float | None = None


def check_discrete_stability(
    robot,
    gains: Gains,
    *,
    dt_control: float,  # [s]
    dt_plant: float,  # [s]
    configurations: np.ndarray | None = None,
    plant_damping: np.ndarray | None = None,
    compensate_damping: bool = False,
    damping_step: float = 0.0,  # [s] the h of the law's implicit-damping inverse (0: D v only)
    integrator: str | None = None,
    delay: bool = False,
    controller_robot=None,
    ki: np.ndarray | None = None,  # [N m / (rad s)] integral gain (augmented PID)
) -> StabilityReport:
    """Spectral radius of the linearised sampled closed loop at the given configurations
    (default: the home), ``robot`` the plant's model with damping ``plant_damping`` under its
    ``integrator`` (:func:`closed_loop_matrix`). Torque gains act through M(q)^-1, acceleration
    gains through M(q)^-1 M_hat(q) (``controller_robot``'s inertia, + h D when the law inverts
    an implicit damping step: ``damping_step`` = h); ``compensate_damping`` adds D v with the
    sampled velocity, held. The refusal names the cause: the plant's damping, or the gains.
    """
    k = int(round(dt_control / dt_plant))
    if k < 1 or abs(k * dt_plant - dt_control) > 1e-9 * dt_control:
        raise GainError(
            f"the control period {dt_control} s must be a whole multiple of the plant step "
            f"{dt_plant} s (--dt-control, --dt-plant): make the plant step {dt_control} s or a "
            "whole fraction of it"
        )
    scheme = integration_scheme(integrator)
    n = robot.nv
    D = np.zeros(n) if plant_damping is None else np.asarray(plant_damping, float)
    ctrl = robot if controller_robot is None else controller_robot
    Dc = ctrl.damping if compensate_damping else np.zeros(n)
    qs = [robot.q_home] if configurations is None else list(configurations)

    def loop(qs, compensate=True):  # stacks over the configurations qs: (len(qs), n, n)
        mass = np.stack([robot.mass_matrix(q) for q in qs])
        kp, kd = gains.kp, gains.kd
        dc = Dc if compensate else np.zeros(n)
        if gains.units == "acceleration":
            m_hat = mass if ctrl is robot else np.stack([ctrl.mass_matrix(q) for q in qs])
            m_hat = m_hat + np.diag(damping_step * dc)  # (one M(q) stack: the same model)
            kp, kd = m_hat @ kp, m_hat @ kd  # f = M_hat u: torque gains M_hat Kp, M_hat Kd
        return mass, kp, kd - np.diag(dc)

    def rho_at(qs, joint=None, integral=True, compensate=True, ki_scale=1.0) -> np.ndarray:
        mass, kp, kd = loop(qs, compensate)
        Dj, ki_j = np.diag(D), ki_scale * np.asarray(ki) if integral and ki is not None else None
        if joint is not None:  # one joint alone, the others still
            sl = (..., slice(joint, joint + 1), slice(joint, joint + 1))
            mass, kp, kd, Dj = mass[sl], kp[sl], kd[sl], Dj[sl]
            ki_j = None if ki_j is None else np.asarray(ki_j)[sl]
        A = closed_loop_matrix(mass, kp, kd, dt_plant=dt_plant, steps_per_control=k,
                               damping=Dj, delay=delay, scheme=scheme, ki=ki_j)
        return np.abs(np.linalg.eigvals(A)).max(axis=-1)  # spectral radius, per configuration

    rhos = rho_at(qs)
    rho, q_worst = float(rhos.max()), np.asarray(qs[int(np.argmax(rhos))])
    if rho < 1.0:
        return StabilityReport(True, rho, q_worst,
                               f"stable: spectral radius {rho:.4f} < 1 at {1 / dt_control:g} Hz "
                               f"({scheme} plant)")
    per_joint = [float(rho_at([q_worst], joint=j)[0]) for j in range(n)]
    j = int(np.argmax(per_joint))
    mass, kp_w, kd_w = (np.broadcast_to(x, (1, n, n))[0] for x in loop([q_worst]))
    mjj = mass[j, j]
    head = (f"unstable at {1 / dt_control:g} Hz: the sampled closed loop ({scheme} plant, step "
            f"{dt_plant:g} s) has spectral radius {rho:.3f} > 1. Worst joint "
            f"{robot.joint_names[j]!r} (M = {mjj:.3g} kg m^2, alone: radius {per_joint[j]:.3g}): ")
    # the inertia the joint moves with: M + h D when the plant steps its damping implicitly
    m_eff = mjj + (dt_plant * D[j] if scheme == "implicit-euler" else 0.0)
    ki_max = None
    if scheme == "rk4" and D[j] and rho_at([q_worst], joint=j, compensate=False)[0] >= 1.0:
        # the fastest damped mode of the plant: lambda_max(M^-1 D) [1/s]
        lam = float(np.max(np.linalg.eigvals(np.linalg.solve(mass, np.diag(D))).real))
        cause = (f"the plant's RK4 integrates its damping (D = {D[j]:g} N m s/rad on this joint) "
                 f"explicitly and dt * lambda_max(M^-1 D) = {dt_plant * lam:.3g} is beyond "
                 "RK4's stability bound (2.785), whatever the gains. Use the euler or "
                 "implicitfast integrator (damping implicit), or a --dt-plant below "
                 f"{2.785 / lam:.2g} s.")
    elif ki is not None and rho_at([q_worst], integral=False)[0] < 1.0:
        # the loop as the joint sees it: the law's Kd - Dc plus the plant's D
        kp_t, kd_t = kp_w[j, j], kd_w[j, j] + D[j]
        lo, hi = 0.0, 1.0  # the largest scale of Ki that keeps the loop stable at every q
        for _ in range(20):
            mid = 0.5 * (lo + hi)
            stable = bool(np.all(rho_at(qs, ki_scale=mid) < 1.0))
            lo, hi = (mid, hi) if stable else (lo, mid)
        ki_max = lo
        rates = np.diag(ki) / np.diag(kp_w)  # Ki = rate x Kp: the default's form
        rate = (f"--integral-rate below about {lo * rates[0]:.3g} 1/s"
                if np.allclose(rates, rates[0]) else f"Ki below about {lo:.2f} x this one")
        cause = (f"the integral gain Ki = {np.diag(ki)[j]:.3g} N m/(rad s) destabilises the loop "
                 f"(on that joint alone, Routh-Hurwitz for M e^(3) + Kd e'' + Kp e' + Ki e = 0 "
                 f"bounds it by Kp Kd / M = {kp_t * kd_t / m_eff:.3g}; the joints couple "
                 f"through M(q)): the loop is stable up to {lo:.2f} x this Ki. Use {rate}, "
                 "or --ki.")
    elif Dc[j] and not damping_step and rho_at([q_worst], joint=j, compensate=False)[0] < 1.0:
        ratio = dt_control * Dc[j] / mjj
        cause = (f"the law's damping compensation D v (D = {Dc[j]:g} N m s/rad) uses the "
                 f"sampled velocity, held over the control period: dt*D/M = {ratio:.3g}. Raise "
                 "the control rate, or pass --no-compensate-damping (the plant's implicit "
                 "damping is stable on its own).")
    else:
        ratio = dt_control * kd_w[j, j] / m_eff
        inte = " or the integral gain Ki" if ki is not None else ""
        cause = (f"the gains are too high for the rate: dt*Kd/M = {ratio:.2f} (explicit "
                 f"feedback needs it well below 2). Lower Kd/Kp{inte} on that joint, scale the "
                 "gains by the inertia (natural_frequency_gains / --omega-n), or raise the rate.")
    return StabilityReport(False, rho, q_worst, head + cause, ki_max)


def enforce_stability(report: StabilityReport, *, allow_unstable: bool = False) -> None:
    """Raise GainError for an unstable loop, or warn when ``allow_unstable``."""
    if report.stable:
        return
    if allow_unstable:
        warnings.warn(report.reason, RuntimeWarning, stacklevel=3)
        return
    raise GainError(report.reason + " (pass allow_unstable=True / --allow-unstable to run anyway)")
