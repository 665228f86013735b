r"""The one closed-loop runner, for every configuration space (arms, SO(3), S^2, ...).

The law runs at the control rate on the (possibly noisy, delayed) measured state and is held
(zero-order hold) over the plant's sub-steps; every random draw comes from the ``rng`` passed in.
A controller gives ``space`` and ``bind(r, r_dot, r_ddot) -> kernel(i, q, v) -> torque`` (maybe
a buffer of its own) on the reference sampled once on the control grid; a kernel MAY define
``extras(m)`` (arrays to log) and ``state_law = (x, law)`` (a buffer whose first entries the
loop fills with [q.ravel(), v]). The loop logs q, v and the applied torque; :func:`finish_rollout`
derives the rest, vectorised:

    e = q (-) r,  edot = v - tau_(q, r) r_dot (Lemma 1),  phi = phi(e),
    W_total = phi + 1/2 <<edot, edot>> (Appendix B),  error = |e| = dist(q, r) [rad].

A run that diverges (non-finite or huge torque, non-finite state, speed above ``speed_bound``,
error above ``divergence_bound``, a law undefined at the state) stops at the first bad sample and
returns (or raises with) the partial log, two rows at least.
"""

from __future__ import annotations

import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from manitrack.errors import ConfigurationError, DivergenceError, ManitrackError, positive
from manitrack.rollout import Rollout


@dataclass(frozen=True)
class Realism:
    """Mismatch and realism options, all off by default. The caller sets up the mismatch
    (:func:`manitrack.cases.arm.run_experiment`): payload to the plant, inertia_scale to the
    controller's model."""

    payload_kg: float = 0.0  # [kg] point mass at the end effector, plant only
    inertia_scale: float = 1.0  # controller's model: link masses and inertias x this
    plant_damping: bool = False  # plant applies the URDF's viscous damping
    plant_friction: bool = False  # plant applies the URDF's Coulomb friction
    saturate: bool = False  # clip torques at the plant's effort limits (plant.space)
    noise_q: float = 0.0  # [rad] std of measurement noise on q (applied as q exp(noise))
    noise_qdot: float = 0.0  # [rad/s] std of measurement noise on the velocity v
    delay: bool = False  # apply the torque computed one control period earlier

    def __post_init__(self) -> None:
        for name in ("payload_kg", "noise_q", "noise_qdot"):
            positive(getattr(self, name), name, zero=True)
        positive(self.inertia_scale, "inertia_scale")

    describe = asdict  # -> dict of the fields


#: a torque whose entries sum beyond this is "huge" (diverged) [N m]
TORQUE_BOUND = 1e12
#: the run's arrays may take at most this much memory unless ``max_memory_bytes`` says more
MAX_MEMORY_BYTES = 2 * 1024**3
#: logged rows are checked for divergence in blocks of this many (the first bad row is found)
CHECK_EVERY = 500


def control_grid(duration: float, dt_control: float) -> np.ndarray:
    """The control grid t_k = k dt_control [s], k = 0 .. round(duration / dt_control)."""
    positive(duration, "duration", "[s]", error=ConfigurationError)
    positive(dt_control, "dt_control", "[s]", error=ConfigurationError)
    return np.arange(int(round(duration / dt_control)) + 1) * dt_control


def _reference_on(reference, t: np.ndarray, space) -> tuple[np.ndarray, ...]:
    """r, r_dot, r_ddot on the control grid; a reference given as arrays must cover it."""
    n = len(t)
    ref = reference.sample(t) if hasattr(reference, "sample") else reference
    arrays = tuple(np.asarray(x, dtype=float) for x in (ref.r, ref.r_dot, ref.r_ddot))
    have = min(len(a) for a in arrays)
    if have < n:
        dt = t[1] - t[0] if n > 1 else 0.0
        raise ConfigurationError(
            f"the reference has {have} samples (up to t = {(have - 1) * dt:.4g} s on the control "
            f"grid) but the run needs {n} (to t = {t[-1]:.4g} s): simulate at most "
            f"{(have - 1) * dt:.4g} s, or extend the reference")
    r, r_dot, r_ddot = (np.ascontiguousarray(a[:n]) for a in arrays)
    want = ((n, *space.shape), (n, space.nv), (n, space.nv))
    if (r.shape, r_dot.shape, r_ddot.shape) != want:
        raise ConfigurationError(
            f"reference arrays have shapes {r.shape}, {r_dot.shape}, {r_ddot.shape}; expected "
            f"{want[0]}, {want[1]}, {want[2]} on the control grid ({space.name})")
    return r, r_dot, r_ddot


