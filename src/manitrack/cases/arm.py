"""The arm case: a robot arm on R^n (Section 5), its experiment and how to run it.

:func:`prepare` builds the plant's and the controllers' models (they differ under mismatch),
checks the reference against the limits and the gains against discrete-time stability before
any simulation; :func:`run_experiment` returns one Rollout per controller. Gains: one natural
frequency and damping ratio, or each law's own (docs/experiments.md).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from manitrack.controllers import CONTROLLERS, make_controller
from manitrack.controllers.adaptive import ADAPT_MODES
from manitrack.controllers.gains import (
    Gains,
    check_discrete_stability,
    enforce_stability,
    integration_scheme,
    natural_frequency_gains,
)
from manitrack.errors import ConfigurationError, ManitrackError
from manitrack.experiment import (
    as_dict,
    bad,
    check_step_count,
    floats,
    is_number,
    load_config,
    names,
    number,
    numbers,
    param,
    validate,
)
from manitrack.model import load_robot
from manitrack.rollout import Rollout
from manitrack.simulate import Realism, robot_meta, simulate
from manitrack.trajectories import REFERENCE_KINDS, check_limits, make_reference
from manitrack.trajectories.ee import TEXT_PARAMETERS
from manitrack.trajectories.joint import reference_params

PLANTS = ("mujoco", "pinocchio")
DEFAULT_OMEGA_N = 20.0  # [rad/s], when no explicit gains are given
DEFAULT_ZETA = 1.0
#: [1/s] augmented PID's integral rate (Ki = rate Kp) when the experiment gives none
DEFAULT_INTEGRAL_RATE = 4.0
POSITIVE = (0.0, None, "open")
#: bounds of reference parameters whose huge values overflow the reference or its memory
PARAM_RANGES = {"amplitude": (-10.0, 10.0), "offset": (-10.0, 10.0), "n_harmonics": (1, 100),
                "frequency_hz": (0.0, 100.0), "base_frequency_hz": (0.0, 100.0),
                "ik_dt": (1e-4, 1.0)}
LAW_KEYS = ("controllers",)  # one run per law; a sweep's table names it in its law column
RP, RG = "robot and plant", "reference and gains"
AD, MR = "adaptive-pd and augmented-pid", "mismatch and realism (all off by default)"
#: param() of the fields of each help group (the group is their flags' section of --help)
rp, rg, ad, mr = (functools.partial(param, group=g) for g in (RP, RG, AD, MR))


def _param_value(key: str, name: str, v: Any) -> Any:
    if v is None or is_number(v):
        low, high = PARAM_RANGES.get(name, (-np.inf, np.inf))
        if v is not None and not low <= v <= high:
            raise ConfigurationError(f"{key}.{name} must be a finite number in [{low:g}, "
                                     f"{high:g}], got {v!r}")
        return v
    if isinstance(v, str) and name in TEXT_PARAMETERS:  # e.g. an ee-file's path, a plane name
        return v
    if isinstance(v, (list, tuple)):
        return [_param_value(key, name, x) for x in v]
    raise ConfigurationError(
        f"{key}.{name} must be a number or a list of numbers, got {v!r} "
        f"({type(v).__name__}); e.g. {{\"{name}\": 0.2}} (text only for "
        f"{', '.join(sorted(TEXT_PARAMETERS))})")


def _trajectory_params(key, v):
    if not isinstance(v, Mapping):
        raise bad(key, v, 'a table of reference parameters, e.g. {"amplitude": 0.2}')
    return {str(k): _param_value(key, str(k), x) for k, x in v.items()}


def _gain_table(key, v):
    if not isinstance(v, Mapping):
        raise bad(key, v, 'a table {law: {kp = ..., kd = ...}}, e.g. from --gains '
                  'augmented-pd:kp=100:kd=20')
    out = {}
    for law, g in v.items():
        if law not in CONTROLLERS:
            raise ConfigurationError(f"{key}: unknown controller {law!r}; choose from "
                                     f"{', '.join(CONTROLLERS)}")
        if not isinstance(g, Mapping) or set(g) != {"kp", "kd"}:
            raise ConfigurationError(f"{key}.{law} must give exactly kp and kd (in "
                                     f"{CONTROLLERS[law].gain_units} units), got {g!r}; on the "
                                     "command line write --gains LAW:kp=VALUES:kd=VALUES with "
                                     "VALUES one number or one per joint, e.g. --gains "
                                     "computed-torque:kp=400:kd=40")
        out[law] = {k: numbers(f"{key}.{law}.{k}", g[k], POSITIVE) for k in ("kp", "kd")}
    return out


def _error_norm_or_vector(key, v):
    if isinstance(v, (list, tuple, np.ndarray)):
        return numbers(key, v, (-2 * np.pi, 2 * np.pi))
    return number(key, v, (0.0, 2 * np.pi))


def _adaptation_gain(key, v):
    """An explicit diagonal Gamma: one positive number, or one per adapted parameter."""
    items = v if isinstance(v, (list, tuple, np.ndarray)) else [v]
    if not items or not all(is_number(x) for x in items):
        raise bad(key, v, "a number or a list of numbers (one per adapted parameter)")
    vals = tuple(float(x) for x in items)
    if not np.all(np.isfinite(vals)):
        raise ConfigurationError(f"{key} (Gamma) is not finite: {list(vals)}; pass finite "
                                 "positive values")
    if min(vals) <= 0:
        raise ConfigurationError(
            f"{key} (Gamma) must be positive definite: got {list(vals)}; give positive values "
            "[param^2 / (N m rad)], or drop it to use --adaptation-rate")
    return vals


def _json_object(text: str) -> dict:
    try:
        return json.loads(text)  # its type is checked by Experiment (trajectory_params)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"not JSON ({exc}): {text!r}; write e.g. "
                                         '\'{"amplitude": 0.2}\'') from None


@dataclass(frozen=True)
class Experiment:
    """Everything that defines an arm run. Keys are the CLI flags (``--omega-n`` -> omega_n).

    Each field carries its default, unit, range and help (:func:`manitrack.experiment.param`):
    the flags, TOML keys and checks are derived from them. To add a key, add a field.
    """

    robot: str = param("ur5", flag=False, path="file")  # with urdf: the URDF's file name
    urdf: str | None = param(None, flag=False, path="file")
    model_urdf: str | None = rp(
        None, "the controllers' model (e.g. manitrack identify's identified.urdf); the plant "
        "stays the robot's, --inertia-scale is ignored (default: the robot's own model)",
        path="file")
    package_dirs: tuple[str, ...] = param((), flag=False, path="dirs")
    fixed_base: bool = param(False, flag=False)  # weld a floating base to the world
    plant: str = rp("mujoco", "the simulated robot: MuJoCo (an independent engine) or "
                    "Pinocchio's ABA", choices=PLANTS, what="plant")
    integrator: str | None = rp(None, "plant integrator (mujoco: euler, implicitfast, rk4; "
                                "pinocchio: semi-implicit-euler, rk4; default euler / "
                                "semi-implicit-euler)")
    controllers: tuple[str, ...] = param(
        ("augmented-pd", "computed-torque", "pd-gravity", "adaptive-pd"), choices=CONTROLLERS,
        what="controller", flag=False)
    trajectory: str = rg("sine", "a joint reference, or an end-effector path (ee-*) turned "
                         "into joints by IK", choices=REFERENCE_KINDS, what="trajectory")
    trajectory_params: dict = rg(
        help='JSON object of reference parameters, e.g. \'{"amplitude": 0.2}\' (default: the '
        "reference's own)", factory=dict, check=_trajectory_params, type=_json_object,
        path="table", unit={"amplitude": "rad", "phase": "rad", "frequency_hz": "Hz",
                            "base_frequency_hz": "Hz"})
    retime: bool = rg(False, "time the reference's path to 90%% of the URDF's velocity and "
                      "effort limits (TOPP-RA); the run lasts the retimed duration")
    duration: float = rg(5.0, "simulated time [s]", unit="s", range=POSITIVE)
    dt_control: float = rg(1e-3, "control period [s]", unit="s", range=POSITIVE)
    dt_plant: float | None = rg(None, "plant step [s] (default: the control period)", unit="s",
                                range=POSITIVE)
    omega_n: float | None = rg(
        None, "natural frequency of the error dynamics [rad/s] (default: 20; not with "
        "--kp/--kd)", unit="rad/s", range=POSITIVE)
    zeta: float | None = rg(None, "damping ratio (default: 1)", unit="-", range=POSITIVE)
    kp: tuple[float, ...] | None = rg(
        None, "explicit Kp for every law: one value or one per joint, in the law's units "
        "(torque [N m/rad] for augmented-pd, pd-gravity; acceleration [1/s^2] for "
        "computed-torque) (default: from --omega-n)", range=(0.0, 1e9, "open"))
    kd: tuple[float, ...] | None = rg(
        None, "explicit Kd, as --kp ([N m s/rad] or [1/s]) (default: from --omega-n and "
        "--zeta)", range=(0.0, 1e9, "open"))
    gains: dict = param(factory=dict, check=_gain_table, flag=False)  # {law: {kp, kd}}
    compensate_damping: bool | None = rg(None, "cancel the URDF's joint damping D qdot in the "
                                         "laws (default: iff --plant-damping)")
    compensate_friction: bool = rg(
        False, "cancel the plant's Coulomb friction as it applies it (MuJoCo: the inverse of "
        "its frictionloss constraint; Pinocchio: F tanh(qdot / 1e-3 rad/s))")
    initial_error: float | tuple[float, ...] = rg(
        0.05, "e(0) [rad]: one value = its norm, in a random direction drawn from --seed; or "
        "one value per joint", unit="rad", check=_error_norm_or_vector, type=floats)
    initial_velocity: tuple[float, ...] | None = rg(
        None, "qdot(0) [rad/s], one value or one per joint (default: r_dot(0))", unit="rad/s",
        range=(-1e3, 1e3))
    seed: int = rg(0, "seed of every random draw, an integer >= 0")
    log_every: int = rg(1, "log every N-th control step, for long runs (default: 1: every "
                        "step)", range=(1, None), metavar="N")
    allow_unstable: bool = rg(False, "run even if the sampled closed loop is predicted unstable")
    check_limits: bool = param(True, flag=False)
    # realism / mismatch (all off by default)
    payload: float = mr(0.0, "[kg] point mass at the end effector, plant only", unit="kg",
                        range=(0.0, 1e4))
    inertia_scale: float = mr(1.0, "controller's model: link masses and inertias x this",
                              unit="-", range=(0.0, 1e3, "open"))
    plant_damping: bool = mr(False, "plant applies the URDF's viscous joint damping (the laws "
                             "cancel it as the plant integrates it, unless "
                             "--no-compensate-damping)")
    plant_friction: bool = mr(False, "plant applies the URDF's Coulomb joint friction")
    typical_losses: bool = mr(False, "plant: typical joint friction and damping where the URDF "
                              "gives none, applied with --plant-damping / --plant-friction (on "
                              "under --realistic; docs/damping-friction.md)")
    saturate: bool = mr(False, "clip torques at the effort limits")
    noise_q: float = mr(0.0, "[rad] std of measurement noise on q", unit="rad", range=(0.0, 10.0))
    noise_qdot: float = mr(0.0, "[rad/s] std of measurement noise on qdot", unit="rad/s",
                           range=(0.0, 1e3))
    delay: bool = mr(False, "one-period torque delay")
    # adaptive-pd (controllers/adaptive.py)
    adapt: str = ad("all", "adaptive-pd: adapt every link's inertial parameters or only those "
                    "of an unknown payload at --adapt-frame", choices=ADAPT_MODES,
                    what="--adapt mode")
    adapt_frame: str | None = ad(None, "frame the adapted payload is attached to (default: the "
                                 "end-effector frame)")
    adaptation_rate: float = ad(2.0, "[1/s] decay rate of the fastest parameter mode under the "
                                "default Gamma", unit="1/s", range=POSITIVE)
    adaptation_gain: tuple[float, ...] | None = ad(
        None, "explicit diagonal Gamma: one value or one per adapted parameter [param^2 / "
        "(N m rad)] (default: set from --adaptation-rate)", check=_adaptation_gain)
    payload_radius: float = ad(0.2, "[m] the adapted payload's mass lies within this sphere "
                               "about its frame", unit="m", range=POSITIVE)
    ki: tuple[float, ...] | None = ad(
        None, "augmented-pid: explicit per-joint integral gain [N m / (rad s)] (default: "
        "--integral-rate x Kp)", range=(0.0, None))
    integral_rate: float | None = ad(
        None, "augmented-pid: Ki = this x Kp [1/s] (default: 4, or half the largest stable "
        "rate where 4 is unstable)", unit="1/s", range=POSITIVE)

    #: keys of 0.1.0 files -> their name now (the TOML key is the flag's name)
    RENAMED: ClassVar[dict] = {"payload_kg": ("payload",),
                               "plant_urdf_dynamics": ("plant_damping", "plant_friction")}

    def __post_init__(self) -> None:
        validate(self)
        if not self.controllers:
            raise ConfigurationError("no controller given; pass e.g. --controllers augmented-pd")
        if len(set(self.controllers)) < len(self.controllers):  # one run, one log per law
            raise ConfigurationError(f"controllers {', '.join(self.controllers)} name a law twice; "
                                     "give each once")
        if self.adapt_frame is not None and self.adapt != "payload":
            raise ConfigurationError("adapt_frame (--adapt-frame) is the adapted payload's frame: "
                                     "it needs adapt = payload (--adapt payload)")
        reference_params(REFERENCE_KINDS, self.trajectory, self.trajectory_params)
        explicit = self.kp is not None or self.kd is not None  # the gains: one way, each law's
        if explicit and (self.kp is None or self.kd is None):
            raise ConfigurationError("give both kp and kd (--kp and --kd), or neither to use "
                                     "omega_n and zeta")
        if explicit and (self.omega_n is not None or self.zeta is not None):
            raise ConfigurationError(
                "kp / kd and omega_n / zeta both set the gains: give either explicit gains "
                "(--kp, --kd) or a natural frequency (--omega-n, --zeta), not both")
        if explicit and self.gains:
            raise ConfigurationError("give explicit gains either for every law (--kp, --kd) or "
                                     "per law (--gains LAW:kp=...:kd=...), not both")
        if explicit and len({CONTROLLERS[c].gain_units for c in self.controllers}) > 1:
            raise ConfigurationError(
                "--kp / --kd are read in each law's own units: torque units [N m/rad, "
                "N m s/rad] by augmented-pd and pd-gravity, acceleration units [1/s^2, 1/s] "
                f"by computed-torque; {', '.join(self.controllers)} mix both. Give each law "
                "its own gains: --gains augmented-pd:kp=...:kd=... --gains "
                "computed-torque:kp=...:kd=...")
        for law in self.gains:
            if law not in self.controllers:
                raise ConfigurationError(f"gains are given for {law!r}, which is not among the "
                                         f"controllers ({', '.join(self.controllers)})")
        if self.gains and all(c in self.gains for c in self.controllers) and (
                self.omega_n is not None or self.zeta is not None):
            raise ConfigurationError("every law has explicit gains (gains / --gains), so "
                                     "omega_n / zeta would be ignored: drop --omega-n / --zeta")
        check_step_count(self.duration, self.dt_control, self.log_every)
        if self.urdf is not None:  # the robot is the URDF: recorded by its file's name
            object.__setattr__(self, "robot", Path(self.urdf).name)
        if self.dt_plant is not None:  # the plant's steps count too
            check_step_count(self.duration, self.dt_plant)
        if self.compensate_damping is None:
            object.__setattr__(self, "compensate_damping", bool(self.plant_damping))
        try:
            integration_scheme(self.integrator)
        except ManitrackError as exc:
            raise ManitrackError(f"{exc} (--integrator)") from None

    def realism(self) -> Realism:
        return Realism(payload_kg=self.payload, **{
            f.name: getattr(self, f.name) for f in dataclasses.fields(Realism)
            if f.name != "payload_kg"})

    def as_dict(self) -> dict[str, Any]:
        return as_dict(self)


def load_experiment_file(path: str | Path, command: str = "compare") -> dict[str, Any]:
    """Read a TOML experiment for ``command``: top-level keys are the flags' names.

    ``run`` reads ``controller = "..."`` (one law), ``compare`` reads ``controllers = [...]``;
    a key the command does not use, a 0.1.0 key (``payload_kg``, ``plant_urdf_dynamics``) and a
    value of the wrong type are refused with the key named. A ``[trajectory_params]`` table passes
    parameters to the reference; a ``[gains.<law>]`` table (kp, kd) gives one law its gains.
    """
    def one_law(data: dict) -> None:  # run: controller = "..."; compare: controllers = [...]
        one = command == "run"
        if one and "controllers" in data or not one and "controller" in data:
            raise ConfigurationError(
                f"{path}: 'manitrack run' runs one law: use controller = \"...\" instead of "
                "controllers (or run 'manitrack compare')" if one else f"{path}: 'manitrack "
                "compare' reads a list: use controllers = [\"...\"] instead of controller (or "
                "run 'manitrack run')")
        if "controller" in data:
            if not isinstance(data["controller"], str):
                raise bad("controller", data["controller"], "one controller name")
            data["controllers"] = (data.pop("controller"),)

    return load_config(path, Experiment, command=command, case="arm",
                       allowed={*names(Experiment), "controller"}, convert=one_law)


@dataclass(frozen=True)
class Setup:
    """The built pieces of an experiment (models, reference, gains), before any simulation."""

    experiment: Experiment
    robot: Any  # the true robot (plant)
    controller_robot: Any  # the controller's model (scaled under mismatch)
    reference: Any
    gains: dict[str, Gains]
    stability: dict[str, Any]
    controllers: dict[str, Any]  # as prepare() checked them, to describe (each run builds its own)
    q0: np.ndarray
    v0: np.ndarray


def prepare(exp: Experiment, shared: dict | None = None) -> Setup:
    """Build models, reference, gains and initial state; validate everything before running.
    ``shared``: a dict kept across runs (a sweep's), where runs with equal robot or reference
    settings find one robot or reference object, loaded or built and checked against the limits
    once (a reference drawn from the seed is each run's own)."""
    shared = {} if shared is None else shared
    where = (exp.urdf or exp.robot, exp.package_dirs, exp.fixed_base)
    if where not in shared:
        shared[where] = load_robot(where[0], package_dirs=where[1], fixed_base=where[2])
    robot = shared[where]
    robot = robot.with_typical_losses() if exp.typical_losses else robot
    ctrl_robot = robot if exp.inertia_scale == 1.0 else robot.with_scaled_inertia(
        exp.inertia_scale, note=f"controller model: link inertias x {exp.inertia_scale}")
    if exp.model_urdf:  # the controllers' own model; the inertia scaling then does not apply
        ctrl_robot = dataclasses.replace(  # the robot's name: the same joint space
            load_robot(exp.model_urdf, package_dirs=exp.package_dirs,
                       locked_joints=robot.locked_joints, ee_frame=robot.ee_frame),
            name=robot.name, inertia_note=f"controller model: {Path(exp.model_urdf).name}")
        if ctrl_robot.joint_names != robot.joint_names:
            raise ConfigurationError(
                f"--model-urdf {exp.model_urdf} has joints {list(ctrl_robot.joint_names)}, the "
                f"robot {list(robot.joint_names)}: give a model of the same arm")
        exp = dataclasses.replace(exp, inertia_scale=1.0)  # recorded as applied: not at all
    rng = np.random.default_rng(exp.seed)
    key = (*where, exp.typical_losses, exp.trajectory, repr(exp.trajectory_params), exp.duration,
           exp.dt_control, exp.retime, exp.check_limits)  # what the reference and its check use
    hit = shared.get(key)
    if hit is None:
        state = rng.bit_generator.state
        reference = make_reference(exp.trajectory, robot, duration=exp.duration, rng=rng,
                                   retime=exp.retime, **exp.trajectory_params)
        T = reference.duration if exp.retime else exp.duration  # the run lasts the retimed path
        if exp.check_limits:
            grid = np.linspace(0.0, T, min(2001, int(T / exp.dt_control) + 1))
            check_limits(robot, reference.sample(grid))
        hit = reference, *(reference.sample(np.linspace(0.0, T, k)) for k in (9, 1))  # + start
        if rng.bit_generator.state == state:  # (not drawn from rng)
            if len(shared) >= 256:  # memory does not grow with the runs
                shared.clear()
            shared[key] = hit
    reference, samples, ref0 = hit
    if exp.retime:
        exp = dataclasses.replace(exp, duration=reference.duration)
    dt_plant = exp.dt_plant or exp.dt_control
    gains, stability, controllers = {}, {}, {}
    plant_robot = robot.with_payload(exp.payload) if exp.payload else robot
    for name in exp.controllers:
        cls = CONTROLLERS[name]
        given = exp.gains.get(name, {"kp": exp.kp, "kd": exp.kd})  # per law, else shared
        # gains of no run's model (given ones, omega_n^2 I and 2 zeta omega_n I) are made once
        gkey = (cls.gain_units, ctrl_robot.joint_names, repr(given), exp.omega_n, exp.zeta)
        g = shared.get(gkey)
        if g is None and given["kp"] is not None:  # explicit gains (one value broadcasts)
            kp, kd = (np.asarray(given[k], float) for k in ("kp", "kd"))
            g = shared[gkey] = Gains(kp[0] if kp.size == 1 else kp, kd[0] if kd.size == 1
                                     else kd, cls.gain_units, ctrl_robot.joint_names)
        elif g is None:  # omega_n, zeta (their defaults when not given)
            omega_n = DEFAULT_OMEGA_N if exp.omega_n is None else exp.omega_n
            zeta = DEFAULT_ZETA if exp.zeta is None else exp.zeta
            # M + h D when the laws invert the plant's implicit damping (docs/experiments.md)
            g = natural_frequency_gains(ctrl_robot, omega_n, zeta, units=cls.gain_units,
                                        armature=damping_step(exp) * ctrl_robot.damping
                                        if exp.compensate_damping else 0.0)
            if cls.gain_units == "acceleration":
                shared[gkey] = g
        auto = name == "augmented-pid" and exp.ki is None and exp.integral_rate is None
        note = ""
        while True:
            # the controller is built here too, so that its own checks (adaptation gain and
            # frame, integral gain, task-space validity) refuse bad input before any simulation
            controller = make_controller(name, ctrl_robot, g,
                                         **controller_options(exp, name, reference))
            check = [(g, samples.r)]
            if getattr(cls, "takes_frame", False):  # task-space-pd: valid along the reference?
                grid = np.linspace(0.0, exp.duration, 51)
                controller.check_reference(reference.sample(grid).r, grid)
                # it linearises to the joint gains (H(r), Kd) at each sample: check those
                check = [(controller.linearised_gains(rk), rk[None]) for rk in samples.r]
            report = max((check_discrete_stability(
                plant_robot, gk, dt_control=exp.dt_control, dt_plant=dt_plant,
                configurations=qk, plant_damping=robot.damping if exp.plant_damping else None,
                compensate_damping=exp.compensate_damping, damping_step=damping_step(exp),
                integrator=exp.integrator, delay=exp.delay, controller_robot=ctrl_robot,
                ki=getattr(controller, "ki", None)) for gk, qk in check),
                key=lambda rep: rep.spectral_radius)
            if not auto or report.ki_scale_max is None:
                break
            # the default rate is beyond this arm's integral bound: half the largest stable one
            rate = float(f"{0.5 * report.ki_scale_max * DEFAULT_INTEGRAL_RATE:.3g}")
            exp, auto = dataclasses.replace(exp, integral_rate=rate), False
            note = (f"; integral rate {rate:g} 1/s, half the largest stable one (the default "
                    f"{DEFAULT_INTEGRAL_RATE:g} 1/s is unstable on this arm)")
        report = dataclasses.replace(report, reason=report.reason + note)
        enforce_stability(report, allow_unstable=exp.allow_unstable)
        gains[name], controllers[name] = g, controller
        stability[name] = {"stable": report.stable, "spectral_radius": report.spectral_radius,
                           "reason": report.reason}
    q0 = robot.integrate(ref0.r[0], _initial_error(exp, robot, rng))
    v0 = (ref0.r_dot[0].copy() if exp.initial_velocity is None
          else _per_joint(exp.initial_velocity, robot, "initial_velocity", "[rad/s]"))
    return Setup(exp, robot, ctrl_robot, reference, gains, stability, controllers, q0, v0)


def controller_options(exp: Experiment, name: str, reference=None) -> dict[str, Any]:
    """The constructor options of law ``name`` from the experiment (and, for a task-space law,
    the end-effector frame of the reference)."""
    opts: dict[str, Any] = {
        "compensate_damping": exp.compensate_damping,
        "damping_step": damping_step(exp),
        "compensate_friction": exp.compensate_friction,
    }
    if exp.compensate_friction and exp.plant == "mujoco":  # invert its frictionloss constraint
        from manitrack.plants.mujoco_plant import frictionloss_solver

        opts["friction_solver"] = frictionloss_solver(exp.dt_plant or exp.dt_control)
    if name == "adaptive-pd":
        opts.update(adapt=exp.adapt, adapt_frame=exp.adapt_frame,
                    adaptation_rate=exp.adaptation_rate, payload_radius=exp.payload_radius,
                    gamma=None if exp.adaptation_gain is None else np.asarray(exp.adaptation_gain),
                    dt_control=exp.dt_control)
    if getattr(CONTROLLERS[name], "takes_frame", False):
        opts["frame"] = getattr(reference, "frame", None)
    if name == "augmented-pid":
        opts.update(ki=None if exp.ki is None else np.asarray(exp.ki),
                    integral_rate=exp.integral_rate or DEFAULT_INTEGRAL_RATE,
                    dt_control=exp.dt_control)
    return opts


def damping_step(exp: Experiment) -> float:
    """h of the implicit-damping inverse the laws use: the plant step when the plant integrates
    its damping implicitly (Euler, implicitfast), 0 for RK4 (damping explicit: D v alone)."""
    implicit = integration_scheme(exp.integrator) == "implicit-euler"
    return float(exp.dt_plant or exp.dt_control) if implicit else 0.0


def _per_joint(values, robot, key: str, unit: str) -> np.ndarray:
    """A per-joint vector from one value (broadcast) or nv values."""
    v = np.asarray(values, float)
    if v.size == 1:
        return np.full(robot.nv, float(v.ravel()[0]))
    if v.shape != (robot.nv,):
        raise ConfigurationError(
            f"{key} has {v.size} entries, expected {robot.nv} {unit} (one per joint: "
            f"{list(robot.joint_names)}) or a single value"
        )
    return v


def _initial_error(exp: Experiment, robot, rng: np.random.Generator) -> np.ndarray:
    """e(0) = q(0) (-) r(0) [rad]: given per joint, or a norm in a direction drawn from rng."""
    if isinstance(exp.initial_error, tuple):
        return _per_joint(exp.initial_error, robot, "initial_error", "[rad]")
    if exp.initial_error == 0:
        return np.zeros(robot.nv)
    direction = rng.normal(size=robot.nv)
    return direction * (exp.initial_error / np.linalg.norm(direction))


def make_plant(exp: Experiment, robot):
    """The plant of an experiment (true robot, with the payload)."""
    dt = exp.dt_plant or exp.dt_control
    kwargs: dict[str, Any] = {"dt": dt, "damping": exp.plant_damping,
                              "friction": exp.plant_friction}
    if exp.integrator is not None:
        kwargs["integrator"] = exp.integrator
    if exp.plant == "mujoco":
        from manitrack.plants.mujoco_plant import MujocoPlant

        return MujocoPlant(robot, payload_kg=exp.payload, **kwargs)
    from manitrack.plants.pinocchio_plant import PinocchioPlant

    return PinocchioPlant(robot.with_payload(exp.payload) if exp.payload else robot, **kwargs)


def run_experiment(exp: Experiment, *, progress: bool = False, setup: Setup | None = None):
    """Run every controller of ``exp`` on a fresh plant; return ``{controller: Rollout}``."""
    return dict(each_run(exp, progress=progress, setup=setup))


def each_run(exp: Experiment, *, progress: bool = False, setup: Setup | None = None):
    """:func:`run_experiment` one controller at a time: yields ``(controller, Rollout)`` as
    each run ends (the caller may drop a Rollout before the next run starts)."""
    setup = setup or prepare(exp)
    exp = setup.experiment  # with what prepare chose (the integral rate)
    rng = np.random.default_rng(exp.seed + 1)
    plant = make_plant(exp, setup.robot)
    for name in exp.controllers:
        controller = make_controller(
            name, setup.controller_robot, setup.gains[name],
            **controller_options(exp, name, setup.reference))
        noise_rng = np.random.default_rng(rng.integers(2**63))
        try:
            plant.reset(setup.q0, setup.v0)
        except ConfigurationError as exc:
            raise ManitrackError(
                f"initial state rejected ({exc}); lower initial_error or move the reference "
                "away from the joint limits"
            ) from exc
        ro = simulate(
            plant, controller, setup.reference,
            duration=exp.duration, dt_control=exp.dt_control, q0=setup.q0, v0=setup.v0,
            realism=exp.realism(), rng=noise_rng, progress=progress, log_every=exp.log_every,
            meta={
                "experiment": exp.as_dict(),  # (meta "plant" is the plant's class: simulate's)
                "plant_report": plant.report(),
                "stability": setup.stability[name],
                "label": name,
                "reference": setup.reference.describe(),
                # the controller's model may be scaled: record the true robot for replay
                "robot": robot_meta(setup.robot),
            },
        )
        if hasattr(setup.reference, "task_arrays"):  # an end-effector reference: its frame
            ro = Rollout(arrays={**ro.arrays, **setup.reference.task_arrays(ro.t, ro.q)},
                         meta={**ro.meta, "ee_reference": setup.reference.describe()})
        yield name, ro
        del ro  # the caller's to keep or drop: not held during the next run
