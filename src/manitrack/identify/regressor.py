r"""The linear-in-parameters model of a joint torque log, and its base parameters.

With the inertial parameters pi_j = (m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz)
of every joint's body (about the joint frame's origin, Pinocchio's ``toDynamicParameters``)
and per joint i a viscous coefficient f_v, a Coulomb coefficient f_c (smooth sign), a rotor
armature I_a and a torque offset b (the bias of a joint torque sensor), the measured torque is

    tau_i = [Y(q, v, a) pi]_i + f_v,i v_i + f_c,i tanh(v_i / v_s) + I_a,i a_i + b_i

with Y the joint torque regressor (``pin.computeJointTorqueRegressor``, nv x 10 (njoints - 1);
Y pi = RNEA(q, v, a) exactly). Stacking N samples gives tau = W theta with W (N nv, P).

Not every column of W is identifiable (a link's parameters that no motion of the chain
reaches, parameters that only appear in combinations). The *base parameters* are found by a QR
decomposition with column pivoting of W on random samples (W P = Q R): the first r pivoted
columns, r the numerical rank, span the column space of W, and theta_base = theta_P[:r] +
R_11^-1 R_12 theta_P[r:] is what the data determines.

In payload mode the unknown is a body pi_p attached at a frame of joint j's body, placed by X:
its parameters add A(X) pi_p to pi_j (A linear: the rigid-body change of frame of the 10
parameters), so tau = Y_j A(X) pi_p + tau_known with tau_known the URDF's model.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from manitrack.errors import ManitrackError
from manitrack.model.robot import RobotModel

INERTIAL = ("mass", "mx", "my", "mz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")
UNITS = {"mass": "kg", "mx": "kg m", "my": "kg m", "mz": "kg m", "Ixx": "kg m^2",
         "Ixy": "kg m^2", "Iyy": "kg m^2", "Ixz": "kg m^2", "Iyz": "kg m^2", "Izz": "kg m^2",
         "viscous": "N m s/rad", "coulomb": "N m", "armature": "kg m^2", "offset": "N m"}
JOINT_TERMS = ("viscous", "coulomb", "armature", "offset")


@dataclass(frozen=True)
class Layout:
    """Where each parameter sits in theta: 10 per body ("all") or 10 of the payload, then the
    joint terms of ``terms`` (nv each)."""

    robot: RobotModel
    payload_frame: str | None  # None: every body's parameters
    terms: tuple[str, ...]

    def __post_init__(self) -> None:
        frame = self.payload_frame
        if frame is not None and not self.robot.pin_model.existFrame(frame):
            raise ManitrackError(f"--frame {frame!r}: {self.robot.name} has no such frame; "
                                 f"frames: {', '.join(self.robot.frames)}")

    @property
    def n_bodies(self) -> int:
        return 1 if self.payload_frame else self.robot.nv

    @property
    def n_inertial(self) -> int:
        return 10 * self.n_bodies

    @property
    def size(self) -> int:
        return self.n_inertial + len(self.terms) * self.robot.nv

    def body_names(self) -> list[str]:
        return [f"payload@{self.payload_frame}"] if self.payload_frame else list(
            self.robot.joint_names)

    def names(self) -> list[str]:
        """``body.parameter`` per entry of theta."""
        out = [f"{b}.{p}" for b in self.body_names() for p in INERTIAL]
        return out + [f"{j}.{term}" for term in self.terms for j in self.robot.joint_names]

    def term(self, name: str) -> slice:
        k = self.n_inertial + self.terms.index(name) * self.robot.nv
        return slice(k, k + self.robot.nv)


def single_threaded(func):
    """``func`` run with one BLAS and OpenMP thread (threadpoolctl): its matrices have tens of
    columns, too small for threads, which only spin on a shared machine (docs/identify.md)."""
    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=1):
            return func(*args, **kwargs)
    return wrapper


def payload_map(robot: RobotModel, frame: str) -> tuple[int, np.ndarray]:
    """(j, A): the joint whose body carries ``frame`` and the 10 x 10 map pi_j += A pi_p of a
    body given in the frame (linear; found from a reference body and unit perturbations)."""
    fr = robot.pin_model.frames[robot.pin_model.getFrameId(frame)]
    ref = pin.Inertia(1.0, np.zeros(3), np.eye(3)).toDynamicParameters()

    def moved(p):
        return fr.placement.act(pin.Inertia.FromDynamicParameters(p)).toDynamicParameters()

    base = moved(ref)
    A = np.column_stack([moved(ref + 0.1 * e) - base for e in np.eye(10)]) / 0.1
    return int(fr.parentJoint), A


def urdf_theta(layout: Layout) -> np.ndarray:
    """theta of the URDF: its bodies (or a zero payload), damping, friction, armature, no
    offset."""
    robot = layout.robot
    m = robot.pin_model
    inertial = (np.zeros(10) if layout.payload_frame else
                np.concatenate([m.inertias[j].toDynamicParameters() for j in range(1, m.njoints)]))
    known = {"viscous": robot.damping, "coulomb": robot.friction, "armature": robot.armature,
             "offset": np.zeros(robot.nv)}
    return np.concatenate([inertial, *(known[t] for t in layout.terms)])


def regressor(layout: Layout, q: np.ndarray, v: np.ndarray, a: np.ndarray, *,
              friction_velocity: float, sign: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
    """(W, tau_known): the stacked regressor (N nv, P), rows sample-major, and the torque of
    the parameters that are not identified (payload mode: the URDF's bodies; else 0).
    ``sign`` replaces tanh(v / v_s) (the filtered one of :class:`~.log.Samples`)."""
    robot = layout.robot
    m, d, nv, n = robot.pin_model, robot.pin_model.createData(), robot.nv, len(q)
    configs = q if robot.nq == nv else np.array([robot.from_angles(x) for x in q])
    Y = np.empty((n, nv, 10 * nv))
    for k in range(n):
        Y[k] = pin.computeJointTorqueRegressor(m, d, configs[k], v[k], a[k])
    known = np.zeros((n, nv))
    sign = np.tanh(v / friction_velocity) if sign is None else sign
    if layout.payload_frame:
        j, A = payload_map(robot, layout.payload_frame)
        cols = slice(10 * (j - 1), 10 * j)
        inertial = Y[:, :, cols] @ A
        known = Y @ urdf_theta(Layout(robot, None, ()))
        unknown = set(JOINT_TERMS) - set(layout.terms)  # the URDF's, where not identified
        known = known + (robot.damping * v if "viscous" in unknown else 0.0)
        known = known + (robot.friction * sign if "coulomb" in unknown else 0.0)
        known = known + (robot.armature * a if "armature" in unknown else 0.0)
    else:
        inertial = Y
    columns = {"viscous": v, "coulomb": sign, "armature": a,
               "offset": np.ones_like(v)}
    eye = np.eye(nv)
    blocks = [inertial] + [columns[t][:, :, None] * eye[None] for t in layout.terms]
    W = np.concatenate(blocks, axis=2).reshape(n * nv, layout.size)
    return W, known.reshape(-1)


def base_columns(layout: Layout, rng: np.random.Generator, *, friction_velocity: float,
                 samples: int = 200, tol: float = 1e-8) -> np.ndarray:
    """Indices of theta's base parameters: QR with column pivoting of W on random samples
    (configurations inside the limits, velocities and accelerations uniform in [-1, 1]);
    columns scaled to unit norm first, rank at ``tol`` of the largest |R_kk|."""
    from scipy.linalg import qr

    robot = layout.robot
    q = np.array([robot.to_angles(robot.random_configuration(rng)) for _ in range(samples)])
    v = rng.uniform(-1.0, 1.0, (samples, robot.nv))
    a = rng.uniform(-1.0, 1.0, (samples, robot.nv))
    W, _ = regressor(layout, q, v, a, friction_velocity=friction_velocity)
    norms = np.linalg.norm(W, axis=0)
    live = np.flatnonzero(norms > tol * norms.max())
    _, R, piv = qr(W[:, live] / norms[live], mode="economic", pivoting=True)
    diag = np.abs(np.diag(R))
    rank = int(np.sum(diag > tol * diag[0]))
    return np.sort(live[piv[:rank]])


def scaled_condition(W: np.ndarray) -> float:
    """Condition number of W with its columns scaled to unit norm (units drop out)."""
    norms = np.linalg.norm(W, axis=0)
    if not np.all(norms > 0):  # a column no row reaches
        return float("inf")
    s = np.linalg.svd(W / norms, compute_uv=False)
    return float(s[0] / s[-1]) if s[-1] > 0 else float("inf")
