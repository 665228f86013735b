"""What the attitude, pointing and pose cases share: their timing, plant, realism and initial
error fields, the reference's speed, and the loop over one run or ``compare``."""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from manitrack.errors import ConfigurationError
from manitrack.experiment import as_dict, check_step_count, param, validate
from manitrack.rollout import Rollout

POSITIVE = (0.0, None, "open")
#: the rigid body's default inertia, Ixx,Iyy,Izz,Ixy,Ixz,Iyz [kg m^2] (about the centre of mass)
DEFAULT_INERTIA = (2.0, 1.5, 1.0, 0.3, -0.1, 0.2)
REALISM = "realism (off by default; the noise is drawn from --seed + 1)"


@dataclass(frozen=True)
class CurvedExperiment:
    """The fields every rigid-body / point-mass case has; each case adds its ``reference``
    (:func:`reference_field`), ``initial_error_deg`` [deg] (in [0, 180]) and ``compare``
    (what it runs) and gives ``laws()``."""

    speed: float = param(1.0, "the reference's frequencies and rates x this (1: as listed)",
                         unit="-", range=(0.0, 1e3, "open"))
    duration: float = param(10.0, "simulated time [s]", unit="s", range=POSITIVE)
    dt_control: float = param(1e-3, "control period = plant step [s] (1 kHz, as for arms)",
                              unit="s", range=POSITIVE, aliases=("--dt",), metavar="DT")
    plant: str = param("numpy", "numpy geometric integrator or the MuJoCo model",
                       choices=("numpy", "mujoco"), what="plant")
    seed: int = param(0, "seed of the random initial axis / direction")
    log_every: int = param(1, "log every N-th control step, for long runs", range=(1, None),
                           metavar="N")
    noise_q: float = param(0.0, "std of measurement noise on q, applied as q exp(noise) [rad; m "
                           "for a position]", unit="rad", range=(0.0, 10.0), group=REALISM)
    noise_qdot: float = param(0.0, "std of measurement noise on the velocity [rad/s; m/s]",
                              unit="rad/s", range=(0.0, 1e3), group=REALISM)
    delay: bool = param(False, "apply the input computed one control period earlier", group=REALISM)

    def __post_init__(self) -> None:
        validate(self)
        check_step_count(self.duration, self.dt_control, self.log_every)

    def as_dict(self) -> dict[str, Any]:
        return as_dict(self)

    def label(self, law: tuple) -> str:
        """A run's label: ``error+tau_transport`` (the law's two parts)."""
        return f"{law[0]}+tau_{law[1]}"


def reference_field(references: dict[str, str]):
    return param("tumble", "the reference r(t): " + "; ".join(
        f"{name}: {what}" for name, what in references.items()), kind="str",
        choices=tuple(references), what="reference")


def simulate_run(exp, plant, ctrl, ref, q0, v0, progress: bool, **meta) -> Rollout:
    """simulate() of one run of ``exp`` from (q0, v0): its timing, ``realism`` and noise ``rng``
    (from seed + 1), and ``meta`` beside its reference and seed."""
    from manitrack.simulate import Realism, simulate

    realism = Realism(noise_q=exp.noise_q, noise_qdot=exp.noise_qdot, delay=exp.delay)
    return simulate(plant, ctrl, ref, q0=q0, v0=v0, progress=progress, duration=exp.duration,
                    dt_control=exp.dt_control, log_every=exp.log_every, realism=realism,
                    rng=np.random.default_rng(exp.seed + 1),
                    meta={"reference": exp.reference, "seed": exp.seed, **meta})


def inertia_matrix(v: tuple[float, ...]) -> np.ndarray:
    """(Ixx, Iyy, Izz) or (Ixx, Iyy, Izz, Ixy, Ixz, Iyz) [kg m^2] -> the symmetric 3x3."""
    if len(v) == 3:
        return np.diag(v)
    ixx, iyy, izz, ixy, ixz, iyz = v
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def unit_vector(v, name: str, rng: np.random.Generator) -> np.ndarray:
    """The direction ``v`` of option ``name``, normalised; drawn from ``rng`` if None."""
    v = rng.normal(size=3) if v is None else np.asarray(v, float)
    if np.linalg.norm(v) < 1e-12:
        raise ConfigurationError(f"{name} must be non-zero")
    return v / np.linalg.norm(v)


def gain(v: tuple[float, ...]):
    """One value -> a scalar, several -> the diagonal matrix."""
    return float(v[0]) if len(v) == 1 else np.diag(v)


#: one run of a case: its label and ``run(progress) -> Rollout``
Plan = list[tuple[str, Callable[[bool], Rollout]]]


def labels(exp) -> list[str]:
    """The label of each run of ``exp``, in order (``exp.laws()``, ``exp.label(law)``)."""
    return [exp.label(law) for law in exp.laws()]


def plan_of(exp, one) -> Plan:
    """Each law of ``exp`` as (label, run(progress)), ``one(law, label, progress)`` running it."""
    return [(exp.label(law), functools.partial(one, law, exp.label(law))) for law in exp.laws()]


def runner(plan: Callable[[Any], Plan]):
    """A case's ``run_experiment(exp, *, progress=False) -> {label: Rollout}`` from its plan
    (a refused run raises)."""
    def run_experiment(exp, *, progress: bool = False) -> dict[str, Rollout]:
        return {label: run(progress) for label, run in plan(exp)}
    return run_experiment


def meta_fields(*keys: str):
    """A case's ``extra(rollout)``: the summary fields ``keys`` of the run's meta, beside
    compute_metrics'."""
    return lambda ro: {k: ro.meta.get(k) for k in keys}
