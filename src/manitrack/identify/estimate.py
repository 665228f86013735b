r"""Physically consistent least squares: theta(x), every body's pseudo-inertia positive definite.

A body's 10 parameters are those of a rigid body exactly when its pseudo-inertia

    J = [[Sigma, h], [h^T, m]],   Sigma = 1/2 tr(I_bar) 1 - I_bar,  h = m c

is positive definite (Wensing, Kim and Slotine 2017). The log-Cholesky parametrisation
(Rucker and Wensing 2022) writes J = U U^T with U = e^alpha [[e^d1, s12, s13, t1], [0, e^d2,
s23, t2], [0, 0, e^d3, t3], [0, 0, 0, 1]]: every x in R^10 gives a physical body and every
physical body has one x (``pin.LogCholeskyParameters``; its ``calculateJacobian`` is
d pi / d x). J[3, 3] = m = e^(2 alpha) and e^(d_i) is about the body's extent sqrt(Sigma_ii / m)
[m] along axis i: bounds alpha >= log(1e-4 kg) / 2 and d_i >= log(1 mm) keep the estimate off the
boundary of the physical set, where J would be singular only by rounding. Viscous and Coulomb
coefficients and armatures are kept >= 0 by bounds; offsets are free. The iterations start
from the regularised linear solution, each body moved toward the URDF's until it is physical.

The estimate minimises, over x,

    sum_rows ((W theta(x) - tau) / sigma_i)^2  +  lambda sum_k ((theta_k(x) - theta0_k) / s_k)^2

with sigma_i joint i's torque noise (from an ordinary least-squares fit of the base
parameters), theta0 the URDF's values, s_k a scale per parameter (|theta0_k|, at least a
floor of its kind) and lambda the user's weight (``--regularisation``): the regularisation
decides the directions the data does not (non-base combinations), and the data the rest. The
data term is reduced once to P rows by a QR of the weighted W (||W theta - tau||^2 =
||R theta - Q^T tau||^2 + const), so each iteration costs O(P^2). It is solved by
``scipy.optimize.least_squares`` (trust-region reflective) with the analytic Jacobian.

Standard deviations: cov(x) = s^2 (J^T J)^-1 at the solution (J the Jacobian of every
residual, s^2 the weighted residual variance), cov(theta) = G cov(x) G^T with G = d theta / d x.
For parameters outside the base set they are the prior's (lambda, s_k) more than the data's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from manitrack.identify.regressor import INERTIAL, Layout

MIN_MASS = 1e-4  # [kg] the lightest body the estimate may reach (alpha >= log(m) / 2)
MIN_EXTENT = 1e-3  # [m] sqrt(Sigma_ii / m) >= this about each axis (d_i >= log of it)
#: the smallest scale s_k of each kind of parameter in the regularisation
FLOORS = {"mass": 0.1, "moment": 0.01, "inertia": 1e-3, "viscous": 0.1, "coulomb": 0.1,
          "armature": 1e-3, "offset": 0.1}


def to_log_cholesky(pi: np.ndarray) -> np.ndarray:
    """x with LogCholeskyParameters(x) = pi (pi physical); a body on the boundary is nudged
    inside by 1e-9 of its scale first."""
    J = pin.PseudoInertia.FromDynamicParameters(np.asarray(pi, float)).toMatrix()
    J = J + 1e-9 * np.trace(J) * np.eye(4) * (np.linalg.eigvalsh(J)[0] <= 0)
    flip = J[::-1, ::-1]
    U = np.linalg.cholesky(flip)[::-1, ::-1]  # upper triangular, U U^T = J
    alpha = np.log(U[3, 3])
    Un = U / U[3, 3]
    return np.array([alpha, np.log(Un[0, 0]), np.log(Un[1, 1]), np.log(Un[2, 2]), Un[0, 1],
                     Un[1, 2], Un[0, 2], Un[0, 3], Un[1, 3], Un[2, 3]])


def consistent(pi: np.ndarray) -> bool:
    """Whether a body's 10 parameters have a positive definite pseudo-inertia."""
    J = pin.PseudoInertia.FromDynamicParameters(np.asarray(pi, float)).toMatrix()
    return bool(np.linalg.eigvalsh(J)[0] > 0)


def scales(layout: Layout, theta0: np.ndarray) -> np.ndarray:
    kinds = (["mass"] + ["moment"] * 3 + ["inertia"] * 6) * layout.n_bodies
    kinds += [t for t in layout.terms for _ in range(layout.robot.nv)]
    return np.maximum(np.abs(theta0), [FLOORS[k] for k in kinds])


@dataclass(frozen=True)
class Estimate:
    theta: np.ndarray
    std: np.ndarray
    sigma: np.ndarray  # [N m] per joint, the weighted residual's scale
    cost: float
    iterations: int


