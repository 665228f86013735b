"""One experiment, described by plain values (CLI flags or a TOML file), and how to run it.

An :class:`Experiment` names the robot, plant, reference, gains, mismatch and timing.
:func:`run_experiment` builds the models (the plant's and the controller's, which differ under
mismatch), checks the reference against the limits and the gains against discrete-time
stability *before* simulating, and returns one :class:`~manitrack.rollout.Rollout` per controller.

Gains are given once, as a natural frequency omega_n [rad/s] and damping ratio zeta, and turned
into each law's own units (see :func:`manitrack.controllers.gains.natural_frequency_gains`), so
the laws are compared at the same nominal bandwidth. Explicit gains are read in each law's own
units: torque units (Kp [N m/rad], Kd [N m s/rad]) by augmented-pd and pd-gravity, acceleration
units (Kp [1/s^2], Kd [1/s]) by computed-torque. ``kp``/``kd`` give every law the same values
(refused when the laws' units differ); ``gains = {law: {kp, kd}}`` gives each law its own. One
value broadcasts to every joint.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomllib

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
from manitrack.model import load_robot
from manitrack.model.catalog import did_you_mean
from manitrack.rollout import Rollout
from manitrack.simulate import Realism, robot_meta, simulate
from manitrack.trajectories.ee import TEXT_PARAMETERS
from manitrack.trajectories import REFERENCE_KINDS, check_limits, make_reference
from manitrack.trajectories.joint import reference_params

PLANTS = ("mujoco", "pinocchio")
DEFAULT_OMEGA_N = 20.0  # [rad/s], when no explicit gains are given
DEFAULT_ZETA = 1.0


@dataclass(frozen=True)
class Experiment:
    """Everything that defines a run. Keys are the CLI flags (``--omega-n`` -> omega_n).

    Every field is checked in ``__post_init__`` against :data:`SPEC`, one row per field (type,
    range, what the error message says). To add a key: add the field here (with its default and
    unit), a row to :data:`SPEC` (reuse a checker of this module, e.g. ``_number(minimum=0)``),
    a flag of the same name in ``commands/_experiment_args.py``, and, if only some commands use
    it, say so in :data:`COMMAND_KEYS`.
    """

    robot: str = "ur5"
    urdf: str | None = None
    model_urdf: str | None = None  # the controllers' model (manitrack identify's); plant: robot's
    package_dirs: tuple[str, ...] = ()
    fixed_base: bool = False  # weld a floating-base robot's base to the world
    plant: str = "mujoco"
    integrator: str | None = None  # plant default (MuJoCo "euler", Pinocchio semi-implicit)
    controllers: tuple[str, ...] = ("augmented-pd", "computed-torque", "pd-gravity", "adaptive-pd")
    trajectory: str = "sine"
    trajectory_params: dict = field(default_factory=dict)
    retime: bool = False  # time the path to the limits (TOPP-RA); duration becomes the retimed
    duration: float = 5.0  # [s]
    dt_control: float = 1e-3  # [s]
    dt_plant: float | None = None  # [s], default dt_control
    omega_n: float | None = None  # [rad/s], default DEFAULT_OMEGA_N (not with kp / kd)
    zeta: float | None = None  # default DEFAULT_ZETA (not with kp / kd)
    kp: tuple[float, ...] | None = None  # explicit gains for every law, one value broadcasts
    kd: tuple[float, ...] | None = None
    gains: dict = field(default_factory=dict)  # {law: {"kp": ..., "kd": ...}} in its own units
    compensate_damping: bool | None = None  # default: cancel D qdot iff the plant applies it
    compensate_friction: bool = False  # cancel the plant's Coulomb friction as it applies it
    initial_error: float | tuple[float, ...] = 0.05  # [rad] a norm, or e(0) per joint
    initial_velocity: tuple[float, ...] | None = None  # [rad/s] qdot(0); default r_dot(0)
    seed: int = 0
    log_every: int = 1  # log every N-th control step (long runs; metrics on the logged grid)
    allow_unstable: bool = False
    check_limits: bool = True
    # realism / mismatch (all off by default)
    payload: float = 0.0  # [kg]
    inertia_scale: float = 1.0
    plant_damping: bool = False  # plant applies the URDF's viscous damping D
    plant_friction: bool = False  # plant applies the URDF's Coulomb friction
    typical_losses: bool = False  # typical friction / damping where the URDF has none (model/)
    saturate: bool = False
    noise_q: float = 0.0  # [rad]
    noise_qdot: float = 0.0  # [rad/s]
    delay: bool = False
    # adaptive-pd (controllers/adaptive.py)
    adapt: str = "all"  # "all" (every link's parameters) or "payload" (a body at adapt_frame)
    adapt_frame: str | None = None  # frame the adapted payload is attached to (default: EE)
    adaptation_rate: float = 2.0  # [1/s] gamma: the default Gamma's fastest parameter mode
    adaptation_gain: tuple[float, ...] | None = None  # explicit diagonal Gamma (per parameter)
    payload_radius: float = 0.2  # [m] the adapted payload's mass lies within this sphere
    # augmented-pid
    ki: tuple[float, ...] | None = None  # explicit per-joint Ki [N m / (rad s)]
    # [1/s] Ki = integral_rate Kp; None: 4 1/s, or half the largest stable rate on an arm where
    # 4 1/s would make the sampled loop unstable (prepare says which in the law's stability)
    integral_rate: float | None = None

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = SPEC[f.name](f.name, getattr(self, f.name))
            object.__setattr__(self, f.name, value)
        adapt_note = " (payload: an unknown body at the end effector; all: every link's parameters)"
        for what, names, options, note in (
                ("plant", (self.plant,), PLANTS, ""),
                ("controller", self.controllers, CONTROLLERS, ""),
                ("trajectory", (self.trajectory,), REFERENCE_KINDS, ""),
                ("--adapt mode", (self.adapt,), ADAPT_MODES, adapt_note)):
            for name in names:
                if name not in options:
                    hint = did_you_mean(name, list(options))
                    raise ConfigurationError(f"unknown {what} {name!r}.{hint} Choose from "
                                             f"{', '.join(options)}{note}")
        if not self.controllers:
            raise ConfigurationError("no controller given; pass e.g. --controllers augmented-pd")
        if len(set(self.controllers)) < len(self.controllers):  # one run, one log per law
            raise ConfigurationError(f"controllers {', '.join(self.controllers)} name a law twice; "
                                     "give each once")
        if self.adapt_frame is not None and self.adapt != "payload":
            raise ConfigurationError("adapt_frame (--adapt-frame) is the adapted payload's frame: "
                                     "it needs adapt = payload (--adapt payload)")
        reference_params(REFERENCE_KINDS, self.trajectory, self.trajectory_params)
        self._check_gains()
        check_step_count(self.duration, self.dt_control, self.log_every)
        if self.compensate_damping is None:
            object.__setattr__(self, "compensate_damping", bool(self.plant_damping))
        try:
            integration_scheme(self.integrator)
        except ManitrackError as exc:
            raise ManitrackError(f"{exc} (--integrator)") from None

    def _check_gains(self) -> None:
        explicit = self.kp is not None or self.kd is not None
        if explicit and (self.kp is None or self.kd is None):
            raise ConfigurationError("give both kp and kd (--kp and --kd), or neither to use "
                                     "omega_n and zeta")
        if explicit and (self.omega_n is not None or self.zeta is not None):
            raise ConfigurationError(
                "kp / kd and omega_n / zeta both set the gains: give either explicit gains "
                "(--kp, --kd) or a natural frequency (--omega-n, --zeta), not both"
            )
        if explicit and self.gains:
            raise ConfigurationError("give explicit gains either for every law (--kp, --kd) or "
                                     "per law (--gains LAW:kp=...:kd=...), not both")
        if explicit:
            units = {CONTROLLERS[c].gain_units for c in self.controllers}
            if len(units) > 1:
                raise ConfigurationError(
                    "--kp / --kd are read in each law's own units: torque units [N m/rad, "
                    "N m s/rad] by augmented-pd and pd-gravity, acceleration units [1/s^2, 1/s] "
                    f"by computed-torque; {', '.join(self.controllers)} mix both. Give each law "
                    "its own gains: --gains augmented-pd:kp=...:kd=... --gains "
                    "computed-torque:kp=...:kd=..."
                )
        for law in self.gains:
            if law not in self.controllers:
                raise ConfigurationError(
                    f"gains are given for {law!r}, which is not among the controllers "
                    f"({', '.join(self.controllers)})"
                )
        if self.gains and all(c in self.gains for c in self.controllers) and (
                self.omega_n is not None or self.zeta is not None):
            raise ConfigurationError(
                "every law has explicit gains (gains / --gains), so omega_n / zeta would be "
                "ignored: drop --omega-n / --zeta"
            )

    @property
    def natural_frequency(self) -> tuple[float, float]:
        """(omega_n [rad/s], zeta) of the laws without explicit gains."""
        omega_n = DEFAULT_OMEGA_N if self.omega_n is None else self.omega_n
        return omega_n, DEFAULT_ZETA if self.zeta is None else self.zeta

    def explicit_gains(self, law: str) -> tuple[np.ndarray, np.ndarray] | None:
        """(kp, kd) given for ``law`` (per-law first, then the shared kp / kd), else None."""
        if law in self.gains:
            g = self.gains[law]
            return np.asarray(g["kp"], float), np.asarray(g["kd"], float)
        if self.kp is not None:
            return np.asarray(self.kp, float), np.asarray(self.kd, float)
        return None

    def realism(self) -> Realism:
        return Realism(payload_kg=self.payload, **{
            f.name: getattr(self, f.name) for f in dataclasses.fields(Realism)
            if f.name != "payload_kg"})

    def as_dict(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v
                for k, v in dataclasses.asdict(self).items()}

    def replace(self, **changes) -> Experiment:
        return dataclasses.replace(self, **changes)


# ----------------------------------------------------------------------------- validation
def check_step_count(duration: float, dt_control: float, log_every: int = 1) -> None:
    """Refuse a run of over 5 million control steps (every command's limit), or one too short
    to log a step (a log needs its first sample and one more)."""
    if duration / dt_control > 5e6:
        raise ConfigurationError(f"{duration} s at {dt_control} s per step is over 5 million "
                                 "steps; shorten the run or lower the control rate")
    if duration < dt_control * log_every * (1 - 1e-9):  # (1e-9: the rounding of the product)
        raise ConfigurationError(
            f"--duration {duration:g} s is shorter than one logged step (--dt-control x "
            f"--log-every = {dt_control * log_every:g} s): lengthen the run or log more often")


# Each checker takes (key, value) and returns the normalised value or raises a
# ConfigurationError that names the key (as in the TOML file) and its flag.
def _bad(key: str, value: Any, what: str) -> ConfigurationError:
    return ConfigurationError(f"{key} (--{key.replace('_', '-')}) must be {what}, got "
                              f"{value!r} ({type(value).__name__})")


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(
        v, (bool, np.bool_))


def _optional(check):
    """``check`` that lets None (the field's default: unset) through."""
    return lambda key, v: None if v is None else check(key, v)


def _number(*, minimum: float | None = None, strict: bool = False):
    rel = ">" if strict else ">="
    what = "a finite number" + (f" {rel} {minimum:g}" if minimum is not None else "")

    def check(key, v):
        if not _is_number(v) or not np.isfinite(v):
            raise _bad(key, v, what)
        if minimum is not None and (v <= minimum if strict else v < minimum):
            raise _bad(key, v, what)
        return float(v)
    return check


def _vector(*, minimum: float | None = None, strict: bool = False):
    """A number (broadcast to every joint) or a list of numbers (one per joint)."""
    one = _number(minimum=minimum, strict=strict)

    def check(key, v):
        items = v if isinstance(v, (list, tuple, np.ndarray)) else [v]
        if len(items) == 0:
            raise _bad(key, v, "a number or a non-empty list of numbers")
        try:
            return tuple(one(key, x) for x in items)
        except ConfigurationError:
            raise _bad(key, v, "a number or a list of numbers (one per joint)" + (
                f", each {'>' if strict else '>='} {minimum:g}" if minimum is not None else "")
            ) from None
    return check


def _error_norm_or_vector(key, v):
    if isinstance(v, (list, tuple, np.ndarray)):
        return _vector()(key, v)
    return _number(minimum=0.0)(key, v)


def _boolean(key, v):
    if not isinstance(v, (bool, np.bool_)):
        raise _bad(key, v, "true or false (a TOML boolean, not a string)")
    return bool(v)


def _integer(*, minimum: int = 0):
    def check(key, v):
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) or v < minimum:
            raise _bad(key, v, f"an integer >= {minimum}")
        return int(v)
    return check


def _string(key, v):
    if not isinstance(v, str) or not v:
        raise _bad(key, v, "a non-empty string")
    return v


def _strings(key, v):
    if isinstance(v, str):
        v = [v]
    if not isinstance(v, (list, tuple)) or not all(isinstance(x, str) for x in v):
        raise _bad(key, v, "a list of strings")
    return tuple(v)


def _param_value(key: str, name: str, v: Any) -> Any:
    if v is None or _is_number(v):
        return v
    if isinstance(v, str) and name in TEXT_PARAMETERS:  # e.g. an ee-file's path, a plane name
        return v
    if isinstance(v, (list, tuple)):
        return [_param_value(key, name, x) for x in v]
    raise ConfigurationError(
        f"{key}.{name} must be a number or a list of numbers, got {v!r} "
        f"({type(v).__name__}); e.g. {{\"{name}\": 0.2}} (text only for "
        f"{', '.join(sorted(TEXT_PARAMETERS))})"
    )


def _trajectory_params(key, v):
    if not isinstance(v, Mapping):
        raise _bad(key, v, 'a table of reference parameters, e.g. {"amplitude": 0.2}')
    return {str(k): _param_value(key, str(k), x) for k, x in v.items()}


def _gain_table(key, v):
    if not isinstance(v, Mapping):
        raise _bad(key, v, 'a table {law: {kp = ..., kd = ...}}, e.g. from --gains '
                   'augmented-pd:kp=100:kd=20')
    out = {}
    for law, g in v.items():
        if law not in CONTROLLERS:
            raise ConfigurationError(f"{key}: unknown controller {law!r}; choose from "
                                     f"{', '.join(CONTROLLERS)}")
        if not isinstance(g, Mapping) or set(g) != {"kp", "kd"}:
            raise ConfigurationError(
                f"{key}.{law} must give exactly kp and kd (in {CONTROLLERS[law].gain_units} "
                f"units), got {g!r}"
            )
        out[law] = {k: _vector(minimum=0.0, strict=True)(f"{key}.{law}.{k}", g[k])
                    for k in ("kp", "kd")}
    return out


def _adaptation_gain(key, v):
    """An explicit diagonal Gamma: one positive number, or one per adapted parameter."""
    items = v if isinstance(v, (list, tuple, np.ndarray)) else [v]
    if not items or not all(_is_number(x) for x in items):
        raise _bad(key, v, "a number or a list of numbers (one per adapted parameter)")
    vals = tuple(float(x) for x in items)
    if not np.all(np.isfinite(vals)):
        raise ConfigurationError(f"{key} (Gamma) is not finite: {list(vals)}; pass finite "
                                 "positive values")
    if min(vals) <= 0:
        raise ConfigurationError(
            f"{key} (Gamma) must be positive definite: got {list(vals)}; give positive values "
            "[param^2 / (N m rad)], or drop it to use --adaptation-rate")
    return vals


#: field -> checker. Every Experiment field has a row (a test checks it).
SPEC: dict[str, Any] = {
    "robot": _string,
    "urdf": _optional(_string),
    "model_urdf": _optional(_string),
    "package_dirs": _strings,
    "fixed_base": _boolean,
    "retime": _boolean,
    "typical_losses": _boolean,
    "plant": _string,
    "integrator": _optional(_string),
    "controllers": _strings,
    "trajectory": _string,
    "trajectory_params": _trajectory_params,
    "duration": _number(minimum=0.0, strict=True),
    "dt_control": _number(minimum=0.0, strict=True),
    "dt_plant": _optional(_number(minimum=0.0, strict=True)),
    "omega_n": _optional(_number(minimum=0.0, strict=True)),
    "zeta": _optional(_number(minimum=0.0, strict=True)),
    "kp": _optional(_vector(minimum=0.0, strict=True)),
    "kd": _optional(_vector(minimum=0.0, strict=True)),
    "gains": _gain_table,
    "compensate_damping": _optional(_boolean),
    "compensate_friction": _boolean,
    "initial_error": _error_norm_or_vector,
    "initial_velocity": _optional(_vector()),
    "seed": _integer(minimum=0),
    "log_every": _integer(minimum=1),
    "allow_unstable": _boolean,
    "check_limits": _boolean,
    "payload": _number(minimum=0.0),
    "inertia_scale": _number(minimum=0.0, strict=True),
    "plant_damping": _boolean,
    "plant_friction": _boolean,
    "saturate": _boolean,
    "noise_q": _number(minimum=0.0),
    "noise_qdot": _number(minimum=0.0),
    "delay": _boolean,
    "adapt": _string,
    "adapt_frame": _optional(_string),
    "adaptation_rate": _number(minimum=0.0, strict=True),
    "adaptation_gain": _optional(_adaptation_gain),
    "payload_radius": _number(minimum=0.0, strict=True),
    "ki": _optional(_vector(minimum=0.0)),
    "integral_rate": _optional(_number(minimum=0.0, strict=True)),
}

FIELDS = {f.name for f in dataclasses.fields(Experiment)}
#: the unit of the numeric keys that have one ("-": dimensionless), for plots and tables; gains
#: have their law's units (controllers/gains.py)
UNITS = {
    "duration": "s", "dt_control": "s", "dt_plant": "s", "omega_n": "rad/s", "zeta": "-",
    "initial_error": "rad", "initial_velocity": "rad/s", "payload": "kg", "inertia_scale": "-",
    "noise_q": "rad", "noise_qdot": "rad/s", "adaptation_rate": "1/s", "payload_radius": "m",
    "integral_rate": "1/s", "trajectory_params.amplitude": "rad", "trajectory_params.phase": "rad",
    "trajectory_params.frequency_hz": "Hz", "trajectory_params.base_frequency_hz": "Hz",
}
#: keys of 0.1.0 files -> their name now (the TOML key is the flag's name)
RENAMED = {"payload_kg": ("payload",), "plant_urdf_dynamics": ("plant_damping", "plant_friction")}
#: keys a command's TOML file may hold besides the shared ones: ``run`` takes one
#: ``controller``, ``compare`` a list ``controllers``; a key not listed for a command is refused
COMMAND_KEYS = {
    "run": (FIELDS - {"controllers"}) | {"controller"},
    "compare": FIELDS,
}


def read_toml(path: Path, what: str) -> tuple[str, dict[str, Any]]:
    """(text, table) of a TOML file; a ConfigurationError naming ``what`` if it cannot be read."""
    if not path.is_file():
        raise ConfigurationError(f"{what} {path} does not exist")
    try:
        text = path.read_text()
        return text, tomllib.loads(text)
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ConfigurationError(f"cannot read {what} {path}: {exc}") from exc


def load_experiment_file(path: str | Path, command: str = "compare") -> dict[str, Any]:
    """Read a TOML experiment for ``command``: top-level keys are the flags' names.

    ``run`` reads ``controller = "..."`` (one law), ``compare`` reads ``controllers = [...]``;
    a key the command does not use, a 0.1.0 key (``payload_kg``, ``plant_urdf_dynamics``) and a
    value of the wrong type are refused with the key named. A ``[trajectory_params]`` table passes
    parameters to the reference; a ``[gains.<law>]`` table (kp, kd) gives one law its gains.
    """
    path = Path(path)
    data = read_toml(path, "experiment file")[1]
    allowed = COMMAND_KEYS.get(command, FIELDS)
    for old, new in RENAMED.items():
        if old in data:
            flags = ", ".join("--" + k.replace("_", "-") for k in new)
            raise ConfigurationError(f"{path}: key {old!r} is now {' and '.join(new)} (the "
                                     f"flags' names: {flags}); rename it")
    if command == "run" and "controllers" in data:
        raise ConfigurationError(f"{path}: 'manitrack run' runs one law: use controller = "
                                 f"\"...\" instead of controllers (or run 'manitrack compare')")
    if command == "compare" and "controller" in data:
        raise ConfigurationError(f"{path}: 'manitrack compare' reads a list: use controllers = "
                                 f"[\"...\"] instead of controller (or run 'manitrack run')")
    unknown = set(data) - allowed
    if unknown:
        raise ConfigurationError(
            f"{path}: unknown keys {sorted(unknown)}."
            f"{''.join(did_you_mean(k, sorted(allowed)) for k in sorted(unknown))} "
            f"'manitrack {command}' reads "
            f"{', '.join(sorted(allowed))}"
        )
    if "controller" in data:
        if not isinstance(data["controller"], str):
            raise _bad("controller", data["controller"], "one controller name")
        data["controllers"] = (data.pop("controller"),)
    return {key: SPEC[key](key, beside(path.parent, key, value)) for key, value in data.items()}


def beside(folder: Path, key: str, value: Any) -> Any:
    """A file's relative robot, urdf, package_dirs and trajectory_params.path are read from its
    own folder where they are found there (as a sweep file's ``base``), else as given."""
    def at(v, exists):
        return str(folder / v) if isinstance(v, str) and exists(folder / v) else v

    if key in ("robot", "urdf", "model_urdf"):
        return at(value, Path.is_file)
    if key == "package_dirs" and isinstance(value, list):
        return [at(v, Path.is_dir) for v in value]
    if key == "trajectory_params" and isinstance(value, dict) and "path" in value:
        return {**value, "path": at(value["path"], Path.is_file)}
    return value


@dataclass(frozen=True)
class Setup:
    """The built pieces of an experiment (models, reference, gains), before any simulation."""

    experiment: Experiment
    robot: Any  # the true robot (plant)
    controller_robot: Any  # the controller's model (scaled under mismatch)
    reference: Any
    gains: dict[str, Gains]
    stability: dict[str, Any]
    q0: np.ndarray
    v0: np.ndarray


def prepare(exp: Experiment) -> Setup:
    """Build models, reference, gains and initial state; validate everything before running."""
    robot = load_robot(exp.urdf or exp.robot, package_dirs=exp.package_dirs,
                       fixed_base=exp.fixed_base)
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
    rng = np.random.default_rng(exp.seed)
    reference = make_reference(
        exp.trajectory, robot, duration=exp.duration, rng=rng, retime=exp.retime,
        **exp.trajectory_params
    )
    if exp.retime:  # the run lasts the retimed path
        exp = dataclasses.replace(exp, duration=reference.duration)
    if exp.check_limits:
        grid = np.linspace(0.0, exp.duration, min(2001, int(exp.duration / exp.dt_control) + 1))
        check_limits(robot, reference.sample(grid))
    dt_plant = exp.dt_plant or exp.dt_control
    samples = reference.sample(np.linspace(0.0, exp.duration, 9))
    gains, stability = {}, {}
    plant_robot = robot.with_payload(exp.payload) if exp.payload else robot
    for name in exp.controllers:
        cls = CONTROLLERS[name]
        explicit = exp.explicit_gains(name)
        if explicit is not None:
            kp, kd = (k[0] if k.size == 1 else k for k in explicit)  # one value broadcasts
            g = Gains(kp, kd, cls.gain_units, ctrl_robot.joint_names)
        else:
            omega_n, zeta = exp.natural_frequency
            # designed for the inertia the loop has: M + h D when the laws invert the plant's
            # implicit damping (on xarm7's wrist h D = 14 M: augmented PID's integral went
            # unstable with gains made for M alone)
            g = natural_frequency_gains(ctrl_robot, omega_n, zeta, units=cls.gain_units,
                                        armature=damping_step(exp) * ctrl_robot.damping
                                        if exp.compensate_damping else 0.0)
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
        gains[name] = g
        stability[name] = {"stable": report.stable, "spectral_radius": report.spectral_radius,
                           "reason": report.reason}
    ref0 = reference.sample(np.array([0.0]))
    q0 = robot.integrate(ref0.r[0], _initial_error(exp, robot, rng))
    v0 = (ref0.r_dot[0].copy() if exp.initial_velocity is None
          else _per_joint(exp.initial_velocity, robot, "initial_velocity", "[rad/s]"))
    return Setup(exp, robot, ctrl_robot, reference, gains, stability, q0, v0)


#: [1/s] augmented PID's integral rate (Ki = rate Kp) when the experiment gives none
DEFAULT_INTEGRAL_RATE = 4.0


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
    setup = setup or prepare(exp)
    exp = setup.experiment  # with what prepare chose (the integral rate)
    rng = np.random.default_rng(exp.seed + 1)
    plant = make_plant(exp, setup.robot)
    out = {}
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
        out[name] = ro
    return out