def _with_realism(kernel, space, realism: Realism, rng, n: int, limit):
    """The kernel as the plant sees it: measurement noise, one-period delay, saturation, on the
    kernel's ``state_law`` buffer if it has one (the measured state written in place)."""
    nz_q = rng.normal(0.0, realism.noise_q, (n, space.nv)) if realism.noise_q else None
    nz_v = rng.normal(0.0, realism.noise_qdot, (n, space.nv)) if realism.noise_qdot else None
    integrate, project = space.integrate, space.project_velocity
    flat = space.kind == "joint" and space.flat  # q + dq, v tangent: the noise added in place
    x, law = getattr(kernel, "state_law", (None, kernel))
    low, delay, prev = None if limit is None else -limit, realism.delay, [None]

    def noisy(i, q, v):
        if nz_q is not None:
            if flat:
                q += nz_q[i]
            else:
                q[...] = integrate(q, nz_q[i])
        if nz_v is not None:
            if flat:
                v += nz_v[i]
            else:
                v[...] = project(q, v + nz_v[i])
        tau = law(i, q, v)
        if delay:
            tau, prev[0] = (tau if prev[0] is None else prev[0]), tau.copy()
        return tau if limit is None else np.minimum(np.maximum(tau, low), limit)  # = np.clip

    if x is not None:
        noisy.state_law = (x, noisy)
    if hasattr(kernel, "extras"):
        noisy.extras = kernel.extras
    return noisy


def bad_torque(tau: np.ndarray, t: float) -> str:
    """Why a run stopped at a non-finite or huge torque ``tau`` at time ``t`` [s]."""
    what = "a non-finite" if not np.isfinite(tau).all() else "a huge (> 1e12)"
    return f"the controller produced {what} torque at t = {t:.4f} s: the closed loop diverged"


