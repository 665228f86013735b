"""One experiment, described by plain values (CLI flags or a TOML file), and how to run it.

An :class:`Experiment` names the robot, plant, reference, gains, mismatch and timing.
:func:`run_experiment` builds the models (the plant's and the controller's, which differ under
mismatch), checks the reference against the limits and the gains against discrete-time
stability *before* simulating, and returns one :class:`~manitrack.rollout.Rollout` per controller.

Gains are given once, as a natural frequency omega_n [rad/s] and damping ratio zeta, and turned
into each law's own units (see :func:`manitrack.controllers.gains.natural_frequency_gains`), so
the laws are compared at the same nominal bandwidth; explicit per-joint ``kp``/``kd`` override
them for one law.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomllib

from manitrack.controllers.gains import (
    Gains,
    check_discrete_stability,
    enforce_stability,
    integration_scheme,
    natural_frequency_gains,
)
from manitrack.controllers.joint import CONTROLLERS, make_controller
from manitrack.errors import ConfigurationError, ManitrackError
from manitrack.model import load_robot
from manitrack.simulate import Realism, simulate
from manitrack.trajectories.joint import REFERENCE_KINDS, check_limits, make_reference

PLANTS = ("mujoco", "pinocchio")


@dataclass(frozen=True)
class Experiment:
    """Everything that defines a run. Keys mirror the CLI flags (``--omega-n`` -> omega_n)."""

    robot: str = "ur5"
    urdf: str | None = None
    package_dirs: tuple[str, ...] = ()
    plant: str = "mujoco"
    integrator: str | None = None  # plant default (MuJoCo "euler", Pinocchio semi-implicit)
    controllers: tuple[str, ...] = ("augmented-pd", "computed-torque", "pd-gravity")
    trajectory: str = "sine"
    trajectory_params: dict = field(default_factory=dict)
    duration: float = 5.0  # [s]
    dt_control: float = 1e-3  # [s]
    dt_plant: float | None = None  # [s], default dt_control
    omega_n: float = 20.0  # [rad/s]
    zeta: float = 1.0
    kp: tuple[float, ...] | None = None  # explicit per-joint gains, law's own units
    kd: tuple[float, ...] | None = None
    compensate_damping: bool | None = None  # default: cancel D qdot iff the plant applies it
    compensate_friction: bool = False  # add F tanh(qdot / 1e-3 rad/s) (smooth Coulomb model)
    initial_error: float = 0.05  # [rad] norm of the initial joint error (random direction)
    seed: int = 0
    allow_unstable: bool = False
    check_limits: bool = True
    # realism / mismatch (all off by default)
    payload_kg: float = 0.0
    inertia_scale: float = 1.0
    plant_damping: bool = False  # plant applies the URDF's viscous damping D
    plant_friction: bool = False  # plant applies the URDF's Coulomb friction
    saturate: bool = False
    noise_q: float = 0.0
    noise_qdot: float = 0.0
    delay: bool = False

    def __post_init__(self) -> None:
        if self.plant not in PLANTS:
            raise ManitrackError(f"unknown plant {self.plant!r}; choose from {', '.join(PLANTS)}")
        object.__setattr__(self, "controllers", tuple(self.controllers))
        object.__setattr__(self, "package_dirs", tuple(self.package_dirs))
        for c in self.controllers:
            if c not in CONTROLLERS:
                raise ManitrackError(
                    f"unknown controller {c!r}; choose from {', '.join(CONTROLLERS)}"
                )
        if not self.controllers:
            raise ManitrackError("no controller given; pass e.g. --controllers augmented-pd")
        if self.trajectory not in REFERENCE_KINDS:
            raise ManitrackError(
                f"unknown trajectory {self.trajectory!r}; choose from {', '.join(REFERENCE_KINDS)}"
            )
        for name in ("duration", "dt_control", "omega_n", "zeta"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ManitrackError(f"{name} must be a positive number, got {v!r}")
        if not (np.isfinite(self.initial_error) and self.initial_error >= 0):
            raise ManitrackError(f"initial_error must be >= 0 [rad], got {self.initial_error}")
        if self.duration / self.dt_control > 5e6:
            raise ManitrackError(
                f"{self.duration} s at {self.dt_control} s per step is over 5 million steps; "
                "shorten the run or lower the control rate"
            )
        if self.compensate_damping is None:
            object.__setattr__(self, "compensate_damping", bool(self.plant_damping))
        try:
            integration_scheme(self.integrator)
        except ManitrackError as exc:
            raise ManitrackError(f"{exc} (--integrator)") from None
        self.realism()  # validates the realism options

    def realism(self) -> Realism:
        return Realism(
            payload_kg=self.payload_kg,
            inertia_scale=self.inertia_scale,
            plant_damping=self.plant_damping,
            plant_friction=self.plant_friction,
            saturate=self.saturate,
            noise_q=self.noise_q,
            noise_qdot=self.noise_qdot,
            delay=self.delay,
        )

    def as_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["controllers"] = list(self.controllers)
        d["package_dirs"] = list(self.package_dirs)
        return d

    def replace(self, **changes) -> Experiment:
        return dataclasses.replace(self, **changes)


FIELDS = {f.name for f in dataclasses.fields(Experiment)}


def load_experiment_file(path: str | Path) -> dict[str, Any]:
    """Read a TOML experiment: top-level keys are :class:`Experiment` fields.

    A ``[trajectory_params]`` table passes parameters to the reference; an optional
    ``controller = "..."`` key (used by ``manitrack run``) is accepted as a one-element list.
    """
    path = Path(path)
    if not path.is_file():
        raise ManitrackError(f"experiment file {path} does not exist")
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ManitrackError(f"cannot read experiment file {path}: {exc}") from exc
    if "controller" in data:
        data["controllers"] = [data.pop("controller")]
    unknown = set(data) - FIELDS
    if unknown:
        raise ManitrackError(
            f"{path}: unknown keys {sorted(unknown)}; allowed keys: {', '.join(sorted(FIELDS))}"
        )
    for key in ("controllers", "package_dirs", "kp", "kd"):
        if key in data and data[key] is not None:
            data[key] = tuple(data[key])
    return data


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
    robot = load_robot(exp.urdf or exp.robot, package_dirs=exp.package_dirs)
    ctrl_robot = robot
    if exp.inertia_scale != 1.0:
        ctrl_robot = robot.with_scaled_inertia(
            exp.inertia_scale, note=f"controller model: link inertias x {exp.inertia_scale}"
        )
    rng = np.random.default_rng(exp.seed)
    reference = make_reference(
        exp.trajectory, robot, duration=exp.duration, rng=rng, **exp.trajectory_params
    )
    if exp.check_limits:
        grid = np.linspace(0.0, exp.duration, min(2001, int(exp.duration / exp.dt_control) + 1))
        check_limits(robot, reference.sample(grid))
    dt_plant = exp.dt_plant or exp.dt_control
    samples = reference.sample(np.linspace(0.0, exp.duration, 9))
    gains, stability = {}, {}
    plant_robot = robot.with_payload(exp.payload_kg) if exp.payload_kg else robot
    for name in exp.controllers:
        cls = CONTROLLERS[name]
        if exp.kp is not None or exp.kd is not None:
            if exp.kp is None or exp.kd is None:
                raise ManitrackError("give both kp and kd (or neither, to use omega_n and zeta)")
            g = Gains(np.asarray(exp.kp, float), np.asarray(exp.kd, float), cls.gain_units,
                      ctrl_robot.joint_names)
        else:
            g = natural_frequency_gains(ctrl_robot, exp.omega_n, exp.zeta, units=cls.gain_units)
        report = check_discrete_stability(
            plant_robot, g, dt_control=exp.dt_control, dt_plant=dt_plant,
            configurations=samples.r,
            plant_damping=robot.damping if exp.plant_damping else None,
            compensate_damping=exp.compensate_damping, damping_step=damping_step(exp),
            integrator=exp.integrator, delay=exp.delay, controller_robot=ctrl_robot,
        )
        enforce_stability(report, allow_unstable=exp.allow_unstable)
        gains[name] = g
        stability[name] = {"stable": report.stable, "spectral_radius": report.spectral_radius,
                           "reason": report.reason}
    ref0 = reference.sample(np.array([0.0]))
    q0, v0 = ref0.r[0].copy(), ref0.r_dot[0].copy()
    if exp.initial_error > 0:
        direction = rng.normal(size=robot.nv)
        direction *= exp.initial_error / np.linalg.norm(direction)
        q0 = robot.integrate(q0, direction)
    return Setup(exp, robot, ctrl_robot, reference, gains, stability, q0, v0)


def damping_step(exp: Experiment) -> float:
    """h of the implicit-damping inverse the laws use: the plant step when the plant integrates
    its damping implicitly (Euler, implicitfast), 0 for RK4 (damping explicit: D v alone)."""
    implicit = integration_scheme(exp.integrator) == "implicit-euler"
    return float(exp.dt_plant or exp.dt_control) if implicit else 0.0


def make_plant(exp: Experiment, robot):
    """The plant of an experiment (true robot, with the payload)."""
    dt = exp.dt_plant or exp.dt_control
    kwargs: dict[str, Any] = {"dt": dt, "damping": exp.plant_damping,
                              "friction": exp.plant_friction}
    if exp.integrator is not None:
        kwargs["integrator"] = exp.integrator
    if exp.plant == "mujoco":
        from manitrack.plants.mujoco_plant import MujocoPlant

        if exp.payload_kg:
            kwargs["payload_kg"] = exp.payload_kg
        return MujocoPlant(robot, **kwargs)
    from manitrack.plants.pinocchio_plant import PinocchioPlant

    if exp.payload_kg:
        robot = robot.with_payload(exp.payload_kg)
    return PinocchioPlant(robot, **kwargs)


def run_experiment(exp: Experiment, *, progress: bool = False, setup: Setup | None = None):
    """Run every controller of ``exp`` on a fresh plant; return ``{controller: Rollout}``."""
    setup = setup or prepare(exp)
    rng = np.random.default_rng(exp.seed + 1)
    plant = make_plant(exp, setup.robot)
    out = {}
    for name in exp.controllers:
        controller = make_controller(
            name, setup.controller_robot, setup.gains[name],
            compensate_damping=exp.compensate_damping, damping_step=damping_step(exp),
            compensate_friction=exp.compensate_friction,
        )
        noise_rng = np.random.default_rng(rng.integers(2**63))
        try:
            plant.reset(setup.q0, setup.v0)
        except ConfigurationError as exc:
            raise ManitrackError(
                f"initial state rejected ({exc}); lower initial_error or move the reference "
                "away from the joint limits"
            ) from exc
        out[name] = simulate(
            plant, controller, setup.reference,
            duration=exp.duration, dt_control=exp.dt_control, q0=setup.q0, v0=setup.v0,
            realism=exp.realism(), rng=noise_rng, progress=progress,
            meta={
                "experiment": exp.as_dict(),
                "plant": exp.plant,
                "plant_report": plant.report() if hasattr(plant, "report") else {},
                "stability": setup.stability[name],
                "label": f"{name}",
            },
        )
        # the controller's model may be scaled: record the true robot for replay
        out[name] = _with_robot_meta(out[name], setup.robot)
    return out


def _with_robot_meta(rollout, robot):
    from manitrack.rollout import Rollout
    from manitrack.simulate import robot_meta

    meta = dict(rollout.meta)
    meta["robot"] = robot_meta(robot)
    return Rollout(arrays=rollout.arrays, meta=meta)
