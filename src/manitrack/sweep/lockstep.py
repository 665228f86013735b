"""The lockstep engine: many runs of one robot, law and plant kind stepped together.

A *group* shares everything but :data:`PER_RUN_KEYS` (:func:`group_key`). One control step logs
every simulation's state (``mujoco.batch.Batch``), adds each run's measurement noise (drawn as
:func:`manitrack.simulate.simulate` draws it), evaluates the law's batch kernel (``Law.batch``:
this module owns no physics), applies delay and saturation as masks and steps every simulation;
divergence is decided as the serial runner decides it (:func:`manitrack.simulate.first_divergence`)
and each run comes back as its Rollout. The steps in detail: docs/sweeps.md.
"""

from __future__ import annotations

import copy
import dataclasses
import time
from collections.abc import Callable

import numpy as np
from mujoco import batch as mj_batch

from manitrack import _omp
from manitrack.cases.arm import Experiment, Setup, damping_step, make_plant
from manitrack.controllers import CONTROLLERS
from manitrack.plants.mujoco_plant import add_payload, ee_body
from manitrack.rollout import Rollout
from manitrack.simulate import (
    TORQUE_BOUND,
    Realism,
    control_grid,
    finish_rollout,
    first_divergence,
    robot_meta,
)

CHECK_EVERY = 50  # control steps between divergence checks (the lockstep engine's own interval)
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
    return tuple((f.name, repr(getattr(exp, f.name))) for f in dataclasses.fields(exp)
                 if f.name not in PER_RUN_KEYS)


def lockstep_reason(exp: Experiment, setup: Setup) -> str | None:
    """None if the run can be stepped in lockstep, else why it goes to the serial runner."""
    law, model = exp.controllers[0], setup.controller_robot
    reasons = (
        (exp.plant != "mujoco", f"the {exp.plant} plant has no batch stepper"),
        (exp.log_every != 1, "log_every > 1 (the lockstep engine logs every step)"),
        (exp.model_urdf, "a --model-urdf controller model (the batch kernels scale the robot's "
         "own)"),
        (CONTROLLERS[law].batch is None, f"{law} has no lockstep kernel"),
        (setup.robot.nq != setup.robot.nv, "continuous joints (nq != nv)"),
        (not setup.gains[law].diagonal, "non-diagonal gains"),
        (exp.compensate_friction and np.any(model.friction), "friction compensation (inverting "
         "MuJoCo's frictionloss needs an ABA call per run)"),
        (np.any(np.asarray(model.pin_model.armature) != 0), "rotor armature in the model "
         "(inverse dynamics not proportional to the inertias)"))
    return next((why for bad, why in reasons if bad), None)


def _check_window(Q, V, R, TAU, t, lo, i, active, bad_tau, last, reason) -> np.ndarray:
    """Divergence in rows lo..i (:func:`manitrack.simulate.first_divergence`); writes ``last``
    (rows kept) and ``reason`` of the runs that stop; returns their mask."""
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