def first_divergence(t: np.ndarray, speed: np.ndarray, finite: np.ndarray,
                     err: np.ndarray | None, torque: np.ndarray, speed_bound: float,
                     bound: float) -> tuple[str, int] | None:
    """The first bad row of a block of logged rows: (reason, rows to keep: up to it), or None.

    Bad: a speed above ``speed_bound`` [rad/s] or a non-finite state (named first), the largest
    |e_i| of the row (``err``; None: unbounded) above ``bound`` [rad], or else a non-finite or
    huge torque (entries summing beyond TORQUE_BOUND). One entry (``torque``: row) per row.
    """
    n = len(t)
    rows = (~(speed <= speed_bound) | ~finite,
            np.zeros(n, bool) if err is None else ~(err <= bound),
            ~(np.abs(torque.sum(axis=1)) < TORQUE_BOUND))
    first = [int(np.argmax(a)) if a.any() else n for a in rows]
    a = min(first)
    if a == n:
        return None
    if a == first[0]:
        why = (f"speed |v| = {speed[a]:.3g} exceeds speed_bound = {speed_bound:g} at "
               f"t = {t[a]:.4f} s" if np.isfinite(speed[a]) else
               f"non-finite state at t = {t[a]:.4f} s")
    elif a == first[1]:
        why = f"error {err[a]:.3g} rad exceeded the bound {bound:.3g} rad at t = {t[a]:.4f} s"
    else:
        return bad_torque(torque[a], t[a]), a + 1
    return why + ": the closed loop diverged", a + 1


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
    divergence_bound: float | None = None,  # [rad] largest |e_i|; default pi on arms, none else
    speed_bound: float = 1e3,  # [rad/s] largest |v| before the run is called diverged
    raise_on_divergence: bool = False,
    progress: bool = False,
    meta: dict | None = None,
    log_every: int = 1,
    max_memory_bytes: float = MAX_MEMORY_BYTES,
) -> Rollout:
    """Run ``controller`` on ``plant`` along ``reference`` and return the logged :class:`Rollout`.

    ``reference`` has ``sample(t)`` (vectorised over the grid: joint, attitude and sphere
    references) or arrays ``r``, ``r_dot``, ``r_ddot`` covering the control grid. ``q0`` defaults
    to r(0) and ``v0`` to tau_(q0, r0) r_dot(0) (Remark 10: exact tracking from zero error).
    The plant step must divide the control period. ``log_every = N`` logs every N-th control
    step (long runs); the law still runs at every step. Bad input (a controller for another
    space than the plant's, a reference too short, an initial condition outside the law's
    domain, a run too large for memory) raises before any step.
    """
    space = controller.space
    plant_space = getattr(plant, "space", None)
    if plant_space is not None and plant_space.name != space.name:
        raise ConfigurationError(
            f"the controller {controller.name!r} is built for {space.name}, but the plant "
            f"{type(plant).__name__} simulates {plant_space.name}: build both from the same "
            "robot (or space)")
    t = control_grid(duration, dt_control)
    n, every = len(t), int(log_every)
    if every != log_every or every < 1:
        raise ConfigurationError(f"log_every must be an integer >= 1, got {log_every!r}")
    m_max = (n - 1) // every + 1
    q_size, nv = int(np.prod(space.shape)), space.nv
    need = 8.0 * (n * (q_size + 2 * nv) + m_max * (2 * q_size + 7 * nv + 9))
    if need > max_memory_bytes:
        raise ConfigurationError(
            f"{n} control steps ({duration:g} s at {dt_control:g} s) need about "
            f"{need / 1e9:.2f} GB for the reference and the log, over the limit of "
            f"{max_memory_bytes / 1e9:.2f} GB: log every N-th step (log_every / --log-every), "
            "shorten the run, or raise max_memory_bytes")
    r, r_dot, r_ddot = _reference_on(reference, t, space)
    k = int(round(dt_control / plant.dt))
    if k < 1 or abs(k * plant.dt - dt_control) > 1e-9 * dt_control:
        raise ConfigurationError(
            f"the plant step {plant.dt} s must divide the control period {dt_control} s")
    if (realism.noise_q or realism.noise_qdot) and rng is None:
        raise ManitrackError("measurement noise needs a seeded rng (np.random.default_rng(seed))")
    effort_limit = np.asarray((plant_space or space).effort_limit, dtype=float)
    if realism.saturate and not np.isfinite(effort_limit).any():
        raise ConfigurationError(
            f"saturate needs effort limits, and {type(plant).__name__} has none: pass "
            "effort_limit= [N m] to the plant")
    if divergence_bound is None:
        divergence_bound = np.pi if space.kind == "joint" else np.inf

    q0 = r[0].copy() if q0 is None else space.check_configuration(q0, name="q0")
    v0 = np.asarray(controller.transport.apply(q0, r[0], r_dot[0]) if v0 is None else v0,
                    dtype=float)
    certificate = controller.certify(q0, v0, r[0], r_dot[0], r_ddot[0]) if hasattr(
        controller, "certify") else {}
    plant.reset(q0, v0)
    kernel = controller.bind(r, r_dot, r_ddot)
    if realism.noise_q or realism.noise_qdot or realism.delay or realism.saturate:
        kernel = _with_realism(kernel, space, realism, rng, n,
                               effort_limit if realism.saturate else None)

    nx = q_size + nv
    X = np.empty((m_max, nx))  # the logged states, one row [q.ravel(), v] per logged step
    TAU = np.zeros((m_max, nv))  # zeros: a row the law never filled reads as finite
    # the law sees a copy of the plant's state in x[:nx] (its own buffer if it has one)
    x, law = getattr(kernel, "state_law", (np.empty(nx), kernel))
    q_law, v_law, x_log = x[:q_size].reshape(space.shape), x[q_size:nx], x[:nx]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, desc=f"{controller.name:>16s}", unit="step", file=sys.stderr,
                   mininterval=0.5, leave=True)
    bounded, big = bool(np.isfinite(divergence_bound)), TORQUE_BOUND

    def check(lo: int, j: int) -> tuple[str, int] | None:
        """Divergence in logged rows lo..j (:func:`first_divergence`): (reason, rows to keep)."""
        rows = slice(lo * every, j * every + 1, every)
        Qb, Vb = X[lo:j + 1, :q_size].reshape(-1, *space.shape), X[lo:j + 1, q_size:]
        err = np.abs(space.difference_batch(r[rows], Qb)).max(axis=1) if bounded else None
        stop = first_divergence(t[rows], np.sqrt(np.einsum("ni,ni->n", Vb, Vb)),
                                np.isfinite(Qb.reshape(len(Qb), -1)).all(1), err,
                                TAU[lo:j + 1], speed_bound, divergence_bound)
        if bar is not None:
            bar.update(j * every - bar.n)
        return None if stop is None else (stop[0], lo + stop[1])

    q_now, v_now, torque_in, step = plant.hot_loop_io()  # unchecked: see check()
    advance = step

    if k > 1:

        def advance() -> None:
            for _ in range(k):
                step()

    # The law runs on a copy of the plant's state (x); the plant steps with the torque unchecked;
    # every CHECK_EVERY rows the block is checked: a bad torque is found there (the plants keep
    # non-finite states, MuJoCo's auto-reset is off). Unlogged steps' torque is checked at once.
    j = lo = 0
    i = -1
    stop: tuple[str, int] | None = None
    t_wall, t_cpu = time.perf_counter(), time.thread_time()
    try:
        while stop is None and lo < m_max:
            for i in range(lo * every, min((lo + CHECK_EVERY) * every, n)):
                j, unlogged = divmod(i, every)
                q_law[...] = q_now
                v_law[...] = v_now
                if not unlogged:
                    X[j] = x_log
                    TAU[j] = tau = law(i, q_law, v_law)
                else:
                    tau = law(i, q_law, v_law)
                    s = sum(tau.tolist())  # NaN or inf if any entry is
                    if not -big < s < big:
                        stop = check(lo, j) or (bad_torque(tau, t[i]), j + 1)
                        break
                torque_in[...] = tau
                advance()
            stop = stop or check(lo, j)
            lo = j + 1
    except Exception as exc:  # the law is undefined at this state (e.g. the antipode), or the
        # plant or the law failed on a state a bad torque made: rows lo..j say which
        stop = check(lo, j)
        if stop is None:
            if not isinstance(exc, ManitrackError):
                raise
            keep = j + (i != j * every)  # rows complete before step i
            stop = (f"{exc} (at t = {t[i]:.4f} s): the run stopped", keep)
    steps = i + 1
    wall, cpu = time.perf_counter() - t_wall, time.thread_time() - t_cpu
    if bar is not None:
        bar.update(n - bar.n)
        bar.close()
    reason, m = stop if stop is not None else (None, m_max)
    if reason is not None and m == 1 < m_max:  # diverged at the first step: the log keeps the
        if j == 0:  # row it made (a log has two samples); unreached (log_every > 1): NaN
            X[1] = np.r_[np.ravel(q_now), v_now] if every == 1 else np.nan
            TAU[1] = np.nan
        m = 2
    extras = {key: np.asarray(a)[::every][:m] for key, a in
              kernel.extras(steps if every > 1 else m).items()} if hasattr(
        kernel, "extras") else {}
    del kernel, law, x  # the kernel's own buffers (adaptive-pd's log) go before the Rollout's
    grid = slice(0, m * every, every)
    Q = np.ascontiguousarray(X[:m, :q_size]).reshape(m, *space.shape)
    V = np.ascontiguousarray(X[:m, q_size:])
    X = check = None  # (the rows are in Q and V now: the buffer goes)
    tau = TAU[:m]
    for a in (Q, V, tau, *extras.values()):  # final, this run's own: the Rollout keeps them
        a.setflags(write=False)
    rollout = finish_rollout(
        controller, t[grid], Q, V, r[grid], r_dot[grid], r_ddot[grid], tau,
        meta={
            **(meta or {}), **certificate, "controller": controller.name,
            "plant": type(plant).__name__, "dt_control": dt_control, "dt_plant": plant.dt,
            "log_every": every, "duration_requested_s": float(duration),
            "realism": realism.describe(), "diverged": reason is not None, "reason": reason,
            "wall_time_s": wall,
            "cpu_time_s": cpu,  # the loop's CPU time (thread): steadier than wall under load
            "controller_config": controller.describe(),
            "effort_limit": [float(x) if np.isfinite(x) else None for x in effort_limit]},
        extras=extras,
    )
    if reason is not None and raise_on_divergence:
        raise DivergenceError(reason, rollout)
    return rollout


