r"""``task-space-pd``: the SE(3) error of the end effector pulled back to the joints (Theorem 4.1).

Q = R^n with the identity transport, as for augmented PD (Section 5); the error function is the
rigid body's log error (:class:`manitrack.geometry.se3.LogError`) on the end-effector pose X(q),
X_r = X(r), body error twist xi = log6(X_r^-1 X(q)) (linear [m], angular [rad]):

    phi(q, r) = 1/2 xi^T Kx xi + 1/2 e^T Kn e,          e = q (-) r,
    grad phi(q, r) = J(q)^T Jlog6(X_r^-1 X(q))^T Kx xi + Kn e

(J the LOCAL frame Jacobian, Jlog6 = d log6), and the law is eq. (5.1) with gravity (Remark 7):

    f = -grad phi(q, r) - Kd (qdot - r_dot) + M(q) r_ddot + C(q, qdot) r_dot + g(q).

Gains from the joint torque gains Kp, Kd and J_0 = J(q_0) at the nominal configuration:
Kx = (J_0 Kp^-1 J_0^T)^-1, Kn = Kp - J_0^T Kx J_0 (positive semi-definite, zero on a 6-dof
arm, the null-space posture term on a redundant one); at q_0 the Hessian
H(r) = J(r)^T Kx J(r) + Kn equals Kp. phi is an error function (A3) where H(r) is positive
definite (away from kinematic singularities: :meth:`TaskSpacePD.check_reference`); (A5) holds
exactly and (A6) to first order in e, which Remark 8 allows (docs/laws.md).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from manitrack.controllers.gains import Gains
from manitrack.controllers.joint import AugmentedPD
from manitrack.errors import GainError
from manitrack.geometry.base import ErrorFunction
from manitrack.geometry.se3 import LogError

SINGULAR_RATIO = 1e-3  # sigma_min / sigma_max of J below this: a kinematic singularity
HESSIAN_RATIO = 1e-6  # lambda_min / lambda_max of H below this: phi not quadratic there


class TaskSpaceError(ErrorFunction):
    """phi(q, r) = 1/2 xi^T Kx xi + 1/2 e^T Kn e, xi = log6(X(r)^-1 X(q)) (module docstring)."""

    def __init__(self, robot, fid: int, kx: np.ndarray, kn: np.ndarray):
        self.robot = robot
        self.fid = fid
        # the SE(3) part is the rigid body's log error function (b) of geometry/se3.py, used
        # as is on the end effector's pose; it refuses a Kx that is not positive definite
        self.pose_error = LogError(np.asarray(kx, float))
        self.kx, self.kn = self.pose_error.K, np.asarray(kn, float)
        self._data = robot.pin_model.createData()

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """J(q), the end effector's LOCAL frame Jacobian (6, nv)."""
        return pin.computeFrameJacobian(self.robot.pin_model, self._data, q, self.fid, pin.LOCAL)

    def pose(self, q: np.ndarray) -> pin.SE3:
        pin.framesForwardKinematics(self.robot.pin_model, self._data, q)
        return pin.SE3(self._data.oMf[self.fid])

    def value(self, q, r) -> float:
        e = self.robot.difference(r, q)
        phi_ee = self.pose_error.value(self.pose(q).homogeneous, self.pose(r).homogeneous)
        return float(phi_ee + 0.5 * e @ self.kn @ e)

    def pose_gradient(self, q, Xr_inv: pin.SE3) -> np.ndarray:
        """J(q)^T Jlog6(X_e)^T Kx log6(X_e), X_e = X(r)^-1 X(q), given X(r)^-1: the SE(3) part of
        the gradient (LogError's, pulled back), one frame Jacobian, one log6 and one Jlog6."""
        m, d = self.robot.pin_model, self._data
        pin.computeJointJacobians(m, d, q)  # also the placements (forward kinematics)
        Xe = Xr_inv * pin.updateFramePlacement(m, d, self.fid)
        J = pin.getFrameJacobian(m, d, self.fid, pin.LOCAL)
        return J.T @ (pin.Jlog6(Xe).T @ (self.kx @ pin.log6(Xe).vector))

    def gradient(self, q, r) -> np.ndarray:
        """J(q)^T Jlog6^T Kx xi + Kn e (nv): the pull-back of the SE(3) gradient."""
        return self.pose_gradient(q, self.pose(r).inverse()) + self.kn @ self.robot.difference(r, q)

    def hessian_at(self, r: np.ndarray) -> np.ndarray:
        """H(r) = J(r)^T Kx J(r) + Kn, the Hessian of phi(., r) at q = r (Jlog6 = I there)."""
        J = self.jacobian(r)
        return J.T @ self.kx @ J + self.kn

    def values_at(self, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
        """phi along a run: configurations Q (N, nq) against references R (N, nq)."""
        return np.array([self.value(q, r) for q, r in zip(Q, R, strict=True)])


class TaskSpacePD(AugmentedPD):
    """Theorem 4.1 with the end-effector SE(3) error function pulled back (module docstring):
    augmented PD's law (eq. 5.1, :meth:`AugmentedPD.torque`) with this error function."""

    name = "task-space-pd"
    batch = None  # no batch kernel (augmented PD's is not this law)
    takes_frame = True

    def __init__(self, robot, gains: Gains, *, frame: str | None = None,
                 q_nominal: np.ndarray | None = None, **options):
        super().__init__(robot, gains, **options)  # damping / friction compensation options
        frame = robot.ee_frame if frame is None else frame
        fid = robot._frame_id(frame)  # unknown frame: refused, listing the frames
        q0 = robot.q_home if q_nominal is None else robot.check_configuration(q_nominal)
        J0 = pin.computeFrameJacobian(self._model, self._model.createData(), q0, fid, pin.LOCAL)
        sv = np.linalg.svd(J0, compute_uv=False)
        if J0.shape[1] < 6 or sv[-1] < SINGULAR_RATIO * sv[0]:
            raise GainError(
                f"{robot.name}: task-space-pd needs the end-effector Jacobian of {frame!r} at the "
                f"nominal configuration to have rank 6 (singular values {np.round(sv, 4).tolist()}"
                f"): it is at (or near) a kinematic singularity, or the arm has fewer than 6 "
                "joints. Use a joint-space law (augmented-pd, computed-torque) there"
            )
        kp = gains.kp
        kx = np.linalg.inv(J0 @ np.linalg.solve(kp, J0.T))
        kx = 0.5 * (kx + kx.T)
        kn = kp - J0.T @ kx @ J0
        kn = 0.5 * (kn + kn.T)
        kn[np.abs(kn) < 1e-12 * np.abs(kp).max()] = 0.0  # exactly zero on a 6-dof arm
        self.frame = frame
        self.q_nominal = np.asarray(q0, float)
        self.kx, self.kn = kx, kn
        self._kp = kn  # the kernel's joint stiffness: the null-space term (module docstring)
        self.error_function = TaskSpaceError(robot, fid, kx, kn)

    def check_reference(self, r: np.ndarray, t: np.ndarray | None = None) -> float:
        """Refuse a reference along which phi is not quadratic (H(r) not positive definite).

        Checks, at every configuration of ``r`` (N, nq), that J(r) has rank 6 (no kinematic
        singularity) and that H(r) = J^T Kx J + Kn is positive definite; returns the smallest
        lambda_min(H) / lambda_max(Kp) met. ``t`` (N,) [s] only names the time in the error.
        """
        ratios = []
        top = float(np.linalg.eigvalsh(self.gains.kp)[-1])
        for k, rk in enumerate(r):
            sv = np.linalg.svd(self.error_function.jacobian(rk), compute_uv=False)
            lam = float(np.linalg.eigvalsh(self.error_function.hessian_at(rk))[0]) / top
            when = f"t = {t[k]:.3f} s" if t is not None else f"sample {k}"
            if sv[-1] < SINGULAR_RATIO * sv[0] or lam < HESSIAN_RATIO:
                raise GainError(
                    f"task-space-pd is not valid along this reference: at {when} the error "
                    f"function's Hessian J^T Kx J + Kn has lambda_min / lambda_max(Kp) = {lam:.2e} "
                    f"(Jacobian singular values {np.round(sv, 4).tolist()}): the arm is near a "
                    "kinematic singularity, where the pulled-back SE(3) error is not an error "
                    "function (compatibility (A3) fails). Keep the path away from the "
                    "singularity, or track it with a joint-space law (computed-torque)"
                )
            ratios.append(lam)
        return float(min(ratios))

    def linearised_gains(self, r: np.ndarray) -> Gains:
        """The joint-space gains the law linearises to at q = r: (H(r), Kd), torque units."""
        H = self.error_function.hessian_at(r)
        return Gains(0.5 * (H + H.T), self.gains.kd, "torque", self.robot.joint_names)

    def describe(self) -> dict:
        return {**super().describe(), "frame": self.frame, "kx": self.kx.tolist(),
                "kn": self.kn.tolist(), "q_nominal": self.q_nominal.tolist()}

    # ----------------------------------------------------------------- evaluation
    def _extra_term(self, r):
        """-(the SE(3) part of grad phi) at step i, added to augmented PD's kernel (whose joint
        stiffness is Kn), with X(r_i)^-1 computed once before the run."""
        Xr_inv = [self.error_function.pose(ri).inverse() for ri in r]
        grad = self.error_function.pose_gradient
        return lambda i, q: -grad(q, Xr_inv[i])