def solve(layout: Layout, W: np.ndarray, tau: np.ndarray, theta0: np.ndarray, *,
          joint: np.ndarray, base: np.ndarray, regularisation: float,
          x0_theta: np.ndarray | None = None) -> Estimate:
    """The regularised, physically consistent estimate (see the module docstring); row k of
    W and tau is joint ``joint[k]``'s equation."""
    from scipy.optimize import least_squares

    nv, nb, ni = layout.robot.nv, layout.n_bodies, layout.n_inertial
    # joint noise from the base-parameter least squares (normal equations, columns scaled)
    Wb = W[:, base]
    norms = np.linalg.norm(Wb, axis=0)
    sol = np.linalg.lstsq((Wb.T @ Wb) / np.outer(norms, norms), (Wb.T @ tau) / norms,
                          rcond=None)[0] / norms
    res2, rows = (np.bincount(joint, x, minlength=nv) for x in ((tau - Wb @ sol)**2, None))
    sigma = np.maximum(np.sqrt(res2 / np.maximum(rows, 1)), 1e-9)
    w = 1.0 / sigma[joint]
    Ww, tw = W * w[:, None], tau * w
    # R^T R = Ww^T Ww (the Gram's eigen-square-root: it may be singular off the base set)
    lam, V = np.linalg.eigh(Ww.T @ Ww)
    R = np.sqrt(np.maximum(lam, 0.0))[:, None] * V.T
    keep = lam > lam[-1] * 1e-15
    z = np.zeros(len(lam))
    z[keep] = (V.T @ (Ww.T @ tw))[keep] / np.sqrt(lam[keep])
    rest = float(tw @ tw - z @ z)
    s = scales(layout, theta0)
    reg = np.sqrt(regularisation) / s

    def theta_of(x):
        pis = [pin.LogCholeskyParameters(x[10 * b:10 * b + 10]).toDynamicParameters()
               for b in range(nb)]
        return np.concatenate([*pis, x[ni:]])

    def G_of(x):
        G = np.eye(len(x))
        for b in range(nb):
            G[10 * b:10 * b + 10, 10 * b:10 * b + 10] = pin.LogCholeskyParameters(
                x[10 * b:10 * b + 10]).calculateJacobian()
        return G

    def fun(x):
        th = theta_of(x)
        return np.concatenate([R @ th - z, reg * (th - theta0)])

    def jac(x):
        G = G_of(x)
        return np.vstack([R @ G, reg[:, None] * G])

    # start: the regularised linear solution, each body moved toward the fallback (the URDF's,
    # or x0_theta) until it is physical
    fallback = theta0 if x0_theta is None else x0_theta
    start = np.linalg.solve(R.T @ R + np.diag(reg**2), R.T @ z + reg**2 * theta0)
    for b in range(nb):
        sl = slice(10 * b, 10 * b + 10)
        for t in (*0.5 ** np.arange(12), 0.0):
            pi = fallback[sl] + t * (start[sl] - fallback[sl])
            if consistent(pi):
                break
        start[sl] = pi
    x0 = np.concatenate([*(to_log_cholesky(start[10 * b:10 * b + 10]) for b in range(nb)),
                         start[ni:]])
    lower = np.full(len(x0), -np.inf)
    for k in range(nb):  # mass >= MIN_MASS, extent >= MIN_EXTENT along each principal axis
        lower[10 * k] = 0.5 * np.log(MIN_MASS)
        lower[10 * k + 1:10 * k + 4] = np.log(MIN_EXTENT)
    for t in ("viscous", "coulomb", "armature"):
        if t in layout.terms:
            lower[layout.term(t)] = 0.0
    x0 = np.where(x0 <= lower, lower + 1e-6, x0)  # strictly inside the bounds
    with np.errstate(over="ignore", invalid="ignore"):  # trf rejects a step that overflows
        out = least_squares(fun, x0, jac=jac, bounds=(lower, np.inf), method="trf",
                            x_scale="jac", max_nfev=500)
    theta = theta_of(out.x)
    J = out.jac
    m_rows = len(tau) + len(theta0)
    s2 = (2 * out.cost + rest) / max(m_rows - len(out.x), 1)
    G = G_of(out.x)
    cov_x = s2 * np.linalg.pinv(J.T @ J)
    std = np.sqrt(np.maximum(np.diag(G @ cov_x @ G.T), 0.0))
    return Estimate(theta, std, sigma, float(2 * out.cost + rest), int(out.nfev))


def com_and_std(pi: np.ndarray, std: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre of mass c = h / m [m] and its first-order standard deviation (independent
    errors of m and h)."""
    m, h = pi[0], pi[1:4]
    c = h / m
    return c, np.sqrt((std[1:4] / m) ** 2 + (h * std[0] / m**2) ** 2)


__all__ = ["INERTIAL", "Estimate", "com_and_std", "consistent", "solve", "to_log_cholesky"]
