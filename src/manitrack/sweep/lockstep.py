r"""The lockstep engine: many runs of one robot, law and plant kind stepped together.

A *group* is a set of runs that share the robot, the law, the plant (MuJoCo, its integrator, step
and URDF dynamics), the timing and the damping compensation; anything else may differ per run:
reference, initial state, gains, controller inertia scale, payload, noise, delay, saturation.
One control step of the whole group is

1. log the state of every simulation (``mujoco.batch.Batch`` rows: qpos, qvel);
2. add each run's measurement noise (drawn as :func:`manitrack.simulate.simulate` draws it);
3. evaluate the law for every run at once with ``pinocchio.rneaInParallel`` on a
   ``pinocchio.ModelPool`` of the *nominal* model. RNEA is linear in the inertial parameters, so
   a controller model whose link masses and inertias are all scaled by s (``inertia_scale``)
   gives s times the nominal inverse dynamics:

       computed torque (Remark 11):  f = s RNEA(q, v, r_ddot - Kp e - Kd edot) [+ D v]
       augmented PD (eq. 5.1):       f = s [RNEA_q(q, v + r_dot, 4 r_ddot)
                                              - RNEA_q0(q, v - r_dot, 0)] - Kp e - Kd edot [+ D v]
       PD + gravity:                 f = s RNEA(q, 0, 0) - Kp e - Kd edot [+ D v]

   (RNEA_q: the model with inertias / 4 and gravity x 4, RNEA_q0 the same without gravity: the
   polarisation identity of :mod:`manitrack.controllers.joint`). Augmented PD thus costs one
   RNEA column per run-step more than computed torque: C(q, qdot) r_dot is a symmetric bilinear
   form of two velocities and RNEA evaluates only its quadratic form, so no single column gives
   it (one 2N-column call costs what two N-column calls cost: the work is per column, the call
   overhead is shared by N runs); ``scripts/bench_sweep.py`` prints the resulting floor
   (step + 2 rnea) / (step + rnea);
4. delay and saturation as numpy masks;
5. write the torques into ``qfrc_applied`` and step every simulation with ``Batch.step``
   (per-simulation model fields carry each run's payload).

Divergence is detected as the serial runner does (a non-finite torque, or a joint error beyond
pi rad checked every 10 steps): the simulation stops stepping and keeps its log up to that row.
Only the metrics of each run are kept (its full log with ``keep_logs``), so memory is bounded by
the group's size, not by the sweep's.

:func:`lockstep_reason` says why a group cannot run here (pinocchio plant, a law without a
lockstep kernel, continuous joints, non-diagonal gains...); such runs go to the serial runner.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np
import pinocchio as pin
from mujoco import batch as mj_batch

from manitrack import _omp
from manitrack.cases.arm import Experiment, Setup, damping_step, make_plant
from manitrack.controllers.joint import quarter_model
from manitrack.plants.mujoco_plant import add_payload, ee_body
from manitrack.simulate import TORQUE_BOUND, control_grid, first_divergence

LOCKSTEP_LAWS = ("computed-torque", "augmented-pd", "pd-gravity")
CHECK_EVERY = 10  # control steps between divergence checks (the lockstep engine's own interval)
DIVERGENCE_BOUND = np.pi  # [rad] the runner's defaults on arms: error, speed, torque bounds
SPEED_BOUND = 1e3  # [rad/s]
PAYLOAD_KEY = "payload"  # the experiment key's name


#: experiment keys that may differ between the runs of one batch; every other key (robot, plant,
#: integrator, timing, law, damping and friction settings, and any key added later) splits groups
PER_RUN_KEYS = frozenset({
    "payload", "payload_kg", "inertia_scale", "noise_q", "noise_qdot", "delay", "saturate",
    "seed", "initial_error", "initial_velocity", "trajectory", "trajectory_params", "omega_n",
    "zeta", "kp", "kd", "gains", "allow_unstable", "check_limits",
})


def group_key(exp: Experiment) -> tuple:
    """Runs with equal keys can share one batch (see the module docstring)."""
    return tuple((k, repr(v)) for k, v in sorted(exp.as_dict().items()) if k not in PER_RUN_KEYS)


def lockstep_reason(exp: Experiment, setup: Setup) -> str | None:
    """None if the run can be stepped in lockstep, else why it goes to the serial runner."""
    law = exp.controllers[0]
    if exp.plant != "mujoco":
        return f"the {exp.plant} plant has no batch stepper"
    if exp.log_every != 1:
        return "log_every > 1 (the lockstep engine logs every step)"
    if law not in LOCKSTEP_LAWS:
        return f"{law} has no lockstep kernel"
    if setup.robot.nq != setup.robot.nv:
        return "continuous joints (nq != nv)"
    if not setup.gains[law].diagonal:
        return "non-diagonal gains"
    if exp.compensate_friction and np.any(setup.controller_robot.friction):
        return "friction compensation (inverting MuJoCo's frictionloss needs an ABA call per run)"
    if np.any(np.asarray(setup.controller_robot.pin_model.armature) != 0):
        return "rotor armature in the model (inverse dynamics not proportional to the inertias)"
    return None


@dataclass
class RunLog:
    """What one run of a group produced: arrays on the control grid up to ``last`` rows."""

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    torque: np.ndarray
    r: np.ndarray
    r_dot: np.ndarray
    r_ddot: np.ndarray
    ee_pos: np.ndarray
    reason: str | None
    wall_time_s: float  # [s] the group's loop, this run's share
    cpu_time_s: float = 0.0  # [s] the same in CPU time of the process (all its threads)


def _check_window(Q, V, R, TAU, t, lo, i, active, bad_tau, last, reason) -> np.ndarray:
    """Divergence in rows lo..i, as :func:`manitrack.simulate.simulate` decides it
    (:func:`manitrack.simulate.first_divergence`, with the error bound pi rad and the speed bound
    1e3 rad/s). Writes ``last`` (rows kept) and ``reason`` of the runs that stop; returns their
    mask.
    """
    err = np.abs(Q[lo:i + 1] - R[lo:i + 1]).max(axis=2)  # (w, N)
    speed = np.sqrt(np.einsum("wni,wni->wn", V[lo:i + 1], V[lo:i + 1]))
    finite = np.isfinite(Q[lo:i + 1]).all(axis=2)
    suspect = ~(speed <= SPEED_BOUND) | ~finite | ~(err <= DIVERGENCE_BOUND)
    stopped = active & (suspect.any(axis=0) | bad_tau)
    for j in np.flatnonzero(stopped):
        reason[j], keep = first_divergence(t[lo:i + 1], speed[:, j], finite[:, j], err[:, j],
                                           TAU[lo:i + 1, j], SPEED_BOUND, DIVERGENCE_BOUND)
        last[j] = lo + keep
    return stopped


def _payload_fields(base: mujoco.MjModel, robot, body: int, payloads: np.ndarray):
    """Per-simulation fields of the end effector's ``body`` for each run's payload (as
    MujocoPlant adds it)."""
    names = ("body_mass", "body_ipos", "body_inertia", "body_iquat")
    per_payload = {}  # one model per distinct payload
    for p in {float(p) for p in payloads}:
        m = copy.copy(base)
        if p:
            add_payload(m, robot, p)
        per_payload[p] = [np.array(getattr(m, k)[body]) for k in names]
    return {k: np.array([per_payload[float(p)][i] for p in payloads]) for i, k in enumerate(names)}


def run_group(exps: list[Experiment], setups: list[Setup], *, threads: int = 1,
              omp_threads: int | None = None,
              progress: Callable[[int], None] | None = None) -> list[RunLog]:
    """Step the runs of one group (equal :func:`group_key`, lockstep-able) together.

    ``progress(k)``: k more runs done, called as the steps advance (the group's N runs count
    as N x the fraction of steps done), so a progress bar moves in runs while a group runs."""
    exp0, setup0 = exps[0], setups[0]
    law = exp0.controllers[0]
    robot = setup0.robot
    N, nv = len(exps), robot.nv
    dt = exp0.dt_control
    t = control_grid(exp0.duration, dt)
    n = len(t)

    plant = make_plant(exp0.replace(**{PAYLOAD_KEY: 0.0}), robot)
    if not plant._identity:  # noqa: SLF001 - joint order differs: map in a later version
        raise ValueError("lockstep needs MuJoCo's joint order to equal Pinocchio's")
    k = int(round(dt / plant.dt))
    B = mj_batch.Batch(plant.model, N, max(1, int(threads)))
    # the end effector: frame placement in its parent joint's body (URDF link frames)
    ee, ee_p = ee_body(plant.model, robot)
    payloads = np.array([e.realism().payload_kg for e in exps], float)
    if np.any(payloads):
        for name, val in _payload_fields(plant.model, robot, ee, payloads).items():
            B.expand(name)[:, ee] = val
        B.set_const()
    qpos, qvel, qfrc = B.bind("qpos"), B.bind("qvel"), B.bind("qfrc_applied")
    xpos, xmat = B.bind("xpos"), B.bind("xmat")

    # per-run reference, gains and realism, stacked time-major: (n, N, nv)
    sampled = {id(s.reference): s.reference for s in setups}  # once per reference object
    sampled = {key: ref.sample(t) for key, ref in sampled.items()}
    R, Rd, Rdd = (np.stack([getattr(sampled[id(s.reference)], a) for s in setups], axis=1)
                  for a in ("r", "r_dot", "r_ddot"))
    kp = np.stack([np.diag(s.gains[law].kp) for s in setups])  # (N, nv)
    kd = np.stack([np.diag(s.gains[law].kd) for s in setups])
    scale = np.array([e.inertia_scale for e in exps], float)[:, None]
    # compensated plant losses, as the serial laws add them (manitrack.controllers.joint):
    # h D a (the inverse of an implicit-damping step, a the law's acceleration) + D v (friction
    # compensation runs serially: lockstep_reason)
    damping = robot.damping if exp0.compensate_damping else np.zeros(nv)
    h_damp = damping_step(exp0) * damping
    any_damp, any_h = damping.any(), h_damp.any()
    lim = np.asarray(robot.effort_limit, float)
    sat = np.array([e.saturate for e in exps])
    delay = np.array([e.delay for e in exps])
    nz_q = np.zeros((n, N, nv)) if any(e.noise_q for e in exps) else None
    nz_v = np.zeros((n, N, nv)) if any(e.noise_qdot for e in exps) else None
    for j, e in enumerate(exps):
        # the serial runner's draws: run_experiment seeds seed + 1, one child per controller
        rng = np.random.default_rng(np.random.default_rng(e.seed + 1).integers(2**63))
        if e.noise_q:
            nz_q[:, j] = rng.normal(0.0, e.noise_q, size=(n, nv))
        if e.noise_qdot:
            nz_v[:, j] = rng.normal(0.0, e.noise_qdot, size=(n, nv))

    nomp = max(1, omp_threads or (threads if _omp.PASSIVE else 1))  # see manitrack._omp
    c = kp * R + kd * Rd  # -Kp e - Kd edot = c - Kp q - Kd v
    models = [robot.pin_model]
    if law == "computed-torque":
        ff = Rdd + c  # u = ff - Kp q - Kd v
    elif law == "augmented-pd":
        rdd4 = 4.0 * Rdd
        models = [quarter_model(robot.pin_model, gravity) for gravity in (True, False)]
    pools = tuple(pin.ModelPool(model, nomp) for model in models)

    Q, V, TAU = (np.empty((n, N, nv)) for _ in range(3))  # the log, time-major
    EE = np.empty((n, N, 3))
    B.reset()
    qpos[:] = np.stack([s.q0 for s in setups])
    qvel[:] = np.stack([s.v0 for s in setups])
    tau = np.zeros((N, nv))
    tau_T = tau.T  # F-contiguous (nv, N): rneaInParallel writes its columns in place
    tmp = np.zeros((N, nv))
    tmp_T = tmp.T
    zeros_T = np.zeros((nv, N), order="F")
    prev = None
    last = np.full(N, n)
    lo = 0  # first row not checked yet
    reason: list[str | None] = [None] * N
    active = np.ones(N, bool)
    ids = None
    rnea_par = pin.rneaInParallel
    any_sat, any_delay = sat.any(), delay.any()
    reported = 0  # runs reported to progress
    report_every = max(1, n // 100)
    t_wall, t_cpu = time.perf_counter(), time.process_time()
    for i in range(n):
        Q[i] = qpos
        V[i] = qvel
        qm = Q[i] if nz_q is None else Q[i] + nz_q[i]
        vm = V[i] if nz_v is None else V[i] + nz_v[i]
        qm_T, vm_T = qm.T, vm.T
        if law == "computed-torque":
            a = ff[i] - kp * qm - kd * vm
            rnea_par(nomp, pools[0], qm_T, vm_T, a.T, tau_T)
            tau *= scale
            if any_h:
                tau += h_damp * a
        elif law == "augmented-pd":
            rd = Rd[i]
            rnea_par(nomp, pools[0], qm_T, (vm + rd).T, rdd4[i].T, tau_T)
            rnea_par(nomp, pools[1], qm_T, (vm - rd).T, zeros_T, tmp_T)
            tau -= tmp
            tau *= scale
            tau += c[i] - kp * qm - kd * vm
            if any_h:
                tau += h_damp * Rdd[i]
        else:
            rnea_par(nomp, pools[0], qm_T, zeros_T, zeros_T, tau_T)
            tau *= scale
            tau += c[i] - kp * qm - kd * vm
        if any_damp:
            tau += damping * vm
        applied = tau
        if any_delay:
            held = tau.copy() if prev is None else prev
            applied = np.where(delay[:, None], held, tau)
            prev = tau.copy()
        if any_sat:
            applied = np.where(sat[:, None], np.clip(applied, -lim, lim), applied)
        TAU[i] = applied
        tsum = applied.sum(axis=1)
        bad_tau = ~(np.abs(tsum) < TORQUE_BOUND) & active  # also NaN
        qfrc[:] = applied
        if bad_tau.any():
            qfrc[bad_tau] = 0.0  # not applied (the serial runner stops before stepping it)
        B.step(ids, nstep=k)
        EE[i] = xpos[:, ee] + np.einsum("nij,j->ni", xmat[:, ee].reshape(N, 3, 3), ee_p)
        if bad_tau.any() or i - lo >= CHECK_EVERY or i == n - 1:
            stopped = _check_window(Q, V, R, TAU, t, lo, i, active, bad_tau, last, reason)
            lo = i + 1
            if stopped.any():
                active &= ~stopped
                if not active.any():
                    break
                ids = np.flatnonzero(active).astype(np.int32)
                qfrc[~active] = 0.0
        if progress is not None and i % report_every == 0 and N * i // n > reported:
            progress(N * i // n - reported)
            reported = N * i // n
    wall, cpu = time.perf_counter() - t_wall, time.process_time() - t_cpu
    if progress is not None and N > reported:
        progress(N - reported)
    if k != 1:
        EE = None  # MuJoCo's kinematics after a k-substep step are not the logged state's
    return [RunLog(t[:m], *(X[:m, j].copy() for X in (Q, V, TAU, R, Rd, Rdd)),
                   EE[:m, j].copy() if EE is not None else robot.ee_positions(Q[:m, j]),
                   reason[j], wall / N, cpu / N) for j, m in enumerate(last.tolist())]