def run_group(exps: list[Experiment], setups: list[Setup], *, threads: int = 1,
              omp_threads: int | None = None,
              progress: Callable[[int], None] | None = None) -> list[Rollout]:
    """Step the runs of one group (equal :func:`group_key`, lockstep-able) together; return
    each run's Rollout, as :func:`manitrack.cases.arm.run_experiment` returns it.
    ``progress(k)``: k more runs done (N x the fraction of steps done)."""
    exp0, robot, law = exps[0], setups[0].robot, exps[0].controllers[0]
    N, nv = len(exps), robot.nv
    t = control_grid(exp0.duration, exp0.dt_control)
    n = len(t)
    plant = make_plant(dataclasses.replace(exp0, **{PAYLOAD_KEY: 0.0}), robot)
    if not plant._identity:  # noqa: SLF001 - joint order differs: map in a later version
        raise ValueError("lockstep needs MuJoCo's joint order to equal Pinocchio's")
    k = int(round(exp0.dt_control / plant.dt))
    B = mj_batch.Batch(plant.model, N, max(1, int(threads)))
    realisms = [e.realism() for e in exps]  # each run's options, one array per field (N,)
    real = {f.name: np.array([getattr(r, f.name) for r in realisms])
            for f in dataclasses.fields(Realism)}
    ee, ee_p = ee_body(plant.model, robot)  # the frame's placement in its joint's body
    if real["payload_kg"].any():  # the body's fields per run, as MujocoPlant adds the payload:
        names, per_payload = ("body_mass", "body_ipos", "body_inertia", "body_iquat"), {}
        m = copy.copy(plant.model)  # one copy, its body reset before each distinct payload
        for p in {float(p) for p in real["payload_kg"]}:
            for key in names:
                getattr(m, key)[ee] = getattr(plant.model, key)[ee]
            if p:
                add_payload(m, robot, p)
            per_payload[p] = [np.array(getattr(m, key)[ee]) for key in names]
        for i, name in enumerate(names):
            B.expand(name)[:, ee] = [per_payload[float(p)][i] for p in real["payload_kg"]]
        B.set_const()
    qpos, qvel, qfrc = B.bind("qpos"), B.bind("qvel"), B.bind("qfrc_applied")
    xpos, xmat = B.bind("xpos"), B.bind("xmat")

    # per-run reference, gains and realism, stacked time-major: (n, N, nv)
    sampled = {id(s.reference): s.reference for s in setups}  # once per reference object
    sampled = {key: ref.sample(t) for key, ref in sampled.items()}
    one = next(iter(sampled.values())) if len(sampled) == 1 else None  # (most groups: a view)
    R, Rd, Rdd = (np.stack([getattr(sampled[id(s.reference)], a) for s in setups], axis=1)
                  if one is None else np.broadcast_to(getattr(one, a)[:, None], (n, N, nv))
                  for a in ("r", "r_dot", "r_ddot"))
    damping = robot.damping if exp0.compensate_damping else np.zeros(nv)
    nomp = max(1, omp_threads or (threads if _omp.PASSIVE else 1))  # see manitrack._omp
    kernel = CONTROLLERS[law].batch(
        robot, R, Rd, Rdd, *(np.stack([np.diag(getattr(s.gains[law], g)) for s in setups])
                             for g in ("kp", "kd")),
        real["inertia_scale"].astype(float)[:, None], damping,
        damping_step(exp0) * damping, nomp)
    lim = np.asarray(robot.effort_limit, float)
    sat, delay = real["saturate"], real["delay"]
    noise = {key: np.zeros((n, N, nv)) for key in ("noise_q", "noise_qdot") if real[key].any()}
    for j, e in enumerate(exps if noise else ()):
        # the serial runner's draws: run_experiment seeds seed + 1, one child per controller
        rng = np.random.default_rng(np.random.default_rng(e.seed + 1).integers(2**63))
        for key, Z in noise.items():  # q first, then qdot
            if real[key][j]:
                Z[:, j] = rng.normal(0.0, real[key][j], size=(n, nv))
    noise_q, noise_v = noise.get("noise_q"), noise.get("noise_qdot")

    Q, V, TAU = (np.empty((n, N, nv)) for _ in range(3))  # the log, time-major
    EE = np.empty((n, N, 3))  # MuJoCo's end-effector positions: the logged state's at k = 1
    B.reset()
    qpos[:] = np.stack([s.q0 for s in setups])
    qvel[:] = np.stack([s.v0 for s in setups])
    prev, ids, reason = None, None, [None] * N
    last, active, none = np.full(N, n), np.ones(N, bool), np.zeros(N, bool)
    to_ee = np.kron(np.eye(3), ee_p[:, None])  # row-major xmat (N, 9) @ to_ee = R ee_p (N, 3)
    lo = reported = 0  # first row not checked yet; runs reported to progress
    any_sat, any_delay, report_every = sat.any(), delay.any(), max(1, n // 100)
    t_wall, t_cpu = time.perf_counter(), time.process_time()
    for i in range(n):
        Q[i] = qpos
        V[i] = qvel
        tau = applied = kernel(i, Q[i] if noise_q is None else Q[i] + noise_q[i],
                               V[i] if noise_v is None else V[i] + noise_v[i])
        if any_delay:
            held = tau.copy() if prev is None else prev
            applied = np.where(delay[:, None], held, tau)
            prev = tau.copy()
        if any_sat:
            applied = np.where(sat[:, None], np.clip(applied, -lim, lim), applied)
        TAU[i] = applied
        qfrc[:] = applied
        bad_tau = none  # unless a row's sum may pass the bound (a NaN fails the first test)
        if not np.abs(applied).max() * nv < TORQUE_BOUND:
            bad_tau = ~(np.abs(applied.sum(axis=1)) < TORQUE_BOUND) & active  # also NaN
            qfrc[bad_tau] = 0.0  # not applied (the serial runner stops before stepping it)
        B.step(ids, nstep=k)
        EE[i] = xpos[:, ee] + xmat[:, ee] @ to_ee
        if bad_tau is not none and bad_tau.any() or i - lo >= CHECK_EVERY or i == n - 1:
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
    wall, cpu = (time.perf_counter() - t_wall) / N, (time.process_time() - t_cpu) / N
    if progress is not None and N > reported:
        progress(N - reported)
    ee_ref = {key: robot.ee_positions(ref.r) for key, ref in sampled.items()}  # once each
    meta_robot = robot_meta(robot)  # once per group: every run's robot is the group's
    rollouts = []
    for j, (e, s, m) in enumerate(zip(exps, setups, last.tolist(), strict=True)):
        meta = {"experiment": e.as_dict(), "stability": s.stability[law], "label": law,
                "robot": meta_robot, "controller": law, "plant": type(plant).__name__,
                "dt_control": e.dt_control, "log_every": 1, "engine": "lockstep",
                "duration_requested_s": float(e.duration), "realism": realisms[j].describe(),
                "diverged": reason[j] is not None, "reason": reason[j], "wall_time_s": wall,
                "cpu_time_s": cpu, "controller_config": s.controllers[law].describe(),
                "effort_limit": meta_robot["effort_limit"]}
        ref = sampled[id(s.reference)]  # the run's columns: views of the log (not gathered)
        cols = [X[:m] if X.ndim == 2 else X[:m, j]  # and of the shared reference samples
                for X in (Q, V, ref.r, ref.r_dot, ref.r_ddot, TAU, EE)]
        for a in (*cols, ee := ee_ref[id(s.reference)][:m]):  # final: the Rollout keeps them
            a.setflags(write=False)  # uncopied
        ro = finish_rollout(s.controllers[law], t[:m], *cols[:6], meta=meta,
                            ee=(cols[6], ee) if k == 1 else None)
        if hasattr(s.reference, "task_arrays"):  # an end-effector reference: its frame
            ro = Rollout(arrays={**ro.arrays, **s.reference.task_arrays(ro.t, ro.q)},
                         meta={**ro.meta, "ee_reference": s.reference.describe()})
        rollouts.append(ro)
    return rollouts
