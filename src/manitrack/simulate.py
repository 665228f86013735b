r"""The closed-loop runner: controller at its rate (zero-order hold), plant at its own step.

::

    rollout = simulate(plant, controller, reference, duration=5.0, dt_control=1e-3)

The controller sees only the (possibly noisy, possibly delayed) measured state, the reference and
its own model; the plant may be built from a different model (payload, scaled inertias). Every
random draw (measurement noise, initial error) comes from the ``rng`` passed in.

Logged on the control grid: t, q, qdot, r, r_dot, r_ddot, torque (as applied, after
saturation), e = q (-) r, edot = qdot - r_dot, phi = 1/2 e^T Kp e, W_total = phi + 1/2 edot^T M
edot (Appendix B, with the controller's metric), ee_pos and ee_pos_ref. A run that diverges (a
non-finite or huge torque, or a joint error beyond ``divergence_bound``) stops at once, says why,
and returns (or raises with) the partial log.
"""

from __future__ import annotations

import sys
import time
from dataclasses import asdict, dataclass

import numpy as np
import pinocchio as pin

from manitrack.errors import ConfigurationError, DivergenceError, ManitrackError
from manitrack.rollout import Rollout


@dataclass(frozen=True)
class Realism:
    """Mismatch and realism options. All off by default.

    Model mismatch is set up by the caller (see :func:`manitrack.experiment.run_experiment`):
    ``payload_kg`` goes to the plant only, ``inertia_scale`` to the controller's model only.
    """

    payload_kg: float = 0.0  # [kg] point mass at the end effector, plant only
    inertia_scale: float = 1.0  # controller's model: link masses and inertias x this
    plant_damping: bool = False  # plant applies the URDF's viscous damping
    plant_friction: bool = False  # plant applies the URDF's Coulomb friction
    saturate: bool = False  # clip torques at the effort limits
    noise_q: float = 0.0  # [rad] std of measurement noise on q
    noise_qdot: float = 0.0  # [rad/s] std of measurement noise on qdot
    delay: bool = False  # apply the torque computed one control period earlier

    def __post_init__(self) -> None:
        for name in ("payload_kg", "noise_q", "noise_qdot"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ManitrackError(f"{name} must be >= 0, got {v}")
        if not (np.isfinite(self.inertia_scale) and self.inertia_scale > 0):
            raise ManitrackError(f"inertia_scale must be > 0, got {self.inertia_scale}")

    def describe(self) -> dict:
        return asdict(self)


def _grid(duration: float, dt_control: float) -> np.ndarray:
    if not (np.isfinite(duration) and duration > 0):
        raise ConfigurationError(f"duration must be > 0 [s], got {duration}")
    if not (np.isfinite(dt_control) and dt_control > 0):
        raise ConfigurationError(f"dt_control must be > 0 [s], got {dt_control}")
    n = int(round(duration / dt_control)) + 1
    return np.arange(n) * dt_control


def simulate(
    plant,
    controller,
    reference,
    *,
    duration: float,  # [s]
    dt_control: float = 1e-3,  # [s]
    q0: np.ndarray | None = None,
    v0: np.ndarray | None = None,
    realism: Realism = Realism(),
    rng: np.random.Generator | None = None,
    divergence_bound: float = np.pi,  # [rad] largest |e_i| before the run is called diverged
    raise_on_divergence: bool = False,
    progress: bool = False,
    meta: dict | None = None,
) -> Rollout:
    """Run ``controller`` on ``plant`` along ``reference`` and return the logged :class:`Rollout`.

    ``reference`` is a joint trajectory (with ``sample(t)``) or an object with arrays ``r``,
    ``r_dot``, ``r_ddot`` already on the control grid. ``q0``/``v0`` default to the reference's
    initial state (Remark 10: exact tracking from zero error). The plant step must divide the
    control period.
    """
    robot = controller.robot
    t = _grid(duration, dt_control)
    n = len(t)
    ref = reference.sample(t) if hasattr(reference, "sample") else reference
    r, r_dot, r_ddot = (np.asarray(x, dtype=float) for x in (ref.r, ref.r_dot, ref.r_ddot))
    if r.shape != (n, robot.nq) or r_dot.shape != (n, robot.nv) or r_ddot.shape != (n, robot.nv):
        raise ConfigurationError(
            f"reference arrays have shapes {r.shape}, {r_dot.shape}, {r_ddot.shape}; expected "
            f"({n}, {robot.nq}), ({n}, {robot.nv}), ({n}, {robot.nv}) on the control grid"
        )
    k = int(round(dt_control / plant.dt))
    if k < 1 or abs(k * plant.dt - dt_control) > 1e-9 * dt_control:
        raise ConfigurationError(
            f"the plant step {plant.dt} s must divide the control period {dt_control} s"
        )
    if (realism.noise_q or realism.noise_qdot) and rng is None:
        raise ManitrackError("measurement noise needs a seeded rng (np.random.default_rng(seed))")

    q0 = r[0].copy() if q0 is None else robot.check_configuration(q0, name="q0")
    v0 = r_dot[0].copy() if v0 is None else np.asarray(v0, dtype=float)
    plant.reset(q0, v0)

    kernel = controller.bind(r, r_dot, r_ddot)
    Q = np.empty((n, robot.nq))
    V = np.empty((n, robot.nv))
    TAU = np.empty((n, robot.nv))
    lim = np.asarray(robot.effort_limit, dtype=float)
    noisy = bool(realism.noise_q or realism.noise_qdot)
    nz_q = nz_v = None
    if realism.noise_q:
        nz_q = rng.normal(0.0, realism.noise_q, size=(n, robot.nv))
    if realism.noise_qdot:
        nz_v = rng.normal(0.0, realism.noise_qdot, size=(n, robot.nv))
    flat = robot.nq == robot.nv
    pm = robot.pin_model
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, desc=f"{controller.name:>16s}", unit="step", file=sys.stderr,
                   mininterval=0.5, leave=True)
    chunk = max(1, n // 100)
    check_every = 10  # torques and the error bound are checked every 10 control steps

    def check(lo: int, i: int) -> tuple[str, int] | None:
        """Divergence between rows lo and i (inclusive): (reason, rows to keep) or None."""
        block = TAU[lo:i + 1]
        if not np.isfinite(block).all():
            j = lo + int(np.flatnonzero(~np.isfinite(block).all(axis=1))[0])
            return (f"the controller produced a non-finite torque at t = {t[j]:.4f} s: the "
                    "closed loop diverged", j + 1)
        e_i = (Q[i] - r[i]) if flat else pin.difference(pm, r[i], Q[i])
        err = np.abs(e_i).max()
        if not err < divergence_bound:  # also catches NaN
            return (f"joint error {err:.3g} rad exceeded the bound {divergence_bound:.3g} rad "
                    f"at t = {t[i]:.4f} s: the closed loop diverged", i + 1)
        if bar is not None and i - bar.n >= chunk:
            bar.update(i - bar.n)
        return None

    stop = None
    t_wall = time.perf_counter()
    if hasattr(plant, "hot_loop_io") and not (noisy or realism.delay or realism.saturate):
        # the hot loop: log, evaluate the law, hold the torque for k plant steps
        q_now, v_now, torque_in, step_once = plant.hot_loop_io()
        if k == 1:
            advance = step_once
        else:

            def advance() -> None:
                for _ in range(k):
                    step_once()

        lo = 0
        for i in range(n):
            Q[i] = q_now
            V[i] = v_now
            tau = kernel(i, q_now, v_now)
            TAU[i] = tau
            torque_in[:] = tau
            advance()
            if i % check_every == 0:
                stop = check(lo, i)
                if stop is not None:
                    break
                lo = i + 1
        if stop is None and lo < n:
            stop = check(lo, n - 1)
    else:
        prev = None
        try:
            for i in range(n):
                st = plant.state
                Q[i] = st.q
                V[i] = st.v
                qm, vm = st.q, st.v
                if nz_q is not None:
                    qm = qm + nz_q[i] if flat else pin.integrate(pm, qm, nz_q[i])
                if nz_v is not None:
                    vm = vm + nz_v[i]
                tau = kernel(i, qm, vm)
                if realism.delay:
                    tau, prev = (tau if prev is None else prev), tau
                if realism.saturate:
                    tau = np.clip(tau, -lim, lim)
                TAU[i] = tau
                for _ in range(k):
                    plant.step(tau)  # validates: a non-finite torque raises, state unchanged
                if i % check_every == 0:
                    stop = check(i, i)
                    if stop is not None:
                        break
        except ConfigurationError as exc:
            stop = (f"the controller produced a non-finite torque at t = {t[i]:.4f} s: the "
                    f"closed loop diverged ({exc})", i + 1)
    reason, last = stop if stop is not None else (None, n)
    wall = time.perf_counter() - t_wall
    if bar is not None:
        bar.update(n - bar.n)
        bar.close()
    m = last
    rollout = finish_rollout(
        controller, t[:m], Q[:m], V[:m], r[:m], r_dot[:m], r_ddot[:m], TAU[:m],
        meta={
            **(meta or {}),
            "controller": controller.name,
            "dt_control": dt_control,
            "dt_plant": plant.dt,
            "duration_requested_s": float(duration),
            "realism": realism.describe(),
            "diverged": reason is not None,
            "reason": reason,
            "wall_time_s": wall,
            "controller_config": controller.describe(),
        },
    )
    if reason is not None and raise_on_divergence:
        raise DivergenceError(reason, rollout)
    return rollout


def finish_rollout(controller, t, Q, V, r, r_dot, r_ddot, TAU, meta) -> Rollout:
    """Derive e, edot, phi, W_total and end-effector positions from the logged state."""
    robot = controller.robot
    if robot.nq == robot.nv:
        e = Q - r
    else:
        e = np.stack([robot.difference(ri, qi) for ri, qi in zip(r, Q, strict=True)])
    edot = V - r_dot
    phi = controller.error_function.values(e)
    metric = controller.metric_batch(Q)
    W = phi + 0.5 * np.einsum("ni,nij,nj->n", edot, metric, edot)
    arrays = {
        "t": t, "q": Q, "qdot": V, "r": r, "r_dot": r_dot, "r_ddot": r_ddot, "torque": TAU,
        "e": e, "edot": edot, "phi": phi, "W_total": W,
        "ee_pos": robot.ee_positions(Q), "ee_pos_ref": robot.ee_positions(r),
    }
    meta = dict(meta)
    meta.setdefault("kind", "joint")
    meta.setdefault("label", controller.name)
    meta.setdefault("robot", robot_meta(robot))
    return Rollout(arrays=arrays, meta=meta)


def robot_meta(robot) -> dict:
    """What a saved run needs to find its robot again (replay, re-analysis)."""
    return {
        "spec": (robot.name if robot.source.startswith("registry:")
                 else robot.source.split(":", 1)[-1]),
        "source": robot.source,
        "name": robot.name,
        "joint_names": list(robot.joint_names),
        "nq": robot.nq,
        "nv": robot.nv,
        "locked_joints": dict(robot.locked_joints),
        "package_dirs": list(robot.package_dirs),
        "ee_frame": robot.ee_frame,
        "effort_limit": [float(x) if np.isfinite(x) else None for x in robot.effort_limit],
    }