def finish_rollout(controller, t, Q, V, r, r_dot, r_ddot, TAU, meta, extras=None,
                   ee=None) -> Rollout:
    """The Rollout of a run, with e, edot, phi, W_total and error derived from the logged
    state, vectorised (module docstring), plus the kernel's extras and, for arms, ee_pos and
    ee_pos_ref (``ee``: both, when the caller has them: the lockstep engine's)."""
    space = controller.space
    e = space.difference_batch(r, Q)
    edot = controller.transport.velocity_error_batch(Q, V, r, r_dot)
    ef = controller.error_function
    # an error function not of e alone (SE(3)'s, task-space-pd's) evaluates itself on (q, r)
    phi = ef.values_at(Q, r) if hasattr(ef, "values_at") else ef.values(e)
    derived = {"e": e, "edot": edot, "phi": phi, "error": np.sqrt(np.einsum("ni,ni->n", e, e)),
               "W_total": phi + 0.5 * controller.kinetic_batch(Q, edot)}
    for a in derived.values():  # made here: the Rollout keeps them uncopied
        a.setflags(write=False)
    arrays = {"t": t, "q": Q, "v": V, "r": r, "r_dot": r_dot, "r_ddot": r_ddot, "torque": TAU,
              **derived}
    meta = {"kind": space.kind, "space": space.name, "dof_names": list(space.dof_names),
            "label": controller.name, **meta}  # the caller's values first
    robot = getattr(controller, "robot", None)
    if robot is not None:
        arrays["ee_pos"], arrays["ee_pos_ref"] = ee or (robot.ee_positions(Q),
                                                        robot.ee_positions(r))
        if "robot" not in meta:  # (robot_meta resolves paths: not when the caller has it)
            meta["robot"] = robot_meta(robot)
    return Rollout(arrays={**arrays, **(extras or {})}, meta=meta)


def robot_meta(robot) -> dict:
    """What a saved run needs to find its robot again (replay, re-analysis)."""
    from manitrack.model.registry import registry_dirs

    kind, _, where = robot.source.partition(":")  # a registry name, or a file given by path
    return {
        "spec": (robot.name if kind == "registry" and Path(where).parent in registry_dirs()
                 else where),
        "source": robot.source, "name": robot.name, "joint_names": list(robot.joint_names),
        "nq": robot.nq, "nv": robot.nv, "locked_joints": dict(robot.locked_joints),
        "package_dirs": list(robot.package_dirs), "ee_frame": robot.ee_frame,
        "effort_limit": [float(x) if np.isfinite(x) else None for x in robot.effort_limit]}
